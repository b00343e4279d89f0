// The camera's pose from FRAMES, through the one checker every receiver uses (workcell/frame_tree.hpp).
#include "calibration.hpp"

#include <cctype>

#include "workcell/frame_tree.hpp"

namespace workcell::perception {

std::string depth_optical_frame(const std::string& camera) {
  std::string frame = camera;
  for (char& c : frame) c = static_cast<char>(std::tolower(static_cast<unsigned char>(c)));
  return frame + "_depth_optical";
}

bool camera_in_base(const frame_list_t& frames, const std::string& camera, Eigen::Isometry3d& out, std::string* why) {
  const auto tree = FrameTree::from_message(frames, why);
  return tree && tree->lookup("base_link", depth_optical_frame(camera), out, why);
}

}  // namespace workcell::perception

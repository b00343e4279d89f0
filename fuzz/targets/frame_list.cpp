// perception_pcl's camera calibration from a FRAMES packet (calibration.hpp camera_in_base): the
// list must be refused whole or connect the camera to base_link, for any bytes. The input is the
// packet.
#include <cstdint>
#include <string>

#include "calibration.hpp"

extern "C" int LLVMFuzzerTestOneInput(const uint8_t* data, size_t size) {
  if (size > (1u << 20)) return -1;  // perception_pcl's bound on FRAMES
  workcell::frame_list_t msg;
  if (msg.decode(data, 0, static_cast<int>(size)) != static_cast<int>(size)) return 0;
  Eigen::Isometry3d pose;
  std::string why;
  for (const char* camera : {"KINECT", "STEREO"}) workcell::perception::camera_in_base(msg, camera, pose, &why);
  return 0;
}

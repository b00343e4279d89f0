#include "camera_rig.hpp"

#include <cmath>

namespace workcell::sim {

CameraRig::CameraRig(const Scene& scene, CellPhysics& physics, uint32_t seed) : scene_(scene), physics_(physics), rng_(seed) {
  for (size_t i = 0; i < scene.cameras.size(); ++i) {
    cameras_.push_back(std::make_unique<EmulatedCamera>(scene.cameras[i], seed + 17 * static_cast<uint32_t>(i + 1)));
  }
  skeleton_seq_.assign(cameras_.size(), 0);
  frame_.assign(cameras_.size(), 0);
  if (cameras_.empty()) return;
  physics_.bodies(views_);  // one render item per body, in the order bodies() reports them
  for (const auto& v : views_) list_.add(*v.shape, v.pose, v.color);
  if (scene.human.present) {
    human_ = std::make_unique<ScriptedHuman>(scene.human);
    human_first_ = human_->add_to(list_);
  }
}

bool CameraRig::due(int camera, int64_t utime) const {
  // Frame k is due at k / rate: one frame in the tick (utime - 1 ms, utime].
  const double rate = cameras_[camera]->spec().rate_hz;
  const auto frame = [rate](int64_t us) { return static_cast<int64_t>(std::floor(us * 1e-6 * rate)); };
  return frame(utime) != frame(utime - 1000);
}

void CameraRig::sync_poses(double t) {
  physics_.bodies(views_);
  for (size_t i = 0; i < views_.size(); ++i) list_.set_pose(static_cast<int>(i), views_[i].pose);
  if (human_) human_->update(list_, human_first_, t);
}

void CameraRig::capture(int camera, int64_t utime) {
  sync_poses(utime * 1e-6);
  cameras_[camera]->capture(list_.items());
  ++frame_[camera];
}

void CameraRig::fill_points(int camera, int64_t utime, point_cloud_t& msg) {
  // A cell of several robots has no one base_link: its clouds are in the world (FRAMES places it).
  if (scene_.robots.size() > 1)
    cameras_[camera]->fill_points(utime, 2, Eigen::Isometry3d::Identity(), "world", msg);
  else
    cameras_[camera]->fill_points(utime, 2, scene_.robot.base_pose, "base_link", msg);
  msg.seq = frame_[camera] - 1;
}

bool CameraRig::fill_skeleton(int camera, int64_t utime, skeleton_t& msg) {
  if (!human_ || cameras_[camera]->spec().kind != CameraSpec::Kind::kKinect) return false;
  return human_->fill_skeleton_msg(utime * 1e-6, utime, skeleton_seq_[camera]++, *cameras_[camera], rng_, msg);
}

void CameraRig::fill_skeleton_truth(int camera, int64_t utime, skeleton_t& msg) {
  const EmulatedCamera& c = *cameras_[camera];
  human_->fill_truth_msg(utime * 1e-6, utime, skeleton_seq_[camera] - 1, c.pose(), depth_frame_name(c.spec()), msg);
}

}  // namespace workcell::sim

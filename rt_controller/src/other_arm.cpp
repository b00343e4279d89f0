#include "other_arm.hpp"

#include <algorithm>
#include <cmath>

#include "workcell/frame_tree.hpp"
#include "workcell/core/kinematics.hpp"

namespace workcell::rt {

OtherArm::OtherArm(const core::RobotModel& model, std::string own_base, std::string other_base, std::string status_channel)
    : model_(model),
      data_(model),
      own_base_(std::move(own_base)),
      other_base_(std::move(other_base)),
      status_channel_(std::move(status_channel)) {
  capsules_.reserve(model.collision.size());
}

bool OtherArm::set_frames(const frame_list_t& frames, std::string& why) {
  const auto tree = FrameTree::from_message(frames, &why);
  if (!tree) return false;
  Eigen::Isometry3d other, world;
  if (!tree->lookup(own_base_, other_base_, other, &why)) return false;
  if (!tree->lookup(own_base_, "world", world, &why)) return false;
  other_in_own_ = other;
  world_in_own_ = world;
  placed_ = true;
  return true;
}

bool OtherArm::update(const controller_status_t& s, int64_t now_utime, std::string& why) {
  const int n = model_.dof();
  if (!placed_) {
    why = status_channel_ + " before FRAMES placed " + other_base_ + " and " + own_base_ + ": the other arm cannot be placed yet";
    return false;
  }
  if (s.num_joints != n || static_cast<int>(s.joint_position.size()) != n || static_cast<int>(s.joint_velocity.size()) != n) {
    why = status_channel_ + " with " + std::to_string(s.num_joints) + " joints, not " + std::to_string(n);
    return false;
  }
  core::VectorJ q(n);
  double speed = 0.0;  // rad/s summed over the joints
  for (int i = 0; i < n; ++i) {
    if (!std::isfinite(s.joint_position[i]) || !std::isfinite(s.joint_velocity[i])) {
      why = status_channel_ + " with a non-finite joint " + std::to_string(i + 1);
      return false;
    }
    q[i] = s.joint_position[i];
    speed += std::abs(s.joint_velocity[i]);
  }
  if (s.utime <= status_utime_) {
    why = status_channel_ + " not newer than the last one taken (utime " + std::to_string(s.utime) + ")";
    return false;
  }
  // One cell, one clock: a status stamped ahead of this controller's is no measurement of the
  // other arm, and taken it would make every true one after it look old.
  if (s.utime > now_utime + kFutureMicros) {
    why = status_channel_ + " stamped " + std::to_string(s.utime - now_utime) + " us ahead of this controller's clock";
    return false;
  }
  // Both controllers are clocked by the same emulator or fieldbus clock: the difference is the
  // status's age on arrival (never negative: a status from "the future" is not younger than now).
  const double age = std::max<double>(0.0, static_cast<double>(now_utime - s.utime)) * 1e-6;
  growth_ = speed * kLeverArm * (age + kLookAhead);
  core::forward_kinematics(model_, data_, q);
  capsules_.clear();
  for (const core::Capsule& c : model_.collision) {
    const Eigen::Vector3d a = other_in_own_ * (data_.link_rotation[c.link] * c.a + data_.link_position[c.link]);
    const Eigen::Vector3d b = other_in_own_ * (data_.link_rotation[c.link] * c.b + data_.link_position[c.link]);
    core::Obstacle o;
    o.radius = c.radius + growth_;
    o.pose = Eigen::Isometry3d::Identity();
    o.pose.translation() = 0.5 * (a + b);
    const Eigen::Vector3d d = b - a;
    if (d.norm() < 1e-9) {
      o.type = core::ShapeType::kSphere;
    } else {
      o.type = core::ShapeType::kCapsule;
      o.half_length = 0.5 * d.norm();
      o.pose.linear() = Eigen::Quaterniond::FromTwoVectors(Eigen::Vector3d::UnitZ(), d.normalized()).toRotationMatrix();
    }
    capsules_.push_back(o);
  }
  status_utime_ = s.utime;
  return true;
}

}  // namespace workcell::rt

// One place for the rules every receiver of FRAMES follows: a frame_list_t is checked whole
// (names, finite positions, unit quaternions, one parent per child) before any of it is used, and
// a transform between two frames is the chain of edges through their common root.
//
//   std::string why;
//   auto tree = FrameTree::from_message(msg, &why);        // nullopt and why for a refused list
//   Eigen::Isometry3d cam;
//   if (tree && tree->lookup("base_link", "stereo_depth_optical", cam, &why)) ...
//
// Header-only beside the generated types; needs Eigen (the processes that place frames have it).
#pragma once

#include <Eigen/Geometry>

#include <cmath>
#include <map>
#include <optional>
#include <sstream>
#include <string>
#include <vector>

#include "workcell/frame_list_t.hpp"
#include "workcell/pose_t.hpp"

namespace workcell {

// |q| may differ from 1 by this much: a quaternion written with 9 digits is unit to ~1e-9, one
// that is not normalised at all is off by far more.
constexpr double kUnitQuaternionTolerance = 1e-6;

// A pose_t as an isometry; "" or why it is not a pose (non-finite, not a unit quaternion).
inline std::string pose_from_message(const pose_t& p, Eigen::Isometry3d& out) {
  for (int i = 0; i < 3; ++i)
    if (!std::isfinite(p.position[i])) return "a position that is not finite";
  double norm2 = 0.0;
  for (int i = 0; i < 4; ++i) {
    if (!std::isfinite(p.orientation[i])) return "a quaternion that is not finite";
    norm2 += p.orientation[i] * p.orientation[i];
  }
  if (std::abs(std::sqrt(norm2) - 1.0) > kUnitQuaternionTolerance) {
    std::ostringstream s;
    s << "a quaternion that is not unit (|q| = " << std::sqrt(norm2) << ")";
    return s.str();
  }
  const Eigen::Quaterniond q(p.orientation[0], p.orientation[1], p.orientation[2], p.orientation[3]);
  out = Eigen::Isometry3d::Identity();
  out.linear() = q.normalized().toRotationMatrix();
  out.translation() = Eigen::Vector3d(p.position[0], p.position[1], p.position[2]);
  return "";
}

// An isometry as a pose_t (quaternion w, x, y, z with w >= 0).
inline void pose_to_message(const Eigen::Isometry3d& pose, int64_t utime, pose_t& out) {
  Eigen::Quaterniond q(pose.linear());
  q.normalize();
  if (q.w() < 0.0) q.coeffs() *= -1.0;
  out.utime = utime;
  for (int i = 0; i < 3; ++i) out.position[i] = pose.translation()[i];
  out.orientation[0] = q.w();
  out.orientation[1] = q.x();
  out.orientation[2] = q.y();
  out.orientation[3] = q.z();
}

class FrameTree {
 public:
  // The tree of a list, or nullopt with `why` naming the first offending entry.
  static std::optional<FrameTree> from_message(const frame_list_t& msg, std::string* why) {
    FrameTree tree;
    const auto refuse = [&](std::size_t i, const std::string& what) {
      if (why) *why = "FRAMES entry " + std::to_string(i) + " (" + msg.frames[i].parent + " -> " + msg.frames[i].child + "): " + what;
      return std::nullopt;
    };
    if (msg.num_frames != static_cast<int32_t>(msg.frames.size())) {
      if (why) *why = "FRAMES: num_frames does not match the entries";
      return std::nullopt;
    }
    for (std::size_t i = 0; i < msg.frames.size(); ++i) {
      const frame_transform_t& f = msg.frames[i];
      if (f.parent.empty() || f.child.empty()) return refuse(i, "an empty frame name");
      if (f.parent == f.child) return refuse(i, "a frame placed in itself");
      if (tree.parent_.count(f.child)) return refuse(i, "a second parent for '" + f.child + "'");
      Edge edge{f.parent, Eigen::Isometry3d::Identity()};
      const std::string bad = pose_from_message(f.pose, edge.child_in_parent);
      if (!bad.empty()) return refuse(i, bad);
      tree.parent_.emplace(f.child, edge);
    }
    // A loop (a -> b -> a) has no root: refuse it here rather than at every lookup.
    for (const auto& [child, edge] : tree.parent_) {
      std::string root;
      Eigen::Isometry3d unused;
      if (!tree.to_root(child, root, unused)) {
        if (why) *why = "FRAMES: the frames around '" + child + "' form a loop";
        return std::nullopt;
      }
    }
    return tree;
  }

  bool has(const std::string& frame) const { return parent_.count(frame) > 0 || is_parent(frame); }

  // `frame` in `reference` (e.g. a camera's optical frame in base_link); false with `why` when
  // either is unknown or they are not connected.
  bool lookup(const std::string& reference, const std::string& frame, Eigen::Isometry3d& out, std::string* why) const {
    for (const std::string* name : {&reference, &frame}) {
      if (!has(*name)) {
        if (why) *why = "FRAMES has no frame '" + *name + "'";
        return false;
      }
    }
    std::string root_a, root_b;
    Eigen::Isometry3d a, b;
    to_root(reference, root_a, a);
    to_root(frame, root_b, b);
    if (root_a != root_b) {
      if (why) *why = "FRAMES does not connect '" + reference + "' (under '" + root_a + "') and '" + frame + "' (under '" + root_b + "')";
      return false;
    }
    out = a.inverse() * b;
    return true;
  }

 private:
  struct Edge {
    std::string parent;
    Eigen::Isometry3d child_in_parent;
  };

  bool is_parent(const std::string& frame) const {
    for (const auto& [child, edge] : parent_)
      if (edge.parent == frame) return true;
    return false;
  }

  // `frame` in its root; false for a loop (more steps than edges).
  bool to_root(const std::string& frame, std::string& root, Eigen::Isometry3d& pose) const {
    pose = Eigen::Isometry3d::Identity();
    root = frame;
    for (std::size_t steps = 0; steps <= parent_.size(); ++steps) {
      const auto it = parent_.find(root);
      if (it == parent_.end()) return true;
      pose = it->second.child_in_parent * pose;
      root = it->second.parent;
    }
    return false;
  }

  std::map<std::string, Edge> parent_;
};

}  // namespace workcell

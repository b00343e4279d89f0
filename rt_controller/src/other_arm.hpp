// The other arm of a two-arm cell, seen by this arm's collision filter (chapter 4) as moving
// obstacles: its capsules at the joint angles of its latest CONTROLLER_STATUS, placed in this
// arm's base frame through the cell's FRAMES, each grown by how far the arm can have moved since
// that status was measured and until the next one is due. The filter then keeps this arm away
// from where the other one is or may be by now; the planner keeps planned motions apart (CFS
// against the other arm's plan), this is the reactive layer under lead-through and streaming.
//
// Receive side only (not real time): set_frames() and update() may allocate. The capsules are
// handed to the cycle by the Controller together with the static obstacles.
#pragma once

#include <string>
#include <vector>

#include "workcell/controller_status_t.hpp"
#include "workcell/frame_list_t.hpp"
#include "workcell/core/collision.hpp"
#include "workcell/core/model.hpp"

namespace workcell::rt {

class OtherArm {
 public:
  // Bound of a point's speed per rad/s of a joint: the LR Mate's reach (0.911 m) rounded up, so
  // that sum |qd_i| times it bounds how fast any point of the other arm moves.
  static constexpr double kLeverArm = 1.0;  // m
  // The other arm's statuses come every 10 ms; the capsules must hold until the next one and a
  // late one: they are grown by the motion possible over this much beyond the status's age.
  static constexpr double kLookAhead = 0.02;  // s
  // A status stamped further ahead of this controller's clock is refused (the two share the cell's
  // clock; a few cycles of skew between their threads are normal).
  static constexpr int64_t kFutureMicros = 50000;

  // own_base, other_base: the two robots' base frames on FRAMES (left_base_link, right_base_link);
  // status_channel: the other arm's status channel, for the texts.
  OtherArm(const core::RobotModel& model, std::string own_base, std::string other_base, std::string status_channel);

  // FRAMES: where both bases stand. False and `why` when the list lacks either base or is malformed
  // (the last good placement stays).
  bool set_frames(const frame_list_t& frames, std::string& why);
  // A status of the other arm, `now_utime` this controller's latest cycle time (the cell's clock).
  // False and `why` for one that is malformed (joint count, non-finite joints), not newer than
  // the last, stamped ahead of `now_utime`, or that arrives before FRAMES placed the arm; the
  // capsules then stay as they were.
  bool update(const controller_status_t& status, int64_t now_utime, std::string& why);

  bool placed() const { return placed_; }
  // The other arm's capsules in this arm's base frame (empty before the first update).
  const std::vector<core::Obstacle>& capsules() const { return capsules_; }
  int64_t status_utime() const { return status_utime_; }  // of the capsules' status; 0 = none
  double growth() const { return growth_; }                // m added to each capsule's radius
  const Eigen::Isometry3d& other_in_own() const { return other_in_own_; }
  const std::string& status_channel() const { return status_channel_; }
  // A list in the world frame (OBSTACLES from sim_bridge in a two-arm cell) turned into this arm's
  // base: the world's pose in it.
  const Eigen::Isometry3d& world_in_own() const { return world_in_own_; }

 private:
  const core::RobotModel& model_;
  core::RobotData data_;
  std::string own_base_, other_base_, status_channel_;
  bool placed_ = false;
  Eigen::Isometry3d other_in_own_ = Eigen::Isometry3d::Identity();
  Eigen::Isometry3d world_in_own_ = Eigen::Isometry3d::Identity();
  std::vector<core::Obstacle> capsules_;
  int64_t status_utime_ = 0;
  double growth_ = 0.0;
};

}  // namespace workcell::rt

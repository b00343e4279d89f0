// MODE_STREAM: the reference follows the TELEOP_TARGET stream (thesis §3.4, Fig. 3.14: the
// operator's hand pose, through the analytic IK, to the online trajectory generator).
//
// The receive side (Controller::submit_stream) checks each target and turns a TCP pose into the
// IK solution nearest the published reference, or, out of reach, the one of the nearest reachable
// pose (StreamTarget::reachable, shortfall). This mode reads the latest in CycleInput::stream and
// moves the reference towards its joints through the per-joint speed/acceleration/jerk-limited
// generator (joint_position_otg.hpp), which also brakes for the joint limits (a target beyond one,
// or a jump behind a moving joint, ends at the limit without a clamp). Each cycle, in this order:
// - no target yet: hold (the mode waits for the first one);
// - older than stream_timeout on the cycle's clock: smooth stop and hold, LIMIT_COMMAND_TIMEOUT
//   "stream stale";
// - deadman released: smooth stop and hold, LIMIT_DEADMAN "deadman released";
// - else towards the target; an unreachable one raises LIMIT_UNREACHABLE "target out of reach by
//   N mm: holding at the nearest reachable pose".
// A fresh target after a stop is followed from wherever the generator is (at rest, or still
// braking): the reference never jumps. The chapter-4 collision filter stays on, as in
// lead-through: it receives the generator's TCP twist and, when it acts, its joint velocity
// replaces the generator's (LIMIT_CLEARANCE) and the generator restarts from there.
#pragma once

#include <memory>

#include "joint_position_otg.hpp"
#include "mode.hpp"

namespace workcell::rt {

class StreamMode final : public Mode {
 public:
  struct Params {
    core::VectorJ speed, acceleration, jerk;  // rad/s, rad/s², rad/s³ per joint
    // rad: the generator's position limits (empty: none). Inside the controller's soft limits, so
    // that the reference brakes for them instead of being clamped there from speed.
    core::VectorJ lower, upper;
    double stream_timeout = 0.1;              // s
    bool collision_filter = true;
    CollisionFilter::Params filter;
  };
  // Throws std::invalid_argument for invalid parameters (names the joint and the limit).
  StreamMode(const core::RobotModel& model, const Params& params);

  // Nothing to prepare: the targets come on their own channel.
  std::string prepare(const controller_command_t& command, const core::VectorJ& q_ref, PreparedCommand& out) override;
  void enter(const PreparedCommand& prepared, const CycleInput& in, Reference& ref) noexcept override;
  Status update(const CycleInput& in, Reference& ref) noexcept override;
  void halt() noexcept override { resync_ = true; }
  const char* limit_text() const noexcept override { return text_; }

  const JointPositionOtg& generator() const noexcept { return otg_; }

 private:
  const core::RobotModel& model_;
  Params params_;
  JointPositionOtg otg_;
  std::unique_ptr<CollisionFilter> filter_;
  uint64_t obstacles_version_ = 0;  // of the set the filter holds
  bool resync_ = true;              // restart the generator from the reference at the next update
  char text_[160] = {0};
};

}  // namespace workcell::rt

// MODE_JOINT_TARGET and MODE_JOINT_TRAJECTORY: the reference follows a joint trajectory, sampled
// at the time since the mode was entered.
//
// prepare(): a JOINT_TARGET becomes a two-knot trajectory at rest from q_ref, timed so that no
// joint exceeds joint_speed_fraction of its speed limit (at speed_scale 1); a JOINT_TRAJECTORY is
// checked (shape, finiteness, knot times, every knot within the joint limits, knot 0 within
// start_tolerance of q_ref) and copied into the prepared command's storage.
// update(): the trajectory's position, velocity and acceleration at t; after its end, its last
// knot at rest and ref.done.
#pragma once

#include "mode.hpp"

namespace workcell::rt {

class TrajectoryMode final : public Mode {
 public:
  TrajectoryMode(const core::RobotModel& model, double joint_speed_fraction, double start_tolerance)
      : model_(model), joint_speed_fraction_(joint_speed_fraction), start_tolerance_(start_tolerance) {}

  std::string prepare(const controller_command_t& command, const core::VectorJ& q_ref, PreparedCommand& out) override;
  void enter(const PreparedCommand& prepared, const CycleInput& in, Reference& ref) noexcept override;
  Status update(const CycleInput& in, Reference& ref) noexcept override;

 private:
  const core::RobotModel& model_;
  double joint_speed_fraction_, start_tolerance_;
  const JointTrajectory* trajectory_ = nullptr;
};

}  // namespace workcell::rt

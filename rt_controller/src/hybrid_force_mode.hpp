// MODE_CARTESIAN_PATH and MODE_HYBRID_FORCE: a Cartesian reference along a key-point path (Fig.
// 3.11-3.12) or holding the entry pose, pulled back onto it at pose_gain; in HYBRID_FORCE,
// force control on the chosen tool axes (an admittance: force_gain, or torque_gain on a moment
// axis, times the force error) and
// position control on the others, with the skill model's correction (Fig. 5.6).
//
// prepare(): key points must be finite poses within reach (IK from q_ref); untimed ones are timed
// by the Cartesian speed limits (speed_scale applied); the path starts at q_ref's TCP.
// update(): the desired pose and twist from the path, plus the pull back to it; in HYBRID_FORCE
// the force axes replaced by the admittance (LIMIT_COMMAND_TIMEOUT, and no force, when the F/T
// stream is stale) and the skill model either adding its corrective twist on the position axes
// (wrench -> twist, only as far as the wrench lies where it was demonstrated; without a path it
// moves the held pose itself) or setting tool z's force reference from the TCP's x, y (pose ->
// force); the twist clamped to the Cartesian limits, then damped least squares. ref.done at the
// end of a CARTESIAN_PATH.
#pragma once

#include "mode.hpp"
#include "workcell/core/inverse_kinematics.hpp"

namespace workcell::rt {

class HybridForceMode final : public Mode {
 public:
  struct Params {
    Vector6d twist_limit;       // m/s, rad/s: the reference twist's bound, and untimed paths' speed
    double pose_gain = 20.0;    // 1/s
    double force_gain = 0.001;   // m/(N·s), on the force axes
    double torque_gain = 0.001;  // rad/(N·m·s), on the moment axes
    double skill_filter = 0.0;  // s, low-pass time constant of the wrench the skill model reads
  };
  HybridForceMode(const core::RobotModel& model, const Params& params);

  std::string prepare(const controller_command_t& command, const core::VectorJ& q_ref, PreparedCommand& out) override;
  void enter(const PreparedCommand& prepared, const CycleInput& in, Reference& ref) noexcept override;
  Status update(const CycleInput& in, Reference& ref) noexcept override;

 private:
  const core::RobotModel& model_;
  Params params_;
  // Receive side only (prepare()).
  core::RobotData receive_data_;
  core::AnalyticIk ik_;
  // Cycle side.
  bool hybrid_ = false;
  const CartesianPath* path_ = nullptr;  // nullptr: hold the entry pose
  Eigen::Isometry3d hold_pose_ = Eigen::Isometry3d::Identity();
  Vector6d force_reference_ = Vector6d::Zero();
  bool force_axes_[6] = {false, false, false, false, false, false};
  Vector6d skill_wrench_ = Vector6d::Zero();  // low-passed, tool frame
};

}  // namespace workcell::rt

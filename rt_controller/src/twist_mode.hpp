// MODE_CARTESIAN_VELOCITY and MODE_LEAD_THROUGH: the reference follows a TCP twist.
//
// Cartesian velocity: the streamed twist (speed_scale applied) is the target; each new command
// of the stream renews it (stream()); older than stream_timeout, the target is zero and
// LIMIT_COMMAND_TIMEOUT is raised. Lead-through: the target is the compliance (3.13) on the
// external wrench at the TCP (zero, and LIMIT_COMMAND_TIMEOUT, when the F/T stream is stale).
// Either target passes the velocity/acceleration-limited generator (a stale stream stops
// smoothly), then damped least squares; in lead-through the chapter-4 collision filter then
// replaces the joint velocity (LIMIT_CLEARANCE when it limited it, a stop when infeasible).
#pragma once

#include <memory>

#include "compliance.hpp"
#include "mode.hpp"
#include "safety.hpp"

namespace workcell::rt {

class TwistMode final : public Mode {
 public:
  struct Params {
    Vector6d twist_limit, twist_acceleration;  // m/s, rad/s and /s², for the generator
    double stream_timeout = 0.1;               // s
    Compliance::Params compliance;
    bool collision_filter = true;
    CollisionFilter::Params filter;
  };
  // Throws std::invalid_argument for invalid parameters.
  TwistMode(const core::RobotModel& model, const Params& params);

  std::string prepare(const controller_command_t& command, const core::VectorJ& q_ref, PreparedCommand& out) override;
  void enter(const PreparedCommand& prepared, const CycleInput& in, Reference& ref) noexcept override;
  // A further command of the Cartesian-velocity stream while in the mode: the new target.
  void stream(const PreparedCommand& prepared, int64_t utime) noexcept;
  Status update(const CycleInput& in, Reference& ref) noexcept override;
  void halt() noexcept override { otg_.reset(Vector6d::Zero()); }

 private:
  const core::RobotModel& model_;
  Params params_;
  bool lead_through_ = false;
  Vector6d target_ = Vector6d::Zero();
  StreamWatchdog stream_watchdog_;
  VelocityOtg otg_;
  Compliance compliance_;
  std::unique_ptr<CollisionFilter> filter_;
  uint64_t obstacles_version_ = 0;  // of the set the filter holds
};

}  // namespace workcell::rt

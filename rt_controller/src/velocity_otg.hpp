// Online velocity trajectory generator: follows a streamed velocity target (teleoperation twist,
// MODE_CARTESIAN_VELOCITY) within per-axis velocity and acceleration limits, and brings a motion
// to a smooth stop. One class for the Cartesian twist (6 axes: vx vy vz [m/s], wx wy wz [rad/s])
// and for joint velocities (dof axes, fixed capacity).
//
// The step is synchronised over the axes: the output moves along the straight line from the
// current velocity to the (saturated) target, as fast as the most constrained axis allows. So
// a stop keeps the twist's direction (the TCP decelerates along its path), and a joint stop
// keeps the joint-space direction, rather than each axis stopping on its own.
#pragma once

#include <Eigen/Core>

#include "status.hpp"
#include "workcell/core/model.hpp"

namespace workcell::rt {

using Vector6d = Eigen::Matrix<double, 6, 1>;

template <typename Vector>
class RateLimitedVelocity {
 public:
  // Throws std::invalid_argument unless both limits have the same size (6 for the twist,
  // 1..kMaxDof for joints) and all entries are finite and > 0. Resets the output to zero.
  void configure(const Vector& velocity_limit, const Vector& acceleration_limit);

  // Sets the current output (e.g. the measured velocity when the mode is entered) and clears a
  // pending stop. Entries beyond the velocity limit are kept: update() brings them back within
  // the acceleration limit.
  void reset(const Vector& velocity) noexcept;

  // One cycle of dt seconds towards target (ignored while stopping: then towards zero).
  // The target is scaled down uniformly so that no axis exceeds its velocity limit, then the
  // output moves at most acceleration_limit * dt per axis. velocity = the new output.
  // Returns kOk when the output equals the target, kLimited while saturated or ramping,
  // kBadInput (nothing changed, velocity = current output) on NaN/wrong size target or
  // dt <= 0 — the loop should then stop().
  Status update(const Vector& target_velocity, double dt, Vector& velocity) noexcept;

  // Latches a stop: later update() calls decelerate to zero within the acceleration limit,
  // whatever their target, until reset(). Takes max_i |v_i| / a_i seconds.
  void stop() noexcept { stopping_ = true; }
  bool stopping() const noexcept { return stopping_; }
  bool at_rest() const noexcept { return velocity_.isZero(0.0); }
  double stop_time() const noexcept;  // from the current output, s

  const Vector& velocity() const noexcept { return velocity_; }
  const Vector& velocity_limit() const noexcept { return velocity_limit_; }
  const Vector& acceleration_limit() const noexcept { return acceleration_limit_; }

 private:
  Vector velocity_limit_, acceleration_limit_, velocity_;
  bool stopping_ = false;
  bool configured_ = false;
};

using VelocityOtg = RateLimitedVelocity<Vector6d>;            // Cartesian twist, base frame
using JointVelocityOtg = RateLimitedVelocity<core::VectorJ>;  // joint velocities

extern template class RateLimitedVelocity<Vector6d>;
extern template class RateLimitedVelocity<core::VectorJ>;

}  // namespace workcell::rt

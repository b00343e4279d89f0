// The basic controller of Fig. 2.3: a decentralised PID per joint on the motor-side encoder,
// plus the model feedforward torque (2.3)-(2.4) computed online from the feedback. Joint angles
// come from the motor encoders through the gear ratios (q = q_m / N), as on the real cell.
#pragma once

#include "status.hpp"
#include "workcell/core/model.hpp"

namespace workcell::rt {

struct ServoGains {
  core::VectorJ kp, ki, kd;       // joint side: N·m/rad, N·m/(rad·s), N·m·s/rad
  core::VectorJ integral_limit;   // |Ki ∫e| at most this, N·m at the joint (anti-windup)
};

class Servo {
 public:
  Servo(const core::RobotModel& model, ServoGains gains);

  // Clears the integrators (on servo-on, on mode changes that jump the reference).
  void reset();
  // Integral action off (held at zero): under force control the admittance already integrates
  // the force error, and a second integrator on the position error makes the contact ring.
  void set_integral(bool enabled) noexcept { integral_enabled_ = enabled; if (!enabled) integral_.setZero(); }

  // Motor torques for one cycle. q, qd: measured joint state (from the encoders); the reference
  // q_ref, qd_ref, qdd_ref. f_ext: the wrench the tool exerts on the environment (base frame, at
  // the tool frame) for the J^T f_ext term of (2.4); zero outside force control. No allocation.
  Status update(const core::VectorJ& q, const core::VectorJ& qd, const core::VectorJ& q_ref, const core::VectorJ& qd_ref,
                const core::VectorJ& qdd_ref, const Eigen::Matrix<double, 6, 1>& f_ext, double dt, core::VectorJ& tau_motor) noexcept;

  const core::VectorJ& feedforward() const { return feedforward_; }  // motor side, last cycle

 private:
  const core::RobotModel& model_;
  core::RobotData data_;
  ServoGains gains_;
  core::VectorJ integral_, feedforward_;
  bool integral_enabled_ = true;
};

}  // namespace workcell::rt

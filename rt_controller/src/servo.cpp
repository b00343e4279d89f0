#include "servo.hpp"

#include <algorithm>

#include "workcell/core/dynamics.hpp"

namespace workcell::rt {

Servo::Servo(const core::RobotModel& model, ServoGains gains) : model_(model), data_(model), gains_(std::move(gains)) {
  const int n = model.dof();
  for (const core::VectorJ* v : {&gains_.kp, &gains_.ki, &gains_.kd, &gains_.integral_limit}) {
    if (v->size() != n) throw std::invalid_argument("servo gains: every gain needs " + std::to_string(n) + " entries");
    if (!v->allFinite() || (v->array() < 0).any()) throw std::invalid_argument("servo gains must be finite and non-negative");
  }
  integral_.setZero(n);
  feedforward_.setZero(n);
}

void Servo::reset() { integral_.setZero(); }

Status Servo::update(const core::VectorJ& q, const core::VectorJ& qd, const core::VectorJ& q_ref, const core::VectorJ& qd_ref,
                     const core::VectorJ& qdd_ref, const Eigen::Matrix<double, 6, 1>& f_ext, double dt,
                     core::VectorJ& tau_motor) noexcept {
  const int n = model_.dof();
  if (!q.allFinite() || !qd.allFinite() || !q_ref.allFinite() || !qd_ref.allFinite() || !qdd_ref.allFinite() || !f_ext.allFinite()) {
    return Status::kBadInput;
  }
  // Eq. (2.3)-(2.4): the motor torque the reference motion needs, evaluated at the measured q.
  core::motor_torque(model_, data_, q, qd_ref, qdd_ref, f_ext, feedforward_);
  tau_motor.resize(n);
  for (int i = 0; i < n; ++i) {
    const double e = q_ref[i] - q[i];
    const double limit = gains_.integral_limit[i];
    if (integral_enabled_) integral_[i] = std::clamp(integral_[i] + gains_.ki[i] * e * dt, -limit, limit);
    const double tau_joint = gains_.kp[i] * e + integral_[i] + gains_.kd[i] * (qd_ref[i] - qd[i]);
    tau_motor[i] = feedforward_[i] + tau_joint / model_.drive.gear_ratio[i];
  }
  return Status::kOk;
}

}  // namespace workcell::rt

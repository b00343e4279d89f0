// Compliance control for lead-through (kinesthetic) teaching, thesis 3.3 eqs. (3.10)-(3.13),
// used as a velocity (admittance) law: every cycle the external wrench at the TCP becomes a TCP
// twist x_dot = C F_E (3.12 per unit time) and a joint velocity reference q_dot_r = J^+ x_dot
// (3.13). The thesis's compliance gains are 0.07 m/(N·s) and 0.06 rad/(N·m·s).
//
// Conventions: twist = [v; omega] of the TCP in base axes, wrench = [f; tau] at the TCP in base
// axes, matching frame_jacobian() (rows linear then angular). A wrench measured as "what the tool
// exerts on the sensor" (wrench_t) after external_wrench() points the way the operator pushes, so
// C is positive: the robot yields in the direction it is pushed.
#pragma once

#include "status.hpp"

#include <workcell/core/model.hpp>

#include <Eigen/Geometry>

namespace workcell::rt {

using Vector6 = Eigen::Matrix<double, 6, 1>;

// Moves a wrench measured at the sensor origin (sensor axes) to the TCP point in base axes:
// f = R f_s, tau_tcp = R tau_s + (p_sensor - p_tcp) x f.
Vector6 wrench_at(const Eigen::Isometry3d& sensor_in_base, const Eigen::Vector3d& tcp_in_base,
                  const Vector6& w_sensor) noexcept;

class Compliance {
 public:
  struct Params {
    // Diagonal of C (3.12): three linear [m/(N·s)] then three angular [rad/(N·m·s)]. A zero
    // locks that axis (e.g. translation-only guiding).
    Vector6 compliance = (Vector6() << 0.07, 0.07, 0.07, 0.06, 0.06, 0.06).finished();
    // Deadband on |f| and |tau| so that sensor noise and identification residuals do not make
    // the robot drift. It is a shifted (continuous) deadband: the magnitude |f| - force_deadband
    // is used, direction kept, so the velocity rises from 0 at the threshold instead of jumping.
    double force_deadband = 2.0;   // N
    double torque_deadband = 0.2;  // N·m
    // Saturation of the TCP twist, direction kept.
    double max_linear_speed = 0.25;  // m/s
    double max_angular_speed = 1.0;  // rad/s
    // Variable damping of the pseudo-inverse (Nakamura/Chiaverini): with s the smallest singular
    // value of J, q_dot = J^T (J J^T + l2 I)^-1 x_dot with l2 = 0 for s >= singular_threshold
    // (exact pseudo-inverse, J q_dot = x_dot) and l2 = max_damping_sq (1 - (s/threshold)^2)
    // below it, so |q_dot| / |x_dot| stays <= 1 / (2 sqrt(max_damping_sq)) = 50 at the
    // singularity. Near it J q_dot differs from x_dot (the singular direction is not followed).
    double singular_threshold = 0.05;
    double max_damping_sq = 1e-4;
    // Optional per-joint |q_dot| limits [rad/s]; empty = none. If a joint would exceed its limit,
    // q_dot and twist are scaled down together (the motion keeps its direction).
    core::VectorJ max_joint_velocity;
  };

  // Throws std::invalid_argument naming the parameter that is negative, non-finite or zero.
  explicit Compliance(Params params);

  // J_tcp: 6 x n TCP Jacobian in base axes; wrench_tcp_base: external wrench at the TCP (base
  // axes, gravity and bias removed). Writes twist_lead (6) and qd_ref (n).
  // Returns kOk, kInactive (inside the deadband: both outputs zero), kLimited (speed or joint
  // velocity saturation, or damped near a singularity), or kBadInput (NaN/Inf, n == 0, or
  // max_joint_velocity of the wrong size: outputs untouched).
  Status update(const core::Matrix6J& J_tcp, const Vector6& wrench_tcp_base, Vector6& twist_lead,
                core::VectorJ& qd_ref) noexcept;

  const Params& params() const { return params_; }

 private:
  Params params_;
};

}  // namespace workcell::rt

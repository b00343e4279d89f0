// MODE_LQ_TRACKING: the dynamic imitation scheme of thesis Fig. 3.5 — LQ tracking (3.4)-(3.8) of
// the streamed joint target, plugged into computed torque (3.9).
//
// Per joint the double integrator (3.4)-(3.5), x = [q, qd], u = qdd, A = [1 T; 0 1],
// B = [T^2/2; T], T = sample_time (the 1 ms cycle). Q = diag(position_weight, velocity_weight),
// R = acceleration_weight. The stationary Riccati solution P_s of (3.7) and the gain
// K = (R + B^T P_s B)^-1 B^T P_s A of (3.8) are computed once, at construction
// (kernels::solve_lq); the joints are decoupled, so the thesis's block-diagonal P_s is solved one
// 2 x 2 block per joint. Each cycle u* = -K e, e = x - x_d (3.8).
//
// The desired state x_d comes from the stream (CycleInput::stream): q_d = q + qd * age (the
// target extrapolated by its own velocity over its age on the cycle's clock, at most
// max_extrapolation), clamped limit_margin inside the joint limits (LIMIT_JOINT_POSITION when it
// had to be); qd_d = the target's qd when track_velocity, else 0 as in the thesis's (3.6).
// Extrapolation is off by default: it is exact for a stream whose velocities are (a device's
// jog), but the imitation's predicted velocities are noisy (0.17 / 0.34 rad/s RMS against the
// true J2 / J3 velocity in the emulator), and extrapolating them over the 33 ms between skeleton
// frames made the robot's RMS error 0.024 / 0.053 rad instead of 0.021 / 0.043 rad. With
// qd_d = 0 the law brakes against the target's own motion: a ramp at v lags by (k_v / k_p) v
// (0.067 s * v at the default poles, 67 mrad at 1 rad/s, several times the whole error
// budget of the imitation; 0.047 / 0.107 rad RMS in the emulator's imitation against 0.024 /
// 0.054 with it); with the target's velocity as the desired one a ramp is tracked with no steady
// error (with extrapolation) and a sinusoid of frequency w with an error ~(w / w_n)^2 of its
// amplitude.
// No target yet, a target older than stream_timeout (LIMIT_COMMAND_TIMEOUT), the deadman
// released (LIMIT_DEADMAN) or a malformed target (LIMIT_BAD_COMMAND): x_d = (the current
// reference, 0), so that u = -k_v qd brakes the reference smoothly to rest where it is, and
// holds it there.
//
// The choice made for (3.9), tau = M(q) u* + C(q, qd) qd + G(q): the LQ state is the mode's
// reference (q_ref, qd_ref), moved each cycle by the exact discretisation (3.4) of u*, and
// ref.qdd = u*. The servo (servo.cpp) then computes the motor torque (2.3)-(2.4) of the
// reference acceleration at the measured q — M(q) u* + C(q, qd_ref) qd_ref + G(q), plus the
// drive train's reflected motor inertia and friction, i.e. (3.9) for the indirect drive — and its
// PID on the motor encoders corrects only what the model gets wrong. Why not close the LQ on the
// measured state (CycleInput::q_measured): the LR Mate is not the thesis's direct-drive SCARA.
// Its joints sit behind flexible gears (the emulator's K_J, D_J) that the double integrator does
// not model; fed back through u* they would be a second, model-blind position loop in parallel to
// the servo's, tuned for a rigid plant, exciting the 150-250 Hz gear modes with encoder noise.
// On the reference the model (3.4) is exact, so the LQ's optimality and stability hold exactly,
// the reference is smooth and bounded (u* clamped to acceleration_limit, qd_ref to
// velocity_fraction of the URDF speed limits, LIMIT_JOINT_VELOCITY when that bites) and the
// safety layer sees the same reference it always does. The measured error then is the servo's
// tracking of a smooth reference, which its feedforward keeps small.
//
// Large errors (the stream resuming after a gap, a jump of the target): the position error in the
// law is clamped to k_v * catch_up_speed / k_p, so that the reference closes a gap at
// catch_up_speed relative to the target and then enters the linear region in steady motion, where
// u = 0: no speed is built that the acceleration clamp could not brake, and with damping 1 (the
// default weights) the arrival does not overshoot — the saturated linear law would. The peak
// acceleration of that arrival is 0.37 w_n catch_up_speed (11 rad/s^2 at the defaults, within
// acceleration_limit). With track_velocity false this clamp also caps the reference's speed at
// catch_up_speed (the desired velocity then is 0, so relative is absolute).
//
// enter(), update() and halt() are noexcept and do not allocate; the mode keeps no motion state
// of its own (the reference is its state), so a reference replaced from outside restarts it.
#pragma once

#include "mode.hpp"

namespace workcell::config {
class Section;  // workcell/core/config.hpp (yaml-cpp stays out of this header)
}

namespace workcell::rt {

class LqTrackingMode final : public Mode {
 public:
  struct Params {
    // Per joint, joint_1 first: Q = diag(position_weight, velocity_weight) on the tracking error,
    // R = acceleration_weight on u = qdd. Only the ratios to R matter. In the continuous-time
    // limit (within a few per cent at w_n T = 0.03) the closed loop is s^2 + k_v s + k_p with
    // k_p = w_n^2, w_n = (position_weight / acceleration_weight)^(1/4), and
    // k_v = sqrt(velocity_weight / acceleration_weight + 2 w_n^2): velocity_weight 0 gives damping
    // 0.707, velocity_weight = 2 w_n^2 acceleration_weight gives damping 1 (the default).
    core::VectorJ position_weight, velocity_weight, acceleration_weight;
    core::VectorJ acceleration_limit;  // rad/s^2, |u*| at most
    double velocity_fraction = 0.5;    // (0, 1] of the URDF speed limits, |qd_ref| at most
    double catch_up_speed = 1.0;       // rad/s: how fast a large error closes (see above)
    double sample_time = 1e-3;         // s, T of (3.4): the controller's cycle
    double stream_timeout = 0.1;       // s: an older target is stale (stop and hold)
    double max_extrapolation = 0.0;    // s: q_d = q + qd * min(age, this); 0 = none (see below)
    bool track_velocity = true;        // qd_d = the target's qd (false: 0, the thesis's (3.6))
    double limit_margin = 0.02;        // rad: q_d stays this far inside the joint limits
  };

  // The defaults of config/controller.yaml's lq_tracking section (w_n = 30 rad/s, damping 1).
  static Params defaults(const core::RobotModel& model);
  // Reads the `lq_tracking:` section (every key optional, defaults() otherwise; unknown keys
  // refused); stream_timeout is the controller's. Throws config::ConfigError `file:line: ...`.
  static Params from_config(const config::Section& section, const core::RobotModel& model, double stream_timeout);

  // Solves (3.7) per joint. Throws std::invalid_argument naming the parameter and joint for
  // wrong sizes, non-finite or out-of-range values, or weights without a stabilising solution.
  LqTrackingMode(const core::RobotModel& model, const Params& params);

  std::string prepare(const controller_command_t& command, const core::VectorJ& q_ref, PreparedCommand& out) override;
  void enter(const PreparedCommand& prepared, const CycleInput& in, Reference& ref) noexcept override;
  Status update(const CycleInput& in, Reference& ref) noexcept override;
  // Why this cycle's limit bits were raised ("" when none): the status channel's text.
  const char* limit_text() const noexcept override { return text_; }

  // The gain of (3.8) per joint: u* = -(position_gain e_q + velocity_gain e_qd).
  const core::VectorJ& position_gain() const noexcept { return k_position_; }
  const core::VectorJ& velocity_gain() const noexcept { return k_velocity_; }
  const Params& params() const noexcept { return params_; }

 private:
  const core::RobotModel& model_;
  Params params_;
  core::VectorJ k_position_, k_velocity_;
  core::VectorJ error_limit_;     // rad: k_v catch_up_speed / k_p
  core::VectorJ velocity_limit_;  // rad/s
  core::VectorJ lower_, upper_;   // rad: the joint limits shrunk by limit_margin
  const char* text_ = "";         // a string literal
};

}  // namespace workcell::rt

// Online position generator per joint, limited in speed, acceleration and jerk: the joint
// reference of MODE_STREAM follows a streamed joint target (teleoperation, thesis §3.4: "the robot
// controller generates the real-time motion command through the online trajectory generator").
//
// Two stages per joint, each with a property that holds exactly in discrete time:
// 1. A time-optimal (speed, acceleration)-limited chain p' = p + dt v', v' = v + dt a, |a| <= A,
//    |v| <= V, whose velocity is the braking-distance law: the fastest v' from which braking at A
//    in steps of A dt still stops at or before the target. For a fixed target the state stays
//    brakeable (the next step's braking velocity is at least v' - A dt), so it never passes the
//    target and arrives exactly (the last step lands on it).
// 2. A moving average of the last N positions of stage 1, N = ceil(2 A / (J dt)). The output's
//    velocity and acceleration are averages of stage 1's (so within V and A), and its jerk is
//    (a[k] - a[k-N]) / (N dt), within 2 A / (N dt) <= J. An average of positions that never pass
//    the target never passes it either, and once stage 1 has rested N steps the output is exactly
//    there: the stop is smooth (no jerk beyond J) and ends at rest.
// The price of stage 2 is a delay of about A/J and a rest-to-rest time at most 2 A/J longer than
// the time-optimal jerk-limited profile (which needs A/J more than stage 1 alone).
//
// Position limits (set_position_limits, optional) bound stage 1 as the target does: the target is
// clamped into them, and the velocity towards a limit is at most the braking velocity of the
// distance left, so a target moving beyond a limit or jumping behind a moving joint never takes the
// joint past it (the average of positions within the limits stays within).
//
// Joints are independent (each arrives in its own time). A target that moves is followed (stage 1
// re-plans every step; a target that jumps behind a moving joint is passed once, within the
// limits, as braking allows). stop() brakes every joint to rest at A, smoothed by stage 2.
//
// Real time: update(), reset(), stop() are noexcept and allocation-free; configure() sizes the
// history once.
#pragma once

#include <vector>

#include "status.hpp"
#include "workcell/core/model.hpp"

namespace workcell::rt {

class JointPositionOtg {
 public:
  static constexpr int kMaxWindow = 20000;  // steps of the average (20 s at 1 kHz: far beyond use)

  // Limits per joint (rad/s, rad/s², rad/s³), all finite and > 0, 1..kMaxDof joints, dt > 0.
  // Throws std::invalid_argument naming the joint and the limit. Leaves the generator at rest at 0.
  void configure(const core::VectorJ& speed, const core::VectorJ& acceleration, const core::VectorJ& jerk, double dt);
  // Position limits per joint (rad, lower < upper); none (+-inf) after configure(). Throws
  // std::invalid_argument for wrong sizes, NaN or lower >= upper.
  void set_position_limits(const core::VectorJ& lower, const core::VectorJ& upper);

  // The generator at q moving with qd (acceleration 0): the output's next steps start there
  // without a jump. Clears a stop. Wrong sizes or non-finite entries: ignored.
  void reset(const core::VectorJ& q, const core::VectorJ& qd) noexcept;

  // One period towards `target` (or, while stopping, towards rest). q, qd, qdd: the output (its
  // velocity and acceleration are the finite differences of successive q). kLimited while some
  // joint moves, kOk at rest on the target, kBadInput (output unchanged) for a target of the
  // wrong size or with a non-finite entry.
  Status update(const core::VectorJ& target, core::VectorJ& q, core::VectorJ& qd, core::VectorJ& qdd) noexcept;

  // Latches a stop: later update()s brake to rest whatever their target, until resume() or reset().
  void stop() noexcept { stopping_ = true; }
  void resume() noexcept { stopping_ = false; }
  bool stopping() const noexcept { return stopping_; }
  // Every joint at rest: stage 1 still, and the average settled on it.
  bool at_rest() const noexcept;

  const core::VectorJ& position() const noexcept { return q_; }
  const core::VectorJ& velocity() const noexcept { return qd_; }
  const core::VectorJ& acceleration() const noexcept { return qdd_; }
  int window(int joint) const noexcept { return window_[joint]; }
  const core::VectorJ& speed_limit() const noexcept { return speed_; }
  const core::VectorJ& acceleration_limit() const noexcept { return acceleration_; }
  const core::VectorJ& jerk_limit() const noexcept { return jerk_; }

  // Stage 1's braking-distance law: the largest velocity (>= 0) from which braking in steps of
  // a_step = A dt stops within `distance` (>= 0) of travel, the step itself included:
  // dt (m+1) v - dt a_step m(m+1)/2 <= distance with m = floor(v / a_step).
  static double braking_velocity(double distance, double a_step, double dt) noexcept;

 private:
  int n_ = 0;
  double dt_ = 1e-3;
  core::VectorJ speed_, acceleration_, jerk_, lower_, upper_;
  // Stage 1, per joint.
  core::VectorJ p_, v_;
  // Stage 2: per joint a ring of its last window_[i] stage-1 positions (joint i's at
  // history_[i * stride_ ...]), head_[i] the newest; settled_[i] counts steps stage 1 rested.
  std::vector<double> history_;
  int stride_ = 0;
  int window_[core::kMaxDof] = {};
  int head_[core::kMaxDof] = {};
  int settled_[core::kMaxDof] = {};
  // The output and its previous velocity (for the finite differences).
  core::VectorJ q_, qd_, qdd_;
  bool stopping_ = false;
};

}  // namespace workcell::rt

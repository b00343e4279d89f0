#include "joint_position_otg.hpp"

#include <algorithm>
#include <cmath>
#include <limits>
#include <stdexcept>
#include <string>

namespace workcell::rt {

void JointPositionOtg::configure(const core::VectorJ& speed, const core::VectorJ& acceleration, const core::VectorJ& jerk,
                                 double dt) {
  const int n = static_cast<int>(speed.size());
  if (n < 1 || n > core::kMaxDof || acceleration.size() != n || jerk.size() != n)
    throw std::invalid_argument("joint generator: " + std::to_string(n) + " speed, " + std::to_string(acceleration.size()) +
                                " acceleration and " + std::to_string(jerk.size()) + " jerk limits");
  if (!std::isfinite(dt) || !(dt > 0.0)) throw std::invalid_argument("joint generator: period " + std::to_string(dt) + " s");
  const char* const names[3] = {"speed", "acceleration", "jerk"};
  const core::VectorJ* limits[3] = {&speed, &acceleration, &jerk};
  int longest = 1;
  int window[core::kMaxDof];
  for (int i = 0; i < n; ++i) {
    for (int k = 0; k < 3; ++k) {
      const double x = (*limits[k])[i];
      if (!std::isfinite(x) || !(x > 0.0))
        throw std::invalid_argument("joint generator: " + std::string(names[k]) + " limit of joint " + std::to_string(i) +
                                    " is " + std::to_string(x) + ", must be finite and > 0");
    }
    // The average's length that bounds the jerk: (a[k] - a[k-N]) / (N dt) <= 2 A / (N dt) <= J.
    const double steps = std::ceil(2.0 * acceleration[i] / (jerk[i] * dt) - 1e-9);
    if (steps > kMaxWindow)
      throw std::invalid_argument("joint generator: joint " + std::to_string(i) + "'s jerk limit " + std::to_string(jerk[i]) +
                                  " is too small for its acceleration limit " + std::to_string(acceleration[i]) +
                                  " (2 a / j = " + std::to_string(2.0 * acceleration[i] / jerk[i]) + " s, at most " +
                                  std::to_string(kMaxWindow * dt) + ")");
    window[i] = std::max(1, static_cast<int>(steps));
    longest = std::max(longest, window[i]);
  }
  n_ = n;
  dt_ = dt;
  speed_ = speed;
  acceleration_ = acceleration;
  jerk_ = jerk;
  stride_ = longest;
  history_.assign(static_cast<size_t>(n) * longest, 0.0);
  for (int i = 0; i < n; ++i) window_[i] = window[i];
  const core::VectorJ zero = core::VectorJ::Zero(n);
  p_ = v_ = q_ = qd_ = qdd_ = zero;
  lower_ = core::VectorJ::Constant(n, -std::numeric_limits<double>::infinity());
  upper_ = core::VectorJ::Constant(n, std::numeric_limits<double>::infinity());
  reset(zero, zero);
}

void JointPositionOtg::set_position_limits(const core::VectorJ& lower, const core::VectorJ& upper) {
  if (lower.size() != n_ || upper.size() != n_)
    throw std::invalid_argument("joint generator: " + std::to_string(lower.size()) + " lower and " +
                                std::to_string(upper.size()) + " upper position limits for " + std::to_string(n_) + " joints");
  for (int i = 0; i < n_; ++i)
    if (!(lower[i] < upper[i]))
      throw std::invalid_argument("joint generator: joint " + std::to_string(i) + "'s position limits [" +
                                  std::to_string(lower[i]) + ", " + std::to_string(upper[i]) + "] leave no range");
  lower_ = lower;
  upper_ = upper;
}

void JointPositionOtg::reset(const core::VectorJ& q, const core::VectorJ& qd) noexcept {
  if (n_ == 0 || q.size() != n_ || qd.size() != n_ || !q.allFinite() || !qd.allFinite()) return;
  stopping_ = false;
  for (int i = 0; i < n_; ++i) {
    // A history of steady motion centred on q: its average is q, its velocity qd, its acceleration 0.
    const int N = window_[i];
    double* ring = &history_[static_cast<size_t>(i) * stride_];
    for (int k = 0; k < N; ++k) ring[k] = q[i] + qd[i] * dt_ * (k - 0.5 * (N - 1));
    head_[i] = N - 1;
    p_[i] = ring[N - 1];
    v_[i] = qd[i];
    settled_[i] = qd[i] == 0.0 ? N : 0;
  }
  q_ = q;
  qd_ = qd;
  qdd_.setZero(n_);
}

double JointPositionOtg::braking_velocity(double distance, double a_step, double dt) noexcept {
  if (!(distance > 0.0)) return 0.0;
  // In velocity x steps: from v = m a_step + r (0 <= r < a_step) braking takes m more steps, of
  // v - a_step, ..., v - m a_step; all of them with the step itself travel dt ((m+1) v - a_step m(m+1)/2).
  const double y = distance / dt;
  const double u = a_step;
  double m = std::floor(0.5 * (std::sqrt(1.0 + 8.0 * y / u) - 1.0));
  if (!std::isfinite(m)) return std::numeric_limits<double>::infinity();  // beyond any speed limit
  if (!(m >= 0.0)) m = 0.0;
  // The closed form is off by at most one step from rounding; bounded loops (for m beyond 2^53
  // a step of 1 changes nothing, and such a distance is far beyond any speed limit anyway).
  for (int k = 0; k < 4 && m > 0.0 && u * m * (m + 1.0) * 0.5 > y; ++k) m -= 1.0;
  for (int k = 0; k < 4 && u * (m + 1.0) * (m + 2.0) * 0.5 <= y; ++k) m += 1.0;
  return (y + u * m * (m + 1.0) * 0.5) / (m + 1.0);
}

Status JointPositionOtg::update(const core::VectorJ& target, core::VectorJ& q, core::VectorJ& qd,
                                core::VectorJ& qdd) noexcept {
  q = q_;
  qd = qd_;
  qdd = qdd_;
  if (n_ == 0) return Status::kBadInput;
  if (!stopping_ && (target.size() != n_ || !target.allFinite())) return Status::kBadInput;
  bool moving = false;
  for (int i = 0; i < n_; ++i) {
    // Stage 1: the braking-distance law, then the speed and (first) the acceleration limit.
    const double u = acceleration_[i] * dt_;
    const double goal = stopping_ ? p_[i] : std::clamp(target[i], lower_[i], upper_[i]);
    const double e = goal - p_[i];
    const double want = stopping_ ? 0.0 : std::copysign(braking_velocity(std::abs(e), u, dt_), e);
    // Towards a limit no faster than braking allows (0 beyond it: back inside at once).
    double v = std::clamp(want, -braking_velocity(p_[i] - lower_[i], u, dt_), braking_velocity(upper_[i] - p_[i], u, dt_));
    v = std::clamp(v, -speed_[i], speed_[i]);
    v = std::clamp(v, v_[i] - u, v_[i] + u);
    const double p_before = p_[i];
    // Within one step of the target (the law's m = 0: want = e / dt) the step lands on it exactly.
    if (!stopping_ && v == want && std::abs(want) < u) {
      p_[i] = goal;
    } else {
      p_[i] += dt_ * v;
    }
    v_[i] = v;
    // Stage 2: the average of the last N stage-1 positions, as offsets from the newest (exactly
    // the newest once they are all equal).
    const int N = window_[i];
    double* ring = &history_[static_cast<size_t>(i) * stride_];
    head_[i] = head_[i] + 1 == N ? 0 : head_[i] + 1;
    ring[head_[i]] = p_[i];
    double offsets = 0.0;
    for (int k = 0; k < N; ++k) offsets += ring[k] - p_[i];
    const double out = p_[i] + offsets / N;
    settled_[i] = (v == 0.0 && p_[i] == p_before) ? std::min(settled_[i] + 1, N) : 0;
    const double velocity = (out - q_[i]) / dt_;
    qdd_[i] = (velocity - qd_[i]) / dt_;
    qd_[i] = velocity;
    q_[i] = out;
    moving = moving || settled_[i] < N || p_[i] != goal;
  }
  q = q_;
  qd = qd_;
  qdd = qdd_;
  return moving ? Status::kLimited : Status::kOk;
}

bool JointPositionOtg::at_rest() const noexcept {
  for (int i = 0; i < n_; ++i)
    if (settled_[i] < window_[i]) return false;
  return true;
}

}  // namespace workcell::rt

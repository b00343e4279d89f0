#include "velocity_otg.hpp"

#include <algorithm>
#include <cmath>
#include <stdexcept>
#include <string>

namespace workcell::rt {

template <typename Vector>
void RateLimitedVelocity<Vector>::configure(const Vector& velocity_limit, const Vector& acceleration_limit) {
  const auto n = velocity_limit.size();
  if (n < 1 || n > core::kMaxDof || acceleration_limit.size() != n)
    throw std::invalid_argument("velocity_otg: " + std::to_string(n) + " velocity limits and " +
                                std::to_string(acceleration_limit.size()) + " acceleration limits");
  for (Eigen::Index i = 0; i < n; ++i) {
    if (!std::isfinite(velocity_limit[i]) || !(velocity_limit[i] > 0.0))
      throw std::invalid_argument("velocity_otg: velocity limit of axis " + std::to_string(i) + " is " +
                                  std::to_string(velocity_limit[i]) + ", must be finite and > 0");
    if (!std::isfinite(acceleration_limit[i]) || !(acceleration_limit[i] > 0.0))
      throw std::invalid_argument("velocity_otg: acceleration limit of axis " + std::to_string(i) + " is " +
                                  std::to_string(acceleration_limit[i]) + ", must be finite and > 0");
  }
  velocity_limit_ = velocity_limit;
  acceleration_limit_ = acceleration_limit;
  velocity_ = Vector::Zero(n);
  stopping_ = false;
  configured_ = true;
}

template <typename Vector>
void RateLimitedVelocity<Vector>::reset(const Vector& velocity) noexcept {
  stopping_ = false;
  if (configured_ && velocity.size() == velocity_limit_.size() && velocity.allFinite()) velocity_ = velocity;
}

template <typename Vector>
double RateLimitedVelocity<Vector>::stop_time() const noexcept {
  double t = 0.0;
  for (Eigen::Index i = 0; i < velocity_.size(); ++i)
    t = std::max(t, std::abs(velocity_[i]) / acceleration_limit_[i]);
  return t;
}

template <typename Vector>
Status RateLimitedVelocity<Vector>::update(const Vector& target_velocity, double dt, Vector& velocity) noexcept {
  velocity = velocity_;
  const Eigen::Index n = velocity_limit_.size();
  if (!configured_ || !(dt > 0.0) || !std::isfinite(dt)) return Status::kBadInput;
  Vector target = Vector::Zero(n);
  bool saturated = false;
  if (!stopping_) {
    if (target_velocity.size() != n || !target_velocity.allFinite()) return Status::kBadInput;
    // Uniform scale into the velocity box keeps the commanded direction.
    double scale = 1.0;
    for (Eigen::Index i = 0; i < n; ++i)
      if (std::abs(target_velocity[i]) > velocity_limit_[i])
        scale = std::min(scale, velocity_limit_[i] / std::abs(target_velocity[i]));
    target = scale * target_velocity;
    saturated = scale < 1.0;
  }
  // Largest fraction of the step towards the target that respects every axis' a_max * dt.
  double alpha = 1.0;
  for (Eigen::Index i = 0; i < n; ++i) {
    const double delta = std::abs(target[i] - velocity_[i]);
    const double allowed = acceleration_limit_[i] * dt;
    if (delta > allowed) alpha = std::min(alpha, allowed / delta);
  }
  if (alpha >= 1.0) {
    velocity_ = target;  // exact arrival, so a stop ends at exactly zero
  } else {
    velocity_ += alpha * (target - velocity_);
  }
  velocity = velocity_;
  return (alpha < 1.0 || saturated) ? Status::kLimited : Status::kOk;
}

template class RateLimitedVelocity<Vector6d>;
template class RateLimitedVelocity<core::VectorJ>;

}  // namespace workcell::rt

#include "cartesian_path.hpp"

#include <algorithm>
#include <cmath>
#include <stdexcept>
#include <string>

namespace workcell::rt {
namespace {

[[noreturn]] void fail(const std::string& what) { throw std::invalid_argument("cartesian_path: " + what); }

void check_poses(const std::vector<Eigen::Isometry3d>& poses) {
  const int n = static_cast<int>(poses.size());
  if (n < 1) fail("no key points");
  if (n > CartesianPath::kMaxKeyPoints)
    fail(std::to_string(n) + " key points exceed the capacity of " + std::to_string(CartesianPath::kMaxKeyPoints));
  for (int k = 0; k < n; ++k) {
    if (!poses[k].matrix().allFinite()) fail("key point " + std::to_string(k) + " pose is not finite");
    const Eigen::Matrix3d r = poses[k].linear();
    if ((r.transpose() * r - Eigen::Matrix3d::Identity()).norm() > 1e-6 || r.determinant() < 0.0)
      fail("key point " + std::to_string(k) + " rotation is not orthonormal");
  }
}

// The rotation from a to b as (unit axis in a's frame, angle in [0, pi]).
void relative_rotation(const Eigen::Quaterniond& a, const Eigen::Quaterniond& b, Eigen::Vector3d& axis, double& angle) {
  Eigen::Quaterniond rel = a.conjugate() * b;
  if (rel.w() < 0.0) rel.coeffs() = -rel.coeffs();  // shortest way round
  const double s = rel.vec().norm();
  angle = 2.0 * std::atan2(s, rel.w());
  axis = s > 1e-12 ? Eigen::Vector3d(rel.vec() / s) : Eigen::Vector3d::UnitX();
  if (s <= 1e-12) angle = 0.0;
}

}  // namespace

CartesianPath::CartesianPath() : time_(kMaxKeyPoints, 0.0), pose_(kMaxKeyPoints), segment_(kMaxKeyPoints) {}

void CartesianPath::configure(const std::vector<Eigen::Isometry3d>& poses, const std::vector<double>& times) {
  check_poses(poses);
  const int n = static_cast<int>(poses.size());
  if (static_cast<int>(times.size()) != n)
    fail(std::to_string(times.size()) + " times for " + std::to_string(n) + " key points");
  for (int k = 0; k < n; ++k)
    if (!std::isfinite(times[k])) fail("key point " + std::to_string(k) + " time is not finite");
  if (times[0] != 0.0) fail("key point 0 time " + std::to_string(times[0]) + " s is not 0");
  for (int k = 1; k < n; ++k)
    if (!(times[k] > times[k - 1]))
      fail("key point " + std::to_string(k) + " time " + std::to_string(times[k]) + " s is not after key point " +
           std::to_string(k - 1) + "'s " + std::to_string(times[k - 1]) + " s");

  n_ = n;
  for (int k = 0; k < n; ++k) {
    time_[k] = times[k];
    pose_[k] = poses[k];
  }
  for (int k = 0; k + 1 < n; ++k) {
    Segment& s = segment_[k];
    s.p0 = poses[k].translation();
    s.dp = poses[k + 1].translation() - s.p0;
    s.q0 = Eigen::Quaterniond(poses[k].linear()).normalized();
    const Eigen::Quaterniond q1 = Eigen::Quaterniond(poses[k + 1].linear()).normalized();
    relative_rotation(s.q0, q1, s.axis_local, s.angle);
    // R(s) = R_k Exp(s angle axis): omega_base = R_k axis angle ds/dt.
    s.omega_dir = s.q0 * (s.angle * s.axis_local);
  }
}

std::vector<double> CartesianPath::time_by_speed(const std::vector<Eigen::Isometry3d>& poses, double max_linear_speed,
                                                 double max_angular_speed, double min_segment_time) {
  check_poses(poses);
  if (!(max_linear_speed > 0.0) || !std::isfinite(max_linear_speed))
    fail("max_linear_speed " + std::to_string(max_linear_speed) + " must be finite and > 0");
  if (!(max_angular_speed > 0.0) || !std::isfinite(max_angular_speed))
    fail("max_angular_speed " + std::to_string(max_angular_speed) + " must be finite and > 0");
  if (!(min_segment_time > 0.0) || !std::isfinite(min_segment_time))
    fail("min_segment_time " + std::to_string(min_segment_time) + " must be finite and > 0");
  std::vector<double> times(poses.size(), 0.0);
  for (size_t k = 1; k < poses.size(); ++k) {
    const double length = (poses[k].translation() - poses[k - 1].translation()).norm();
    Eigen::Vector3d axis;
    double angle = 0.0;
    relative_rotation(Eigen::Quaterniond(poses[k - 1].linear()).normalized(),
                      Eigen::Quaterniond(poses[k].linear()).normalized(), axis, angle);
    const double h = std::max({kPeakSpeedFactor * length / max_linear_speed,
                               kPeakSpeedFactor * angle / max_angular_speed, min_segment_time});
    times[k] = times[k - 1] + h;
  }
  return times;
}

void CartesianPath::sample(double t, Eigen::Isometry3d& pose, Vector6d& twist) const noexcept {
  twist.setZero();
  if (n_ == 0) {
    pose.setIdentity();
    return;
  }
  if (!(t > 0.0)) {  // also NaN
    pose = pose_[0];
    return;
  }
  if (t >= duration()) {
    pose = pose_[n_ - 1];
    return;
  }
  const double* end = time_.data() + n_;
  int k = static_cast<int>(std::upper_bound(time_.data(), end, t) - time_.data()) - 1;
  k = std::clamp(k, 0, n_ - 2);
  const double h = time_[k + 1] - time_[k];
  const double tau = std::clamp((t - time_[k]) / h, 0.0, 1.0);
  // Quintic time scaling: s(0) = 0, s(1) = 1, zero ds and d2s at both ends.
  const double tau2 = tau * tau, tau3 = tau2 * tau;
  const double s = tau3 * (10.0 - 15.0 * tau + 6.0 * tau2);
  const double sd = 30.0 * tau2 * (1.0 - tau) * (1.0 - tau) / h;
  const Segment& g = segment_[k];
  pose.setIdentity();
  pose.translation() = g.p0 + s * g.dp;
  pose.linear() = (g.q0 * Eigen::Quaterniond(Eigen::AngleAxisd(s * g.angle, g.axis_local))).toRotationMatrix();
  twist.head<3>() = sd * g.dp;
  twist.tail<3>() = sd * g.omega_dir;
}

}  // namespace workcell::rt

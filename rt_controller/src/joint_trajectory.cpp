#include "joint_trajectory.hpp"

#include <algorithm>
#include <cmath>
#include <cstdarg>
#include <cstdio>
#include <stdexcept>

namespace workcell::rt {
namespace {

[[noreturn]] void fail(const char* fmt, ...) {
  char buf[256];
  va_list args;
  va_start(args, fmt);
  std::vsnprintf(buf, sizeof buf, fmt, args);
  va_end(args);
  throw std::invalid_argument(std::string("trajectory: ") + buf);
}

// Checks one [num_knots][num_joints] array's shape and finiteness.
void check_array(const std::vector<std::vector<double>>& a, const char* name, int knots, int joints) {
  if (static_cast<int>(a.size()) != knots)
    fail("%s has %d rows, expected num_knots = %d", name, static_cast<int>(a.size()), knots);
  for (int k = 0; k < knots; ++k) {
    if (static_cast<int>(a[k].size()) != joints)
      fail("%s of knot %d has %d entries, expected num_joints = %d", name, k,
           static_cast<int>(a[k].size()), joints);
    for (int j = 0; j < joints; ++j)
      if (!std::isfinite(a[k][j])) fail("%s of knot %d joint %d is %g", name, k, j + 1, a[k][j]);
  }
}

}  // namespace

JointTrajectory::JointTrajectory()
    : time_(kMaxKnots, 0.0),
      pos_(static_cast<size_t>(kMaxKnots) * core::kMaxDof, 0.0),
      vel_(static_cast<size_t>(kMaxKnots) * core::kMaxDof, 0.0),
      acc_(static_cast<size_t>(kMaxKnots) * core::kMaxDof, 0.0) {}

void JointTrajectory::configure(const workcell::joint_trajectory_t& msg, int dof) {
  // Validate everything first, so that a rejected message leaves the current trajectory intact.
  if (dof < 1 || dof > core::kMaxDof) fail("dof %d outside 1..%d", dof, core::kMaxDof);
  if (msg.num_joints != dof) fail("num_joints %d does not match the robot's %d joints", msg.num_joints, dof);
  const int n = msg.num_knots;
  if (n < 1) fail("no knots (num_knots = %d)", n);
  if (n > kMaxKnots) fail("%d knots exceed the capacity of %d", n, kMaxKnots);
  if (static_cast<int>(msg.joint_names.size()) != dof)
    fail("%d joint_names for num_joints = %d", static_cast<int>(msg.joint_names.size()), dof);
  if (static_cast<int>(msg.time_from_start.size()) != n)
    fail("time_from_start has %d entries, expected num_knots = %d",
         static_cast<int>(msg.time_from_start.size()), n);
  for (int k = 0; k < n; ++k)
    if (!std::isfinite(msg.time_from_start[k])) fail("knot %d time is %g", k, msg.time_from_start[k]);
  if (msg.time_from_start[0] != 0.0) fail("knot 0 time %g s is not 0", msg.time_from_start[0]);
  for (int k = 1; k < n; ++k)
    if (!(msg.time_from_start[k] > msg.time_from_start[k - 1]))
      fail("knot %d time %g s is not after knot %d's %g s", k, msg.time_from_start[k], k - 1,
           msg.time_from_start[k - 1]);
  check_array(msg.positions, "positions", n, dof);
  check_array(msg.velocities, "velocities", n, dof);

  // Accelerations are optional: empty, all zero or all NaN means "not given" (cubic).
  bool any_finite = false, any_nan = false, any_nonzero = false;
  if (!msg.accelerations.empty()) {
    if (static_cast<int>(msg.accelerations.size()) != n)
      fail("accelerations has %d rows, expected num_knots = %d (or 0)",
           static_cast<int>(msg.accelerations.size()), n);
    for (int k = 0; k < n; ++k) {
      if (static_cast<int>(msg.accelerations[k].size()) != dof)
        fail("accelerations of knot %d has %d entries, expected num_joints = %d", k,
             static_cast<int>(msg.accelerations[k].size()), dof);
      for (int j = 0; j < dof; ++j) {
        const double a = msg.accelerations[k][j];
        if (std::isnan(a)) {
          any_nan = true;
        } else if (!std::isfinite(a)) {
          fail("accelerations of knot %d joint %d is %g", k, j + 1, a);
        } else {
          any_finite = true;
          any_nonzero = any_nonzero || a != 0.0;
        }
      }
    }
    if (any_nan && any_finite) fail("accelerations are partly NaN: give all of them or none");
  }

  dof_ = dof;
  num_knots_ = n;
  interpolation_ = any_nonzero ? Interpolation::kQuintic : Interpolation::kCubic;
  for (int k = 0; k < n; ++k) {
    time_[k] = msg.time_from_start[k];
    double* p = pos_.data() + static_cast<size_t>(k) * core::kMaxDof;
    double* v = vel_.data() + static_cast<size_t>(k) * core::kMaxDof;
    double* a = acc_.data() + static_cast<size_t>(k) * core::kMaxDof;
    for (int j = 0; j < dof; ++j) {
      p[j] = msg.positions[k][j];
      v[j] = msg.velocities[k][j];
      a[j] = any_nonzero ? msg.accelerations[k][j] : 0.0;
    }
  }
}

void JointTrajectory::hold(int knot, core::VectorJ& q, core::VectorJ& qd, core::VectorJ& qdd) const noexcept {
  const double* p = row(pos_, knot);
  q.resize(dof_);
  qd.setZero(dof_);
  qdd.setZero(dof_);
  for (int j = 0; j < dof_; ++j) q[j] = p[j];
}

void JointTrajectory::sample(double t, core::VectorJ& q, core::VectorJ& qd, core::VectorJ& qdd) const noexcept {
  if (num_knots_ == 0) {
    q.resize(0);
    qd.resize(0);
    qdd.resize(0);
    return;
  }
  if (!(t >= 0.0)) return hold(0, q, qd, qdd);  // also catches NaN
  if (t > duration()) return hold(num_knots_ - 1, q, qd, qdd);
  if (num_knots_ == 1) return hold(0, q, qd, qdd);

  // Segment k: time_[k] <= t <= time_[k + 1].
  const double* end = time_.data() + num_knots_;
  int k = static_cast<int>(std::upper_bound(time_.data(), end, t) - time_.data()) - 1;
  k = std::clamp(k, 0, num_knots_ - 2);
  const double h = time_[k + 1] - time_[k];
  const double s = std::clamp((t - time_[k]) / h, 0.0, 1.0);
  const double s2 = s * s, s3 = s2 * s;
  const double* p0 = row(pos_, k);
  const double* p1 = row(pos_, k + 1);
  const double* v0 = row(vel_, k);
  const double* v1 = row(vel_, k + 1);
  q.resize(dof_);
  qd.resize(dof_);
  qdd.resize(dof_);

  if (interpolation_ == Interpolation::kCubic) {
    // Cubic Hermite basis in s = (t - t_k)/h; velocities scaled by h to the unit interval.
    const double h00 = 2 * s3 - 3 * s2 + 1, h10 = s3 - 2 * s2 + s, h01 = -2 * s3 + 3 * s2, h11 = s3 - s2;
    const double d00 = 6 * s2 - 6 * s, d10 = 3 * s2 - 4 * s + 1, d01 = -d00, d11 = 3 * s2 - 2 * s;
    const double a00 = 12 * s - 6, a10 = 6 * s - 4, a01 = -a00, a11 = 6 * s - 2;
    for (int j = 0; j < dof_; ++j) {
      const double m0 = h * v0[j], m1 = h * v1[j];
      q[j] = h00 * p0[j] + h10 * m0 + h01 * p1[j] + h11 * m1;
      qd[j] = (d00 * p0[j] + d10 * m0 + d01 * p1[j] + d11 * m1) / h;
      qdd[j] = (a00 * p0[j] + a10 * m0 + a01 * p1[j] + a11 * m1) / (h * h);
    }
    return;
  }

  // Quintic Hermite: matches position, velocity and acceleration at both knots, so the
  // acceleration feedforward is continuous across knots.
  const double* c0 = row(acc_, k);
  const double* c1 = row(acc_, k + 1);
  const double s4 = s3 * s, s5 = s4 * s;
  // Basis H(s), first and second derivatives in s, for p0, v0, a0, a1, v1, p1.
  const double H0 = 1 - 10 * s3 + 15 * s4 - 6 * s5, H1 = s - 6 * s3 + 8 * s4 - 3 * s5;
  const double H2 = 0.5 * s2 - 1.5 * s3 + 1.5 * s4 - 0.5 * s5, H3 = 0.5 * s3 - s4 + 0.5 * s5;
  const double H4 = -4 * s3 + 7 * s4 - 3 * s5, H5 = 10 * s3 - 15 * s4 + 6 * s5;
  const double D0 = -30 * s2 + 60 * s3 - 30 * s4, D1 = 1 - 18 * s2 + 32 * s3 - 15 * s4;
  const double D2 = s - 4.5 * s2 + 6 * s3 - 2.5 * s4, D3 = 1.5 * s2 - 4 * s3 + 2.5 * s4;
  const double D4 = -12 * s2 + 28 * s3 - 15 * s4, D5 = -D0;
  const double A0 = -60 * s + 180 * s2 - 120 * s3, A1 = -36 * s + 96 * s2 - 60 * s3;
  const double A2 = 1 - 9 * s + 18 * s2 - 10 * s3, A3 = 3 * s - 12 * s2 + 10 * s3;
  const double A4 = -24 * s + 84 * s2 - 60 * s3, A5 = -A0;
  const double hh = h * h;
  for (int j = 0; j < dof_; ++j) {
    const double m0 = h * v0[j], m1 = h * v1[j], b0 = hh * c0[j], b1 = hh * c1[j];
    q[j] = H0 * p0[j] + H1 * m0 + H2 * b0 + H3 * b1 + H4 * m1 + H5 * p1[j];
    qd[j] = (D0 * p0[j] + D1 * m0 + D2 * b0 + D3 * b1 + D4 * m1 + D5 * p1[j]) / h;
    qdd[j] = (A0 * p0[j] + A1 * m0 + A2 * b0 + A3 * b1 + A4 * m1 + A5 * p1[j]) / hh;
  }
}

}  // namespace workcell::rt

// Joint-space trajectory reference for MODE_JOINT_TRAJECTORY: the knots of a joint_trajectory_t,
// interpolated per segment (quintic Hermite when accelerations are given, else cubic Hermite).
//
// Storage for kMaxKnots knots is allocated once, in the constructor; configure() only copies into
// it, so a trajectory can be swapped in outside the servo cycle without touching the heap, and
// sample() is real-time safe (noexcept, no allocation, O(log n) segment search).
#pragma once

#include <vector>

#include "workcell/core/model.hpp"
#include "workcell/joint_trajectory_t.hpp"

namespace workcell::rt {

class JointTrajectory {
 public:
  static constexpr int kMaxKnots = 4096;

  enum class Interpolation { kCubic, kQuintic };

  JointTrajectory();  // allocates the kMaxKnots storage (the only allocation)

  // Validates and copies msg. Throws std::invalid_argument naming what was wrong (and leaves the
  // previous trajectory in place): num_joints != dof, array sizes, non-finite values, times not
  // strictly increasing from exactly 0, no knots, more than kMaxKnots knots. Accelerations
  // select the interpolation: all finite and not all zero -> quintic; all zero, all NaN or the
  // array empty -> cubic; some finite and some NaN -> rejected. utime is not interpreted here
  // (the loop maps wall time to t).
  void configure(const workcell::joint_trajectory_t& msg, int dof);

  // Reference at t seconds from knot 0. Before 0 (or t NaN): knot 0 with zero velocity and
  // acceleration; after duration(): holds the last knot, zero velocity and acceleration.
  // Precondition: configured() (otherwise q, qd, qdd are set to size 0).
  void sample(double t, core::VectorJ& q, core::VectorJ& qd, core::VectorJ& qdd) const noexcept;

  double duration() const noexcept { return num_knots_ > 0 ? time_[num_knots_ - 1] : 0.0; }
  bool configured() const noexcept { return num_knots_ > 0; }
  int num_knots() const noexcept { return num_knots_; }
  int dof() const noexcept { return dof_; }
  Interpolation interpolation() const noexcept { return interpolation_; }

 private:
  const double* row(const std::vector<double>& a, int knot) const noexcept {
    return a.data() + static_cast<size_t>(knot) * core::kMaxDof;
  }
  void hold(int knot, core::VectorJ& q, core::VectorJ& qd, core::VectorJ& qdd) const noexcept;

  int dof_ = 0;
  int num_knots_ = 0;
  Interpolation interpolation_ = Interpolation::kCubic;
  std::vector<double> time_;                 // kMaxKnots
  std::vector<double> pos_, vel_, acc_;      // kMaxKnots x kMaxDof, row per knot
};

}  // namespace workcell::rt

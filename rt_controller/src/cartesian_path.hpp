// Key-point path reproduction (thesis §3.3, Fig. 3.11–3.12): the TCP moves on straight line
// segments between recorded key poses, orientation by slerp, with a quintic time scaling per
// segment (zero velocity and acceleration at both ends), so the arm comes to rest at every key
// point as in Fig. 3.12. Storage for kMaxKeyPoints is allocated once in the constructor;
// sample() is real-time safe.
#pragma once

#include <Eigen/Geometry>

#include <vector>

#include "workcell/core/model.hpp"

namespace workcell::rt {

using Vector6d = Eigen::Matrix<double, 6, 1>;

class CartesianPath {
 public:
  static constexpr int kMaxKeyPoints = 1024;
  // Peak of ds/dtau and |d2s/dtau2| of the quintic s(tau) = 10 tau^3 - 15 tau^4 + 6 tau^5:
  // a segment of length L and duration h peaks at 1.875 L / h, at mid-segment.
  static constexpr double kPeakSpeedFactor = 1.875;
  static constexpr double kPeakAccelerationFactor = 5.773502691896258;  // 10 / sqrt(3)

  CartesianPath();  // allocates the kMaxKeyPoints storage (the only allocation)

  // Key poses (base_link <- TCP) reached at times (s). Throws std::invalid_argument naming the
  // key point: sizes differ, no key point, more than kMaxKeyPoints, non-finite or non-rigid
  // pose, times not strictly increasing from exactly 0. Leaves the previous path on failure.
  // The loop puts the current TCP pose first at time 0 (controller_command_t.path_time counts
  // from the command's start).
  void configure(const std::vector<Eigen::Isometry3d>& poses, const std::vector<double>& times);

  // Times for key points when the command gives none (path_time all 0): each segment lasts just
  // long enough that its peak linear speed stays within max_linear_speed (m/s) and its peak
  // angular speed within max_angular_speed (rad/s), and at least min_segment_time (s).
  // Returns times starting at 0 (allocates: call outside the cycle). Throws like configure().
  static std::vector<double> time_by_speed(const std::vector<Eigen::Isometry3d>& poses, double max_linear_speed,
                                           double max_angular_speed, double min_segment_time = 0.01);

  // TCP pose and twist [v; omega] (base frame) at t s. Before 0 / NaN: the first key point;
  // after duration(): holds the last one; twist 0 at both. Precondition: configured()
  // (otherwise identity pose, zero twist).
  void sample(double t, Eigen::Isometry3d& pose, Vector6d& twist) const noexcept;

  double duration() const noexcept { return n_ > 0 ? time_[n_ - 1] : 0.0; }
  bool configured() const noexcept { return n_ > 0; }
  int num_key_points() const noexcept { return n_; }

 private:
  struct Segment {
    Eigen::Vector3d p0, dp;     // start position, displacement to the next key point
    Eigen::Quaterniond q0;      // start orientation
    Eigen::Vector3d axis_local; // unit rotation axis in the start frame (any unit vector if angle 0)
    double angle;               // rotation to the next key point, [0, pi]
    Eigen::Vector3d omega_dir;  // angle * axis in base coordinates: omega = ds/dt * omega_dir
  };

  int n_ = 0;
  std::vector<double> time_;
  std::vector<Eigen::Isometry3d, Eigen::aligned_allocator<Eigen::Isometry3d>> pose_;
  std::vector<Segment, Eigen::aligned_allocator<Segment>> segment_;
};

}  // namespace workcell::rt

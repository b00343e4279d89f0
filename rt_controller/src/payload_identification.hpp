// F/T sensor identification (thesis 3.3, "External Force Sensor Identification"): from the
// averaged, contact-free wrenches measured in several orientations, estimate the payload weight
// f_P, its centre of mass r_P and the sensor biases f_B, tau_B, so that the external wrench of
// (3.14) can be recovered every cycle with external_wrench().
//
// Conventions: a wrench is [f; tau] (N, N·m), "the wrench the tool exerts on the sensor", in the
// sensor frame, torque about the sensor origin (lcmtypes/wrench_t.lcm). R (= R_ee in the thesis)
// is the orientation of the sensor frame in the base frame, so R^T maps base vectors into the
// sensor frame. The payload force f_P is constant in the base frame: m * g (pointing down).
#pragma once

#include <Eigen/Core>

#include <string>
#include <vector>

namespace workcell::rt {

using Wrench = Eigen::Matrix<double, 6, 1>;

struct PayloadEstimate {
  Eigen::Vector3d gravity_force = Eigen::Vector3d::Zero();  // f_P, base frame, N
  double mass = 0.0;                                        // |f_P| / g, kg
  Eigen::Vector3d com = Eigen::Vector3d::Zero();            // r_P, sensor frame, m
  Eigen::Vector3d force_bias = Eigen::Vector3d::Zero();     // f_B, sensor frame, N
  Eigen::Vector3d torque_bias = Eigen::Vector3d::Zero();    // tau_B, sensor frame, N·m
  // Root mean square over the poses of |residual| (norm of the 3-vector per pose): what is left
  // of the identification wrenches after compensation (Fig. 3.10, blue line).
  double force_residual_rms = 0.0;   // N
  double torque_residual_rms = 0.0;  // N·m
  int poses = 0;                     // number of poses the estimate was identified from
};

// Least squares (3.16)-(3.17) for f_P, f_B, then (3.19)-(3.20) for r_P, tau_B with the estimated
// f_P rotated into each pose's sensor frame. `gravity` (m/s², magnitude) only converts f_P into
// mass. Throws std::invalid_argument for fewer than 3 poses, mismatched sizes, non-finite values,
// rotations that are not rotations, or poses too alike to separate a quantity (the message says
// which one and along which direction).
PayloadEstimate identify_payload(const std::vector<Eigen::Matrix3d>& sensor_rotations,
                                 const std::vector<Wrench>& wrenches, double gravity = 9.81);

// F_E = F - F_P - F_B (3.14, noise neglected), sensor frame, torque about the sensor origin:
// f_P seen from the sensor is R^T f_P and acts at r_P, so its torque is r_P x (R^T f_P).
Wrench external_wrench(const PayloadEstimate& est, const Eigen::Matrix3d& R,
                       const Wrench& measured) noexcept;

// A small YAML file (every field of PayloadEstimate). save_payload throws std::runtime_error if
// the file cannot be written; load_payload reads through workcell::config and throws its
// ConfigError (a std::runtime_error) `file:line: field 'a': what` for a missing, malformed or
// unknown field.
void save_payload(const std::string& path, const PayloadEstimate& est);
PayloadEstimate load_payload(const std::string& path);

}  // namespace workcell::rt

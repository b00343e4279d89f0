// The Pinocchio side of bench_core: the same operations as workcell_core, computed with Pinocchio
// on the same URDF. This header carries no Eigen or Pinocchio type, so that Pinocchio's headers
// (and whatever Eigen it wants) stay inside pinocchio_reference.cpp; bench_core.cpp, compiled
// against workcell_core's Eigen, talks to it through plain double arrays (column-major).
#pragma once

#include <memory>
#include <string>

namespace workcell_bench {

class PinocchioReference {
 public:
  // Builds the model from the URDF (fixed base) and looks up `frame` (the tool frame).
  // Throws std::runtime_error when the file or the frame is missing.
  PinocchioReference(const std::string& urdf_path, const std::string& frame);
  ~PinocchioReference();
  PinocchioReference(const PinocchioReference&) = delete;
  PinocchioReference& operator=(const PinocchioReference&) = delete;

  int nv() const;
  const char* version() const;

  // Joint limits of the URDF, nv entries each.
  void limits(double* lower, double* upper) const;

  // FK + tool pose: forwardKinematics, updateFramePlacement. T: 4x4 pose in the base frame.
  void fk_pose(const double* q, double* T);

  // FK + full frame Jacobian of the tool frame: computeJointJacobians, updateFramePlacement,
  // getFrameJacobian(LOCAL_WORLD_ALIGNED). T: 4x4 pose in the base frame; J: 6 x nv, rows
  // [linear; angular], both in base-frame axes (the convention of workcell's frame_jacobian).
  void fk_jacobian(const double* q, double* T, double* J);

  // The same through computeFrameJacobian (which runs forward kinematics for the frame's chain
  // only) plus the frame pose: the cheapest Pinocchio route to the same output.
  void fk_jacobian_chain(const double* q, double* T, double* J);

  // Inverse dynamics by RNEA: tau = M qdd + C qd + G (nv entries each).
  void rnea(const double* q, const double* qd, const double* qdd, double* tau);

  // Generalized gravity G(q).
  void gravity(const double* q, double* g);

  // M(q) by CRBA, made symmetric (Pinocchio fills the upper triangle only; workcell's
  // mass_matrix returns the full matrix, so the copy to the lower triangle is part of the call).
  void crba(const double* q, double* M);

  // Iterative IK written with Pinocchio's API (Pinocchio has no analytic IK): Newton steps with
  // damped least squares on err = log6(oMf^-1 * target), its Jacobian Jlog6 * Ad * J_local, from
  // q_seed, until |err| < tolerance or max_iterations. target: 4x4 column-major. Writes q;
  // returns the iterations used, or -1 when it did not converge.
  int ik_dls(const double* target, const double* q_seed, double* q, int max_iterations,
             double tolerance, double damping);

 private:
  struct Impl;
  std::unique_ptr<Impl> impl_;
};

}  // namespace workcell_bench

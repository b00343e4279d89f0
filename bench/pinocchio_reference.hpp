// The Pinocchio side of bench_core: the same operations as workcell_core, computed with Pinocchio
// on the same robot. This header carries no Eigen or Pinocchio type, so that Pinocchio's headers
// (and whatever Eigen it wants) stay inside pinocchio_reference.cpp; bench_core.cpp, compiled
// against workcell_core's Eigen, talks to it through plain double arrays (column-major).
//
// The Pinocchio model is built programmatically from workcell's model (ArmDescription), not by
// Pinocchio's URDF parser: the parser brings urdfdom and the pin wheel's own tinyxml2 (another
// soname than the system's, which workcell_core links), and two tinyxml2 ABIs in one executable
// would interpose each other's symbols. bench_core's agreement check (pose, Jacobian, torques,
// M, G) is the proof that the two models are the same.
#pragma once

#include <memory>
#include <string>
#include <vector>

namespace workcell_bench {

// A fixed-base serial arm of revolute joints, as plain numbers (matrices column-major).
struct ArmDescription {
  struct Joint {  // joint i moves link i+1 relative to link i (link 0: the base)
    std::string name;
    double origin_rotation[9];     // joint frame at q = 0 in the parent link frame
    double origin_translation[3];
    double axis[3];                // unit vector in the joint frame
    double lower, upper;           // position limits, rad
    double velocity_limit, effort_limit;
  };
  struct Link {  // rigid-body inertia in the link frame (fixed children merged in)
    std::string name;
    double mass;
    double com[3];
    double rotational[9];  // about the centre of mass
  };
  struct Frame {  // a frame fixed to a link
    std::string name;
    int link;
    double placement[16];  // 4x4 in the link frame
  };
  std::vector<Joint> joints;  // dof entries, base to tip
  std::vector<Link> links;    // dof + 1 entries; links[0] is the base (it never moves)
  std::vector<Frame> frames;
  double gravity[3];          // base frame, m/s^2
};

class PinocchioReference {
 public:
  // Builds the model from `arm` and looks up `frame` (the tool frame) among arm.frames. Joints
  // whose axis is +x, +y or +z become JointModelRX/RY/RZ, any other axis (-y, -x here)
  // JointModelRevoluteUnaligned: the joint types Pinocchio's URDF parser picks for the same axes.
  // Throws std::runtime_error when the frame is missing.
  PinocchioReference(const ArmDescription& arm, const std::string& frame);
  ~PinocchioReference();
  PinocchioReference(const PinocchioReference&) = delete;
  PinocchioReference& operator=(const PinocchioReference&) = delete;

  int nv() const;
  const char* version() const;
  // Joint types, comma-separated (e.g. "JointModelRZ, JointModelRY, JointModelRevoluteUnaligned, ...").
  std::string joint_types() const;

  // Joint limits of the model, nv entries each.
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

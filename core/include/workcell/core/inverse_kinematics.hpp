// Analytic inverse kinematics of a six-axis arm with a shoulder offset and a spherical wrist
// (the LR Mate 200iD family), with damped-least-squares refinement.
#pragma once

#include <vector>

#include "workcell/core/model.hpp"

namespace workcell::core {

struct IkSolution {
  VectorJ q;
  bool front = true;      // shoulder: wrist centre in front of joint 1 (not reached over the back)
  bool elbow_up = true;
  bool wrist_flip = false;  // sign of joint 5
};

// The arm's geometry as IK sees it, read from the model; throws ModelError when the model is not
// of this family (axes and offsets are checked at construction).
class AnalyticIk {
 public:
  // Keeps a reference to `model`, which must outlive the solver.
  explicit AnalyticIk(const RobotModel& model);

  // All solutions within the joint limits (including the 2*pi turns of joints 4 and 6 that fit)
  // placing model.tool_frame at `target` (base frame). Empty when the pose is out of reach.
  std::vector<IkSolution> solve_all(const Eigen::Isometry3d& target) const;

  // The solution nearest (in weighted joint distance) to `seed`; false when there is none.
  bool solve_nearest(const Eigen::Isometry3d& target, const ConstVectorRef& seed, VectorJ& q) const;

  // Newton iterations with damped least squares on the 6-D pose error of the tool frame, from q.
  // Returns the final error norm (position m + orientation rad).
  double refine(const Eigen::Isometry3d& target, VectorJ& q, int max_iterations = 20,
                double damping = 1e-6) const;

 private:
  const RobotModel& model_;
  Eigen::Isometry3d flange_to_tool_;  // tool frame in the last link frame
  // Geometry (metres) and axis signs; see the derivation in inverse_kinematics.cpp.
  double d1_, a1_, a2_, a3_, d4_, d6_;
  std::array<double, 6> sign_;
};

}  // namespace workcell::core

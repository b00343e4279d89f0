// Analytic inverse kinematics of a six-axis arm with a shoulder offset and a spherical wrist
// (the LR Mate 200iD family), with damped-least-squares refinement.
#pragma once

#include <array>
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
//
// The solver itself is immutable: one can serve several threads. The overloads taking a RobotData
// use it (and an output vector whose capacity they reuse) as their workspace instead of
// constructing one, so that a caller owning both does not allocate; each thread needs its own.
class AnalyticIk {
 public:
  // Keeps a reference to `model`, which must outlive the solver.
  explicit AnalyticIk(const RobotModel& model);

  // All solutions within the joint limits (including the 2*pi turns of joints 4 and 6 that fit)
  // placing model.tool_frame at `target` (base frame). Empty when the pose is out of reach.
  // Each analytic branch is checked by forward kinematics once (a 2*pi turn does not change the
  // pose) and polished by Newton steps (refine) when its pose error is above 1e-13.
  std::vector<IkSolution> solve_all(const Eigen::Isometry3d& target) const;
  // The same into `out` (cleared first), with `data` (a workspace of this model) as scratch.
  void solve_all(const Eigen::Isometry3d& target, RobotData& data, std::vector<IkSolution>& out) const;

  // The solution nearest (in joint distance, the Euclidean norm of q - seed) to `seed`; false when
  // there is none. Only the chosen solution is checked and polished, as in solve_all.
  bool solve_nearest(const Eigen::Isometry3d& target, const ConstVectorRef& seed, VectorJ& q) const;
  bool solve_nearest(const Eigen::Isometry3d& target, const ConstVectorRef& seed, RobotData& data,
                     VectorJ& q) const;

  // Newton iterations with damped least squares on the 6-D pose error of the tool frame, from q,
  // until the error norm is below `tolerance` or after max_iterations steps. Returns the final
  // error norm (position m + orientation rad). The first overload uses its own workspace.
  double refine(const Eigen::Isometry3d& target, VectorJ& q, int max_iterations = 20,
                double damping = 1e-6) const;
  double refine(const Eigen::Isometry3d& target, VectorJ& q, RobotData& data, int max_iterations = 20,
                double damping = 1e-6, double tolerance = 1e-14) const;

 private:
  // The analytic solutions (at most 2 shoulders x 2 elbows x 2 wrists), each joint wrapped to
  // (-pi, pi], before refinement and 2*pi turns; returns how many were written.
  int branches(const Eigen::Isometry3d& target, std::array<IkSolution, 8>& out) const;

  const RobotModel& model_;
  Eigen::Isometry3d flange_to_tool_;  // tool frame in the last link frame
  // Geometry (metres) and axis signs; see the derivation in inverse_kinematics.cpp.
  double d1_, a1_, a2_, a3_, d4_, d6_;
  std::array<double, 6> sign_;
  VectorJ lower_, upper_;  // joint limits, rad
};

}  // namespace workcell::core

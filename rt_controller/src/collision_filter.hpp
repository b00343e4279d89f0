// Chapter-4 collision filter: lead-through joint velocity that does not drive any robot capsule
// towards an obstacle (thesis §4.3, eqs. (4.4)–(4.13)).
//
// Each cycle, for every (robot capsule, obstacle) pair closer than d0, the control point is the
// point on the capsule's axis closest to the obstacle and u_rep the unit normal from the obstacle
// towards it. The relaxed filter (4.11) solves
//     min ‖ẋ_lead − J q̇‖²   s.t.   u_repᵀ J_rep q̇ ≥ 0  for every such pair,
// exactly (dual active set, Goldfarb–Idnani), and composes (4.12)
//     q̇_cmd = λ(d_min) q̇* + (1 − λ(d_min)) q̇_lead,   q̇_lead = J† ẋ_lead.
// With Params::relaxed = false it is the classic equality version (4.9)–(4.10) at the closest pair.
//
// Trigger conditions (§4.4, "Results"): the filter acts only when (1) an obstacle is closer than
// the margin d0 and (2) the lead velocity moves a control point towards it. The text prints (2) as
// "the projection between the lead through velocity command with the repulsive direction is
// non-negative", which with u_rep pointing away from the obstacle would trigger exactly when the
// operator already moves away; the next sentence ("not activated because the operator's lead through
// velocity would not collide") fixes the meaning: projection onto the direction *towards* the
// obstacle non-negative, i.e. u_repᵀ J_rep q̇_lead < 0 here (= 0 is the boundary, and there q̇_lead
// already satisfies (4.11b), so the output equals the input either way). When no pair meets both,
// q̇_lead is feasible for (4.11), hence its optimum, and update() returns it with Status::kInactive.
//
// Real time: update() and set_obstacles() are noexcept and allocation-free; all storage is sized in
// the constructor.
#pragma once

#include <Eigen/Cholesky>
#include <Eigen/Core>

#include <limits>
#include <vector>

#include "status.hpp"
#include "workcell/core/collision.hpp"
#include "workcell/core/model.hpp"

namespace workcell::rt {

using core::VectorJ;

struct FilterReport {
  double min_distance = std::numeric_limits<double>::infinity();  // closest capsule-obstacle distance, m (+inf without obstacles)
  int closest_capsule = -1;   // index into model.collision
  int closest_obstacle = -1;  // index into the set_obstacles() array
  int constraints = 0;        // pairs closer than d0 (rows of (4.11b) this cycle)
  int active_constraints = 0; // constraints active at the optimum (equality version: 1 when acting)
  double lambda = 0.0;        // (4.13) at min_distance
  bool active = false;        // both trigger conditions met: the output differs from q̇_lead
  double velocity_difference = 0.0;  // ‖J (q̇_cmd − q̇_lead)‖, the ΔV of §4.4 (twist norm)
  double damping = 0.0;       // μ² of the damped pseudo-inverse (0 away from singularities)
  int dropped_obstacles = 0;  // obstacles the last set_obstacles() could not keep
  int iterations = 0;         // active-set iterations of the QP
  VectorJ qd_lead;            // J† ẋ_lead
  VectorJ qd_opt;             // q̇* of (4.11) (or (4.10)); equals qd_lead when inactive
};

class CollisionFilter {
 public:
  struct Params {
    double alpha = 6.0;   // shaping factor of (4.13), §4.4
    double d0 = 0.15;     // safety margin, m, §4.4
    bool relaxed = true;  // true: inequality (4.11); false: classic equality (4.9)–(4.10)
    int max_obstacles = 16;
    double repulsive_speed = 0.1;  // m/s, |v_rep| for the equality version
    // Damped least squares near singularities: μ² = max_damping² (1 − (σ_min/singular_value)²)
    // when the smallest singular value σ_min of J is below singular_value, else 0.
    double singular_value = 0.02;
    double max_damping = 0.05;
    int max_iterations = 100;  // QP safety cap; the active-set method terminates long before
  };

  // Throws std::invalid_argument for bad parameters (not real-time: call at configure time).
  CollisionFilter(const core::RobotModel& model, const Params& params);
  explicit CollisionFilter(const core::RobotModel& model) : CollisionFilter(model, Params{}) {}

  // Copies up to max_obstacles obstacles into preallocated storage; invalid ones (non-finite pose,
  // non-positive size) are skipped. Returns the number kept; the rest are counted in
  // dropped_obstacles() and every later FilterReport. count <= 0 clears the scene.
  int set_obstacles(const core::Obstacle* obstacles, int count) noexcept;
  int obstacle_count() const { return n_obstacles_; }
  int dropped_obstacles() const { return dropped_; }

  // data: after core::forward_kinematics() at the current q. x_lead: lead-through TCP twist
  // [v; ω] in the base frame. tcp_frame: index into model.frames of the point x_lead refers to.
  // Returns kBadInput (qd_cmd untouched) for a non-finite twist or configuration or a bad frame;
  // kInactive with qd_cmd = q̇_lead when the trigger conditions are not met; kLimited with the
  // filtered command otherwise; kInfeasible with qd_cmd = 0 if the QP fails numerically (the
  // caller must stop).
  Status update(const core::RobotData& data, const Eigen::Matrix<double, 6, 1>& x_lead,
                int tcp_frame, VectorJ& qd_cmd, FilterReport& report) noexcept;

  // (4.13) as Fig. 4.5 draws it: 1 at d = 0, ~0.5 at d0/2, ~0 at d0; clamped to [0, 1].
  static double lambda(double distance, double alpha, double d0) noexcept;

  const Params& params() const { return params_; }

 private:
  using MatrixJ = core::MatrixJ;
  using Matrix6J = core::Matrix6J;

  void compute_lead(const Eigen::Matrix<double, 6, 1>& x_lead, FilterReport& report) noexcept;
  // Dual active-set QP over rows [0, m) of constraints_; result in qd_opt_. false on failure.
  bool solve_relaxed(int m, int& iterations, int& n_active) noexcept;
  void solve_equality(const core::RobotData& data, const Eigen::Matrix<double, 6, 1>& x_lead) noexcept;

  const core::RobotModel& model_;
  Params params_;
  int dof_;

  std::vector<core::Obstacle> obstacles_;
  int n_obstacles_ = 0;
  int dropped_ = 0;

  std::vector<VectorJ> constraints_;  // per pair: (u_repᵀ J_rep)ᵀ, normalised, dof entries
  Matrix6J pair_jacobian_;  // scratch for point_jacobian
  Matrix6J tcp_jacobian_;

  MatrixJ hessian_;  // JᵀJ + μ² I, the (4.11a) objective (damped near singularities)
  VectorJ gradient_;  // Jᵀ ẋ_lead
  Eigen::LLT<MatrixJ> hessian_llt_;
  Eigen::LLT<MatrixJ> schur_llt_;
  VectorJ qd_lead_, qd_opt_;

  // Active set of the QP: constraint indices and multipliers.
  int active_[core::kMaxDof] = {};
  double multiplier_[core::kMaxDof] = {};
  MatrixJ active_normals_, hinv_normals_, schur_;

  // Equality version: the closest pair's control point and normal.
  Eigen::Vector3d closest_point_ = Eigen::Vector3d::Zero();
  Eigen::Vector3d closest_normal_ = Eigen::Vector3d::UnitZ();
  int closest_link_ = 0;
};

}  // namespace workcell::rt

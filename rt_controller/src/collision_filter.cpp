#include "collision_filter.hpp"

#include <Eigen/Eigenvalues>
#include <Eigen/SVD>

#include <algorithm>
#include <cmath>
#include <limits>
#include <stdexcept>

#include "workcell/core/kinematics.hpp"

namespace workcell::rt {

namespace {

constexpr double kFeasibilityTol = 1e-12;  // on normalised rows, rad/s-scaled
constexpr double kRowNormMin = 1e-9;       // a pair whose row is ~0 cannot be moved by any q̇

bool finite_positive(double v) { return std::isfinite(v) && v > 0.0; }

// The same checks as core::check_obstacle, without throwing (set_obstacles runs in the loop).
bool obstacle_ok(const core::Obstacle& o) {
  if (!o.pose.translation().allFinite()) return false;
  const Eigen::Matrix3d r = o.pose.linear();
  if (!r.allFinite() || !((r.transpose() * r - Eigen::Matrix3d::Identity()).norm() < 1e-6) ||
      !(r.determinant() > 0.0)) {
    return false;
  }
  switch (o.type) {
    case core::ShapeType::kSphere: return finite_positive(o.radius);
    case core::ShapeType::kCapsule:
      return finite_positive(o.radius) && std::isfinite(o.half_length) && o.half_length >= 0.0;
    case core::ShapeType::kBox:
      return finite_positive(o.half_extents.x()) && finite_positive(o.half_extents.y()) &&
             finite_positive(o.half_extents.z());
    case core::ShapeType::kPlane: return true;
  }
  return false;
}

// Moore–Penrose pseudo-inverse by SVD; fixed-capacity types keep it off the heap.
template <typename Plain, typename Out>
void pseudo_inverse(const Plain& a, Out& p) {
  Eigen::JacobiSVD<Plain> svd(a, Eigen::ComputeFullU | Eigen::ComputeFullV);
  const auto& s = svd.singularValues();
  p.setZero(a.cols(), a.rows());
  if (s.size() == 0) return;
  const double tol = 1e-9 * std::max(1.0, s(0));
  for (int i = 0; i < s.size(); ++i) {
    if (s(i) > tol) p.noalias() += (svd.matrixV().col(i) / s(i)) * svd.matrixU().col(i).transpose();
  }
}

}  // namespace

double CollisionFilter::lambda(double distance, double alpha, double d0) noexcept {
  // (4.13) prints exp(α‖d‖(2/d0) − 1): that gives λ(0) = (1+e^−α)/(1+e^−1) ≈ 0.73, not the 1 of
  // Fig. 4.5. The figure (λ(0) = 1, 0.5 near d0/2, ~0 at d0) is exp(α(2‖d‖/d0 − 1)), used here.
  // Penetration (d < 0) counts as d = 0: full avoidance.
  const double d = std::max(distance, 0.0);
  const double l = (1.0 + std::exp(-alpha)) / (1.0 + std::exp(alpha * (2.0 * d / d0 - 1.0)));
  return std::clamp(l, 0.0, 1.0);
}

CollisionFilter::CollisionFilter(const core::RobotModel& model, const Params& params)
    : model_(model), params_(params), dof_(model.dof()) {
  if (dof_ <= 0 || dof_ > core::kMaxDof) throw std::invalid_argument("CollisionFilter: bad dof");
  if (!finite_positive(params.alpha)) throw std::invalid_argument("CollisionFilter: alpha must be > 0");
  if (!finite_positive(params.d0)) throw std::invalid_argument("CollisionFilter: d0 must be > 0");
  if (params.max_obstacles < 0) throw std::invalid_argument("CollisionFilter: max_obstacles < 0");
  if (!std::isfinite(params.repulsive_speed) || params.repulsive_speed < 0.0) {
    throw std::invalid_argument("CollisionFilter: repulsive_speed must be >= 0");
  }
  if (!finite_positive(params.singular_value) || !std::isfinite(params.max_damping) ||
      params.max_damping < 0.0) {
    throw std::invalid_argument("CollisionFilter: bad damping parameters");
  }
  if (params.max_iterations <= 0) throw std::invalid_argument("CollisionFilter: max_iterations <= 0");

  const int max_pairs = std::max(1, static_cast<int>(model.collision.size()) * params.max_obstacles);
  obstacles_.resize(static_cast<size_t>(params.max_obstacles));
  constraints_.assign(static_cast<size_t>(max_pairs), VectorJ::Zero(dof_));
  pair_jacobian_.setZero(6, dof_);
  tcp_jacobian_.setZero(6, dof_);
  hessian_.setZero(dof_, dof_);
  gradient_.setZero(dof_);
  qd_lead_.setZero(dof_);
  qd_opt_.setZero(dof_);
  hessian_llt_.compute(MatrixJ::Identity(dof_, dof_));
  schur_llt_.compute(MatrixJ::Identity(dof_, dof_));
  active_normals_.setZero(dof_, dof_);
  hinv_normals_.setZero(dof_, dof_);
  schur_.setZero(dof_, dof_);
}

int CollisionFilter::set_obstacles(const core::Obstacle* obstacles, int count) noexcept {
  n_obstacles_ = 0;
  dropped_ = 0;
  if (obstacles == nullptr || count <= 0) return 0;
  for (int i = 0; i < count; ++i) {
    if (n_obstacles_ < params_.max_obstacles && obstacle_ok(obstacles[i])) {
      obstacles_[static_cast<size_t>(n_obstacles_++)] = obstacles[i];
    } else {
      ++dropped_;
    }
  }
  return n_obstacles_;
}

void CollisionFilter::compute_lead(const Eigen::Matrix<double, 6, 1>& x_lead,
                                   FilterReport& report) noexcept {
  const auto& j = tcp_jacobian_;
  hessian_.noalias() = j.transpose() * j;
  // Damped least squares: the same μ² enters q̇_lead and the QP objective, so q̇_lead stays the
  // unconstrained optimum of (4.11a) and "inactive" means output == input exactly.
  Eigen::SelfAdjointEigenSolver<MatrixJ> eig(hessian_, Eigen::EigenvaluesOnly);
  const double sigma2 = std::max(eig.eigenvalues()(0), 0.0);
  const double s2 = params_.singular_value * params_.singular_value;
  const double mu2 = sigma2 < s2 ? params_.max_damping * params_.max_damping * (1.0 - sigma2 / s2) : 0.0;
  hessian_.diagonal().array() += mu2;
  gradient_.noalias() = j.transpose() * x_lead;
  hessian_llt_.compute(hessian_);
  qd_lead_ = hessian_llt_.solve(gradient_);
  report.damping = mu2;
}

bool CollisionFilter::solve_relaxed(int m, int& iterations, int& n_active) noexcept {
  // Dual active-set method (Goldfarb & Idnani 1983) for min ½q̇ᵀHq̇ − gᵀq̇ s.t. Aq̇ ≥ 0: start at the
  // unconstrained optimum q̇_lead and add the most violated constraint until none is, dropping
  // constraints whose multiplier would turn negative. Exact for the active set, finite steps, and
  // the working set stays linearly independent, so it never exceeds dof rows.
  VectorJ& q = qd_opt_;
  q = qd_lead_;
  int k = 0;
  iterations = 0;
  n_active = 0;
  VectorJ np(dof_), hnp(dof_), z(dof_), r(dof_);
  auto drop = [&](int jd) {
    for (int j = jd; j + 1 < k; ++j) {
      active_[j] = active_[j + 1];
      multiplier_[j] = multiplier_[j + 1];
    }
    --k;
  };
  while (iterations < params_.max_iterations) {
    int p = -1;
    double worst = -kFeasibilityTol;
    for (int i = 0; i < m; ++i) {
      bool in_set = false;
      for (int j = 0; j < k; ++j) in_set = in_set || active_[j] == i;
      if (in_set) continue;
      const double s = constraints_[static_cast<size_t>(i)].dot(q);
      if (s < worst) {
        worst = s;
        p = i;
      }
    }
    if (p < 0) {
      n_active = k;
      return true;
    }
    np = constraints_[static_cast<size_t>(p)];
    hnp = hessian_llt_.solve(np);
    double up = 0.0;  // multiplier of the constraint being added
    for (;;) {
      if (++iterations > params_.max_iterations) return false;
      // z: step that keeps the working set's constraints at zero; r: their multipliers' rate.
      if (k > 0) {
        for (int j = 0; j < k; ++j) active_normals_.col(j) = constraints_[static_cast<size_t>(active_[j])];
        const auto n = active_normals_.leftCols(k);
        hinv_normals_.leftCols(k) = hessian_llt_.solve(n);
        schur_.topLeftCorner(k, k).noalias() = n.transpose() * hinv_normals_.leftCols(k);
        schur_llt_.compute(schur_.topLeftCorner(k, k));
        r.head(k) = schur_llt_.solve(hinv_normals_.leftCols(k).transpose() * np);
        z = hnp;
        z.noalias() -= hinv_normals_.leftCols(k) * r.head(k);
      } else {
        z = hnp;
      }
      const double zn = z.dot(np);
      double t1 = std::numeric_limits<double>::infinity();
      int jd = -1;
      for (int j = 0; j < k; ++j) {
        if (r(j) > 1e-14) {
          const double t = multiplier_[j] / r(j);
          if (t < t1) {
            t1 = t;
            jd = j;
          }
        }
      }
      if (!(zn > 1e-12 * np.dot(hnp))) {
        // np is a combination of the working set: only a dual step is possible.
        if (jd < 0) return false;  // dual unbounded: infeasible (cannot happen, q̇ = 0 is feasible)
        for (int j = 0; j < k; ++j) multiplier_[j] -= t1 * r(j);
        up += t1;
        drop(jd);
        continue;
      }
      const double t2 = -np.dot(q) / zn;
      const double t = std::min(t1, t2);
      q.noalias() += t * z;
      for (int j = 0; j < k; ++j) multiplier_[j] -= t * r(j);
      up += t;
      if (t2 <= t1) {
        if (k >= dof_) return false;  // would break linear independence: numerical trouble
        active_[k] = p;
        multiplier_[k] = up;
        ++k;
        break;
      }
      drop(jd);
    }
  }
  return false;
}

void CollisionFilter::solve_equality(const core::RobotData& data,
                                     const Eigen::Matrix<double, 6, 1>& x_lead) noexcept {
  // (4.9)–(4.10) at the closest control point, n = its link's joint count:
  //   q̇_n = J_rep† v_rep + N_rep z,  [z; q̇_c] = [J1 N_rep  J2]† (ẋ_lead − J1 J_rep† v_rep).
  // (4.10) prints a leading minus; minimising ‖r − M y‖ gives y = M† r, so it is dropped.
  using core::Matrix3J;
  using MatrixJ3 = Eigen::Matrix<double, Eigen::Dynamic, 3, 0, core::kMaxDof, 3>;
  using MatrixJ6 = Eigen::Matrix<double, Eigen::Dynamic, 6, 0, core::kMaxDof, 6>;
  const int n = std::min(closest_link_, dof_);
  if (n <= 0) {
    qd_opt_ = qd_lead_;
    return;
  }
  core::point_jacobian(model_, data, closest_link_, closest_point_, pair_jacobian_);
  const Matrix3J j_rep = pair_jacobian_.topLeftCorner(3, n);  // (4.6)
  const Eigen::Vector3d v_rep = params_.repulsive_speed * closest_normal_;
  MatrixJ3 j_rep_pinv;
  pseudo_inverse(j_rep, j_rep_pinv);
  const VectorJ qn0 = j_rep_pinv * v_rep;                                      // (4.8)
  const MatrixJ n_rep = MatrixJ::Identity(n, n) - j_rep_pinv * j_rep;          // (4.7)
  Matrix6J m(6, dof_);
  m.leftCols(n).noalias() = tcp_jacobian_.leftCols(n) * n_rep;
  m.rightCols(dof_ - n) = tcp_jacobian_.rightCols(dof_ - n);
  MatrixJ6 m_pinv;
  pseudo_inverse(m, m_pinv);
  Eigen::Matrix<double, 6, 1> rhs = x_lead;
  rhs.noalias() -= tcp_jacobian_.leftCols(n) * qn0;
  const VectorJ y = m_pinv * rhs;
  qd_opt_.head(n) = qn0;
  qd_opt_.head(n).noalias() += n_rep * y.head(n);
  qd_opt_.tail(dof_ - n) = y.tail(dof_ - n);
}

Status CollisionFilter::update(const core::RobotData& data, const Eigen::Matrix<double, 6, 1>& x_lead,
                               int tcp_frame, VectorJ& qd_cmd, FilterReport& report) noexcept {
  if (!x_lead.allFinite() || tcp_frame < 0 || tcp_frame >= static_cast<int>(model_.frames.size())) {
    return Status::kBadInput;
  }
  core::frame_jacobian(model_, data, tcp_frame, tcp_jacobian_);
  if (!tcp_jacobian_.allFinite()) return Status::kBadInput;  // NaN configuration

  // Distances and the constraint rows u_repᵀ J_rep of (4.11b), before touching any output.
  const int n_caps = static_cast<int>(model_.collision.size());
  int m = 0;
  double d_min = std::numeric_limits<double>::infinity();
  int c_min = -1, o_min = -1;
  for (int c = 0; c < n_caps; ++c) {
    const core::Capsule& cap = model_.collision[static_cast<size_t>(c)];
    for (int o = 0; o < n_obstacles_; ++o) {
      const core::DistanceResult res =
          core::capsule_distance(model_, data, c, obstacles_[static_cast<size_t>(o)]);
      if (!std::isfinite(res.distance) || !res.normal.allFinite()) return Status::kBadInput;
      if (res.distance >= params_.d0) continue;
      // Control point: the axis point behind the surface point (the sphere centre of Fig. 4.2);
      // its velocity and the surface point's have the same normal component.
      const Eigen::Vector3d point = res.point_on_robot + cap.radius * res.normal;
      if (res.distance < d_min) {
        d_min = res.distance;
        c_min = c;
        o_min = o;
        closest_point_ = point;
        closest_normal_ = res.normal;
        closest_link_ = cap.link;
      }
      // (4.5)–(4.6): J_rep = the first three rows; point_jacobian zeroes columns beyond the link.
      core::point_jacobian(model_, data, cap.link, point, pair_jacobian_);
      VectorJ& row = constraints_[static_cast<size_t>(m)];
      row.noalias() = pair_jacobian_.topRows(3).transpose() * res.normal;
      const double norm = row.norm();
      if (!(norm > kRowNormMin)) continue;  // 0 ≥ 0 whatever q̇: nothing to constrain
      row /= norm;  // scale-free tolerances
      ++m;
    }
  }
  if (c_min < 0) {
    // Nothing within d0: still report the true closest distance.
    for (int c = 0; c < n_caps; ++c) {
      for (int o = 0; o < n_obstacles_; ++o) {
        const double d = core::capsule_distance(model_, data, c, obstacles_[static_cast<size_t>(o)]).distance;
        if (!std::isfinite(d)) return Status::kBadInput;
        if (d < d_min) {
          d_min = d;
          c_min = c;
          o_min = o;
        }
      }
    }
  }

  compute_lead(x_lead, report);
  if (!qd_lead_.allFinite()) return Status::kBadInput;

  report.min_distance = d_min;
  report.closest_capsule = c_min;
  report.closest_obstacle = o_min;
  report.constraints = m;
  report.active_constraints = 0;
  report.iterations = 0;
  report.dropped_obstacles = dropped_;
  report.qd_lead = qd_lead_;
  report.lambda = d_min < params_.d0 ? lambda(d_min, params_.alpha, params_.d0) : 0.0;

  // Trigger conditions of §4.4: within d0 (the rows above) and the lead velocity approaching.
  bool triggered = false;
  if (params_.relaxed) {
    for (int i = 0; i < m && !triggered; ++i) triggered = constraints_[static_cast<size_t>(i)].dot(qd_lead_) < -kFeasibilityTol;
  } else {
    triggered = d_min < params_.d0;  // the classic repulsion acts on distance alone
  }
  if (!triggered) {
    qd_opt_ = qd_lead_;
    report.qd_opt = qd_opt_;
    report.active = false;
    report.velocity_difference = 0.0;
    qd_cmd = qd_lead_;
    return Status::kInactive;
  }

  if (params_.relaxed) {
    int iterations = 0, n_active = 0;
    const bool ok = solve_relaxed(m, iterations, n_active);
    report.iterations = iterations;
    if (!ok || !qd_opt_.allFinite()) {
      report.active = true;
      qd_cmd.setZero(dof_);
      return Status::kInfeasible;
    }
    report.active_constraints = n_active;
  } else {
    solve_equality(data, x_lead);
    if (!qd_opt_.allFinite()) {
      report.active = true;
      qd_cmd.setZero(dof_);
      return Status::kInfeasible;
    }
    report.active_constraints = 1;
  }

  // (4.12): blend by the closest distance so the command is continuous as obstacles come in.
  const double l = report.lambda;
  qd_cmd = l * qd_opt_ + (1.0 - l) * qd_lead_;
  report.qd_opt = qd_opt_;
  report.active = true;
  report.velocity_difference = (tcp_jacobian_ * (qd_cmd - qd_lead_)).norm();
  return Status::kLimited;
}

}  // namespace workcell::rt

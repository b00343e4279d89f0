// The Goldfarb–Idnani dual active-set QP solver with a banded Cholesky of P (banded_qp.hpp).
#include "workcell/kernels/banded_qp.hpp"

#include <algorithm>
#include <cmath>
#include <limits>
#include <string>

namespace workcell::kernels {

namespace {

constexpr double kInf = std::numeric_limits<double>::infinity();
constexpr double kInfinite = 1e20;  // |bound| >= this: no bound (OSQP's infinity is 1e30)
// A dependent row missed by at most this (relative) is redundant (see solve()).
constexpr double kRedundancyTolerance = 1e-8;

std::string at(int i) { return "[" + std::to_string(i) + "]"; }

void check_csc(const CscView& M, const char* name) {
  if (M.cols < 0 || M.rows < 0) throw std::invalid_argument(std::string(name) + ": negative shape");
  if (M.cols > 0 && M.indptr == nullptr) throw std::invalid_argument(std::string(name) + ": no column pointers");
  if (M.cols == 0) return;
  if (M.indptr[0] != 0) throw std::invalid_argument(std::string(name) + ": indptr[0] must be 0");
  for (int j = 0; j < M.cols; ++j) {
    if (M.indptr[j + 1] < M.indptr[j]) throw std::invalid_argument(std::string(name) + ": indptr decreases at column " + std::to_string(j));
  }
  for (int k = 0; k < M.nnz(); ++k) {
    if (M.indices[k] < 0 || M.indices[k] >= M.rows) {
      throw std::invalid_argument(std::string(name) + ": row index " + std::to_string(M.indices[k]) + " out of range at entry " + std::to_string(k));
    }
    if (!std::isfinite(M.data[k])) throw std::invalid_argument(std::string(name) + ": entry " + std::to_string(k) + " is not finite");
  }
}

}  // namespace

const char* to_string(QpStatus status) {
  switch (status) {
    case QpStatus::kSolved: return "solved";
    case QpStatus::kPrimalInfeasible: return "primal infeasible";
    case QpStatus::kMaxIterations: return "max iterations";
    case QpStatus::kNotPositiveDefinite: return "not positive definite";
    case QpStatus::kNotSetUp: return "not set up";
  }
  return "unknown";
}

void BandedQp::check_vector(const double* v, int size, const char* name) const {
  if (size > 0 && v == nullptr) throw std::invalid_argument(std::string(name) + ": missing");
  for (int i = 0; i < size; ++i) {
    if (!std::isfinite(v[i])) throw std::invalid_argument(std::string(name) + at(i) + " is not finite");
  }
}

void BandedQp::setup(const CscView& P, const double* q, const CscView& A, const double* l, const double* u,
                     const QpSettings& settings) {
  status_ = QpStatus::kNotSetUp;
  check_csc(P, "P");
  if (P.rows != P.cols || P.rows == 0) {
    throw std::invalid_argument("P: must be square and not empty, got " + std::to_string(P.rows) + " x " + std::to_string(P.cols));
  }
  const int n = P.cols;
  check_csc(A, "A");
  if (A.cols != n) throw std::invalid_argument("A: has " + std::to_string(A.cols) + " columns, P has " + std::to_string(n));
  const int m = A.rows;
  if (settings.max_iterations < 0) throw std::invalid_argument("max_iterations: must be >= 0");
  if (!(settings.feasibility_tolerance > 0) || !(settings.dependence_tolerance > 0)) {
    throw std::invalid_argument("tolerances: must be > 0");
  }
  // P's pattern: upper triangle only; the half-bandwidth is its widest column reach.
  int b = 0;
  for (int j = 0; j < n; ++j) {
    for (int k = P.indptr[j]; k < P.indptr[j + 1]; ++k) {
      const int i = P.indices[k];
      if (i > j) {
        throw std::invalid_argument("P: entry (" + std::to_string(i) + ", " + std::to_string(j) +
                                    ") is below the diagonal; give the upper triangle only (as OSQP)");
      }
      b = std::max(b, j - i);
    }
  }
  n_ = n, m_ = m, b_ = b, settings_ = settings;
  // Upper entry (i, j), i <= j, is the lower entry (j, i): band row j, column b + i - j.
  p_slot_.resize(P.nnz());
  for (int j = 0; j < n; ++j) {
    for (int k = P.indptr[j]; k < P.indptr[j + 1]; ++k) p_slot_[k] = j * (b + 1) + (b + P.indices[k] - j);
  }
  band_.resize(n, b + 1);
  L_.resize(n, b + 1);
  inverse_diagonal_.resize(n);
  // A by rows: count, prefix sums, fill (keeping the CSC -> CSR map for update(Ax)).
  row_ptr_.assign(m + 1, 0);
  for (int k = 0; k < A.nnz(); ++k) ++row_ptr_[A.indices[k] + 1];
  for (int i = 0; i < m; ++i) row_ptr_[i + 1] += row_ptr_[i];
  col_.resize(A.nnz());
  val_.assign(A.nnz(), 0.0);
  csc_to_csr_.resize(A.nnz());
  first_col_.assign(m, n);
  std::vector<int> fill(row_ptr_.begin(), row_ptr_.end() - 1);
  for (int j = 0; j < n; ++j) {
    for (int k = A.indptr[j]; k < A.indptr[j + 1]; ++k) {
      const int i = A.indices[k], slot = fill[i]++;
      col_[slot] = j;
      csc_to_csr_[k] = slot;
      first_col_[i] = std::min(first_col_[i], j);
    }
  }
  row_norm_.resize(m);
  row_norm1_.resize(m);
  room_.resize(m);
  stamp_.resize(m);
  q_vec_.resize(n);
  lower_.resize(m);
  upper_.resize(m);
  lower_limit_.resize(m);
  upper_limit_.resize(m);
  equality_.assign(m, 0);
  // Workspace: the working set has at most n linearly independent rows.
  x_.setZero(n);
  y_.setZero(m);
  w_.setZero(n), d_.setZero(n), d2_.setZero(n), r_.setZero(n), z_.setZero(n), np_.setZero(n);
  u_.setZero(n + 1);
  Q_.setZero(n, n);
  R_.setZero(n, n);
  work_row_.assign(n + 1, -1);
  work_side_.assign(n + 1, 0);
  in_work_.assign(m, 0);
  previous_.assign(n + 1, 0);
  previous_count_ = 0;
  skipped_.assign(m, 0);
  q_ = 0;
  iterations_ = 0;
  check_vector(q, n, "q");
  q_vec_ = Eigen::Map<const Eigen::VectorXd>(q, n);
  set_bounds(l, u);
  set_A_values(A.data);
  set_P_values(P.data);
  status_ = factored_ ? QpStatus::kSolved : QpStatus::kNotPositiveDefinite;  // "ready" until solve()
}

void BandedQp::update(const double* q, const double* l, const double* u, const double* Px, const double* Ax) {
  if (n_ == 0) throw std::invalid_argument("update: setup() first");
  if (q) {
    check_vector(q, n_, "q");
    q_vec_ = Eigen::Map<const Eigen::VectorXd>(q, n_);
  }
  if (l || u) set_bounds(l ? l : lower_.data(), u ? u : upper_.data());
  if (Ax) set_A_values(Ax);
  if (Px) set_P_values(Px);
}

void BandedQp::set_bounds(const double* l, const double* u) {
  // Check first (l or u may alias lower_ / upper_), then store with the infinities made exact.
  if (m_ > 0 && (l == nullptr || u == nullptr)) throw std::invalid_argument("l, u: missing");
  for (int i = 0; i < m_; ++i) {
    if (std::isnan(l[i])) throw std::invalid_argument("l" + at(i) + " is NaN");
    if (std::isnan(u[i])) throw std::invalid_argument("u" + at(i) + " is NaN");
    if (l[i] >= kInfinite) throw std::invalid_argument("l" + at(i) + " is +inf");
    if (u[i] <= -kInfinite) throw std::invalid_argument("u" + at(i) + " is -inf");
    if (l[i] > u[i]) {
      throw std::invalid_argument("l" + at(i) + " = " + std::to_string(l[i]) + " > u" + at(i) + " = " + std::to_string(u[i]));
    }
  }
  for (int i = 0; i < m_; ++i) {
    const double lo = l[i] <= -kInfinite ? -kInf : l[i], hi = u[i] >= kInfinite ? kInf : u[i];
    lower_[i] = lo, upper_[i] = hi;
    equality_[i] = lo == hi;
    const double tol = settings_.feasibility_tolerance;
    lower_limit_[i] = lo - tol * std::max(1.0, std::abs(lo));  // -inf stays -inf
    upper_limit_[i] = hi + tol * std::max(1.0, std::abs(hi));
  }
}

void BandedQp::set_A_values(const double* Ax) {
  check_vector(Ax, static_cast<int>(csc_to_csr_.size()), "Ax");
  for (std::size_t k = 0; k < csc_to_csr_.size(); ++k) val_[csc_to_csr_[k]] = Ax[k];
  for (int i = 0; i < m_; ++i) {
    double s = 0.0, s1 = 0.0;
    for (int k = row_ptr_[i]; k < row_ptr_[i + 1]; ++k) s += val_[k] * val_[k], s1 += std::abs(val_[k]);
    row_norm_[i] = std::sqrt(s);
    row_norm1_[i] = s1;
  }
}

void BandedQp::set_P_values(const double* Px) {
  check_vector(Px, static_cast<int>(p_slot_.size()), "Px");
  band_.setZero();
  for (std::size_t k = 0; k < p_slot_.size(); ++k) band_.data()[p_slot_[k]] += Px[k];  // duplicates add, as in scipy
  factor();
}

// The banded Cholesky P = LL': L(i, k) = L_(i, b + k - i), row i's band contiguous. O(n b^2).
void BandedQp::factor() {
  const int n = n_, b = b_;
  factored_ = false;
  for (int j = 0; j < n; ++j) {
    const int k0 = std::max(0, j - b);
    const double* Lj = L_.data() + static_cast<std::ptrdiff_t>(j) * (b + 1) + b - j;  // Lj[k] = L(j, k)
    double dj = band_(j, b);
    for (int k = k0; k < j; ++k) dj -= Lj[k] * Lj[k];
    const double pjj = band_(j, b);
    // A pivot that lost all but 1e-14 of P(j, j) is zero in rounding: not positive definite.
    if (!(pjj > 0.0) || !(dj > 1e-14 * pjj)) return;
    const double ljj = std::sqrt(dj);
    L_(j, b) = ljj;
    inverse_diagonal_[j] = 1.0 / ljj;
    for (int i = j + 1; i <= std::min(n - 1, j + b); ++i) {
      double* Li = L_.data() + static_cast<std::ptrdiff_t>(i) * (b + 1) + b - i;
      double s = band_(i, b + j - i);
      for (int k = std::max(0, i - b); k < j; ++k) s -= Li[k] * Lj[k];
      Li[j] = s / ljj;
    }
  }
  factored_ = true;
}

void BandedQp::forward(Eigen::VectorXd& v, int first) const {
  const int b = b_;
  for (int i = first; i < n_; ++i) {
    const double* Li = L_.data() + static_cast<std::ptrdiff_t>(i) * (b + 1) + b - i;  // Li[k] = L(i, k)
    const int k0 = std::max(first, i - b);
    // Row i's band is contiguous: a vectorised dot product (Eigen's packets) for the sum.
    const double s = v[i] - Eigen::Map<const Eigen::VectorXd>(Li + k0, i - k0).dot(v.segment(k0, i - k0));
    v[i] = s * inverse_diagonal_[i];
  }
}

// Column-oriented (L' has row i of L as its column i): once v[i] is final it leaves its multiples
// in the entries before it, an axpy over row i's contiguous band without a chain of dependent sums.
void BandedQp::backward(Eigen::VectorXd& v) const {
  const int b = b_;
  for (int i = n_ - 1; i >= 0; --i) {
    const double vi = v[i] * inverse_diagonal_[i];
    v[i] = vi;
    const int k0 = std::max(0, i - b);
    const double* Li = L_.data() + static_cast<std::ptrdiff_t>(i) * (b + 1) + b - i;
    v.segment(k0, i - k0) -= vi * Eigen::Map<const Eigen::VectorXd>(Li + k0, i - k0);
  }
}

double BandedQp::row_dot(int i, const Eigen::VectorXd& v) const {
  double s = 0.0;
  for (int k = row_ptr_[i]; k < row_ptr_[i + 1]; ++k) s += val_[k] * v[col_[k]];
  return s;
}

double BandedQp::objective() const {
  if (n_ == 0) return 0.0;
  double s = 0.0;
  for (int i = 0; i < n_; ++i) {
    s += 0.5 * band_(i, b_) * x_[i] * x_[i];
    for (int j = std::max(0, i - b_); j < i; ++j) s += band_(i, b_ + j - i) * x_[i] * x_[j];
  }
  return s + q_vec_.dot(x_);
}

// Row k of the working set leaves: its column of R goes, Givens rotations restore the triangle and
// rotate Q's columns alike (so V = QR still holds), the multipliers behind it (and the entering
// row's, at index q_) move up.
void BandedQp::drop(int k) {
  in_work_[work_row_[k]] = 0;
  // Shift the columns behind k left: R becomes upper Hessenberg from column k on (old column j
  // holds rows 0..j, which now include one below the diagonal).
  for (int j = k + 1; j < q_; ++j) R_.col(j - 1).head(j + 1) = R_.col(j).head(j + 1);
  for (int c = k; c < q_ - 1; ++c) {
    const double a = R_(c, c), bb = R_(c + 1, c), h = std::hypot(a, bb);
    if (h > 0.0) {
      const double cs = a / h, sn = bb / h;
      for (int j = c; j < q_ - 1; ++j) {
        const double r0 = R_(c, j), r1 = R_(c + 1, j);
        R_(c, j) = cs * r0 + sn * r1;
        R_(c + 1, j) = -sn * r0 + cs * r1;
      }
      double* q0 = Q_.col(c).data();
      double* q1 = Q_.col(c + 1).data();
      for (int i = 0; i < n_; ++i) {
        const double v0 = q0[i], v1 = q1[i];
        q0[i] = cs * v0 + sn * v1;
        q1[i] = -sn * v0 + cs * v1;
      }
    }
    R_(c + 1, c) = 0.0;
  }
  for (int j = k; j < q_; ++j) {
    work_row_[j] = work_row_[j + 1];
    work_side_[j] = work_side_[j + 1];
    u_[j] = u_[j + 1];
  }
  --q_;
}

void BandedQp::finish_duals() {
  y_.setZero();
  for (int j = 0; j < q_; ++j) y_[work_row_[j]] = -work_side_[j] * u_[j];  // lower (+1): y = -u; upper: y = +u
  std::copy(work_row_.begin(), work_row_.begin() + q_, previous_.begin());
  previous_count_ = q_;
}

QpStatus BandedQp::solve() {
  iterations_ = 0;
  if (n_ == 0) return status_ = QpStatus::kNotSetUp;
  if (!factored_) {
    x_.setZero(), y_.setZero();
    return status_ = QpStatus::kNotPositiveDefinite;
  }
  const int cap = settings_.max_iterations > 0 ? settings_.max_iterations : 10 * (n_ + m_) + 100;
  // The unconstrained minimum -P^-1 q: the dual feasible start of Goldfarb–Idnani.
  x_ = -q_vec_;
  forward(x_, 0);
  backward(x_);
  room_.setConstant(-1.0);  // every row evaluated at the first scan
  stamp_.setZero();
  moved_ = 0.0;
  q_ = 0;
  std::fill(in_work_.begin(), in_work_.end(), 0);
  std::fill(skipped_.begin(), skipped_.end(), 0);
  int equality_cursor = 0, warm_cursor = 0;
  const int warm_count = settings_.warm_start ? static_cast<int>(previous_count_) : 0;
  for (;;) {
    // -- Choose the row to add: the next equality row, else the most violated row (relative to its
    // norm), a row of the last solve's working set first.
    int p = -1;
    signed char side = 0;
    if (equality_cursor < m_) {
      while (equality_cursor < m_ && !(equality_[equality_cursor] && !in_work_[equality_cursor] && !skipped_[equality_cursor])) {
        ++equality_cursor;
      }
    }
    if (equality_cursor < m_) {
      p = equality_cursor;
      side = row_dot(p, x_) <= lower_[p] ? 1 : -1;
    }
    // Warm start: the previous solve's working rows, in their order, each if violated now, with
    // no scan of the other rows in between.
    while (p < 0 && warm_cursor < warm_count) {
      const int i = previous_[warm_cursor++];
      if (in_work_[i] || skipped_[i]) continue;
      const double ax = row_dot(i, x_);
      if (ax < lower_limit_[i]) {
        p = i, side = 1;
      } else if (ax > upper_limit_[i]) {
        p = i, side = -1;
      }
    }
    if (p < 0) {
      // One pass over the rows: a'x against the limits; the score only for the (few) violated rows.
      // A row whose room at its last evaluation exceeds |a|_1 times the distance x has moved
      // since (in the max norm) cannot be violated: it is skipped without its dot product.
      double best = 0.0;
      for (int i = 0; i < m_; ++i) {
        if (room_[i] > row_norm1_[i] * (moved_ - stamp_[i])) continue;
        const double ax = row_dot(i, x_);
        room_[i] = std::min(ax - lower_limit_[i], upper_limit_[i] - ax) * (1.0 - 1e-12);
        stamp_[i] = moved_;
        signed char s;
        double miss;
        if (ax < lower_limit_[i]) {
          s = 1, miss = lower_[i] - ax;
        } else if (ax > upper_limit_[i]) {
          s = -1, miss = ax - upper_[i];
        } else {
          continue;
        }
        if (in_work_[i] || skipped_[i]) continue;  // rounding at a working row's bound
        if (row_norm_[i] == 0.0) {  // 0 outside [l, u]: no x can help
          finish_duals();
          return status_ = QpStatus::kPrimalInfeasible;
        }
        const double score = miss / row_norm_[i];
        if (score > best) best = score, p = i, side = s;
      }
    }
    if (p < 0) {
      finish_duals();
      return status_ = QpStatus::kSolved;
    }
    const double bound = side > 0 ? lower_[p] : upper_[p];
    // n+ = side * a_p, w = L^-1 n+ (zero before the row's first column).
    np_.setZero();
    for (int k = row_ptr_[p]; k < row_ptr_[p + 1]; ++k) np_[col_[k]] += side * val_[k];
    w_ = np_;
    forward(w_, first_col_[p]);
    const double w_norm = w_.norm();
    u_[q_] = 0.0;
    // -- Step until p joins the working set (full step) or a row leaves (partial step).
    for (;;) {
      if (++iterations_ > cap) {
        iterations_ = cap;
        finish_duals();
        return status_ = QpStatus::kMaxIterations;
      }
      // d = Q'w, z = (I - QQ')w, with one re-orthogonalisation (Gram-Schmidt twice is enough).
      auto Qw = Q_.leftCols(q_);
      d_.head(q_).noalias() = Qw.transpose() * w_;
      z_ = w_;
      z_.noalias() -= Qw * d_.head(q_);
      d2_.head(q_).noalias() = Qw.transpose() * z_;
      z_.noalias() -= Qw * d2_.head(q_);
      d_.head(q_) += d2_.head(q_);
      const double z_norm = z_.norm();
      r_.head(q_) = d_.head(q_);
      R_.topLeftCorner(q_, q_).triangularView<Eigen::Upper>().solveInPlace(r_.head(q_));
      // Partial step t1: the first inequality multiplier to reach zero.
      double t1 = kInf;
      int k = -1;
      for (int j = 0; j < q_; ++j) {
        if (equality_[work_row_[j]] || !(r_[j] > 0.0)) continue;
        const double ratio = u_[j] / r_[j];
        if (ratio < t1) t1 = ratio, k = j;
      }
      const double slack = side * (row_dot(p, x_) - bound);  // <= 0
      const bool dependent = !(z_norm > settings_.dependence_tolerance * w_norm);
      if (dependent && k < 0) {
        // A row dependent on the working set and missed only by what rounding leaves (the
        // working rows' errors, amplified by their conditioning) is redundant, not a certificate
        // of infeasibility: e.g. more consistent equality rows than variables.
        const double scale = std::max({1.0, std::abs(bound), row_norm1_[p] * x_.lpNorm<Eigen::Infinity>()});
        if (std::abs(slack) <= kRedundancyTolerance * scale) {
          skipped_[p] = 1;
          break;
        }
        finish_duals();
        return status_ = QpStatus::kPrimalInfeasible;
      }
      if (dependent) {  // a step in the dual only: a row leaves, then p is tried again
        u_.head(q_) -= t1 * r_.head(q_);
        u_[q_] += t1;
        drop(k);
        continue;
      }
      const double t2 = -slack / (z_norm * z_norm);  // z'n+ = |(I - QQ') w|^2
      const double t = std::min(t1, t2);
      // The primal direction L^-T (I - QQ') w, in d2_ (free now).
      d2_ = z_;
      backward(d2_);
      x_.noalias() += t * d2_;
      moved_ += t * d2_.lpNorm<Eigen::Infinity>() * (1.0 + 1e-12);
      u_.head(q_) -= t * r_.head(q_);
      u_[q_] += t;
      if (t2 <= t1) {  // full step: p is active
        Q_.col(q_) = z_ / z_norm;
        R_.col(q_).head(q_) = d_.head(q_);
        R_(q_, q_) = z_norm;
        work_row_[q_] = p;
        work_side_[q_] = side;
        in_work_[p] = side;
        ++q_;
        break;
      }
      drop(k);
    }
  }
}

}  // namespace workcell::kernels

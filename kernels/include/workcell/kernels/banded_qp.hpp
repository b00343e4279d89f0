// One place for solving the convex QPs of trajectory optimisation exactly: the QP (7.4) of each
// CFS iteration and the temporal QP of (7.9),
//   min 1/2 x'Px + q'x   subject to   l <= Ax <= u,
// P positive definite with a small half-bandwidth b (a trajectory's knots couple only their
// neighbours), A sparse, few rows active at the optimum.
//
// Method: the dual active-set method of Goldfarb & Idnani (1983). It starts at the unconstrained
// minimum x = -P^-1 q (no phase 1), repeatedly adds the most violated row to the working set W and
// drops a row whose multiplier would turn negative, so the dual objective rises monotonically and
// the primal iterate is feasible only at the end. P = LL' by a banded Cholesky, O(n b^2), once per
// setup or P update. The working set is kept in range-space form: V = L^-1 A_W' = QR with Q
// orthonormal (n x |W|, appended by Gram-Schmidt with one re-orthogonalisation, Givens rotations
// when a row leaves), so for a new row n+ (w = L^-1 n+)
//   primal step z = L^-T (I - QQ') w,   dual step r = R^-1 Q' w,
// O(n b + n |W|) per iteration. Two-sided rows enter as the side that is violated; equality rows
// (l == u) enter first and never leave; a row dependent on W (z = 0) makes a dual-only step that
// drops a row, or, when no inequality row can leave, is redundant if it is met to rounding and
// else proves the QP infeasible. Warm start: the rows of the previous solve's working set are
// tried first, in their order, each added when it is violated again, without a scan of all rows
// in between (any violated row is a valid choice, so the answer is the same; it saves the scans,
// and the drops of a poor order).
//
// Accuracy: an active-set method ends at a vertex of the KKT system, so the result satisfies the
// KKT conditions to rounding (~1e-12 relative), not to a tolerance as OSQP's ADMM does.
//
// Memory: setup allocates everything; update and solve allocate nothing after setup.
#pragma once

#include <Eigen/Core>

#include <cstdint>
#include <stdexcept>
#include <vector>

namespace workcell::kernels {

// A compressed-sparse-column matrix someone else owns (scipy's csc_matrix, OSQP's layout):
// column j's entries are data[indptr[j] .. indptr[j+1]), in rows indices[...].
struct CscView {
  int rows = 0;
  int cols = 0;
  const std::int32_t* indptr = nullptr;   // cols + 1
  const std::int32_t* indices = nullptr;  // indptr[cols]
  const double* data = nullptr;           // indptr[cols]
  int nnz() const { return indptr ? indptr[cols] : 0; }
};

enum class QpStatus {
  kSolved,               // x, y satisfy the KKT conditions
  kPrimalInfeasible,     // no x satisfies l <= Ax <= u (a certificate was found: see above)
  kMaxIterations,        // QpSettings::max_iterations reached (x, y: the last iterate, not optimal)
  kNotPositiveDefinite,  // the banded Cholesky of P met a pivot <= 0 (or a tiny one)
  kNotSetUp,             // solve() before setup()
};

// "solved", "primal infeasible", "max iterations", "not positive definite", "not set up".
const char* to_string(QpStatus status);

struct QpSettings {
  // Add/drop steps per solve; 0: 10 (n + m) + 100 (Goldfarb–Idnani ends in finitely many, this
  // only guards against cycling in rounding).
  int max_iterations = 0;
  // A row counts as violated when it misses its bound by more than this times max(1, |bound|).
  double feasibility_tolerance = 1e-10;  // below the 1e-9 rad the dense check allows at a joint limit
  // A new row is dependent on the working set when |(I - QQ') L^-1 n+| <= this * |L^-1 n+|.
  double dependence_tolerance = 1e-10;
  // Try the previous solve's working rows first (see above).
  bool warm_start = true;
};

class BandedQp {
 public:
  // P: n x n, its upper triangle only (entries below the diagonal are refused), positive definite;
  // q (n); A: m x n; l, u (m) with l <= u, -inf / +inf for a missing bound (|bound| >= 1e20 counts
  // as infinite, as OSQP's 1e30). Throws std::invalid_argument naming the argument for a wrong
  // shape, a non-finite entry, l > u, l = +inf or u = -inf. A P that is not positive definite is
  // not an error here: solve() then returns kNotPositiveDefinite. The half-bandwidth is P's largest
  // |i - j| over its pattern. Allocates; the workspace then holds for every later update and solve.
  void setup(const CscView& P, const double* q, const CscView& A, const double* l, const double* u,
             const QpSettings& settings = {});

  // New values in setup's shapes and patterns: Px and Ax in the CSC data order of the P and A given
  // at setup (null: unchanged). Same checks as setup. A new Px refactors P.
  void update(const double* q, const double* l, const double* u, const double* Px, const double* Ax);

  QpStatus solve();

  int num_variables() const { return n_; }
  int num_rows() const { return m_; }
  int half_bandwidth() const { return b_; }
  int P_nnz() const { return static_cast<int>(p_slot_.size()); }       // entries of setup's P, A
  int A_nnz() const { return static_cast<int>(csc_to_csr_.size()); }
  QpStatus status() const { return status_; }
  // After solve(): the primal x (n), the duals y (m) with OSQP's sign (Px + q + A'y = 0; y_i < 0 at an
  // active lower bound, > 0 at an active upper bound, 0 for an inactive row), the add/drop steps
  // taken, and the working set's rows.
  const Eigen::VectorXd& x() const { return x_; }
  const Eigen::VectorXd& y() const { return y_; }
  int iterations() const { return iterations_; }
  int active_count() const { return q_; }
  double objective() const;  // 1/2 x'Px + q'x at x()

 private:
  void check_vector(const double* v, int size, const char* name) const;
  void set_bounds(const double* l, const double* u);
  void set_P_values(const double* Px);
  void set_A_values(const double* Ax);
  void factor();
  void forward(Eigen::VectorXd& v, int first) const;  // v <- L^-1 v, v[0..first) == 0
  void backward(Eigen::VectorXd& v) const;            // v <- L^-T v
  double row_dot(int i, const Eigen::VectorXd& v) const;
  void drop(int k);
  void finish_duals();

  int n_ = 0, m_ = 0, b_ = 0;
  QpSettings settings_;
  bool factored_ = false;
  QpStatus status_ = QpStatus::kNotSetUp;
  // P in band form: band_(i, b + j - i) = P(i, j), row-major, for i - b <= j <= i; L the same for the factor.
  using Band = Eigen::Matrix<double, Eigen::Dynamic, Eigen::Dynamic, Eigen::RowMajor>;
  Band band_, L_;
  Eigen::VectorXd inverse_diagonal_;       // 1 / L(i, i)
  std::vector<int> p_slot_;                 // CSC position of P -> linear index into band_
  Eigen::VectorXd q_vec_, lower_, upper_;
  Eigen::VectorXd lower_limit_, upper_limit_;  // a row is violated below / above these (the tolerance applied)
  // A by rows (CSR) and the CSC -> CSR position map of its values.
  std::vector<int> row_ptr_, col_, csc_to_csr_;
  std::vector<double> val_;
  std::vector<int> first_col_;              // smallest column of each row (n for an empty row)
  Eigen::VectorXd row_norm_, row_norm1_;    // |a_i|_2 (the violation's scale), |a_i|_1 (its change's bound)
  std::vector<char> equality_;
  // The solve's state and workspace.
  Eigen::VectorXd x_, y_, w_, d_, d2_, r_, z_, u_, np_;
  Eigen::VectorXd room_, stamp_;            // per row: room to its limits when last evaluated, moved_ then
  double moved_ = 0.0;                      // sum of |x steps|_inf in this solve
  Eigen::MatrixXd Q_, R_;                   // n x n capacity, the first q_ columns in use
  std::vector<int> work_row_;               // working set: row index ...
  std::vector<signed char> work_side_;      // ... and side (+1 lower: a'x >= l, -1 upper: a'x <= u)
  std::vector<signed char> in_work_;        // per row: its side in W, 0 if not in W
  std::vector<int> previous_;               // the last solve's working rows (warm start) ...
  int previous_count_ = 0;                  // ... and their number
  std::vector<char> skipped_;               // redundant equality rows of this solve
  int q_ = 0;
  int iterations_ = 0;
};

}  // namespace workcell::kernels

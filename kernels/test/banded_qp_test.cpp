// BandedQp against QPs with known answers and, on random banded QPs, against the KKT conditions
// (which certify the unique optimum of a strictly convex QP); infeasible, equality and dependent
// rows; the refusals of bad input; no allocation after setup.
#include <cstdlib>

#include "workcell/kernels/banded_qp.hpp"

#include <gtest/gtest.h>

#include <Eigen/Cholesky>
#include <Eigen/Core>

#include "allocation_counter.hpp"  // after Eigen, whose mm_malloc.h declares posix_memalign first
#include "error_of.hpp"

#include <cmath>
#include <limits>
#include <random>
#include <vector>

using namespace workcell::kernels;
using workcell::testing::error_of;

namespace {

constexpr double kInf = std::numeric_limits<double>::infinity();

// A CSC copy of a dense matrix (its upper triangle when `upper`), owning its arrays.
struct Csc {
  int rows = 0, cols = 0;
  std::vector<std::int32_t> indptr, indices;
  std::vector<double> data;
  Csc(const Eigen::MatrixXd& M, bool upper = false) : rows(static_cast<int>(M.rows())), cols(static_cast<int>(M.cols())) {
    indptr.push_back(0);
    for (int j = 0; j < cols; ++j) {
      for (int i = 0; i < rows; ++i) {
        if (M(i, j) != 0.0 && (!upper || i <= j)) indices.push_back(i), data.push_back(M(i, j));
      }
      indptr.push_back(static_cast<std::int32_t>(indices.size()));
    }
  }
  CscView view() const { return {rows, cols, indptr.data(), indices.data(), data.data()}; }
};

struct Problem {
  Eigen::MatrixXd P, A;
  Eigen::VectorXd q, l, u;
};

// Solves `p` in a fresh solver.
QpStatus solve(const Problem& p, BandedQp& qp, const QpSettings& settings = {}) {
  const Csc P(p.P, true), A(p.A);
  qp.setup(P.view(), p.q.data(), A.view(), p.l.data(), p.u.data(), settings);
  return qp.solve();
}

// The KKT conditions at (x, y) with OSQP's signs, to `tol` relative to the problem's scale:
// stationarity Px + q + A'y = 0, l <= Ax <= u, y_i < 0 only at a lower bound and y_i > 0 only at
// an upper bound.
void expect_kkt(const Problem& p, const Eigen::VectorXd& x, const Eigen::VectorXd& y, double tol = 1e-8) {
  const Eigen::VectorXd g = p.P * x + p.q + p.A.transpose() * y;
  const double scale = 1.0 + p.q.lpNorm<Eigen::Infinity>() + (p.A.transpose() * y).lpNorm<Eigen::Infinity>();
  EXPECT_LE(g.lpNorm<Eigen::Infinity>(), tol * scale) << "stationarity";
  const Eigen::VectorXd ax = p.A * x;
  for (int i = 0; i < ax.size(); ++i) {
    const double s = 1.0 + std::abs(ax[i]);
    EXPECT_GE(ax[i], p.l[i] - tol * s) << "row " << i << " below l";
    EXPECT_LE(ax[i], p.u[i] + tol * s) << "row " << i << " above u";
    if (y[i] < -tol) {
      EXPECT_NEAR(ax[i], p.l[i], tol * s) << "row " << i << ": y < 0 off its lower bound";
    }
    if (y[i] > tol) {
      EXPECT_NEAR(ax[i], p.u[i], tol * s) << "row " << i << ": y > 0 off its upper bound";
    }
  }
}

// A random QP of the shape of CFS's: P = B B' + I banded (half-bandwidth b), rows touching
// `width` consecutive columns, bounds around a feasible point (some one-sided, some equality).
Problem random_banded(int n, int b, int m, int width, std::mt19937& rng, double equality_share = 0.05) {
  std::normal_distribution<double> g;
  std::uniform_real_distribution<double> uni(0.0, 1.0);
  Problem p;
  Eigen::MatrixXd B = Eigen::MatrixXd::Zero(n, n);
  for (int i = 0; i < n; ++i) {
    for (int j = std::max(0, i - b); j <= i; ++j) B(i, j) = g(rng);  // B B' has half-bandwidth b
  }
  p.P = B * B.transpose() + Eigen::MatrixXd::Identity(n, n);
  p.q = 5.0 * Eigen::VectorXd::NullaryExpr(n, [&] { return g(rng); });
  p.A = Eigen::MatrixXd::Zero(m, n);
  const Eigen::VectorXd feasible = Eigen::VectorXd::NullaryExpr(n, [&] { return 0.3 * g(rng); });
  p.l.resize(m), p.u.resize(m);
  for (int i = 0; i < m; ++i) {
    const int c = static_cast<int>(uni(rng) * (n - width + 1));
    for (int j = c; j < c + width; ++j) p.A(i, j) = g(rng);
    const double at = p.A.row(i).dot(feasible), kind = uni(rng);
    if (kind < equality_share) {
      p.l[i] = p.u[i] = at;
    } else if (kind < 0.4) {
      p.l[i] = at - uni(rng), p.u[i] = kInf;
    } else if (kind < 0.7) {
      p.l[i] = -kInf, p.u[i] = at + uni(rng);
    } else {
      p.l[i] = at - uni(rng), p.u[i] = at + uni(rng);
    }
  }
  return p;
}

TEST(BandedQp, KnownTwoVariableQp) {
  // min 1/2 |x|^2 - x1 - x2 subject to x1 + x2 <= 1: x = (1/2, 1/2), the multiplier 1/2.
  Problem p{Eigen::MatrixXd::Identity(2, 2), Eigen::MatrixXd::Ones(1, 2), Eigen::Vector2d(-1, -1),
            Eigen::VectorXd::Constant(1, -kInf), Eigen::VectorXd::Constant(1, 1.0)};
  BandedQp qp;
  ASSERT_EQ(solve(p, qp), QpStatus::kSolved);
  EXPECT_NEAR(qp.x()[0], 0.5, 1e-14);
  EXPECT_NEAR(qp.x()[1], 0.5, 1e-14);
  EXPECT_NEAR(qp.y()[0], 0.5, 1e-14);
  EXPECT_NEAR(qp.objective(), -0.75, 1e-14);
  EXPECT_EQ(qp.half_bandwidth(), 0);
  // Flipped to a lower bound x1 + x2 >= 3: x = (3/2, 3/2), y = -1/2 (OSQP's sign at a lower bound).
  p.l[0] = 3.0, p.u[0] = kInf;
  ASSERT_EQ(solve(p, qp), QpStatus::kSolved);
  EXPECT_NEAR(qp.x()[0], 1.5, 1e-14);
  EXPECT_NEAR(qp.y()[0], -0.5, 1e-14);
}

TEST(BandedQp, UnconstrainedMinimumWhenNothingBinds) {
  std::mt19937 rng(3);
  Problem p = random_banded(30, 4, 0, 1, rng);
  BandedQp qp;
  ASSERT_EQ(solve(p, qp), QpStatus::kSolved);
  const Eigen::VectorXd exact = p.P.llt().solve(-p.q);
  EXPECT_LE((qp.x() - exact).lpNorm<Eigen::Infinity>(), 1e-12 * (1.0 + exact.lpNorm<Eigen::Infinity>()));
  EXPECT_EQ(qp.half_bandwidth(), 4);
}

TEST(BandedQp, RandomBandedQpsMeetTheKktConditions) {
  std::mt19937 rng(11);
  int total_active = 0;
  for (int trial = 0; trial < 40; ++trial) {
    const int n = 20 + trial * 3, b = 1 + trial % 13, m = 3 * n, width = 1 + trial % 12;
    Problem p = random_banded(n, b, m, std::min(width, n), rng);
    BandedQp qp;
    ASSERT_EQ(solve(p, qp), QpStatus::kSolved) << "trial " << trial;
    expect_kkt(p, qp.x(), qp.y());
    total_active += qp.active_count();
  }
  EXPECT_GT(total_active, 40 * 5) << "the random QPs should have active rows to test anything";
}

TEST(BandedQp, WarmStartAndUpdatesGiveTheSameSolutionAsAFreshSolve) {
  std::mt19937 rng(5);
  Problem p = random_banded(60, 6, 150, 6, rng);
  const Csc P(p.P, true), A(p.A);
  BandedQp warm;
  warm.setup(P.view(), p.q.data(), A.view(), p.l.data(), p.u.data());
  ASSERT_EQ(warm.solve(), QpStatus::kSolved);
  std::normal_distribution<double> g;
  for (int k = 0; k < 5; ++k) {
    // New q and bounds, and A's values scaled (same pattern), as CFS's next iteration.
    for (int i = 0; i < p.q.size(); ++i) p.q[i] += 0.3 * g(rng);
    const double scale = 1.0 + 0.1 * k;
    Problem scaled = p;
    scaled.A *= scale;
    std::vector<double> ax(A.data);
    for (double& v : ax) v *= scale;
    warm.update(p.q.data(), nullptr, nullptr, nullptr, ax.data());
    ASSERT_EQ(warm.solve(), QpStatus::kSolved);
    BandedQp cold;
    QpSettings no_warm;
    no_warm.warm_start = false;
    ASSERT_EQ(solve(scaled, cold, no_warm), QpStatus::kSolved);
    EXPECT_LE((warm.x() - cold.x()).lpNorm<Eigen::Infinity>(), 1e-10);
    expect_kkt(scaled, warm.x(), warm.y());
  }
}

TEST(BandedQp, UpdatingPRefactors) {
  std::mt19937 rng(8);
  Problem p = random_banded(25, 3, 60, 3, rng);
  const Csc P(p.P, true), A(p.A);
  BandedQp qp;
  qp.setup(P.view(), p.q.data(), A.view(), p.l.data(), p.u.data());
  ASSERT_EQ(qp.solve(), QpStatus::kSolved);
  std::vector<double> px(P.data);
  for (double& v : px) v *= 3.0;
  p.P *= 3.0;
  qp.update(nullptr, nullptr, nullptr, px.data(), nullptr);
  ASSERT_EQ(qp.solve(), QpStatus::kSolved);
  expect_kkt(p, qp.x(), qp.y());
}

TEST(BandedQp, EqualityRowsHold) {
  // min |x - c|^2 subject to sum x = 1: the projection x = c + (1 - sum c) / n.
  const int n = 8;
  Eigen::VectorXd c(n);
  c << 0.3, -1.0, 2.0, 0.5, 0.0, 1.5, -0.7, 0.2;
  Problem p{2.0 * Eigen::MatrixXd::Identity(n, n), Eigen::MatrixXd::Ones(1, n), -2.0 * c,
            Eigen::VectorXd::Constant(1, 1.0), Eigen::VectorXd::Constant(1, 1.0)};
  BandedQp qp;
  ASSERT_EQ(solve(p, qp), QpStatus::kSolved);
  const Eigen::VectorXd expected = c.array() + (1.0 - c.sum()) / n;
  EXPECT_LE((qp.x() - expected).lpNorm<Eigen::Infinity>(), 1e-13);
  expect_kkt(p, qp.x(), qp.y());
  // Random QPs with a third of their rows equalities.
  std::mt19937 rng(21);
  for (int trial = 0; trial < 10; ++trial) {
    Problem r = random_banded(40, 5, 30, 4, rng, 0.35);
    ASSERT_EQ(solve(r, qp), QpStatus::kSolved) << "trial " << trial;
    expect_kkt(r, qp.x(), qp.y());
    for (int i = 0; i < r.A.rows(); ++i) {
      if (r.l[i] == r.u[i]) {
        EXPECT_NEAR(r.A.row(i).dot(qp.x()), r.l[i], 1e-9);
      }
    }
  }
}

TEST(BandedQp, DependentRowsAreHandled) {
  // x1 + x2 >= 3 three times over (once scaled) and a consistent duplicate equality x1 - x2 = 1.
  Eigen::MatrixXd A(5, 2);
  A << 1, 1, 1, 1, 2, 2, 1, -1, 1, -1;
  Problem p{Eigen::MatrixXd::Identity(2, 2), A, Eigen::Vector2d(0, 0), Eigen::VectorXd(5), Eigen::VectorXd(5)};
  p.l << 3, 3, 6, 1, 1;
  p.u << kInf, kInf, kInf, 1, 1;
  BandedQp qp;
  ASSERT_EQ(solve(p, qp), QpStatus::kSolved);
  EXPECT_NEAR(qp.x()[0], 2.0, 1e-12);
  EXPECT_NEAR(qp.x()[1], 1.0, 1e-12);
  expect_kkt(p, qp.x(), qp.y());
  EXPECT_LE(qp.active_count(), 2);
  // A degenerate vertex: three rows through the optimum of a 2-variable QP.
  Eigen::MatrixXd B(3, 2);
  B << 1, 0, 0, 1, 1, 1;
  Problem v{Eigen::MatrixXd::Identity(2, 2), B, Eigen::Vector2d(0, 0), Eigen::Vector3d(1, 1, 2),
            Eigen::Vector3d(kInf, kInf, kInf)};
  ASSERT_EQ(solve(v, qp), QpStatus::kSolved);
  EXPECT_NEAR(qp.x()[0], 1.0, 1e-12);
  EXPECT_NEAR(qp.x()[1], 1.0, 1e-12);
  expect_kkt(v, qp.x(), qp.y());
}

TEST(BandedQp, MoreConsistentEqualitiesThanVariables) {
  // 9 random equality rows through one point of R^6 (3 of them dependent on the others), plus
  // inequality rows: solved, the equalities held; one equality moved off the point: infeasible.
  std::mt19937 rng(17);
  std::normal_distribution<double> g;
  for (int trial = 0; trial < 20; ++trial) {
    const int n = 6, m = 15;
    Problem p;
    p.P = 2.0 * Eigen::MatrixXd::Identity(n, n);
    p.q = Eigen::VectorXd::NullaryExpr(n, [&] { return g(rng); });
    p.A = Eigen::MatrixXd::NullaryExpr(m, n, [&] { return g(rng); });
    const Eigen::VectorXd point = Eigen::VectorXd::NullaryExpr(n, [&] { return g(rng); });
    const Eigen::VectorXd at = p.A * point;
    p.l = at.array() - 1.0;
    p.u = at.array() + 1.0;
    p.l.head(9) = p.u.head(9) = at.head(9);
    BandedQp qp;
    ASSERT_EQ(solve(p, qp), QpStatus::kSolved) << "trial " << trial;
    expect_kkt(p, qp.x(), qp.y(), 1e-7);
    EXPECT_LE((qp.x() - point).lpNorm<Eigen::Infinity>(), 1e-8);  // 6 independent equalities fix x
    p.l[8] = p.u[8] = at[8] + 0.1;
    EXPECT_EQ(solve(p, qp), QpStatus::kPrimalInfeasible) << "trial " << trial;
  }
  // Banded rows, 40 % of them equalities (about 16 for 13 variables): the dependent ones miss
  // their bound by rounding amplified by the working set's conditioning, not by 1e-10.
  for (int trial = 0; trial < 100; ++trial) {
    Problem r = random_banded(13, 5, 41, 5, rng, 0.4);
    BandedQp qp;
    ASSERT_EQ(solve(r, qp), QpStatus::kSolved) << "trial " << trial;
    expect_kkt(r, qp.x(), qp.y(), 1e-7);
  }
}

TEST(BandedQp, InfeasibleQpsAreReported) {
  // x1 + x2 >= 2 with x1 <= 0.5 and x2 <= 0.5.
  Eigen::MatrixXd A(3, 2);
  A << 1, 1, 1, 0, 0, 1;
  Problem p{Eigen::MatrixXd::Identity(2, 2), A, Eigen::Vector2d(0, 0), Eigen::Vector3d(2, -kInf, -kInf),
            Eigen::Vector3d(kInf, 0.5, 0.5)};
  BandedQp qp;
  EXPECT_EQ(solve(p, qp), QpStatus::kPrimalInfeasible);
  EXPECT_STREQ(to_string(qp.status()), "primal infeasible");
  // Inconsistent equalities on the same row.
  Eigen::MatrixXd E(2, 2);
  E << 1, -1, 1, -1;
  Problem e{Eigen::MatrixXd::Identity(2, 2), E, Eigen::Vector2d(0, 0), Eigen::Vector2d(1, 2), Eigen::Vector2d(1, 2)};
  EXPECT_EQ(solve(e, qp), QpStatus::kPrimalInfeasible);
  // An empty row whose bounds exclude 0.
  Problem z{Eigen::MatrixXd::Identity(2, 2), Eigen::MatrixXd::Zero(1, 2), Eigen::Vector2d(0, 0),
            Eigen::VectorXd::Constant(1, 1.0), Eigen::VectorXd::Constant(1, 2.0)};
  EXPECT_EQ(solve(z, qp), QpStatus::kPrimalInfeasible);
  // Random feasible rows plus a contradiction far down the band.
  std::mt19937 rng(2);
  Problem r = random_banded(50, 4, 100, 4, rng, 0.0);
  r.A.conservativeResize(102, Eigen::NoChange);
  r.A.bottomRows(2).setZero();
  r.A(100, 40) = r.A(101, 40) = 1.0;
  r.A(100, 41) = r.A(101, 41) = 1.0;
  r.l.conservativeResize(102), r.u.conservativeResize(102);
  r.l[100] = 5.0, r.u[100] = kInf, r.l[101] = -kInf, r.u[101] = 4.0;
  EXPECT_EQ(solve(r, qp), QpStatus::kPrimalInfeasible);
}

TEST(BandedQp, IterationCapStops) {
  std::mt19937 rng(4);
  Problem p = random_banded(40, 4, 120, 4, rng);
  BandedQp qp;
  ASSERT_EQ(solve(p, qp), QpStatus::kSolved);
  ASSERT_GT(qp.iterations(), 2);
  QpSettings capped;
  capped.max_iterations = 2;
  EXPECT_EQ(solve(p, qp, capped), QpStatus::kMaxIterations);
  EXPECT_EQ(qp.iterations(), 2);
  EXPECT_STREQ(to_string(qp.status()), "max iterations");
}

TEST(BandedQp, NotPositiveDefiniteIsAStatus) {
  Eigen::MatrixXd P(2, 2);
  P << 1, 2, 2, 1;  // eigenvalues 3 and -1
  Problem p{P, Eigen::MatrixXd::Identity(2, 2), Eigen::Vector2d(1, 1), Eigen::Vector2d(-1, -1), Eigen::Vector2d(1, 1)};
  BandedQp qp;
  EXPECT_EQ(solve(p, qp), QpStatus::kNotPositiveDefinite);
  EXPECT_STREQ(to_string(qp.status()), "not positive definite");
  p.P = Eigen::Vector2d(1, 0).asDiagonal();  // semi-definite: a zero pivot
  EXPECT_EQ(solve(p, qp), QpStatus::kNotPositiveDefinite);
}

TEST(BandedQp, BadInputIsRefusedByName) {
  const Eigen::MatrixXd I = Eigen::MatrixXd::Identity(2, 2);
  const Csc P(I, true), A(I), full(Eigen::MatrixXd::Ones(2, 2));
  const Csc wide(Eigen::MatrixXd::Ones(2, 3));
  Eigen::Vector2d q(1, 1), l(-1, -1), u(1, 1);
  BandedQp qp;
  auto setup = [&](const Csc& p, const Csc& a) { return [&] { qp.setup(p.view(), q.data(), a.view(), l.data(), u.data()); }; };
  EXPECT_NE(error_of<std::invalid_argument>(setup(full, A)).find("below the diagonal"), std::string::npos);
  EXPECT_NE(error_of<std::invalid_argument>(setup(P, wide)).find("A: has 3 columns"), std::string::npos);
  q[1] = std::nan("");
  EXPECT_EQ(error_of<std::invalid_argument>(setup(P, A)), "q[1] is not finite");
  q[1] = 1.0;
  l[0] = 2.0;
  EXPECT_NE(error_of<std::invalid_argument>(setup(P, A)).find("l[0] = 2.000000 > u[0]"), std::string::npos);
  l[0] = kInf, u[0] = kInf;
  EXPECT_EQ(error_of<std::invalid_argument>(setup(P, A)), "l[0] is +inf");
  l[0] = -1.0, u[0] = 1.0;
  setup(P, A)();
  std::vector<double> bad_ax{1.0, std::nan("")};
  EXPECT_EQ(error_of<std::invalid_argument>([&] { qp.update(nullptr, nullptr, nullptr, nullptr, bad_ax.data()); }),
            "Ax[1] is not finite");
  BandedQp fresh;
  EXPECT_EQ(fresh.solve(), QpStatus::kNotSetUp);
  EXPECT_NE(error_of<std::invalid_argument>([&] { fresh.update(q.data(), nullptr, nullptr, nullptr, nullptr); }).find("setup() first"),
            std::string::npos);
}

#ifdef WORKCELL_TEST_COUNTS_ALLOCATIONS
TEST(BandedQp, UpdateAndSolveDoNotAllocate) {
  std::mt19937 rng(9);
  Problem p = random_banded(108, 12, 700, 6, rng);
  const Csc P(p.P, true), A(p.A);
  BandedQp qp;
  qp.setup(P.view(), p.q.data(), A.view(), p.l.data(), p.u.data());
  ASSERT_EQ(qp.solve(), QpStatus::kSolved);
  ASSERT_GT(qp.active_count(), 3);
  Eigen::VectorXd q2 = p.q * 1.1;
  std::vector<double> px(P.data);
  g_allocations = 0;
  g_counting = true;
  qp.update(q2.data(), p.l.data(), p.u.data(), px.data(), A.data.data());
  const QpStatus status = qp.solve();
  g_counting = false;
  EXPECT_EQ(status, QpStatus::kSolved);
  EXPECT_EQ(g_allocations.load(), 0);
}
#endif

}  // namespace

// The DARE solver (3.7) by its residual, against the plain Riccati recursion, and its refusals.
#include "workcell/kernels/riccati.hpp"

#include <gtest/gtest.h>

#include <Eigen/Eigenvalues>

#include <cmath>
#include <random>

using namespace workcell::kernels;

namespace {

// The thesis's per-joint model (3.4): x = [q, qd], u = qdd, zero-order hold over T.
void double_integrator(double T, Eigen::MatrixXd& A, Eigen::MatrixXd& B) {
  A.resize(2, 2);
  A << 1, T, 0, 1;
  B.resize(2, 1);
  B << 0.5 * T * T, T;
}

// The recursion (3.7) run until it stops changing: the slow, obviously right reference.
Eigen::MatrixXd riccati_recursion(const Eigen::MatrixXd& A, const Eigen::MatrixXd& B, const Eigen::MatrixXd& Q,
                                  const Eigen::MatrixXd& R, int steps) {
  Eigen::MatrixXd P = Q;
  for (int k = 0; k < steps; ++k) {
    const Eigen::MatrixXd S = R + B.transpose() * P * B;
    P = Q + A.transpose() * P * A - A.transpose() * P * B * S.inverse() * B.transpose() * P * A;
    P = 0.5 * (P + P.transpose());
  }
  return P;
}

double relative(const Eigen::MatrixXd& a, const Eigen::MatrixXd& b) { return (a - b).norm() / b.norm(); }

}  // namespace

TEST(Riccati, DoubleIntegratorMatchesTheRecursionAndSatisfiesTheEquation) {
  Eigen::MatrixXd A, B;
  double_integrator(1e-3, A, B);
  Eigen::MatrixXd Q(2, 2), R(1, 1);
  Q << 1e6, 0, 0, 0;  // omega_n = (q / r)^(1/4) = 31.6 rad/s
  R << 1.0;
  const DareSolution s = solve_lq(A, B, Q, R);
  EXPECT_LE(s.residual, 1e-12);
  EXPECT_LE(dare_residual(A, B, Q, R, s.P), 1e-12);
  EXPECT_LT(s.iterations, 30);  // doubling: the horizon 2^k passes the closed loop's ~50 ms in ~15 steps
  const Eigen::MatrixXd P_ref = riccati_recursion(A, B, Q, R, 20000);
  EXPECT_LT(relative(s.P, P_ref), 1e-8);
  EXPECT_LT(relative(s.K, lq_gain(A, B, R, P_ref)), 1e-8);
  // The continuous-time limit (T -> 0): K -> [sqrt(q/r), sqrt(2 sqrt(q/r))] for Q = diag(q, 0).
  EXPECT_NEAR(s.K(0, 0), 1000.0, 1000.0 * 0.05);
  EXPECT_NEAR(s.K(0, 1), std::sqrt(2000.0), std::sqrt(2000.0) * 0.05);
  EXPECT_LT(s.spectral_radius, 1.0);
  // P is symmetric positive definite (Q weights the position, the pair is observable).
  EXPECT_LT((s.P - s.P.transpose()).norm(), 1e-12 * s.P.norm());
  EXPECT_GT(Eigen::SelfAdjointEigenSolver<Eigen::MatrixXd>(s.P).eigenvalues().minCoeff(), 0.0);
}

TEST(Riccati, RandomStabilisableSystemsSolveToTheirResidual) {
  std::mt19937 rng(18);
  std::normal_distribution<double> g(0.0, 1.0);
  for (int trial = 0; trial < 50; ++trial) {
    const int n = 1 + trial % 6, m = 1 + trial % 3;
    Eigen::MatrixXd A(n, n), B(n, m), L(n, n), M(m, m);
    for (int i = 0; i < A.size(); ++i) A.data()[i] = 0.6 * g(rng);  // often unstable: eigenvalues beyond 1
    for (int i = 0; i < B.size(); ++i) B.data()[i] = g(rng);
    for (int i = 0; i < L.size(); ++i) L.data()[i] = g(rng);
    for (int i = 0; i < M.size(); ++i) M.data()[i] = g(rng);
    const Eigen::MatrixXd Q = L * L.transpose() + 1e-3 * Eigen::MatrixXd::Identity(n, n);
    const Eigen::MatrixXd R = M * M.transpose() + 0.1 * Eigen::MatrixXd::Identity(m, m);
    const DareSolution s = solve_lq(A, B, Q, R);
    EXPECT_LE(s.residual, 1e-10) << "trial " << trial;
    EXPECT_LT(s.spectral_radius, 1.0) << "trial " << trial;
    EXPECT_LT(relative(s.P, riccati_recursion(A, B, Q, R, 3000)), 1e-7) << "trial " << trial;
  }
}

TEST(Riccati, SingularAIsFine) {
  Eigen::MatrixXd A = Eigen::MatrixXd::Zero(2, 2), B = Eigen::MatrixXd::Identity(2, 1);
  A(0, 1) = 1.0;  // nilpotent
  const Eigen::MatrixXd Q = Eigen::MatrixXd::Identity(2, 2), R = Eigen::MatrixXd::Identity(1, 1);
  const DareSolution s = solve_lq(A, B, Q, R);
  EXPECT_LE(s.residual, 1e-12);
}

TEST(Riccati, RefusesMalformedArguments) {
  Eigen::MatrixXd A, B;
  double_integrator(1e-3, A, B);
  const Eigen::MatrixXd Q = Eigen::MatrixXd::Identity(2, 2), R = Eigen::MatrixXd::Identity(1, 1);
  EXPECT_THROW(solve_lq(Eigen::MatrixXd::Identity(2, 3), B, Q, R), std::invalid_argument);
  EXPECT_THROW(solve_lq(A, Eigen::MatrixXd::Ones(3, 1), Q, R), std::invalid_argument);
  EXPECT_THROW(solve_lq(A, B, Eigen::MatrixXd::Identity(3, 3), R), std::invalid_argument);
  EXPECT_THROW(solve_lq(A, B, Q, Eigen::MatrixXd::Identity(2, 2)), std::invalid_argument);
  Eigen::MatrixXd bad = A;
  bad(0, 0) = std::nan("");
  EXPECT_THROW(solve_lq(bad, B, Q, R), std::invalid_argument);
  Eigen::MatrixXd asym = Q;
  asym(0, 1) = 0.5;
  EXPECT_THROW(solve_lq(A, B, asym, R), std::invalid_argument);
  EXPECT_THROW(solve_lq(A, B, -Q, R), std::invalid_argument);  // indefinite state weight
  EXPECT_THROW(solve_lq(A, B, Q, Eigen::MatrixXd::Zero(1, 1)), std::invalid_argument);  // R must be > 0
  EXPECT_THROW(solve_lq(A, B, Q, -R), std::invalid_argument);
  try {
    solve_lq(A, B, Q, Eigen::MatrixXd::Zero(1, 1));
  } catch (const std::invalid_argument& e) {
    EXPECT_NE(std::string(e.what()).find("R must be positive definite"), std::string::npos) << e.what();
  }
}

TEST(Riccati, RefusesSystemsWithoutAStabilisingSolution) {
  // An unstable mode B cannot reach: no feedback stabilises it.
  Eigen::MatrixXd A(2, 2), B(2, 1);
  A << 1.5, 0, 0, 0.5;
  B << 0, 1;
  const Eigen::MatrixXd Q = Eigen::MatrixXd::Identity(2, 2), R = Eigen::MatrixXd::Identity(1, 1);
  EXPECT_THROW(solve_lq(A, B, Q, R), RiccatiError);
  // The double integrator with no state weight: its modes on the unit circle stay there (P = 0,
  // K = 0), which is no stabilising solution.
  Eigen::MatrixXd Ad, Bd;
  double_integrator(1e-3, Ad, Bd);
  EXPECT_THROW(solve_lq(Ad, Bd, Eigen::MatrixXd::Zero(2, 2), R), RiccatiError);
}

#include "workcell/kernels/riccati.hpp"

#include <Eigen/Cholesky>
#include <Eigen/Eigenvalues>
#include <Eigen/LU>

#include <cmath>
#include <string>

namespace workcell::kernels {

namespace {

double norm1(const Eigen::MatrixXd& m) { return m.size() == 0 ? 0.0 : m.cwiseAbs().colwise().sum().maxCoeff(); }

constexpr Eigen::Index kMaxRefineStates = 24;

double spectral_radius(const Eigen::MatrixXd& m) {
  return Eigen::EigenSolver<Eigen::MatrixXd>(m, false).eigenvalues().cwiseAbs().maxCoeff();
}

std::string shape(const Eigen::MatrixXd& m) { return std::to_string(m.rows()) + " x " + std::to_string(m.cols()); }

void check_finite(const Eigen::MatrixXd& m, const char* name) {
  if (!m.allFinite()) throw std::invalid_argument(std::string(name) + " has a non-finite entry");
}

// Symmetric to rounding (relative 1e-10): a weight that is not is a mistake, not noise.
void check_symmetric(const Eigen::MatrixXd& m, const char* name) {
  if (norm1(m - m.transpose()) > 1e-10 * (1.0 + norm1(m))) throw std::invalid_argument(std::string(name) + " is not symmetric");
}

void check_arguments(const Eigen::MatrixXd& A, const Eigen::MatrixXd& B, const Eigen::MatrixXd& Q, const Eigen::MatrixXd& R) {
  const Eigen::Index n = A.rows();
  if (n == 0 || A.cols() != n) throw std::invalid_argument("A must be square and not empty, got " + shape(A));
  if (B.rows() != n || B.cols() == 0) throw std::invalid_argument("B must have " + std::to_string(n) + " rows (as A) and at least one column, got " + shape(B));
  if (Q.rows() != n || Q.cols() != n) throw std::invalid_argument("Q must be " + std::to_string(n) + " x " + std::to_string(n) + " (as A), got " + shape(Q));
  const Eigen::Index m = B.cols();
  if (R.rows() != m || R.cols() != m) throw std::invalid_argument("R must be " + std::to_string(m) + " x " + std::to_string(m) + " (B's columns), got " + shape(R));
  check_finite(A, "A");
  check_finite(B, "B");
  check_finite(Q, "Q");
  check_finite(R, "R");
  check_symmetric(Q, "Q");
  check_symmetric(R, "R");
  const Eigen::MatrixXd Qs = 0.5 * (Q + Q.transpose());
  const double q_min = Eigen::SelfAdjointEigenSolver<Eigen::MatrixXd>(Qs, Eigen::EigenvaluesOnly).eigenvalues().minCoeff();
  if (q_min < -1e-12 * (1.0 + norm1(Qs))) {
    throw std::invalid_argument("Q must be positive semi-definite, its smallest eigenvalue is " + std::to_string(q_min));
  }
  const Eigen::MatrixXd Rs = 0.5 * (R + R.transpose());
  const double r_min = Eigen::SelfAdjointEigenSolver<Eigen::MatrixXd>(Rs, Eigen::EigenvaluesOnly).eigenvalues().minCoeff();
  if (!(r_min > 1e-14 * norm1(Rs))) {
    throw std::invalid_argument("R must be positive definite, its smallest eigenvalue is " + std::to_string(r_min));
  }
}

}  // namespace

Eigen::MatrixXd lq_gain(const Eigen::MatrixXd& A, const Eigen::MatrixXd& B, const Eigen::MatrixXd& R, const Eigen::MatrixXd& P) {
  const Eigen::MatrixXd S = R + B.transpose() * P * B;  // positive definite for R > 0, P >= 0
  return S.llt().solve(B.transpose() * P * A);
}

double dare_residual(const Eigen::MatrixXd& A, const Eigen::MatrixXd& B, const Eigen::MatrixXd& Q, const Eigen::MatrixXd& R,
                     const Eigen::MatrixXd& P) {
  const Eigen::MatrixXd APA = A.transpose() * P * A;
  const Eigen::MatrixXd BPA = B.transpose() * P * A;
  const Eigen::MatrixXd S = R + B.transpose() * P * B;
  const Eigen::MatrixXd correction = BPA.transpose() * S.llt().solve(BPA);
  const double scale = norm1(Q) + norm1(APA) + norm1(correction) + norm1(P);
  if (scale == 0.0) return 0.0;
  return norm1(Q + APA - correction - P) / scale;
}

DareSolution solve_lq(const Eigen::MatrixXd& A, const Eigen::MatrixXd& B, const Eigen::MatrixXd& Q, const Eigen::MatrixXd& R,
                      const DareOptions& options) {
  check_arguments(A, B, Q, R);
  if (options.max_iterations < 1 || !(options.change_tolerance >= 0) || !(options.residual_tolerance > 0)) {
    throw std::invalid_argument("DareOptions: max_iterations >= 1, change_tolerance >= 0 and residual_tolerance > 0 needed");
  }
  const Eigen::Index n = A.rows();
  const Eigen::MatrixXd Rs = 0.5 * (R + R.transpose());
  const Eigen::MatrixXd I = Eigen::MatrixXd::Identity(n, n);
  Eigen::MatrixXd Ak = A;
  Eigen::MatrixXd G = B * Rs.llt().solve(B.transpose());
  G = 0.5 * (G + G.transpose());
  Eigen::MatrixXd H = 0.5 * (Q + Q.transpose());
  DareSolution out;
  bool converged = false;
  for (int k = 1; k <= options.max_iterations && !converged; ++k) {
    // I + G H has eigenvalues >= 1 (G, H positive semi-definite): always invertible.
    const Eigen::PartialPivLU<Eigen::MatrixXd> W(I + G * H);
    const Eigen::MatrixXd WA = W.solve(Ak), WG = W.solve(G);
    Eigen::MatrixXd G_next = G + Ak * WG * Ak.transpose();
    Eigen::MatrixXd H_next = H + Ak.transpose() * H * WA;
    Ak = Ak * WA;
    G = 0.5 * (G_next + G_next.transpose());
    H_next = 0.5 * (H_next + H_next.transpose());
    if (!H_next.allFinite() || !G.allFinite() || !Ak.allFinite()) {
      throw RiccatiError("Riccati doubling diverged at step " + std::to_string(k) +
                         ": no stabilising solution ((A, B) not stabilisable?)");
    }
    const double change = norm1(H_next - H);
    H = std::move(H_next);
    out.iterations = k;
    converged = change <= options.change_tolerance * norm1(H);
  }
  out.P = std::move(H);
  out.K = lq_gain(A, B, Rs, out.P);
  out.spectral_radius = spectral_radius(A - B * out.K);
  out.residual = dare_residual(A, B, Q, Rs, out.P);
  // Newton refinement (Hewer): the doubling's sums lose a few digits when P is ill-conditioned
  // (a random 7-state case, cond P 1e7: residual 1.5e-10, 3e-11 after one step). A step solves
  // the linearised equation dP - Ac^T dP Ac = residual(P), Ac = A - B K stable, by its n^2 x n^2
  // Kronecker form (setup-time, small n only); it is kept only when the residual falls (that
  // operator itself can be ill-conditioned, cond 1e12 in that case, which bounds what it gains).
  for (int step = 0; step < 2 && out.spectral_radius < 1.0 && n <= kMaxRefineStates && out.residual > 1e-15; ++step) {
    const Eigen::MatrixXd Ac = A - B * out.K;
    const Eigen::MatrixXd BPA = B.transpose() * out.P * A;
    const Eigen::MatrixXd S = Rs + B.transpose() * out.P * B;
    Eigen::MatrixXd res = Q + A.transpose() * out.P * A - BPA.transpose() * S.llt().solve(BPA) - out.P;
    res = 0.5 * (res + res.transpose());
    Eigen::MatrixXd L = Eigen::MatrixXd::Identity(n * n, n * n);
    for (Eigen::Index j = 0; j < n; ++j)      // column-major vec: vec(X D Y) = (Y^T kron X) vec(D), X = Ac^T, Y = Ac
      for (Eigen::Index i = 0; i < n; ++i)
        L.block(j * n, i * n, n, n) -= Ac(i, j) * Ac.transpose();
    const Eigen::VectorXd d = L.partialPivLu().solve(Eigen::Map<const Eigen::VectorXd>(res.data(), n * n));
    Eigen::MatrixXd P = out.P + Eigen::Map<const Eigen::MatrixXd>(d.data(), n, n);
    P = 0.5 * (P + P.transpose());
    if (!P.allFinite()) break;
    const double r = dare_residual(A, B, Q, Rs, P);
    if (!(r < out.residual)) break;
    out.P = std::move(P);
    out.residual = r;
    out.K = lq_gain(A, B, Rs, out.P);
    out.spectral_radius = spectral_radius(A - B * out.K);
  }
  if (!(out.residual <= options.residual_tolerance)) {
    throw RiccatiError("Riccati solution not found: residual " + std::to_string(out.residual) + " after " +
                       std::to_string(out.iterations) + " doubling steps" + (converged ? "" : " (no convergence)"));
  }
  if (!(out.spectral_radius < 1.0)) {
    throw RiccatiError("no stabilising Riccati solution: the closed loop A - B K has spectral radius " +
                       std::to_string(out.spectral_radius) + " (a mode of A on or outside the unit circle that Q does not "
                       "weight or B cannot reach)");
  }
  return out;
}

Eigen::MatrixXd solve_discrete_are(const Eigen::MatrixXd& A, const Eigen::MatrixXd& B, const Eigen::MatrixXd& Q,
                                   const Eigen::MatrixXd& R, const DareOptions& options) {
  return solve_lq(A, B, Q, R, options).P;
}

}  // namespace workcell::kernels

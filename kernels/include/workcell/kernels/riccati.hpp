// The discrete-time algebraic Riccati equation of the infinite-horizon LQ problem, thesis (3.7):
//   P = Q + A^T P A - A^T P B (R + B^T P B)^-1 B^T P A
// and its optimal gain (3.8), u = -K x with K = (R + B^T P B)^-1 B^T P A. (The thesis writes the
// state weight as C^T Q C; pass that product as Q.)
//
// Solved by the structured doubling algorithm (Chu, Fan, Lin 2005): A_0 = A, G_0 = B R^-1 B^T,
// H_0 = Q, then with W_k = I + G_k H_k
//   A_k+1 = A_k W_k^-1 A_k,  G_k+1 = G_k + A_k W_k^-1 G_k A_k^T,  H_k+1 = H_k + A_k^T H_k W_k^-1 A_k,
// H_k -> P. Each step doubles the horizon of the Riccati recursion, so the error falls like
// rho(A - B K)^(2^k): about 12 steps for a 1 ms double integrator with poles at 30 rad/s, where
// the recursion (3.7) itself needs thousands. It needs no inverse of A (a singular A is fine) and
// no eigenvectors. Up to two Newton (Hewer) steps then polish P for up to 24 states (the doubling's
// sums lose digits when P is ill-conditioned). The answer is accepted only when the residual of
// (3.7) is small and A - B K is stable (spectral radius < 1): a system without a stabilising
// solution is refused, not answered.
//
// Setup-time code: it allocates (dynamic Eigen matrices). Controllers solve once, at construction.
#pragma once

#include <Eigen/Core>

#include <stdexcept>

namespace workcell::kernels {

// The equation has no stabilising solution that the doubling found: (A, B) not stabilisable, an
// unobservable mode of (Q, A) on the unit circle, or the iteration did not converge. The message
// says which check failed. (Malformed arguments throw std::invalid_argument instead.)
class RiccatiError : public std::runtime_error {
 public:
  using std::runtime_error::runtime_error;
};

struct DareOptions {
  int max_iterations = 100;           // doubling steps (horizon 2^k: 100 is never the limit for a sane problem)
  double change_tolerance = 1e-13;    // stop when ||H_k+1 - H_k||_1 <= this * ||H_k+1||_1
  double residual_tolerance = 1e-9;   // accept when dare_residual() <= this
};

struct DareSolution {
  Eigen::MatrixXd P;  // n x n, symmetric positive semi-definite: the stationary P_s of (3.7)
  Eigen::MatrixXd K;  // m x n: the gain of (3.8)
  int iterations = 0;
  double residual = 0.0;          // dare_residual() of P
  double spectral_radius = 0.0;   // of A - B K, < 1
};

// A (n x n), B (n x m), Q (n x n, symmetric positive semi-definite), R (m x m, symmetric positive
// definite). Throws std::invalid_argument naming the argument for wrong shapes, non-finite
// entries, an asymmetric Q or R, an indefinite Q or an R that is not positive definite;
// RiccatiError when there is no stabilising solution (see above).
DareSolution solve_lq(const Eigen::MatrixXd& A, const Eigen::MatrixXd& B, const Eigen::MatrixXd& Q,
                      const Eigen::MatrixXd& R, const DareOptions& options = {});

// P alone (the interface of scipy.linalg.solve_discrete_are).
Eigen::MatrixXd solve_discrete_are(const Eigen::MatrixXd& A, const Eigen::MatrixXd& B, const Eigen::MatrixXd& Q,
                                   const Eigen::MatrixXd& R, const DareOptions& options = {});

// K = (R + B^T P B)^-1 B^T P A for a given P, (3.8). Shapes unchecked beyond Eigen's asserts.
Eigen::MatrixXd lq_gain(const Eigen::MatrixXd& A, const Eigen::MatrixXd& B, const Eigen::MatrixXd& R,
                        const Eigen::MatrixXd& P);

// The relative residual of (3.7) at P: ||Q + A^T P A - A^T P B (R + B^T P B)^-1 B^T P A - P||_1
// divided by the sum of the norms of the terms (Q, A^T P A, the correction, P): about machine
// precision for an exact P whatever its scale. Shapes unchecked beyond Eigen's asserts.
double dare_residual(const Eigen::MatrixXd& A, const Eigen::MatrixXd& B, const Eigen::MatrixXd& Q,
                     const Eigen::MatrixXd& R, const Eigen::MatrixXd& P);

}  // namespace workcell::kernels

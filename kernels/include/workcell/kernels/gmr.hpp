// Gaussian mixture regression (thesis 5.3 "Data Regression", eqs. (5.14)-(5.17)): the skill
// model of Fig. 5.6. A mixture over [x; y] (inputs first, e.g. measured force or pose; outputs
// after, e.g. corrective velocity or desired force) is conditioned on the current x:
//   h_k(x) = pi_k N(x; mu_x,k, S_xx,k) / sum_j pi_j N(x; mu_x,j, S_xx,j)
//   y_hat  = sum_k h_k(x) (mu_y,k + S_yx,k S_xx,k^-1 (x - mu_x,k))
// (5.17 writes the responsibility with the conditional Gaussian; the standard GMR used here, as
// in its reference [14], weighs each component by the likelihood of the input.)
//
// One implementation for every user: rt_controller's hybrid-force loop evaluates it at 1 kHz, and
// Python's GmrSkill (workcell._kernels.GmrModel) evaluates the very same code, so a model answers
// the same offline and in the loop. configure() does all the factorisation and checks the model;
// predict(), responsibilities(), mahalanobis(), support() and correction() are allocation-free
// and noexcept.
#pragma once

#include <Eigen/Core>

#include <array>

namespace workcell {
class skill_model_t;
}

namespace workcell::kernels {

class GmrModel {
 public:
  static constexpr int kMaxComponents = 16;
  static constexpr int kMaxDim = 16;  // input_dim + output_dim

  // weights: K priors (>= 0, sum 1 within 1e-6); means: K x D row-major; covariances: K x D x D
  // row-major, D = input_dim + output_dim, inputs first. Each full covariance must be symmetric
  // (within 1e-9 relative) and positive definite, its input block not numerically singular
  // (Cholesky diagonal ratio >= 1e-7). Throws std::invalid_argument naming the component and
  // what is wrong; on a throw the previous model is kept.
  void configure(int num_components, int input_dim, int output_dim, const double* weights,
                 const double* means, const double* covariances);
  // Same, from the LCM message; also checks that its array sizes agree with its dimensions.
  void configure(const workcell::skill_model_t& msg);

  // x: input_dim values; y: output_dim values written. true when y was written; false, y
  // untouched, for a non-finite x, an x so far away that every squared Mahalanobis distance
  // overflows, or no model configured (configured() tells the two apart).
  bool predict(const double* x, double* y) const noexcept;
  // h_k(x) of (5.17), one per stored component (those of weight > 0, in their order; they sum to
  // 1): num_components() values written to h. true / false as predict(), h untouched on false.
  bool responsibilities(const double* x, double* h) const noexcept;

  // The box the mixture covers: per input variable, the smallest mu - 3 sigma and the largest
  // mu + 3 sigma over the components. GMR interpolates within its data; far outside it extrapolates
  // one component's linear regression without bound, so a caller may clamp its queries into this.
  double input_low(int i) const { return input_low_[i]; }
  double input_high(int i) const { return input_high_[i]; }

  // How far x lies from the data the mixture was learned on: the smallest Mahalanobis distance
  // of x to a component's input Gaussian, in that component's standard deviations. +inf for a
  // non-finite x or no model. The box above is per axis; a wrench can be inside it on every axis
  // and still be a combination the demonstrations never showed (e.g. a peg pushing 5 N onto the
  // entrance face with the moment of its rim: axial force as at the bottom, moments as at a wall).
  double mahalanobis(const double* x) const noexcept;
  // The radius of the mixture's support, in Mahalanobis distance: the ellipsoid of a component
  // that holds 99.73 % of it in input_dim dimensions (what +-3 sigma holds in one dimension, the
  // box above). sqrt of the chi-square quantile, tabulated for 1..kMaxDim - 1 inputs.
  double support_radius() const noexcept;
  // How much of GMR's answer at x is backed by demonstrations: 1 within support_radius() of some
  // component, beyond it the Gaussian's own decay relative to that boundary, exp(-(d^2 - r^2) / 2),
  // so the answer fades out smoothly instead of being extrapolated; 0 for a non-finite x or no model.
  double support(const double* x) const noexcept;

  // What a wrench -> twist skill applies at x (rt_controller's hybrid-force loop; GmrSkill.correction):
  // the answer at x clamped into the input box, weighed by support(x) at x itself. The box alone
  // is per axis: a wrench inside it can still be a combination no demonstration showed (resting on
  // a hole's entrance face: the bottom's axial force with a wall's moments), where GMR answers with
  // one component's regression far from its data (a correction that, integrated into the held
  // pose, walked a peg 23-38 mm sideways); outside the demonstrated region the correction fades
  // out. output_dim values written; false, y all zeros, where predict() fails.
  bool correction(const double* x, double* y) const noexcept;

  bool configured() const { return num_components_ > 0; }
  int num_components() const { return num_components_; }  // components with weight > 0
  int input_dim() const { return input_dim_; }
  int output_dim() const { return output_dim_; }

 private:
  using Vec = Eigen::Matrix<double, Eigen::Dynamic, 1, 0, kMaxDim, 1>;
  using Mat = Eigen::Matrix<double, Eigen::Dynamic, Eigen::Dynamic, 0, kMaxDim, kMaxDim>;
  struct Component {
    double log_coeff = 0.0;  // log pi - 0.5 log det S_xx - 0.5 d_x log(2 pi)
    Vec mu_x, mu_y;
    Mat l_inv;       // inverse of the lower Cholesky factor of S_xx: |L^-1 (x - mu)|^2 = Mahalanobis
    Mat regression;  // S_yx S_xx^-1, output_dim x input_dim
  };
  // log(pi_k N(x; mu_x,k, S_xx,k)) per stored component into logw, x - mu_x,k into diff; returns
  // their largest, -inf or NaN where it cannot be evaluated (x not finite, distances overflowed).
  double log_weights(const double* x, std::array<Vec, kMaxComponents>& diff,
                     std::array<double, kMaxComponents>& logw) const noexcept;

  int num_components_ = 0;
  int input_dim_ = 0;
  int output_dim_ = 0;
  std::array<Component, kMaxComponents> components_;
  std::array<double, kMaxDim> input_low_{}, input_high_{};
};

}  // namespace workcell::kernels

// Gaussian mixture regression (5.15)-(5.17); see gmr.hpp.
#include "workcell/kernels/gmr.hpp"

#include <workcell/skill_model_t.hpp>

#include <Eigen/Cholesky>

#include <algorithm>
#include <cmath>
#include <limits>
#include <memory>
#include <stdexcept>
#include <string>
#include <vector>

namespace workcell::kernels {
namespace {

constexpr double kWeightSumTolerance = 1e-6;
constexpr double kSymmetryTolerance = 1e-9;  // relative to the largest |entry|
// Smallest accepted ratio of the Cholesky diagonal of S_xx (~ 1/sqrt(condition)); below it the
// inverse is noise and the responsibilities are meaningless.
constexpr double kMinCholeskyRatio = 1e-7;
// sqrt(chi-square quantile at 0.9973002 = P(|z| <= 3)) for 1 .. 15 degrees of freedom
// (scipy.stats.chi2.ppf).
constexpr std::array<double, GmrModel::kMaxDim - 1> kSupportRadius = {
    3.0, 3.4394, 3.7625, 4.0313, 4.2668, 4.4791, 4.6740, 4.8554,
    5.0256, 5.1866, 5.3398, 5.4861, 5.6265, 5.7615, 5.8919};

[[noreturn]] void fail(const std::string& what) {
  throw std::invalid_argument(what);
}
[[noreturn]] void fail(int k, const std::string& what) {
  fail("component " + std::to_string(k) + ": " + what);
}

}  // namespace

void GmrModel::configure(int K, int dx, int dy, const double* weights, const double* means,
                         const double* covariances) {
  if (K < 1 || K > kMaxComponents) {
    fail("num_components = " + std::to_string(K) + ", must be 1.." + std::to_string(kMaxComponents));
  }
  if (dx < 1 || dy < 1 || dx + dy > kMaxDim) {
    fail("input_dim = " + std::to_string(dx) + ", output_dim = " + std::to_string(dy) +
         ": both must be >= 1 and their sum <= " + std::to_string(kMaxDim));
  }
  if (!weights || !means || !covariances) fail("null weights, means or covariances");
  const int D = dx + dy;

  // Built aside and swapped in at the end, so a rejected model leaves the old one in place.
  auto built = std::make_unique<std::array<Component, kMaxComponents>>();
  int kept = 0;
  double weight_sum = 0.0;
  for (int k = 0; k < K; ++k) {
    const double w = weights[k];
    if (!std::isfinite(w) || w < 0.0) fail(k, "weight " + std::to_string(w) + " is not finite and >= 0");
    weight_sum += w;

    const Eigen::Map<const Eigen::VectorXd> mu(means + static_cast<std::ptrdiff_t>(k) * D, D);
    if (!mu.allFinite()) fail(k, "mean is not finite");
    const Eigen::Map<const Eigen::Matrix<double, Eigen::Dynamic, Eigen::Dynamic, Eigen::RowMajor>> S_raw(
        covariances + static_cast<std::ptrdiff_t>(k) * D * D, D, D);
    if (!S_raw.allFinite()) fail(k, "covariance is not finite");
    const double scale = S_raw.cwiseAbs().maxCoeff();
    if ((S_raw - S_raw.transpose()).cwiseAbs().maxCoeff() > kSymmetryTolerance * scale) {
      fail(k, "covariance is not symmetric");
    }
    const Eigen::MatrixXd S = 0.5 * (S_raw + S_raw.transpose());
    if (Eigen::LLT<Eigen::MatrixXd>(S).info() != Eigen::Success) {
      fail(k, "covariance is not positive definite (Cholesky failed)");
    }
    const Eigen::MatrixXd Sxx = S.topLeftCorner(dx, dx);
    const Eigen::LLT<Eigen::MatrixXd> llt(Sxx);
    const Eigen::VectorXd ldiag = Eigen::MatrixXd(llt.matrixL()).diagonal();
    if (llt.info() != Eigen::Success || ldiag.minCoeff() < kMinCholeskyRatio * ldiag.maxCoeff()) {
      fail(k, "the input block of the covariance is numerically singular (Cholesky diagonal ratio " +
                  std::to_string(ldiag.minCoeff() / ldiag.maxCoeff()) + " < 1e-7)");
    }
    if (w == 0.0) continue;  // never responsible for anything: not stored

    Component& c = (*built)[kept++];
    c.mu_x = mu.head(dx);
    c.mu_y = mu.tail(dy);
    c.l_inv = llt.matrixL().solve(Eigen::MatrixXd::Identity(dx, dx));
    // S_yx S_xx^-1 = (S_xx^-1 S_xy)^T, S_xx symmetric.
    c.regression = llt.solve(S.topRightCorner(dx, dy)).transpose();
    // log(pi N(x)) = log_coeff - 0.5 |L^-1 (x - mu)|^2, with log det S_xx = 2 sum log L_ii.
    c.log_coeff = std::log(w) - ldiag.array().log().sum() - 0.5 * dx * std::log(2.0 * M_PI);
  }
  if (std::abs(weight_sum - 1.0) > kWeightSumTolerance) {
    fail("weights sum to " + std::to_string(weight_sum) + ", must be 1 within 1e-6");
  }

  std::array<double, kMaxDim> low, high;
  low.fill(std::numeric_limits<double>::infinity());
  high.fill(-std::numeric_limits<double>::infinity());
  for (int k = 0; k < K; ++k) {
    if (weights[k] == 0.0) continue;
    for (int i = 0; i < dx; ++i) {
      const double mu = means[static_cast<std::ptrdiff_t>(k) * D + i];
      const double sigma = std::sqrt(covariances[(static_cast<std::ptrdiff_t>(k) * D + i) * D + i]);
      low[i] = std::min(low[i], mu - 3.0 * sigma);
      high[i] = std::max(high[i], mu + 3.0 * sigma);
    }
  }

  components_ = *built;
  input_low_ = low;
  input_high_ = high;
  num_components_ = kept;
  input_dim_ = dx;
  output_dim_ = dy;
}

void GmrModel::configure(const workcell::skill_model_t& m) {
  const std::string what = "skill_model_t '" + m.name + "': ";
  const int K = m.num_components, D = m.dim;
  if (D != m.input_dim + m.output_dim) {
    fail(what + "dim = " + std::to_string(D) + " but input_dim + output_dim = " +
         std::to_string(m.input_dim + m.output_dim));
  }
  if (K < 1 || D < 2) fail(what + "num_components must be >= 1 and dim >= 2");
  if (static_cast<int>(m.weights.size()) != K || static_cast<int>(m.means.size()) != K ||
      static_cast<int>(m.covariances.size()) != K) {
    fail(what + "weights/means/covariances do not have num_components entries");
  }
  std::vector<double> mu, cov;
  mu.reserve(static_cast<std::size_t>(K) * D);
  cov.reserve(static_cast<std::size_t>(K) * D * D);
  for (int k = 0; k < K; ++k) {
    if (static_cast<int>(m.means[k].size()) != D) fail(k, what + "mean does not have dim entries");
    mu.insert(mu.end(), m.means[k].begin(), m.means[k].end());
    if (static_cast<int>(m.covariances[k].size()) != D) fail(k, what + "covariance does not have dim rows");
    for (const auto& row : m.covariances[k]) {
      if (static_cast<int>(row.size()) != D) fail(k, what + "covariance row does not have dim entries");
      cov.insert(cov.end(), row.begin(), row.end());
    }
  }
  configure(K, m.input_dim, m.output_dim, m.weights.data(), mu.data(), cov.data());
}

double GmrModel::mahalanobis(const double* x) const noexcept {
  if (num_components_ == 0) return std::numeric_limits<double>::infinity();
  const Eigen::Map<const Eigen::VectorXd> xm(x, input_dim_);
  if (!xm.allFinite()) return std::numeric_limits<double>::infinity();
  double best = std::numeric_limits<double>::infinity();
  for (int k = 0; k < num_components_; ++k) {
    const Component& c = components_[k];
    const Vec diff = xm - c.mu_x;  // into the fixed-capacity vector first: no heap temporary
    const Vec z = c.l_inv.triangularView<Eigen::Lower>() * diff;
    best = std::min(best, z.squaredNorm());
  }
  return std::sqrt(best);
}

double GmrModel::support_radius() const noexcept {
  return input_dim_ >= 1 ? kSupportRadius[input_dim_ - 1] : 0.0;
}

double GmrModel::support(const double* x) const noexcept {
  const double d = mahalanobis(x);
  if (!std::isfinite(d)) return 0.0;
  const double r = support_radius();
  return d <= r ? 1.0 : std::exp(-0.5 * (d * d - r * r));
}

double GmrModel::log_weights(const double* x, std::array<Vec, kMaxComponents>& diff,
                             std::array<double, kMaxComponents>& logw) const noexcept {
  const Eigen::Map<const Eigen::VectorXd> xm(x, input_dim_);
  if (!xm.allFinite()) return std::numeric_limits<double>::quiet_NaN();
  double max_logw = -std::numeric_limits<double>::infinity();
  for (int k = 0; k < num_components_; ++k) {
    const Component& c = components_[k];
    diff[k] = xm - c.mu_x;
    const Vec z = c.l_inv.triangularView<Eigen::Lower>() * diff[k];
    logw[k] = c.log_coeff - 0.5 * z.squaredNorm();
    if (logw[k] > max_logw) max_logw = logw[k];
  }
  return max_logw;
}

bool GmrModel::responsibilities(const double* x, double* h) const noexcept {
  if (num_components_ == 0) return false;
  std::array<Vec, kMaxComponents> diff;
  std::array<double, kMaxComponents> logw;
  const double max_logw = log_weights(x, diff, logw);
  if (!std::isfinite(max_logw)) return false;
  double sum = 0.0;
  for (int k = 0; k < num_components_; ++k) sum += std::exp(logw[k] - max_logw);
  for (int k = 0; k < num_components_; ++k) h[k] = std::exp(logw[k] - max_logw) / sum;
  return true;
}

bool GmrModel::correction(const double* x, double* y) const noexcept {
  std::array<double, kMaxDim> query;
  for (int i = 0; i < input_dim_; ++i) query[i] = std::clamp(x[i], input_low_[i], input_high_[i]);
  if (!predict(query.data(), y)) {
    std::fill(y, y + output_dim_, 0.0);
    return false;
  }
  const double weight = support(x);
  for (int o = 0; o < output_dim_; ++o) y[o] *= weight;
  return true;
}

bool GmrModel::predict(const double* x, double* y) const noexcept {
  if (num_components_ == 0) return false;
  // Responsibilities in the log domain (log-sum-exp): far from every component each
  // pi_k N(x) underflows to 0, but their ratios stay well defined.
  std::array<Vec, kMaxComponents> diff;
  std::array<double, kMaxComponents> logw;
  const double max_logw = log_weights(x, diff, logw);
  if (!std::isfinite(max_logw)) return false;  // x not finite, or distances overflowed

  // (5.17): y = sum h_k mu_{y|x,k}, with mu_{y|x,k} = mu_y + S_yx S_xx^-1 (x - mu_x).
  Vec acc = Vec::Zero(output_dim_);
  double sum = 0.0;
  for (int k = 0; k < num_components_; ++k) {
    const double h = std::exp(logw[k] - max_logw);  // the largest is exactly 1: sum >= 1
    if (h == 0.0) continue;
    const Component& c = components_[k];
    acc.noalias() += h * c.mu_y;
    acc.noalias() += h * (c.regression * diff[k]);
    sum += h;
  }
  Eigen::Map<Eigen::VectorXd>(y, output_dim_) = acc / sum;
  return true;
}

}  // namespace workcell::kernels

// GmrModel (5.15)-(5.17) against the textbook formula with the explicit inverse and determinant,
// the conditional Gaussian of one component, log-sum-exp far from the data, the model checks,
// the message form, the input box and the support; predict and mahalanobis without allocation.
#include <cstdlib>  // first: defines __GLIBC__ for the allocation counter below

#include "workcell/kernels/gmr.hpp"

#include <workcell/skill_model_t.hpp>

#include <gtest/gtest.h>

#include <Eigen/LU>

#include <algorithm>
#include <cmath>
#include <functional>
#include <limits>
#include <random>
#include <string>
#include <vector>

#include "error_of.hpp"
#include "allocation_counter.hpp"  // after Eigen, whose mm_malloc.h declares posix_memalign first

namespace workcell::kernels {
namespace {

// Counts allocations made by f(); nothing else may run in between (no gtest macros). 0 where
// allocations cannot be counted (sanitizers); the first test says whether they are.
template <typename F>
long allocations_during(F&& f) {
#ifdef WORKCELL_TEST_COUNTS_ALLOCATIONS
  g_allocations = 0;
  g_counting = true;
  f();
  g_counting = false;
  return g_allocations.load();
#else
  f();
  return 0;
#endif
}

using workcell::testing::error_of;

TEST(AllocationCounter, SeesEigenAndOperatorNew) {
#ifndef WORKCELL_TEST_COUNTS_ALLOCATIONS
  GTEST_SKIP() << "allocation counting needs glibc without sanitizers";
#else
  long sink = 0;
  EXPECT_GE(allocations_during([&] { sink += static_cast<long>(std::vector<int>(100).size()); }), 1);
  EXPECT_GE(allocations_during([&] { sink += Eigen::VectorXd::Zero(100).eval().size(); }), 1);
  EXPECT_EQ(sink, 200);
#endif
}

struct RawModel {
  int K = 0, dx = 0, dy = 0;
  std::vector<double> weights, means, covs;
  int D() const { return dx + dy; }
  double& cov(int k, int i, int j) { return covs[(k * D() + i) * D() + j]; }
};

RawModel random_model(int K, int dx, int dy, unsigned seed) {
  std::mt19937 rng(seed);
  std::normal_distribution<double> n(0.0, 1.0);
  std::uniform_real_distribution<double> u(0.2, 1.0);
  RawModel m{K, dx, dy, {}, {}, {}};
  const int D = dx + dy;
  double sum = 0.0;
  for (int k = 0; k < K; ++k) sum += m.weights.emplace_back(u(rng));
  for (double& w : m.weights) w /= sum;
  for (int i = 0; i < K * D; ++i) m.means.push_back(2.0 * n(rng));
  m.covs.resize(static_cast<std::size_t>(K) * D * D);
  for (int k = 0; k < K; ++k) {
    Eigen::MatrixXd A(D, D);
    for (int i = 0; i < D * D; ++i) A(i) = 0.5 * n(rng);
    const Eigen::MatrixXd S = A * A.transpose() + 0.3 * Eigen::MatrixXd::Identity(D, D);
    for (int i = 0; i < D; ++i)
      for (int j = 0; j < D; ++j) m.cov(k, i, j) = S(i, j);
  }
  return m;
}

void configure(GmrModel& g, const RawModel& m) {
  g.configure(m.K, m.dx, m.dy, m.weights.data(), m.means.data(), m.covs.data());
}

// The textbook formula, written out with plain loops and the explicit inverse and determinant:
// y = sum_k [pi_k N_k(x) / sum_j pi_j N_j(x)] (mu_y + S_yx S_xx^-1 (x - mu_x)).
std::vector<double> reference_gmr(RawModel m, const std::vector<double>& x) {
  const int D = m.D();
  std::vector<double> y(m.dy, 0.0), num(m.dy);
  double den = 0.0;
  for (int k = 0; k < m.K; ++k) {
    Eigen::MatrixXd Sxx(m.dx, m.dx);
    for (int i = 0; i < m.dx; ++i)
      for (int j = 0; j < m.dx; ++j) Sxx(i, j) = m.cov(k, i, j);
    const Eigen::MatrixXd inv = Sxx.inverse();
    std::vector<double> d(m.dx), invd(m.dx, 0.0);
    for (int i = 0; i < m.dx; ++i) d[i] = x[i] - m.means[k * D + i];
    double maha = 0.0;
    for (int i = 0; i < m.dx; ++i)
      for (int j = 0; j < m.dx; ++j) {
        invd[i] += inv(i, j) * d[j];
        maha += d[i] * inv(i, j) * d[j];
      }
    const double pdf =
        std::exp(-0.5 * maha) / std::sqrt(std::pow(2.0 * M_PI, m.dx) * Sxx.determinant());
    const double w = m.weights[k] * pdf;
    for (int o = 0; o < m.dy; ++o) {
      double cond = m.means[k * D + m.dx + o];
      for (int i = 0; i < m.dx; ++i) cond += m.cov(k, m.dx + o, i) * invd[i];
      y[o] += w * cond;
    }
    den += w;
  }
  for (double& v : y) v /= den;
  return y;
}

TEST(Gmr, MatchesTheDirectFormulaOnRandomModels) {
  for (unsigned seed : {1u, 2u, 3u}) {
    const RawModel m = random_model(10, 6, 6, seed);
    GmrModel g;
    configure(g, m);
    ASSERT_EQ(g.num_components(), 10);
    std::mt19937 rng(seed + 100);
    std::normal_distribution<double> n(0.0, 1.0);
    for (int trial = 0; trial < 20; ++trial) {
      // Near a random component's input mean, so that several components share responsibility.
      const int k = trial % 10;
      std::vector<double> x(6);
      for (int i = 0; i < 6; ++i) x[i] = m.means[k * 12 + i] + 1.5 * n(rng);
      std::vector<double> y(6);
      ASSERT_EQ(g.predict(x.data(), y.data()), true);
      const std::vector<double> ref = reference_gmr(m, x);
      for (int o = 0; o < 6; ++o) {
        EXPECT_NEAR(y[o], ref[o], 1e-10 * std::max(1.0, std::abs(ref[o]))) << "seed " << seed << " trial " << trial;
      }
    }
  }
}

// h_k(x) = pi_k N_k(x) / sum_j pi_j N_j(x) by the explicit density; a component of weight 0 is
// not stored and gets no entry.
TEST(Gmr, ResponsibilitiesAreTheNormalisedLikelihoods) {
  RawModel m = random_model(4, 3, 2, 5);
  m.weights[3] += m.weights[1];
  m.weights[1] = 0.0;
  GmrModel g;
  configure(g, m);
  ASSERT_EQ(g.num_components(), 3);
  const std::vector<double> x = {0.4, -0.3, 1.1};
  std::vector<double> density;
  for (int k = 0; k < m.K; ++k) {
    if (m.weights[k] == 0.0) continue;
    Eigen::Matrix3d Sxx;
    Eigen::Vector3d d;
    for (int i = 0; i < 3; ++i) {
      d[i] = x[i] - m.means[k * 5 + i];
      for (int j = 0; j < 3; ++j) Sxx(i, j) = m.cov(k, i, j);
    }
    density.push_back(m.weights[k] * std::exp(-0.5 * d.dot(Sxx.inverse() * d)) /
                      std::sqrt(std::pow(2.0 * M_PI, 3) * Sxx.determinant()));
  }
  double total = 0.0;
  for (double v : density) total += v;
  double h[3] = {-1.0, -1.0, -1.0};
  ASSERT_TRUE(g.responsibilities(x.data(), h));
  for (int k = 0; k < 3; ++k) EXPECT_NEAR(h[k], density[k] / total, 1e-12) << k;

  const double nan[3] = {0.0, std::numeric_limits<double>::quiet_NaN(), 0.0};
  double untouched[3] = {7.0, 7.0, 7.0};
  EXPECT_FALSE(g.responsibilities(nan, untouched));
  EXPECT_EQ(untouched[0], 7.0);
  GmrModel empty;
  EXPECT_FALSE(empty.responsibilities(x.data(), untouched));
}

TEST(Gmr, OneComponentIsTheConditionalGaussian) {
  // [x; y] ~ N([1; 2], [[4, 1.2], [1.2, 3]]): E[y | x] = 2 + 1.2 / 4 (x - 1).
  const double w = 1.0, mu[2] = {1.0, 2.0}, S[4] = {4.0, 1.2, 1.2, 3.0};
  GmrModel g;
  g.configure(1, 1, 1, &w, mu, S);
  double x = 3.5, y = 0.0;
  ASSERT_EQ(g.predict(&x, &y), true);
  EXPECT_NEAR(y, 2.0 + 0.3 * 2.5, 1e-15);
}

TEST(Gmr, FarAwayInputStaysFiniteThanksToLogSumExp) {
  const RawModel m = random_model(10, 6, 6, 9);
  GmrModel g;
  configure(g, m);
  const std::vector<double> x(6, 300.0);
  // Every pi_k N_k(x) underflows: the direct formula divides 0 by 0.
  const std::vector<double> naive = reference_gmr(m, x);
  EXPECT_TRUE(std::isnan(naive[0]));
  std::vector<double> y(6);
  ASSERT_EQ(g.predict(x.data(), y.data()), true);
  for (double v : y) EXPECT_TRUE(std::isfinite(v));

  // Inputs whose distances overflow, or NaN, are rejected with y untouched.
  std::vector<double> huge(6, 1e300), nan(6, 0.0);
  nan[3] = std::numeric_limits<double>::quiet_NaN();
  std::vector<double> y2(6, 7.0);
  EXPECT_EQ(g.predict(huge.data(), y2.data()), false);
  EXPECT_EQ(g.predict(nan.data(), y2.data()), false);
  EXPECT_EQ(y2, std::vector<double>(6, 7.0));

  GmrModel empty;
  EXPECT_EQ(empty.predict(x.data(), y2.data()), false);
  EXPECT_EQ(y2, std::vector<double>(6, 7.0));
}

TEST(Gmr, PredictDoesNotAllocate) {
  const RawModel m = random_model(16, 8, 8, 4);
  GmrModel g;
  configure(g, m);
  double x[8] = {0.1, -0.2, 0.3, 0.5, -1.0, 0.7, 0.0, 0.2}, y[8];
  double sum = 0.0;
  const long n = allocations_during([&] {
    for (int i = 0; i < 200; ++i) {
      x[i % 8] += 0.01;
      if (g.predict(x, y) == true) sum += y[0];
    }
  });
  EXPECT_EQ(n, 0);
  EXPECT_TRUE(std::isfinite(sum));
}

TEST(Gmr, RejectsBadModelsNamingTheComponentAndKeepsTheOldOne) {
  const RawModel good = random_model(4, 2, 3, 6);
  GmrModel g;
  configure(g, good);
  const double x[2] = {0.3, -0.4};
  double y_before[3], y_after[3];
  ASSERT_EQ(g.predict(x, y_before), true);

  auto msg_of = [&](const RawModel& m) { return error_of([&] { configure(g, m); }); };
  RawModel m = good;
  // Not positive definite: a negative variance of output 1 in component 2.
  m.cov(2, 3, 3) = -1.0;
  std::string msg = msg_of(m);
  EXPECT_NE(msg.find("component 2: covariance is not positive definite"), std::string::npos) << msg;

  m = good;
  m.weights[1] += 0.1;
  msg = msg_of(m);
  EXPECT_NE(msg.find("weights sum to 1.1"), std::string::npos) << msg;

  m = good;
  m.weights[0] = -m.weights[0];
  EXPECT_NE(msg_of(m).find("component 0: weight"), std::string::npos);

  m = good;
  m.means[1 * 5 + 4] = std::numeric_limits<double>::quiet_NaN();
  EXPECT_NE(msg_of(m).find("component 1: mean is not finite"), std::string::npos);

  m = good;
  m.cov(3, 0, 4) += 0.5;
  EXPECT_NE(msg_of(m).find("component 3: covariance is not symmetric"), std::string::npos);

  m = good;
  m.cov(1, 2, 2) = std::numeric_limits<double>::infinity();
  EXPECT_NE(msg_of(m).find("component 1: covariance is not finite"), std::string::npos);

  m = random_model(17, 2, 3, 1);
  EXPECT_NE(msg_of(m).find("num_components = 17"), std::string::npos);
  m = random_model(2, 10, 7, 1);
  EXPECT_NE(msg_of(m).find("sum <= 16"), std::string::npos);

  // Every rejection left the first model in place.
  ASSERT_EQ(g.predict(x, y_after), true);
  for (int i = 0; i < 3; ++i) EXPECT_EQ(y_after[i], y_before[i]);
}

TEST(Gmr, ConfiguresFromSkillModelMessage) {
  const RawModel m = random_model(5, 3, 2, 8);
  workcell::skill_model_t msg;
  msg.name = "peg_in_hole";
  msg.num_components = 5;
  msg.input_dim = 3;
  msg.output_dim = 2;
  msg.dim = 5;
  msg.variable_names = {"fx", "fy", "fz", "vx", "vy"};
  msg.weights = m.weights;
  for (int k = 0; k < 5; ++k) {
    msg.means.emplace_back(m.means.begin() + k * 5, m.means.begin() + (k + 1) * 5);
    std::vector<std::vector<double>> S(5, std::vector<double>(5));
    for (int i = 0; i < 5; ++i)
      for (int j = 0; j < 5; ++j) S[i][j] = m.covs[(k * 5 + i) * 5 + j];
    msg.covariances.push_back(S);
  }
  GmrModel a, b;
  configure(a, m);
  b.configure(msg);
  const double x[3] = {0.5, -1.0, 2.0};
  double ya[2], yb[2];
  ASSERT_EQ(a.predict(x, ya), true);
  ASSERT_EQ(b.predict(x, yb), true);
  EXPECT_EQ(ya[0], yb[0]);
  EXPECT_EQ(ya[1], yb[1]);

  msg.dim = 6;
  EXPECT_NE(error_of([&] { b.configure(msg); }).find("dim = 6 but input_dim + output_dim = 5"),
            std::string::npos);
  msg.dim = 5;
  msg.covariances[2].pop_back();
  EXPECT_NE(error_of([&] { b.configure(msg); }).find("component 2: skill_model_t 'peg_in_hole': covariance does not have dim rows"),
            std::string::npos);
}

TEST(Gmr, InputBoundsCoverThreeSigmaOfEveryComponent) {
  // Two components over [x; y]: x ~ N(1, 0.5^2) and N(-2, 0.2^2); one without weight is left out.
  const double w[3] = {0.5, 0.5, 0.0}, mu[6] = {1.0, 0.0, -2.0, 1.0, 50.0, 0.0};
  const double S[12] = {0.25, 0.0, 0.0, 1.0, 0.04, 0.0, 0.0, 1.0, 1.0, 0.0, 0.0, 1.0};
  GmrModel g;
  g.configure(3, 1, 1, w, mu, S);
  EXPECT_DOUBLE_EQ(g.input_low(0), -2.0 - 3.0 * 0.2);
  EXPECT_DOUBLE_EQ(g.input_high(0), 1.0 + 3.0 * 0.5);
}

// The smallest Mahalanobis distance to a component's input Gaussian (as the direct formula with the
// explicit inverse gives it) and the support: 1 within the 99.73 % ellipsoid, exp(-(d^2 - r^2)/2)
// beyond, 0 for what cannot be evaluated.
TEST(Gmr, MahalanobisAndSupportSayHowFarAQueryIsFromTheData) {
  const RawModel m = random_model(5, 6, 6, 11);
  GmrModel g;
  configure(g, m);
  EXPECT_DOUBLE_EQ(g.support_radius(), 4.4791);  // sqrt(chi2.ppf(0.9973, 6))
  std::mt19937 rng(12);
  std::normal_distribution<double> n(0.0, 1.0);
  for (int trial = 0; trial < 30; ++trial) {
    std::vector<double> x(6);
    for (int i = 0; i < 6; ++i) x[i] = m.means[(trial % 5) * 12 + i] + (0.5 + trial / 5) * n(rng);
    double best = std::numeric_limits<double>::infinity();
    for (int k = 0; k < m.K; ++k) {
      Eigen::MatrixXd Sxx(6, 6);
      Eigen::VectorXd d(6);
      for (int i = 0; i < 6; ++i) {
        d[i] = x[i] - m.means[k * 12 + i];
        for (int j = 0; j < 6; ++j) Sxx(i, j) = m.covs[(k * 12 + i) * 12 + j];
      }
      best = std::min(best, std::sqrt(d.dot(Sxx.inverse() * d)));
    }
    EXPECT_NEAR(g.mahalanobis(x.data()), best, 1e-9 * best);
    const double r = g.support_radius();
    const double expected = best <= r ? 1.0 : std::exp(-0.5 * (best * best - r * r));
    EXPECT_NEAR(g.support(x.data()), expected, 1e-9);
  }
  // At a component's mean: fully supported; far away: none.
  EXPECT_EQ(g.support(&m.means[0]), 1.0);
  const std::vector<double> far(6, 300.0);
  EXPECT_EQ(g.support(far.data()), 0.0);
  std::vector<double> nan(6, 0.0);
  nan[2] = std::numeric_limits<double>::quiet_NaN();
  EXPECT_EQ(g.support(nan.data()), 0.0);
  GmrModel empty;
  EXPECT_EQ(empty.support(far.data()), 0.0);

  // Inside the per-axis box on every axis, yet far from the data: two correlated inputs.
  const double w = 1.0, mu[3] = {0.0, 0.0, 0.0};
  const double S[9] = {1.0, 0.995, 0.0, 0.995, 1.0, 0.0, 0.0, 0.0, 1.0};
  GmrModel c;
  c.configure(1, 2, 1, &w, mu, S);
  const double along[2] = {1.5, 1.5}, across[2] = {1.5, -1.5};
  EXPECT_LT(along[0], c.input_high(0));
  EXPECT_GT(across[1], c.input_low(1));
  EXPECT_EQ(c.support(along), 1.0);
  EXPECT_NEAR(c.mahalanobis(across), 30.0, 1e-9);
  EXPECT_LT(c.support(across), 1e-100);
  const long allocations = allocations_during([&] { EXPECT_GT(c.mahalanobis(along), 0.0); });
  EXPECT_EQ(allocations, 0);
}

// correction = predict at the query clamped into the box, times the support at the query itself.
TEST(Gmr, CorrectionIsTheClampedAnswerWeighedBySupport) {
  const RawModel m = random_model(5, 6, 6, 13);
  GmrModel g;
  configure(g, m);
  std::mt19937 rng(14);
  std::normal_distribution<double> n(0.0, 1.0);
  for (int trial = 0; trial < 20; ++trial) {
    double x[6], clamped[6], y[6], expected[6];
    for (int i = 0; i < 6; ++i) {
      x[i] = m.means[(trial % 5) * 12 + i] + (1.0 + trial / 4) * n(rng);
      clamped[i] = std::clamp(x[i], g.input_low(i), g.input_high(i));
    }
    ASSERT_TRUE(g.predict(clamped, expected));
    ASSERT_TRUE(g.correction(x, y));
    for (int o = 0; o < 6; ++o) EXPECT_EQ(y[o], expected[o] * g.support(x)) << trial;
  }
  double far[6] = {300, 300, 300, 300, 300, 300}, y[6];
  EXPECT_TRUE(g.correction(far, y));
  for (double v : y) EXPECT_EQ(v, 0.0);  // clamped into the box, but fully faded out
  const long allocations = allocations_during([&] { g.correction(far, y); });
  EXPECT_EQ(allocations, 0);
  double nan[6] = {0, 0, std::numeric_limits<double>::quiet_NaN(), 0, 0, 0}, z[6] = {7, 7, 7, 7, 7, 7};
  EXPECT_FALSE(g.correction(nan, z));
  for (double v : z) EXPECT_EQ(v, 0.0);
}

}  // namespace
}  // namespace workcell::kernels

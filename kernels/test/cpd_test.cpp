// CPD's E-step sums and Gaussian kernel matrix against plain dense references (std::exp, the full
// M x N posterior), the vectorised exponential against std::exp, pruning, the low-rank EM loop
// against a dense EM, the farthest-point landmarks, and the errors.
#include "workcell/kernels/cpd.hpp"

#include <Eigen/Dense>
#include <gtest/gtest.h>

#include <cmath>
#include <limits>
#include <random>
#include <stdexcept>
#include <vector>

using namespace workcell::kernels;

namespace {

struct Cloud {
  std::vector<double> values;
  int count;
  int dims;
  PointSet points() const { return {values.data(), count, dims}; }
};

Cloud random_cloud(std::mt19937& rng, int count, int dims, double spread = 1.0, double offset = 0.0) {
  std::normal_distribution<double> g(offset, spread);
  Cloud c{std::vector<double>(static_cast<std::size_t>(count) * dims), count, dims};
  for (double& v : c.values) v = g(rng);
  return c;
}

// The E-step exactly as pycpd writes it: the full matrix, std::exp, eps for an empty column.
CpdPosteriorSums dense_reference(const Cloud& x, const Cloud& y, double sigma2, double w) {
  const int N = x.count, M = y.count, D = x.dims;
  std::vector<double> P(static_cast<std::size_t>(M) * N);
  const double c = std::pow(2.0 * M_PI * sigma2, D / 2.0) * w / (1.0 - w) * M / N;
  CpdPosteriorSums r;
  r.p1.assign(M, 0.0);
  r.pt1.assign(N, 0.0);
  r.px.assign(static_cast<std::size_t>(M) * D, 0.0);
  for (int n = 0; n < N; ++n) {
    double den = 0.0;
    for (int m = 0; m < M; ++m) {
      double d2 = 0.0;
      for (int k = 0; k < D; ++k) {
        const double diff = x.values[n * D + k] - y.values[m * D + k];
        d2 += diff * diff;
      }
      P[static_cast<std::size_t>(m) * N + n] = std::exp(-d2 / (2.0 * sigma2));
      den += P[static_cast<std::size_t>(m) * N + n];
    }
    r.sum_log_den += std::log((den == 0.0 ? std::numeric_limits<double>::epsilon() : den) + c);
    den = (den == 0.0 ? std::numeric_limits<double>::epsilon() : den) + c;
    double xx = 0.0;
    for (int k = 0; k < D; ++k) xx += x.values[n * D + k] * x.values[n * D + k];
    for (int m = 0; m < M; ++m) {
      const double p = P[static_cast<std::size_t>(m) * N + n] / den;
      r.p1[m] += p;
      r.pt1[n] += p;
      for (int k = 0; k < D; ++k) r.px[m * D + k] += p * x.values[n * D + k];
    }
    r.x_pt1_x += r.pt1[n] * xx;
    r.np += r.pt1[n];
  }
  return r;
}

void expect_close(const std::vector<double>& a, const std::vector<double>& b, double tol, const char* what) {
  ASSERT_EQ(a.size(), b.size()) << what;
  for (std::size_t i = 0; i < a.size(); ++i) {
    EXPECT_NEAR(a[i], b[i], tol * (1.0 + std::abs(b[i]))) << what << "[" << i << "]";
  }
}

void expect_matches_reference(const CpdPosteriorSums& got, const CpdPosteriorSums& want, double tol) {
  expect_close(got.p1, want.p1, tol, "p1");
  expect_close(got.pt1, want.pt1, tol, "pt1");
  expect_close(got.px, want.px, tol, "px");
  EXPECT_NEAR(got.np, want.np, tol * (1.0 + want.np));
  EXPECT_NEAR(got.x_pt1_x, want.x_pt1_x, tol * (1.0 + want.x_pt1_x));
  EXPECT_NEAR(got.sum_log_den, want.sum_log_den, tol * (1.0 + std::abs(want.sum_log_den)));
}

double ulp_distance(double a, double b) {
  if (a == b) return 0.0;
  return std::abs(a - b) / (std::nextafter(std::max(a, b), INFINITY) - std::max(a, b));
}

}  // namespace

TEST(Exp, MatchesStdExpWithinTwoUlp) {
  std::vector<double> x, out;
  for (double v = 0.0; v <= 708.0; v += 0.0137) x.push_back(v);
  std::mt19937 rng(3);
  std::uniform_real_distribution<double> u(0.0, 1.0);
  for (int i = 0; i < 20000; ++i) x.push_back(u(rng) * u(rng));  // many small arguments
  out.resize(x.size());
  exp_of_negated(x.data(), static_cast<int>(x.size()), out.data());
  double worst = 0.0;
  for (std::size_t i = 0; i < x.size(); ++i) worst = std::max(worst, ulp_distance(out[i], std::exp(-x[i])));
  EXPECT_LE(worst, 2.0);
  const double zero = 0.0;
  double one = 0.0;
  exp_of_negated(&zero, 1, &one);
  EXPECT_EQ(one, 1.0);
}

TEST(Exp, FlushesBelowTheSmallestNormalToZero) {
  const std::vector<double> x = {707.9, 708.0, 708.01, 709.0, 745.2, 746.0, 1000.0, 1e6, INFINITY};
  std::vector<double> out(x.size());
  exp_of_negated(x.data(), static_cast<int>(x.size()), out.data());
  for (std::size_t i = 0; i < 2; ++i) EXPECT_LE(ulp_distance(out[i], std::exp(-x[i])), 2.0) << x[i];
  for (std::size_t i = 2; i < x.size(); ++i) EXPECT_EQ(out[i], 0.0) << x[i];
  EXPECT_EQ(kExactCutoff, 708.0);
}

TEST(CpdEStep, MatchesDenseReference) {
  std::mt19937 rng(7);
  for (int dims : {1, 2, 3, 5}) {
    for (double w : {0.0, 0.1, 0.7}) {
      const Cloud x = random_cloud(rng, 157, dims), y = random_cloud(rng, 131, dims, 1.2, 0.3);
      for (double sigma2 : {4.0, 0.3, 0.01}) {
        SCOPED_TRACE("dims " + std::to_string(dims) + " w " + std::to_string(w) + " sigma2 " + std::to_string(sigma2));
        const CpdPosteriorSums want = dense_reference(x, y, sigma2, w);
        expect_matches_reference(cpd_e_step(x.points(), y.points(), sigma2, w), want, 1e-12);
      }
    }
  }
}

TEST(CpdEStep, ThreadsGiveTheSameSums) {
  std::mt19937 rng(11);
  const Cloud x = random_cloud(rng, 1000, 3), y = random_cloud(rng, 900, 3);
  const CpdPosteriorSums want = dense_reference(x, y, 0.05, 0.2);
  for (int threads : {1, 2, 3, 0}) {
    CpdEStepOptions options;
    options.threads = threads;
    SCOPED_TRACE("threads " + std::to_string(threads));
    expect_matches_reference(cpd_e_step(x.points(), y.points(), 0.05, 0.2, options), want, 1e-12);
  }
}

TEST(CpdEStep, ExactCutoffPrunesFarBlocksWithoutChangingTheSums) {
  std::mt19937 rng(5);
  // Two far-apart clusters: at a small sigma most pairs are beyond the exact cutoff.
  Cloud x = random_cloud(rng, 400, 3, 0.1), y = random_cloud(rng, 400, 3, 0.1);
  for (int i = 0; i < 200; ++i) {
    x.values[i * 3] += 5.0;
    y.values[i * 3] += 5.0;
  }
  const double sigma2 = 0.004;
  const CpdPosteriorSums got = cpd_e_step(x.points(), y.points(), sigma2, 0.0);
  expect_matches_reference(got, dense_reference(x, y, sigma2, 0.0), 1e-12);
  EXPECT_LT(got.pairs_evaluated, 400LL * 400 * 6 / 10);
}

TEST(CpdEStep, SmallerCutoffBoundsTheErrorAndSkipsMore) {
  std::mt19937 rng(9);
  const Cloud x = random_cloud(rng, 800, 3), y = random_cloud(rng, 800, 3);
  const double sigma2 = 0.002;
  const CpdPosteriorSums exact = cpd_e_step(x.points(), y.points(), sigma2, 0.1);
  CpdEStepOptions options;
  options.cutoff = 30.0;
  const CpdPosteriorSums pruned = cpd_e_step(x.points(), y.points(), sigma2, 0.1, options);
  // A third of the pairs at most (about 0.3 with leaves of 128 centroids, 0.2 with 32: coarser boxes).
  EXPECT_LT(pruned.pairs_evaluated, exact.pairs_evaluated / 3);
  expect_matches_reference(pruned, exact, 1e-9);
}

TEST(CpdEStep, SinglePrecisionIsCloseToDouble) {
  std::mt19937 rng(17);
  const Cloud x = random_cloud(rng, 700, 3), y = random_cloud(rng, 650, 3);
  CpdEStepOptions options;
  options.single_precision = true;
  for (double sigma2 : {2.0, 0.05, 0.003}) {
    SCOPED_TRACE("sigma2 " + std::to_string(sigma2));
    const CpdPosteriorSums want = dense_reference(x, y, sigma2, 0.1);
    const CpdPosteriorSums got = cpd_e_step(x.points(), y.points(), sigma2, 0.1, options);
    expect_close(got.p1, want.p1, 2e-5, "p1");
    expect_close(got.pt1, want.pt1, 2e-5, "pt1");
    expect_close(got.px, want.px, 2e-5, "px");
    EXPECT_NEAR(got.np, want.np, 2e-5 * want.np);
  }
}

// The late E-steps of the single-precision path (sigma small against the clouds) go through a grid
// of cells of the cutoff distance: the sums are the dense ones to the cutoff's and the single
// precision's error, with the pairs near what the cutoff keeps (the grid's candidates only).
TEST(CpdEStep, SinglePrecisionGridKeepsTheSumsWithFewPairs) {
  std::mt19937 rng(23);
  // Points near a unit sphere (a surface, as the grasping clouds) with a few outliers far out.
  auto shell = [&](int count) {
    Cloud c = random_cloud(rng, count, 3);
    for (int i = 0; i < count; ++i) {
      double* p = c.values.data() + 3 * i;
      const double norm = std::sqrt(p[0] * p[0] + p[1] * p[1] + p[2] * p[2]);
      const double radius = i % 97 == 0 ? 3.0 : 1.0;
      for (int k = 0; k < 3; ++k) p[k] *= radius / norm;
    }
    return c;
  };
  const Cloud x = shell(1200), y = shell(1100);
  CpdEStepOptions options;
  options.single_precision = true;
  options.cutoff = 30.0;
  for (int threads : {1, 2}) {
    options.threads = threads;
    for (double sigma2 : {0.004, 0.0005}) {
      SCOPED_TRACE("sigma2 " + std::to_string(sigma2) + ", threads " + std::to_string(threads));
      const CpdPosteriorSums want = dense_reference(x, y, sigma2, 0.1);
      const CpdPosteriorSums got = cpd_e_step(x.points(), y.points(), sigma2, 0.1, options);
      expect_close(got.p1, want.p1, 2e-5, "p1");
      expect_close(got.pt1, want.pt1, 2e-5, "pt1");
      expect_close(got.px, want.px, 2e-5, "px");
      EXPECT_NEAR(got.np, want.np, 2e-5 * want.np);
      EXPECT_NEAR(got.x_pt1_x, want.x_pt1_x, 2e-5 * want.x_pt1_x);
      EXPECT_NEAR(got.sum_log_den, want.sum_log_den, 2e-5 * (1.0 + std::abs(want.sum_log_den)));
      // Within the cutoff distance r a data point sees the centroids on a disc of radius r of the
      // sphere (area pi r^2 of 4 pi: r^2 / 4 of them); the grid's candidates stay within 4 times that.
      const double r2 = 30.0 * 2.0 * sigma2;
      EXPECT_LT(static_cast<double>(got.pairs_evaluated), 4.0 * (r2 / 4.0) * 1200.0 * 1100.0);
    }
  }
}

TEST(CpdEStep, EmptyColumnCountsAsEpsilonAsInPycpd) {
  // One data point far from every centroid: its column underflows; with w = 0 it gets no mass.
  std::vector<double> x = {0.0, 0.0, 0.0, 100.0, 0.0, 0.0};
  std::vector<double> y = {0.1, 0.0, 0.0, -0.1, 0.0, 0.0};
  const CpdPosteriorSums r = cpd_e_step({x.data(), 2, 3}, {y.data(), 2, 3}, 0.01, 0.0);
  EXPECT_NEAR(r.pt1[0], 1.0, 1e-15);
  EXPECT_EQ(r.pt1[1], 0.0);
  EXPECT_NEAR(r.np, 1.0, 1e-15);
  EXPECT_NEAR(r.p1[0], 0.5, 1e-15);
  EXPECT_TRUE(std::isfinite(r.sum_log_den));
}

TEST(CpdEStep, BadArgumentsAreNamed) {
  std::vector<double> p = {0.0, 0.0, 0.0, 1.0, 1.0, 1.0};
  const PointSet ok{p.data(), 2, 3};
  auto message = [](auto call) {
    try {
      call();
    } catch (const std::invalid_argument& e) {
      return std::string(e.what());
    }
    return std::string("no exception");
  };
  EXPECT_NE(message([&] { cpd_e_step({p.data(), 0, 3}, ok, 1.0, 0.0); }).find("target: the point set is empty"), std::string::npos);
  EXPECT_NE(message([&] { cpd_e_step(ok, {p.data(), 3, 2}, 1.0, 0.0); }).find("different dimensions"), std::string::npos);
  EXPECT_NE(message([&] { cpd_e_step(ok, ok, 0.0, 0.0); }).find("sigma2"), std::string::npos);
  EXPECT_NE(message([&] { cpd_e_step(ok, ok, NAN, 0.0); }).find("sigma2"), std::string::npos);
  EXPECT_NE(message([&] { cpd_e_step(ok, ok, 1.0, 1.0); }).find("w:"), std::string::npos);
  CpdEStepOptions bad;
  bad.threads = -1;
  EXPECT_NE(message([&] { cpd_e_step(ok, ok, 1.0, 0.0, bad); }).find("threads"), std::string::npos);
  std::vector<double> q = p;
  q[4] = NAN;
  EXPECT_NE(message([&] { cpd_e_step(ok, {q.data(), 2, 3}, 1.0, 0.0); }).find("moving: non-finite coordinate at point 1, dimension 1"),
            std::string::npos);
  double out[4];
  EXPECT_NE(message([&] { gaussian_kernel_matrix(ok, ok, 0.0, out); }).find("beta"), std::string::npos);
}

TEST(GaussianKernelMatrix, MatchesReference) {
  std::mt19937 rng(13);
  const Cloud a = random_cloud(rng, 150, 3), b = random_cloud(rng, 170, 3);
  for (int threads : {1, 2}) {
    std::vector<double> G(150 * 170);
    gaussian_kernel_matrix(a.points(), b.points(), 0.7, G.data(), threads);
    for (int i = 0; i < 150; ++i) {
      for (int j = 0; j < 170; ++j) {
        double d2 = 0.0;
        for (int k = 0; k < 3; ++k) d2 += (a.values[i * 3 + k] - b.values[j * 3 + k]) * (a.values[i * 3 + k] - b.values[j * 3 + k]);
        const double want = std::exp(-d2 / (2 * 0.49));
        ASSERT_NEAR(G[i * 170 + j], want, 1e-15 + 4e-16 * want) << i << "," << j;
      }
    }
  }
}

namespace {

// The non-rigid EM with the full G, dense: the reference E-step above and
// (d(P1) G + lam sigma^2 I) W = P X - d(P1) Y solved by LU, T(Y) = Y + G W, the paper's eq. 23.
std::vector<double> dense_em(const Cloud& x, const Cloud& y, const Eigen::MatrixXd& G, double lam, double sigma2,
                             double w, double tolerance, int& iterations) {
  const int M = y.count, D = y.dims;
  Eigen::Map<const Eigen::Matrix<double, Eigen::Dynamic, Eigen::Dynamic, Eigen::RowMajor>> Y(y.values.data(), M, D);
  Eigen::MatrixXd moved = Y;
  Cloud current = y;
  double change = INFINITY;
  iterations = 0;
  while (iterations < 100 && change > tolerance) {
    for (int m = 0; m < M; ++m) {
      for (int k = 0; k < D; ++k) current.values[m * D + k] = moved(m, k);
    }
    const CpdPosteriorSums e = dense_reference(x, current, sigma2, w);
    Eigen::Map<const Eigen::VectorXd> p1(e.p1.data(), M);
    Eigen::Map<const Eigen::Matrix<double, Eigen::Dynamic, Eigen::Dynamic, Eigen::RowMajor>> PX(e.px.data(), M, D);
    Eigen::MatrixXd A = p1.asDiagonal() * G;
    A.diagonal().array() += lam * sigma2;
    const Eigen::MatrixXd W = A.partialPivLu().solve(PX - p1.asDiagonal() * Y);
    moved = Y + G * W;
    const double previous = sigma2;
    sigma2 = (e.x_pt1_x - 2.0 * (moved.array() * PX.array()).sum() + p1.dot(moved.rowwise().squaredNorm())) / (e.np * D);
    change = std::abs(sigma2 - previous);
    ++iterations;
  }
  std::vector<double> out(static_cast<std::size_t>(M) * D);
  for (int m = 0; m < M; ++m) {
    for (int k = 0; k < D; ++k) out[m * D + k] = moved(m, k);
  }
  return out;
}

}  // namespace

TEST(CpdLowRankEm, WithEveryEigenpairIsTheDenseEm) {
  std::mt19937 rng(23);
  const Cloud x = random_cloud(rng, 120, 3), y = random_cloud(rng, 100, 3, 0.8, 0.2);
  const int M = y.count;
  std::vector<double> g(static_cast<std::size_t>(M) * M);
  gaussian_kernel_matrix(y.points(), y.points(), 1.5, g.data());
  const Eigen::MatrixXd G = Eigen::Map<Eigen::Matrix<double, Eigen::Dynamic, Eigen::Dynamic, Eigen::RowMajor>>(g.data(), M, M);
  // G = Q diag(values) Q^T with the eigenpairs that are numerically positive (the rest is noise).
  Eigen::SelfAdjointEigenSolver<Eigen::MatrixXd> eig(G);
  std::vector<int> keep;
  for (int i = 0; i < M; ++i) {
    if (eig.eigenvalues()(i) > 1e-10 * eig.eigenvalues().maxCoeff()) keep.push_back(i);
  }
  const int K = static_cast<int>(keep.size());
  std::vector<double> Q(static_cast<std::size_t>(M) * K), values(K);
  for (int j = 0; j < K; ++j) {
    values[j] = eig.eigenvalues()(keep[j]);
    for (int m = 0; m < M; ++m) Q[static_cast<std::size_t>(m) * K + j] = eig.eigenvectors()(m, keep[j]);
  }
  CpdLowRankEmOptions options;
  options.lam = 2.0;
  options.tolerance = 1e-4;
  options.e_step.threads = 2;
  CpdWorkspace workspace;
  CpdLowRankEmResult got;
  cpd_low_rank_em(x.points(), y.points(), Q.data(), values.data(), K, 1.0, 0.1, options, workspace, got);
  int iterations = 0;
  const std::vector<double> want = dense_em(x, y, G, options.lam, 1.0, 0.1, options.tolerance, iterations);
  EXPECT_EQ(got.iterations, iterations);
  EXPECT_TRUE(got.converged);
  EXPECT_EQ(got.sigma2_history.size(), static_cast<std::size_t>(iterations) + 1);
  expect_close(got.moved, want, 1e-7, "moved");
  // The field's weights reproduce T(Y) = Y + G W.
  for (int m = 0; m < M; ++m) {
    for (int k = 0; k < 3; ++k) {
      double v = y.values[m * 3 + k];
      for (int j = 0; j < M; ++j) v += G(m, j) * got.weights[j * 3 + k];
      EXPECT_NEAR(v, got.moved[m * 3 + k], 1e-7) << m;
    }
  }
}

// The coarse phase: the first iterations on clusters of the target, the rest (and the convergence
// test) on every point; the registration stays close to the EM on every point, with fewer pairs.
TEST(CpdLowRankEm, CoarsePhaseStaysCloseToTheFullEm) {
  std::mt19937 rng(31);
  const Cloud x = random_cloud(rng, 900, 3), y = random_cloud(rng, 300, 3, 0.8, 0.2);
  const int M = y.count;
  std::vector<double> g(static_cast<std::size_t>(M) * M);
  gaussian_kernel_matrix(y.points(), y.points(), 2.0, g.data());
  const Eigen::MatrixXd G = Eigen::Map<Eigen::Matrix<double, Eigen::Dynamic, Eigen::Dynamic, Eigen::RowMajor>>(g.data(), M, M);
  Eigen::SelfAdjointEigenSolver<Eigen::MatrixXd> eig(G);
  std::vector<double> Q, values;
  for (int i = 0; i < M; ++i) {
    if (eig.eigenvalues()(i) <= 1e-8 * eig.eigenvalues().maxCoeff()) continue;
    values.push_back(eig.eigenvalues()(i));
  }
  const int K = static_cast<int>(values.size());
  Q.resize(static_cast<std::size_t>(M) * K);
  for (int j = 0, col = 0; col < M; ++col) {
    if (eig.eigenvalues()(col) <= 1e-8 * eig.eigenvalues().maxCoeff()) continue;
    for (int m = 0; m < M; ++m) Q[static_cast<std::size_t>(m) * K + j] = eig.eigenvectors()(m, col);
    ++j;
  }
  CpdLowRankEmOptions options;
  options.e_step.single_precision = true;
  options.e_step.cutoff = 30.0;
  CpdWorkspace workspace;
  CpdLowRankEmResult full, coarse, never;
  cpd_low_rank_em(x.points(), y.points(), Q.data(), values.data(), K, 2.0, 0.0, options, workspace, full);
  options.coarse_clusters = 225;
  options.coarse_ratio = 10.0;  // a volume, not a surface: clusters of 4 are wide
  cpd_low_rank_em(x.points(), y.points(), Q.data(), values.data(), K, 2.0, 0.0, options, workspace, coarse);
  EXPECT_GT(coarse.coarse_iterations, 0);
  EXPECT_LT(coarse.coarse_iterations, coarse.iterations);  // it ends on every point
  EXPECT_TRUE(coarse.converged);
  EXPECT_LT(coarse.pairs_evaluated, full.pairs_evaluated);
  double worst = 0.0;
  for (std::size_t i = 0; i < full.moved.size(); ++i) worst = std::max(worst, std::abs(coarse.moved[i] - full.moved[i]));
  EXPECT_LT(worst, 1e-2);  // the clouds' spread is 1
  EXPECT_NEAR(coarse.sigma2_history.back(), full.sigma2_history.back(), 1e-2 * full.sigma2_history.back());
  // A ratio no sigma^2 reaches: no coarse iteration, the full EM itself.
  options.coarse_ratio = 1e12;
  cpd_low_rank_em(x.points(), y.points(), Q.data(), values.data(), K, 2.0, 0.0, options, workspace, never);
  EXPECT_EQ(never.coarse_iterations, 0);
  EXPECT_EQ(never.moved, full.moved);
  options.coarse_clusters = -1;
  EXPECT_THROW(cpd_low_rank_em(x.points(), y.points(), Q.data(), values.data(), K, 2.0, 0.0, options, workspace, never),
               std::invalid_argument);
}

TEST(CpdLowRankEm, BadArgumentsAreNamed) {
  std::mt19937 rng(29);
  const Cloud x = random_cloud(rng, 20, 3), y = random_cloud(rng, 10, 3);
  std::vector<double> Q(10 * 2, 0.3), values = {1.0, 0.5};
  CpdWorkspace workspace;
  CpdLowRankEmResult out;
  auto message = [&](CpdLowRankEmOptions options, const std::vector<double>& q, const std::vector<double>& v, int rank,
                     double sigma2, const double* start = nullptr) {
    try {
      cpd_low_rank_em(x.points(), y.points(), q.data(), v.data(), rank, sigma2, 0.0, options, workspace, out, start);
    } catch (const std::invalid_argument& e) {
      return std::string(e.what());
    }
    return std::string("no exception");
  };
  const CpdLowRankEmOptions ok;
  EXPECT_EQ(message(ok, Q, values, 2, 1.0), "no exception");
  EXPECT_NE(message(ok, Q, values, 0, 1.0).find("rank"), std::string::npos);
  EXPECT_NE(message(ok, Q, {1.0, 0.0}, 2, 1.0).find("values: entry 1"), std::string::npos);
  std::vector<double> bad = Q;
  bad[7] = NAN;
  EXPECT_NE(message(ok, bad, values, 2, 1.0).find("vectors: non-finite entry at row 3"), std::string::npos);
  EXPECT_NE(message(ok, Q, values, 2, -1.0).find("sigma2"), std::string::npos);
  CpdLowRankEmOptions o = ok;
  o.lam = 0.0;
  EXPECT_NE(message(o, Q, values, 2, 1.0).find("lam"), std::string::npos);
  o = ok;
  o.max_iterations = -1;
  EXPECT_NE(message(o, Q, values, 2, 1.0).find("max_iterations"), std::string::npos);
  std::vector<double> start = y.values;
  start[5] = INFINITY;
  EXPECT_NE(message(ok, Q, values, 2, 1.0, start.data()).find("start: non-finite coordinate at point 1"), std::string::npos);
  o = ok;
  o.max_iterations = 0;  // no iteration: T(Y) is the start
  start[5] = 0.25;
  EXPECT_EQ(message(o, Q, values, 2, 1.0, start.data()), "no exception");
  EXPECT_EQ(out.moved, start);
  EXPECT_EQ(out.iterations, 0);
}

TEST(FarthestPoints, EachIsTheFarthestFromThoseBefore) {
  std::mt19937 rng(31);
  const Cloud c = random_cloud(rng, 300, 3);
  const std::vector<int> chosen = farthest_points(c.points(), 40);
  ASSERT_EQ(chosen.size(), 40u);
  auto d2 = [&](int i, int j) {
    double s = 0.0;
    for (int k = 0; k < 3; ++k) s += (c.values[i * 3 + k] - c.values[j * 3 + k]) * (c.values[i * 3 + k] - c.values[j * 3 + k]);
    return s;
  };
  for (std::size_t t = 1; t < chosen.size(); ++t) {
    auto nearest = [&](int i) {
      double best = INFINITY;
      for (std::size_t u = 0; u < t; ++u) best = std::min(best, d2(i, chosen[u]));
      return best;
    };
    const double mine = nearest(chosen[t]);
    for (int i = 0; i < c.count; ++i) ASSERT_LE(nearest(i), mine) << "step " << t << ", point " << i;
  }
  EXPECT_EQ(farthest_points(c.points(), 1000).size(), 300u);
  EXPECT_EQ(farthest_points(c.points(), 40), chosen);  // deterministic
}

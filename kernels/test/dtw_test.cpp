// DTW (5.1)-(5.6) against an exhaustive search over every admissible warping path, on small series.
#include <cstdlib>

#include "allocation_counter.hpp"
#include "error_of.hpp"
#include "workcell/kernels/dtw.hpp"

#include <gtest/gtest.h>

#include <cmath>
#include <functional>
#include <limits>
#include <random>
#include <stdexcept>
#include <string>
#include <vector>

using namespace workcell::kernels;

namespace {

struct Data {
  std::vector<double> values;
  int length;
  int dims;
  Series series() const { return {values.data(), length, dims}; }
};

Data random_series(std::mt19937& rng, int length, int dims, bool integers = false) {
  std::uniform_real_distribution<double> u(-2.0, 2.0);
  std::uniform_int_distribution<int> k(-3, 3);
  Data d{std::vector<double>(static_cast<std::size_t>(length) * dims), length, dims};
  for (double& v : d.values) v = integers ? k(rng) : u(rng);
  return d;
}

double local_cost(const Data& a, int i, const Data& b, int j, LocalCost cost) {
  double sum = 0.0;
  for (int k = 0; k < a.dims; ++k) {
    const double diff = a.values[i * a.dims + k] - b.values[j * b.dims + k];
    sum += diff * diff;
  }
  return cost == LocalCost::kEuclidean ? std::sqrt(sum) : sum;
}

// Every path from (0, 0) to (n-1, m-1) with unit monotone steps (5.2)-(5.5) inside the band (5.6),
// each summed from its start in order; the smallest sum.
double brute_force(const Data& a, const Data& b, const DtwOptions& options) {
  const int n = a.length, m = b.length;
  double best = std::numeric_limits<double>::infinity();
  std::function<void(int, int, double)> walk = [&](int i, int j, double sum) {
    if (options.window && std::abs(i - j) > *options.window) return;
    sum += local_cost(a, i, b, j, options.local_cost);
    if (i == n - 1 && j == m - 1) {
      best = std::min(best, sum);
      return;
    }
    if (i + 1 < n && j + 1 < m) walk(i + 1, j + 1, sum);
    if (i + 1 < n) walk(i + 1, j, sum);
    if (j + 1 < m) walk(i, j + 1, sum);
  };
  walk(0, 0, 0.0);
  return best;
}

double path_cost(const Data& a, const Data& b, const std::vector<WarpingStep>& path, LocalCost cost) {
  double sum = 0.0;
  for (const auto& p : path) sum += local_cost(a, p.i, b, p.j, cost);
  return sum;
}

void expect_admissible(const std::vector<WarpingStep>& path, int n, int m, const DtwOptions& options) {
  ASSERT_FALSE(path.empty());
  EXPECT_EQ(path.front().i, 0);  // (5.2)
  EXPECT_EQ(path.front().j, 0);
  EXPECT_EQ(path.back().i, n - 1);  // (5.3)
  EXPECT_EQ(path.back().j, m - 1);
  for (std::size_t k = 1; k < path.size(); ++k) {
    const int di = path[k].i - path[k - 1].i, dj = path[k].j - path[k - 1].j;
    EXPECT_TRUE(di >= 0 && dj >= 0 && di <= 1 && dj <= 1 && di + dj > 0) << "step " << k;  // (5.4), (5.5)
  }
  if (options.window) {
    for (const auto& p : path) EXPECT_LE(std::abs(p.i - p.j), *options.window);  // (5.6)
  }
}

// DTW's argument checks throw std::invalid_argument.
constexpr auto error_of = &workcell::testing::error_of<std::invalid_argument>;

}  // namespace

TEST(Dtw, EqualsExhaustiveSearchExactly) {
  std::mt19937 rng(7);
  DtwWorkspace ws;
  std::vector<WarpingStep> path;
  int compared = 0;
  for (int trial = 0; trial < 120; ++trial) {
    const int n = 1 + trial % 6, m = 1 + (trial / 6) % 6, dims = 1 + trial % 3;
    const Data a = random_series(rng, n, dims, trial % 2 == 0), b = random_series(rng, m, dims, trial % 2 == 0);
    for (const LocalCost cost : {LocalCost::kEuclidean, LocalCost::kSquaredEuclidean}) {
      for (const int r : {-1, 0, 1, 2, 3}) {
        DtwOptions options;
        options.local_cost = cost;
        if (r >= 0) options.window = r;
        if (r >= 0 && r < std::abs(n - m)) continue;  // no path: tested below
        const double expected = brute_force(a, b, options);
        EXPECT_EQ(dtw_cost(a.series(), b.series(), options, ws), expected) << "n " << n << " m " << m << " r " << r;
        EXPECT_EQ(dtw_path(a.series(), b.series(), options, ws, path), expected);
        expect_admissible(path, n, m, options);
        EXPECT_EQ(path_cost(a, b, path, cost), expected);
        ++compared;
      }
    }
  }
  EXPECT_GT(compared, 600);
}

TEST(Dtw, WindowZeroIsTheDiagonal) {
  std::mt19937 rng(3);
  const Data a = random_series(rng, 40, 2), b = random_series(rng, 40, 2);
  DtwOptions options;
  options.window = 0;
  const DtwResult result = dtw(a.series(), b.series(), options);
  ASSERT_EQ(result.path.size(), 40u);
  double sum = 0.0;
  for (int i = 0; i < 40; ++i) {
    EXPECT_EQ(result.path[i].i, i);
    EXPECT_EQ(result.path[i].j, i);
    sum += local_cost(a, i, b, i, LocalCost::kEuclidean);
  }
  EXPECT_EQ(result.cost, sum);
}

TEST(Dtw, RecoversAKnownTimeWarp) {
  // b is a with every sample of the second half repeated: the path follows the repetition at zero cost.
  std::vector<double> va, vb;
  for (int i = 0; i < 20; ++i) va.push_back(std::sin(0.4 * i) + 0.1 * i);
  for (int i = 0; i < 20; ++i) {
    vb.push_back(va[i]);
    if (i >= 10) vb.push_back(va[i]);
  }
  const DtwResult result = dtw({va.data(), 20, 1}, {vb.data(), 30, 1});
  EXPECT_EQ(result.cost, 0.0);
  for (const auto& p : result.path) EXPECT_EQ(va[p.i], vb[p.j]);
}

TEST(Dtw, WindowWideEnoughChangesNothing) {
  std::mt19937 rng(11);
  const Data a = random_series(rng, 60, 3), b = random_series(rng, 50, 3);
  DtwOptions wide;
  wide.window = 60;
  EXPECT_EQ(dtw_cost(a.series(), b.series(), wide), dtw_cost(a.series(), b.series()));
  DtwOptions narrow;
  narrow.window = 12;
  EXPECT_GE(dtw_cost(a.series(), b.series(), narrow), dtw_cost(a.series(), b.series()));
}

TEST(Dtw, LongSeriesPathCostMatchesCost) {
  std::mt19937 rng(5);
  const Data a = random_series(rng, 700, 12), b = random_series(rng, 650, 12);
  DtwOptions options;
  options.window = 80;
  DtwWorkspace ws;
  std::vector<WarpingStep> path;
  const double cost = dtw_path(a.series(), b.series(), options, ws, path);
  EXPECT_EQ(cost, dtw_cost(a.series(), b.series(), options, ws));
  expect_admissible(path, 700, 650, options);
  EXPECT_EQ(path_cost(a, b, path, LocalCost::kEuclidean), cost);
}

TEST(Dtw, ReusedWorkspaceDoesNotAllocate) {
#ifndef WORKCELL_TEST_COUNTS_ALLOCATIONS
  GTEST_SKIP() << "allocation counting needs glibc without sanitizers";
#else
  std::mt19937 rng(9);
  const Data a = random_series(rng, 300, 6), b = random_series(rng, 280, 6);
  DtwOptions options;
  options.window = 30;
  DtwWorkspace ws;
  std::vector<WarpingStep> path;
  dtw_path(a.series(), b.series(), options, ws, path);  // grows the buffers once
  g_allocations = 0;
  g_counting = true;
  const double c1 = dtw_cost(a.series(), b.series(), options, ws);
  const double c2 = dtw_path(a.series(), b.series(), options, ws, path);
  const double c3 = dtw_cost({a.values.data(), 100, 6}, {b.values.data(), 90, 6}, options, ws);  // smaller
  g_counting = false;
  EXPECT_EQ(g_allocations.load(), 0);
  EXPECT_EQ(c1, c2);
  EXPECT_GT(c3, 0.0);
#endif
}

TEST(Dtw, BadInputNamesTheArgument) {
  std::vector<double> v(12, 1.0), w(12, 1.0);
  EXPECT_NE(error_of([&] { dtw_cost({v.data(), 0, 1}, {w.data(), 3, 1}); }).find("a: the series is empty"), std::string::npos);
  EXPECT_NE(error_of([&] { dtw_cost({v.data(), 3, 1}, {nullptr, 3, 1}); }).find("b: null data"), std::string::npos);
  EXPECT_NE(error_of([&] { dtw_cost({v.data(), 4, 3}, {w.data(), 6, 2}); }).find("different dimensions (3 and 2)"),
            std::string::npos);
  w[7] = std::nan("");
  EXPECT_NE(error_of([&] { dtw_cost({v.data(), 6, 2}, {w.data(), 6, 2}); }).find("b: non-finite value at sample 3, dimension 1"),
            std::string::npos);
  DtwOptions negative;
  negative.window = -1;
  EXPECT_NE(error_of([&] { dtw_cost({v.data(), 6, 1}, {v.data(), 6, 1}, negative); }).find("window: r = -1, must be >= 0"),
            std::string::npos);
  DtwOptions narrow;
  narrow.window = 2;
  EXPECT_NE(error_of([&] { dtw_cost({v.data(), 10, 1}, {v.data(), 5, 1}, narrow); })
                .find("narrower than the length difference |n - m| = 5"),
            std::string::npos);
}

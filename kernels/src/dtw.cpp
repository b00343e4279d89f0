// Dynamic time warping (5.1)-(5.6) over anti-diagonals; see dtw.hpp.
//
// Cell (i, j) lies on anti-diagonal s = i + j. Its three predecessors (i-1, j-1), (i-1, j) and
// (i, j-1) lie on s - 2, s - 1 and s - 1, so a whole anti-diagonal is computed at once from the
// two before it. Each anti-diagonal is stored by row i at index i + 1 of its buffer, so that row
// -1 is index 0; the cells just outside the band hold +inf, which keeps every read in range and
// every out-of-band predecessor out of the minimum without a branch. Diagonal "-2" holds 0 at row
// -1: the start cell (0, 0) then costs just its local cost (5.2).
//
// b is stored reversed in time, so that b_{s-i} for consecutive rows i is a contiguous, ascending
// run, and both series are stored by dimension: the local-cost loop then reads contiguous memory
// and vectorises.
#include "workcell/kernels/dtw.hpp"

#include <algorithm>
#include <cmath>
#include <limits>
#include <stdexcept>
#include <string>

namespace workcell::kernels {
namespace {

constexpr double kInf = std::numeric_limits<double>::infinity();

// The predecessor chosen for a cell, stored per band cell for the backtrack.
enum Step : std::uint8_t { kDiagonal = 0, kAlongA = 1, kAlongB = 2 };

[[noreturn]] void fail(const std::string& what) { throw std::invalid_argument(what); }

void check_series(const Series& s, const char* name) {
  if (s.length < 1) fail(std::string(name) + ": the series is empty (length " + std::to_string(s.length) + ")");
  if (s.dims < 1) fail(std::string(name) + ": dims = " + std::to_string(s.dims) + ", must be >= 1");
  if (s.data == nullptr) fail(std::string(name) + ": null data");
  const long count = static_cast<long>(s.length) * s.dims;
  for (long k = 0; k < count; ++k) {
    if (!std::isfinite(s.data[k])) {
      fail(std::string(name) + ": non-finite value at sample " + std::to_string(k / s.dims) + ", dimension " +
           std::to_string(k % s.dims));
    }
  }
}

void check_arguments(const Series& a, const Series& b, const DtwOptions& options) {
  check_series(a, "a");
  check_series(b, "b");
  if (a.dims != b.dims) {
    fail("a and b have different dimensions (" + std::to_string(a.dims) + " and " + std::to_string(b.dims) + ")");
  }
  if (options.window) {
    const int r = *options.window;
    if (r < 0) fail("window: r = " + std::to_string(r) + ", must be >= 0");
    const int gap = std::abs(a.length - b.length);
    if (r < gap) {
      fail("window: r = " + std::to_string(r) + " is narrower than the length difference |n - m| = " +
           std::to_string(gap) + " (n = " + std::to_string(a.length) + ", m = " + std::to_string(b.length) +
           "): no warping path ends at (n-1, m-1) inside the band (5.3), (5.6)");
    }
  }
}

int floor_half(int x) { return x >= 0 ? x / 2 : -((-x + 1) / 2); }

// The loops below are where the time goes. On x86-64 each is compiled twice, for AVX2 and for the
// baseline, and the loader picks the one the processor runs (GCC/Clang target_clones): a portable
// binary that uses 4-wide vectors where it can. Neither version fuses multiply and add
// (-ffp-contract=off), so both round exactly as scalar code does.
#if defined(__x86_64__) && defined(__GNUC__) && defined(__ELF__)
#define WORKCELL_KERNELS_CLONES __attribute__((target_clones("avx2", "default")))
#else
#define WORKCELL_KERNELS_CLONES
#endif

// c[t] = |a[t] - b[t]|: the Euclidean local cost of 1-D series.
WORKCELL_KERNELS_CLONES
void absolute_differences(const double* __restrict a, const double* __restrict b, int count, double* __restrict c) {
  for (int t = 0; t < count; ++t) c[t] = std::fabs(a[t] - b[t]);
}

// c[t] = sum_k (a[k * a_stride + t] - b[k * b_stride + t])^2, summed k = 0, 1, ..., d-1 in order
// (exact equality with a plain reference). Dimensions go four at a time, so that one pass over
// the diagonal does four dimensions' work per load and store of c.
WORKCELL_KERNELS_CLONES
void squared_distances(const double* __restrict a, std::size_t a_stride, const double* __restrict b,
                       std::size_t b_stride, int d, int count, double* __restrict c) {
  int k = 0;
  for (; k + 4 <= d; k += 4) {
    const double *a0 = a + k * a_stride, *a1 = a0 + a_stride, *a2 = a1 + a_stride, *a3 = a2 + a_stride;
    const double *b0 = b + k * b_stride, *b1 = b0 + b_stride, *b2 = b1 + b_stride, *b3 = b2 + b_stride;
    if (k == 0) {
      for (int t = 0; t < count; ++t) {
        const double d0 = a0[t] - b0[t], d1 = a1[t] - b1[t], d2 = a2[t] - b2[t], d3 = a3[t] - b3[t];
        c[t] = d0 * d0 + d1 * d1 + d2 * d2 + d3 * d3;  // left to right: ((d0^2 + d1^2) + d2^2) + d3^2
      }
    } else {
      for (int t = 0; t < count; ++t) {
        const double d0 = a0[t] - b0[t], d1 = a1[t] - b1[t], d2 = a2[t] - b2[t], d3 = a3[t] - b3[t];
        c[t] = c[t] + d0 * d0 + d1 * d1 + d2 * d2 + d3 * d3;
      }
    }
  }
  for (; k < d; ++k) {
    const double *ak = a + k * a_stride, *bk = b + k * b_stride;
    if (k == 0) {
      for (int t = 0; t < count; ++t) c[t] = (ak[t] - bk[t]) * (ak[t] - bk[t]);
    } else {
      for (int t = 0; t < count; ++t) c[t] = c[t] + (ak[t] - bk[t]) * (ak[t] - bk[t]);
    }
  }
}

WORKCELL_KERNELS_CLONES
void square_roots(double* c, int count) {
  for (int t = 0; t < count; ++t) c[t] = std::sqrt(c[t]);
}

// D(i, j) = c(i, j) + min(D(i-1, j-1), D(i-1, j), D(i, j-1)) along one anti-diagonal: out, up
// and diag are its rows first-1.. of the diagonals s, s-1 and s-2 (left is up shifted by one row).
WORKCELL_KERNELS_CLONES
void accumulate(const double* __restrict c, int count, double* __restrict out, const double* __restrict up,
                const double* __restrict diag) {
  const double* __restrict left = up + 1;
  for (int t = 0; t < count; ++t) {
    const double along = up[t] < left[t] ? up[t] : left[t];
    const double best = diag[t] < along ? diag[t] : along;
    out[t] = c[t] + best;
  }
}

// The predecessor each cell of the anti-diagonal took (same arguments as accumulate). Ties prefer
// the diagonal, then the step along a, then along b (dtw.hpp).
WORKCELL_KERNELS_CLONES
void record_steps(int count, const double* __restrict up, const double* __restrict diag, std::uint8_t* __restrict steps) {
  const double* __restrict left = up + 1;
  for (int t = 0; t < count; ++t) {
    const double along = up[t] < left[t] ? up[t] : left[t];
    steps[t] = diag[t] <= along ? kDiagonal : (up[t] <= left[t] ? kAlongA : kAlongB);
  }
}

}  // namespace

// The engine is a friend of DtwWorkspace: it alone touches the buffers.
struct DtwEngine {
  const Series& a;
  const Series& b;
  DtwWorkspace& ws;
  int n, m, d, r;  // r: the window, or a value that never constrains

  DtwEngine(const Series& a_, const Series& b_, const DtwOptions& options, DtwWorkspace& ws_)
      : a(a_), b(b_), ws(ws_), n(a_.length), m(b_.length), d(a_.dims),
        r(options.window ? *options.window : a_.length + b_.length) {}

  // Rows of anti-diagonal s inside the matrix and the band: i in [first, last] (empty if first > last).
  int first_row(int s) const { return std::max({0, s - (m - 1), -floor_half(r - s)}); }
  int last_row(int s) const { return std::min({n - 1, s, floor_half(s + r)}); }

  static void reserve(std::vector<double>& v, std::size_t size) {
    if (v.size() < size) v.resize(size);
  }

  void prepare() {
    const std::size_t nd = static_cast<std::size_t>(n) * d, md = static_cast<std::size_t>(m) * d;
    reserve(ws.a_by_dim_, nd);
    reserve(ws.b_reversed_by_dim_, md);
    for (auto& diagonal : ws.diagonals_) reserve(diagonal, static_cast<std::size_t>(n) + 2);
    reserve(ws.local_cost_, static_cast<std::size_t>(n));
    double* at = ws.a_by_dim_.data();
    double* bt = ws.b_reversed_by_dim_.data();
    for (int i = 0; i < n; ++i)
      for (int k = 0; k < d; ++k) at[static_cast<std::size_t>(k) * n + i] = a.data[static_cast<std::size_t>(i) * d + k];
    for (int j = 0; j < m; ++j)
      for (int k = 0; k < d; ++k)
        bt[static_cast<std::size_t>(k) * m + (m - 1 - j)] = b.data[static_cast<std::size_t>(j) * d + k];
    // Diagonals -1 and -2: nothing is reachable but the virtual start before (0, 0).
    std::fill_n(ws.diagonals_[1].data(), 2, kInf);
    ws.diagonals_[2][0] = 0.0;
    ws.diagonals_[2][1] = kInf;
  }

  // Local costs of the cells (i, s - i), i = first..last, into ws.local_cost_[0..].
  template <LocalCost kCost>
  void local_costs(int s, int first, int last) {
    const int count = last - first + 1;
    double* c = ws.local_cost_.data();
    const double* at = ws.a_by_dim_.data() + first;
    const double* bt = ws.b_reversed_by_dim_.data() + (m - 1 - s + first);
    if (d == 1 && kCost == LocalCost::kEuclidean) {
      absolute_differences(at, bt, count, c);
      return;
    }
    squared_distances(at, static_cast<std::size_t>(n), bt, static_cast<std::size_t>(m), d, count, c);
    if (kCost == LocalCost::kEuclidean) square_roots(c, count);
  }

  // The whole programme; with kPath, the chosen predecessor of every band cell is kept.
  template <LocalCost kCost, bool kPath>
  double run() {
    prepare();
    const int diagonals = n + m - 1;
    std::int64_t cells = 0;
    if (kPath) {
      ws.diagonal_first_row_.resize(static_cast<std::size_t>(diagonals));
      ws.diagonal_offset_.resize(static_cast<std::size_t>(diagonals));
      for (int s = 0; s < diagonals; ++s) {
        const int first = first_row(s), last = last_row(s);
        ws.diagonal_first_row_[s] = first;
        ws.diagonal_offset_[s] = cells;
        cells += std::max(0, last - first + 1);
      }
      if (ws.steps_.size() < static_cast<std::size_t>(cells)) ws.steps_.resize(static_cast<std::size_t>(cells));
    }
    // Buffer roles rotate: current s, previous s-1, the one before s-2.
    double* cur = ws.diagonals_[0].data();
    double* prev = ws.diagonals_[1].data();
    double* prev2 = ws.diagonals_[2].data();
    for (int s = 0; s < diagonals; ++s) {
      const int first = first_row(s), last = last_row(s);
      if (first <= last) {
        local_costs<kCost>(s, first, last);
        accumulate(ws.local_cost_.data(), last - first + 1, cur + first + 1, prev + first, prev2 + first);
        if (kPath) record_steps(last - first + 1, prev + first, prev2 + first, ws.steps_.data() + ws.diagonal_offset_[s]);
      }
      // Out-of-band neighbours read as +inf by the next two diagonals.
      cur[first] = kInf;     // row first - 1
      cur[last + 2] = kInf;  // row last + 1
      double* const oldest = prev2;
      prev2 = prev;
      prev = cur;
      cur = oldest;
    }
    return prev[n];  // row n - 1 of the last anti-diagonal: cell (n-1, m-1)
  }

  void backtrack(std::vector<WarpingStep>& path) const {
    path.clear();
    int i = n - 1, j = m - 1;
    path.push_back({i, j});
    while (i > 0 || j > 0) {
      const int s = i + j;
      const std::uint8_t step = ws.steps_[ws.diagonal_offset_[s] + (i - ws.diagonal_first_row_[s])];
      if (step != kAlongB) --i;
      if (step != kAlongA) --j;
      path.push_back({i, j});
    }
    std::reverse(path.begin(), path.end());
  }
};

double dtw_cost(const Series& a, const Series& b, const DtwOptions& options, DtwWorkspace& workspace) {
  check_arguments(a, b, options);
  DtwEngine engine(a, b, options, workspace);
  return options.local_cost == LocalCost::kEuclidean ? engine.run<LocalCost::kEuclidean, false>()
                                                     : engine.run<LocalCost::kSquaredEuclidean, false>();
}

double dtw_cost(const Series& a, const Series& b, const DtwOptions& options) {
  DtwWorkspace workspace;
  return dtw_cost(a, b, options, workspace);
}

double dtw_path(const Series& a, const Series& b, const DtwOptions& options, DtwWorkspace& workspace,
                std::vector<WarpingStep>& path) {
  check_arguments(a, b, options);
  DtwEngine engine(a, b, options, workspace);
  const double cost = options.local_cost == LocalCost::kEuclidean ? engine.run<LocalCost::kEuclidean, true>()
                                                                  : engine.run<LocalCost::kSquaredEuclidean, true>();
  engine.backtrack(path);
  return cost;
}

DtwResult dtw(const Series& a, const Series& b, const DtwOptions& options) {
  DtwWorkspace workspace;
  DtwResult result;
  result.cost = dtw_path(a, b, options, workspace, result.path);
  return result;
}

}  // namespace workcell::kernels

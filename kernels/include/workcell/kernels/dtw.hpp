// Dynamic time warping, thesis 5.3 "Data Synchronization", eqs. (5.1)-(5.6).
//
// Two multi-dimensional series a (n samples) and b (m samples) of the same dimension d are
// aligned by the warping path (i_1, j_1) ... (i_K, j_K) that minimises the summed local cost
//   sum_k c(a_{i_k}, b_{j_k})                                            (5.1)
// from the first samples to the last (5.2)-(5.3), monotone (5.4), without skipping a sample
// (5.5), and inside the Sakoe-Chiba band |i_k - j_k| <= r when a window r is given (5.6).
// Indices here are 0-based: the path runs from (0, 0) to (n - 1, m - 1).
//
// The local cost is the Euclidean norm ||a_i - b_j|| of (5.1) (the absolute difference for
// d = 1), or optionally its square, the cost of most DTW libraries (dtaidistance returns the
// square root of that sum).
//
// The dynamic programme runs over anti-diagonals i + j = s: the cells of one anti-diagonal do
// not depend on each other, so the loop over a diagonal vectorises and has no serial chain. The
// cost needs O((n + m) d) memory; the path adds one byte per cell inside the band, O(n r) with a
// window. A DtwWorkspace keeps the buffers between calls: with one reused workspace, calls on
// series no longer than the largest seen so far do not allocate (dtw_path's output vector grows
// to the longest path once).
#pragma once

#include <cstdint>
#include <optional>
#include <vector>

namespace workcell::kernels {

enum class LocalCost {
  kEuclidean,         // ||a_i - b_j||, the thesis's (5.1)
  kSquaredEuclidean,  // ||a_i - b_j||^2
};

// A time series of `length` samples with `dims` values each, row-major (sample after sample), the
// layout of a C-ordered numpy array of shape (length, dims). Not owned.
struct Series {
  const double* data = nullptr;
  int length = 0;
  int dims = 0;
};

struct DtwOptions {
  // The window r of (5.6): |i - j| <= r. Empty: no band. A path exists only when r >= |n - m|.
  std::optional<int> window;
  LocalCost local_cost = LocalCost::kEuclidean;
};

struct WarpingStep {
  int i = 0;  // sample of a
  int j = 0;  // sample of b
};

// Buffers reused between calls; grow to the largest problem seen, never shrink.
class DtwWorkspace {
 public:
  DtwWorkspace() = default;

 private:
  friend struct DtwEngine;
  std::vector<double> a_by_dim_;           // a transposed: dims x n
  std::vector<double> b_reversed_by_dim_;  // b reversed in time and transposed: dims x m
  std::vector<double> diagonals_[3];       // cumulative cost on anti-diagonals s, s-1, s-2
  std::vector<double> local_cost_;         // one anti-diagonal's local costs
  std::vector<std::uint8_t> steps_;        // per band cell: the predecessor on the best path
  std::vector<int> diagonal_first_row_;    // per anti-diagonal: its first row inside the band
  std::vector<std::int64_t> diagonal_offset_;  // per anti-diagonal: where its cells start in steps_
};

// The minimal total cost (5.1) of warping a onto b. Throws std::invalid_argument, naming the
// argument, for an empty series, a null pointer, different dimensions, a non-finite value, a
// negative window, or a window narrower than the length difference (no path exists).
double dtw_cost(const Series& a, const Series& b, const DtwOptions& options, DtwWorkspace& workspace);
double dtw_cost(const Series& a, const Series& b, const DtwOptions& options = {});

// The same cost, and the optimal warping path written to `path` (from (0, 0) to (n-1, m-1)).
// On ties the path prefers the diagonal step, then a step in a alone, then in b alone. The path's
// cost summed from its start in order equals the returned cost exactly.
double dtw_path(const Series& a, const Series& b, const DtwOptions& options, DtwWorkspace& workspace,
                std::vector<WarpingStep>& path);

struct DtwResult {
  double cost = 0.0;
  std::vector<WarpingStep> path;
};
DtwResult dtw(const Series& a, const Series& b, const DtwOptions& options = {});

}  // namespace workcell::kernels

// Coherent point drift's E-step sums and Gaussian kernel matrices; see cpd.hpp.
//
// One pass per data point x_n: the exponentials e_mn of every centroid m are computed into a
// buffer (vectorised, a polynomial exp), summed to the column's denominator, and then added,
// divided by it, into P 1 and P X. Nothing of size M x N is stored; the buffers are O(M D) per
// thread and stay in cache.
//
// The centroids are sorted into a tree of blocks (median splits on the widest axis, at most
// kLeafSize points a leaf) so that a block lies in a small box; for each x_n the blocks whose box
// is beyond the cutoff distance are skipped, and the others, adjacent in the sorted order, are
// processed as contiguous runs. The single-precision 3-D path (the fast mode) processes 32 data
// points at a time, all pairs while sigma is large, and through a uniform grid of cells of the
// cutoff distance once most pairs are beyond it (grid_single).
#include "workcell/kernels/cpd.hpp"

#include <Eigen/Dense>

#include <algorithm>
#include <cmath>
#include <cstring>
#include <exception>
#include <limits>
#include <numeric>
#include <stdexcept>
#include <string>
#include <thread>

namespace workcell::kernels {
namespace {

constexpr double kPi = 3.14159265358979323846;
// Leaves of up to 128 centroids: fewer boxes to test per data point and longer runs for the loops;
// at 1000 and 10,000 points this was faster than 32 or 64 (E-step 0.56 against 0.68 ms at
// sigma^2 = 0.003, 1000 points; 27 against 49 ms at 10,000) although it keeps more pairs.
constexpr int kLeafSize = 128;
constexpr int kMinTargetsPerThread = 64;  // fewer and a thread costs more than it saves

[[noreturn]] void fail(const std::string& what) { throw std::invalid_argument(what); }

void check_points(const PointSet& s, const char* name) {
  if (s.count < 1) fail(std::string(name) + ": the point set is empty");
  if (s.dims < 1) fail(std::string(name) + ": dims = " + std::to_string(s.dims) + ", must be >= 1");
  if (s.data == nullptr) fail(std::string(name) + ": null data");
  const long count = static_cast<long>(s.count) * s.dims;
  for (long k = 0; k < count; ++k) {
    if (!std::isfinite(s.data[k])) {
      fail(std::string(name) + ": non-finite coordinate at point " + std::to_string(k / s.dims) + ", dimension " +
           std::to_string(k % s.dims));
    }
  }
}

int thread_count(int requested, int work_items) {
  if (requested < 0) fail("threads: " + std::to_string(requested) + ", must be >= 0 (0: the hardware's count)");
  int t = requested == 0 ? static_cast<int>(std::thread::hardware_concurrency()) : requested;
  t = std::max(1, std::min(t, work_items / kMinTargetsPerThread));
  return t;
}

// Runs body(thread_index, begin, end) over [0, count) split into `threads` contiguous chunks, the
// first on the calling thread. An exception in a worker is rethrown here.
template <class Body>
void parallel_chunks(int count, int threads, Body body) {
  if (threads <= 1) {
    body(0, 0, count);
    return;
  }
  std::vector<std::thread> workers;
  std::vector<std::exception_ptr> errors(threads);
  auto chunk = [&](int t) { return static_cast<int>(static_cast<long>(count) * t / threads); };
  for (int t = 1; t < threads; ++t) {
    workers.emplace_back([&, t] {
      try {
        body(t, chunk(t), chunk(t + 1));
      } catch (...) {
        errors[t] = std::current_exception();
      }
    });
  }
  try {
    body(0, 0, chunk(1));
  } catch (...) {
    errors[0] = std::current_exception();
  }
  for (auto& w : workers) w.join();
  for (auto& e : errors) {
    if (e) std::rethrow_exception(e);
  }
}

// The loops below are where the time goes. On x86-64 they are compiled three times, for AVX-512
// with FMA, for AVX2 with FMA and for the baseline, and the first the processor runs is picked once
// (portable binaries that use 8- or 4-wide vectors where they can). Elsewhere: the baseline only.
#if defined(__x86_64__) && defined(__GNUC__)
#define WORKCELL_CPD_DISPATCH 1
#endif
#define WORKCELL_ALWAYS_INLINE inline __attribute__((always_inline))

WORKCELL_ALWAYS_INLINE std::uint64_t bits_of(double d) {
  std::uint64_t u;
  std::memcpy(&u, &d, sizeof u);
  return u;
}
WORKCELL_ALWAYS_INLINE double double_of(std::uint64_t u) {
  double d;
  std::memcpy(&d, &u, sizeof d);
  return d;
}

// exp(-x) for x >= 0, branch-free so that loops over it vectorise. exp(v) = 2^k exp(r) with k the
// integer nearest v / ln 2 and |r| <= ln 2 / 2 (Cody-Waite: ln 2 in two parts, the first with
// trailing zero bits so that k ln2_hi is exact), exp(r) by its Taylor series to r^13 (truncation
// below 1e-17), 2^k built in the exponent bits. Rounding to an integer adds and subtracts
// 1.5 * 2^52, which also leaves the integer in the low bits of the sum. Results below the smallest
// normal double (v < -708) are flushed to 0: denormals cost a hundred cycles each on x86 and are
// below anything the sums can resolve.
WORKCELL_ALWAYS_INLINE double exp_neg(double x) {
  constexpr double kRound = 6755399441055744.0;  // 1.5 * 2^52
  constexpr double kLog2e = 1.4426950408889634074;
  constexpr double kLn2Hi = 6.93147180369123816490e-01;
  constexpr double kLn2Lo = 1.90821492927058770002e-10;
  constexpr double kLowest = -kExactCutoff;  // k >= -1022 up to here: 2^k is a normal double
  constexpr double c2 = 1.0 / 2, c3 = 1.0 / 6, c4 = 1.0 / 24, c5 = 1.0 / 120, c6 = 1.0 / 720, c7 = 1.0 / 5040,
                   c8 = 1.0 / 40320, c9 = 1.0 / 362880, c10 = 1.0 / 3628800, c11 = 1.0 / 39916800,
                   c12 = 1.0 / 479001600, c13 = 1.0 / 6227020800.0;
  const double v0 = -x;
  const double v = v0 > kLowest ? v0 : kLowest;
  const double k = (v * kLog2e + kRound) - kRound;
  const double r = (v - k * kLn2Hi) - k * kLn2Lo;
  double p = c13;
  p = p * r + c12;
  p = p * r + c11;
  p = p * r + c10;
  p = p * r + c9;
  p = p * r + c8;
  p = p * r + c7;
  p = p * r + c6;
  p = p * r + c5;
  p = p * r + c4;
  p = p * r + c3;
  p = p * r + c2;
  p = p * r + 1.0;
  p = p * r + 1.0;
  const std::uint64_t exponent = (bits_of(k + 1023.0 + kRound) - bits_of(kRound)) << 52;
  const double e = p * double_of(exponent);
  return v0 >= kLowest ? e : 0.0;
}

// 2^-x for x >= 0 in single precision (the E-step's `single` option, which scales the squared
// distances by log2(e) / (2 sigma^2) so that this is its exponential): k = round(-x), f = -x - k in
// [-1/2, 1/2], 2^f by a degree-5 minimax polynomial (relative error 3.3e-6, measured over
// [-80, 0] at steps of 1e-3), 2^k added to its exponent bits. Arguments beyond 126 give
// 2^-126 ~ 1.2e-38 (the smallest normal float) instead of less; the cutoff of kSingleCutoff skips
// those blocks anyway. Fewer operations than a natural exponential: no Cody-Waite split of ln 2.
WORKCELL_ALWAYS_INLINE float exp2_neg(float x) {
  constexpr float kRound = 12582912.0f;  // 1.5 * 2^23: adding it rounds to an integer in the low bits
  constexpr std::uint32_t kRoundBits = 0x4B400000u;
  const float t0 = -x;
  const float t = t0 > -126.0f ? t0 : -126.0f;
  const float shifted = t + kRound;
  const float f = t - (shifted - kRound);
  float p = 1.3333558e-3f;
  p = p * f + 9.6181291e-3f;
  p = p * f + 5.5504109e-2f;
  p = p * f + 2.4022651e-1f;
  p = p * f + 6.9314718e-1f;
  p = p * f + 1.0f;
  std::uint32_t kb, pb;
  std::memcpy(&kb, &shifted, sizeof kb);
  std::memcpy(&pb, &p, sizeof pb);
  pb += (kb - kRoundBits) << 23;
  float e;
  std::memcpy(&e, &pb, sizeof e);
  return e;
}

// The exponential of the sums' loops: exp(-x) in double, 2^-x in single precision (see exp2_neg).
WORKCELL_ALWAYS_INLINE double sum_exp(double x) { return exp_neg(x); }
WORKCELL_ALWAYS_INLINE float sum_exp(float x) { return exp2_neg(x); }

// Sum of e[begin, end) in double, with 16 partial sums so that the loop vectorises.
template <class Real>
WORKCELL_ALWAYS_INLINE double sum_body(const Real* __restrict e, int begin, int end) {
  Real acc[16] = {};
  int m = begin;
  for (; m + 16 <= end; m += 16) {
    for (int j = 0; j < 16; ++j) acc[j] += e[m + j];
  }
  double s = 0.0;
  for (int j = 0; j < 16; ++j) s += acc[j];
  for (; m < end; ++m) s += e[m];
  return s;
}

// e[m] = exp(-||x - y_m||^2 scale) for m in [begin, end), y stored by dimension (coordinate k of
// y_m at k * stride + m); returns their sum. kDims: the dimension known at compile time, or 0.
template <int kDims, class Real>
WORKCELL_ALWAYS_INLINE double gaussians_body(const Real* __restrict y, std::size_t stride, int dims,
                                             const Real* __restrict x, int begin, int end, Real scale,
                                             Real* __restrict e) {
  if constexpr (kDims == 3) {
    const Real *y0 = y, *y1 = y + stride, *y2 = y + 2 * stride;
    const Real x0 = x[0], x1 = x[1], x2 = x[2];
    for (int m = begin; m < end; ++m) {
      const Real d0 = y0[m] - x0, d1 = y1[m] - x1, d2 = y2[m] - x2;
      e[m] = sum_exp((d0 * d0 + d1 * d1 + d2 * d2) * scale);
    }
  } else {
    for (int m = begin; m < end; ++m) e[m] = (y[m] - x[0]) * (y[m] - x[0]);
    for (int k = 1; k < dims; ++k) {
      const Real* yk = y + k * stride;
      const Real xk = x[k];
      for (int m = begin; m < end; ++m) e[m] += (yk[m] - xk) * (yk[m] - xk);
    }
    for (int m = begin; m < end; ++m) e[m] = sum_exp(e[m] * scale);
  }
  return sum_body(e, begin, end);
}

// p1[m] += e[m] / den and px[k][m] += e[m] / den * x[k] over [begin, end); px by dimension. Acc:
// the accumulators' type, double, or float for the single-precision option (which adds a few data
// points' terms in float and then flushes them into double, see kFlushEvery).
template <int kDims, class Real, class Acc>
WORKCELL_ALWAYS_INLINE void accumulate_body(const Real* __restrict e, Acc inv_den, int begin, int end,
                                            const Acc* __restrict x, int dims, std::size_t stride,
                                            Acc* __restrict p1, Acc* __restrict px) {
  if constexpr (kDims == 3) {
    Acc *q0 = px, *q1 = px + stride, *q2 = px + 2 * stride;
    const Acc x0 = x[0], x1 = x[1], x2 = x[2];
    for (int m = begin; m < end; ++m) {
      const Acc p = static_cast<Acc>(e[m]) * inv_den;
      p1[m] += p;
      q0[m] += p * x0;
      q1[m] += p * x1;
      q2[m] += p * x2;
    }
  } else {
    for (int m = begin; m < end; ++m) p1[m] += static_cast<Acc>(e[m]) * inv_den;
    for (int k = 0; k < dims; ++k) {
      const Acc xk = x[k];
      Acc* pk = px + k * stride;
      for (int m = begin; m < end; ++m) pk[m] += (static_cast<Acc>(e[m]) * inv_den) * xk;
    }
  }
}

// The dense single-precision, 3-D accumulation of a tile of `rows` data points at once (every
// centroid within the cutoff of each): p1[m] += sum_t e_t[m] w_t0 and px[k][m] += sum_t e_t[m]
// w_t(k+1) over [0, M), e_t the tile's row t (row stride M), w_t = (1, x_t) / den_t. The rows'
// sums stay in float registers (kFlushEvery terms at most, each below 1) and go into the double
// sums once per tile: one load and four fused multiply-adds a pair instead of the per-point pass's
// loads and stores of four accumulators.
WORKCELL_ALWAYS_INLINE void tile_accumulate_body(const float* __restrict E, int M, int rows, const float* __restrict wt,
                                                 double* __restrict p1, double* __restrict px) {
  constexpr int V = 16;
  double *q0 = px, *q1 = px + M, *q2 = px + 2 * static_cast<std::size_t>(M);
  int m = 0;
  for (; m + V <= M; m += V) {
    float a0[V] = {}, a1[V] = {}, a2[V] = {}, a3[V] = {};
    for (int t = 0; t < rows; ++t) {
      const float* e = E + static_cast<std::size_t>(t) * M + m;
      const float w0 = wt[4 * t], w1 = wt[4 * t + 1], w2 = wt[4 * t + 2], w3 = wt[4 * t + 3];
      for (int j = 0; j < V; ++j) {
        a0[j] += e[j] * w0;
        a1[j] += e[j] * w1;
        a2[j] += e[j] * w2;
        a3[j] += e[j] * w3;
      }
    }
    for (int j = 0; j < V; ++j) {
      p1[m + j] += a0[j];
      q0[m + j] += a1[j];
      q1[m + j] += a2[j];
      q2[m + j] += a3[j];
    }
  }
  for (; m < M; ++m) {
    float a0 = 0, a1 = 0, a2 = 0, a3 = 0;
    for (int t = 0; t < rows; ++t) {
      const float e = E[static_cast<std::size_t>(t) * M + m];
      a0 += e * wt[4 * t];
      a1 += e * wt[4 * t + 1];
      a2 += e * wt[4 * t + 2];
      a3 += e * wt[4 * t + 3];
    }
    p1[m] += a0;
    q0[m] += a1;
    q1[m] += a2;
    q2[m] += a3;
  }
}

// The low-rank M-step's products from Q^T (K x M, row-major, so that each is a dot product over
// contiguous memory): S_ij = sum_m p_m q_mi q_mj for j <= i (S's lower triangle, K x K) and
// H = Q^T B for B^T (D x M). pq: room for M values.
WORKCELL_ALWAYS_INLINE double dot_body(const double* __restrict a, const double* __restrict b, int n) {
  double acc[8] = {};
  int m = 0;
  for (; m + 8 <= n; m += 8) {
    for (int j = 0; j < 8; ++j) acc[j] += a[m + j] * b[m + j];
  }
  double s = 0.0;
  for (int j = 0; j < 8; ++j) s += acc[j];
  for (; m < n; ++m) s += a[m] * b[m];
  return s;
}

WORKCELL_ALWAYS_INLINE void low_rank_gram_body(const double* __restrict Qt, const double* __restrict p,
                                               const double* __restrict Bt, int M, int K, int D,
                                               double* __restrict S, double* __restrict H, double* __restrict pq) {
  for (int i = 0; i < K; ++i) {
    const double* qi = Qt + static_cast<std::size_t>(i) * M;
    for (int m = 0; m < M; ++m) pq[m] = p[m] * qi[m];
    for (int j = 0; j <= i; ++j) S[static_cast<std::size_t>(i) * K + j] = dot_body(pq, Qt + static_cast<std::size_t>(j) * M, M);
    for (int k = 0; k < D; ++k) H[static_cast<std::size_t>(i) * D + k] = dot_body(qi, Bt + static_cast<std::size_t>(k) * M, M);
  }
}

// The loops for one precision of the exponentials (the sums are double either way).
template <class Real>
struct PrecisionKernels {
  double (*gaussians)(const Real* y, std::size_t stride, int dims, const Real* x, int begin, int end, Real scale,
                      Real* e);
  void (*accumulate)(const Real* e, Real inv_den, int begin, int end, const Real* x, int dims, std::size_t stride,
                     Real* p1, Real* px);
};

struct VectorKernels {
  PrecisionKernels<double> f64;
  PrecisionKernels<float> f32;
  void (*exp_neg)(const double* x, double scale, int count, double* out);
  void (*tile_accumulate)(const float* E, int M, int rows, const float* wt, double* p1, double* px);
  void (*low_rank_gram)(const double* Qt, const double* p, const double* Bt, int M, int K, int D, double* S, double* H,
                        double* pq);
};

#define WORKCELL_CPD_PRECISION(suffix, attributes, Real)                                                    \
  attributes double gaussians_##suffix(const Real* y, std::size_t stride, int dims, const Real* x,          \
                                       int begin, int end, Real scale, Real* e) {                           \
    return dims == 3 ? gaussians_body<3>(y, stride, dims, x, begin, end, scale, e)                          \
                     : gaussians_body<0>(y, stride, dims, x, begin, end, scale, e);                         \
  }                                                                                                         \
  attributes void accumulate_##suffix(const Real* e, Real inv_den, int begin, int end, const Real* x,       \
                                      int dims, std::size_t stride, Real* p1, Real* px) {                   \
    if (dims == 3) {                                                                                        \
      accumulate_body<3>(e, inv_den, begin, end, x, dims, stride, p1, px);                                  \
    } else {                                                                                                \
      accumulate_body<0>(e, inv_den, begin, end, x, dims, stride, p1, px);                                  \
    }                                                                                                       \
  }

#define WORKCELL_CPD_KERNELS(suffix, attributes)                                                            \
  WORKCELL_CPD_PRECISION(suffix##_f64, attributes, double)                                                  \
  WORKCELL_CPD_PRECISION(suffix##_f32, attributes, float)                                                   \
  attributes void exp_neg_##suffix(const double* __restrict x, double scale, int count,                     \
                                   double* __restrict out) {                                                \
    for (int t = 0; t < count; ++t) out[t] = exp_neg(x[t] * scale);                                         \
  }                                                                                                         \
  attributes void tile_accumulate_##suffix(const float* E, int M, int rows, const float* wt, double* p1,      \
                                           double* px) {                                                    \
    tile_accumulate_body(E, M, rows, wt, p1, px);                                                           \
  }                                                                                                         \
  attributes void low_rank_gram_##suffix(const double* Qt, const double* p, const double* Bt, int M, int K,  \
                                         int D, double* S, double* H, double* pq) {                         \
    low_rank_gram_body(Qt, p, Bt, M, K, D, S, H, pq);                                                       \
  }                                                                                                         \
  constexpr VectorKernels kernels_##suffix{{gaussians_##suffix##_f64, accumulate_##suffix##_f64},           \
                                           {gaussians_##suffix##_f32, accumulate_##suffix##_f32},           \
                                           exp_neg_##suffix, tile_accumulate_##suffix,                      \
                                           low_rank_gram_##suffix};

WORKCELL_CPD_KERNELS(baseline, )
#ifdef WORKCELL_CPD_DISPATCH
WORKCELL_CPD_KERNELS(avx2, __attribute__((target("avx2,fma"))))
WORKCELL_CPD_KERNELS(avx512, __attribute__((target("avx512f,avx2,fma,prefer-vector-width=512"))))
#endif

const VectorKernels& vector_kernels() {
  static const VectorKernels picked = [] {
#ifdef WORKCELL_CPD_DISPATCH
    __builtin_cpu_init();
    if (__builtin_cpu_supports("avx512f") && __builtin_cpu_supports("fma")) return kernels_avx512;
    if (__builtin_cpu_supports("avx2") && __builtin_cpu_supports("fma")) return kernels_avx2;
#endif
    return kernels_baseline;
  }();
  return picked;
}

struct Block {
  int begin = 0, end = 0;  // in the sorted order
  double lo[3] = {0, 0, 0}, hi[3] = {0, 0, 0};  // box of the first (up to) three dimensions
};

// The sorted order: median splits along the widest of the first three axes.
void build_blocks(const PointSet& s, std::vector<int>& order, std::vector<Block>& blocks) {
  const int n = s.count, d = s.dims, box_dims = std::min(d, 3);
  order.resize(n);
  std::iota(order.begin(), order.end(), 0);
  blocks.clear();
  auto coord = [&](int i, int k) { return s.data[static_cast<std::size_t>(i) * d + k]; };
  auto box_of = [&](int begin, int end) {
    Block b;
    b.begin = begin;
    b.end = end;
    for (int k = 0; k < box_dims; ++k) {
      b.lo[k] = std::numeric_limits<double>::infinity();
      b.hi[k] = -std::numeric_limits<double>::infinity();
    }
    for (int i = begin; i < end; ++i) {
      for (int k = 0; k < box_dims; ++k) {
        b.lo[k] = std::min(b.lo[k], coord(order[i], k));
        b.hi[k] = std::max(b.hi[k], coord(order[i], k));
      }
    }
    return b;
  };
  // Explicit stack of ranges; leaves come out in left-to-right order.
  std::vector<std::pair<int, int>> stack{{0, n}};
  while (!stack.empty()) {
    auto [begin, end] = stack.back();
    stack.pop_back();
    Block b = box_of(begin, end);
    if (end - begin <= kLeafSize) {
      blocks.push_back(b);
      continue;
    }
    int axis = 0;
    for (int k = 1; k < box_dims; ++k) {
      if (b.hi[k] - b.lo[k] > b.hi[axis] - b.lo[axis]) axis = k;
    }
    const int mid = begin + (end - begin) / 2;
    std::nth_element(order.begin() + begin, order.begin() + mid, order.begin() + end,
                     [&](int i, int j) { return coord(i, axis) < coord(j, axis); });
    stack.push_back({mid, end});  // popped second: right after left
    stack.push_back({begin, mid});
  }
}

// Squared distance from x to the block's box (0 inside), a lower bound on ||x - y||^2 over its points
// (dimensions beyond the third are left out, which keeps it a lower bound).
double box_distance2(const Block& b, const double* x, int box_dims) {
  double s = 0.0;
  for (int k = 0; k < box_dims; ++k) {
    const double below = b.lo[k] - x[k], above = x[k] - b.hi[k];
    const double gap = below > 0.0 ? below : (above > 0.0 ? above : 0.0);
    s += gap * gap;
  }
  return s;
}

// Single precision adds this many data points' posteriors into float accumulators before it
// flushes them into the double sums: float sums of at most 32 terms each below 1 stay within
// about 2e-6 relative, the size of the exponentials' own error, and the float accumulators take
// half the memory traffic at twice the vector width.
constexpr int kFlushEvery = 32;

struct ThreadSums {
  std::vector<double> p1, px, e;  // p1, e: M; px: D x M, all in the sorted order
  std::vector<float> e32, x32;    // single precision: the exponentials (M) and the data point (D)
  std::vector<float> p1_32, px_32;  // single precision: the unflushed sums (M, D x M)
  std::vector<std::pair<int, int>> runs;
  std::vector<float> tile_e, tile_w;  // the dense path: kFlushEvery x M exponentials, 4 weights a row
  std::vector<int> cand;              // the grid path: a data cell's candidate centroids (sorted positions)
  std::vector<float> cand32;          // their coordinates, D x |cand|
  std::vector<double> cand_p1, cand_px;  // their sums for the cell (|cand|, D x |cand|)
  double x_pt1_x = 0.0, sum_log_den = 0.0;
  std::int64_t pairs = 0;

  // Empty sums for M centroids in D dimensions, at the start of a thread's share of an E-step.
  void start(int M, int D) {
    p1.assign(M, 0.0);
    px.assign(static_cast<std::size_t>(D) * M, 0.0);
    x_pt1_x = sum_log_den = 0.0;
    pairs = 0;
  }

  // The float accumulators into the double sums, and cleared for the next kFlushEvery points.
  void flush_single() {
    for (std::size_t i = 0; i < p1.size(); ++i) {
      p1[i] += p1_32[i];
      p1_32[i] = 0.0f;
    }
    for (std::size_t i = 0; i < px.size(); ++i) {
      px[i] += px_32[i];
      px_32[i] = 0.0f;
    }
  }
};

}  // namespace

struct CpdWorkspace::Buffers {
  std::vector<int> order;          // sorted position -> moving point index
  std::vector<Block> blocks;
  std::vector<double> moving_by_dim;  // D x M, sorted order
  std::vector<float> moving_by_dim32;  // the same in single precision, for that option
  std::vector<ThreadSums> threads;
  // The grid path (late E-steps): cells of the centroids and of the data points (counting sorts),
  // the non-empty data cells and where each thread's share of them begins.
  std::vector<int> moving_cell_start, moving_in_cell, target_cell_start, target_in_cell, target_cells;
  std::vector<int> cell_of;
  std::vector<int> thread_cells;
};

CpdWorkspace::CpdWorkspace() : buffers_(new Buffers) {}
CpdWorkspace::~CpdWorkspace() { delete buffers_; }

struct CpdEStepEngine {
  static void run(const PointSet& target, const PointSet& moving, double sigma2, double w,
                  const CpdEStepOptions& options, CpdWorkspace& workspace, CpdPosteriorSums& out) {
    check_points(target, "target");
    check_points(moving, "moving");
    if (target.dims != moving.dims) {
      fail("target and moving have different dimensions (" + std::to_string(target.dims) + " and " +
           std::to_string(moving.dims) + ")");
    }
    if (!(std::isfinite(sigma2) && sigma2 > 0.0)) fail("sigma2: " + std::to_string(sigma2) + ", must be finite and > 0");
    if (!(w >= 0.0 && w < 1.0)) fail("w: " + std::to_string(w) + ", must be in [0, 1)");
    if (!(options.cutoff > 0.0)) fail("cutoff: " + std::to_string(options.cutoff) + ", must be > 0");
    const int N = target.count, M = moving.count, D = target.dims, box_dims = std::min(D, 3);
    const int threads = thread_count(options.threads, N);

    CpdWorkspace::Buffers& ws = *workspace.buffers_;
    build_blocks(moving, ws.order, ws.blocks);
    Block all;  // the box of every block
    for (int k = 0; k < box_dims; ++k) {
      all.lo[k] = std::numeric_limits<double>::infinity();
      all.hi[k] = -all.lo[k];
      for (const Block& b : ws.blocks) all.lo[k] = std::min(all.lo[k], b.lo[k]), all.hi[k] = std::max(all.hi[k], b.hi[k]);
    }
    const bool single = options.single_precision;
    ws.moving_by_dim.resize(static_cast<std::size_t>(D) * M);
    if (single) ws.moving_by_dim32.resize(static_cast<std::size_t>(D) * M);
    for (int i = 0; i < M; ++i) {
      for (int k = 0; k < D; ++k) {
        const double v = moving.data[static_cast<std::size_t>(ws.order[i]) * D + k];
        ws.moving_by_dim[static_cast<std::size_t>(k) * M + i] = v;
        if (single) ws.moving_by_dim32[static_cast<std::size_t>(k) * M + i] = static_cast<float>(v);
      }
    }
    if (static_cast<int>(ws.threads.size()) < threads) ws.threads.resize(threads);

    const double inv_two_sigma2 = 1.0 / (2.0 * sigma2);
    const float log2e_scale = static_cast<float>(1.4426950408889634074 * inv_two_sigma2);  // exp2_neg's units
    // c of (6.8) as the paper and pycpd have it: (2 pi sigma^2)^(D/2) w / (1 - w) M / N.
    const double c = std::pow(2.0 * kPi * sigma2, 0.5 * D) * w / (1.0 - w) * M / N;
    const double cutoff = single ? std::min(options.cutoff, kSingleCutoff) : options.cutoff;
    const double max_distance2 = cutoff * 2.0 * sigma2;
    out.pt1.assign(N, 0.0);

    const VectorKernels& vk = vector_kernels();
    if (single && D == 3) {
      tiled_single(target, M, log2e_scale, c, all, max_distance2, threads, ws, vk, out);
      return;
    }
    parallel_chunks(N, threads, [&](int t, int begin, int end) {
      ThreadSums& s = ws.threads[t];
      s.start(M, D);
      if (single) {
        s.e32.resize(M);
        s.x32.resize(D);
        s.p1_32.assign(M, 0.0f);
        s.px_32.assign(static_cast<std::size_t>(D) * M, 0.0f);
      } else {
        s.e.resize(M);
      }
      for (int n = begin; n < end; ++n) {
        const double* x = target.data + static_cast<std::size_t>(n) * D;
        runs_near(ws.blocks, all, x, box_dims, max_distance2, s.runs);
        double den_raw = 0.0;
        if (single) {
          for (int k = 0; k < D; ++k) s.x32[k] = static_cast<float>(x[k]);
          for (const auto& [a, b] : s.runs) {
            den_raw += vk.f32.gaussians(ws.moving_by_dim32.data(), M, D, s.x32.data(), a, b, log2e_scale,
                                        s.e32.data());
          }
        } else {
          for (const auto& [a, b] : s.runs) {
            den_raw += vk.f64.gaussians(ws.moving_by_dim.data(), M, D, x, a, b, inv_two_sigma2, s.e.data());
          }
        }
        const double den = (den_raw == 0.0 ? std::numeric_limits<double>::epsilon() : den_raw) + c;
        const double inv_den = 1.0 / den;
        for (const auto& [a, b] : s.runs) {
          if (single) {
            vk.f32.accumulate(s.e32.data(), static_cast<float>(inv_den), a, b, s.x32.data(), D, M, s.p1_32.data(),
                              s.px_32.data());
          } else {
            vk.f64.accumulate(s.e.data(), inv_den, a, b, x, D, M, s.p1.data(), s.px.data());
          }
          s.pairs += b - a;
        }
        if (single && ((n - begin) % kFlushEvery == kFlushEvery - 1 || n + 1 == end)) s.flush_single();
        const double pt1 = den_raw * inv_den;
        out.pt1[n] = pt1;
        double xx = 0.0;
        for (int k = 0; k < D; ++k) xx += x[k] * x[k];
        s.x_pt1_x += pt1 * xx;
        s.sum_log_den += std::log(den);
      }
    });

    gather(M, D, threads, ws, out);
  }

  // The blocks within reach of x, merged into runs of consecutive sorted positions.
  // The single-precision E-step of 3-D points, kFlushEvery data points (a tile) at a time. A tile
  // whose every point reaches every centroid (the first E-steps, sigma large) fills its rows with
  // their exponentials and tile_accumulate adds them into P 1 and P X at once; the points of
  // another tile go one by one over the blocks within their reach, into float sums flushed into
  // the double ones after the tile.
  static void tiled_single(const PointSet& target, int M, float log2e_scale, double c, const Block& all,
                           double max_distance2, int threads, CpdWorkspace::Buffers& ws, const VectorKernels& vk,
                           CpdPosteriorSums& out) {
    constexpr int D = 3;
    const int N = target.count;
    if (grid_single(target, M, log2e_scale, c, all, max_distance2, threads, ws, vk, out)) return;
    parallel_chunks(N, threads, [&](int t, int begin, int end) {
      ThreadSums& s = ws.threads[t];
      s.start(M, D);
      s.tile_e.resize(static_cast<std::size_t>(kFlushEvery) * M);
      s.tile_w.resize(4 * kFlushEvery);
      s.p1_32.assign(M, 0.0f);
      s.px_32.assign(static_cast<std::size_t>(D) * M, 0.0f);
      auto finish_point = [&](int n, const double* x, double den_raw) {
        const double den = (den_raw == 0.0 ? std::numeric_limits<double>::epsilon() : den_raw) + c;
        const double pt1 = den_raw / den;
        out.pt1[n] = pt1;
        s.x_pt1_x += pt1 * (x[0] * x[0] + x[1] * x[1] + x[2] * x[2]);
        s.sum_log_den += std::log(den);
        return 1.0 / den;
      };
      for (int first = begin; first < end; first += kFlushEvery) {
        const int rows = std::min(kFlushEvery, end - first);
        bool dense = true;
        for (int r = 0; r < rows && dense; ++r) {
          dense = reaches_all(all, target.data + static_cast<std::size_t>(first + r) * D, max_distance2);
        }
        if (dense) {
          for (int r = 0; r < rows; ++r) {
            const int n = first + r;
            const double* x = target.data + static_cast<std::size_t>(n) * D;
            const float x32[3] = {static_cast<float>(x[0]), static_cast<float>(x[1]), static_cast<float>(x[2])};
            const double den_raw = vk.f32.gaussians(ws.moving_by_dim32.data(), M, D, x32, 0, M, log2e_scale,
                                                    s.tile_e.data() + static_cast<std::size_t>(r) * M);
            const double inv_den = finish_point(n, x, den_raw);
            float* wt = s.tile_w.data() + 4 * r;
            wt[0] = static_cast<float>(inv_den);
            for (int k = 0; k < D; ++k) wt[1 + k] = static_cast<float>(inv_den * x[k]);
          }
          vk.tile_accumulate(s.tile_e.data(), M, rows, s.tile_w.data(), s.p1.data(), s.px.data());
          s.pairs += static_cast<std::int64_t>(rows) * M;
          continue;
        }
        for (int r = 0; r < rows; ++r) {
          const int n = first + r;
          const double* x = target.data + static_cast<std::size_t>(n) * D;
          const float x32[3] = {static_cast<float>(x[0]), static_cast<float>(x[1]), static_cast<float>(x[2])};
          runs_near(ws.blocks, all, x, D, max_distance2, s.runs);
          double den_raw = 0.0;
          for (const auto& [a, b] : s.runs) {
            den_raw += vk.f32.gaussians(ws.moving_by_dim32.data(), M, D, x32, a, b, log2e_scale, s.tile_e.data());
          }
          const float inv_den = static_cast<float>(finish_point(n, x, den_raw));
          for (const auto& [a, b] : s.runs) {
            vk.f32.accumulate(s.tile_e.data(), inv_den, a, b, x32, D, M, s.p1_32.data(), s.px_32.data());
            s.pairs += b - a;
          }
        }
        s.flush_single();
      }
    });
    gather(M, D, threads, ws, out);
  }


  // The late E-steps (sigma small against the clouds): the cutoff leaves each data point a few
  // neighbourhoods of centroids, and the block tree's boxes of 128 keep several times the pairs
  // within reach. Here both sets go into a uniform grid of cells of side the cutoff
  // distance r = sqrt(max_distance2); the data points of one cell share their candidates, the
  // centroids of the cells whose box comes within r of the cell's box, copied into one contiguous
  // run so that the dense kernels (gaussians, tile_accumulate) process them at full vector width.
  // Every centroid within r of a data point is a candidate of its cell, so the sums differ from
  // tiled_single's only by terms below e^-cutoff (candidates beyond r, which either may keep) and
  // rounding. Returns false (nothing done) when the candidates would be more than
  // kGridShare of all M N pairs: then the dense tiles are faster.
  static bool grid_single(const PointSet& target, int M, float log2e_scale, double c, const Block& all,
                          double max_distance2, int threads, CpdWorkspace::Buffers& ws, const VectorKernels& vk,
                          CpdPosteriorSums& out) {
    constexpr int D = 3;
    constexpr double kGridShare = 0.5;
    constexpr double kCellOfReach = 1.0;  // cell side / r: 0.5 and 1.5 were slower at 1000 points
    const int N = target.count;
    double lo[3], hi[3];
    for (int k = 0; k < D; ++k) lo[k] = all.lo[k], hi[k] = all.hi[k];
    for (int n = 0; n < N; ++n) {
      for (int k = 0; k < D; ++k) {
        const double v = target.data[static_cast<std::size_t>(n) * D + k];
        lo[k] = std::min(lo[k], v), hi[k] = std::max(hi[k], v);
      }
    }
    const double r = std::sqrt(max_distance2);
    double extent = 0.0;
    for (int k = 0; k < D; ++k) extent = std::max(extent, hi[k] - lo[k]);
    if (!(r < 0.5 * extent)) return false;  // most pairs within reach
    // Cells of side r / 2, coarser while there would be more cells than a few per point.
    double h = kCellOfReach * r;
    long dims_of[3], cells = 0;
    const long cap = 16L * (static_cast<long>(M) + N) + 64;  // two int arrays of this size, scanned once
    for (;;) {
      cells = 1;
      for (int k = 0; k < D; ++k) {
        dims_of[k] = static_cast<long>((hi[k] - lo[k]) / h) + 1;
        cells *= dims_of[k];
      }
      if (cells <= cap) break;
      h *= 1.25;
    }
    const int nx = static_cast<int>(dims_of[0]), ny = static_cast<int>(dims_of[1]), nz = static_cast<int>(dims_of[2]);
    const int reach = static_cast<int>(std::ceil(r / h));
    const double inv_h = 1.0 / h;
    auto axis_cell = [&](double v, int k, int n_k) {
      return std::min(n_k - 1, std::max(0, static_cast<int>((v - lo[k]) * inv_h)));
    };
    auto cell_key = [&](double x, double y, double z) {
      return (axis_cell(x, 0, nx) * ny + axis_cell(y, 1, ny)) * nz + axis_cell(z, 2, nz);
    };
    // Counting sorts: centroids (sorted positions i of moving_by_dim) and data points by cell.
    auto bin = [&](int count, auto key_of, std::vector<int>& start, std::vector<int>& items) {
      start.assign(static_cast<std::size_t>(cells) + 1, 0);
      ws.cell_of.resize(count);
      for (int i = 0; i < count; ++i) ++start[(ws.cell_of[i] = key_of(i)) + 1];
      for (long k = 0; k < cells; ++k) start[k + 1] += start[k];
      items.resize(count);
      std::vector<int>& next = ws.thread_cells;  // scratch
      next.assign(start.begin(), start.end() - 1);
      for (int i = 0; i < count; ++i) items[next[ws.cell_of[i]]++] = i;
    };
    const double* mb = ws.moving_by_dim.data();
    bin(M, [&](int i) { return cell_key(mb[i], mb[M + i], mb[2 * static_cast<std::size_t>(M) + i]); },
        ws.moving_cell_start, ws.moving_in_cell);
    const double* xd = target.data;
    bin(N, [&](int n) { return cell_key(xd[3 * n], xd[3 * n + 1], xd[3 * n + 2]); }, ws.target_cell_start,
        ws.target_in_cell);
    // The non-empty data cells, their candidates' count, and the decision.
    ws.target_cells.clear();
    const std::vector<int>& ms = ws.moving_cell_start;
    auto for_each_neighbour = [&](int key, auto visit) {
      const int ix = key / (ny * nz), iy = (key / nz) % ny, iz = key % nz;
      for (int a = std::max(0, ix - reach); a <= std::min(nx - 1, ix + reach); ++a) {
        const double ga = std::max(0, std::abs(a - ix) - 1) * h;
        for (int b = std::max(0, iy - reach); b <= std::min(ny - 1, iy + reach); ++b) {
          const double gb = std::max(0, std::abs(b - iy) - 1) * h;
          if (ga * ga + gb * gb > max_distance2) continue;
          for (int z = std::max(0, iz - reach); z <= std::min(nz - 1, iz + reach); ++z) {
            const double gz = std::max(0, std::abs(z - iz) - 1) * h;
            if (ga * ga + gb * gb + gz * gz > max_distance2) continue;
            const int k = (a * ny + b) * nz + z;
            if (ms[k + 1] > ms[k]) visit(ms[k], ms[k + 1]);
          }
        }
      }
    };
    double pairs = 0.0;
    const std::vector<int>& ts = ws.target_cell_start;
    for (long k = 0; k < cells; ++k) {
      const int in_cell = ts[k + 1] - ts[k];
      if (in_cell == 0) continue;
      ws.target_cells.push_back(static_cast<int>(k));
      long candidates = 0;
      for_each_neighbour(static_cast<int>(k), [&](int a, int b) { candidates += b - a; });
      pairs += static_cast<double>(candidates) * in_cell;
    }
    if (pairs > kGridShare * static_cast<double>(M) * N) return false;
    // Threads take consecutive data cells, about N / threads data points each.
    const int cell_count = static_cast<int>(ws.target_cells.size());
    ws.thread_cells.assign(threads + 1, cell_count);
    ws.thread_cells[0] = 0;
    for (int t = 1, j = 0; t < threads; ++t) {
      const long wanted = static_cast<long>(N) * t / threads;
      while (j < cell_count && ts[ws.target_cells[j]] < wanted) ++j;
      ws.thread_cells[t] = j;
    }
    parallel_chunks(threads, threads, [&](int t, int, int) {
      ThreadSums& s = ws.threads[t];
      s.start(M, D);
      s.tile_w.resize(4 * kFlushEvery);
      for (int j = ws.thread_cells[t]; j < ws.thread_cells[t + 1]; ++j) {
        const int key = ws.target_cells[j];
        s.cand.clear();
        for_each_neighbour(key, [&](int a, int b) {
          s.cand.insert(s.cand.end(), ws.moving_in_cell.begin() + a, ws.moving_in_cell.begin() + b);
        });
        const int C = static_cast<int>(s.cand.size());
        s.cand32.resize(static_cast<std::size_t>(D) * C);
        for (int q = 0; q < C; ++q) {
          for (int k = 0; k < D; ++k) {
            s.cand32[static_cast<std::size_t>(k) * C + q] = ws.moving_by_dim32[static_cast<std::size_t>(k) * M + s.cand[q]];
          }
        }
        s.cand_p1.assign(C, 0.0);
        s.cand_px.assign(static_cast<std::size_t>(D) * C, 0.0);
        s.tile_e.resize(static_cast<std::size_t>(kFlushEvery) * std::max(C, 1));
        for (int first = ts[key]; first < ts[key + 1]; first += kFlushEvery) {
          const int rows = std::min(kFlushEvery, ts[key + 1] - first);
          for (int row = 0; row < rows; ++row) {
            const int n = ws.target_in_cell[first + row];
            const double* x = target.data + static_cast<std::size_t>(n) * D;
            const float x32[3] = {static_cast<float>(x[0]), static_cast<float>(x[1]), static_cast<float>(x[2])};
            const double den_raw =
                C > 0 ? vk.f32.gaussians(s.cand32.data(), C, D, x32, 0, C, log2e_scale,
                                         s.tile_e.data() + static_cast<std::size_t>(row) * C)
                      : 0.0;
            const double den = (den_raw == 0.0 ? std::numeric_limits<double>::epsilon() : den_raw) + c;
            const double pt1 = den_raw / den;
            out.pt1[n] = pt1;
            s.x_pt1_x += pt1 * (x[0] * x[0] + x[1] * x[1] + x[2] * x[2]);
            s.sum_log_den += std::log(den);
            float* wt = s.tile_w.data() + 4 * row;
            wt[0] = static_cast<float>(1.0 / den);
            for (int k = 0; k < D; ++k) wt[1 + k] = static_cast<float>(x[k] / den);
          }
          if (C > 0) vk.tile_accumulate(s.tile_e.data(), C, rows, s.tile_w.data(), s.cand_p1.data(), s.cand_px.data());
          s.pairs += static_cast<std::int64_t>(rows) * C;
        }
        for (int q = 0; q < C; ++q) {
          const int i = s.cand[q];
          s.p1[i] += s.cand_p1[q];
          for (int k = 0; k < D; ++k) s.px[static_cast<std::size_t>(k) * M + i] += s.cand_px[static_cast<std::size_t>(k) * C + q];
        }
      }
    });
    gather(M, D, threads, ws, out);
    return true;
  }

  // The threads' sums, in thread order, back in the moving points' own order; N_P.
  static void gather(int M, int D, int threads, CpdWorkspace::Buffers& ws, CpdPosteriorSums& out) {
    out.p1.assign(M, 0.0);
    out.px.assign(static_cast<std::size_t>(M) * D, 0.0);
    out.x_pt1_x = out.sum_log_den = 0.0;
    out.pairs_evaluated = 0;
    for (int t = 0; t < threads; ++t) {
      const ThreadSums& s = ws.threads[t];
      for (int i = 0; i < M; ++i) {
        const int m = ws.order[i];
        out.p1[m] += s.p1[i];
        for (int k = 0; k < D; ++k) out.px[static_cast<std::size_t>(m) * D + k] += s.px[static_cast<std::size_t>(k) * M + i];
      }
      out.x_pt1_x += s.x_pt1_x;
      out.sum_log_den += s.sum_log_den;
      out.pairs_evaluated += s.pairs;
    }
    out.np = 0.0;
    for (double v : out.pt1) out.np += v;
  }

  // True when even the far corner of the box `all` (3-D) is within reach of x.
  static bool reaches_all(const Block& all, const double* x, double max_distance2) {
    double far2 = 0.0;
    for (int k = 0; k < 3; ++k) {
      const double f = std::max(std::abs(x[k] - all.lo[k]), std::abs(all.hi[k] - x[k]));
      far2 += f * f;
    }
    return far2 <= max_distance2;
  }

  // All of them when even the far corner of their bounding box `all` is within reach (the first
  // E-steps, sigma large): no test per block.
  static void runs_near(const std::vector<Block>& blocks, const Block& all, const double* x, int box_dims,
                        double max_distance2, std::vector<std::pair<int, int>>& runs) {
    runs.clear();
    if (box_dims == 3 && reaches_all(all, x, max_distance2)) {
      runs.emplace_back(0, blocks.back().end);
      return;
    }
    for (const Block& b : blocks) {
      if (box_distance2(b, x, box_dims) > max_distance2) continue;
      if (!runs.empty() && runs.back().second == b.begin) {
        runs.back().second = b.end;
      } else {
        runs.emplace_back(b.begin, b.end);
      }
    }
  }
};

void cpd_e_step(const PointSet& target, const PointSet& moving, double sigma2, double w,
                const CpdEStepOptions& options, CpdWorkspace& workspace, CpdPosteriorSums& out) {
  CpdEStepEngine::run(target, moving, sigma2, w, options, workspace, out);
}

CpdPosteriorSums cpd_e_step(const PointSet& target, const PointSet& moving, double sigma2, double w,
                            const CpdEStepOptions& options) {
  CpdWorkspace workspace;
  CpdPosteriorSums out;
  cpd_e_step(target, moving, sigma2, w, options, workspace, out);
  return out;
}

void gaussian_kernel_matrix(const PointSet& a, const PointSet& b, double beta, double* out, int threads) {
  check_points(a, "a");
  check_points(b, "b");
  if (a.dims != b.dims) {
    fail("a and b have different dimensions (" + std::to_string(a.dims) + " and " + std::to_string(b.dims) + ")");
  }
  if (!(std::isfinite(beta) && beta > 0.0)) fail("beta: " + std::to_string(beta) + ", must be finite and > 0");
  if (out == nullptr) fail("out: null");
  const int rows = a.count, cols = b.count, D = a.dims;
  std::vector<double> b_by_dim(static_cast<std::size_t>(D) * cols);
  for (int j = 0; j < cols; ++j) {
    for (int k = 0; k < D; ++k) b_by_dim[static_cast<std::size_t>(k) * cols + j] = b.data[static_cast<std::size_t>(j) * D + k];
  }
  const double scale = 1.0 / (2.0 * beta * beta);
  const VectorKernels& vk = vector_kernels();
  parallel_chunks(rows, thread_count(threads, rows), [&](int, int begin, int end) {
    for (int i = begin; i < end; ++i) {
      vk.f64.gaussians(b_by_dim.data(), cols, D, a.data + static_cast<std::size_t>(i) * D, 0, cols, scale,
                   out + static_cast<std::size_t>(i) * cols);
    }
  });
}

namespace {

// Solves S h = r in place for S symmetric positive definite (n x n, row-major, its lower triangle
// overwritten by the Cholesky factor) and `cols` right-hand sides r (n x cols, row-major). False
// when a pivot is not positive (S not positive definite to working precision).
bool cholesky_solve(std::vector<double>& S, int n, std::vector<double>& r, int cols) {
  for (int j = 0; j < n; ++j) {
    double* Sj = S.data() + static_cast<std::size_t>(j) * n;
    double d = Sj[j];
    for (int k = 0; k < j; ++k) d -= Sj[k] * Sj[k];
    if (!(d > 0.0)) return false;
    const double l = std::sqrt(d);
    Sj[j] = l;
    for (int i = j + 1; i < n; ++i) {
      double* Si = S.data() + static_cast<std::size_t>(i) * n;
      double v = Si[j];
      for (int k = 0; k < j; ++k) v -= Si[k] * Sj[k];
      Si[j] = v / l;
    }
  }
  for (int c = 0; c < cols; ++c) {
    for (int i = 0; i < n; ++i) {  // L z = r
      const double* Si = S.data() + static_cast<std::size_t>(i) * n;
      double v = r[static_cast<std::size_t>(i) * cols + c];
      for (int k = 0; k < i; ++k) v -= Si[k] * r[static_cast<std::size_t>(k) * cols + c];
      r[static_cast<std::size_t>(i) * cols + c] = v / Si[i];
    }
    for (int i = n - 1; i >= 0; --i) {  // L^T h = z
      double v = r[static_cast<std::size_t>(i) * cols + c];
      for (int k = i + 1; k < n; ++k) v -= S[static_cast<std::size_t>(k) * n + i] * r[static_cast<std::size_t>(k) * cols + c];
      r[static_cast<std::size_t>(i) * cols + c] = v / S[static_cast<std::size_t>(i) * n + i];
    }
  }
  return true;
}

// The coarse phase's clusters of the target (see CpdLowRankEmOptions): means, member counts, the
// members' sum of |x|^2, and the mean squared distance of a member to its mean.
struct TargetClusters {
  std::vector<double> centre, weight, xx;
  double radius2 = 0.0;
};

TargetClusters cluster_target(const PointSet& target, int count) {
  const int N = target.count;
  const double* x = target.data;
  auto d2 = [&](int i, const double* p) {
    const double a = x[3 * i] - p[0], b = x[3 * i + 1] - p[1], c = x[3 * i + 2] - p[2];
    return a * a + b * b + c * c;
  };
  // Farthest-point seeds (the first the point farthest from point 0), each point labelled with its
  // nearest seed on the way.
  std::vector<double> nearest(N);
  std::vector<int> label(N, 0);
  int seed = 0;
  for (int i = 0; i < N; ++i) nearest[i] = d2(i, x);
  seed = static_cast<int>(std::max_element(nearest.begin(), nearest.end()) - nearest.begin());
  for (int i = 0; i < N; ++i) nearest[i] = d2(i, x + 3 * seed);
  for (int k = 1; k < count; ++k) {
    seed = static_cast<int>(std::max_element(nearest.begin(), nearest.end()) - nearest.begin());
    const double* p = x + 3 * static_cast<std::size_t>(seed);
    for (int i = 0; i < N; ++i) {
      const double d = d2(i, p);
      if (d < nearest[i]) nearest[i] = d, label[i] = k;
    }
  }
  TargetClusters c;
  c.centre.assign(3 * static_cast<std::size_t>(count), 0.0);
  c.weight.assign(count, 0.0);
  c.xx.assign(count, 0.0);
  for (int i = 0; i < N; ++i) {
    const int k = label[i];
    c.weight[k] += 1.0;
    for (int j = 0; j < 3; ++j) c.centre[3 * k + j] += x[3 * i + j], c.xx[k] += x[3 * i + j] * x[3 * i + j];
  }
  for (int k = 0; k < count; ++k) {
    for (int j = 0; j < 3 && c.weight[k] > 0.0; ++j) c.centre[3 * k + j] /= c.weight[k];
  }
  for (int i = 0; i < N; ++i) c.radius2 += d2(i, c.centre.data() + 3 * static_cast<std::size_t>(label[i]));
  c.radius2 /= N;
  return c;
}

// The E-step's sums with the clusters as weighted data points (all pairs, single precision as the
// dense tiles): P 1, P X, N_P = sum_c w_c pt1_c, sum_c pt1_c xx_c, sum_c w_c log den_c; pt1 is left
// empty (the EM does not use it). c_outlier: the (6.8) constant of the full target.
void coarse_e_step(const TargetClusters& cl, const double* moved, int M, double sigma2, double c_outlier,
                   std::vector<float>& moved32, std::vector<float>& tile, CpdPosteriorSums& e) {
  constexpr int D = 3, kRows = 32;
  const int K = static_cast<int>(cl.weight.size());
  moved32.resize(static_cast<std::size_t>(D) * M);
  for (int m = 0; m < M; ++m) {
    for (int k = 0; k < D; ++k) moved32[static_cast<std::size_t>(k) * M + m] = static_cast<float>(moved[3 * m + k]);
  }
  tile.resize(static_cast<std::size_t>(kRows) * M);
  std::vector<double> px(static_cast<std::size_t>(D) * M, 0.0);
  e.p1.assign(M, 0.0);
  e.pt1.clear();
  e.np = e.x_pt1_x = e.sum_log_den = 0.0;
  const float scale = static_cast<float>(1.4426950408889634074 / (2.0 * sigma2));
  const VectorKernels& vk = vector_kernels();
  float wt[4 * kRows];
  for (int first = 0; first < K; first += kRows) {
    const int rows = std::min(kRows, K - first);
    for (int r = 0; r < rows; ++r) {
      const int k = first + r;
      const double* x = cl.centre.data() + 3 * static_cast<std::size_t>(k);
      const float x32[3] = {static_cast<float>(x[0]), static_cast<float>(x[1]), static_cast<float>(x[2])};
      const double den_raw = vk.f32.gaussians(moved32.data(), M, D, x32, 0, M, scale, tile.data() + static_cast<std::size_t>(r) * M);
      const double den = (den_raw == 0.0 ? std::numeric_limits<double>::epsilon() : den_raw) + c_outlier;
      const double pt1 = den_raw / den, wk = cl.weight[k] / den;
      e.np += cl.weight[k] * pt1;
      e.x_pt1_x += pt1 * cl.xx[k];
      e.sum_log_den += cl.weight[k] * std::log(den);
      wt[4 * r] = static_cast<float>(wk);
      for (int j = 0; j < D; ++j) wt[4 * r + 1 + j] = static_cast<float>(wk * x[j]);
    }
    vk.tile_accumulate(tile.data(), M, rows, wt, e.p1.data(), px.data());
  }
  e.px.resize(static_cast<std::size_t>(M) * D);
  for (int m = 0; m < M; ++m) {
    for (int k = 0; k < D; ++k) e.px[3 * static_cast<std::size_t>(m) + k] = px[static_cast<std::size_t>(k) * M + m];
  }
  e.pairs_evaluated = static_cast<std::int64_t>(K) * M;
}

}  // namespace

void cpd_low_rank_em(const PointSet& target, const PointSet& centres, const double* vectors, const double* values,
                     int rank, double sigma2, double w, const CpdLowRankEmOptions& options, CpdWorkspace& workspace,
                     CpdLowRankEmResult& out, const double* start) {
  check_points(target, "target");
  check_points(centres, "centres");
  if (rank < 1) fail("rank: " + std::to_string(rank) + ", must be >= 1");
  if (vectors == nullptr || values == nullptr) fail("vectors, values: null");
  for (int k = 0; k < rank; ++k) {
    if (!(std::isfinite(values[k]) && values[k] > 0.0)) fail("values: entry " + std::to_string(k) + " is not finite and > 0");
  }
  const int M = centres.count, D = centres.dims, K = rank;
  for (long k = 0; k < static_cast<long>(M) * K; ++k) {
    if (!std::isfinite(vectors[k])) fail("vectors: non-finite entry at row " + std::to_string(k / K));
  }
  if (!(std::isfinite(options.lam) && options.lam > 0.0)) fail("lam: " + std::to_string(options.lam) + ", must be finite and > 0");
  if (!(options.tolerance >= 0.0)) fail("tolerance: " + std::to_string(options.tolerance) + ", must be >= 0");
  if (options.max_iterations < 0) fail("max_iterations: " + std::to_string(options.max_iterations) + ", must be >= 0");
  if (!(std::isfinite(sigma2) && sigma2 > 0.0)) fail("sigma2: " + std::to_string(sigma2) + ", must be finite and > 0");

  const std::size_t MD = static_cast<std::size_t>(M) * D;
  const double* y0 = centres.data;
  if (start != nullptr) {
    for (std::size_t i = 0; i < MD; ++i) {
      if (!std::isfinite(start[i])) fail("start: non-finite coordinate at point " + std::to_string(i / D));
    }
  }
  out.moved.assign(start != nullptr ? start : y0, (start != nullptr ? start : y0) + MD);
  out.weights.assign(MD, 0.0);
  out.sigma2_history.assign(1, sigma2);
  out.iterations = 0;
  out.converged = false;
  out.pairs_evaluated = 0;
  CpdPosteriorSums e;
  std::vector<double> B(MD), Bt(MD), Qh(MD), S(static_cast<std::size_t>(K) * K), h(static_cast<std::size_t>(K) * D);
  std::vector<double> Qt(static_cast<std::size_t>(K) * M), pq(M);
  for (int m = 0; m < M; ++m) {
    for (int i = 0; i < K; ++i) Qt[static_cast<std::size_t>(i) * M + m] = vectors[static_cast<std::size_t>(m) * K + i];
  }
  if (options.coarse_clusters < 0) fail("coarse_clusters: " + std::to_string(options.coarse_clusters) + ", must be >= 0");
  if (!(options.coarse_ratio > 0.0)) fail("coarse_ratio: " + std::to_string(options.coarse_ratio) + ", must be > 0");
  out.coarse_iterations = 0;
  // The coarse phase: only where the clusters are several data points each.
  const bool coarse = options.coarse_clusters > 0 && D == 3 && options.e_step.single_precision &&
                      target.count >= 2 * options.coarse_clusters;
  TargetClusters clusters;
  double coarse_until = std::numeric_limits<double>::infinity();
  std::vector<float> moved32, tile;
  if (coarse) {
    clusters = cluster_target(target, options.coarse_clusters);
    coarse_until = options.coarse_ratio * clusters.radius2;
  }
  const double outlier_share = w / (1.0 - w) * M / target.count;  // c of (6.8) over (2 pi sigma^2)^(D/2)
  double change = std::numeric_limits<double>::infinity();
  while (out.iterations < options.max_iterations && change > options.tolerance) {
    const bool on_clusters = coarse && sigma2 > coarse_until;
    if (on_clusters) {
      coarse_e_step(clusters, out.moved.data(), M, sigma2, std::pow(2.0 * kPi * sigma2, 0.5 * D) * outlier_share,
                    moved32, tile, e);
      ++out.coarse_iterations;
    } else {
      cpd_e_step(target, {out.moved.data(), M, D}, sigma2, w, options.e_step, workspace, e);
    }
    out.pairs_evaluated += e.pairs_evaluated;
    if (!(e.np > 0.0)) break;  // every pair pruned: nothing to move towards
    // B = P X - d(P1) Y; S = Q^T d(P1) Q + lam sigma^2 diag(values)^-1; h = Q^T B.
    for (std::size_t i = 0; i < MD; ++i) {
      B[i] = e.px[i] - e.p1[i / D] * y0[i];
      Bt[(i % D) * M + i / D] = B[i];
    }
    vector_kernels().low_rank_gram(Qt.data(), e.p1.data(), Bt.data(), M, K, D, S.data(), h.data(), pq.data());
    const double lam_sigma2 = options.lam * sigma2;
    for (int i = 0; i < K; ++i) S[static_cast<std::size_t>(i) * K + i] += lam_sigma2 / values[i];
    if (!cholesky_solve(S, K, h, D)) fail("the low-rank M-step's matrix is not positive definite (values too small?)");
    // T(Y) = Y + Q h; the displacement G W is Q h (Q^T W = diag(values)^-1 h).
    for (int m = 0; m < M; ++m) {
      const double* q = vectors + static_cast<std::size_t>(m) * K;
      for (int k = 0; k < D; ++k) {
        double v = 0.0;
        for (int i = 0; i < K; ++i) v += q[i] * h[static_cast<std::size_t>(i) * D + k];
        Qh[static_cast<std::size_t>(m) * D + k] = v;
      }
    }
    double cross = 0.0, spread = 0.0;
    for (int m = 0; m < M; ++m) {
      double mm = 0.0;
      for (int k = 0; k < D; ++k) {
        const std::size_t i = static_cast<std::size_t>(m) * D + k;
        const double v = y0[i] + Qh[i];
        out.moved[i] = v;
        cross += v * e.px[i];
        mm += v * v;
      }
      spread += e.p1[m] * mm;
    }
    // W = (B - d(P1) Q h) / (lam sigma^2), kept for the last iteration's field.
    for (int m = 0; m < M; ++m) {
      for (int k = 0; k < D; ++k) {
        const std::size_t i = static_cast<std::size_t>(m) * D + k;
        out.weights[i] = (B[i] - e.p1[m] * Qh[i]) / lam_sigma2;
      }
    }
    const double previous = sigma2;
    sigma2 = (e.x_pt1_x - 2.0 * cross + spread) / (e.np * D);  // the paper's eq. 23
    if (!(sigma2 > 0.0)) sigma2 = options.tolerance / 10;       // pycpd's guard
    change = std::abs(sigma2 - previous);
    if (on_clusters) change = std::max(change, std::nextafter(options.tolerance, INFINITY));  // test on all points
    ++out.iterations;
    out.sigma2_history.push_back(sigma2);
    if (!(sigma2 > 0.0)) break;  // tolerance 0: the guard gives no usable variance
  }
  out.converged = change <= options.tolerance;
}

void cpd_rigid_em(const PointSet& target, const PointSet& source, double sigma2, double w,
                  const CpdRigidEmOptions& options, CpdWorkspace& workspace, CpdRigidEmResult& out) {
  check_points(target, "target");
  check_points(source, "source");
  if (target.dims != 3 || source.dims != 3) fail("rigid CPD: the points must be 3-D");
  if (!(std::isfinite(sigma2) && sigma2 > 0.0)) fail("sigma2: " + std::to_string(sigma2) + ", must be finite and > 0");
  if (!(options.tolerance >= 0.0)) fail("tolerance: " + std::to_string(options.tolerance) + ", must be >= 0");
  if (options.max_iterations < 0) fail("max_iterations: " + std::to_string(options.max_iterations) + ", must be >= 0");
  using Mat3 = Eigen::Matrix3d;
  using Vec3 = Eigen::Vector3d;
  const int M = source.count, N = target.count;
  const double* y0 = source.data;
  Mat3 R = Mat3::Identity();
  double s = 1.0;
  Vec3 t = Vec3::Zero();
  out.moved.assign(y0, y0 + static_cast<std::size_t>(M) * 3);
  out.iterations = 0;
  out.pairs_evaluated = 0;
  CpdPosteriorSums e;
  auto objective_of = [&](double variance) { return -e.sum_log_den + 0.5 * N * 3 * std::log(variance); };
  double change = std::numeric_limits<double>::infinity(), previous = change;
  while (out.iterations < options.max_iterations && change > options.tolerance) {
    cpd_e_step(target, {out.moved.data(), M, 3}, sigma2, w, options.e_step, workspace, e);
    out.pairs_evaluated += e.pairs_evaluated;
    if (e.np <= 0.0) break;
    Vec3 mu_x = Vec3::Zero(), mu_y = Vec3::Zero();
    for (int m = 0; m < M; ++m) {
      for (int k = 0; k < 3; ++k) {
        mu_x[k] += e.px[static_cast<std::size_t>(m) * 3 + k];
        mu_y[k] += e.p1[m] * y0[static_cast<std::size_t>(m) * 3 + k];
      }
    }
    mu_x /= e.np;
    mu_y /= e.np;
    // A = X^T P^T Y_hat with X centred: PX^T Y_hat - mu_x (P1^T Y_hat); y_py = sum P1 |y_hat|^2.
    Mat3 A = Mat3::Zero();
    Vec3 p1_yhat = Vec3::Zero();
    double y_py = 0.0;
    for (int m = 0; m < M; ++m) {
      const Vec3 yh = Vec3(y0[3 * m], y0[3 * m + 1], y0[3 * m + 2]) - mu_y;
      const Vec3 px(e.px[3 * m], e.px[3 * m + 1], e.px[3 * m + 2]);
      A += px * yh.transpose();
      p1_yhat += e.p1[m] * yh;
      y_py += e.p1[m] * yh.squaredNorm();
    }
    A -= mu_x * p1_yhat.transpose();
    if (options.yaw_only) {  // max tr(A^T Rz(theta)): theta = atan2(A10 - A01, A00 + A11)
      const double theta = std::atan2(A(1, 0) - A(0, 1), A(0, 0) + A(1, 1));
      R << std::cos(theta), -std::sin(theta), 0.0, std::sin(theta), std::cos(theta), 0.0, 0.0, 0.0, 1.0;
    } else {
      Eigen::JacobiSVD<Mat3> svd(A, Eigen::ComputeFullU | Eigen::ComputeFullV);
      const double d = (svd.matrixU() * svd.matrixV().transpose()).determinant();
      Vec3 C(1.0, 1.0, d > 0.0 ? 1.0 : (d < 0.0 ? -1.0 : 1.0));
      R = svd.matrixU() * C.asDiagonal() * svd.matrixV().transpose();
    }
    const double trace_ar = (A.transpose() * R).trace();
    s = options.scale ? trace_ar / y_py : 1.0;
    t = mu_x - s * R * mu_y;
    for (int m = 0; m < M; ++m) {
      const Vec3 v = s * R * Vec3(y0[3 * m], y0[3 * m + 1], y0[3 * m + 2]) + t;
      for (int k = 0; k < 3; ++k) out.moved[static_cast<std::size_t>(m) * 3 + k] = v[k];
    }
    const double x_px = e.x_pt1_x - e.np * mu_x.squaredNorm();  // sum Pt1 |x - mu_x|^2
    sigma2 = std::max((x_px - 2.0 * s * trace_ar + s * s * y_py) / (e.np * 3), 1e-12);
    const double objective = objective_of(sigma2);
    change = std::abs(objective - previous) / std::max(std::abs(objective), 1.0);
    previous = objective;
    ++out.iterations;
  }
  cpd_e_step(target, {out.moved.data(), M, 3}, sigma2, w, options.e_step, workspace, e);
  out.pairs_evaluated += e.pairs_evaluated;
  out.objective = objective_of(sigma2);
  out.sigma2 = sigma2;
  out.scale = s;
  for (int i = 0; i < 3; ++i) {
    for (int j = 0; j < 3; ++j) out.rotation[3 * i + j] = R(i, j);
    out.translation[i] = t[i];
  }
}

std::vector<int> farthest_points(const PointSet& points, int count) {
  check_points(points, "points");
  const int n = points.count, D = points.dims;
  count = std::max(0, std::min(count, n));
  std::vector<int> chosen;
  if (count == 0) return chosen;
  chosen.reserve(count);
  std::vector<double> mean(D, 0.0), nearest(n);
  for (int i = 0; i < n; ++i) {
    for (int k = 0; k < D; ++k) mean[k] += points.data[static_cast<std::size_t>(i) * D + k];
  }
  for (double& v : mean) v /= n;
  auto distance2 = [&](int i, const double* p) {
    double s = 0.0;
    for (int k = 0; k < D; ++k) {
      const double d = points.data[static_cast<std::size_t>(i) * D + k] - p[k];
      s += d * d;
    }
    return s;
  };
  int first = 0;
  double best = std::numeric_limits<double>::infinity();
  for (int i = 0; i < n; ++i) {
    const double d = distance2(i, mean.data());
    if (d < best) best = d, first = i;
  }
  chosen.push_back(first);
  for (int i = 0; i < n; ++i) nearest[i] = distance2(i, points.data + static_cast<std::size_t>(first) * D);
  while (static_cast<int>(chosen.size()) < count) {
    const int next = static_cast<int>(std::max_element(nearest.begin(), nearest.end()) - nearest.begin());
    chosen.push_back(next);
    const double* p = points.data + static_cast<std::size_t>(next) * D;
    for (int i = 0; i < n; ++i) nearest[i] = std::min(nearest[i], distance2(i, p));
  }
  return chosen;
}

void exp_of_negated(const double* x, int count, double* out) { vector_kernels().exp_neg(x, 1.0, count, out); }

}  // namespace workcell::kernels

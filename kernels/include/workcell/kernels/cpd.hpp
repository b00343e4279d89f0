// Coherent point drift, thesis 6.3 eqs. (6.4)-(6.13) and Myronenko & Song, "Point set
// registration: coherent point drift" (thesis ref. [75]): the E-step's Gaussian kernel sums, and the
// fast mode's whole EM loop with a low-rank kernel (cpd_low_rank_em).
//
// Names. Two point sets of the same dimension D take part:
//   target  the fixed data points x_1 .. x_N         (the paper's and pycpd's X; the thesis's Y)
//   moving  the GMM centroids, the transformed source T(y_1) .. T(y_M)
//                                                     (the paper's T(Y), pycpd's TY; the thesis's T(X))
// The posterior of centroid m for data point n (the thesis's (6.8), the paper's (7)) is
//   P_mn = e_mn / (sum_k e_kn + c),   e_mn = exp(-||x_n - T(y_m)||^2 / (2 sigma^2)),
//   c = (2 pi sigma^2)^(D/2) w / (1 - w) M / N,
// with w the weight of the uniform outlier distribution. A column whose sum underflows to 0 counts
// as the smallest double, as pycpd does, before c is added.
//
// The M step needs only P's products P 1, P^T 1 and P X, and the sigma^2 update the sums
// N_P = 1^T P 1 and x^T d(P^T 1) x; cpd_e_step forms them in O(M N D) time without storing the
// M x N matrix P. It also returns sum_n log(sum_m e_mn + c), the data part of the negative
// log-likelihood, for convergence tests and for choosing between starts.
//
// Pruning. The moving points are grouped into spatially compact blocks with bounding boxes; a
// block whose box is so far from x_n that every exponent is below -cutoff is skipped. With the
// default cutoff (kExactCutoff) every skipped e_mn is exactly 0.0 as the kernel computes it, so the
// sums equal the dense ones; a smaller cutoff (e.g. 30: terms below e^-30 ~ 1e-13) trades a bounded
// error for speed once sigma is small against the clouds' size. In single precision (3-D) the late
// E-steps, where the cutoff distance is under half the clouds' extent, sort both sets into a grid of
// cells of that distance instead and give the data points of a cell one contiguous run of candidates.
#pragma once

#include <cstdint>
#include <vector>

namespace workcell::kernels {

// The exponential of the sums is 0.0 for arguments below -708 (results under the smallest normal
// double, 2.2e-308, are flushed to zero), so pruning at this cutoff changes nothing.
constexpr double kExactCutoff = 708.0;
// The same for the single-precision exponentials (results under 1.2e-38 flushed to zero).
constexpr double kSingleCutoff = 87.0;

// `count` points with `dims` coordinates each, row-major, the layout of a C-ordered numpy array
// of shape (count, dims). Not owned.
struct PointSet {
  const double* data = nullptr;
  int count = 0;
  int dims = 0;
};

struct CpdEStepOptions {
  // Blocks whose every exponent is below -cutoff are skipped; kExactCutoff: exact sums.
  double cutoff = kExactCutoff;
  // Worker threads over the target points; 0: the hardware's count. The sums do not depend on
  // the thread count beyond rounding (each thread's partial sums are added in a fixed order).
  int threads = 1;
  // Distances and exponentials in single precision (twice the vector width), the sums in double:
  // relative errors of a few 1e-6 in the posterior (the exponential is 2^-x by a degree-5
  // polynomial, 3.3e-6), and the cutoff at most kSingleCutoff. For the fast,
  // approximate mode; the default is double throughout.
  bool single_precision = false;
};

struct CpdPosteriorSums {
  std::vector<double> p1;   // M: P 1, the posterior mass of each centroid
  std::vector<double> pt1;  // N: P^T 1, the mass of each data point (1 - its outlier share)
  std::vector<double> px;   // M x D, row-major: P X
  double np = 0.0;          // N_P = 1^T P 1
  double x_pt1_x = 0.0;     // sum_n (P^T 1)_n ||x_n||^2, the first term of the sigma^2 update
  double sum_log_den = 0.0; // sum_n log(sum_m e_mn + c)
  std::int64_t pairs_evaluated = 0;  // (m, n) pairs whose exponential was computed (M N unpruned)
};

// Buffers reused between calls (block tree, transposed copies, per-thread accumulators); grow to
// the largest problem seen, never shrink.
class CpdWorkspace {
 public:
  CpdWorkspace();
  ~CpdWorkspace();
  CpdWorkspace(const CpdWorkspace&) = delete;
  CpdWorkspace& operator=(const CpdWorkspace&) = delete;

 private:
  friend struct CpdEStepEngine;
  struct Buffers;
  Buffers* buffers_;
};

// The E-step sums for sigma^2 > 0 and 0 <= w < 1. Throws std::invalid_argument, naming the
// argument, for an empty set, a null pointer, different dimensions, a non-finite coordinate,
// sigma^2 <= 0 or not finite, w outside [0, 1), cutoff <= 0 or a negative thread count.
void cpd_e_step(const PointSet& target, const PointSet& moving, double sigma2, double w,
                const CpdEStepOptions& options, CpdWorkspace& workspace, CpdPosteriorSums& out);
CpdPosteriorSums cpd_e_step(const PointSet& target, const PointSet& moving, double sigma2, double w,
                            const CpdEStepOptions& options = {});

// The Gaussian kernel matrix K_ij = exp(-||a_i - b_j||^2 / (2 beta^2)), |a| x |b|, row-major into
// `out` (room for a.count * b.count values): CPD's Gram matrix G (a = b = the source, (6.12)) and
// the rows G(z, Y) of the displacement field at other points (6.11). Same errors as cpd_e_step,
// and beta > 0.
void gaussian_kernel_matrix(const PointSet& a, const PointSet& b, double beta, double* out, int threads = 1);

// The non-rigid EM loop of CPD with a low-rank kernel G ~ Q diag(values) Q^T (the fast mode), in
// one call: per iteration the E-step above, the M-step by the Woodbury identity (the paper's
// section 7.2), (lam sigma^2 diag(values)^-1 + Q^T d(P1) Q) h = Q^T (P X - d(P1) Y), T(Y) = Y + Q h,
// and the variance update (the paper's eq. 23); it stops when sigma^2 changes by at most
// `tolerance` or after `max_iterations` (pycpd's test). Step for step the Python loop it replaces
// (workcell.grasping.cpd.NonRigidCpd with low_rank set).
//
// Coarse phase (3-D, single precision only; off with coarse_clusters = 0): while sigma^2 is large
// against the target's local spacing, the Gaussians are smooth over a neighbourhood of data points,
// and the E-step runs on coarse_clusters clusters of them instead (farthest-point seeds, each data
// point in its nearest seed's cluster): a cluster is its mean with the weight of its members, and
// their sum of |x|^2 exactly. Its error is second order in the clusters' radius over sigma, so the
// phase lasts while sigma^2 > coarse_ratio * (the mean squared distance of a data point to its
// cluster's mean); the later iterations, and the convergence test, use every data point.
struct CpdLowRankEmOptions {
  double lam = 50.0;
  double tolerance = 1e-3;
  int max_iterations = 100;
  CpdEStepOptions e_step;
  int coarse_clusters = 0;
  double coarse_ratio = 100.0;
};

struct CpdLowRankEmResult {
  std::vector<double> moved;           // M x D: T(Y)
  std::vector<double> weights;         // M x D: W of T(z) = z + G(z, Y) W, from the last M-step
  std::vector<double> sigma2_history;  // the initial sigma^2, then one per iteration
  int iterations = 0;
  bool converged = false;              // the last change of sigma^2 was within the tolerance
  std::int64_t pairs_evaluated = 0;    // over all E-steps
  int coarse_iterations = 0;           // of them, on the clusters (the coarse phase)
};

// target (N x D) the fixed points, centres (M x D) the source Y, vectors M x rank row-major (Q),
// values (rank, > 0). Throws std::invalid_argument, naming the argument, for what cpd_e_step
// refuses, a rank < 1, a non-finite or non-positive value, lam <= 0, tolerance < 0 or
// max_iterations < 0. start: T(Y) to begin from (M x D, e.g. a field fitted on samples of the
// clouds), or null for Y itself; the M-step's displacement is from Y either way.
void cpd_low_rank_em(const PointSet& target, const PointSet& centres, const double* vectors, const double* values,
                     int rank, double sigma2, double w, const CpdLowRankEmOptions& options, CpdWorkspace& workspace,
                     CpdLowRankEmResult& out, const double* start = nullptr);

// Rigid CPD (the paper's Fig. 2) of 3-D points in one call, the pre-alignment's EM loop:
// T(y) = s R y + t, R a rotation (yaw_only: about z, in closed form; else by the SVD of A with
// det R = +1), s the scale (1 unless `scale`). Stops when the negative log-likelihood changes by at
// most `tolerance` relative (to max(|objective|, 1)) or after max_iterations; objective: the
// negative log-likelihood at the end (one more E-step). Step for step RigidCpd.fit of
// workcell.grasping.cpd. Same errors as cpd_e_step, and for dims != 3.
struct CpdRigidEmOptions {
  bool yaw_only = false;
  bool scale = true;
  double tolerance = 1e-5;
  int max_iterations = 100;
  CpdEStepOptions e_step;
};

struct CpdRigidEmResult {
  double rotation[9] = {1, 0, 0, 0, 1, 0, 0, 0, 1};  // R, row-major
  double scale = 1.0;
  double translation[3] = {0, 0, 0};
  std::vector<double> moved;  // M x 3: s R y + t
  double sigma2 = 0.0;
  double objective = 0.0;
  int iterations = 0;
  std::int64_t pairs_evaluated = 0;
};

void cpd_rigid_em(const PointSet& target, const PointSet& source, double sigma2, double w,
                  const CpdRigidEmOptions& options, CpdWorkspace& workspace, CpdRigidEmResult& out);

// Indices of `count` points spread over the set (at most its size): the point nearest the centroid
// first, then each the farthest from those chosen before (the first on ties); deterministic.
// The landmarks of the low-rank kernel's Nystroem approximation. Same errors as cpd_e_step.
std::vector<int> farthest_points(const PointSet& points, int count);

// out[t] = exp(-x[t]) for x[t] >= 0 (or +inf), vectorised, the exponential the sums use: within
// 2 ulp of std::exp down to 1e-307, and 0.0 beyond kExactCutoff (where std::exp gives a value
// below 2.2e-308 or a denormal). Exposed for the tests.
void exp_of_negated(const double* x, int count, double* out);

}  // namespace workcell::kernels

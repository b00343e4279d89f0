// workcell._kernels: the numeric kernels of the learning and grasping code for Python (kernels/),
// numpy in and out; GmrModel is the very object rt_controller evaluates its skill model with. Series are (n,) or (n, d) arrays of numbers, point sets (n, d) arrays; anything
// else, a NaN, different dimensions or a bad parameter raise ValueError (TypeError for what is not
// an array of numbers) naming the argument. The computation runs without the GIL, on a per-thread
// workspace reused between calls.
#include <pybind11/eigen.h>
#include <pybind11/numpy.h>
#include <pybind11/pybind11.h>
#include <pybind11/stl.h>

#include "workcell/kernels/banded_qp.hpp"
#include "workcell/kernels/cpd.hpp"
#include "workcell/kernels/dtw.hpp"
#include "workcell/kernels/event_log.hpp"
#include "workcell/kernels/gmr.hpp"
#include "workcell/kernels/riccati.hpp"

#include <memory>
#include <optional>
#include <string>
#include <vector>

namespace py = pybind11;
using namespace workcell::kernels;

namespace {

using Array = py::array_t<double, py::array::c_style | py::array::forcecast>;

// A C-ordered float64 view of the argument: the caller's own memory when it already is one, else a
// converted copy (lists, other dtypes, strided views).
Array as_array(const py::object& x, const char* name) {
  Array a = Array::ensure(x);
  if (!a) throw py::type_error(std::string(name) + ": expected an array of numbers, got " + std::string(py::str(py::type::of(x))));
  if (a.ndim() != 1 && a.ndim() != 2) {
    throw py::value_error(std::string(name) + ": expected a series of shape (n,) or (n, d), got " +
                          std::to_string(a.ndim()) + " dimensions");
  }
  return a;
}

Series as_series(const Array& a) {
  const int dims = a.ndim() == 1 ? 1 : static_cast<int>(a.shape(1));
  return {a.data(), static_cast<int>(a.shape(0)), dims};
}

DtwOptions options_of(std::optional<int> window, const std::string& local_cost) {
  DtwOptions options;
  options.window = window;
  if (local_cost == "euclidean") {
    options.local_cost = LocalCost::kEuclidean;
  } else if (local_cost == "squared_euclidean") {
    options.local_cost = LocalCost::kSquaredEuclidean;
  } else {
    throw py::value_error("local_cost: '" + local_cost + "', expected 'euclidean' or 'squared_euclidean'");
  }
  return options;
}

DtwWorkspace& thread_workspace() {
  thread_local DtwWorkspace workspace;
  return workspace;
}

double cost(const py::object& a, const py::object& b, std::optional<int> window, const std::string& local_cost) {
  const Array aa = as_array(a, "a"), ba = as_array(b, "b");
  const DtwOptions options = options_of(window, local_cost);
  const Series sa = as_series(aa), sb = as_series(ba);
  py::gil_scoped_release unlocked;
  return dtw_cost(sa, sb, options, thread_workspace());
}

py::tuple cost_and_path(const py::object& a, const py::object& b, std::optional<int> window,
                        const std::string& local_cost) {
  const Array aa = as_array(a, "a"), ba = as_array(b, "b");
  const DtwOptions options = options_of(window, local_cost);
  const Series sa = as_series(aa), sb = as_series(ba);
  thread_local std::vector<WarpingStep> path;
  double total;
  {
    py::gil_scoped_release unlocked;
    total = dtw_path(sa, sb, options, thread_workspace(), path);
  }
  py::array_t<std::int64_t> out({static_cast<py::ssize_t>(path.size()), py::ssize_t{2}});
  auto o = out.mutable_unchecked<2>();
  for (std::size_t k = 0; k < path.size(); ++k) {
    o(k, 0) = path[k].i;
    o(k, 1) = path[k].j;
  }
  return py::make_tuple(total, out);
}

// A C-ordered float64 (n, d) view of a point set argument.
Array as_points(const py::object& x, const char* name) {
  Array a = Array::ensure(x);
  if (!a) throw py::type_error(std::string(name) + ": expected an array of numbers, got " + std::string(py::str(py::type::of(x))));
  if (a.ndim() != 2) {
    throw py::value_error(std::string(name) + ": expected points of shape (n, d), got " + std::to_string(a.ndim()) +
                          " dimensions");
  }
  return a;
}

PointSet as_point_set(const Array& a) {
  return {a.data(), static_cast<int>(a.shape(0)), static_cast<int>(a.shape(1))};
}

// The E-step's options from the bindings' arguments; an unknown precision is a ValueError.
CpdEStepOptions e_step_options(std::optional<double> cutoff, int threads, const std::string& precision) {
  CpdEStepOptions options;
  if (cutoff) options.cutoff = *cutoff;
  options.threads = threads;
  if (precision != "double" && precision != "single") {
    throw py::value_error("precision: '" + precision + "', expected 'double' or 'single'");
  }
  options.single_precision = precision == "single";
  return options;
}

py::tuple e_step(const py::object& target, const py::object& moving, double sigma2, double w, std::optional<double> cutoff,
                 int threads, const std::string& precision) {
  const Array ta = as_points(target, "target"), ma = as_points(moving, "moving");
  const CpdEStepOptions options = e_step_options(cutoff, threads, precision);
  const PointSet t = as_point_set(ta), m = as_point_set(ma);
  thread_local CpdWorkspace workspace;
  thread_local CpdPosteriorSums sums;
  {
    py::gil_scoped_release unlocked;
    cpd_e_step(t, m, sigma2, w, options, workspace, sums);
  }
  const py::ssize_t M = m.count, N = t.count, D = t.dims;
  py::array_t<double> p1(M), pt1(N), px({M, D});
  std::copy(sums.p1.begin(), sums.p1.end(), p1.mutable_data());
  std::copy(sums.pt1.begin(), sums.pt1.end(), pt1.mutable_data());
  std::copy(sums.px.begin(), sums.px.end(), px.mutable_data());
  return py::make_tuple(p1, pt1, px, sums.np, sums.x_pt1_x, sums.sum_log_den, sums.pairs_evaluated);
}

py::array_t<double> kernel_matrix(const py::object& a, const py::object& b, double beta, int threads) {
  const Array aa = as_points(a, "a"), ba = as_points(b, "b");
  const PointSet pa = as_point_set(aa), pb = as_point_set(ba);
  if (pa.dims != pb.dims) {
    throw py::value_error("a and b have different dimensions (" + std::to_string(pa.dims) + " and " +
                          std::to_string(pb.dims) + ")");
  }
  py::array_t<double> out({static_cast<py::ssize_t>(pa.count), static_cast<py::ssize_t>(pb.count)});
  double* data = out.mutable_data();
  py::gil_scoped_release unlocked;
  gaussian_kernel_matrix(pa, pb, beta, data, threads);
  return out;
}

// ---- GMR: a mixture from numpy arrays, evaluated row by row over (n, input_dim) queries.

GmrModel make_gmr(const py::object& weights, const py::object& means, const py::object& covariances, int input_dim) {
  const Array w = Array::ensure(weights), mu = Array::ensure(means), S = Array::ensure(covariances);
  if (!w || !mu || !S) throw py::type_error("weights, means, covariances: expected arrays of numbers");
  if (w.ndim() != 1 || mu.ndim() != 2 || S.ndim() != 3 || mu.shape(0) != w.shape(0) || S.shape(0) != w.shape(0) ||
      S.shape(1) != mu.shape(1) || S.shape(2) != mu.shape(1)) {
    throw py::value_error("weights, means, covariances: expected shapes (K,), (K, D), (K, D, D)");
  }
  const int K = static_cast<int>(w.shape(0)), D = static_cast<int>(mu.shape(1));
  GmrModel model;
  model.configure(K, input_dim, D - input_dim, w.data(), mu.data(), S.data());
  return model;
}

Array queries(const GmrModel& model, const py::object& x) {
  Array a = Array::ensure(x);
  if (!a) throw py::type_error("x: expected an array of numbers, got " + std::string(py::str(py::type::of(x))));
  if (a.ndim() != 2 || a.shape(1) != model.input_dim()) {
    throw py::value_error("x: expected shape (n, " + std::to_string(model.input_dim()) + ")");
  }
  return a;
}

// Calls f(row) for every query row; a row f refuses (a non-finite value, or distances that
// overflow) raises ValueError naming it.
template <typename F>
void each_row(const GmrModel& model, const Array& x, F&& f) {
  const py::ssize_t n = x.shape(0);
  const int dx = model.input_dim();
  py::ssize_t refused = -1;
  {
    py::gil_scoped_release unlocked;
    for (py::ssize_t i = 0; i < n && refused < 0; ++i) {
      if (!f(i, x.data() + i * dx)) refused = i;
    }
  }
  if (refused >= 0) {
    throw py::value_error("x: row " + std::to_string(refused) +
                          " is not finite, or so far from every component that its likelihoods overflow");
  }
}

py::array_t<double> gmr_rows(const GmrModel& model, const py::object& x, int columns,
                             bool (GmrModel::*method)(const double*, double*) const noexcept) {
  const Array a = queries(model, x);
  py::array_t<double> out({a.shape(0), static_cast<py::ssize_t>(columns)});
  double* y = out.mutable_data();
  each_row(model, a, [&](py::ssize_t i, const double* row) { return (model.*method)(row, y + i * columns); });
  return out;
}

py::array_t<double> gmr_scalars(const GmrModel& model, const py::object& x, double (GmrModel::*method)(const double*) const noexcept) {
  const Array a = queries(model, x);
  py::array_t<double> out(a.shape(0));
  double* y = out.mutable_data();
  each_row(model, a, [&](py::ssize_t i, const double* row) {
    y[i] = (model.*method)(row);
    return true;
  });
  return out;
}

// ---- The discrete Riccati equation (3.7): 2-D matrices of numbers in, P (and K) out.

Eigen::MatrixXd as_matrix(const py::object& x, const char* name) {
  const Array a = Array::ensure(x);
  if (!a) throw py::type_error(std::string(name) + ": expected an array of numbers, got " + std::string(py::str(py::type::of(x))));
  if (a.ndim() > 2) throw py::value_error(std::string(name) + ": expected a matrix, got " + std::to_string(a.ndim()) + " dimensions");
  // A scalar is a 1 x 1 matrix and a vector a column (B of a single-input system, as scipy takes them).
  const Eigen::Index rows = a.ndim() == 0 ? 1 : a.shape(0), cols = a.ndim() == 2 ? a.shape(1) : 1;
  return Eigen::Map<const Eigen::Matrix<double, Eigen::Dynamic, Eigen::Dynamic, Eigen::RowMajor>>(a.data(), rows, cols);
}

DareSolution lq_solve(const py::object& a, const py::object& b, const py::object& q, const py::object& r) {
  const Eigen::MatrixXd A = as_matrix(a, "a"), B = as_matrix(b, "b"), Q = as_matrix(q, "q"), R = as_matrix(r, "r");
  py::gil_scoped_release unlocked;
  return solve_lq(A, B, Q, R);
}

py::tuple low_rank_em(const py::object& target, const py::object& centres, const py::object& vectors,
                      const py::object& values, double lam, double sigma2, double w, double tolerance, int max_iterations,
                      std::optional<double> cutoff, int threads, const std::string& precision, const py::object& start,
                      int coarse_clusters, double coarse_ratio) {
  const Array ta = as_points(target, "target"), ca = as_points(centres, "centres");
  Array sa;
  if (!start.is_none()) {
    sa = as_points(start, "start");
    if (sa.shape(0) != ca.shape(0) || sa.shape(1) != ca.shape(1)) throw py::value_error("start: expected the shape of centres");
  }
  const Array qa = as_points(vectors, "vectors");
  const Array va = Array::ensure(values);
  if (!va || va.ndim() != 1) throw py::value_error("values: expected a 1-D array of numbers");
  const PointSet t = as_point_set(ta), c = as_point_set(ca);
  if (t.dims != c.dims) {
    throw py::value_error("target and centres have different dimensions (" + std::to_string(t.dims) + " and " +
                          std::to_string(c.dims) + ")");
  }
  if (qa.shape(0) != c.count || qa.shape(1) != va.shape(0)) {
    throw py::value_error("vectors: expected shape (" + std::to_string(c.count) + ", " + std::to_string(va.shape(0)) +
                          ") (len(centres), len(values)), got (" + std::to_string(qa.shape(0)) + ", " +
                          std::to_string(qa.shape(1)) + ")");
  }
  CpdLowRankEmOptions options;
  options.lam = lam;
  options.tolerance = tolerance;
  options.max_iterations = max_iterations;
  options.e_step = e_step_options(cutoff, threads, precision);
  options.coarse_clusters = coarse_clusters;
  options.coarse_ratio = coarse_ratio;
  thread_local CpdWorkspace workspace;
  CpdLowRankEmResult r;
  {
    py::gil_scoped_release unlocked;
    cpd_low_rank_em(t, c, qa.data(), va.data(), static_cast<int>(va.shape(0)), sigma2, w, options, workspace, r,
                    start.is_none() ? nullptr : sa.data());
  }
  const py::ssize_t M = c.count, D = c.dims;
  py::array_t<double> moved({M, D}), weights({M, D}), history(static_cast<py::ssize_t>(r.sigma2_history.size()));
  std::copy(r.moved.begin(), r.moved.end(), moved.mutable_data());
  std::copy(r.weights.begin(), r.weights.end(), weights.mutable_data());
  std::copy(r.sigma2_history.begin(), r.sigma2_history.end(), history.mutable_data());
  return py::make_tuple(moved, weights, history, r.iterations, r.converged, r.pairs_evaluated);
}

py::tuple rigid_em(const py::object& target, const py::object& source, double sigma2, double w, bool yaw_only,
                   bool scale, double tolerance, int max_iterations, std::optional<double> cutoff, int threads,
                   const std::string& precision) {
  const Array ta = as_points(target, "target"), sa = as_points(source, "source");
  const PointSet t = as_point_set(ta), s = as_point_set(sa);
  CpdRigidEmOptions options;
  options.yaw_only = yaw_only;
  options.scale = scale;
  options.tolerance = tolerance;
  options.max_iterations = max_iterations;
  options.e_step = e_step_options(cutoff, threads, precision);
  thread_local CpdWorkspace workspace;
  CpdRigidEmResult r;
  {
    py::gil_scoped_release unlocked;
    cpd_rigid_em(t, s, sigma2, w, options, workspace, r);
  }
  py::array_t<double> rotation({py::ssize_t{3}, py::ssize_t{3}}), translation(3),
      moved({static_cast<py::ssize_t>(s.count), py::ssize_t{3}});
  std::copy(r.rotation, r.rotation + 9, rotation.mutable_data());
  std::copy(r.translation, r.translation + 3, translation.mutable_data());
  std::copy(r.moved.begin(), r.moved.end(), moved.mutable_data());
  return py::make_tuple(rotation, r.scale, translation, moved, r.sigma2, r.objective, r.iterations, r.pairs_evaluated);
}

py::array_t<std::int64_t> spread_points(const py::object& points, int count) {
  const Array a = as_points(points, "points");
  const PointSet p = as_point_set(a);
  if (count < 0) throw py::value_error("count: " + std::to_string(count) + ", must be >= 0");
  std::vector<int> chosen;
  {
    py::gil_scoped_release unlocked;
    chosen = farthest_points(p, count);
  }
  py::array_t<std::int64_t> out(static_cast<py::ssize_t>(chosen.size()));
  std::copy(chosen.begin(), chosen.end(), out.mutable_data());
  return out;
}

// ---- BandedQp: scipy.sparse CSC matrices (read by their shape, indptr, indices and data, the
// layout OSQP takes) and vectors of their sizes; wrong types, formats or sizes raise naming the
// argument before the solver sees them.

using IndexArray = py::array_t<std::int32_t, py::array::c_style | py::array::forcecast>;

// A CSC matrix's arrays, converted (int32 indices, float64 data) and kept alive for its view.
struct CscArrays {
  IndexArray indptr, indices;
  Array data;
  CscView view;
};

CscArrays csc_of(const py::object& M, const char* name) {
  for (const char* field : {"shape", "indptr", "indices", "data"}) {
    if (!py::hasattr(M, field)) {
      throw py::type_error(std::string(name) + ": expected a scipy.sparse CSC matrix, got " + std::string(py::str(py::type::of(M))));
    }
  }
  if (py::hasattr(M, "format") && py::str(M.attr("format")).cast<std::string>() != "csc") {
    throw py::value_error(std::string(name) + ": expected CSC format, got '" + py::str(M.attr("format")).cast<std::string>() +
                          "' (convert with .tocsc())");
  }
  const auto shape = M.attr("shape").cast<std::pair<py::ssize_t, py::ssize_t>>();
  CscArrays c{IndexArray::ensure(M.attr("indptr")), IndexArray::ensure(M.attr("indices")), Array::ensure(M.attr("data")), {}};
  if (!c.indptr || !c.indices || !c.data || c.indptr.ndim() != 1 || c.indices.ndim() != 1 || c.data.ndim() != 1) {
    throw py::value_error(std::string(name) + ": indptr, indices and data must be 1-D arrays of numbers");
  }
  if (c.indptr.shape(0) != shape.second + 1) {
    throw py::value_error(std::string(name) + ": indptr has " + std::to_string(c.indptr.shape(0)) + " entries for " +
                          std::to_string(shape.second) + " columns");
  }
  const py::ssize_t nnz = shape.second >= 0 ? c.indptr.data()[shape.second] : 0;
  if (c.indices.shape(0) < nnz || c.data.shape(0) < nnz) {
    throw py::value_error(std::string(name) + ": indices/data shorter than indptr[-1] = " + std::to_string(nnz));
  }
  c.view = {static_cast<int>(shape.first), static_cast<int>(shape.second), c.indptr.data(), c.indices.data(), c.data.data()};
  return c;
}

// A float64 vector of exactly `size` entries (a converted copy when it is not one already).
Array vector_of(const py::object& v, py::ssize_t size, const char* name) {
  Array a = Array::ensure(v);
  if (!a) throw py::type_error(std::string(name) + ": expected an array of numbers, got " + std::string(py::str(py::type::of(v))));
  if (a.ndim() != 1 || a.shape(0) != size) {
    std::string got = "(";
    for (py::ssize_t d = 0; d < a.ndim(); ++d) got += (d ? ", " : "") + std::to_string(a.shape(d));
    throw py::value_error(std::string(name) + ": expected shape (" + std::to_string(size) + ",), got " + got + (a.ndim() == 1 ? ",)" : ")"));
  }
  return a;
}

py::array_t<double> copy_of(const Eigen::VectorXd& v) {
  py::array_t<double> out(v.size());
  std::copy(v.data(), v.data() + v.size(), out.mutable_data());
  return out;
}

void qp_setup(BandedQp& qp, const py::object& P, const py::object& q, const py::object& A, const py::object& l,
              const py::object& u, int max_iterations, double feasibility_tolerance, double dependence_tolerance,
              bool warm_start) {
  const CscArrays Pc = csc_of(P, "P"), Ac = csc_of(A, "A");
  const Array qa = vector_of(q, Pc.view.cols, "q"), la = vector_of(l, Ac.view.rows, "l"), ua = vector_of(u, Ac.view.rows, "u");
  QpSettings settings;
  settings.max_iterations = max_iterations;
  settings.feasibility_tolerance = feasibility_tolerance;
  settings.dependence_tolerance = dependence_tolerance;
  settings.warm_start = warm_start;
  py::gil_scoped_release unlocked;
  qp.setup(Pc.view, qa.data(), Ac.view, la.data(), ua.data(), settings);
}

void qp_update(BandedQp& qp, const py::object& q, const py::object& l, const py::object& u, const py::object& Px,
               const py::object& Ax) {
  if (qp.num_variables() == 0) throw py::value_error("update: setup() first");
  std::optional<Array> qa, la, ua, pa, aa;
  if (!q.is_none()) qa = vector_of(q, qp.num_variables(), "q");
  if (!l.is_none()) la = vector_of(l, qp.num_rows(), "l");
  if (!u.is_none()) ua = vector_of(u, qp.num_rows(), "u");
  if (!Px.is_none()) pa = vector_of(Px, qp.P_nnz(), "Px");
  if (!Ax.is_none()) aa = vector_of(Ax, qp.A_nnz(), "Ax");
  auto data = [](const std::optional<Array>& a) { return a ? a->data() : nullptr; };
  py::gil_scoped_release unlocked;
  qp.update(data(qa), data(la), data(ua), data(pa), data(aa));
}

}  // namespace

PYBIND11_MODULE(_kernels, m) {
  m.doc() = "Numeric kernels of workcell's learning and grasping code (C++, kernels/): dynamic time warping "
            "(5.1)-(5.6), coherent point drift's E-step (6.8), Gaussian kernel matrices (6.11)-(6.12) and Gaussian "
            "mixture regression (5.15)-(5.17) and the discrete algebraic Riccati equation (3.7) of LQ tracking.";
  // std::invalid_argument from the kernels (it names the argument) becomes ValueError. Local to this
  // module: a global translator would also catch other modules' subclasses of invalid_argument
  // (workcell._ompl.InvalidStateError) before their own, once this module is imported after theirs.
  static py::handle linalg_error = py::object(py::module_::import("numpy.linalg").attr("LinAlgError")).release();
  py::register_local_exception_translator([](std::exception_ptr p) {
    try {
      if (p) std::rethrow_exception(p);
    } catch (const std::invalid_argument& e) {
      PyErr_SetString(PyExc_ValueError, e.what());
    } catch (const RiccatiError& e) {
      // No stabilising solution: numpy's LinAlgError (a ValueError), what scipy raises for it.
      PyErr_SetString(linalg_error.ptr(), e.what());
    }
  });

  m.def("dtw", &cost_and_path, py::arg("a"), py::arg("b"), py::kw_only(), py::arg("window") = py::none(),
        py::arg("local_cost") = "euclidean",
        R"(dtw(a, b, *, window=None, local_cost="euclidean") -> (cost, path)

Dynamic time warping of series a (n,) or (n, d) onto b (m,) or (m, d), eqs. (5.1)-(5.6).
cost: the minimal sum of local costs along the path; local_cost "euclidean" is ||a_i - b_j||
(the thesis's (5.1); |a_i - b_j| for 1-D series), "squared_euclidean" its square.
window: the Sakoe-Chiba r of (5.6), |i - j| <= r (None: no band); it must be >= |n - m|.
path: (K, 2) int64 array of (i, j) from (0, 0) to (n-1, m-1); on ties the diagonal step wins,
then the step in a alone. Summing the local costs along path from its start gives cost exactly.)");
  m.def("dtw_cost", &cost, py::arg("a"), py::arg("b"), py::kw_only(), py::arg("window") = py::none(),
        py::arg("local_cost") = "euclidean",
        R"(dtw_cost(a, b, *, window=None, local_cost="euclidean") -> float

The cost of dtw() without the path: O((n + m) d) memory instead of one byte per band cell.)");
  m.attr("CPD_EXACT_CUTOFF") = kExactCutoff;
  m.def("cpd_e_step", &e_step, py::arg("target"), py::arg("moving"), py::arg("sigma2"), py::arg("w") = 0.0, py::kw_only(),
        py::arg("cutoff") = py::none(), py::arg("threads") = 1, py::arg("precision") = "double",
        R"(cpd_e_step(target, moving, sigma2, w=0.0, *, cutoff=None, threads=1, precision="double")
    -> (p1, pt1, px, np, x_pt1_x, sum_log_den, pairs_evaluated)

The E-step of coherent point drift (thesis (6.8); Myronenko & Song eq. 7) without the M x N
posterior P: target (N, D) are the fixed data points (pycpd's X), moving (M, D) the transformed
centroids (pycpd's TY); P_mn = e_mn / (sum_k e_kn + c), e_mn = exp(-|x_n - ty_m|^2 / (2 sigma2)),
c = (2 pi sigma2)^(D/2) w / (1 - w) M / N, an all-zero column counting as machine epsilon (pycpd).
Returns P 1 (M,), P^T 1 (N,), P X (M, D), N_P = sum(P), sum_n (P^T 1)_n |x_n|^2,
sum_n log(den_n) and the number of (m, n) exponentials computed.
cutoff: skip centroid blocks whose every exponent is below -cutoff; None: CPD_EXACT_CUTOFF (708),
where every skipped term is exactly 0.0 as the kernel computes it, so the sums are the dense ones.
threads: 0 = all cores. precision "single": distances and exponentials in float (twice the
vector width, relative errors of a few 1e-6, cutoff at most 87), the sums in double.)");
  m.def("gaussian_kernel", &kernel_matrix, py::arg("a"), py::arg("b"), py::arg("beta"), py::kw_only(), py::arg("threads") = 1,
        R"(gaussian_kernel(a, b, beta, *, threads=1) -> (len(a), len(b)) array

K_ij = exp(-|a_i - b_j|^2 / (2 beta^2)): CPD's Gram matrix G (a = b, (6.12)) or the kernel rows
G(z, Y) of the displacement field (6.11) at points z.)");

  m.def("cpd_low_rank_em", &low_rank_em, py::arg("target"), py::arg("centres"), py::arg("vectors"), py::arg("values"),
        py::arg("lam"), py::arg("sigma2"), py::arg("w") = 0.0, py::kw_only(), py::arg("tolerance") = 1e-3,
        py::arg("max_iterations") = 100, py::arg("cutoff") = py::none(), py::arg("threads") = 1,
        py::arg("precision") = "double", py::arg("start") = py::none(), py::arg("coarse_clusters") = 0,
        py::arg("coarse_ratio") = 100.0,
        R"(cpd_low_rank_em(target, centres, vectors, values, lam, sigma2, w=0.0, *, tolerance=1e-3,
    max_iterations=100, cutoff=None, threads=1, precision="double", start=None, coarse_clusters=0,
    coarse_ratio=100.0)
    -> (moved, W, sigma2_history, iterations, converged, pairs_evaluated)

Non-rigid CPD's whole EM loop with the low-rank kernel G ~ Q diag(values) Q^T in one call:
target (N, D) the fixed points, centres (M, D) the source Y, vectors Q (M, K), values (K,) > 0.
Each iteration: cpd_e_step (cutoff, threads, precision as there), the Woodbury M-step
(lam sigma2 diag(values)^-1 + Q^T d(P1) Q) h = Q^T (P X - d(P1) Y), T(Y) = Y + Q h, the variance
update (Myronenko & Song eq. 23); stops when sigma2 changes by at most tolerance or after
max_iterations. start: T(Y) to begin from (M, D), None: Y. moved: T(Y); W: the weights of
T(z) = z + G(z, Y) W. coarse_clusters > 0 (3-D, precision "single"): while sigma2 > coarse_ratio
times the clusters' mean squared radius, the E-step runs on that many clusters of the target
(their means weighted by their counts); the convergence test only on all points.)");
  m.def("cpd_rigid_em", &rigid_em, py::arg("target"), py::arg("source"), py::arg("sigma2"), py::arg("w") = 0.0,
        py::kw_only(), py::arg("yaw_only") = false, py::arg("scale") = true, py::arg("tolerance") = 1e-5,
        py::arg("max_iterations") = 100, py::arg("cutoff") = py::none(), py::arg("threads") = 1,
        py::arg("precision") = "double",
        R"(cpd_rigid_em(target, source, sigma2, w=0.0, *, yaw_only=False, scale=True, tolerance=1e-5,
    max_iterations=100, cutoff=None, threads=1, precision="double")
    -> (R, s, t, moved, sigma2, objective, iterations, pairs_evaluated)

Rigid CPD of 3-D points (Myronenko & Song Fig. 2) in one call: T(y) = s R y + t of source onto
target, R about z only with yaw_only, s = 1 unless scale; stops when the negative log-likelihood
changes by at most tolerance relative, or after max_iterations. objective: the negative
log-likelihood of the result (one more E-step). E-step options as cpd_e_step.)");
  m.def("farthest_points", &spread_points, py::arg("points"), py::arg("count"),
        R"(farthest_points(points, count) -> (min(count, n),) int64 indices

Points spread over the set: the one nearest the centroid, then each the farthest from those
chosen before (the first on ties).)");

  py::class_<GmrModel>(m, "GmrModel", R"(GmrModel(weights, means, covariances, input_dim)

Gaussian mixture regression (5.15)-(5.17), rt_controller's own implementation: K weights, (K, D)
means and (K, D, D) covariances over [inputs; outputs], the first input_dim variables the inputs;
at most 16 components and 16 variables. ValueError naming the component for a model the
controller would refuse. Every method takes queries x of shape (n, input_dim), finite; a row that
cannot be evaluated raises ValueError naming it.)")
      .def(py::init(&make_gmr), py::arg("weights"), py::arg("means"), py::arg("covariances"), py::arg("input_dim"))
      .def_property_readonly("num_components", &GmrModel::num_components, "components with weight > 0")
      .def_property_readonly("input_dim", &GmrModel::input_dim)
      .def_property_readonly("output_dim", &GmrModel::output_dim)
      .def_property_readonly_static("max_components", [](py::object) { return GmrModel::kMaxComponents; })
      .def_property_readonly_static("max_dim", [](py::object) { return GmrModel::kMaxDim; })
      .def("predict", [](const GmrModel& g, const py::object& x) { return gmr_rows(g, x, g.output_dim(), &GmrModel::predict); },
           py::arg("x"), "(n, output_dim): y(x) of (5.17)")
      .def("responsibilities",
           [](const GmrModel& g, const py::object& x) { return gmr_rows(g, x, g.num_components(), &GmrModel::responsibilities); },
           py::arg("x"), "(n, num_components): h_k(x), rows summing to 1")
      .def("correction",
           [](const GmrModel& g, const py::object& x) { return gmr_rows(g, x, g.output_dim(), &GmrModel::correction); },
           py::arg("x"), "(n, output_dim): y at x clamped into the input box, times support(x)")
      .def("mahalanobis", [](const GmrModel& g, const py::object& x) { return gmr_scalars(g, x, &GmrModel::mahalanobis); },
           py::arg("x"), "(n,): the smallest Mahalanobis distance to a component's input Gaussian")
      .def("support", [](const GmrModel& g, const py::object& x) { return gmr_scalars(g, x, &GmrModel::support); },
           py::arg("x"), "(n,): 1 within support_radius() of a component, exp(-(d^2 - r^2) / 2) beyond")
      .def("support_radius", &GmrModel::support_radius)
      .def(
          "input_box",
          [](const GmrModel& g) {
            py::array_t<double> low(g.input_dim()), high(g.input_dim());
            for (int i = 0; i < g.input_dim(); ++i) {
              low.mutable_data()[i] = g.input_low(i);
              high.mutable_data()[i] = g.input_high(i);
            }
            return py::make_tuple(low, high);
          },
          "(low, high): per input the smallest mu - 3 sigma and the largest mu + 3 sigma");

  m.def(
      "solve_discrete_are",
      [](const py::object& a, const py::object& b, const py::object& q, const py::object& r) { return lq_solve(a, b, q, r).P; },
      py::arg("a"), py::arg("b"), py::arg("q"), py::arg("r"),
      R"(solve_discrete_are(a, b, q, r) -> (n, n) array P

The stabilising solution of P = Q + A'PA - A'PB (R + B'PB)^-1 B'PA, thesis (3.7), as
scipy.linalg.solve_discrete_are(a, b, q, r) (by structured doubling; rt_controller's LQ tracking
mode uses this very solver). a (n, n), b (n, m) or (n,), q (n, n) symmetric positive
semi-definite, r (m, m) symmetric positive definite. ValueError naming the argument for shapes,
NaN, asymmetry or definiteness; numpy.linalg.LinAlgError when there is no stabilising solution.)");
  m.def(
      "dlqr",
      [](const py::object& a, const py::object& b, const py::object& q, const py::object& r) {
        const DareSolution s = lq_solve(a, b, q, r);
        return py::make_tuple(s.K, s.P, s.iterations, s.residual);
      },
      py::arg("a"), py::arg("b"), py::arg("q"), py::arg("r"),
      R"(dlqr(a, b, q, r) -> (K, P, iterations, residual)

The infinite-horizon LQ gain of (3.8), u = -K x with K = (R + B'PB)^-1 B'PA, the P of
solve_discrete_are, the doubling steps taken and the relative residual of (3.7). Same arguments
and errors as solve_discrete_are.)");
  py::class_<BandedQp>(m, "BandedQp", R"(BandedQp()

Convex QP min 1/2 x'Px + q'x subject to l <= Ax <= u (OSQP's form) by the Goldfarb–Idnani dual
active-set method with a banded Cholesky of P (kernels/include/workcell/kernels/banded_qp.hpp):
exact at the solution (an active set, not a tolerance), for positive definite P of small
half-bandwidth (found from P's pattern). workcell.planning.qp wraps it in Contract 1's form.)")
      .def(py::init<>())
      .def("setup", &qp_setup, py::arg("P"), py::arg("q"), py::arg("A"), py::arg("l"), py::arg("u"), py::kw_only(),
           py::arg("max_iterations") = 0, py::arg("feasibility_tolerance") = 1e-10, py::arg("dependence_tolerance") = 1e-10,
           py::arg("warm_start") = true,
           R"(setup(P, q, A, l, u, *, max_iterations=0, feasibility_tolerance=1e-10, dependence_tolerance=1e-10, warm_start=True)

P: scipy CSC (n x n), its upper triangle only, positive definite; A: scipy CSC (m x n); q (n,),
l, u (m,) with -inf / +inf for no bound and l <= u (l == u: an equality row). max_iterations 0:
10 (n + m) + 100 add/drop steps. ValueError naming the argument for wrong shapes, formats, NaN,
l > u or entries below P's diagonal. A P that is not positive definite: solve() says so.)")
      .def("update", &qp_update, py::kw_only(), py::arg("q") = py::none(), py::arg("l") = py::none(), py::arg("u") = py::none(),
           py::arg("Px") = py::none(), py::arg("Ax") = py::none(),
           R"(update(*, q=None, l=None, u=None, Px=None, Ax=None)

New vectors, or new values of P and A in the CSC data order of the matrices given at setup (same
patterns); None: unchanged. A new Px refactors P. Allocates nothing in the solver.)")
      .def(
          "solve",
          [](BandedQp& qp) {
            QpStatus status;
            {
              py::gil_scoped_release unlocked;
              status = qp.solve();
            }
            return std::string(to_string(status));
          },
          R"(solve() -> status: "solved", "primal infeasible", "max iterations", "not positive definite" or "not set up".)")
      .def_property_readonly("x", [](const BandedQp& qp) { return copy_of(qp.x()); }, "(n,) the last solve's x")
      .def_property_readonly("y", [](const BandedQp& qp) { return copy_of(qp.y()); },
                             "(m,) its duals, OSQP's sign: Px + q + A'y = 0, y < 0 at a lower bound, > 0 at an upper")
      .def_property_readonly("status", [](const BandedQp& qp) { return std::string(to_string(qp.status())); })
      .def_property_readonly("iterations", &BandedQp::iterations, "add/drop steps of the last solve")
      .def_property_readonly("active_count", &BandedQp::active_count, "rows in the final working set")
      .def_property_readonly("half_bandwidth", &BandedQp::half_bandwidth)
      .def_property_readonly("objective", &BandedQp::objective, "1/2 x'Px + q'x at x");
  m.def(
      "event_log_steps",
      [](const py::buffer& file, std::int64_t start) {
        const py::buffer_info info = file.request();
        if (info.ndim != 1 || info.itemsize != 1) throw std::invalid_argument("file: a buffer of bytes");
        if (start < 0) throw std::invalid_argument("start: must be >= 0");
        auto offsets = std::make_unique<std::vector<std::int64_t>>();
        std::int64_t end;
        {
          py::gil_scoped_release release;  // the walk reads the mapped file only
          end = event_log_steps(static_cast<const std::uint8_t*>(info.ptr), static_cast<std::int64_t>(info.size),
                                start, *offsets);
        }
        auto* raw = offsets.release();
        py::capsule owner(raw, [](void* p) { delete static_cast<std::vector<std::int64_t>*>(p); });
        return py::make_tuple(py::array_t<std::int64_t>(static_cast<py::ssize_t>(raw->size()), raw->data(), owner), end);
      },
      py::arg("file"), py::arg("start") = 0,
      R"(event_log_steps(file, start=0) -> (offsets, end)

The byte offsets (int64 array) of the event headers of an lcm-logger file (a bytes-like object,
e.g. an mmap) reached from `start` by stepping over each event by its two lengths, while a whole
28-byte header is left; `end` is where the walk stopped (> len(file): the last event is cut
short). The headers' validity is the caller's to check (workcell.logfile.LogIndex).)");
}

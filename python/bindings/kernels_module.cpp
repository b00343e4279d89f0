// workcell._kernels: the numeric kernels of the learning code for Python (kernels/), numpy in and
// out. Series are (n,) or (n, d) arrays of numbers; anything else, a NaN, different dimensions or
// a negative window raise ValueError (TypeError for what is not an array of numbers) naming the
// argument. The computation runs without the GIL, on a per-thread workspace reused between calls.
#include <pybind11/numpy.h>
#include <pybind11/pybind11.h>
#include <pybind11/stl.h>

#include "workcell/kernels/dtw.hpp"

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

}  // namespace

PYBIND11_MODULE(_kernels, m) {
  m.doc() = "Numeric kernels of workcell's learning code (C++, kernels/): dynamic time warping (5.1)-(5.6).";
  // std::invalid_argument from the kernels (it names the argument) becomes ValueError.
  py::register_exception_translator([](std::exception_ptr p) {
    try {
      if (p) std::rethrow_exception(p);
    } catch (const std::invalid_argument& e) {
      PyErr_SetString(PyExc_ValueError, e.what());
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
}

// workcell._ompl: the OMPL baseline of the chapter-7 planner for Python, a thin binding of
// workcell_planning_ompl (planning_ompl/: RRTConnect and PathSimplifier on the core's capsule
// distances; its header states the rules). numpy in and out; the planning runs without the GIL.
#include <pybind11/eigen.h>
#include <pybind11/pybind11.h>
#include <pybind11/stl.h>

#include <string>
#include <utility>
#include <vector>

#include "workcell/planning_ompl/rrt_connect.hpp"

namespace py = pybind11;
using namespace workcell::core;
using namespace workcell::planning_ompl;

PYBIND11_MODULE(_ompl, m) {
  m.doc() =
      "workcell OMPL baseline: RRTConnect in joint space with the core's capsule distances as the validity check, "
      "a swept-motion validator and OMPL's PathSimplifier (C++, planning_ompl/).";
  // The core's types (RobotModel, Obstacle) and ModelError -> ValueError are registered by workcell._core.
  py::module_::import("workcell._core");
  py::register_exception<InvalidStateError>(m, "InvalidStateError", PyExc_ValueError);

  py::class_<PlanResult>(m, "PlanResult")
      .def_property_readonly("status", [](const PlanResult& r) { return std::string(to_string(r.status)); },
                             "solved, timeout (no path within the time limit) or failed")
      .def_property_readonly("solved", &PlanResult::solved)
      .def_readonly("path", &PlanResult::path, "vertices x dof (rad); empty unless solved")
      .def_readonly("raw_vertices", &PlanResult::raw_vertices)
      .def_readonly("tree_states", &PlanResult::tree_states)
      .def_readonly("planning_s", &PlanResult::planning_s)
      .def_readonly("simplify_s", &PlanResult::simplify_s)
      .def_readonly("validity_checks", &PlanResult::validity_checks)
      .def_readonly("min_clearance_m", &PlanResult::min_clearance_m)
      .def_readonly("message", &PlanResult::message);

  m.def(
      "plan",
      [](const RobotModel& model, std::vector<Obstacle> obstacles, std::vector<std::string> obstacle_names,
         std::vector<std::pair<int, int>> pairs, const Eigen::VectorXd& start, const Eigen::VectorXd& goal,
         Eigen::VectorXd lower, Eigen::VectorXd upper, double d_min, Eigen::VectorXd lever_arms, double resolution_m,
         double time_limit_s, unsigned seed, bool simplify, double range) {
        Query query;
        query.model = &model;
        query.obstacles = std::move(obstacles);
        query.obstacle_names = std::move(obstacle_names);
        query.pairs = std::move(pairs);
        query.lower = std::move(lower);
        query.upper = std::move(upper);
        query.lever_arms = std::move(lever_arms);
        query.d_min = d_min;
        query.resolution_m = resolution_m;
        Options options;
        options.time_limit_s = time_limit_s;
        options.seed = seed;
        options.simplify = simplify;
        options.range = range;
        py::gil_scoped_release unlocked;  // only C++ objects from here on
        return plan(query, start, goal, options);
      },
      py::arg("model"), py::arg("obstacles"), py::arg("obstacle_names"), py::arg("pairs"), py::arg("start"),
      py::arg("goal"), py::arg("lower"), py::arg("upper"), py::arg("d_min"), py::arg("lever_arms"),
      py::arg("resolution_m") = 0.005, py::arg("time_limit_s") = 1.0, py::arg("seed") = 1u, py::arg("simplify") = true,
      py::arg("range") = 0.0,
      "RRTConnect from start to goal in the joint box [lower, upper], every state at least d_min from the obstacles "
      "over the (capsule, obstacle) index pairs, motions checked every resolution_m of robot travel (bounded with "
      "lever_arms); then PathSimplifier (reduceVertices, collapseCloseVertices, shortcutPath). Raises "
      "InvalidStateError (a ValueError) for a start or goal outside the bounds or closer than d_min, ValueError for "
      "bad arguments; a query without a path returns status 'timeout'.");
}

// workcell._core: the robot model core for Python. numpy in, numpy out; every input is checked
// (size, finiteness) and a bad one raises ValueError naming the argument.
#include <pybind11/eigen.h>
#include <pybind11/pybind11.h>
#include <pybind11/stl.h>

#include <limits>

#include "workcell/core/batch_collision.hpp"
#include "workcell/core/collision.hpp"
#include "workcell/core/dynamics.hpp"
#include "workcell/core/inverse_kinematics.hpp"
#include "workcell/core/kinematics.hpp"
#include "workcell/core/model.hpp"

namespace py = pybind11;
using namespace workcell::core;

namespace {

// Arguments: references to the caller's numpy arrays, no copy for float64 arrays (contiguous
// vectors; poses in any layout); pybind11 converts anything else (lists, other dtypes) into a
// temporary first. Results: numpy arrays allocated by numpy and written in place (column-major,
// the layout pybind11 gives Eigen matrices), not Eigen objects copied out.
using Vector = Eigen::VectorXd;
using VectorArg = Eigen::Ref<const Eigen::VectorXd>;
using PoseArg = py::EigenDRef<const Eigen::Matrix4d>;
using Matrix4 = Eigen::Matrix4d;
using Vector6 = Eigen::Matrix<double, 6, 1>;
using VectorOut = py::array_t<double>;
using ConfigurationsArg = Eigen::Ref<const Eigen::Matrix<double, Eigen::Dynamic, Eigen::Dynamic, Eigen::RowMajor>>;
using PairsArg = Eigen::Matrix<int, Eigen::Dynamic, 2, Eigen::RowMajor>;
using MatrixOut = py::array_t<double, py::array::f_style>;

VectorOut new_vector(int n) { return VectorOut(n); }
Eigen::Map<Eigen::VectorXd> map(VectorOut& a) { return {a.mutable_data(), a.shape(0)}; }
MatrixOut new_matrix(int rows, int cols) { return MatrixOut({rows, cols}); }
Eigen::Map<Eigen::MatrixXd> map(MatrixOut& a) { return {a.mutable_data(), a.shape(0), a.shape(1)}; }

Eigen::Isometry3d to_isometry(const PoseArg& T, const char* what) {
  if (!T.allFinite()) throw ModelError(std::string(what) + ": the pose has non-finite entries");
  const Eigen::Matrix3d R = T.topLeftCorner<3, 3>();
  if (!(R.transpose() * R).isIdentity(1e-6) || R.determinant() < 0 || !T.row(3).isApprox(Eigen::RowVector4d(0, 0, 0, 1))) {
    throw ModelError(std::string(what) + ": not a rigid transform (4x4 with a rotation block and last row 0 0 0 1)");
  }
  Eigen::Isometry3d iso;
  iso.matrix() = T;
  return iso;
}

// A model with its workspace and IK solver: the convenient unit for Python callers.
class Robot {
 public:
  // The model lives on the heap so that data_ and ik_, which refer to it, survive moves of Robot.
  explicit Robot(RobotModel model)
      : owned_(std::make_shared<const RobotModel>(std::move(model))), model_(*owned_), data_(model_), batch_(model_),
        ik_(model_) {}

  const RobotModel& model() const { return model_; }

  // A frame is given by name or by index (RobotModel.frame_id). The argument is taken as a bare
  // handle and its type tested through the C API: one overload, so a name costs no failed attempt
  // at an int overload (measured: that attempt, which converts q first, costs about 0.2 us).
  int frame_index(const py::handle& frame) const {
    if (PyUnicode_Check(frame.ptr())) return model_.frame_id(frame.cast<std::string>());
    py::detail::make_caster<int> index;  // int, or anything with __index__ (numpy integers)
    if (!index.load(frame, true)) throw py::type_error("frame: expected a frame name (str) or index (int)");
    const int i = static_cast<int>(index);
    if (i < 0 || i >= static_cast<int>(model_.frames.size())) throw ModelError("frame index " + std::to_string(i) + " out of range");
    return i;
  }

  void fk(const VectorArg& q) {
    check_joint_vector(model_, q, "q");
    forward_kinematics(model_, data_, q);
  }

  MatrixOut frame_pose_of(const VectorArg& q, const py::handle& frame) {
    const int f = frame_index(frame);
    fk(q);
    MatrixOut T = new_matrix(4, 4);
    map(T) = frame_pose(model_, data_, f).matrix();
    return T;
  }

  std::vector<Matrix4> link_poses(const VectorArg& q) {
    fk(q);
    std::vector<Matrix4> out;
    for (int i = 0; i <= model_.dof(); ++i) out.push_back(link_pose(data_, i).matrix());
    return out;
  }

  MatrixOut frame_jacobian_of(const VectorArg& q, const py::handle& frame) {
    const int f = frame_index(frame);
    fk(q);
    MatrixOut J = new_matrix(6, model_.dof());
    frame_jacobian(model_, data_, f, map(J));
    return J;
  }

  MatrixOut point_jacobian_of(const VectorArg& q, int link, const Eigen::Vector3d& point) {
    if (link < 0 || link > model_.dof()) throw ModelError("link index " + std::to_string(link) + " out of range");
    if (!point.allFinite()) throw ModelError("point: not finite");
    fk(q);
    MatrixOut J = new_matrix(6, model_.dof());
    point_jacobian(model_, data_, link, point, map(J));
    return J;
  }

  VectorOut rnea_of(const VectorArg& q, const VectorArg& qd, const VectorArg& qdd) {
    check_joint_vector(model_, q, "q");
    check_joint_vector(model_, qd, "qd");
    check_joint_vector(model_, qdd, "qdd");
    VectorOut tau = new_vector(model_.dof());
    rnea(model_, data_, q, qd, qdd, map(tau));
    return tau;
  }

  MatrixOut mass_matrix_of(const VectorArg& q) {
    check_joint_vector(model_, q, "q");
    MatrixOut M = new_matrix(model_.dof(), model_.dof());
    mass_matrix(model_, data_, q, map(M));
    return M;
  }

  VectorOut gravity_of(const VectorArg& q) {
    check_joint_vector(model_, q, "q");
    VectorOut g = new_vector(model_.dof());
    gravity_torque(model_, data_, q, map(g));
    return g;
  }

  VectorOut coriolis_of(const VectorArg& q, const VectorArg& qd) {
    check_joint_vector(model_, q, "q");
    check_joint_vector(model_, qd, "qd");
    VectorOut c = new_vector(model_.dof());
    coriolis_torque(model_, data_, q, qd, map(c));
    return c;
  }

  VectorOut motor_torque_of(const VectorArg& q, const VectorArg& qd, const VectorArg& qdd, const Vector6& f_ext) {
    check_joint_vector(model_, q, "q");
    check_joint_vector(model_, qd, "qd");
    check_joint_vector(model_, qdd, "qdd");
    if (!f_ext.allFinite()) throw ModelError("f_ext: not finite");
    VectorOut tau = new_vector(model_.dof());
    motor_torque(model_, data_, q, qd, qdd, f_ext, map(tau));
    return tau;
  }

  // Every solution as one row of a (k x dof) array (row-major: a row is a contiguous vector).
  py::array_t<double> ik_all(const PoseArg& T) {
    ik_.solve_all(to_isometry(T, "target"), data_, ik_solutions_);
    const int n = model_.dof();
    py::array_t<double> out({static_cast<py::ssize_t>(ik_solutions_.size()), static_cast<py::ssize_t>(n)});
    double* row = out.mutable_data();
    for (const IkSolution& s : ik_solutions_) {
      Eigen::Map<Eigen::VectorXd>(row, n) = s.q;
      row += n;
    }
    return out;
  }

  py::object ik_nearest(const PoseArg& T, const VectorArg& seed) {
    const Eigen::Isometry3d target = to_isometry(T, "target");
    VectorJ q;
    if (!ik_.solve_nearest(target, seed, data_, q)) return py::none();
    VectorOut out = new_vector(model_.dof());
    map(out) = q;
    return std::move(out);
  }

  std::vector<DistanceResult> distances(const VectorArg& q, const std::vector<Obstacle>& obstacles) {
    for (const Obstacle& o : obstacles) check_obstacle(o);
    fk(q);
    std::vector<DistanceResult> out;
    for (int c = 0; c < static_cast<int>(model_.collision.size()); ++c) {
      for (const Obstacle& o : obstacles) out.push_back(capsule_distance(model_, data_, c, o));
    }
    return out;
  }

  py::tuple distance_gradient(const VectorArg& q, int capsule, const Obstacle& obstacle) {
    if (capsule < 0 || capsule >= static_cast<int>(model_.collision.size())) {
      throw ModelError("capsule index " + std::to_string(capsule) + " out of range");
    }
    check_obstacle(obstacle);
    fk(q);
    VectorOut grad = new_vector(model_.dof());
    const DistanceResult r = capsule_distance_gradient(model_, data_, capsule, obstacle, map(grad));
    return py::make_tuple(r, grad);
  }

  // The planner's queries in one call: the signed distance of each (capsule, obstacle) pair of
  // `pairs` (P x 2 indices) at each row of Q (m x dof) -> D (m x P); with gradients also
  // G (m x P x dof), G[t, k] = d D[t, k] / dq. The core's batch kernel: blocks of configurations
  // evaluated together (SIMD across configurations), no Python loop over rows or pairs.
  py::object pair_distances(const ConfigurationsArg& Q, const std::vector<Obstacle>& obstacles, const PairsArg& pairs,
                            bool gradients) {
    const py::ssize_t m = Q.rows(), P = pairs.rows(), dof = model_.dof();
    py::array_t<double> D({m, P});
    py::array_t<double> G(gradients ? std::vector<py::ssize_t>{m, P, dof} : std::vector<py::ssize_t>{0});
    batch_pair_distances(model_, batch_, Q, obstacles, pairs, D.mutable_data(), gradients ? G.mutable_data() : nullptr);
    if (gradients) return py::make_tuple(D, G);
    return std::move(D);
  }

  // The same through the scalar path (one FK and capsule_distance(_gradient) per row and pair):
  // the reference the batch kernel is tested and benchmarked against.
  py::object pair_distances_scalar(const ConfigurationsArg& Q, const std::vector<Obstacle>& obstacles,
                                   const PairsArg& pairs, bool gradients) {
    const int dof = model_.dof();
    check_pairs(model_, obstacles, pairs);
    if (Q.cols() != dof) throw ModelError("configurations: expected " + std::to_string(dof) + " columns, got " + std::to_string(Q.cols()));
    const py::ssize_t m = Q.rows(), P = pairs.rows();
    py::array_t<double> D({m, P});
    py::array_t<double> G(gradients ? std::vector<py::ssize_t>{m, P, dof} : std::vector<py::ssize_t>{0});
    double* d = D.mutable_data();
    double* g = G.mutable_data();
    for (py::ssize_t t = 0; t < m; ++t) {
      fk(Q.row(t).transpose());
      for (py::ssize_t k = 0; k < P; ++k) {
        const Obstacle& o = obstacles[pairs(k, 1)];
        if (gradients) {
          *d++ = capsule_distance_gradient(model_, data_, pairs(k, 0), o, Eigen::Map<Eigen::VectorXd>(g, dof)).distance;
          g += dof;
        } else {
          *d++ = capsule_distance(model_, data_, pairs(k, 0), o).distance;
        }
      }
    }
    if (gradients) return py::make_tuple(D, G);
    return std::move(D);
  }

  // The sampled minima of the path through `knots` ((K + 1) x dof), per step and pair: see
  // step_minima in batch_collision.hpp. -> (D (K x P), S (K x P), G (K x P x dof)).
  // With `steps` ((K,) bools) only the flagged steps are sampled.
  py::tuple step_minima_of(const ConfigurationsArg& knots, const std::vector<Obstacle>& obstacles, const PairsArg& pairs,
                           double resolution_m, const py::object& steps, const py::object& above) {
    const py::ssize_t K = std::max<py::ssize_t>(knots.rows() - 1, 0), P = pairs.rows(), dof = model_.dof();
    py::array_t<bool, py::array::c_style | py::array::forcecast> mask;
    if (!steps.is_none()) {
      mask = py::array_t<bool, py::array::c_style | py::array::forcecast>::ensure(steps);
      if (!mask || mask.ndim() != 1 || mask.shape(0) != K) {
        throw ModelError("steps: expected a (" + std::to_string(K) + ",) bool mask, one flag per step");
      }
    }
    py::array_t<double> D({K, P}), S({K, P}), G({K, P, dof});
    step_minima(model_, batch_, knots, obstacles, pairs, resolution_m, D.mutable_data(), S.mutable_data(),
                G.mutable_data(), steps.is_none() ? nullptr : mask.data(),
                above.is_none() ? std::numeric_limits<double>::infinity() : above.cast<double>());
    return py::make_tuple(D, S, G);
  }

  // Distances and gradients at given points of the steps: see pair_distances_at in
  // batch_collision.hpp. -> (D (M,), G (M x dof)).
  py::tuple pair_distances_at_of(const ConfigurationsArg& knots, const std::vector<Obstacle>& obstacles,
                                 const PairsArg& pairs, const Eigen::Ref<const Eigen::Matrix<std::int64_t, Eigen::Dynamic, 1>>& steps,
                                 const VectorArg& s, const Eigen::Ref<const Eigen::Matrix<std::int64_t, Eigen::Dynamic, 1>>& pair_index) {
    const py::ssize_t M = steps.size(), dof = model_.dof();
    if (s.size() != M || pair_index.size() != M) {
      throw ModelError("steps, s, pair_index: expected the same length, got " + std::to_string(M) + ", " +
                       std::to_string(s.size()) + ", " + std::to_string(pair_index.size()));
    }
    py::array_t<double> D(M), G({M, dof});
    pair_distances_at(model_, batch_, knots, obstacles, pairs, steps.data(), s.data(), pair_index.data(),
                      static_cast<int>(M), D.mutable_data(), G.mutable_data());
    return py::make_tuple(D, G);
  }

  Vector lever_arms_of() const { return batch_.arms; }  // lever_arms(model), computed once

 private:
  std::shared_ptr<const RobotModel> owned_;
  const RobotModel& model_;
  RobotData data_;
  BatchData batch_;  // the batch kernels' workspace
  AnalyticIk ik_;
  std::vector<IkSolution> ik_solutions_;  // ik_all's scratch, its capacity kept between calls
};

}  // namespace

PYBIND11_MODULE(_core, m) {
  m.doc() = "workcell robot model core: kinematics, dynamics, IK and collision distances (C++).";
  py::register_exception<ModelError>(m, "ModelError", PyExc_ValueError);

  py::class_<Capsule>(m, "Capsule")
      .def_readonly("name", &Capsule::name)
      .def_readonly("link", &Capsule::link)
      .def_readonly("a", &Capsule::a)
      .def_readonly("b", &Capsule::b)
      .def_readonly("radius", &Capsule::radius);

  py::class_<RobotModel>(m, "RobotModel")
      .def_static("load", &load_robot_model, py::arg("urdf"), py::arg("drivetrain_yaml"), py::arg("collision_yaml"),
                  py::arg("tool_frame") = "tcp", "Load a robot; raises ModelError (a ValueError) naming file, line and field.")
      .def_static("load_default", &load_default_robot_model, "The project's LR Mate 200iD/7L (model/).")
      .def_property_readonly("name", [](const RobotModel& r) { return r.name; })
      .def_property_readonly("dof", &RobotModel::dof)
      .def_property_readonly("joint_names", [](const RobotModel& r) {
        std::vector<std::string> v;
        for (const auto& j : r.joints) v.push_back(j.name);
        return v;
      })
      .def_property_readonly("link_names", [](const RobotModel& r) { return r.link_names; })
      .def_property_readonly("frame_names", [](const RobotModel& r) {
        std::vector<std::string> v;
        for (const auto& f : r.frames) v.push_back(f.name);
        return v;
      })
      .def_property_readonly("tool_frame", [](const RobotModel& r) { return r.frames[r.tool_frame].name; })
      .def_property_readonly("lower_limits", [](const RobotModel& r) { return Vector(r.lower_limits()); })
      .def_property_readonly("upper_limits", [](const RobotModel& r) { return Vector(r.upper_limits()); })
      .def_property_readonly("velocity_limits", [](const RobotModel& r) { return Vector(r.velocity_limits()); })
      .def_property_readonly("gravity", [](const RobotModel& r) { return Eigen::Vector3d(r.gravity); })
      .def_property_readonly("gear_ratio", [](const RobotModel& r) { return Vector(r.drive.gear_ratio); })
      .def_property_readonly("joint_stiffness", [](const RobotModel& r) { return Vector(r.drive.joint_stiffness); })
      .def_property_readonly("motor_torque_limit", [](const RobotModel& r) { return Vector(r.drive.motor_torque_limit); })
      .def_property_readonly("encoder_counts_per_rev", [](const RobotModel& r) { return r.drive.encoder_counts_per_rev; })
      .def_property_readonly("capsules", [](const RobotModel& r) { return r.collision; })
      .def("frame_id", &RobotModel::frame_id);

  py::enum_<ShapeType>(m, "ShapeType")
      .value("SPHERE", ShapeType::kSphere)
      .value("CAPSULE", ShapeType::kCapsule)
      .value("BOX", ShapeType::kBox)
      .value("PLANE", ShapeType::kPlane);

  py::class_<Obstacle>(m, "Obstacle")
      .def(py::init<>())
      .def_readwrite("type", &Obstacle::type)
      .def_property(
          "pose", [](const Obstacle& o) { return Matrix4(o.pose.matrix()); },
          [](Obstacle& o, const Matrix4& T) { o.pose = to_isometry(T, "Obstacle.pose"); })
      .def_readwrite("radius", &Obstacle::radius)
      .def_readwrite("half_length", &Obstacle::half_length)
      .def_readwrite("half_extents", &Obstacle::half_extents)
      .def_static("sphere", [](const Eigen::Vector3d& c, double r) {
        Obstacle o; o.type = ShapeType::kSphere; o.pose.translation() = c; o.radius = r; check_obstacle(o); return o; })
      .def_static("capsule", [](const Matrix4& T, double half_length, double r) {
        Obstacle o; o.type = ShapeType::kCapsule; o.pose = to_isometry(T, "pose"); o.half_length = half_length; o.radius = r;
        check_obstacle(o); return o; })
      .def_static("box", [](const Matrix4& T, const Eigen::Vector3d& half_extents) {
        Obstacle o; o.type = ShapeType::kBox; o.pose = to_isometry(T, "pose"); o.half_extents = half_extents;
        check_obstacle(o); return o; })
      .def_static("plane", [](const Matrix4& T) {
        Obstacle o; o.type = ShapeType::kPlane; o.pose = to_isometry(T, "pose"); check_obstacle(o); return o; });

  py::class_<DistanceResult>(m, "DistanceResult")
      .def_readonly("distance", &DistanceResult::distance)
      .def_readonly("point_on_robot", &DistanceResult::point_on_robot)
      .def_readonly("point_on_obstacle", &DistanceResult::point_on_obstacle)
      .def_readonly("normal", &DistanceResult::normal);

  py::class_<Robot>(m, "Robot", "A robot model with its own workspace. Not thread-safe: one per thread.")
      .def(py::init<RobotModel>(), py::arg("model"))
      .def(py::init([] { return Robot(load_default_robot_model()); }))
      .def_property_readonly("model", &Robot::model, py::return_value_policy::reference_internal)
      .def("frame_pose", &Robot::frame_pose_of, py::arg("q"), py::arg("frame") = "tcp",
           "4x4 pose of a frame (name, or index from RobotModel.frame_id) in base_link.")
      .def("link_poses", &Robot::link_poses, py::arg("q"))
      .def("frame_jacobian", &Robot::frame_jacobian_of, py::arg("q"), py::arg("frame") = "tcp",
           "6 x dof geometric Jacobian of the frame origin (name or index): rows linear, then angular, base frame.")
      .def("point_jacobian", &Robot::point_jacobian_of, py::arg("q"), py::arg("link"), py::arg("point"))
      .def("rnea", &Robot::rnea_of, py::arg("q"), py::arg("qd"), py::arg("qdd"), "Inverse dynamics M qdd + C qd + G.")
      .def("mass_matrix", &Robot::mass_matrix_of, py::arg("q"))
      .def("gravity_torque", &Robot::gravity_of, py::arg("q"))
      .def("coriolis_torque", &Robot::coriolis_of, py::arg("q"), py::arg("qd"))
      .def("motor_torque", &Robot::motor_torque_of, py::arg("q"), py::arg("qd"), py::arg("qdd"),
           py::arg("f_ext") = Vector6::Zero(), "Motor torques of eqs. (2.3)-(2.4).")
      .def("ik_all", &Robot::ik_all, py::arg("target"),
           "Every IK solution within the limits for a 4x4 tool pose, one per row of a (k x dof) array (k = 0: none).")
      .def("ik_nearest", &Robot::ik_nearest, py::arg("target"), py::arg("seed"), "Solution nearest the seed, or None.")
      .def("distances", &Robot::distances, py::arg("q"), py::arg("obstacles"),
           "Signed distances, capsule-major: result[c * len(obstacles) + o].")
      .def("distance_gradient", &Robot::distance_gradient, py::arg("q"), py::arg("capsule"), py::arg("obstacle"),
           "(DistanceResult, d distance / dq).")
      .def("pair_distances", &Robot::pair_distances, py::arg("configurations"), py::arg("obstacles"), py::arg("pairs"),
           py::arg("gradients") = false,
           "Signed distances of the (capsule, obstacle) index pairs (P x 2) at each configuration (m x dof): D (m x P); "
           "with gradients=True the tuple (D, G), G (m x P x dof) the gradients d D / dq.")
      .def("pair_distances_scalar", &Robot::pair_distances_scalar, py::arg("configurations"), py::arg("obstacles"),
           py::arg("pairs"), py::arg("gradients") = false,
           "pair_distances through the scalar path (one FK and one distance call per configuration and pair): the "
           "reference of the batch kernel's tests and bench.")
      .def("step_minima", &Robot::step_minima_of, py::arg("knots"), py::arg("obstacles"), py::arg("pairs"),
           py::arg("resolution_m"), py::arg("steps") = py::none(), py::arg("above") = py::none(),
           "Per step k (knots[k] -> knots[k+1]) of the path through knots ((K+1) x dof), sampled at s = i / c_k, "
           "i = 0..c_k, c_k = max(1, ceil(lever_arms . |knots[k+1] - knots[k]| / resolution_m)), and per pair (P x 2): "
           "(D, S, G), D (K x P) the smallest signed distance, S (K x P) its s (the first sample attaining it), "
           "G (K x P x dof) d distance / dq at that sample. steps: optional (K,) bool mask; the steps not marked "
           "get D = +inf, S = -1, G = 0. above: optional distance (m); a (step, pair) provably above it over the whole "
           "step (knot distances and lever-arm travel) is not sampled and gets D = that lower bound, S = -1, G = 0.")
      .def("pair_distances_at", &Robot::pair_distances_at_of, py::arg("knots"), py::arg("obstacles"), py::arg("pairs"),
           py::arg("steps"), py::arg("s"), py::arg("pair_index"),
           "(D (M,), G (M x dof)): D[i] the signed distance of pair pairs[pair_index[i]] at s[i] of step steps[i] "
           "(knots[k] + s (knots[k+1] - knots[k]), the configuration step_minima samples), G[i] its gradient.")
      .def("lever_arms", &Robot::lever_arms_of,
           "Per joint, a bound (m) on the distance from its axis to any point of the capsules it moves: between two "
           "configurations no point moves farther than lever_arms . |b - a|.");
}

// RobotModel / RobotData, and loading of the drive-train and collision YAML files (through
// workcell::config: file:line: field 'a.b': what, unknown fields refused).
#include "workcell/core/model.hpp"

#include <cmath>
#include <cstdlib>
#include <sstream>

#include "model_loading.hpp"
#include "workcell/core/config.hpp"

#ifndef WORKCELL_DEFAULT_MODEL_DIR
#define WORKCELL_DEFAULT_MODEL_DIR "model"
#endif

namespace workcell::core {

int RobotModel::frame_id(const std::string& frame_name) const {
  for (size_t i = 0; i < frames.size(); ++i) {
    if (frames[i].name == frame_name) return static_cast<int>(i);
  }
  throw ModelError("robot '" + name + "' has no frame named '" + frame_name + "'");
}

VectorJ RobotModel::lower_limits() const {
  VectorJ v(dof());
  for (int i = 0; i < dof(); ++i) v[i] = joints[i].lower;
  return v;
}

VectorJ RobotModel::upper_limits() const {
  VectorJ v(dof());
  for (int i = 0; i < dof(); ++i) v[i] = joints[i].upper;
  return v;
}

VectorJ RobotModel::velocity_limits() const {
  VectorJ v(dof());
  for (int i = 0; i < dof(); ++i) v[i] = joints[i].velocity_limit;
  return v;
}

RobotData::RobotData(const RobotModel& model) {
  const int n = model.dof();
  for (auto& R : link_rotation) R.setIdentity();
  for (auto& p : link_position) p.setZero();
  for (auto& R : parent_rotation) R.setIdentity();
  for (auto* arr : {&omega, &omega_dot, &accel, &force, &moment}) {
    for (auto& v : *arr) v.setZero();
  }
  for (auto& v : joint_axis_world) v.setZero();
  for (auto& v : joint_origin_world) v.setZero();
  tau.setZero(n);
  mass.setZero(n, n);
  jacobian.setZero(6, n);
}

void check_joint_vector(const RobotModel& model, const ConstVectorRef& q, const char* what) {
  if (q.size() != model.dof()) {
    std::ostringstream s;
    s << what << ": expected " << model.dof() << " joint values, got " << q.size();
    throw ModelError(s.str());
  }
  for (int i = 0; i < q.size(); ++i) {
    if (!std::isfinite(q[i])) {
      std::ostringstream s;
      s << what << ": value " << i << " (" << model.joints[i].name << ") is not finite (" << q[i] << ")";
      throw ModelError(s.str());
    }
  }
}

namespace {

// The drive train: one list of dof numbers per parameter of (2.1)-(2.2), and the encoders' counts.
void read_drivetrain(const config::Document& file, RobotModel& model) {
  const config::Section root = file.root();
  const int n = model.dof();
  struct Entry {
    const char* key;
    VectorJ* out;
    bool strictly_positive;
  };
  DriveTrain& d = model.drive;
  const Entry entries[] = {
      {"gear_ratio", &d.gear_ratio, true},         {"motor_inertia", &d.motor_inertia, true},
      {"joint_stiffness", &d.joint_stiffness, true}, {"joint_damping", &d.joint_damping, false},
      {"link_viscous", &d.link_viscous, false},     {"link_coulomb", &d.link_coulomb, false},
      {"motor_viscous", &d.motor_viscous, false},   {"motor_coulomb", &d.motor_coulomb, false},
      {"motor_torque_limit", &d.motor_torque_limit, true},
  };
  for (const Entry& e : entries) {
    const std::vector<double> v = root.numbers(e.key, n);
    e.out->resize(n);
    for (int i = 0; i < n; ++i) {
      if (v[i] < 0.0 || (e.strictly_positive && v[i] == 0.0)) {
        std::ostringstream what;
        what << "entry " << i << " (" << model.joints[i].name << ") must be "
             << (e.strictly_positive ? "positive" : "non-negative") << ", got " << v[i];
        root.fail(e.key, what.str());
      }
      (*e.out)[i] = v[i];
    }
  }
  const std::vector<double> c = root.numbers("encoder_counts_per_rev", n);
  d.encoder_counts_per_rev.clear();
  for (int i = 0; i < n; ++i) {
    if (c[i] < 1.0 || c[i] != std::floor(c[i]) || c[i] > 2147483647.0) {
      root.fail("encoder_counts_per_rev", "entry " + std::to_string(i) + " (" + model.joints[i].name +
                                              ") must be a positive integer");
    }
    d.encoder_counts_per_rev.push_back(static_cast<int>(c[i]));
  }
  root.finish();
}

// The collision capsules, each on a URDF link, its ends in that link's frame.
void read_collision(const config::Document& file, const std::vector<UrdfLinkPlacement>& placements,
                    RobotModel& model) {
  const config::Section root = file.root();
  const std::vector<config::Section> list = root.sections("capsules");
  if (list.empty()) root.fail("capsules", "must be a non-empty list");
  model.collision.clear();
  for (const config::Section& c : list) {
    Capsule capsule;
    capsule.name = c.text("name");
    const std::string link_name = c.text("link");
    const UrdfLinkPlacement* placement = nullptr;
    for (const auto& p : placements) {
      if (p.link == link_name) placement = &p;
    }
    if (!placement) c.fail("link", "the URDF has no link '" + link_name + "'");
    const std::vector<double> a = c.numbers("a", 3);
    const std::vector<double> b = c.numbers("b", 3);
    capsule.radius = c.number("radius");
    if (capsule.radius <= 0.0) c.fail("radius", "must be positive");
    c.finish();
    capsule.link = placement->body;
    capsule.a = placement->placement * Eigen::Vector3d(a[0], a[1], a[2]);
    capsule.b = placement->placement * Eigen::Vector3d(b[0], b[1], b[2]);
    model.collision.push_back(capsule);
  }
  root.finish();
}

// The core's API throws ModelError; the reader's ConfigError carries the same file:line: field message.
template <typename F>
void as_model_error(F&& read) {
  try {
    read();
  } catch (const config::ConfigError& e) {
    throw ModelError(e.what());
  }
}

}  // namespace

RobotModel load_robot_model(const std::string& urdf_path, const std::string& drivetrain_yaml_path,
                            const std::string& collision_yaml_path, const std::string& tool_frame) {
  RobotModel model;
  std::vector<UrdfLinkPlacement> placements;
  read_urdf(urdf_path, model, placements);
  as_model_error([&] { read_drivetrain(config::Document(drivetrain_yaml_path), model); });
  as_model_error([&] { read_collision(config::Document(collision_yaml_path), placements, model); });
  try {
    model.tool_frame = model.frame_id(tool_frame);
  } catch (const ModelError&) {
    throw ModelError(urdf_path + ": the tool frame '" + tool_frame + "' is not a link of the URDF");
  }
  return model;
}

std::string default_model_dir() {
  const char* env = std::getenv("WORKCELL_MODEL_DIR");
  return (env && *env) ? std::string(env) : std::string(WORKCELL_DEFAULT_MODEL_DIR);
}

RobotModel load_default_robot_model() {
  const std::string dir = default_model_dir();
  return load_robot_model(dir + "/lrmate200id7l.urdf", dir + "/lrmate200id7l_drivetrain.yaml",
                          dir + "/lrmate200id7l_collision.yaml", "tcp");
}

}  // namespace workcell::core

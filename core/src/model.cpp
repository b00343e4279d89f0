// RobotModel / RobotData, and loading of the drive-train and collision YAML files.
#include "workcell/core/model.hpp"

#include <yaml-cpp/yaml.h>

#include <cmath>
#include <cstdlib>
#include <set>
#include <sstream>

#include "model_loading.hpp"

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

class YamlFile {
 public:
  explicit YamlFile(std::string path) : path_(std::move(path)) {
    try {
      root_ = YAML::LoadFile(path_);
    } catch (const YAML::BadFile&) {
      throw ModelError(path_ + ": cannot open the YAML file");
    } catch (const YAML::ParserException& e) {
      throw ModelError(path_ + ":" + std::to_string(e.mark.line + 1) + ": malformed YAML: " + e.msg);
    }
    if (!root_.IsMap()) throw ModelError(path_ + ": the top level must be a mapping of fields");
  }

  [[noreturn]] void fail(const YAML::Node& at, const std::string& what) const {
    std::ostringstream s;
    s << path_;
    if (at.IsDefined() && at.Mark().line >= 0) s << ":" << at.Mark().line + 1;
    s << ": " << what;
    throw ModelError(s.str());
  }

  const YAML::Node& root() const { return root_; }

  YAML::Node field(const YAML::Node& map, const std::string& key, const std::string& where) const {
    const YAML::Node v = map[key];
    if (!v.IsDefined() || v.IsNull()) fail(map, where + "missing field '" + key + "'");
    return v;
  }

  void only_fields(const YAML::Node& map, const std::set<std::string>& allowed, const std::string& where) const {
    for (const auto& kv : map) {
      const std::string key = kv.first.as<std::string>();
      if (!allowed.count(key)) fail(kv.first, where + "unknown field '" + key + "'");
    }
  }

  double number(const YAML::Node& n, const std::string& what) const {
    double v = 0.0;
    try {
      v = n.as<double>();
    } catch (const YAML::Exception&) {
      fail(n, "field '" + what + "' must be a number");
    }
    if (!std::isfinite(v)) fail(n, "field '" + what + "' must be finite");
    return v;
  }

  std::vector<double> numbers(const YAML::Node& n, const std::string& what, size_t count) const {
    if (!n.IsSequence() || n.size() != count) {
      fail(n, "field '" + what + "' must be a list of " + std::to_string(count) + " numbers, got " +
                  (n.IsSequence() ? std::to_string(n.size()) + " entries" : std::string("no list")));
    }
    std::vector<double> out;
    for (size_t i = 0; i < count; ++i) out.push_back(number(n[i], what + "[" + std::to_string(i) + "]"));
    return out;
  }

 private:
  std::string path_;
  YAML::Node root_;
};

void read_drivetrain(const std::string& path, RobotModel& model) {
  YamlFile file(path);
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
  std::set<std::string> allowed{"encoder_counts_per_rev"};
  for (const Entry& e : entries) {
    allowed.insert(e.key);
    const YAML::Node node = file.field(file.root(), e.key, "");
    const std::vector<double> v = file.numbers(node, e.key, n);
    e.out->resize(n);
    for (int i = 0; i < n; ++i) {
      if (v[i] < 0.0 || (e.strictly_positive && v[i] == 0.0)) {
        file.fail(node[i], std::string("field '") + e.key + "[" + std::to_string(i) + "]' must be " +
                               (e.strictly_positive ? "positive" : "non-negative"));
      }
      (*e.out)[i] = v[i];
    }
  }
  const YAML::Node counts = file.field(file.root(), "encoder_counts_per_rev", "");
  const std::vector<double> c = file.numbers(counts, "encoder_counts_per_rev", n);
  d.encoder_counts_per_rev.clear();
  for (int i = 0; i < n; ++i) {
    if (c[i] < 1.0 || c[i] != std::floor(c[i]) || c[i] > 2147483647.0) {
      file.fail(counts[i], "field 'encoder_counts_per_rev[" + std::to_string(i) + "]' must be a positive integer");
    }
    d.encoder_counts_per_rev.push_back(static_cast<int>(c[i]));
  }
  file.only_fields(file.root(), allowed, "");
}

void read_collision(const std::string& path, const std::vector<UrdfLinkPlacement>& placements,
                    RobotModel& model) {
  YamlFile file(path);
  file.only_fields(file.root(), {"capsules"}, "");
  const YAML::Node list = file.field(file.root(), "capsules", "");
  if (!list.IsSequence() || list.size() == 0) file.fail(list, "field 'capsules' must be a non-empty list");
  model.collision.clear();
  for (size_t i = 0; i < list.size(); ++i) {
    const YAML::Node c = list[i];
    const std::string where = "capsules[" + std::to_string(i) + "]: ";
    if (!c.IsMap()) file.fail(c, where + "must be a mapping with name, link, a, b, radius");
    file.only_fields(c, {"name", "link", "a", "b", "radius"}, where);
    Capsule capsule;
    capsule.name = file.field(c, "name", where).as<std::string>();
    const YAML::Node link = file.field(c, "link", where);
    const std::string link_name = link.as<std::string>();
    const UrdfLinkPlacement* placement = nullptr;
    for (const auto& p : placements) {
      if (p.link == link_name) placement = &p;
    }
    if (!placement) file.fail(link, where + "field 'link': the URDF has no link '" + link_name + "'");
    const std::vector<double> a = file.numbers(file.field(c, "a", where), "a", 3);
    const std::vector<double> b = file.numbers(file.field(c, "b", where), "b", 3);
    const YAML::Node radius = file.field(c, "radius", where);
    capsule.radius = file.number(radius, "radius");
    if (capsule.radius <= 0.0) file.fail(radius, where + "field 'radius' must be positive");
    capsule.link = placement->body;
    capsule.a = placement->placement * Eigen::Vector3d(a[0], a[1], a[2]);
    capsule.b = placement->placement * Eigen::Vector3d(b[0], b[1], b[2]);
    model.collision.push_back(capsule);
  }
}

}  // namespace

RobotModel load_robot_model(const std::string& urdf_path, const std::string& drivetrain_yaml_path,
                            const std::string& collision_yaml_path, const std::string& tool_frame) {
  RobotModel model;
  std::vector<UrdfLinkPlacement> placements;
  read_urdf(urdf_path, model, placements);
  read_drivetrain(drivetrain_yaml_path, model);
  read_collision(collision_yaml_path, placements, model);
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

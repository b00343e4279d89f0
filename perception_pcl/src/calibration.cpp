// Camera calibration files (strict: unknown, repeated-orientation and non-finite fields are errors)
// and the scene-file convenience through sim_bridge's scene loader, so the pose is the one the
// emulator renders from.
#include "calibration.hpp"

#include <yaml-cpp/yaml.h>

#include <cctype>
#include <cmath>
#include <set>

#include "scene.hpp"

namespace workcell::perception {

namespace {

const std::set<std::string> kFields = {"camera", "frame", "position", "quaternion", "rpy", "rpy_deg", "look_at", "up"};

[[noreturn]] void fail(const std::string& path, const YAML::Node& node, const std::string& field, const std::string& what) {
  std::string where = path;
  if (node.IsDefined() && node.Mark().line >= 0) where += ":" + std::to_string(node.Mark().line + 1);
  throw CalibrationError(where + ": " + (field.empty() ? "" : "field '" + field + "': ") + what);
}

Eigen::Vector3d vector_of(const std::string& path, const YAML::Node& node, const std::string& field, int size,
                          Eigen::Vector4d* four = nullptr) {
  if (!node.IsSequence() || static_cast<int>(node.size()) != size) fail(path, node, field, "must be a list of " + std::to_string(size) + " numbers");
  Eigen::Vector4d v = Eigen::Vector4d::Zero();
  for (int i = 0; i < size; ++i) {
    try {
      v[i] = node[i].as<double>();
    } catch (const YAML::Exception&) {
      fail(path, node, field, "must be a list of " + std::to_string(size) + " numbers");
    }
    if (!std::isfinite(v[i])) fail(path, node, field, "must be finite");
  }
  if (four) *four = v;
  return v.head<3>();
}

Eigen::Matrix3d look_at(const std::string& path, const YAML::Node& node, const Eigen::Vector3d& eye,
                        const Eigen::Vector3d& target, const Eigen::Vector3d& up) {
  const Eigen::Vector3d forward = target - eye;
  if (forward.norm() < 1e-9) fail(path, node, "look_at", "must differ from the position");
  const Eigen::Vector3d z = forward.normalized();
  const Eigen::Vector3d right = z.cross(up);
  if (right.norm() < 1e-6 * std::max(1.0, up.norm())) fail(path, node, "look_at", "the view direction is parallel to the up vector");
  const Eigen::Vector3d x = right.normalized();
  Eigen::Matrix3d r;
  r.col(0) = x;
  r.col(1) = z.cross(x);
  r.col(2) = z;
  return r;
}

Eigen::Matrix3d rpy(const Eigen::Vector3d& a) {
  return (Eigen::AngleAxisd(a.z(), Eigen::Vector3d::UnitZ()) * Eigen::AngleAxisd(a.y(), Eigen::Vector3d::UnitY()) *
          Eigen::AngleAxisd(a.x(), Eigen::Vector3d::UnitX()))
      .toRotationMatrix();
}

}  // namespace

CameraCalibration load_calibration(const std::string& path) {
  YAML::Node root;
  try {
    root = YAML::LoadFile(path);
  } catch (const YAML::BadFile&) {
    throw CalibrationError(path + ": cannot open the calibration file");
  } catch (const YAML::ParserException& e) {
    throw CalibrationError(path + ":" + std::to_string(e.mark.line + 1) + ": malformed YAML: " + e.msg);
  }
  if (!root.IsMap()) fail(path, root, "", "must be a mapping with position and an orientation");
  for (const auto& entry : root) {
    const std::string key = entry.first.as<std::string>();
    if (!kFields.count(key)) fail(path, entry.first, key, "unknown field (known: camera, frame, position, quaternion, rpy, rpy_deg, look_at, up)");
  }
  CameraCalibration out;
  if (root["camera"]) out.camera = root["camera"].as<std::string>();
  if (root["frame"] && root["frame"].as<std::string>() != "base_link") fail(path, root["frame"], "frame", "must be base_link");
  if (!root["position"]) fail(path, root, "position", "is missing");
  const Eigen::Vector3d position = vector_of(path, root["position"], "position", 3);

  int orientations = 0;
  for (const char* k : {"quaternion", "rpy", "rpy_deg", "look_at"}) orientations += root[k] ? 1 : 0;
  if (orientations == 0) fail(path, root, "", "gives no orientation (quaternion, rpy, rpy_deg or look_at)");
  if (orientations > 1) fail(path, root, "", "give one orientation: quaternion, rpy, rpy_deg or look_at");
  if (root["up"] && !root["look_at"]) fail(path, root["up"], "up", "is only meaningful with look_at");

  Eigen::Matrix3d rotation;
  if (root["quaternion"]) {
    Eigen::Vector4d q;
    vector_of(path, root["quaternion"], "quaternion", 4, &q);
    if (q.norm() < 1e-9) fail(path, root["quaternion"], "quaternion", "is zero");
    rotation = Eigen::Quaterniond(q[0], q[1], q[2], q[3]).normalized().toRotationMatrix();  // w x y z
  } else if (root["rpy"]) {
    rotation = rpy(vector_of(path, root["rpy"], "rpy", 3));
  } else if (root["rpy_deg"]) {
    rotation = rpy(vector_of(path, root["rpy_deg"], "rpy_deg", 3) * (M_PI / 180.0));
  } else {
    const Eigen::Vector3d up = root["up"] ? vector_of(path, root["up"], "up", 3) : Eigen::Vector3d::UnitZ();
    rotation = look_at(path, root["look_at"], position, vector_of(path, root["look_at"], "look_at", 3), up);
  }
  out.optical_in_base.linear() = rotation;
  out.optical_in_base.translation() = position;
  return out;
}

CameraCalibration calibration_from_scene(const std::string& path, const std::string& camera) {
  sim::Scene scene;
  try {
    scene = sim::load_scene(path);
  } catch (const std::exception& e) {
    throw CalibrationError(e.what());
  }
  std::string names;
  for (const auto& spec : scene.cameras) {
    if (spec.name == camera) {
      CameraCalibration out;
      out.camera = camera;
      out.optical_in_base = scene.robot.base_pose.inverse() * spec.pose;
      return out;
    }
    names += (names.empty() ? "" : ", ") + spec.name;
  }
  throw CalibrationError(path + ": no camera named '" + camera + "' (the scene has " + (names.empty() ? "none" : names) + ")");
}

std::string depth_optical_frame(const std::string& camera) {
  std::string frame = camera;
  for (char& c : frame) c = static_cast<char>(std::tolower(static_cast<unsigned char>(c)));
  return frame + "_depth_optical";
}

}  // namespace workcell::perception

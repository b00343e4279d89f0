// Scene files: YAML -> Scene, every field checked (the format is docs/scenes.md).
//
// Errors read "file:line: field 'a.b[2].c': what is wrong". Fields are looked up through Fields,
// which rejects unknown and repeated keys up front, so a typo can never fall back to a default.
#include "scene.hpp"

#include <yaml-cpp/yaml.h>

#include <Eigen/Eigenvalues>

#include <algorithm>
#include <cctype>
#include <cerrno>
#include <cmath>
#include <cstdlib>
#include <filesystem>
#include <fstream>
#include <initializer_list>
#include <map>
#include <set>
#include <sstream>
#include <utility>

#ifndef WORKCELL_DEFAULT_MODEL_DIR
#define WORKCELL_DEFAULT_MODEL_DIR "model"
#endif

namespace workcell::sim {
namespace {

namespace fs = std::filesystem;
constexpr double kPi = 3.14159265358979323846;

// The robot's files in the model folder, used when a scene leaves them out.
constexpr const char* kDefaultUrdf = "lrmate200id7l.urdf";
constexpr const char* kDefaultDrivetrain = "lrmate200id7l_drivetrain.yaml";
constexpr const char* kDefaultCollision = "lrmate200id7l_collision.yaml";
constexpr size_t kRobotJoints = 6;

std::string join(const std::string& path, const std::string& key) { return path.empty() ? key : path + "." + key; }
std::string at_index(const std::string& path, size_t i) { return path + "[" + std::to_string(i) + "]"; }

std::string fmt(double v) {
  std::ostringstream s;
  s << v;
  return s.str();
}

std::string describe(const YAML::Node& n) {
  if (!n.IsDefined() || n.IsNull()) return "nothing";
  if (n.IsSequence()) return "a list";
  if (n.IsMap()) return "a mapping";
  return "'" + n.Scalar() + "'";
}

Eigen::Matrix3d rpy_matrix(double r, double p, double y) {
  // URDF convention: fixed axes x, y, z, i.e. R = Rz(y) Ry(p) Rx(r).
  return (Eigen::AngleAxisd(y, Eigen::Vector3d::UnitZ()) * Eigen::AngleAxisd(p, Eigen::Vector3d::UnitY()) *
          Eigen::AngleAxisd(r, Eigen::Vector3d::UnitX()))
      .toRotationMatrix();
}

struct ObjError {
  std::string message;  // "file.obj:line: what"
};

// Wavefront OBJ, the subset a collision mesh needs: v and f (polygons fan-triangulated,
// indices i, i/t, i/t/n, i//n, negative = relative to the last vertex) and o (a new convex part
// starts). Texture, normal, group and material statements are skipped; anything else is refused.
TriangleMesh read_obj(const std::string& path, double scale) {
  std::ifstream in(path);
  if (!in) throw ObjError{path + ": cannot open the mesh file"};
  static const std::set<std::string> kSkipped = {"vt", "vn", "vp", "g", "s", "mtllib", "usemtl"};
  TriangleMesh mesh;
  struct Face {
    int line;
    std::vector<long> indices;  // 0-based, not yet range-checked
  };
  std::vector<Face> faces;
  std::string text;
  int line = 0;
  auto bad = [&](const std::string& what) { return ObjError{path + ":" + std::to_string(line) + ": " + what}; };
  while (std::getline(in, text)) {
    ++line;
    const size_t hash = text.find('#');
    if (hash != std::string::npos) text.erase(hash);
    std::istringstream words(text);
    std::string keyword;
    if (!(words >> keyword)) continue;
    if (keyword == "v") {
      std::vector<double> xyz;
      std::string word;
      while (words >> word) {
        char* end = nullptr;
        errno = 0;
        const double v = std::strtod(word.c_str(), &end);
        if (end == word.c_str() || *end != '\0' || errno == ERANGE || !std::isfinite(v)) {
          throw bad("vertex coordinate '" + word + "' is not a finite number");
        }
        xyz.push_back(v);
      }
      // An optional fourth value is the rational weight, meaningless for a polygon mesh.
      if (xyz.size() != 3 && xyz.size() != 4) {
        throw bad("a vertex needs 3 coordinates, got " + std::to_string(xyz.size()));
      }
      mesh.vertices.emplace_back(static_cast<float>(xyz[0] * scale), static_cast<float>(xyz[1] * scale),
                                 static_cast<float>(xyz[2] * scale));
    } else if (keyword == "f") {
      Face face{line, {}};
      std::string word;
      while (words >> word) {
        const std::string first = word.substr(0, word.find('/'));
        char* end = nullptr;
        errno = 0;
        const long i = std::strtol(first.c_str(), &end, 10);
        if (first.empty() || *end != '\0' || errno == ERANGE) throw bad("face index '" + word + "' is not an integer");
        if (i == 0) throw bad("face index 0 (OBJ indices start at 1)");
        const long count = static_cast<long>(mesh.vertices.size());
        if (i < 0 && count + i < 0) {
          throw bad("face index " + std::to_string(i) + " reaches before the first vertex (" + std::to_string(count) +
                    " so far)");
        }
        face.indices.push_back(i > 0 ? i - 1 : count + i);
      }
      if (face.indices.size() < 3) throw bad("a face needs at least 3 vertices, got " + std::to_string(face.indices.size()));
      std::set<long> distinct(face.indices.begin(), face.indices.end());
      if (distinct.size() != face.indices.size()) throw bad("a face uses the same vertex twice");
      faces.push_back(std::move(face));
    } else if (keyword == "o") {
      // A new convex part starts with the next vertex (an 'o' before any vertex, or two in a row, add none).
      const int next = static_cast<int>(mesh.vertices.size());
      if (next > 0 && (mesh.part_first_vertex.empty() || mesh.part_first_vertex.back() < next)) {
        if (mesh.part_first_vertex.empty()) mesh.part_first_vertex.push_back(0);
        mesh.part_first_vertex.push_back(next);
      }
    } else if (!kSkipped.count(keyword)) {
      throw bad("unsupported statement '" + keyword + "' (a collision mesh has only v and f)");
    }
  }
  for (const Face& face : faces) {
    for (long i : face.indices) {
      if (i >= static_cast<long>(mesh.vertices.size())) {
        line = face.line;
        throw bad("face index " + std::to_string(i + 1) + " beyond the " + std::to_string(mesh.vertices.size()) +
                  " vertices of the file");
      }
    }
    for (size_t k = 1; k + 1 < face.indices.size(); ++k) {
      mesh.triangles.push_back({static_cast<int>(face.indices[0]), static_cast<int>(face.indices[k]),
                                static_cast<int>(face.indices[k + 1])});
    }
  }
  if (mesh.triangles.empty()) throw ObjError{path + ": the mesh has no faces"};
  return mesh;
}

// Inertia of a uniform solid of the shape about its own centre, in its own frame.
Eigen::Matrix3d solid_inertia(const Shape& s, double m) {
  Eigen::Vector3d d = Eigen::Vector3d::Zero();
  const double r = s.radius, h = s.half_length, r2 = r * r;
  switch (s.kind) {
    case ShapeKind::kBox: {
      const Eigen::Vector3d e = s.half_extents.cwiseProduct(s.half_extents);
      d = m / 3.0 * Eigen::Vector3d(e.y() + e.z(), e.x() + e.z(), e.x() + e.y());
      break;
    }
    case ShapeKind::kSphere:
      d.setConstant(0.4 * m * r2);
      break;
    case ShapeKind::kCylinder: {
      const double t = m * (3.0 * r2 + 4.0 * h * h) / 12.0;
      d = Eigen::Vector3d(t, t, 0.5 * m * r2);
      break;
    }
    case ShapeKind::kCapsule: {
      // Cylinder plus two hemispheres, the mass split by volume.
      const double vc = kPi * r2 * 2.0 * h, vs = 4.0 / 3.0 * kPi * r2 * r;
      const double mc = m * vc / (vc + vs), ms = m - mc;
      const double t = mc * (3.0 * r2 + 4.0 * h * h) / 12.0 + ms * (0.4 * r2 + h * h + 0.75 * h * r);
      d = Eigen::Vector3d(t, t, 0.5 * mc * r2 + 0.4 * ms * r2);
      break;
    }
    case ShapeKind::kMesh: {
      // The bounding box: close enough for a carried part, and defined for open meshes too.
      Eigen::Vector3f lo = s.mesh.vertices.front(), hi = lo;
      for (const auto& v : s.mesh.vertices) {
        lo = lo.cwiseMin(v);
        hi = hi.cwiseMax(v);
      }
      Shape box;
      box.half_extents = (0.5 * (hi - lo)).cast<double>();
      return solid_inertia(box, m);
    }
    case ShapeKind::kPlane:
      break;
  }
  return d.asDiagonal();
}

// Where solid_inertia's "centre" is, in the shape frame.
Eigen::Vector3d shape_centre(const Shape& s) {
  if (s.kind != ShapeKind::kMesh) return Eigen::Vector3d::Zero();
  Eigen::Vector3f lo = s.mesh.vertices.front(), hi = lo;
  for (const auto& v : s.mesh.vertices) {
    lo = lo.cwiseMin(v);
    hi = hi.cwiseMax(v);
  }
  return (0.5 * (lo + hi)).cast<double>();
}

class Reader;

// The fields of one YAML mapping. Unknown and repeated keys are refused when it is built.
class Fields {
 public:
  Fields(const Reader& reader, const YAML::Node& map, std::string path, std::initializer_list<const char*> allowed);

  bool has(const std::string& key) const { return entries_.count(key) > 0; }
  // The value; the caller must have checked has().
  const YAML::Node& operator[](const std::string& key) const { return entries_.at(key); }
  // The value of a required field.
  const YAML::Node& need(const std::string& key) const;
  std::string field(const std::string& key) const { return join(path_, key); }
  const YAML::Node& node() const { return map_; }
  const std::string& path() const { return path_; }

 private:
  const Reader& reader_;
  YAML::Node map_;
  std::string path_;
  std::map<std::string, YAML::Node> entries_;
};

class Reader {
 public:
  explicit Reader(std::string file) : file_(std::move(file)), dir_(fs::path(file_).parent_path()) {}

  [[noreturn]] void fail(const YAML::Node& at, const std::string& field, const std::string& what) const {
    std::ostringstream s;
    s << file_;
    if (at.IsDefined() && at.Mark().line >= 0) s << ":" << at.Mark().line + 1;  // yaml-cpp counts from 0
    if (!field.empty()) s << ": field '" << field << "'";
    s << ": " << what;
    throw SceneError(s.str());
  }

  // A path from the scene file, relative to the scene file's folder.
  std::string resolve(const std::string& p) const { return (dir_ / fs::path(p)).lexically_normal().string(); }

  double number(const YAML::Node& n, const std::string& field) const {
    if (!n.IsScalar()) fail(n, field, "must be a number, got " + describe(n));
    double v = 0.0;
    try {
      v = n.as<double>();
    } catch (const YAML::Exception&) {
      fail(n, field, "must be a number, got " + describe(n));
    }
    if (!std::isfinite(v)) fail(n, field, "must be finite, got " + n.Scalar());
    return v;
  }
  double positive(const YAML::Node& n, const std::string& field) const {
    const double v = number(n, field);
    if (!(v > 0.0)) fail(n, field, "must be positive, got " + fmt(v));
    return v;
  }
  double nonnegative(const YAML::Node& n, const std::string& field) const {
    const double v = number(n, field);
    if (v < 0.0) fail(n, field, "must not be negative, got " + fmt(v));
    return v;
  }
  double in_range(const YAML::Node& n, const std::string& field, double lo, double hi) const {
    const double v = number(n, field);
    if (v < lo || v > hi) fail(n, field, "must be in [" + fmt(lo) + ", " + fmt(hi) + "], got " + fmt(v));
    return v;
  }
  int integer(const YAML::Node& n, const std::string& field, int lo, int hi) const {
    if (!n.IsScalar()) fail(n, field, "must be an integer, got " + describe(n));
    long long v = 0;
    try {
      v = n.as<long long>();
    } catch (const YAML::Exception&) {
      fail(n, field, "must be an integer, got " + describe(n));
    }
    if (v < lo || v > hi) {
      fail(n, field, "must be an integer in [" + std::to_string(lo) + ", " + std::to_string(hi) + "], got " +
                         std::to_string(v));
    }
    return static_cast<int>(v);
  }
  bool boolean(const YAML::Node& n, const std::string& field) const {
    if (!n.IsScalar()) fail(n, field, "must be true or false, got " + describe(n));
    try {
      return n.as<bool>();
    } catch (const YAML::Exception&) {
      fail(n, field, "must be true or false, got " + describe(n));
    }
  }
  std::string text(const YAML::Node& n, const std::string& field) const {
    if (!n.IsScalar()) fail(n, field, "must be a string, got " + describe(n));
    return n.Scalar();
  }
  bool is_none(const YAML::Node& n) const { return n.IsScalar() && n.Scalar() == "none"; }

  std::vector<double> numbers(const YAML::Node& n, const std::string& field, size_t count) const {
    if (!n.IsSequence() || n.size() != count) {
      fail(n, field, "must be a list of " + std::to_string(count) + " numbers, got " +
                         (n.IsSequence() ? std::to_string(n.size()) + " entries" : describe(n)));
    }
    std::vector<double> out;
    for (size_t i = 0; i < count; ++i) out.push_back(number(n[i], at_index(field, i)));
    return out;
  }
  Eigen::Vector3d vec3(const YAML::Node& n, const std::string& field) const {
    const auto v = numbers(n, field, 3);
    return {v[0], v[1], v[2]};
  }
  Eigen::Vector3d positive3(const YAML::Node& n, const std::string& field) const {
    const Eigen::Vector3d v = vec3(n, field);
    for (int i = 0; i < 3; ++i) positive(n[i], at_index(field, i));
    return v;
  }

  // {position: [x, y, z], rpy: [r, p, y]} (or rpy_deg). Cameras may instead aim the optical axis:
  // {position: eye, look_at: target, up: [0, 0, 1]}.
  Eigen::Isometry3d pose(const YAML::Node& n, const std::string& field, bool camera = false) const {
    const Fields f = camera ? Fields(*this, n, field, {"position", "rpy", "rpy_deg", "look_at", "up"})
                            : Fields(*this, n, field, {"position", "rpy", "rpy_deg"});
    Eigen::Isometry3d T = Eigen::Isometry3d::Identity();
    if (f.has("position")) T.translation() = vec3(f["position"], f.field("position"));
    const int orientations = int(f.has("rpy")) + int(f.has("rpy_deg")) + int(f.has("look_at"));
    if (orientations > 1) fail(n, field, "give one of rpy, rpy_deg" + std::string(camera ? " and look_at" : ""));
    if (f.has("rpy") || f.has("rpy_deg")) {
      const std::string key = f.has("rpy") ? "rpy" : "rpy_deg";
      Eigen::Vector3d a = vec3(f[key], f.field(key));
      if (key == "rpy_deg") a *= kPi / 180.0;
      T.linear() = rpy_matrix(a.x(), a.y(), a.z());
    }
    if (f.has("up") && !f.has("look_at")) fail(f["up"], f.field("up"), "is only meaningful with look_at");
    if (f.has("look_at")) {
      const Eigen::Vector3d target = vec3(f["look_at"], f.field("look_at"));
      const Eigen::Vector3d up = f.has("up") ? vec3(f["up"], f.field("up")) : Eigen::Vector3d::UnitZ();
      const Eigen::Vector3d forward = target - T.translation();
      if (forward.norm() < 1e-9) fail(f["look_at"], f.field("look_at"), "must differ from the position");
      // Optical frame: z forward, x right, y down.
      const Eigen::Vector3d z = forward.normalized();
      const Eigen::Vector3d right = z.cross(up);
      if (right.norm() < 1e-6 * std::max(1.0, up.norm())) {
        fail(f.has("up") ? f["up"] : f["look_at"], f.has("up") ? f.field("up") : f.field("look_at"),
             "the view direction is parallel to the up vector");
      }
      const Eigen::Vector3d x = right.normalized();
      T.linear().col(0) = x;
      T.linear().col(1) = z.cross(x);
      T.linear().col(2) = z;
    }
    return T;
  }

  Shape shape(const YAML::Node& n, const std::string& field, const char* no_plane_reason = nullptr) const {
    static const std::set<std::string> kKinds = {"box", "sphere", "cylinder", "capsule", "plane", "mesh"};
    if (!n.IsMap()) fail(n, field, "must be a mapping with one of box, sphere, cylinder, capsule, plane, mesh");
    if (n.size() != 1) {
      fail(n, field, "must name exactly one kind (box, sphere, cylinder, capsule, plane or mesh), got " +
                         std::to_string(n.size()));
    }
    const auto kv = *n.begin();
    const std::string kind = text(kv.first, field);
    const YAML::Node& v = kv.second;
    const std::string sub = join(field, kind);
    if (!kKinds.count(kind)) {
      fail(kv.first, field, "unknown shape '" + kind + "' (expected box, sphere, cylinder, capsule, plane or mesh)");
    }
    Shape s;
    if (kind == "box") {
      s.kind = ShapeKind::kBox;
      const Fields f(*this, v, sub, {"half_extents", "size"});
      if (f.has("half_extents") == f.has("size")) fail(v, sub, "give exactly one of half_extents and size");
      if (f.has("half_extents")) {
        s.half_extents = positive3(f["half_extents"], f.field("half_extents"));
      } else {
        s.half_extents = 0.5 * positive3(f["size"], f.field("size"));
      }
    } else if (kind == "sphere") {
      s.kind = ShapeKind::kSphere;
      const Fields f(*this, v, sub, {"radius"});
      s.radius = positive(f.need("radius"), f.field("radius"));
    } else if (kind == "cylinder" || kind == "capsule") {
      s.kind = kind == "cylinder" ? ShapeKind::kCylinder : ShapeKind::kCapsule;
      const Fields f(*this, v, sub, {"radius", "half_length", "length"});
      s.radius = positive(f.need("radius"), f.field("radius"));
      if (f.has("half_length") == f.has("length")) fail(v, sub, "give exactly one of half_length and length");
      s.half_length = f.has("half_length") ? positive(f["half_length"], f.field("half_length"))
                                           : 0.5 * positive(f["length"], f.field("length"));
    } else if (kind == "plane") {
      if (no_plane_reason) fail(kv.first, field, std::string("cannot be a plane: ") + no_plane_reason);
      s.kind = ShapeKind::kPlane;
      if (!v.IsNull()) Fields(*this, v, sub, {});  // a plane has no parameters
    } else {
      s.kind = ShapeKind::kMesh;
      std::string file;
      double scale = 1.0;
      if (v.IsScalar()) {
        file = text(v, sub);
      } else {
        const Fields f(*this, v, sub, {"file", "scale"});
        file = text(f.need("file"), f.field("file"));
        if (f.has("scale")) scale = positive(f["scale"], f.field("scale"));
      }
      if (file.empty()) fail(v, sub, "names no file");
      s.mesh_file = resolve(file);
      try {
        s.mesh = read_obj(s.mesh_file, scale);
      } catch (const ObjError& e) {
        fail(v, sub, e.message);
      }
    }
    return s;
  }

 private:
  std::string file_;
  fs::path dir_;
};

Fields::Fields(const Reader& reader, const YAML::Node& map, std::string path, std::initializer_list<const char*> allowed)
    : reader_(reader), map_(map), path_(std::move(path)) {
  if (!map.IsMap()) reader_.fail(map, path_, "must be a mapping of fields, got " + describe(map));
  const std::set<std::string> ok(allowed.begin(), allowed.end());
  for (const auto& kv : map) {
    const std::string key = reader_.text(kv.first, path_);
    if (!ok.count(key)) {
      std::string names;
      for (const char* a : allowed) names += std::string(names.empty() ? "" : ", ") + a;
      reader_.fail(kv.first, join(path_, key),
                   "unknown field" + (names.empty() ? std::string() : " (expected one of: " + names + ")"));
    }
    if (entries_.count(key)) reader_.fail(kv.first, join(path_, key), "appears twice");
    entries_.emplace(key, kv.second);
  }
}

const YAML::Node& Fields::need(const std::string& key) const {
  const auto it = entries_.find(key);
  if (it == entries_.end()) reader_.fail(map_, join(path_, key), "missing");
  if (it->second.IsNull()) reader_.fail(it->second, join(path_, key), "has no value");
  return it->second;
}

std::string model_file(const Reader& r, const Fields& f, const std::string& key, const char* default_name) {
  std::string path;
  const YAML::Node& at = f.has(key) ? f[key] : f.node();
  if (f.has(key)) {
    const std::string given = r.text(f[key], f.field(key));
    if (given.empty()) r.fail(at, f.field(key), "names no file");
    path = r.resolve(given);
  } else {
    const char* env = std::getenv("WORKCELL_MODEL_DIR");
    const fs::path dir = (env && *env) ? fs::path(env) : fs::path(WORKCELL_DEFAULT_MODEL_DIR);
    path = (dir / default_name).lexically_normal().string();
  }
  if (!std::ifstream(path)) {
    r.fail(at, f.field(key),
           "cannot open " + path + (f.has(key) ? "" : " (the default model file; WORKCELL_MODEL_DIR overrides)"));
  }
  return path;
}

void read_robot(const Reader& r, const YAML::Node& n, Scene& scene) {
  if (r.is_none(n)) {
    scene.has_robot = false;
    return;
  }
  if (!n.IsMap()) r.fail(n, "robot", "must be a mapping or 'none', got " + describe(n));
  const Fields f(r, n, "robot",
                 {"urdf", "drivetrain", "collision", "tool_frame", "base_pose", "initial_joints", "brakes_engaged_at_start"});
  RobotSpec& robot = scene.robot;
  robot.urdf = model_file(r, f, "urdf", kDefaultUrdf);
  robot.drivetrain = model_file(r, f, "drivetrain", kDefaultDrivetrain);
  robot.collision = model_file(r, f, "collision", kDefaultCollision);
  if (f.has("tool_frame")) {
    robot.tool_frame = r.text(f["tool_frame"], f.field("tool_frame"));
    if (robot.tool_frame.empty()) r.fail(f["tool_frame"], f.field("tool_frame"), "must not be empty");
  }
  if (f.has("base_pose")) robot.base_pose = r.pose(f["base_pose"], f.field("base_pose"));
  // The arm is a six-axis LR Mate; the URDF's own loader checks the joint limits.
  robot.initial_joints = r.numbers(f.need("initial_joints"), f.field("initial_joints"), kRobotJoints);
  if (f.has("brakes_engaged_at_start")) {
    robot.brakes_engaged_at_start = r.boolean(f["brakes_engaged_at_start"], f.field("brakes_engaged_at_start"));
  }
}

void read_ft_sensor(const Reader& r, const YAML::Node& n, ForceSensorSpec& s) {
  const Fields f(r, n, "ft_sensor",
                 {"frame", "force_range", "torque_range", "bias_force", "bias_torque", "noise_force", "noise_torque"});
  if (f.has("frame")) {
    s.frame = r.text(f["frame"], f.field("frame"));
    if (s.frame.empty()) r.fail(f["frame"], f.field("frame"), "must not be empty");
  }
  if (f.has("force_range")) s.force_range = r.positive3(f["force_range"], f.field("force_range"));
  if (f.has("torque_range")) s.torque_range = r.positive3(f["torque_range"], f.field("torque_range"));
  if (f.has("bias_force")) s.bias_force = r.vec3(f["bias_force"], f.field("bias_force"));
  if (f.has("bias_torque")) s.bias_torque = r.vec3(f["bias_torque"], f.field("bias_torque"));
  if (f.has("noise_force")) s.noise_force = r.nonnegative(f["noise_force"], f.field("noise_force"));
  if (f.has("noise_torque")) s.noise_torque = r.nonnegative(f["noise_torque"], f.field("noise_torque"));
}

void read_gripper(const Reader& r, const YAML::Node& n, GripperSpec& g) {
  if (r.is_none(n)) {
    g.present = false;
    return;
  }
  const Fields f(r, n, "gripper", {"max_width", "max_speed", "min_force", "max_force", "finger_friction",
                                 "pad_spinning_friction", "pad_rolling_friction"});
  g.present = true;
  if (f.has("max_width")) g.max_width = r.positive(f["max_width"], f.field("max_width"));
  if (f.has("max_speed")) g.max_speed = r.positive(f["max_speed"], f.field("max_speed"));
  if (f.has("min_force")) g.min_force = r.positive(f["min_force"], f.field("min_force"));
  if (f.has("max_force")) g.max_force = r.positive(f["max_force"], f.field("max_force"));
  if (g.max_force < g.min_force) {
    r.fail(f.has("max_force") ? f["max_force"] : n, f.field("max_force"),
           "must not be below min_force (" + fmt(g.min_force) + " N), got " + fmt(g.max_force));
  }
  if (f.has("finger_friction")) g.finger_friction = r.nonnegative(f["finger_friction"], f.field("finger_friction"));
  for (auto [key, value] : {std::pair{"pad_spinning_friction", &g.pad_spinning_friction}, {"pad_rolling_friction", &g.pad_rolling_friction}}) {
    if (f.has(key)) *value = r.nonnegative(f[key], f.field(key));
  }
}

Eigen::Matrix3d read_inertia(const Reader& r, const YAML::Node& n, const std::string& field) {
  if (!n.IsSequence() || (n.size() != 3 && n.size() != 6)) {
    r.fail(n, field, "must be [ixx, iyy, izz] or [ixx, iyy, izz, ixy, ixz, iyz] (kg m^2), got " +
                         (n.IsSequence() ? std::to_string(n.size()) + " entries" : describe(n)));
  }
  const auto v = r.numbers(n, field, n.size());
  Eigen::Matrix3d I = Eigen::Vector3d(v[0], v[1], v[2]).asDiagonal();
  if (v.size() == 6) {
    I(0, 1) = I(1, 0) = v[3];
    I(0, 2) = I(2, 0) = v[4];
    I(1, 2) = I(2, 1) = v[5];
  }
  // A rigid body's principal moments are non-negative and obey the triangle inequality.
  const Eigen::Vector3d p = Eigen::SelfAdjointEigenSolver<Eigen::Matrix3d>(I).eigenvalues();
  const double tol = 1e-9 * std::max(1e-12, p.cwiseAbs().maxCoeff());
  if (p.minCoeff() < -tol || p[0] + p[1] < p[2] - tol) {
    r.fail(n, field, "is not the inertia of a rigid body (principal moments " + fmt(p[0]) + ", " + fmt(p[1]) + ", " +
                         fmt(p[2]) + ")");
  }
  return I;
}

void read_payload(const Reader& r, const YAML::Node& n, PayloadSpec& p) {
  const Fields f(r, n, "payload", {"mass", "com", "inertia", "shape", "shape_pose"});
  p.mass = r.nonnegative(f.need("mass"), f.field("mass"));
  if (f.has("shape")) p.shape = r.shape(f["shape"], f.field("shape"), "a carried part must be finite");
  if (f.has("shape_pose")) p.shape_pose = r.pose(f["shape_pose"], f.field("shape_pose"));
  const Eigen::Vector3d centre = p.shape ? Eigen::Vector3d(p.shape_pose * shape_centre(*p.shape)) : Eigen::Vector3d::Zero();
  p.com = f.has("com") ? r.vec3(f["com"], f.field("com")) : centre;
  if (f.has("inertia")) {
    p.inertia = read_inertia(r, f["inertia"], f.field("inertia"));
  } else if (p.shape) {
    // A uniform solid of the shape, turned into the tcp frame.
    const Eigen::Matrix3d R = p.shape_pose.linear();
    p.inertia = R * solid_inertia(*p.shape, p.mass) * R.transpose();
  } else {
    p.inertia.setZero();  // a point mass at com
  }
}

void read_physics(const Reader& r, const YAML::Node& n, PhysicsSpec& p) {
  const Fields f(r, n, "physics",
                 {"time_step", "substeps", "collision_margin", "contact_erp", "contact_cfm", "solver_iterations", "gravity"});
  if (f.has("time_step")) {
    p.time_step = r.positive(f["time_step"], f.field("time_step"));
    if (p.time_step > 0.01) r.fail(f["time_step"], f.field("time_step"), "must not exceed 0.01 s, got " + fmt(p.time_step));
  }
  if (f.has("substeps")) p.substeps = r.integer(f["substeps"], f.field("substeps"), 1, 100);
  if (f.has("collision_margin")) p.collision_margin = r.nonnegative(f["collision_margin"], f.field("collision_margin"));
  if (f.has("contact_erp")) p.contact_erp = r.in_range(f["contact_erp"], f.field("contact_erp"), 0.0, 1.0);
  if (f.has("contact_cfm")) p.contact_cfm = r.nonnegative(f["contact_cfm"], f.field("contact_cfm"));
  if (f.has("solver_iterations")) {
    p.solver_iterations = r.integer(f["solver_iterations"], f.field("solver_iterations"), 1, 10000);
  }
  if (f.has("gravity")) p.gravity = r.vec3(f["gravity"], f.field("gravity"));
}

Eigen::Vector3f read_color(const Reader& r, const YAML::Node& n, const std::string& field) {
  const Eigen::Vector3d c = r.vec3(n, field);
  for (int i = 0; i < 3; ++i) r.in_range(n[i], at_index(field, i), 0.0, 1.0);
  return c.cast<float>();
}

SceneObject read_object(const Reader& r, const YAML::Node& n, const std::string& field) {
  const Fields f(r, n, field, {"name", "shape", "pose", "movable", "mass", "friction", "restitution", "color", "obstacle"});
  SceneObject o;
  o.name = r.text(f.need("name"), f.field("name"));
  if (o.name.empty()) r.fail(f["name"], f.field("name"), "must not be empty");
  o.shape = r.shape(f.need("shape"), f.field("shape"));
  if (f.has("pose")) o.pose = r.pose(f["pose"], f.field("pose"));
  if (f.has("movable")) o.movable = r.boolean(f["movable"], f.field("movable"));
  if (o.movable && o.shape.kind == ShapeKind::kPlane) {
    r.fail(f["movable"], f.field("movable"), "a plane is infinite and cannot be movable");
  }
  if (o.movable) {
    o.mass = r.positive(f.need("mass"), f.field("mass"));
  } else if (f.has("mass")) {
    r.fail(f["mass"], f.field("mass"), "is for movable objects only (a static object has infinite mass)");
  }
  if (f.has("friction")) o.friction = r.nonnegative(f["friction"], f.field("friction"));
  if (f.has("restitution")) o.restitution = r.in_range(f["restitution"], f.field("restitution"), 0.0, 1.0);
  if (f.has("color")) o.color = read_color(r, f["color"], f.field("color"));
  if (f.has("obstacle")) o.obstacle = r.boolean(f["obstacle"], f.field("obstacle"));
  return o;
}

bool parse_resolution(const std::string& s, int& w, int& h) {
  const size_t x = s.find('x');
  if (x == std::string::npos || x == 0 || x + 1 == s.size()) return false;
  const std::string a = s.substr(0, x), b = s.substr(x + 1);
  auto digits = [](const std::string& t) { return t.size() <= 5 && std::all_of(t.begin(), t.end(), ::isdigit); };
  if (!digits(a) || !digits(b)) return false;
  w = std::stoi(a);
  h = std::stoi(b);
  return true;
}

CameraSpec read_camera(const Reader& r, const YAML::Node& n, const std::string& field) {
  const Fields f(r, n, field,
                 {"name", "kind", "pose", "resolution", "width", "height", "fx", "fy", "cx", "cy", "horizontal_fov_deg",
                  "rate_hz", "min_range", "max_range", "noise_a", "noise_b", "edge_dropout", "compress", "jpeg_quality",
                  "publish_point_cloud"});
  CameraSpec c;
  c.name = r.text(f.need("name"), f.field("name"));
  // The name is the channel prefix (NAME_RGB, NAME_DEPTH, ...), so it must look like a channel.
  const bool channel_like = !c.name.empty() && std::isupper(static_cast<unsigned char>(c.name[0])) &&
                            std::all_of(c.name.begin(), c.name.end(), [](char ch) {
                              return std::isupper(static_cast<unsigned char>(ch)) ||
                                     std::isdigit(static_cast<unsigned char>(ch)) || ch == '_';
                            });
  if (!channel_like) r.fail(f["name"], f.field("name"), "must be an upper-case channel prefix like KINECT, got '" + c.name + "'");
  if (f.has("kind")) {
    const std::string kind = r.text(f["kind"], f.field("kind"));
    if (kind == "kinect") {
      c.kind = CameraSpec::Kind::kKinect;
    } else if (kind == "stereo") {
      c.kind = CameraSpec::Kind::kStereo;
    } else {
      r.fail(f["kind"], f.field("kind"), "must be kinect or stereo, got '" + kind + "'");
    }
  }
  c.pose = r.pose(f.need("pose"), f.field("pose"), /*camera=*/true);

  if (f.has("resolution")) {
    if (f.has("width") || f.has("height")) r.fail(f["resolution"], f.field("resolution"), "give resolution or width and height, not both");
    const std::string s = r.text(f["resolution"], f.field("resolution"));
    if (!parse_resolution(s, c.width, c.height) || c.width <= 0 || c.height <= 0 || c.width > 16384 ||
        c.height > 16384) {
      r.fail(f["resolution"], f.field("resolution"),
             "must read WIDTHxHEIGHT like 320x240 (1 to 16384 pixels each), got '" + s + "'");
    }
  } else {
    if (f.has("width") != f.has("height")) r.fail(n, field, "give both width and height, or neither");
    if (f.has("width")) c.width = r.integer(f["width"], f.field("width"), 1, 16384);
    if (f.has("height")) c.height = r.integer(f["height"], f.field("height"), 1, 16384);
  }

  const bool focal = f.has("fx") || f.has("fy");
  if (focal && f.has("horizontal_fov_deg")) {
    r.fail(f["horizontal_fov_deg"], f.field("horizontal_fov_deg"), "give either fx/fy or horizontal_fov_deg, not both");
  }
  if (f.has("horizontal_fov_deg")) {
    c.horizontal_fov_deg = r.number(f["horizontal_fov_deg"], f.field("horizontal_fov_deg"));
    if (!(c.horizontal_fov_deg > 0.0 && c.horizontal_fov_deg < 180.0)) {
      r.fail(f["horizontal_fov_deg"], f.field("horizontal_fov_deg"),
             "must be between 0 and 180 degrees, got " + fmt(c.horizontal_fov_deg));
    }
  }
  if (focal) {
    // One focal length given: square pixels.
    if (f.has("fx")) c.fx = r.positive(f["fx"], f.field("fx"));
    if (f.has("fy")) c.fy = r.positive(f["fy"], f.field("fy"));
    if (c.fx == 0.0) c.fx = c.fy;
    if (c.fy == 0.0) c.fy = c.fx;
    c.horizontal_fov_deg = 2.0 * std::atan(0.5 * c.width / c.fx) * 180.0 / kPi;
  } else {
    c.fx = c.fy = 0.5 * c.width / std::tan(0.5 * c.horizontal_fov_deg * kPi / 180.0);
  }
  // Pixel centres at integers: the middle of the image is (width - 1) / 2.
  c.cx = 0.5 * (c.width - 1);
  c.cy = 0.5 * (c.height - 1);
  if (f.has("cx")) c.cx = r.in_range(f["cx"], f.field("cx"), 0.0, c.width - 1.0);
  if (f.has("cy")) c.cy = r.in_range(f["cy"], f.field("cy"), 0.0, c.height - 1.0);

  if (f.has("rate_hz")) c.rate_hz = r.positive(f["rate_hz"], f.field("rate_hz"));
  if (f.has("min_range")) c.min_range = r.positive(f["min_range"], f.field("min_range"));
  if (f.has("max_range")) c.max_range = r.positive(f["max_range"], f.field("max_range"));
  if (c.max_range <= c.min_range) {
    r.fail(f.has("max_range") ? f["max_range"] : n, f.field("max_range"),
           "must exceed min_range (" + fmt(c.min_range) + " m), got " + fmt(c.max_range));
  }
  if (f.has("noise_a")) c.noise_a = r.nonnegative(f["noise_a"], f.field("noise_a"));
  if (f.has("noise_b")) c.noise_b = r.nonnegative(f["noise_b"], f.field("noise_b"));
  if (f.has("edge_dropout")) c.edge_dropout = r.in_range(f["edge_dropout"], f.field("edge_dropout"), 0.0, 1.0);
  if (f.has("compress")) c.compress = r.boolean(f["compress"], f.field("compress"));
  if (f.has("jpeg_quality")) c.jpeg_quality = r.integer(f["jpeg_quality"], f.field("jpeg_quality"), 1, 100);
  if (f.has("publish_point_cloud")) c.publish_point_cloud = r.boolean(f["publish_point_cloud"], f.field("publish_point_cloud"));
  return c;
}

void read_human(const Reader& r, const YAML::Node& n, HumanSpec& h) {
  if (r.is_none(n)) {
    h.present = false;
    return;
  }
  const Fields f(r, n, "human", {"position", "heading", "heading_deg", "motion", "period", "skeleton_noise", "latency"});
  h.present = true;
  h.position = r.vec3(f.need("position"), f.field("position"));
  if (f.has("heading") && f.has("heading_deg")) r.fail(f["heading_deg"], f.field("heading_deg"), "give heading or heading_deg, not both");
  if (f.has("heading")) h.heading = r.number(f["heading"], f.field("heading"));
  if (f.has("heading_deg")) h.heading = r.number(f["heading_deg"], f.field("heading_deg")) * kPi / 180.0;
  if (f.has("motion")) {
    h.motion = r.text(f["motion"], f.field("motion"));
    if (h.motion != "wave" && h.motion != "walk" && h.motion != "reach" && h.motion != "still") {
      r.fail(f["motion"], f.field("motion"), "must be wave, walk, reach or still, got '" + h.motion + "'");
    }
  }
  if (f.has("period")) h.period = r.positive(f["period"], f.field("period"));
  if (f.has("skeleton_noise")) h.skeleton_noise = r.nonnegative(f["skeleton_noise"], f.field("skeleton_noise"));
  if (f.has("latency")) h.latency = r.nonnegative(f["latency"], f.field("latency"));
}

void read_hdd(const Reader& r, const YAML::Node& n, DemonstrationDeviceSpec& d) {
  if (r.is_none(n)) {
    d.present = false;
    return;
  }
  const Fields f(r, n, "hdd",
                 {"mass", "com", "tool_shape", "tool_pose", "markers", "mocap_rate_hz", "mocap_noise", "initial_pose"});
  d.present = true;
  if (f.has("mass")) d.mass = r.positive(f["mass"], f.field("mass"));
  if (f.has("com")) d.com = r.vec3(f["com"], f.field("com"));
  if (f.has("tool_shape")) d.tool_shape = r.shape(f["tool_shape"], f.field("tool_shape"), "a hand-held tool must be finite");
  if (f.has("tool_pose")) d.tool_pose = r.pose(f["tool_pose"], f.field("tool_pose"));
  const YAML::Node& markers = f.need("markers");
  if (!markers.IsSequence()) r.fail(markers, f.field("markers"), "must be a list of [x, y, z] positions, got " + describe(markers));
  for (size_t i = 0; i < markers.size(); ++i) d.markers.push_back(r.vec3(markers[i], at_index(f.field("markers"), i)));
  // Motion capture recovers the device's orientation only from three markers not on one line.
  double spread = 0.0;
  for (size_t i = 0; i < d.markers.size(); ++i) {
    for (size_t j = 0; j < d.markers.size(); ++j) {
      for (size_t k = 0; k < d.markers.size(); ++k) {
        spread = std::max(spread, (d.markers[j] - d.markers[i]).cross(d.markers[k] - d.markers[i]).norm());
      }
    }
  }
  if (spread < 1e-6) r.fail(markers, f.field("markers"), "needs at least 3 markers not on one line");
  if (f.has("mocap_rate_hz")) d.mocap_rate_hz = r.positive(f["mocap_rate_hz"], f.field("mocap_rate_hz"));
  if (f.has("mocap_noise")) d.mocap_noise = r.nonnegative(f["mocap_noise"], f.field("mocap_noise"));
  if (f.has("initial_pose")) d.initial_pose = r.pose(f["initial_pose"], f.field("initial_pose"));
}

void read_peg_hole(const Reader& r, const YAML::Node& n, PegHoleSpec& h) {
  const Fields f(r, n, "peg_hole", {"pose", "diameter", "depth"});
  h.present = true;
  h.pose = r.pose(f.need("pose"), f.field("pose"));
  h.diameter = r.positive(f.need("diameter"), f.field("diameter"));
  h.depth = r.positive(f.need("depth"), f.field("depth"));
}

}  // namespace

Scene load_scene(const std::string& path) {
  YAML::Node root;
  try {
    root = YAML::LoadFile(path);
  } catch (const YAML::BadFile&) {
    throw SceneError(path + ": cannot open the scene file");
  } catch (const YAML::ParserException& e) {
    throw SceneError(path + ":" + std::to_string(e.mark.line + 1) + ": malformed YAML: " + e.msg);
  }
  const Reader r(path);
  if (!root.IsMap()) r.fail(root, "", "the top level must be a mapping of fields, got " + describe(root));
  const Fields f(r, root, "",
                 {"name", "description", "robot", "ft_sensor", "gripper", "payload", "physics", "objects", "cameras",
                  "human", "hdd", "peg_hole", "watchdog_cycles"});
  Scene scene;
  scene.file = path;
  scene.name = f.has("name") ? r.text(f["name"], "name") : fs::path(path).stem().string();
  if (scene.name.empty()) r.fail(f["name"], "name", "must not be empty");
  if (f.has("description")) scene.description = r.text(f["description"], "description");

  read_robot(r, f.need("robot"), scene);
  if (!scene.has_robot) {
    scene.gripper.present = false;
    for (const char* key : {"gripper", "payload"}) {
      if (f.has(key)) r.fail(f[key], key, "needs a robot to be mounted on (robot: none)");
    }
  }
  if (f.has("ft_sensor")) read_ft_sensor(r, f["ft_sensor"], scene.ft_sensor);
  if (f.has("gripper")) read_gripper(r, f["gripper"], scene.gripper);
  if (f.has("payload")) read_payload(r, f["payload"], scene.payload);
  if (f.has("physics")) read_physics(r, f["physics"], scene.physics);

  if (f.has("objects")) {
    const YAML::Node& objects = f["objects"];
    if (!objects.IsSequence()) r.fail(objects, "objects", "must be a list, got " + describe(objects));
    std::map<std::string, size_t> seen;
    for (size_t i = 0; i < objects.size(); ++i) {
      scene.objects.push_back(read_object(r, objects[i], at_index("objects", i)));
      const std::string& name = scene.objects.back().name;
      if (seen.count(name)) {
        r.fail(objects[i]["name"], at_index("objects", i) + ".name",
               "duplicate name '" + name + "' (also objects[" + std::to_string(seen[name]) + "])");
      }
      seen[name] = i;
    }
  }
  if (f.has("cameras")) {
    const YAML::Node& cameras = f["cameras"];
    if (!cameras.IsSequence()) r.fail(cameras, "cameras", "must be a list, got " + describe(cameras));
    std::map<std::string, size_t> seen;
    for (size_t i = 0; i < cameras.size(); ++i) {
      scene.cameras.push_back(read_camera(r, cameras[i], at_index("cameras", i)));
      const std::string& name = scene.cameras.back().name;
      if (seen.count(name)) {
        r.fail(cameras[i]["name"], at_index("cameras", i) + ".name",
               "duplicate name '" + name + "' (also cameras[" + std::to_string(seen[name]) + "])");
      }
      seen[name] = i;
    }
  }
  if (f.has("human")) {
    read_human(r, f["human"], scene.human);
    // The skeleton comes from a Kinect's tracker; without one nobody would see the human.
    const bool kinect = std::any_of(scene.cameras.begin(), scene.cameras.end(),
                                    [](const CameraSpec& c) { return c.kind == CameraSpec::Kind::kKinect; });
    if (scene.human.present && !kinect) r.fail(f["human"], "human", "needs a camera of kind kinect to track it");
  }
  if (f.has("hdd")) read_hdd(r, f["hdd"], scene.hdd);
  if (f.has("peg_hole")) read_peg_hole(r, f["peg_hole"], scene.peg_hole);
  if (f.has("watchdog_cycles")) scene.watchdog_cycles = r.integer(f["watchdog_cycles"], "watchdog_cycles", 1, 1000);
  return scene;
}

}  // namespace workcell::sim

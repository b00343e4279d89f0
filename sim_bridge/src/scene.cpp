// Scene files: YAML -> Scene, every field checked (the format is docs/scenes.md).
//
// Read through the one strict reader of the C++ processes (workcell/core/config.hpp): errors read
// "file:line: field 'a.b[2].c': what is wrong", and a field never read (a typo) or given twice is
// refused, so a typo can never fall back to a default.
#include "scene.hpp"

#include <yaml-cpp/yaml.h>

#include "workcell/core/config.hpp"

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
#include <optional>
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
    case ShapeKind::kHole:  // static only (read_object)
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

using config::Section;

// The scene file's fields, read through the one strict reader (workcell/core/config.hpp); these
// are the checks it does not make itself. Each names the field in the reader's form.
double positive(const Section& s, const std::string& key) {
  const double v = s.number(key);
  if (!(v > 0.0)) s.fail(key, "must be positive, got " + fmt(v));
  return v;
}
double nonnegative(const Section& s, const std::string& key) {
  const double v = s.number(key);
  if (v < 0.0) s.fail(key, "must not be negative, got " + fmt(v));
  return v;
}
double in_range(const Section& s, const std::string& key, double lo, double hi) {
  const double v = s.number(key);
  if (v < lo || v > hi) s.fail(key, "must be in [" + fmt(lo) + ", " + fmt(hi) + "], got " + fmt(v));
  return v;
}
int integer_in(const Section& s, const std::string& key, int lo, int hi) {
  const int v = s.integer(key);
  if (v < lo || v > hi) {
    s.fail(key, "must be an integer in [" + std::to_string(lo) + ", " + std::to_string(hi) + "], got " + std::to_string(v));
  }
  return v;
}
Eigen::Vector3d vec3(const Section& s, const std::string& key) {
  const auto v = s.numbers(key, 3);
  return {v[0], v[1], v[2]};
}
Eigen::Vector3d positive3(const Section& s, const std::string& key) {
  const Eigen::Vector3d v = vec3(s, key);
  for (int i = 0; i < 3; ++i)
    if (!(v[i] > 0.0)) s.fail(at_index(key, i), "must be positive, got " + fmt(v[i]));
  return v;
}
std::string nonempty_text(const Section& s, const std::string& key) {
  const std::string t = s.text(key);
  if (t.empty()) s.fail(key, "must not be empty");
  return t;
}

// `key: none` gives true; a mapping gives false (and is read as a section next). The reader has
// no kind query, so a field that is not text is taken for the mapping it must then be.
bool is_none(const Section& s, const std::string& key) {
  std::string t;
  try {
    t = s.text(key);
  } catch (const config::ConfigError&) {
    return false;
  }
  if (t != "none") s.fail(key, "must be a mapping or 'none', got '" + t + "'");
  return true;
}

// The same text as a scalar field, or nullopt when the field is a mapping.
std::optional<std::string> scalar_text(const Section& s, const std::string& key) {
  try {
    return s.text(key);
  } catch (const config::ConfigError&) {
    return std::nullopt;
  }
}

// yaml-cpp keeps both entries of a repeated key and the reader sees the first: refuse it up front,
// so that a second `friction:` is never silently ignored.
void refuse_repeated_keys(const YAML::Node& n, const std::string& file, const std::string& field) {
  if (n.IsMap()) {
    std::set<std::string> seen;
    for (const auto& kv : n) {
      const std::string key = kv.first.IsScalar() ? kv.first.Scalar() : std::string("?");
      const std::string name = join(field, key);
      if (!seen.insert(key).second) {
        throw SceneError(file + ":" + std::to_string(kv.first.Mark().line + 1) + ": field '" + name + "': appears twice");
      }
      refuse_repeated_keys(kv.second, file, name);
    }
  } else if (n.IsSequence()) {
    for (size_t i = 0; i < n.size(); ++i) refuse_repeated_keys(n[i], file, at_index(field, i));
  }
}

// A path from the scene file, relative to the scene file's folder.
std::string resolve(const std::string& file, const std::string& p) {
  return (fs::path(file).parent_path() / fs::path(p)).lexically_normal().string();
}

// {position: [x, y, z], rpy: [r, p, y]} (or rpy_deg). Cameras may instead aim the optical axis:
// {position: eye, look_at: target, up: [0, 0, 1]}.
Eigen::Isometry3d pose_of(const Section& f, bool camera) {
  Eigen::Isometry3d T = Eigen::Isometry3d::Identity();
  if (f.has("position")) T.translation() = vec3(f, "position");
  const bool aims = camera && f.has("look_at");
  const int orientations = int(f.has("rpy")) + int(f.has("rpy_deg")) + int(aims);
  if (orientations > 1) f.fail("give one of rpy, rpy_deg" + std::string(camera ? " and look_at" : ""));
  if (f.has("rpy") || f.has("rpy_deg")) {
    const std::string key = f.has("rpy") ? "rpy" : "rpy_deg";
    Eigen::Vector3d a = vec3(f, key);
    if (key == "rpy_deg") a *= kPi / 180.0;
    T.linear() = rpy_matrix(a.x(), a.y(), a.z());
  }
  if (camera) {
    if (f.has("up") && !aims) f.fail("up", "is only meaningful with look_at");
    if (aims) {
      const Eigen::Vector3d target = vec3(f, "look_at");
      const Eigen::Vector3d up = f.has("up") ? vec3(f, "up") : Eigen::Vector3d::UnitZ();
      const Eigen::Vector3d forward = target - T.translation();
      if (forward.norm() < 1e-9) f.fail("look_at", "must differ from the position");
      // Optical frame: z forward, x right, y down.
      const Eigen::Vector3d z = forward.normalized();
      const Eigen::Vector3d right = z.cross(up);
      if (right.norm() < 1e-6 * std::max(1.0, up.norm())) {
        f.fail(f.has("up") ? "up" : "look_at", "the view direction is parallel to the up vector");
      }
      const Eigen::Vector3d x = right.normalized();
      T.linear().col(0) = x;
      T.linear().col(1) = z.cross(x);
      T.linear().col(2) = z;
    }
  }
  f.finish();
  return T;
}
Eigen::Isometry3d read_pose(const Section& parent, const std::string& key, bool camera = false) {
  return pose_of(parent.section(key), camera);
}

Shape read_shape(const Section& parent, const std::string& key, const char* no_plane_reason = nullptr) {
  static const std::set<std::string> kKinds = {"box", "sphere", "cylinder", "capsule", "plane", "mesh", "hole"};
  const Section f = parent.section(key);
  const std::vector<std::string> kinds = f.keys();
  if (kinds.size() != 1) {
    f.fail("must name exactly one kind (box, sphere, cylinder, capsule, plane, mesh or hole), got " + std::to_string(kinds.size()));
  }
  const std::string kind = kinds.front();
  if (!kKinds.count(kind)) f.fail("unknown shape '" + kind + "' (expected box, sphere, cylinder, capsule, plane, mesh or hole)");
  Shape s;
  if (kind == "hole" && no_plane_reason) f.fail(std::string("cannot be a hole: ") + no_plane_reason);
  if (kind == "plane") {
    if (no_plane_reason) f.fail(std::string("cannot be a plane: ") + no_plane_reason);
    s.kind = ShapeKind::kPlane;
    if (f.has("plane")) f.section("plane").finish();  // a plane has no parameters
    f.finish();
    return s;
  }
  if (kind == "mesh") {
    s.kind = ShapeKind::kMesh;
    std::string file;
    double scale = 1.0;
    if (const auto given = scalar_text(f, "mesh")) {
      file = *given;
    } else {
      const Section m = f.section("mesh");
      file = m.text("file");
      if (m.has("scale")) scale = positive(m, "scale");
      m.finish();
    }
    if (file.empty()) f.fail("mesh", "names no file");
    s.mesh_file = resolve(f.file(), file);
    try {
      s.mesh = read_obj(s.mesh_file, scale);
    } catch (const ObjError& e) {
      f.fail("mesh", e.message);
    }
    f.finish();
    return s;
  }
  const Section v = f.section(kind);
  if (kind == "box") {
    s.kind = ShapeKind::kBox;
    if (v.has("half_extents") == v.has("size")) v.fail("give exactly one of half_extents and size");
    s.half_extents = v.has("half_extents") ? positive3(v, "half_extents") : Eigen::Vector3d(0.5 * positive3(v, "size"));
  } else if (kind == "hole") {
    s.kind = ShapeKind::kHole;
    s.radius = 0.5 * positive(v, "diameter");
    s.depth = positive(v, "depth");
    s.outer_radius = 0.5 * positive(v, "outer_diameter");
    s.height = positive(v, "height");
    if (s.outer_radius <= s.radius) v.fail("outer_diameter", "must exceed the diameter");
    if (s.height <= s.depth) v.fail("height", "must exceed the depth (the bore has a bottom)");
    if (v.has("chamfer")) s.chamfer = nonnegative(v, "chamfer");
    if (s.chamfer >= std::min(s.depth, s.outer_radius - s.radius)) v.fail("chamfer", "must be smaller than the depth and the wall");
  } else if (kind == "sphere") {
    s.kind = ShapeKind::kSphere;
    s.radius = positive(v, "radius");
  } else {
    s.kind = kind == "cylinder" ? ShapeKind::kCylinder : ShapeKind::kCapsule;
    s.radius = positive(v, "radius");
    if (v.has("half_length") == v.has("length")) v.fail("give exactly one of half_length and length");
    s.half_length = v.has("half_length") ? positive(v, "half_length") : 0.5 * positive(v, "length");
  }
  v.finish();
  f.finish();
  return s;
}

std::string model_file(const Section& f, const std::string& key, const char* default_name) {
  std::string path;
  if (f.has(key)) {
    const std::string given = f.text(key);
    if (given.empty()) f.fail(key, "names no file");
    path = resolve(f.file(), given);
  } else {
    const char* env = std::getenv("WORKCELL_MODEL_DIR");
    const fs::path dir = (env && *env) ? fs::path(env) : fs::path(WORKCELL_DEFAULT_MODEL_DIR);
    path = (dir / default_name).lexically_normal().string();
  }
  if (!std::ifstream(path)) {
    f.fail(key, "cannot open " + path + (f.has(key) ? "" : " (the default model file; WORKCELL_MODEL_DIR overrides)"));
  }
  return path;
}

void read_robot(const Section& root, Scene& scene) {
  if (is_none(root, "robot")) {
    scene.has_robot = false;
    return;
  }
  const Section f = root.section("robot");
  RobotSpec& robot = scene.robot;
  robot.urdf = model_file(f, "urdf", kDefaultUrdf);
  robot.drivetrain = model_file(f, "drivetrain", kDefaultDrivetrain);
  robot.collision = model_file(f, "collision", kDefaultCollision);
  if (f.has("tool_frame")) robot.tool_frame = nonempty_text(f, "tool_frame");
  if (f.has("base_pose")) robot.base_pose = read_pose(f, "base_pose");
  // The arm is a six-axis LR Mate; the URDF's own loader checks the joint limits.
  robot.initial_joints = f.numbers("initial_joints", static_cast<int>(kRobotJoints));
  robot.brakes_engaged_at_start = f.boolean("brakes_engaged_at_start", robot.brakes_engaged_at_start);
  f.finish();
}

void read_ft_sensor(const Section& f, ForceSensorSpec& s) {
  if (f.has("frame")) s.frame = nonempty_text(f, "frame");
  if (f.has("force_range")) s.force_range = positive3(f, "force_range");
  if (f.has("torque_range")) s.torque_range = positive3(f, "torque_range");
  if (f.has("bias_force")) s.bias_force = vec3(f, "bias_force");
  if (f.has("bias_torque")) s.bias_torque = vec3(f, "bias_torque");
  if (f.has("noise_force")) s.noise_force = nonnegative(f, "noise_force");
  if (f.has("noise_torque")) s.noise_torque = nonnegative(f, "noise_torque");
  f.finish();
}

void read_gripper(const Section& root, GripperSpec& g) {
  if (is_none(root, "gripper")) {
    g.present = false;
    return;
  }
  const Section f = root.section("gripper");
  g.present = true;
  if (f.has("max_width")) g.max_width = positive(f, "max_width");
  if (f.has("max_speed")) g.max_speed = positive(f, "max_speed");
  if (f.has("min_force")) g.min_force = positive(f, "min_force");
  if (f.has("max_force")) g.max_force = positive(f, "max_force");
  if (g.max_force < g.min_force) {
    f.fail("max_force", "must not be below min_force (" + fmt(g.min_force) + " N), got " + fmt(g.max_force));
  }
  if (f.has("finger_friction")) g.finger_friction = nonnegative(f, "finger_friction");
  for (auto [key, value] : {std::pair{"pad_spinning_friction", &g.pad_spinning_friction}, {"pad_rolling_friction", &g.pad_rolling_friction}}) {
    if (f.has(key)) *value = nonnegative(f, key);
  }
  f.finish();
}

Eigen::Matrix3d read_inertia(const Section& f, const std::string& key) {
  const std::vector<double> v = f.numbers(key);
  if (v.size() != 3 && v.size() != 6) {
    f.fail(key, "must be [ixx, iyy, izz] or [ixx, iyy, izz, ixy, ixz, iyz] (kg m^2), got " + std::to_string(v.size()) + " entries");
  }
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
    f.fail(key, "is not the inertia of a rigid body (principal moments " + fmt(p[0]) + ", " + fmt(p[1]) + ", " + fmt(p[2]) + ")");
  }
  return I;
}

void read_payload(const Section& f, PayloadSpec& p) {
  p.mass = nonnegative(f, "mass");
  if (f.has("shape")) p.shape = read_shape(f, "shape", "a carried part must be finite");
  if (f.has("shape_pose")) p.shape_pose = read_pose(f, "shape_pose");
  const Eigen::Vector3d centre = p.shape ? Eigen::Vector3d(p.shape_pose * shape_centre(*p.shape)) : Eigen::Vector3d::Zero();
  p.com = f.has("com") ? vec3(f, "com") : centre;
  if (f.has("inertia")) {
    p.inertia = read_inertia(f, "inertia");
  } else if (p.shape) {
    // A uniform solid of the shape, turned into the tcp frame.
    const Eigen::Matrix3d R = p.shape_pose.linear();
    p.inertia = R * solid_inertia(*p.shape, p.mass) * R.transpose();
  } else {
    p.inertia.setZero();  // a point mass at com
  }
  f.finish();
}

void read_physics(const Section& f, PhysicsSpec& p) {
  if (f.has("time_step")) {
    p.time_step = positive(f, "time_step");
    if (p.time_step > 0.01) f.fail("time_step", "must not exceed 0.01 s, got " + fmt(p.time_step));
  }
  if (f.has("substeps")) p.substeps = integer_in(f, "substeps", 1, 100);
  if (f.has("collision_margin")) p.collision_margin = nonnegative(f, "collision_margin");
  if (f.has("contact_erp")) p.contact_erp = in_range(f, "contact_erp", 0.0, 1.0);
  if (f.has("contact_cfm")) p.contact_cfm = nonnegative(f, "contact_cfm");
  if (f.has("contact_stiffness")) p.contact_stiffness = nonnegative(f, "contact_stiffness");
  if (f.has("contact_damping")) p.contact_damping = nonnegative(f, "contact_damping");
  if (f.has("solver_iterations")) p.solver_iterations = integer_in(f, "solver_iterations", 1, 10000);
  if (f.has("gravity")) p.gravity = vec3(f, "gravity");
  f.finish();
}

Eigen::Vector3f read_color(const Section& f, const std::string& key) {
  const Eigen::Vector3d c = vec3(f, key);
  for (int i = 0; i < 3; ++i)
    if (c[i] < 0.0 || c[i] > 1.0) f.fail(at_index(key, i), "must be in [0, 1], got " + fmt(c[i]));
  return c.cast<float>();
}

SceneObject read_object(const Section& f) {
  SceneObject o;
  o.name = nonempty_text(f, "name");
  o.shape = read_shape(f, "shape");
  if (f.has("pose")) o.pose = read_pose(f, "pose");
  o.movable = f.boolean("movable", false);
  if (o.movable && o.shape.kind == ShapeKind::kPlane) f.fail("movable", "a plane is infinite and cannot be movable");
  if (o.movable && o.shape.kind == ShapeKind::kHole) f.fail("movable", "a hole block is fixed to the table and cannot be movable");
  if (o.movable) {
    o.mass = positive(f, "mass");
  } else if (f.has("mass")) {
    f.fail("mass", "is for movable objects only (a static object has infinite mass)");
  }
  if (f.has("friction")) o.friction = nonnegative(f, "friction");
  if (f.has("restitution")) o.restitution = in_range(f, "restitution", 0.0, 1.0);
  if (f.has("color")) o.color = read_color(f, "color");
  o.obstacle = f.boolean("obstacle", false);
  f.finish();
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

CameraSpec read_camera(const Section& f) {
  CameraSpec c;
  c.name = f.text("name");
  // The name is the channel prefix (NAME_RGB, NAME_DEPTH, ...), so it must look like a channel.
  const bool channel_like = !c.name.empty() && std::isupper(static_cast<unsigned char>(c.name[0])) &&
                            std::all_of(c.name.begin(), c.name.end(), [](char ch) {
                              return std::isupper(static_cast<unsigned char>(ch)) ||
                                     std::isdigit(static_cast<unsigned char>(ch)) || ch == '_';
                            });
  if (!channel_like) f.fail("name", "must be an upper-case channel prefix like KINECT, got '" + c.name + "'");
  if (f.has("kind")) {
    const std::string kind = f.text("kind");
    if (kind == "kinect") {
      c.kind = CameraSpec::Kind::kKinect;
    } else if (kind == "stereo") {
      c.kind = CameraSpec::Kind::kStereo;
    } else {
      f.fail("kind", "must be kinect or stereo, got '" + kind + "'");
    }
  }
  c.pose = read_pose(f, "pose", /*camera=*/true);

  if (f.has("resolution")) {
    if (f.has("width") || f.has("height")) f.fail("resolution", "give resolution or width and height, not both");
    const std::string s = f.text("resolution");
    if (!parse_resolution(s, c.width, c.height) || c.width <= 0 || c.height <= 0 || c.width > 16384 || c.height > 16384) {
      f.fail("resolution", "must read WIDTHxHEIGHT like 320x240 (1 to 16384 pixels each), got '" + s + "'");
    }
  } else {
    if (f.has("width") != f.has("height")) f.fail("give both width and height, or neither");
    if (f.has("width")) c.width = integer_in(f, "width", 1, 16384);
    if (f.has("height")) c.height = integer_in(f, "height", 1, 16384);
  }

  const bool focal = f.has("fx") || f.has("fy");
  if (focal && f.has("horizontal_fov_deg")) f.fail("horizontal_fov_deg", "give either fx/fy or horizontal_fov_deg, not both");
  if (f.has("horizontal_fov_deg")) {
    c.horizontal_fov_deg = f.number("horizontal_fov_deg");
    if (!(c.horizontal_fov_deg > 0.0 && c.horizontal_fov_deg < 180.0)) {
      f.fail("horizontal_fov_deg", "must be between 0 and 180 degrees, got " + fmt(c.horizontal_fov_deg));
    }
  }
  if (focal) {
    // One focal length given: square pixels.
    if (f.has("fx")) c.fx = positive(f, "fx");
    if (f.has("fy")) c.fy = positive(f, "fy");
    if (c.fx == 0.0) c.fx = c.fy;
    if (c.fy == 0.0) c.fy = c.fx;
    c.horizontal_fov_deg = 2.0 * std::atan(0.5 * c.width / c.fx) * 180.0 / kPi;
  } else {
    c.fx = c.fy = 0.5 * c.width / std::tan(0.5 * c.horizontal_fov_deg * kPi / 180.0);
  }
  // Pixel centres at integers: the middle of the image is (width - 1) / 2.
  c.cx = 0.5 * (c.width - 1);
  c.cy = 0.5 * (c.height - 1);
  if (f.has("cx")) c.cx = in_range(f, "cx", 0.0, c.width - 1.0);
  if (f.has("cy")) c.cy = in_range(f, "cy", 0.0, c.height - 1.0);

  if (f.has("rate_hz")) c.rate_hz = positive(f, "rate_hz");
  if (f.has("min_range")) c.min_range = positive(f, "min_range");
  if (f.has("max_range")) c.max_range = positive(f, "max_range");
  if (c.max_range <= c.min_range) f.fail("max_range", "must exceed min_range (" + fmt(c.min_range) + " m), got " + fmt(c.max_range));
  if (f.has("noise_a")) c.noise_a = nonnegative(f, "noise_a");
  if (f.has("noise_b")) c.noise_b = nonnegative(f, "noise_b");
  if (f.has("edge_dropout")) c.edge_dropout = in_range(f, "edge_dropout", 0.0, 1.0);
  c.compress = f.boolean("compress", c.compress);
  if (f.has("jpeg_quality")) c.jpeg_quality = integer_in(f, "jpeg_quality", 1, 100);
  c.publish_point_cloud = f.boolean("publish_point_cloud", c.publish_point_cloud);
  f.finish();
  return c;
}

void read_human(const Section& root, HumanSpec& h) {
  if (is_none(root, "human")) {
    h.present = false;
    return;
  }
  const Section f = root.section("human");
  h.present = true;
  h.position = vec3(f, "position");
  if (f.has("heading") && f.has("heading_deg")) f.fail("heading_deg", "give heading or heading_deg, not both");
  if (f.has("heading")) h.heading = f.number("heading");
  if (f.has("heading_deg")) h.heading = f.number("heading_deg") * kPi / 180.0;
  if (f.has("motion")) {
    h.motion = f.text("motion");
    if (h.motion != "wave" && h.motion != "walk" && h.motion != "reach" && h.motion != "still" &&
        h.motion != "imitate") {
      f.fail("motion", "must be wave, walk, reach, imitate or still, got '" + h.motion + "'");
    }
  }
  if (f.has("period")) h.period = positive(f, "period");
  if (f.has("skeleton_noise")) h.skeleton_noise = nonnegative(f, "skeleton_noise");
  if (f.has("latency")) h.latency = nonnegative(f, "latency");
  f.finish();
}

// A list of [x, y, z] (the reader has no list of lists: the entries come from the parsed file,
// the errors from the section).
std::vector<Eigen::Vector3d> read_markers(const Section& f, const YAML::Node& markers) {
  if (!f.has("markers")) f.fail("markers", "missing");
  if (!markers.IsSequence()) f.fail("markers", "must be a list of [x, y, z] positions");
  std::vector<Eigen::Vector3d> out;
  for (size_t i = 0; i < markers.size(); ++i) {
    const YAML::Node& m = markers[i];
    const std::string key = at_index("markers", i);
    if (!m.IsSequence() || m.size() != 3) f.fail(key, "must be a list of 3 numbers");
    Eigen::Vector3d v;
    for (int k = 0; k < 3; ++k) {
      double x = 0.0;
      try {
        x = m[k].as<double>();
      } catch (const YAML::Exception&) {
        f.fail(at_index(key, k), "must be a number, got " + describe(m[k]));
      }
      if (!std::isfinite(x)) f.fail(at_index(key, k), "must be finite");
      v[k] = x;
    }
    out.push_back(v);
  }
  return out;
}

void read_hdd(const Section& root, const YAML::Node& raw, DemonstrationDeviceSpec& d) {
  if (is_none(root, "hdd")) {
    d.present = false;
    return;
  }
  const Section f = root.section("hdd");
  d.present = true;
  if (f.has("mass")) d.mass = positive(f, "mass");
  if (f.has("com")) d.com = vec3(f, "com");
  if (f.has("tool_shape")) d.tool_shape = read_shape(f, "tool_shape", "a hand-held tool must be finite");
  if (f.has("tool_pose")) d.tool_pose = read_pose(f, "tool_pose");
  d.markers = read_markers(f, raw["markers"]);
  // Motion capture recovers the device's orientation only from three markers not on one line.
  double spread = 0.0;
  for (size_t i = 0; i < d.markers.size(); ++i) {
    for (size_t j = 0; j < d.markers.size(); ++j) {
      for (size_t k = 0; k < d.markers.size(); ++k) {
        spread = std::max(spread, (d.markers[j] - d.markers[i]).cross(d.markers[k] - d.markers[i]).norm());
      }
    }
  }
  if (spread < 1e-6) f.fail("markers", "needs at least 3 markers not on one line");
  if (f.has("mocap_rate_hz")) d.mocap_rate_hz = positive(f, "mocap_rate_hz");
  if (f.has("mocap_noise")) d.mocap_noise = nonnegative(f, "mocap_noise");
  if (f.has("initial_pose")) d.initial_pose = read_pose(f, "initial_pose");
  f.finish();
}

void read_peg_hole(const Section& f, PegHoleSpec& h) {
  h.present = true;
  h.pose = read_pose(f, "pose");
  h.diameter = positive(f, "diameter");
  h.depth = positive(f, "depth");
  f.finish();
}

void read_amplifier(const Section& f, AmplifierSpec& a) {
  if (f.has("overspeed_margin")) a.overspeed_margin = in_range(f, "overspeed_margin", 1.0, 3.0);
  if (f.has("following_error")) a.following_error = in_range(f, "following_error", 0.001, 3.14159);
  if (f.has("overcurrent_cycles")) a.overcurrent_cycles = integer_in(f, "overcurrent_cycles", 1, 1000000);
  f.finish();
}

// Names must be unique within a list: each is a channel prefix or a body the physics looks up.
template <class Item>
void refuse_duplicate_names(const std::vector<Section>& entries, const std::vector<Item>& items, const std::string& list) {
  std::map<std::string, size_t> seen;
  for (size_t i = 0; i < items.size(); ++i) {
    const auto [it, fresh] = seen.emplace(items[i].name, i);
    if (!fresh) entries[i].fail("name", "duplicate name '" + items[i].name + "' (also " + list + "[" + std::to_string(it->second) + "])");
  }
}

// `robots:` — a cell of several robots. Each entry takes a name and the keys a single-robot scene
// has at its top (robot, ft_sensor, gripper, payload), which then may not stand beside the list.
void read_robots(const Section& root, Scene& scene) {
  for (const char* key : {"robot", "ft_sensor", "gripper", "payload"}) {
    if (root.has(key)) root.fail(key, "goes into each entry of 'robots' in a scene that has that list");
  }
  const std::vector<Section> entries = root.sections("robots");
  if (entries.size() < 2) root.fail("robots", "lists two or more robots (a scene of one robot gives it as 'robot')");
  for (const Section& e : entries) {
    Scene one;  // the entry read as the top of a single-robot scene
    RobotScene r;
    r.name = nonempty_text(e, "name");
    const bool valid = std::islower(static_cast<unsigned char>(r.name[0])) &&
                       std::all_of(r.name.begin(), r.name.end(), [](char c) { return std::islower(static_cast<unsigned char>(c)) || std::isdigit(static_cast<unsigned char>(c)); });
    if (!valid) e.fail("name", "must be lower-case letters and digits, starting with a letter (it names the robot's channels: left -> LEFT_DSA_STATUS), got '" + r.name + "'");
    if (!e.has("robot")) e.fail("robot", "is missing: each robot needs at least its base_pose");
    read_robot(e, one);
    if (!one.has_robot) e.fail("robot", "cannot be none in a list of robots");
    if (e.has("ft_sensor")) read_ft_sensor(e.section("ft_sensor"), one.ft_sensor);
    if (e.has("gripper")) read_gripper(e, one.gripper);
    if (e.has("payload")) read_payload(e.section("payload"), one.payload);
    e.finish();
    r.robot = one.robot;
    r.ft_sensor = one.ft_sensor;
    r.gripper = one.gripper;
    r.payload = one.payload;
    scene.robots.push_back(std::move(r));
  }
  refuse_duplicate_names(entries, scene.robots, "robots");
  const RobotScene& first = scene.robots.front();
  scene.robot = first.robot;
  scene.ft_sensor = first.ft_sensor;
  scene.gripper = first.gripper;
  scene.payload = first.payload;
}

}  // namespace

Scene load_scene(const std::string& path) {
  if (!std::ifstream(path)) throw SceneError(path + ": cannot open the scene file");
  try {
    const config::Document doc(path);
    const Section root = doc.root();
    const YAML::Node raw = YAML::LoadFile(path);
    refuse_repeated_keys(raw, path, "");
    Scene scene;
    scene.file = path;
    scene.name = root.has("name") ? nonempty_text(root, "name") : fs::path(path).stem().string();
    scene.description = root.text("description", "");

    if (root.has("robots")) {
      read_robots(root, scene);
    } else {
      read_robot(root, scene);
    }
    if (!scene.has_robot) {
      scene.gripper.present = false;
      for (const char* key : {"gripper", "payload"}) {
        if (root.has(key)) root.fail(key, "needs a robot to be mounted on (robot: none)");
      }
    }
    if (scene.robots.empty()) {
      if (root.has("ft_sensor")) read_ft_sensor(root.section("ft_sensor"), scene.ft_sensor);
      if (root.has("gripper")) read_gripper(root, scene.gripper);
      if (root.has("payload")) read_payload(root.section("payload"), scene.payload);
    }
    if (root.has("physics")) read_physics(root.section("physics"), scene.physics);
    if (root.has("objects")) {
      const std::vector<Section> entries = root.sections("objects");
      for (const Section& e : entries) scene.objects.push_back(read_object(e));
      refuse_duplicate_names(entries, scene.objects, "objects");
    }
    if (root.has("cameras")) {
      const std::vector<Section> entries = root.sections("cameras");
      for (const Section& e : entries) scene.cameras.push_back(read_camera(e));
      refuse_duplicate_names(entries, scene.cameras, "cameras");
    }
    if (root.has("human")) {
      read_human(root, scene.human);
      // The skeleton comes from a Kinect's tracker; without one nobody would see the human.
      const bool kinect = std::any_of(scene.cameras.begin(), scene.cameras.end(),
                                      [](const CameraSpec& c) { return c.kind == CameraSpec::Kind::kKinect; });
      if (scene.human.present && !kinect) root.fail("human", "needs a camera of kind kinect to track it");
    }
    if (root.has("hdd")) read_hdd(root, raw["hdd"], scene.hdd);
    if (root.has("peg_hole")) read_peg_hole(root.section("peg_hole"), scene.peg_hole);
    if (root.has("watchdog_cycles")) scene.watchdog_cycles = integer_in(root, "watchdog_cycles", 1, 1000);
    if (root.has("amplifier")) read_amplifier(root.section("amplifier"), scene.amplifier);
    root.finish();
    return scene;
  } catch (const config::ConfigError& e) {
    throw SceneError(e.what());
  }
}

std::vector<RobotScene> robots_of(const Scene& scene) {
  if (!scene.robots.empty()) return scene.robots;
  if (!scene.has_robot) return {};
  return {RobotScene{"", scene.robot, scene.ft_sensor, scene.gripper, scene.payload}};
}

}  // namespace workcell::sim

// workcell._scene: sim_bridge's scene loader for Python, so that a tool reads a scene file exactly
// as the emulator does (the same checks, the same poses). load(path) returns plain data — dicts,
// lists, numbers and 4x4 numpy poses — which workcell.scene wraps; a bad file raises SceneError
// (a ValueError) with the loader's "file:line: field 'a.b': what".
#include <pybind11/eigen.h>
#include <pybind11/pybind11.h>
#include <pybind11/stl.h>

#include <string>

#include "cylinder_contact.hpp"
#include "scene.hpp"

namespace py = pybind11;
using namespace workcell::sim;

namespace {

Eigen::Matrix4d matrix(const Eigen::Isometry3d& pose) { return pose.matrix(); }

const char* kind_name(ShapeKind kind) {
  switch (kind) {
    case ShapeKind::kBox: return "box";
    case ShapeKind::kSphere: return "sphere";
    case ShapeKind::kCylinder: return "cylinder";
    case ShapeKind::kCapsule: return "capsule";
    case ShapeKind::kPlane: return "plane";
    case ShapeKind::kMesh: return "mesh";
    case ShapeKind::kHole: return "hole";
  }
  return "unknown";
}

py::dict shape(const Shape& s) {
  py::dict d;
  d["kind"] = kind_name(s.kind);
  d["half_extents"] = Eigen::Vector3d(s.half_extents);
  d["radius"] = s.radius;
  d["half_length"] = s.half_length;
  d["depth"] = s.depth;
  d["outer_radius"] = s.outer_radius;
  d["height"] = s.height;
  d["chamfer"] = s.chamfer;
  d["mesh_file"] = s.mesh_file;
  d["mesh_vertices"] = s.mesh.vertices.size();
  return d;
}

py::object optional_shape(const std::optional<Shape>& s) { return s ? py::object(shape(*s)) : py::none(); }

py::dict scene_data(const Scene& scene) {
  py::dict d;
  d["file"] = scene.file;
  d["name"] = scene.name;
  d["description"] = scene.description;
  d["has_robot"] = scene.has_robot;
  const auto robot_data = [](const RobotSpec& spec) {
    py::dict robot;
    robot["urdf"] = spec.urdf;
    robot["drivetrain"] = spec.drivetrain;
    robot["collision"] = spec.collision;
    robot["tool_frame"] = spec.tool_frame;
    robot["base_pose"] = matrix(spec.base_pose);
    robot["initial_joints"] = spec.initial_joints;
    return robot;
  };
  d["robot"] = robot_data(scene.robot);
  // Every robot of the cell, named (one named "" in a single-robot scene).
  py::list robots;
  for (const RobotScene& r : robots_of(scene)) {
    py::dict entry = robot_data(r.robot);
    entry["name"] = r.name;
    entry["gripper"] = r.gripper.present;
    entry["payload_mass"] = r.payload.mass;
    robots.append(entry);
  }
  d["robots"] = robots;
  py::dict ft;
  ft["frame"] = scene.ft_sensor.frame;
  d["ft_sensor"] = ft;
  py::dict gripper;
  gripper["present"] = scene.gripper.present;
  gripper["max_width"] = scene.gripper.max_width;
  d["gripper"] = gripper;
  py::dict payload;
  payload["mass"] = scene.payload.mass;
  payload["com"] = Eigen::Vector3d(scene.payload.com);
  payload["shape"] = optional_shape(scene.payload.shape);
  payload["shape_pose"] = matrix(scene.payload.shape_pose);
  d["payload"] = payload;
  py::list objects;
  for (const SceneObject& o : scene.objects) {
    py::dict b;
    b["name"] = o.name;
    b["shape"] = shape(o.shape);
    b["pose"] = matrix(o.pose);
    b["movable"] = o.movable;
    b["mass"] = o.mass;
    b["friction"] = o.friction;
    b["color"] = Eigen::Vector3d(o.color.cast<double>());
    b["obstacle"] = o.obstacle;
    objects.append(b);
  }
  d["objects"] = objects;
  py::list cameras;
  for (const CameraSpec& c : scene.cameras) {
    py::dict k;
    k["name"] = c.name;
    k["kind"] = c.kind == CameraSpec::Kind::kKinect ? "kinect" : "stereo";
    k["pose"] = matrix(c.pose);
    k["width"] = c.width;
    k["height"] = c.height;
    k["fx"] = c.fx;
    k["fy"] = c.fy;
    k["cx"] = c.cx;
    k["cy"] = c.cy;
    k["rate_hz"] = c.rate_hz;
    k["min_range"] = c.min_range;
    k["max_range"] = c.max_range;
    k["publish_point_cloud"] = c.publish_point_cloud;
    cameras.append(k);
  }
  d["cameras"] = cameras;
  py::dict hdd;
  hdd["present"] = scene.hdd.present;
  hdd["mass"] = scene.hdd.mass;
  hdd["com"] = Eigen::Vector3d(scene.hdd.com);
  hdd["tool_shape"] = optional_shape(scene.hdd.tool_shape);
  hdd["tool_pose"] = matrix(scene.hdd.tool_pose);
  hdd["initial_pose"] = matrix(scene.hdd.initial_pose);
  py::list markers;
  for (const auto& m : scene.hdd.markers) markers.append(Eigen::Vector3d(m));
  hdd["markers"] = markers;
  hdd["mocap_rate_hz"] = scene.hdd.mocap_rate_hz;
  d["hdd"] = hdd;
  if (scene.peg_hole.present) {
    py::dict h;
    h["pose"] = matrix(scene.peg_hole.pose);
    h["diameter"] = scene.peg_hole.diameter;
    h["depth"] = scene.peg_hole.depth;
    d["peg_hole"] = h;
  } else {
    d["peg_hole"] = py::none();
  }
  return d;
}

}  // namespace

PYBIND11_MODULE(_scene, m) {
  m.doc() = "sim_bridge's scene loader (sim_bridge/src/scene.hpp); use workcell.scene";
  py::register_exception<SceneError>(m, "SceneError", PyExc_ValueError);
  m.def(
      "load",
      [](const std::string& path) {
        Scene scene;
        {
          py::gil_scoped_release release;
          scene = load_scene(path);
        }
        return scene_data(scene);
      },
      py::arg("path"), "Reads and checks a scene file as sim_bridge does; plain data, SceneError on a bad file.");
  m.def(
      "cylinder_hole_contacts",
      [](double radius, double half_length, const Eigen::Matrix4d& cylinder_pose, double bore_radius, double depth,
         double outer_radius, double height, double reach, double chamfer) {
        Eigen::Isometry3d pose;
        pose.matrix() = cylinder_pose;
        std::vector<CylinderContact> contacts;
        cylinder_contacts(Cylinder(radius, half_length), pose, HoleBlock(bore_radius, depth, outer_radius, height, chamfer), reach,
                          contacts);
        py::list out;
        for (const CylinderContact& c : contacts) {
          py::dict d;
          d["distance"] = c.distance;
          d["point"] = c.on_cylinder;
          d["normal"] = c.normal;
          d["feature"] = c.feature;
          out.append(d);
        }
        return out;
      },
      py::arg("radius"), py::arg("half_length"), py::arg("cylinder_pose"), py::arg("bore_radius"), py::arg("depth"),
      py::arg("outer_radius"), py::arg("height"), py::arg("reach"), py::arg("chamfer") = 0.0,
      "The emulator's exact contacts of a cylinder (pose 4x4 in the hole block's frame, axis z) with a hole block "
      "(sim_bridge/src/cylinder_contact.hpp): dicts of distance (m, negative = overlap), point on the cylinder, "
      "normal pushing the cylinder, feature (0, 1 rims; 2 the bore's entrance edge; 3 the chamfer's top edge; 4 the outer edge).");
}

// Scene files: the shipped scenes hold what they claim, and every kind of mistake in a scene file
// is reported with its file, line and field.
#include "scene.hpp"

#include <gtest/gtest.h>

#include <algorithm>
#include <cmath>
#include <cstdlib>
#include <filesystem>
#include <fstream>
#include <map>
#include <set>
#include <string>
#include <vector>

namespace workcell::sim {
namespace {

namespace fs = std::filesystem;
constexpr double kPi = 3.14159265358979323846;

std::string shipped(const std::string& name) { return std::string(WORKCELL_SCENE_DIR) + "/" + name + ".yaml"; }

const SceneObject& object(const Scene& s, const std::string& name) {
  for (const auto& o : s.objects) {
    if (o.name == name) return o;
  }
  throw std::runtime_error("scene " + s.name + " has no object " + name);
}

const CameraSpec& camera(const Scene& s, const std::string& name) {
  for (const auto& c : s.cameras) {
    if (c.name == name) return c;
  }
  throw std::runtime_error("scene " + s.name + " has no camera " + name);
}

// World-frame bounds of an object (exact for boxes' corners, cylinders, capsules and meshes).
struct Bounds {
  Eigen::Vector3d lo, hi;
};
Bounds bounds(const SceneObject& o) {
  const Eigen::Matrix3d R = o.pose.linear();
  const Eigen::Vector3d c = o.pose.translation();
  const Shape& s = o.shape;
  Eigen::Vector3d half = Eigen::Vector3d::Zero();
  switch (s.kind) {
    case ShapeKind::kBox:
      half = R.cwiseAbs() * s.half_extents;
      break;
    case ShapeKind::kSphere:
      half.setConstant(s.radius);
      break;
    case ShapeKind::kCylinder:
    case ShapeKind::kCapsule: {
      const Eigen::Vector3d a = R.col(2);
      for (int i = 0; i < 3; ++i) {
        const double disc = s.kind == ShapeKind::kCylinder ? s.radius * std::sqrt(std::max(0.0, 1 - a[i] * a[i])) : s.radius;
        half[i] = s.half_length * std::abs(a[i]) + disc;
      }
      break;
    }
    case ShapeKind::kMesh: {
      Bounds b{Eigen::Vector3d::Constant(1e9), Eigen::Vector3d::Constant(-1e9)};
      for (const auto& v : s.mesh.vertices) {
        const Eigen::Vector3d w = o.pose * v.cast<double>();
        b.lo = b.lo.cwiseMin(w);
        b.hi = b.hi.cwiseMax(w);
      }
      return b;
    }
    case ShapeKind::kPlane:
      half.setConstant(1e9);
      break;
    case ShapeKind::kHole: {  // its frame at the top face's centre, the block below it
      const Eigen::Vector3d centre = o.pose * Eigen::Vector3d(0, 0, -0.5 * s.height);
      const Eigen::Vector3d h = R.cwiseAbs() * Eigen::Vector3d(s.outer_radius, s.outer_radius, 0.5 * s.height);
      return Bounds{centre - h, centre + h};
    }
  }
  return {c - half, c + half};
}

// Pinhole projection into a camera: pixel (u, v) and depth along the optical axis.
Eigen::Vector3d project(const CameraSpec& c, const Eigen::Vector3d& world) {
  const Eigen::Vector3d p = c.pose.inverse() * world;
  return {c.fx * p.x() / p.z() + c.cx, c.fy * p.y() / p.z() + c.cy, p.z()};
}
void expect_in_view(const CameraSpec& c, const Eigen::Vector3d& world, const std::string& what) {
  const Eigen::Vector3d uvz = project(c, world);
  EXPECT_GT(uvz.z(), c.min_range) << what;
  EXPECT_LT(uvz.z(), c.max_range) << what;
  EXPECT_GE(uvz.x(), 0.0) << what;
  EXPECT_LE(uvz.x(), c.width - 1.0) << what;
  EXPECT_GE(uvz.y(), 0.0) << what;
  EXPECT_LE(uvz.y(), c.height - 1.0) << what;
}

// ---------------------------------------------------------------------------------------------
// Shipped scenes

const std::vector<std::string> kShipped = {"empty_cell",     "cylinders_scenario_1", "cylinders_scenario_2",
                                           "cylinders_scenario_3", "peg_hole",      "peg_hole_loose", "grinding_plate",
                                           "kinect_obstacles", "grasping_table",  "demonstration",
                                           "kinect_human"};

TEST(ShippedScenes, EveryFileInTheFolderLoads) {
  std::set<std::string> found;
  for (const auto& entry : fs::directory_iterator(WORKCELL_SCENE_DIR)) {
    if (entry.path().extension() != ".yaml") continue;
    const std::string stem = entry.path().stem().string();
    found.insert(stem);
    Scene s;
    ASSERT_NO_THROW(s = load_scene(entry.path().string())) << stem;
    EXPECT_EQ(s.name, stem) << "the name field should match the file";
    EXPECT_FALSE(s.description.empty()) << stem;
    if (s.has_robot) {
      EXPECT_EQ(s.robot.initial_joints.size(), 6u) << stem;
      for (const std::string& f : {s.robot.urdf, s.robot.drivetrain, s.robot.collision}) {
        EXPECT_TRUE(fs::exists(f)) << stem << ": " << f;
      }
    }
  }
  for (const auto& name : kShipped) EXPECT_TRUE(found.count(name)) << name << ".yaml is missing";
}

TEST(ShippedScenes, MovableObjectsStartAtRestOnTheTableAndApart) {
  for (const auto& name : kShipped) {
    const Scene s = load_scene(shipped(name));
    std::vector<const SceneObject*> loose;
    for (const auto& o : s.objects) {
      if (o.movable) loose.push_back(&o);
    }
    for (const auto* o : loose) {
      EXPECT_NEAR(bounds(*o).lo.z(), 0.0, 1e-6) << name << ": " << o->name << " must rest on the table top";
      EXPECT_GT(o->mass, 0.0) << o->name;
    }
    for (size_t i = 0; i < loose.size(); ++i) {
      for (size_t j = i + 1; j < loose.size(); ++j) {
        const Bounds a = bounds(*loose[i]), b = bounds(*loose[j]);
        const bool apart = (a.hi.array() < b.lo.array()).any() || (b.hi.array() < a.lo.array()).any();
        EXPECT_TRUE(apart) << name << ": " << loose[i]->name << " overlaps " << loose[j]->name;
      }
    }
  }
}

TEST(ShippedScenes, EmptyCellHasTheRobotOnATableAndNothingElse) {
  const Scene s = load_scene(shipped("empty_cell"));
  EXPECT_TRUE(s.has_robot);
  ASSERT_EQ(s.objects.size(), 1u);
  const SceneObject& table = object(s, "table");
  EXPECT_NEAR(bounds(table).hi.z(), 0.0, 1e-12) << "the table top is base_link's z = 0";
  EXPECT_FALSE(table.movable);
  EXPECT_TRUE(s.cameras.empty());
  EXPECT_FALSE(s.human.present);
  EXPECT_FALSE(s.hdd.present);
  EXPECT_TRUE(s.gripper.present);
  EXPECT_DOUBLE_EQ(s.gripper.max_width, 0.048);
  EXPECT_NEAR(s.robot.initial_joints[4], -kPi / 2, 1e-6);
  EXPECT_TRUE(s.robot.base_pose.isApprox(Eigen::Isometry3d::Identity()));
}

// Thesis Table 4.1, mm, in FANUC's world frame (origin at joint-2 height, 330 mm above base_link).
struct Scenario {
  const char* file;
  Eigen::Vector3d end_a_mm, end_b_mm;
};
constexpr double kFanucWorldHeight = 0.330;

TEST(ShippedScenes, CylinderScenariosMatchThesisTable41) {
  const std::vector<Scenario> scenarios = {
      {"cylinders_scenario_1", {480, -500, 13}, {480, 500, 13}},
      {"cylinders_scenario_2", {710, -500, 546}, {710, 500, 546}},
      {"cylinders_scenario_3", {230, 430, -330}, {230, 430, 670}},
  };
  for (const auto& sc : scenarios) {
    const Scene s = load_scene(shipped(sc.file));
    const SceneObject& cyl = object(s, "cylinder");
    ASSERT_EQ(cyl.shape.kind, ShapeKind::kCylinder) << sc.file;
    EXPECT_NEAR(2 * cyl.shape.radius, 0.070, 1e-12) << sc.file;
    EXPECT_TRUE(cyl.obstacle) << sc.file << ": the experiment used known geometry";
    EXPECT_FALSE(cyl.movable);
    const Eigen::Vector3d shift(0, 0, kFanucWorldHeight);
    const Eigen::Vector3d a = sc.end_a_mm / 1000 + shift, b = sc.end_b_mm / 1000 + shift;
    const Eigen::Vector3d axis = cyl.pose.linear().col(2);
    const Eigen::Vector3d c = cyl.pose.translation();
    const Eigen::Vector3d e1 = c - cyl.shape.half_length * axis, e2 = c + cyl.shape.half_length * axis;
    // The end faces' centres, in either order.
    const bool same = (e1 - a).norm() < 1e-6 && (e2 - b).norm() < 1e-6;
    const bool swapped = (e1 - b).norm() < 1e-6 && (e2 - a).norm() < 1e-6;
    EXPECT_TRUE(same || swapped) << sc.file << ": ends " << e1.transpose() << " / " << e2.transpose();
    EXPECT_GE(bounds(cyl).lo.z(), -1e-9) << sc.file << ": the cylinder must not sink into the table";
    EXPECT_TRUE(s.cameras.empty());
  }
  // Scenario I in numbers, the case most easily got wrong: a bar along y at 343 mm.
  const SceneObject& bar = object(load_scene(shipped("cylinders_scenario_1")), "cylinder");
  EXPECT_TRUE(bar.pose.translation().isApprox(Eigen::Vector3d(0.48, 0.0, 0.343), 1e-9));
  EXPECT_NEAR(std::abs(bar.pose.linear().col(2).y()), 1.0, 1e-9);
  EXPECT_DOUBLE_EQ(bar.shape.half_length, 0.5);
}

const Eigen::Vector2d kHoleAxis(0.45, 0.0);

// The hole block of a peg-hole scene: where it is, against the task's hole on SIM_TRUTH.
void expect_hole_block(const Scene& s, double clearance) {
  ASSERT_TRUE(s.peg_hole.present);
  const Shape& peg = *s.payload.shape;
  const SceneObject* block = nullptr;
  for (const auto& o : s.objects)
    if (o.shape.kind == ShapeKind::kHole) block = &o;
  ASSERT_NE(block, nullptr) << s.name;
  EXPECT_FALSE(block->movable);
  EXPECT_GE(block->friction, 0.4) << "aluminium";
  EXPECT_LE(block->friction, 0.6) << "aluminium";
  EXPECT_TRUE(block->pose.isApprox(s.peg_hole.pose, 1e-12)) << "the block's frame is the task's entrance";
  EXPECT_TRUE(block->pose.translation().head<2>().isApprox(kHoleAxis, 1e-12));
  EXPECT_NEAR(2 * block->shape.radius, s.peg_hole.diameter, 1e-12);
  EXPECT_NEAR(block->shape.depth, s.peg_hole.depth, 1e-12);
  EXPECT_NEAR(2 * (block->shape.radius - peg.radius), clearance, 1e-9) << "the clearance stated in the scene";
  // Depth: the entrance at 40 mm, the bottom at 5 mm, the block standing on the table.
  EXPECT_NEAR(block->pose.translation().z(), 0.040, 1e-12);
  EXPECT_NEAR(bounds(*block).lo.z(), 0.0, 1e-12);
  EXPECT_NEAR(block->pose.translation().z() - block->shape.depth, 0.005, 1e-12);
}

TEST(ShippedScenes, PegHoleHasTheThesisPegInTheThesisFit) {
  const Scene s = load_scene(shipped("peg_hole"));
  ASSERT_TRUE(s.payload.shape.has_value());
  const Shape& peg = *s.payload.shape;
  ASSERT_EQ(peg.kind, ShapeKind::kCylinder);
  // h7 peg: 25.400 +0 / -0.030 mm.
  const double d = 2 * peg.radius;
  EXPECT_GE(d, 0.025370 - 1e-9);
  EXPECT_LE(d, 0.025400 + 1e-9);
  // Aluminium: 2700 kg/m^3; a uniform solid cylinder's com and inertia.
  const double m = s.payload.mass;
  EXPECT_NEAR(m, 2700 * kPi * peg.radius * peg.radius * 2 * peg.half_length, 0.01 * m);
  EXPECT_TRUE(s.payload.com.isApprox(s.payload.shape_pose.translation()));
  EXPECT_NEAR(s.payload.inertia(2, 2), 0.5 * m * peg.radius * peg.radius, 1e-12);
  EXPECT_NEAR(s.payload.inertia(0, 0), m * (3 * peg.radius * peg.radius + 4 * peg.half_length * peg.half_length) / 12,
              1e-12);
  // The tip (tcp +z end) reaches out of the gripper; the gripped end stays near the fingertips.
  EXPECT_GT(s.payload.shape_pose.translation().z() + peg.half_length, 0.05);

  // H7/h7: the hole at 25.400 +0.003 / -0 mm, 0 to 0.033 mm of play.
  expect_hole_block(s, 0.000030);
  const Scene loose = load_scene(shipped("peg_hole_loose"));
  EXPECT_NEAR(loose.payload.shape->radius, peg.radius, 1e-12) << "the same peg";
  expect_hole_block(loose, 0.000515);
}

TEST(ShippedScenes, GrindingPlateHasAPlateAndAPadTool) {
  const Scene s = load_scene(shipped("grinding_plate"));
  const SceneObject& plate = object(s, "plate");
  EXPECT_FALSE(plate.movable);
  EXPECT_NEAR(bounds(plate).lo.z(), 0.0, 1e-9);
  EXPECT_NEAR(bounds(plate).hi.z(), 0.010, 1e-9);
  ASSERT_TRUE(s.payload.shape.has_value());
  EXPECT_EQ(s.payload.shape->kind, ShapeKind::kCylinder);
  EXPECT_GT(s.payload.mass, 0.0);
  // The pad's face, in the tcp frame, is beyond the fingertips.
  EXPECT_NEAR(s.payload.shape_pose.translation().z() + s.payload.shape->half_length, 0.035, 1e-12);
  // Both press regions (documented in the file) lie on the plate's top face.
  for (const Eigen::Vector2d& region : {Eigen::Vector2d(0.425, -0.05), Eigen::Vector2d(0.575, 0.05)}) {
    EXPECT_TRUE((region.array() > bounds(plate).lo.head<2>().array()).all());
    EXPECT_TRUE((region.array() < bounds(plate).hi.head<2>().array()).all());
  }
}

TEST(ShippedScenes, KinectObstaclesAreColouredUnknownAndInView) {
  const Scene s = load_scene(shipped("kinect_obstacles"));
  const SceneObject& pink = object(s, "pink_obstacle");
  const SceneObject& black = object(s, "black_obstacle");
  EXPECT_TRUE(pink.color.isApprox(Eigen::Vector3f(1.0f, 0.41f, 0.71f)));
  EXPECT_TRUE(black.color.isApprox(Eigen::Vector3f(0.05f, 0.05f, 0.05f)));
  for (const auto* o : {&pink, &black}) {
    EXPECT_FALSE(o->movable) << o->name;
    EXPECT_FALSE(o->obstacle) << o->name << ": perception must find it";
    EXPECT_NEAR(bounds(*o).lo.z(), 0.0, 1e-9) << o->name << " stands on the table";
  }
  const CameraSpec& k = camera(s, "KINECT");
  EXPECT_EQ(k.kind, CameraSpec::Kind::kKinect);
  EXPECT_EQ(k.width, 320);
  EXPECT_EQ(k.height, 240);
  const double f = 160.0 / std::tan(57.0 / 2 * kPi / 180);
  EXPECT_NEAR(k.fx, f, 1e-9);
  EXPECT_NEAR(k.fy, f, 1e-9);
  EXPECT_DOUBLE_EQ(k.cx, 159.5);
  EXPECT_DOUBLE_EQ(k.cy, 119.5);
  // Every corner of both obstacles' bounds, and the arm from its foot to its top at home.
  for (const auto* o : {&pink, &black}) {
    const Bounds b = bounds(*o);
    for (int i = 0; i < 8; ++i) {
      const Eigen::Vector3d corner((i & 1) ? b.hi.x() : b.lo.x(), (i & 2) ? b.hi.y() : b.lo.y(),
                                   (i & 4) ? b.hi.z() : b.lo.z());
      expect_in_view(k, corner, o->name + " corner " + std::to_string(i));
    }
  }
  for (const Eigen::Vector3d& p : {Eigen::Vector3d(0, 0, 0), Eigen::Vector3d(0.05, 0, 0.33),
                                   Eigen::Vector3d(0.05, 0, 0.77), Eigen::Vector3d(0.47, 0, 0.87),
                                   Eigen::Vector3d(0.47, 0, 0.56)}) {
    expect_in_view(k, p, "robot point");
  }
}

// Checks that the mesh is closed and wound counter-clockwise seen from outside; returns its volume.
double closed_mesh_volume(const TriangleMesh& mesh) {
  std::map<std::pair<int, int>, int> directed;
  double six_v = 0;
  for (const auto& t : mesh.triangles) {
    for (int e = 0; e < 3; ++e) ++directed[{t[e], t[(e + 1) % 3]}];
    const Eigen::Vector3d a = mesh.vertices[t[0]].cast<double>(), b = mesh.vertices[t[1]].cast<double>(),
                          c = mesh.vertices[t[2]].cast<double>();
    six_v += a.dot(b.cross(c));
  }
  for (const auto& [edge, count] : directed) {
    EXPECT_EQ(count, 1) << "edge " << edge.first << "-" << edge.second << " used twice the same way";
    const auto back = directed.find({edge.second, edge.first});
    EXPECT_TRUE(back != directed.end() && back->second == 1) << "open edge " << edge.first << "-" << edge.second;
  }
  return six_v / 6;
}

TEST(ShippedScenes, GraspingTableHasGraspableObjectsAMeshCupAndTwoCameras) {
  const Scene s = load_scene(shipped("grasping_table"));
  int movable = 0;
  std::set<ShapeKind> kinds;
  for (const auto& o : s.objects) {
    if (!o.movable) continue;
    ++movable;
    kinds.insert(o.shape.kind);
    // Some horizontal width of every object fits between the open fingers.
    const Bounds b = bounds(o);
    const double narrow = o.shape.kind == ShapeKind::kBox
                              ? 2 * std::min(o.shape.half_extents.x(), o.shape.half_extents.y())
                              : std::min(b.hi.x() - b.lo.x(), b.hi.y() - b.lo.y());
    EXPECT_LT(narrow, s.gripper.max_width - 0.005) << o.name;
  }
  EXPECT_GE(movable, 5);
  for (ShapeKind k : {ShapeKind::kBox, ShapeKind::kCylinder, ShapeKind::kMesh}) EXPECT_TRUE(kinds.count(k));

  const SceneObject& cup = object(s, "cup");
  ASSERT_EQ(cup.shape.kind, ShapeKind::kMesh);
  EXPECT_EQ(fs::path(cup.shape.mesh_file).filename().string(), "cup.obj");
  EXPECT_TRUE(fs::exists(cup.shape.mesh_file));
  // Outer Ø40 x 50 minus inner Ø35 x 46, as 24-gons.
  const double polygon = 24 / (2 * kPi) * std::sin(2 * kPi / 24);
  const double expected = polygon * kPi * (0.020 * 0.020 * 0.050 - 0.0175 * 0.0175 * 0.046);
  EXPECT_NEAR(closed_mesh_volume(cup.shape.mesh), expected, 1e-3 * expected);

  const CameraSpec& kinect = camera(s, "KINECT");
  const CameraSpec& stereo = camera(s, "STEREO");
  EXPECT_EQ(stereo.kind, CameraSpec::Kind::kStereo);
  EXPECT_DOUBLE_EQ(stereo.rate_hz, 10.0);
  EXPECT_GT(stereo.width, kinect.width);
  EXPECT_GT(stereo.height, kinect.height);
  EXPECT_LT(stereo.noise_a, kinect.noise_a);
  EXPECT_LT(stereo.noise_b, kinect.noise_b);
  for (const auto& o : s.objects) {
    if (!o.movable) continue;
    expect_in_view(kinect, o.pose.translation(), "KINECT sees " + o.name);
    expect_in_view(stereo, o.pose.translation(), "STEREO sees " + o.name);
  }
}

TEST(ShippedScenes, DemonstrationHasTheDeviceWithThePegOverTheSameHoleAndNoRobot) {
  const Scene s = load_scene(shipped("demonstration"));
  const Scene robot_side = load_scene(shipped("peg_hole"));
  EXPECT_FALSE(s.has_robot);
  EXPECT_FALSE(s.gripper.present);
  ASSERT_TRUE(s.hdd.present);
  EXPECT_GE(s.hdd.markers.size(), 3u);
  EXPECT_DOUBLE_EQ(s.hdd.mocap_rate_hz, 960.0);
  ASSERT_TRUE(s.hdd.tool_shape.has_value());
  EXPECT_EQ(s.hdd.tool_shape->kind, ShapeKind::kCylinder);
  EXPECT_DOUBLE_EQ(s.hdd.tool_shape->radius, robot_side.payload.shape->radius);
  EXPECT_DOUBLE_EQ(s.hdd.tool_shape->half_length, robot_side.payload.shape->half_length);
  // The tool sits on the device as the peg on the robot: the URDF puts the tcp 0.150 m beyond the
  // ft_sensor frame (0.1657 - 0.0157), with the same axes.
  EXPECT_NEAR(s.hdd.tool_pose.translation().z(), 0.150 + robot_side.payload.shape_pose.translation().z(), 1e-12);
  EXPECT_TRUE(s.hdd.tool_pose.linear().isApprox(robot_side.payload.shape_pose.linear()));
  // The same block in the same place.
  const SceneObject& block = object(s, "hole_block");
  const SceneObject& robot_block = object(robot_side, "hole_block");
  EXPECT_TRUE(block.pose.isApprox(robot_block.pose, 1e-12));
  for (const auto& [a, b] : {std::pair{block.shape.radius, robot_block.shape.radius}, {block.shape.depth, robot_block.shape.depth},
                             {block.shape.outer_radius, robot_block.shape.outer_radius}, {block.shape.height, robot_block.shape.height}})
    EXPECT_DOUBLE_EQ(a, b);
  // The peg starts upright over the hole, its tip above the entrance.
  const Eigen::Isometry3d tool = s.hdd.initial_pose * s.hdd.tool_pose;
  const Eigen::Vector3d tip = tool * Eigen::Vector3d(0, 0, s.hdd.tool_shape->half_length);
  EXPECT_NEAR(tool.linear().col(2).z(), -1.0, 1e-6) << "tool z points down";
  EXPECT_NEAR((tip.head<2>() - kHoleAxis).norm(), 0.0, 1e-6);
  EXPECT_GT(tip.z(), 0.040);
  EXPECT_LT(tip.z(), 0.150);
}

TEST(ShippedScenes, KinectHumanStandsBesideTheRobotInView) {
  const Scene s = load_scene(shipped("kinect_human"));
  ASSERT_TRUE(s.human.present);
  EXPECT_EQ(s.human.motion, "wave");
  EXPECT_DOUBLE_EQ(s.human.latency, 0.1);
  const SceneObject& floor = object(s, "floor");
  EXPECT_EQ(floor.shape.kind, ShapeKind::kPlane);
  EXPECT_NEAR(s.human.position.z(), floor.pose.translation().z(), 1e-12) << "standing on the floor";
  const Bounds table = bounds(object(s, "table"));
  EXPECT_LT(s.human.position.y(), table.lo.y()) << "beside the table, not in it";
  const CameraSpec& k = camera(s, "KINECT");
  // Feet, hips, head (a 1.75 m person) and the robot's base and top.
  for (double h : {0.0, 0.9, 1.75}) expect_in_view(k, s.human.position + Eigen::Vector3d(0, 0, h), "human");
  expect_in_view(k, Eigen::Vector3d(0, 0, 0), "robot base");
  expect_in_view(k, Eigen::Vector3d(0.47, 0, 0.87), "robot top");
  // The Kinect's skeleton tracker works from 0.8 to 4 m.
  const double range = project(k, s.human.position + Eigen::Vector3d(0, 0, 0.9)).z();
  EXPECT_GT(range, 0.8);
  EXPECT_LT(range, 4.0);
}

// ---------------------------------------------------------------------------------------------
// The loader on hand-written files

class SceneFile : public ::testing::Test {
 protected:
  void SetUp() override {
    const auto* info = ::testing::UnitTest::GetInstance()->current_test_info();
    dir_ = fs::path(::testing::TempDir()) / (std::string("scene_test_") + info->name());
    fs::remove_all(dir_);
    fs::create_directories(dir_);
  }
  void TearDown() override { fs::remove_all(dir_); }

  std::string write(const std::string& name, const std::vector<std::string>& lines) const {
    const std::string path = (dir_ / name).string();
    std::ofstream out(path);
    for (const auto& l : lines) out << l << "\n";
    return path;
  }
  // A scene of the given lines after "name: t" and "robot: none" (so the first given line is 3).
  std::string scene(const std::vector<std::string>& lines) const {
    std::vector<std::string> all = {"name: t", "robot: none"};
    all.insert(all.end(), lines.begin(), lines.end());
    return write("t.yaml", all);
  }
  // The load fails with "path:line: field 'field': ...what...".
  static void expect_error(const std::string& path, int line, const std::string& field, const std::string& what) {
    try {
      load_scene(path);
      ADD_FAILURE() << "no error for field " << field;
    } catch (const SceneError& e) {
      const std::string msg = e.what();
      const std::string head = path + ":" + std::to_string(line) + ": field '" + field + "': ";
      EXPECT_EQ(msg.rfind(head, 0), 0u) << "got: " << msg << "\nwanted it to start with: " << head;
      EXPECT_NE(msg.find(what), std::string::npos) << "got: " << msg << "\nwanted: " << what;
    }
  }
  static std::string error_of(const std::string& path) {
    try {
      load_scene(path);
    } catch (const SceneError& e) {
      return e.what();
    }
    return "";
  }

  fs::path dir_;
};

TEST_F(SceneFile, MissingFile) {
  const std::string path = (dir_ / "nowhere.yaml").string();
  EXPECT_EQ(error_of(path), path + ": cannot open the scene file");
}

TEST_F(SceneFile, MalformedYamlGivesTheLineOfTheParseError) {
  const std::string path = scene({"objects:", "  - name: a", "   shape: 3"});
  const std::string msg = error_of(path);
  EXPECT_EQ(msg.rfind(path + ":5: malformed YAML", 0), 0u) << msg;
}

TEST_F(SceneFile, TopLevelMustBeAMapping) {
  const std::string path = write("t.yaml", {"- 1", "- 2"});
  EXPECT_EQ(error_of(path).rfind(path + ": the top level must be a mapping", 0), 0u) << error_of(path);
}

TEST_F(SceneFile, UnknownFieldsAreErrors) {
  expect_error(scene({"objects:", "  - name: a", "    shape: {sphere: {radius: 0.1}}", "    colour: [1, 0, 0]"}), 6,
               "objects[0].colour", "unknown field");
  expect_error(scene({"phyiscs: {time_step: 0.001}"}), 3, "phyiscs", "unknown field");
  expect_error(scene({"objects:", "  - name: a", "    shape: {sphere: {radius: 0.1}}", "    pose: {pos: [0, 0, 1]}"}),
               6, "objects[0].pose.pos", "unknown field");
}

// Every kind of section refuses a misspelt key with its file, line and dotted field: a typo never
// keeps a default without a word.
TEST_F(SceneFile, AMisspeltKeyIsRefusedInEverySection) {
  const std::string robot = "robot: {initial_joints: [0, 0, 0, 0, 0, 0]";
  const std::string sphere = "shape: {sphere: {radius: 0.1}}";
  struct Case {
    std::vector<std::string> lines;  // the whole file
    int line;
    std::string field;
  };
  const std::vector<Case> cases = {
      {{"name: t", "robot: none", "watchdog_cycle: 4"}, 3, "watchdog_cycle"},
      {{"name: t", "robot: none", "amplifier: {overspeed: 1.2}"}, 3, "amplifier.overspeed"},
      {{"name: t", robot + ", intial_joints: [0, 0, 0, 0, 0, 0]}"}, 2, "robot.intial_joints"},
      {{"name: t", robot + ", base_pose: {position: [0, 0, 0], ryp: [0, 0, 0]}}"}, 2, "robot.base_pose.ryp"},
      {{"name: t", robot + "}", "ft_sensor: {noise_froce: 0.1}"}, 3, "ft_sensor.noise_froce"},
      {{"name: t", robot + "}", "gripper: {max_widht: 0.04}"}, 3, "gripper.max_widht"},
      {{"name: t", robot + "}", "payload: {mass: 0.1, come: [0, 0, 0]}"}, 3, "payload.come"},
      {{"name: t", robot + "}", "payload: {mass: 0.1, shape: {cylinder: {radius: 0.01, length: 0.1, lenght: 1}}}"}, 3,
       "payload.shape.cylinder.lenght"},
      {{"name: t", "robot: none", "physics: {substep: 2}"}, 3, "physics.substep"},
      {{"name: t", "robot: none", "objects:", "  - {name: a, " + sphere + ", frition: 0.2}"}, 4, "objects[0].frition"},
      {{"name: t", "robot: none", "objects:", "  - {name: a, shape: {box: {size: [1, 1, 1], sise: 1}}}"}, 4,
       "objects[0].shape.box.sise"},
      {{"name: t", "robot: none", "objects:", "  - {name: a, shape: {mesh: {file: x.obj, scael: 2}}}"}, 4,
       "objects[0].shape.mesh.scael"},
      {{"name: t", "robot: none", "cameras:", "  - {name: CAM, pose: {position: [1, 0, 0], look_at: [0, 0, 0]}, rate: 5}"}, 4,
       "cameras[0].rate"},
      {{"name: t", "robot: none", "cameras:", "  - {name: CAM, kind: kinect, pose: {position: [1, 0, 0], look_at: [0, 0, 0]}}",
        "human: {position: [1, 1, 0], motoin: wave}"},
       5, "human.motoin"},
      {{"name: t", "robot: none", "hdd: {markers: [[0, 0, 0], [1, 0, 0], [0, 1, 0]], mocap_rate: 100}"}, 3, "hdd.mocap_rate"},
      {{"name: t", "robot: none", "peg_hole: {pose: {position: [0, 0, 0]}, diameter: 0.02, depth: 0.03, dept: 0.03}"}, 3,
       "peg_hole.dept"},
  };
  for (const Case& c : cases) expect_error(write("t.yaml", c.lines), c.line, c.field, "unknown field");
}

TEST_F(SceneFile, PegHoleIsTheTasksHole) {
  const Scene s = load_scene(scene({"peg_hole: {pose: {position: [0.45, 0, 0.04]}, diameter: 0.025, depth: 0.035}"}));
  ASSERT_TRUE(s.peg_hole.present);
  EXPECT_TRUE(s.peg_hole.pose.translation().isApprox(Eigen::Vector3d(0.45, 0, 0.04)));
  EXPECT_DOUBLE_EQ(s.peg_hole.diameter, 0.025);
  EXPECT_DOUBLE_EQ(s.peg_hole.depth, 0.035);
  EXPECT_FALSE(load_scene(scene({})).peg_hole.present);
  expect_error(scene({"peg_hole: {pose: {position: [0, 0, 0]}, diameter: 0, depth: 0.03}"}), 3, "peg_hole.diameter",
               "must be positive");
  expect_error(scene({"peg_hole: {diameter: 0.02, depth: 0.03}"}), 3, "peg_hole.pose", "missing");
}

TEST_F(SceneFile, AmplifierLevelsAreReadOrDefault) {
  const Scene defaults = load_scene(scene({}));
  EXPECT_EQ(defaults.amplifier.overspeed_margin, AmplifierSpec{}.overspeed_margin);
  EXPECT_EQ(defaults.amplifier.following_error, AmplifierSpec{}.following_error);
  EXPECT_EQ(defaults.amplifier.overcurrent_cycles, AmplifierSpec{}.overcurrent_cycles);
  const Scene s = load_scene(scene({"amplifier:", "  overspeed_margin: 1.3", "  following_error: 0.1", "  overcurrent_cycles: 20"}));
  EXPECT_EQ(s.amplifier.overspeed_margin, 1.3);
  EXPECT_EQ(s.amplifier.following_error, 0.1);
  EXPECT_EQ(s.amplifier.overcurrent_cycles, 20);
}

TEST_F(SceneFile, RepeatedKeysAreErrors) {
  expect_error(scene({"objects:", "  - name: a", "    shape: {sphere: {radius: 0.1}}", "    friction: 0.2",
                      "    friction: 0.3"}),
               7, "objects[0].friction", "appears twice");
}

TEST_F(SceneFile, MissingRequiredFieldsNameTheirMapping) {
  expect_error(scene({"objects:", "  - name: a", "    friction: 0.2"}), 4, "objects[0].shape", "missing");
  expect_error(write("t.yaml", {"name: t", "objects: []"}), 1, "robot", "missing");
  expect_error(scene({"objects:", "  - {name: a, shape: {box: {size: [1, 1, 1]}}, movable: true}"}), 4,
               "objects[0].mass", "missing");
}

TEST_F(SceneFile, WrongTypes) {
  expect_error(scene({"objects:", "  - name: a", "    shape: {sphere: {radius: abc}}"}), 5,
               "objects[0].shape.sphere.radius", "must be a number, got 'abc'");
  expect_error(scene({"objects:", "  - name: a", "    shape: {sphere: {radius: 0.1}}", "    movable: maybe"}), 6,
               "objects[0].movable", "must be true or false");
  expect_error(scene({"objects: {a: 1}"}), 3, "objects", "must be a list");
  expect_error(scene({"physics:", "  substeps: 2.5"}), 4, "physics.substeps", "must be an integer");
  expect_error(scene({"objects:", "  - name: a", "    shape: {sphere: {radius: 0.1}}", "    color: [1, 0]"}), 6,
               "objects[0].color", "list of 3 numbers, got 2 entries");
}

TEST_F(SceneFile, NotANumberIsRefused) {
  expect_error(scene({"objects:", "  - name: a", "    shape: {sphere: {radius: 0.1}}", "    movable: true",
                      "    mass: .nan"}),
               7, "objects[0].mass", "must be finite");
  expect_error(scene({"physics: {gravity: [0, 0, .inf]}"}), 3, "physics.gravity[2]", "must be finite");
}

TEST_F(SceneFile, RangesAreChecked) {
  expect_error(scene({"objects:", "  - name: a", "    shape:", "      box: {half_extents: [0.1, -0.2, 0.1]}"}), 6,
               "objects[0].shape.box.half_extents[1]", "must be positive, got -0.2");
  expect_error(scene({"objects:", "  - {name: a, shape: {sphere: {radius: 0}}}"}), 4,
               "objects[0].shape.sphere.radius", "must be positive");
  expect_error(scene({"objects:", "  - {name: a, shape: {sphere: {radius: 1}}, friction: -0.1}"}), 4,
               "objects[0].friction", "must not be negative");
  expect_error(scene({"objects:", "  - {name: a, shape: {sphere: {radius: 1}}, restitution: 1.5}"}), 4,
               "objects[0].restitution", "must be in [0, 1]");
  expect_error(scene({"objects:", "  - {name: a, shape: {sphere: {radius: 1}}, color: [0.5, 2, 0]}"}), 4,
               "objects[0].color[1]", "must be in [0, 1]");
  expect_error(scene({"objects:", "  - {name: a, shape: {sphere: {radius: 1}}, mass: 2}"}), 4, "objects[0].mass",
               "movable objects only");
  expect_error(scene({"objects:", "  - {name: a, shape: {plane: {}}, movable: true, mass: 1}"}), 4,
               "objects[0].movable", "plane");
  expect_error(scene({"physics: {contact_erp: 1.2}"}), 3, "physics.contact_erp", "must be in [0, 1]");
  expect_error(scene({"watchdog_cycles: 0"}), 3, "watchdog_cycles", "integer in [1, 1000]");
  expect_error(scene({"amplifier: {overspeed_margin: 0.9}"}), 3, "amplifier.overspeed_margin", "must be in [1, 3]");
  expect_error(scene({"amplifier: {following_error: 0}"}), 3, "amplifier.following_error", "must be in");
  expect_error(scene({"amplifier: {overcurrent_cycles: 0}"}), 3, "amplifier.overcurrent_cycles", "integer in [1, 1000000]");
}

TEST_F(SceneFile, AHoleBlockIsStaticAndHasABottomAndAWall) {
  const auto hole = [&](const std::string& fields, const std::string& extra = "") {
    return scene({"objects:", "  - name: h", "    shape: {hole: {" + fields + "}}" + extra});
  };
  const Scene ok = load_scene(hole("diameter: 0.0254, depth: 0.035, outer_diameter: 0.066, height: 0.040"));
  ASSERT_EQ(ok.objects[0].shape.kind, ShapeKind::kHole);
  EXPECT_DOUBLE_EQ(ok.objects[0].shape.radius, 0.0127);
  EXPECT_DOUBLE_EQ(ok.objects[0].shape.outer_radius, 0.033);
  expect_error(hole("diameter: 0.0254, depth: 0.035, outer_diameter: 0.02, height: 0.040"), 5,
               "objects[0].shape.hole.outer_diameter", "must exceed the diameter");
  expect_error(hole("diameter: 0.0254, depth: 0.045, outer_diameter: 0.066, height: 0.040"), 5,
               "objects[0].shape.hole.height", "must exceed the depth");
  expect_error(hole("diameter: 0.0254, depth: 0.035, outer_diameter: 0.066"), 5, "objects[0].shape.hole.height", "missing");
  expect_error(scene({"objects:", "  - name: h", "    shape: {hole: {diameter: 0.0254, depth: 0.035, outer_diameter: 0.066, height: 0.040}}",
                      "    movable: true", "    mass: 1"}),
               6, "objects[0].movable", "cannot be movable");
}

TEST_F(SceneFile, InitialJointsNeedSixValues) {
  const std::string path =
      write("t.yaml", {"name: t", "robot:", "  initial_joints: [0, 0, 0, 0, 0]", "objects: []"});
  expect_error(path, 3, "robot.initial_joints", "list of 6 numbers, got 5 entries");
  expect_error(write("t.yaml", {"name: t", "robot:", "  tool_frame: tcp"}), 3, "robot.initial_joints", "missing");
}

TEST_F(SceneFile, UnknownShapeAndAmbiguousShapes) {
  expect_error(scene({"objects:", "  - name: a", "    shape: {cone: {radius: 0.1}}"}), 5, "objects[0].shape",
               "unknown shape 'cone'");
  expect_error(scene({"objects:", "  - name: a", "    shape: {sphere: {radius: 0.1}, box: {size: [1, 1, 1]}}"}), 5,
               "objects[0].shape", "exactly one kind");
  expect_error(scene({"objects:", "  - name: a", "    shape: {box: {size: [1, 1, 1], half_extents: [1, 1, 1]}}"}), 5,
               "objects[0].shape.box", "exactly one of half_extents and size");
  expect_error(scene({"objects:", "  - name: a", "    shape: {cylinder: {radius: 0.1}}"}), 5,
               "objects[0].shape.cylinder", "exactly one of half_length and length");
}

TEST_F(SceneFile, DuplicateNames) {
  expect_error(scene({"objects:", "  - {name: a, shape: {sphere: {radius: 1}}}", "  - {name: b, shape: {sphere: {radius: 1}}}",
                      "  - {name: a, shape: {sphere: {radius: 1}}}"}),
               6, "objects[2].name", "duplicate name 'a' (also objects[0])");
  expect_error(scene({"cameras:", "  - {name: CAM, pose: {position: [1, 0, 0], look_at: [0, 0, 0]}}",
                      "  - {name: CAM, pose: {position: [2, 0, 0], look_at: [0, 0, 0]}}"}),
               5, "cameras[1].name", "duplicate name 'CAM'");
}

TEST_F(SceneFile, ShapesAndSizesAreReadInTheirUnits) {
  const Scene s = load_scene(scene({"objects:", "  - {name: b, shape: {box: {size: [0.2, 0.4, 0.6]}}}",
                                    "  - {name: c, shape: {capsule: {radius: 0.01, length: 0.08}}}",
                                    "  - {name: p, shape: {plane: }}", "  - {name: q, shape: {plane: {}}}"}));
  EXPECT_TRUE(object(s, "b").shape.half_extents.isApprox(Eigen::Vector3d(0.1, 0.2, 0.3)));
  EXPECT_EQ(object(s, "c").shape.kind, ShapeKind::kCapsule);
  EXPECT_DOUBLE_EQ(object(s, "c").shape.half_length, 0.04);
  EXPECT_EQ(object(s, "p").shape.kind, ShapeKind::kPlane);
  EXPECT_EQ(object(s, "q").shape.kind, ShapeKind::kPlane);
}

TEST_F(SceneFile, PosesUseTheUrdfRpyConvention) {
  const Scene s = load_scene(scene({"objects:",
                                    "  - {name: a, shape: {sphere: {radius: 1}}, pose: {position: [1, 2, 3], rpy: [0.1, 0.2, 0.3]}}",
                                    "  - {name: b, shape: {sphere: {radius: 1}}, pose: {rpy_deg: [0, 0, 90]}}"}));
  const Eigen::Matrix3d expected = (Eigen::AngleAxisd(0.3, Eigen::Vector3d::UnitZ()) *
                                    Eigen::AngleAxisd(0.2, Eigen::Vector3d::UnitY()) *
                                    Eigen::AngleAxisd(0.1, Eigen::Vector3d::UnitX()))
                                       .toRotationMatrix();
  EXPECT_TRUE(object(s, "a").pose.linear().isApprox(expected, 1e-12));
  EXPECT_TRUE(object(s, "a").pose.translation().isApprox(Eigen::Vector3d(1, 2, 3)));
  // 90 degrees about z takes x to y.
  EXPECT_TRUE((object(s, "b").pose.linear() * Eigen::Vector3d::UnitX()).isApprox(Eigen::Vector3d::UnitY(), 1e-12));
  expect_error(scene({"objects:", "  - {name: a, shape: {sphere: {radius: 1}}, pose: {rpy: [0, 0, 0], rpy_deg: [0, 0, 0]}}"}),
               4, "objects[0].pose", "give one of rpy, rpy_deg");
  expect_error(scene({"objects:", "  - {name: a, shape: {sphere: {radius: 1}}, pose: {look_at: [0, 0, 0]}}"}), 4,
               "objects[0].pose.look_at", "unknown field");
}

TEST_F(SceneFile, CameraLookAtGivesAnOpticalFrame) {
  const Scene s = load_scene(scene({"cameras:", "  - name: CAM", "    pose: {position: [2, 1, 1.5], look_at: [0, 0, 0.5]}"}));
  const Eigen::Isometry3d& T = s.cameras[0].pose;
  const Eigen::Vector3d forward = (Eigen::Vector3d(0, 0, 0.5) - Eigen::Vector3d(2, 1, 1.5)).normalized();
  EXPECT_TRUE(T.linear().col(2).isApprox(forward, 1e-12)) << "z looks at the target";
  EXPECT_NEAR(T.linear().col(0).z(), 0.0, 1e-12) << "x (image right) is level";
  EXPECT_LT(T.linear().col(1).z(), 0.0) << "y (image down) points down";
  EXPECT_TRUE(T.linear().isUnitary(1e-12));
  EXPECT_NEAR(T.linear().determinant(), 1.0, 1e-12);
  // The target projects to the principal point.
  const Eigen::Vector3d uvz = project(s.cameras[0], Eigen::Vector3d(0, 0, 0.5));
  EXPECT_NEAR(uvz.x(), s.cameras[0].cx, 1e-9);
  EXPECT_NEAR(uvz.y(), s.cameras[0].cy, 1e-9);
  expect_error(scene({"cameras:", "  - name: CAM", "    pose: {position: [0, 0, 2], look_at: [0, 0, 0]}"}), 5,
               "cameras[0].pose.look_at", "parallel to the up vector");
  const Scene down = load_scene(
      scene({"cameras:", "  - name: CAM", "    pose: {position: [0, 0, 2], look_at: [0, 0, 0], up: [1, 0, 0]}"}));
  EXPECT_TRUE(down.cameras[0].pose.linear().col(2).isApprox(-Eigen::Vector3d::UnitZ()));
}

TEST_F(SceneFile, CameraIntrinsicsFromTheFieldOfViewOrGiven) {
  const Scene s = load_scene(scene({"cameras:", "  - {name: A, pose: {position: [1, 0, 0], look_at: [0, 0, 0]}}",
                                    "  - {name: B, pose: {position: [1, 0, 0], look_at: [0, 0, 0]}, resolution: 640x480,",
                                    "     horizontal_fov_deg: 90}",
                                    "  - {name: C, pose: {position: [1, 0, 0], look_at: [0, 0, 0]}, width: 100, height: 50,",
                                    "     fx: 80, cx: 40}"}));
  const CameraSpec &a = s.cameras[0], &b = s.cameras[1], &c = s.cameras[2];
  // Defaults: 320 x 240, 57 degrees.
  EXPECT_EQ(a.width, 320);
  EXPECT_EQ(a.height, 240);
  EXPECT_NEAR(a.fx, 160 / std::tan(28.5 * kPi / 180), 1e-9);
  EXPECT_DOUBLE_EQ(a.fy, a.fx);
  EXPECT_DOUBLE_EQ(a.cx, 159.5);
  EXPECT_DOUBLE_EQ(a.cy, 119.5);
  EXPECT_DOUBLE_EQ(a.rate_hz, 30.0);
  EXPECT_EQ(a.kind, CameraSpec::Kind::kKinect);
  // 90 degrees across 640 pixels: fx = 320.
  EXPECT_EQ(b.width, 640);
  EXPECT_EQ(b.height, 480);
  EXPECT_NEAR(b.fx, 320.0, 1e-9);
  EXPECT_DOUBLE_EQ(b.cy, 239.5);
  // Given fx: fy follows (square pixels) and the field of view is made consistent.
  EXPECT_DOUBLE_EQ(c.fx, 80.0);
  EXPECT_DOUBLE_EQ(c.fy, 80.0);
  EXPECT_DOUBLE_EQ(c.cx, 40.0);
  EXPECT_DOUBLE_EQ(c.cy, 24.5);
  EXPECT_NEAR(c.horizontal_fov_deg, 2 * std::atan(50.0 / 80.0) * 180 / kPi, 1e-9);

  const std::string pose = "pose: {position: [1, 0, 0], look_at: [0, 0, 0]}";
  expect_error(scene({"cameras:", "  - {name: A, " + pose + ", resolution: 640by480}"}), 4, "cameras[0].resolution",
               "WIDTHxHEIGHT");
  expect_error(scene({"cameras:", "  - {name: A, " + pose + ", width: 0, height: 10}"}), 4, "cameras[0].width",
               "integer in [1, 16384]");
  expect_error(scene({"cameras:", "  - {name: A, " + pose + ", fx: 300, horizontal_fov_deg: 60}"}), 4,
               "cameras[0].horizontal_fov_deg", "not both");
  expect_error(scene({"cameras:", "  - {name: A, " + pose + ", min_range: 2, max_range: 1}"}), 4,
               "cameras[0].max_range", "must exceed min_range");
  expect_error(scene({"cameras:", "  - {name: A, " + pose + ", edge_dropout: 1.5}"}), 4, "cameras[0].edge_dropout",
               "must be in [0, 1]");
  expect_error(scene({"cameras:", "  - {name: A, " + pose + ", jpeg_quality: 0}"}), 4, "cameras[0].jpeg_quality",
               "integer in [1, 100]");
  expect_error(scene({"cameras:", "  - {name: A, " + pose + ", kind: lidar}"}), 4, "cameras[0].kind",
               "kinect or stereo");
  expect_error(scene({"cameras:", "  - {name: kinect, " + pose + "}"}), 4, "cameras[0].name", "upper-case");
  expect_error(scene({"cameras:", "  - {name: A}"}), 4, "cameras[0].pose", "missing");
}

TEST_F(SceneFile, ObjMeshesAreReadAndTriangulated) {
  write("part.obj", {"# a unit square and a triangle, in mm", "o part", "v 0 0 0", "v 1000 0 0", "v 1000 1000 0",
                     "v 0 1000 0", "vt 0 0", "vn 0 0 1", "f 1/1/1 2/1/1 3/1/1 4/1/1", "v 0 0 1000", "f -5//1 -4//1 -1",
                     "s off"});
  const Scene s = load_scene(scene({"objects:", "  - {name: a, shape: {mesh: {file: part.obj, scale: 0.001}}}"}));
  const TriangleMesh& m = object(s, "a").shape.mesh;
  ASSERT_EQ(m.vertices.size(), 5u);
  EXPECT_TRUE(m.vertices[2].isApprox(Eigen::Vector3f(1, 1, 0))) << "scaled to metres";
  ASSERT_EQ(m.triangles.size(), 3u) << "the quad is fanned into two triangles";
  EXPECT_EQ(m.triangles[0], (std::array<int, 3>{0, 1, 2}));
  EXPECT_EQ(m.triangles[1], (std::array<int, 3>{0, 2, 3}));
  EXPECT_EQ(m.triangles[2], (std::array<int, 3>{0, 1, 4})) << "negative indices count back from the last vertex";
  EXPECT_EQ(object(s, "a").shape.mesh_file, (dir_ / "part.obj").lexically_normal().string());
}

TEST_F(SceneFile, ObjGroupsMarkTheConvexParts) {
  write("two.obj", {"o first", "v 0 0 0", "v 1 0 0", "v 0 1 0", "v 0 0 1", "f 1 3 2", "f 1 2 4", "f 1 4 3", "f 2 3 4",
                    "o second", "o second_again", "v 2 0 0", "v 3 0 0", "v 2 1 0", "v 2 0 1", "f 5 7 6", "f 5 6 8",
                    "f 5 8 7", "f 6 7 8"});
  write("one.obj", {"o only", "v 0 0 0", "v 1 0 0", "v 0 1 0", "f 1 2 3"});
  const Scene s = load_scene(scene({"objects:", "  - {name: a, shape: {mesh: two.obj}}", "  - {name: b, shape: {mesh: one.obj}}"}));
  EXPECT_EQ(object(s, "a").shape.mesh.part_first_vertex, (std::vector<int>{0, 4})) << "an empty 'o' group adds no part";
  EXPECT_TRUE(object(s, "b").shape.mesh.part_first_vertex.empty()) << "one group: one part";
}

TEST_F(SceneFile, BadObjLinesNameTheMeshFileLineAndTheSceneField) {
  struct Case {
    std::vector<std::string> obj;
    std::string what;
  };
  const std::vector<Case> cases = {
      {{"v 0 0 0", "v 1 0 0", "v 0 1 0", "v 1 x 0"}, "bad.obj:4: vertex coordinate 'x'"},
      {{"v 0 0 0", "v 1 0 0", "v 0 1 0", "f 1 2"}, "bad.obj:4: a face needs at least 3 vertices"},
      {{"v 0 0 0", "v 1 0 0", "v 0 1 0", "f 0 1 2"}, "bad.obj:4: face index 0"},
      {{"v 0 0 0", "f 1 2 3", "v 1 0 0"}, "bad.obj:2: face index 3 beyond the 2 vertices"},
      {{"v 0 0 0", "v 1 0 0", "f -1 -2 -3"}, "bad.obj:3: face index -3 reaches before the first vertex"},
      {{"v 0 0 0", "v 1 0 0", "v 0 1 0", "f 1 2 a"}, "bad.obj:4: face index 'a'"},
      {{"v 0 0 0", "v 1 0 0", "v 0 1 0", "f 1 2 2"}, "bad.obj:4: a face uses the same vertex twice"},
      {{"v 0 0 0", "curv 0 1 1 2"}, "bad.obj:2: unsupported statement 'curv'"},
      {{"v 0 0 0", "v 1 0 0"}, "bad.obj: the mesh has no faces"},
  };
  for (const auto& c : cases) {
    write("bad.obj", c.obj);
    expect_error(scene({"objects:", "  - name: a", "    shape: {mesh: bad.obj}"}), 5, "objects[0].shape.mesh", c.what);
  }
  expect_error(scene({"objects:", "  - name: a", "    shape: {mesh: missing.obj}"}), 5, "objects[0].shape.mesh",
               "missing.obj: cannot open the mesh file");
}

TEST_F(SceneFile, RobotModelFilesResolveAgainstTheSceneOrTheModelFolder) {
  const fs::path models = dir_ / "models";
  fs::create_directories(models);
  for (const char* f : {"lrmate200id7l.urdf", "lrmate200id7l_drivetrain.yaml", "lrmate200id7l_collision.yaml"}) {
    std::ofstream(models / f) << "stub\n";
  }
  std::ofstream(dir_ / "my.urdf") << "stub\n";
  const std::string path = write("t.yaml", {"name: t", "robot:", "  urdf: my.urdf", "  initial_joints: [0, 0, 0, 0, 0, 0]"});

  ::setenv("WORKCELL_MODEL_DIR", models.c_str(), 1);
  const Scene s = load_scene(path);
  EXPECT_EQ(s.robot.urdf, (dir_ / "my.urdf").lexically_normal().string()) << "relative to the scene file";
  EXPECT_EQ(s.robot.drivetrain, (models / "lrmate200id7l_drivetrain.yaml").lexically_normal().string());
  EXPECT_EQ(s.robot.collision, (models / "lrmate200id7l_collision.yaml").lexically_normal().string());

  ::setenv("WORKCELL_MODEL_DIR", (dir_ / "nowhere").c_str(), 1);
  expect_error(path, 3, "robot.drivetrain", "WORKCELL_MODEL_DIR");
  ::unsetenv("WORKCELL_MODEL_DIR");

  // The compiled-in default is the project's model/ folder.
  const Scene d = load_scene(write("d.yaml", {"name: d", "robot:", "  initial_joints: [0, 0, 0, 0, 0, 0]"}));
  EXPECT_EQ(fs::path(d.robot.urdf).filename().string(), "lrmate200id7l.urdf");
  EXPECT_TRUE(fs::exists(d.robot.urdf));

  expect_error(write("t.yaml", {"name: t", "robot:", "  urdf: gone.urdf", "  initial_joints: [0, 0, 0, 0, 0, 0]"}), 3,
               "robot.urdf", "cannot open");
  expect_error(write("t.yaml", {"name: t", "robot: yes please"}), 2, "robot", "must be a mapping or 'none'");
}

TEST_F(SceneFile, PayloadInertiaIsCheckedOrDerived) {
  const std::string head = "name: t\nrobot:\n  initial_joints: [0, 0, 0, 0, 0, 0]";
  const Scene box = load_scene(write("t.yaml", {head, "payload:", "  mass: 3",
                                                "  shape: {box: {half_extents: [0.1, 0.2, 0.3]}}",
                                                "  shape_pose: {position: [0, 0, 0.1], rpy_deg: [0, 0, 90]}"}));
  EXPECT_TRUE(box.payload.com.isApprox(Eigen::Vector3d(0, 0, 0.1)));
  // A 3 kg box: Ixx = m/3 (hy^2 + hz^2) in its own frame; turned 90 degrees about z, x and y swap.
  EXPECT_NEAR(box.payload.inertia(0, 0), 1.0 * (0.01 + 0.09), 1e-12);
  EXPECT_NEAR(box.payload.inertia(1, 1), 1.0 * (0.04 + 0.09), 1e-12);
  EXPECT_NEAR(box.payload.inertia(2, 2), 1.0 * (0.01 + 0.04), 1e-12);

  const Scene given = load_scene(write("t.yaml", {head, "payload: {mass: 1, com: [0, 0, 0.05], inertia: [2, 2, 3, 0.1, 0, 0]}"}));
  EXPECT_DOUBLE_EQ(given.payload.inertia(0, 1), 0.1);
  EXPECT_DOUBLE_EQ(given.payload.inertia(1, 0), 0.1);
  EXPECT_FALSE(given.payload.shape.has_value());

  expect_error(write("t.yaml", {head, "payload: {mass: 1, inertia: [1, 1, 3]}"}), 4, "payload.inertia",
               "not the inertia of a rigid body");
  expect_error(write("t.yaml", {head, "payload: {mass: 1, inertia: [1, 1]}"}), 4, "payload.inertia", "ixx, iyy, izz");
  expect_error(write("t.yaml", {head, "payload: {mass: 1, shape: {plane: {}}}"}), 4, "payload.shape",
               "cannot be a plane");
  expect_error(scene({"payload: {mass: 1}"}), 3, "payload", "needs a robot");
}

TEST_F(SceneFile, DevicesAreChecked) {
  const std::string head = "name: t\nrobot:\n  initial_joints: [0, 0, 0, 0, 0, 0]";
  expect_error(write("t.yaml", {head, "gripper: {min_force: 20, max_force: 11}"}), 4, "gripper.max_force",
               "must not be below min_force");
  EXPECT_FALSE(load_scene(write("t.yaml", {head, "gripper: none"})).gripper.present);
  const Scene pads = load_scene(write("t.yaml", {head, "gripper: {pad_spinning_friction: 0.004, pad_rolling_friction: 0}"}));
  EXPECT_DOUBLE_EQ(pads.gripper.pad_spinning_friction, 0.004);
  EXPECT_DOUBLE_EQ(pads.gripper.pad_rolling_friction, 0.0);
  expect_error(write("t.yaml", {head, "gripper: {pad_rolling_friction: -0.001}"}), 4, "gripper.pad_rolling_friction",
               "must not be negative");
  expect_error(write("t.yaml", {head, "ft_sensor: {force_range: [145, 0, 290]}"}), 4, "ft_sensor.force_range[1]",
               "must be positive");
  // The human is seen through a Kinect only.
  expect_error(scene({"human: {position: [1, 0, 0]}"}), 3, "human", "needs a camera of kind kinect");
  expect_error(scene({"cameras: [{name: K, pose: {position: [3, 0, 1], look_at: [0, 0, 1]}}]",
                      "human: {position: [1, 0, 0], motion: dance}"}),
               4, "human.motion", "wave, walk, reach, imitate or still");
  const Scene h = load_scene(scene({"cameras: [{name: K, pose: {position: [3, 0, 1], look_at: [0, 0, 1]}}]",
                                    "human: {position: [1, 0, 0], heading_deg: 90}"}));
  EXPECT_TRUE(h.human.present);
  EXPECT_NEAR(h.human.heading, kPi / 2, 1e-12);
  // Motion capture needs three markers off one line to give the device's orientation.
  expect_error(scene({"hdd:", "  markers: [[0, 0, 0], [0, 0, 0.1], [0, 0, 0.2]]"}), 4, "hdd.markers",
               "at least 3 markers not on one line");
  expect_error(scene({"hdd: {mass: 1}"}), 3, "hdd.markers", "missing");
}

}  // namespace
}  // namespace workcell::sim

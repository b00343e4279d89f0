// The Bullet multibody against the core's model, the F/T sensor joint, energy, and the gripper.
#include <gtest/gtest.h>

#include <random>

#include "physics.hpp"
#include "workcell/core/dynamics.hpp"
#include "workcell/core/inverse_kinematics.hpp"
#include "workcell/core/kinematics.hpp"

using namespace workcell;
using namespace workcell::sim;

namespace {

Scene bare_scene(bool gripper) {
  Scene s;
  s.name = "test";
  s.robot.initial_joints = {0.0, 0.3, -0.2, 0.4, -0.8, 0.5};
  s.gripper.present = gripper;
  return s;
}

const core::RobotModel& model() {
  static const core::RobotModel m = core::load_default_robot_model();
  return m;
}

// The same arm without link-side Coulomb friction, for comparisons with rigid-body dynamics.
const core::RobotModel& frictionless() {
  static const core::RobotModel m = [] {
    core::RobotModel f = core::load_default_robot_model();
    f.drive.link_coulomb.setZero();
    return f;
  }();
  return m;
}

Eigen::VectorXd gravity(const Eigen::VectorXd& q) {
  core::RobotData d(model());
  Eigen::VectorXd g(6);
  core::gravity_torque(model(), d, q, g);
  return g;
}

}  // namespace

// Holding the arm with the core's gravity torques keeps it still: Bullet's multibody and the
// core's model are the same robot.
TEST(Physics, CoreGravityTorquesHoldTheBulletArm) {
  Scene scene = bare_scene(false);
  CellPhysics physics(scene, model());
  std::mt19937 rng(3);
  for (int pose = 0; pose < 5; ++pose) {
    Eigen::VectorXd q(6);
    for (int i = 0; i < 6; ++i) q[i] = std::uniform_real_distribution<double>(-1.0, 1.0)(rng);
    physics.set_joint_state(q, Eigen::VectorXd::Zero(6));
    for (int k = 0; k < 200; ++k) {
      Eigen::VectorXd qk, qdk;
      physics.joint_state(qk, qdk);
      physics.set_joint_torque(gravity(qk));
      physics.step(0.001);
    }
    Eigen::VectorXd q1, qd1;
    physics.joint_state(q1, qd1);
    EXPECT_LT((q1 - q).cwiseAbs().maxCoeff(), 2e-4) << "pose " << pose << ": " << (q1 - q).transpose();
  }
}

// Bullet's accelerations under random torques match the core's forward dynamics.
TEST(Physics, AccelerationsMatchCoreDynamics) {
  Scene scene = bare_scene(false);
  CellPhysics physics(scene, frictionless());
  core::RobotData d(model());
  std::mt19937 rng(4);
  std::normal_distribution<double> n01;
  for (int trial = 0; trial < 10; ++trial) {
    Eigen::VectorXd q(6), qd(6), tau(6);
    for (int i = 0; i < 6; ++i) {
      q[i] = 0.8 * n01(rng);
      qd[i] = 0.3 * n01(rng);
      tau[i] = 5.0 * n01(rng);
    }
    physics.set_joint_state(q, qd);
    physics.set_joint_torque(tau);
    const double dt = 1e-4;
    physics.step(dt);
    Eigen::VectorXd q1, qd1;
    physics.joint_state(q1, qd1);
    const Eigen::VectorXd qdd_bullet = (qd1 - qd) / dt;
    Eigen::MatrixXd M(6, 6);
    Eigen::VectorXd c(6), g(6);
    core::mass_matrix(model(), d, q, M);
    core::coriolis_torque(model(), d, q, qd, c);
    core::gravity_torque(model(), d, q, g);
    const Eigen::VectorXd qdd_core = M.ldlt().solve(tau - c - g);
    EXPECT_LT((qdd_bullet - qdd_core).norm(), 1e-3 * (1.0 + qdd_core.norm())) << qdd_bullet.transpose() << "\n" << qdd_core.transpose();
  }
}

// A static tool: the sensor reads the weight of what hangs beyond it, in its own frame (3.15, 3.18).
TEST(Physics, StaticSensorReadsPayloadGravityInTenPoses) {
  Scene scene = bare_scene(false);
  scene.payload.mass = 0.3;
  scene.payload.com = Eigen::Vector3d(0.0, 0.01, 0.05);
  scene.payload.inertia = Eigen::Matrix3d::Identity() * 1e-4;
  CellPhysics physics(scene, frictionless());
  const double m = physics.sensor_payload_mass();
  const Eigen::Vector3d c = physics.sensor_payload_com();
  EXPECT_NEAR(m, 0.45 + 0.12 + 0.3, 1e-9);
  std::mt19937 rng(5);
  for (int pose = 0; pose < 10; ++pose) {
    Eigen::VectorXd q(6);
    for (int i = 0; i < 6; ++i) q[i] = std::uniform_real_distribution<double>(-1.2, 1.2)(rng);
    physics.set_joint_state(q, Eigen::VectorXd::Zero(6));
    // Held still, so the sensor sees statics only: the core's gravity torques plus the payload's,
    // G_p = -J_p^T m_p g at the payload's centre of mass.
    core::RobotData d(frictionless());
    core::forward_kinematics(frictionless(), d, q);
    const Eigen::Vector3d com = core::frame_pose(frictionless(), d, frictionless().tool_frame) * scene.payload.com;
    Eigen::MatrixXd J(6, 6);
    core::point_jacobian(frictionless(), d, 6, com, J);
    const Eigen::VectorXd tau = gravity(q) - J.topRows<3>().transpose() * (scene.payload.mass * scene.physics.gravity);
    physics.set_joint_torque(tau);
    physics.step(1e-3);
    const Wrench w = physics.take_sensor_wrench();
    const Eigen::Matrix3d R = physics.sensor_pose().linear();
    const Eigen::Vector3d f_expected = R.transpose() * (m * scene.physics.gravity);
    const Eigen::Vector3d t_expected = c.cross(f_expected);
    EXPECT_LT((w.force - f_expected).norm(), 0.05) << "pose " << pose << ": " << w.force.transpose() << " vs " << f_expected.transpose();
    EXPECT_LT((w.torque - t_expected).norm(), 0.01) << "pose " << pose << ": " << w.torque.transpose() << " vs " << t_expected.transpose();
  }
}

// Zero torque, no friction: the arm falls freely and its energy stays constant to the integrator's
// tolerance (until it reaches a joint stop, which absorbs energy like a real end stop; the window
// ends before that).
TEST(Physics, PassiveSwingConservesEnergy) {
  Scene scene = bare_scene(false);
  CellPhysics physics(scene, frictionless());
  Eigen::VectorXd q(6);
  q << 0.0, 0.8, 0.3, 0.5, -0.4, 0.2;
  physics.set_joint_state(q, Eigen::VectorXd::Zero(6));
  physics.set_joint_torque(Eigen::VectorXd::Zero(6));
  const double e0 = physics.arm_energy();
  double lo = e0, hi = e0;
  for (int k = 0; k < 1400; ++k) {  // 0.35 s at 0.25 ms
    physics.step(0.00025);
    lo = std::min(lo, physics.arm_energy());
    hi = std::max(hi, physics.arm_energy());
  }
  Eigen::VectorXd q1, qd1;
  physics.joint_state(q1, qd1);
  EXPECT_GT(std::abs(q1[1] - q[1]), 0.8);  // it swung a long way
  core::RobotData d(frictionless());
  Eigen::MatrixXd M(6, 6);
  core::mass_matrix(frictionless(), d, q1, M);
  const double kinetic = 0.5 * qd1.dot(M * qd1);
  EXPECT_GT(kinetic, 10.0);
  EXPECT_LT(hi - lo, 0.005 * kinetic) << "energy range " << lo << " .. " << hi << ", kinetic " << kinetic;
}

namespace {

// Appends an axis-aligned box as one convex part of `mesh` (outward faces).
void add_box_part(TriangleMesh& mesh, const Eigen::Vector3f& lo, const Eigen::Vector3f& hi) {
  const int first = static_cast<int>(mesh.vertices.size());
  mesh.part_first_vertex.push_back(first);
  for (int i = 0; i < 8; ++i) {
    mesh.vertices.emplace_back(i & 1 ? hi.x() : lo.x(), i & 2 ? hi.y() : lo.y(), i & 4 ? hi.z() : lo.z());
  }
  const int quads[6][4] = {{0, 2, 3, 1}, {4, 5, 7, 6}, {0, 1, 5, 4}, {2, 6, 7, 3}, {0, 4, 6, 2}, {1, 3, 7, 5}};
  for (const auto& q : quads) {
    mesh.triangles.push_back({first + q[0], first + q[1], first + q[2]});
    mesh.triangles.push_back({first + q[0], first + q[2], first + q[3]});
  }
}

// A loose U of three box parts (base 100 x 40 x 10 mm, posts 10 mm wide and 60 mm high) with its
// origin at one end of the base, not at its centroid; optionally a 20 mm cube above its gap.
Scene u_scene(bool as_one_part, bool with_cube) {
  Scene s = bare_scene(false);
  SceneObject floor;
  floor.name = "floor";
  floor.shape.kind = ShapeKind::kPlane;
  s.objects.push_back(floor);
  SceneObject u;
  u.name = "u";
  u.shape.kind = ShapeKind::kMesh;
  add_box_part(u.shape.mesh, {0.0f, -0.02f, 0.0f}, {0.1f, 0.02f, 0.01f});
  add_box_part(u.shape.mesh, {0.0f, -0.02f, 0.01f}, {0.01f, 0.02f, 0.06f});
  add_box_part(u.shape.mesh, {0.09f, -0.02f, 0.01f}, {0.1f, 0.02f, 0.06f});
  if (as_one_part) u.shape.mesh.part_first_vertex.clear();
  u.pose.translation() = Eigen::Vector3d(1.5, 1.5, 0.0);  // beyond the arm's reach
  u.movable = true;
  u.mass = 0.2;
  s.objects.push_back(u);
  if (with_cube) {
    SceneObject cube;
    cube.name = "cube";
    cube.shape.kind = ShapeKind::kBox;
    cube.shape.half_extents = Eigen::Vector3d::Constant(0.01);
    cube.pose.translation() = Eigen::Vector3d(1.55, 1.5, 0.09);
    cube.movable = true;
    cube.mass = 0.02;
    s.objects.push_back(cube);
  }
  return s;
}

}  // namespace

// A loose mesh of convex parts collides part by part: a cube dropped into the U's gap falls to
// its base. As one hull (the U's convex hull closes the gap) it stays on top of the posts.
TEST(Physics, LooseMeshCollidesAsItsConvexParts) {
  for (bool one_part : {false, true}) {
    CellPhysics physics(u_scene(one_part, true), model());
    for (int i = 0; i < 1500; ++i) physics.step(1e-3);
    const double cube_z = physics.object_pose("cube").translation().z();
    if (one_part) {
      EXPECT_GT(cube_z, 0.065) << "the single hull holds the cube above the posts";
    } else {
      EXPECT_NEAR(cube_z, 0.02, 0.002) << "the cube rests on the base, between the posts; it is at "
                                       << physics.object_pose("cube").translation().transpose();
      EXPECT_LT(Eigen::AngleAxisd(physics.object_pose("cube").linear()).angle(), 0.2) << "and does not rock over";
    }
  }
}

// The body of a loose mesh sits at its centroid, but object_pose() is the object's own frame: a U
// resting on the floor keeps the pose it was given.
TEST(Physics, LooseMeshPoseIsItsObjectFrame) {
  CellPhysics physics(u_scene(false, false), model());
  for (int i = 0; i < 1000; ++i) physics.step(1e-3);
  const Eigen::Isometry3d pose = physics.object_pose("u");
  EXPECT_LT((pose.translation() - Eigen::Vector3d(1.5, 1.5, 0.0)).norm(), 1e-3) << pose.translation().transpose();
  EXPECT_LT(Eigen::AngleAxisd(pose.linear()).angle(), 1e-2);
}

namespace {

// The tool pointing down at `position` (base frame), turned by `tilt` about its x axis (which
// tilts the fingers' axis y), joint angles by the core's IK near `seed`.
Eigen::VectorXd tool_down_at(const Eigen::Vector3d& position, const Eigen::VectorXd& seed, double tilt = 0.0) {
  Eigen::Isometry3d target = Eigen::Isometry3d::Identity();
  target.linear() = Eigen::Matrix3d(Eigen::Vector3d(1.0, -1.0, -1.0).asDiagonal()) * Eigen::AngleAxisd(tilt, Eigen::Vector3d::UnitX());
  target.translation() = position;
  core::VectorJ q;
  if (!core::AnalyticIk(model()).solve_nearest(target, seed, q)) throw std::runtime_error("tool_down_at: out of reach");
  return q;
}

// A scene with the gripper pointing down at `grasp`: its joints, and the tcp pose they give.
struct GripperDown {
  Scene scene;
  Eigen::VectorXd q;
  Eigen::Isometry3d tcp;
};

GripperDown gripper_down_at(const Eigen::Vector3d& grasp) {
  GripperDown g{bare_scene(true), Eigen::VectorXd(), Eigen::Isometry3d::Identity()};
  g.q = tool_down_at(grasp, Eigen::Map<const Eigen::VectorXd>(g.scene.robot.initial_joints.data(), 6));
  g.scene.robot.initial_joints.assign(g.q.data(), g.q.data() + 6);
  core::RobotData data(model());
  core::forward_kinematics(model(), data, g.q);
  g.tcp = core::frame_pose(model(), data, model().tool_frame);
  return g;
}

// A static 200 x 200 x 20 mm table at (0.45, 0) with its top at `top_z`.
SceneObject table_with_top_at(double top_z) {
  SceneObject table;
  table.name = "table";
  table.shape.kind = ShapeKind::kBox;
  table.shape.half_extents = Eigen::Vector3d(0.1, 0.1, 0.01);
  table.pose.translation() = Eigen::Vector3d(0.45, 0.0, top_z - 0.01);
  return table;
}

}  // namespace

// A bar held 40 mm off its centre of mass by the pads, lifted 60 mm: the pads' contact patches
// resist the twist its weight puts about the grasp axis and their friction anchors hold it where
// it was gripped, so it rises with them without swinging or creeping (with plain contact points
// it swung 19 degrees and slid 8 mm; with patch friction but no anchors it crept 7.5 mm).
TEST(Physics, PadsHoldABarGraspedOffItsCentreOfMass) {
  const Eigen::Vector3d grasp(0.45, 0.0, 0.1);
  auto [s, q, tcp] = gripper_down_at(grasp);
  core::RobotData data(model());
  // 140 x 12 x 25 mm, one convex hull part, its centroid 40 mm along tcp x from the pads; it
  // reaches 5 mm below the pads (tcp z down), onto the table.
  SceneObject bar;
  bar.name = "bar";
  bar.shape.kind = ShapeKind::kMesh;
  add_box_part(bar.shape.mesh, {-0.03f, -0.006f, -0.008f}, {0.11f, 0.006f, 0.017f});
  bar.pose = tcp * Eigen::Translation3d(0, 0, -0.012);  // centred on the pads, as in the 30 mm box test
  bar.movable = true;
  bar.mass = 0.2;
  bar.friction = 0.8;
  s.objects = {table_with_top_at(grasp.z() - 0.005), bar};  // just under the bar
  CellPhysics physics(s, model());
  const double dt = 5e-4;
  auto hold = [&](const Eigen::VectorXd& qk, const Eigen::VectorXd& qdk) {
    physics.set_joint_state(qk, qdk);  // the arm moved kinematically: only the pads and the bar are dynamic
    physics.step(dt);
  };
  const Eigen::VectorXd zero = Eigen::VectorXd::Zero(6);
  physics.command_fingers(0.0, 0.05, 20.0);
  for (int k = 0; k < 1600; ++k) hold(q, zero);
  ASSERT_NEAR(physics.finger_width(), 0.012, 1e-3) << "the pads close on the bar";
  ASSERT_NEAR(physics.finger_force(), 20.0, 1.0);
  const Eigen::Isometry3d bar_in_tcp = tcp.inverse() * physics.object_pose("bar");
  const double lift = 0.06, duration = 1.0;
  for (int k = 1; k <= int(duration / dt); ++k) {
    const double t = k * dt / duration, height = lift * (3 * t * t - 2 * t * t * t);
    const Eigen::VectorXd qk = tool_down_at(grasp + Eigen::Vector3d(0, 0, height), q);
    hold(qk, (qk - q) / dt);
    q = qk;
  }
  for (int k = 0; k < 1000; ++k) hold(q, zero);
  core::forward_kinematics(model(), data, q);
  const Eigen::Isometry3d held = core::frame_pose(model(), data, model().tool_frame).inverse() * physics.object_pose("bar");
  EXPECT_LT((held.translation() - bar_in_tcp.translation()).norm(), 0.003)
      << "the bar slid in the pads by " << (held.translation() - bar_in_tcp.translation()).transpose();
  EXPECT_LT(Eigen::AngleAxisd(held.linear() * bar_in_tcp.linear().transpose()).angle(), 0.05) << "and did not swing";
}

// The fingers are geared together: closing on a box 6 mm off the tcp's centre line pushes it to
// the centre (two free fingers each stop where they meet it: 1 mm off here), and once it is lifted
// and the grasp axis tilted 30 degrees, the box's weight along it does not slide the pair sideways
// (two free fingers pushing with the same force slid until one reached its stop).
TEST(Physics, GearedFingersCentreWhatTheyGrip) {
  const Eigen::Vector3d grasp(0.45, 0.0, 0.1);
  auto [s, q, tcp] = gripper_down_at(grasp);
  core::RobotData data(model());
  SceneObject box;  // 20 x 20 x 20 mm, resting on a table, 6 mm off centre along the grasp axis (tcp y)
  box.name = "box";
  box.shape.kind = ShapeKind::kBox;
  box.shape.half_extents = Eigen::Vector3d::Constant(0.01);
  box.pose = tcp * Eigen::Translation3d(0, 0.006, -0.006);  // its bottom 4 mm below the pads
  box.movable = true;
  box.mass = 0.1;
  box.friction = 0.5;
  s.objects = {table_with_top_at(box.pose.translation().z() - 0.01), box};
  CellPhysics physics(s, model());
  const double dt = 5e-4;
  physics.command_fingers(0.0, 0.05, 20.0);
  for (int k = 0; k < 2000; ++k) {
    physics.set_joint_state(q, Eigen::VectorXd::Zero(6));
    physics.step(dt);
  }
  EXPECT_NEAR(physics.finger_width(), 0.020, 1e-3);
  auto box_in_tcp = [&] {
    core::forward_kinematics(model(), data, q);
    return Eigen::Vector3d(core::frame_pose(model(), data, model().tool_frame).inverse() * physics.object_pose("box").translation());
  };
  EXPECT_NEAR(box_in_tcp().y(), 0.0, 3e-4) << "the box ends between the pads' centres: " << box_in_tcp().transpose();
  for (int k = 1; k <= 2000; ++k) {  // up 50 mm and tilted 30 degrees in 1 s, then held 1 s
    const double t = std::min(1.0, k / 1000.0), blend = 3 * t * t - 2 * t * t * t;
    const Eigen::VectorXd qk = tool_down_at(grasp + Eigen::Vector3d(0, 0, 0.05 * blend), q, blend * M_PI / 6);
    physics.set_joint_state(qk, (qk - q) / dt);
    physics.step(dt);
    q = qk;
  }
  EXPECT_NEAR(box_in_tcp().y(), 0.0, 1e-3) << "the pair does not slide along the tilted axis: " << box_in_tcp().transpose();
}

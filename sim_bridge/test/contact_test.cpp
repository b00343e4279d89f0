// The exact cylinder contacts (cylinder_contact.hpp) and how stiff the tool's contacts are in the
// thesis's tasks: the peg in its hole at the H7/h7 fit, the grinding pad on its plate, the
// fingers on a part and on the table, each pressed with 50 N.
#include <gtest/gtest.h>

#include <cmath>
#include <cstdio>

#include "cylinder_contact.hpp"
#include "physics.hpp"
#include "workcell/core/dynamics.hpp"
#include "workcell/core/inverse_kinematics.hpp"
#include "workcell/core/kinematics.hpp"

using namespace workcell;
using namespace workcell::sim;

namespace {

const core::RobotModel& model() {
  static const core::RobotModel m = core::load_default_robot_model();
  return m;
}

// peg_hole.yaml's peg and block (0.030 mm of diametral play).
constexpr double kPegRadius = 0.012685, kBoreRadius = 0.0127, kDepth = 0.035;
const HoleBlock kBlock(kBoreRadius, kDepth, 0.033, 0.040);
const Cylinder kPeg(kPegRadius, 0.040);

Eigen::Isometry3d peg_at(const Eigen::Vector3d& centre, double tilt = 0.0) {
  Eigen::Isometry3d T = Eigen::Isometry3d::Identity();
  T.linear() = Eigen::AngleAxisd(tilt, Eigen::Vector3d::UnitY()).toRotationMatrix();
  T.translation() = centre;
  return T;
}

double deepest(const std::vector<CylinderContact>& contacts) {
  double d = 1.0;
  for (const CylinderContact& c : contacts) d = std::min(d, c.distance);
  return d;
}

}  // namespace

TEST(CylinderContact, HoleBlockDistancesAreExact) {
  Eigen::Vector3d n;
  EXPECT_NEAR(kBlock.distance(Eigen::Vector3d(0, 0, -0.010), n), kBoreRadius, 1e-15) << "the axis is a bore radius from the wall";
  EXPECT_NEAR(kBlock.distance(Eigen::Vector3d(kBoreRadius + 0.001, 0, -0.010), n), -0.001, 1e-15);
  EXPECT_LT((n - Eigen::Vector3d(-1, 0, 0)).norm(), 1e-12) << "inside the wall the way out is into the bore";
  EXPECT_NEAR(kBlock.distance(Eigen::Vector3d(0, 0.001, -kDepth - 0.0005), n), -0.0005, 1e-15) << "the bottom";
  EXPECT_LT((n - Eigen::Vector3d(0, 0, 1)).norm(), 1e-12);
  EXPECT_NEAR(kBlock.distance(Eigen::Vector3d(0.020, 0, 0.002), n), 0.002, 1e-15) << "above the top face";
  const double corner = kBlock.distance(Eigen::Vector3d(kBoreRadius - 0.003, 0, 0.004), n);
  EXPECT_NEAR(corner, 0.005, 1e-15) << "the entrance edge: a 3-4-5 triangle";
  // With a 1 mm chamfer: the cut is outside, the chamfer's face 45 degrees up and in.
  const HoleBlock chamfered(kBoreRadius, kDepth, 0.033, 0.040, 0.001);
  EXPECT_NEAR(chamfered.distance(Eigen::Vector3d(kBoreRadius + 0.0005, 0, -0.0005), n), 0.0, 1e-15) << "on the chamfer";
  EXPECT_NEAR(chamfered.distance(Eigen::Vector3d(kBoreRadius + 0.0007, 0, -0.0007), n), -0.0002 * std::sqrt(2.0), 1e-12);
  EXPECT_LT((n - Eigen::Vector3d(-1, 0, 1).normalized()).norm(), 1e-12);
  EXPECT_NEAR(chamfered.distance(Eigen::Vector3d(kBoreRadius + 0.0003, 0, -0.0003), n), 0.0002 * std::sqrt(2.0), 1e-12)
      << "in the cut: outside";
  EXPECT_NEAR(chamfered.distance(Eigen::Vector3d(kBoreRadius + 0.002, 0, -0.0001), n), -0.0001, 1e-15) << "under the top face";
}

// A peg 20 mm into the bore, its axis parallel and 0.020 mm off the hole's: it overlaps the wall
// by 0.020 - 0.015 = 0.005 mm at its tip's rim and where the entrance edge meets its side.
TEST(CylinderContact, OffsetPegOverlapsTheWallByTheOffsetLessThePlay) {
  std::vector<CylinderContact> contacts;
  cylinder_contacts(kPeg, peg_at(Eigen::Vector3d(0.000020, 0, kPeg.half_length - 0.020)), kBlock, 5e-4, contacts);
  EXPECT_NEAR(deepest(contacts), -0.000005, 1e-10);
  int rim = 0, edge = 0;
  for (const CylinderContact& c : contacts) {
    if (c.distance > 0) continue;
    EXPECT_LT(c.normal.x(), -0.999) << "the wall pushes the peg back towards the axis";
    (c.feature == 1 ? rim : edge) += c.feature == 1 || c.feature == 2;
  }
  EXPECT_EQ(rim, 1) << "the tip's rim at the wall";
  EXPECT_EQ(edge, 1) << "the entrance edge on the peg's side";
  contacts.clear();
  cylinder_contacts(kPeg, peg_at(Eigen::Vector3d(0.000010, 0, kPeg.half_length - 0.020)), kBlock, 5e-4, contacts);
  EXPECT_NEAR(deepest(contacts), 0.000005, 1e-10) << "0.010 mm off: 0.005 mm of play left";
}

// Tilted in the hole, the peg's tip meets one wall and its side the entrance's opposite edge; the
// largest tilt that fits at 20 mm is about the play over the depth.
TEST(CylinderContact, TiltedPegJamsBeyondThePlayOverTheDepth) {
  std::vector<CylinderContact> contacts;
  const double depth = 0.020;  // tip below the entrance
  const auto overlap_at = [&](double tilt) {
    contacts.clear();
    // Rotated about the point on its axis at the entrance plane, so that only the tilt changes.
    Eigen::Isometry3d T = Eigen::Isometry3d::Identity();
    T.linear() = Eigen::AngleAxisd(tilt, Eigen::Vector3d::UnitY()).toRotationMatrix();
    T.translation() = T.linear() * Eigen::Vector3d(0, 0, kPeg.half_length - depth);
    cylinder_contacts(kPeg, T, kBlock, 5e-4, contacts);
    return deepest(contacts);
  };
  const double play = kBoreRadius - kPegRadius;
  EXPECT_GT(overlap_at(0.5 * play / depth), 0.0) << "half the angle fits";
  EXPECT_LT(overlap_at(3.0 * play / depth), 0.0) << "three times it does not";
}

TEST(CylinderContact, PadFlatOnABoxIsSupportedAtFourPoints) {
  const Box plate(Eigen::Vector3d(0.15, 0.10, 0.005));
  const Cylinder pad(0.030, 0.005);
  std::vector<CylinderContact> contacts;
  cylinder_contacts(pad, peg_at(Eigen::Vector3d(0.01, 0.02, 0.005 + 0.005 - 0.00001)), plate, 5e-4, contacts);
  int touching = 0;
  for (const CylinderContact& c : contacts) {
    if (c.feature != 1) continue;
    EXPECT_NEAR(c.distance, -0.00001, 1e-12);
    EXPECT_NEAR(c.normal.z(), 1.0, 1e-12);
    ++touching;
  }
  EXPECT_EQ(touching, 4) << "the lower rim's deepest point and three more a quarter turn apart";
}

// ---------------------------------------------------------------------------------------------
// Pressing in the emulator's world.

namespace {

std::string scene_file(const char* name) { return std::string(WORKCELL_SCENE_DIR) + "/" + name; }

// The arm as a stiff Cartesian spring about a target tcp pose plus a wrench applied at a point
// (world), on the core's gravity torques: the force a controller would press with.
class Press {
 public:
  // About a robot's servo at the tcp: the arm's joint friction then moves it by micrometres.
  static constexpr double kLinear = 1e5, kAngular = 300.0;  // N/m, N m/rad
  static constexpr double kIntegralTime = 0.05;             // s
  Press(CellPhysics& physics, const Eigen::Isometry3d& target) : physics_(physics), data_(model()), target_(target) {
    jacobian_ = Eigen::MatrixXd::Zero(6, model().dof());
  }
  void push(const Eigen::Vector3d& force, const Eigen::Vector3d& at) { force_ = force, at_ = at; }
  // Along world z only the push and damping act (as on a force-controlled axis), no spring.
  void free_along_z() { free_z_ = true; }
  // Integral action, as a servo has: the joints' friction leaves no offset.
  void with_integral_action() { integral_action_ = true; }
  void step(double dt) {
    Eigen::VectorXd q, qd;
    physics_.joint_state(q, qd);
    core::forward_kinematics(model(), data_, q);
    const Eigen::Isometry3d T = core::frame_pose(model(), data_, model().tool_frame);
    core::frame_jacobian(model(), data_, model().tool_frame, jacobian_);
    const Eigen::Matrix<double, 6, 1> v = jacobian_ * qd;
    const Eigen::AngleAxisd turn(target_.linear() * T.linear().transpose());
    Eigen::Matrix<double, 6, 1> w;
    Eigen::Vector3d error = target_.translation() - T.translation();
    if (free_z_) error.z() = 0.0;
    const Eigen::Vector3d turn_error = turn.angle() * turn.axis();
    if (integral_action_) {
      integral_ += dt * error;
      turn_integral_ += dt * turn_error;
    }
    Eigen::Vector3d damping = Eigen::Vector3d::Constant(600.0);
    if (free_z_) damping.z() = 1500.0;  // a slow descent, a few mm/s: the hold lags across by micrometres
    w.head<3>() = kLinear * (error + integral_ / kIntegralTime) - damping.cwiseProduct(v.head<3>()) + force_;
    w.tail<3>() = kAngular * (turn_error + turn_integral_ / kIntegralTime) - 3.0 * v.tail<3>() + (at_ - T.translation()).cross(force_);
    Eigen::VectorXd g(model().dof());
    core::gravity_torque(model(), data_, q, g);
    physics_.set_joint_torque(g + jacobian_.transpose() * w - 0.2 * qd);
    physics_.step(dt);
  }

 private:
  CellPhysics& physics_;
  core::RobotData data_;
  Eigen::MatrixXd jacobian_;
  Eigen::Isometry3d target_;
  Eigen::Vector3d force_ = Eigen::Vector3d::Zero(), at_ = Eigen::Vector3d::Zero();
  bool free_z_ = false, integral_action_ = false;
  Eigen::Vector3d integral_ = Eigen::Vector3d::Zero(), turn_integral_ = Eigen::Vector3d::Zero();
};

// The tool pointing down with its tcp at `position`, the joints from the core's IK.
Eigen::Isometry3d tool_down(const Eigen::Vector3d& position, Scene& scene) {
  Eigen::Isometry3d target = Eigen::Isometry3d::Identity();
  target.linear() = Eigen::Vector3d(1.0, -1.0, -1.0).asDiagonal();
  target.translation() = position;
  core::VectorJ q;
  const Eigen::Map<const Eigen::VectorXd> seed(scene.robot.initial_joints.data(), 6);
  if (!core::AnalyticIk(model()).solve_nearest(target, seed, q)) throw std::runtime_error("tool_down: out of reach");
  scene.robot.initial_joints.assign(q.data(), q.data() + 6);
  return target;
}

constexpr double kDt = 5e-4;  // the emulator's physics step (two per servo cycle)

// Steps for `seconds` and returns the deepest tool contact over the last half of them.
double press_for(CellPhysics& physics, Press& press, double seconds) {
  double deepest = 0.0;
  const int steps = int(seconds / kDt);
  for (int k = 0; k < steps; ++k) {
    press.step(kDt);
    if (k >= steps / 2) deepest = std::max(deepest, physics.deepest_tool_penetration());
  }
  return deepest;
}

// What a press did to `what`: it gave way by at most 0.05 mm, and it was pressed (a contact that
// never formed would pass the first test).
void expect_stiff(double sunk, const std::string& what, double pressed = 1e-6) {
  std::printf("%s: deepest overlap %.4f mm\n", what.c_str(), sunk * 1e3);
  EXPECT_LT(sunk, 5e-5) << what << " gave way by " << sunk * 1e3 << " mm";
  EXPECT_GT(sunk, pressed) << what << " was not pressed";
}

// peg_hole.yaml with the peg's tip `depth` below the entrance on the hole's axis.
struct PegInHole {
  Scene scene = load_scene(scene_file("peg_hole.yaml"));
  Eigen::Isometry3d tcp;
  explicit PegInHole(double depth) {
    const Eigen::Vector3d entrance = scene.peg_hole.pose.translation();
    tcp = tool_down(entrance + Eigen::Vector3d(0, 0, 0.065 - depth), scene);  // the tip is 65 mm beyond the tcp
  }
};

}  // namespace

TEST(StiffContact, PegPressedIntoTheWallWith50NSinksAtMostFiveHundredthsOfAMillimetre) {
  PegInHole cell(0.020);
  CellPhysics physics(cell.scene, model());
  Press press(physics, cell.tcp);
  const Eigen::Vector3d tip = cell.tcp.translation() - Eigen::Vector3d(0, 0, 0.065);
  press.push(Eigen::Vector3d(50.0, 0.0, 0.0), tip);
  expect_stiff(press_for(physics, press, 1.0), "the wall");
}

TEST(StiffContact, PegPressedOnTheBottomWith50N) {
  PegInHole cell(kDepth - 0.0005);
  CellPhysics physics(cell.scene, model());
  Press press(physics, cell.tcp);
  press.push(Eigen::Vector3d(0.0, 0.0, -50.0), cell.tcp.translation());
  expect_stiff(press_for(physics, press, 1.0), "the bottom");
}

TEST(StiffContact, GrindingPadPressedOnThePlateWith50N) {
  Scene scene = load_scene(scene_file("grinding_plate.yaml"));
  // The pad's face is 35 mm beyond the tcp; the plate's top at z = 0.010.
  const Eigen::Isometry3d tcp = tool_down(Eigen::Vector3d(0.5, 0.0, 0.010 + 0.035 + 0.0003), scene);
  CellPhysics physics(scene, model());
  Press press(physics, tcp);
  press.push(Eigen::Vector3d(0.0, 0.0, -50.0), tcp.translation());
  expect_stiff(press_for(physics, press, 1.0), "the plate");
}

TEST(StiffContact, FingertipsPressedOnTheTableWith50N) {
  Scene scene = load_scene(scene_file("empty_cell.yaml"));
  scene.payload = PayloadSpec{};
  // The pads reach 12 mm past the tcp... their lower ends are at the tcp + 0.012 (tool z).
  const Eigen::Isometry3d tcp = tool_down(Eigen::Vector3d(0.45, 0.0, 0.0003), scene);
  CellPhysics physics(scene, model());
  physics.command_fingers(0.0, 0.05, 20.0);
  Press press(physics, tcp);
  for (int k = 0; k < 400; ++k) press.step(kDt);  // closed before pressing
  press.push(Eigen::Vector3d(0.0, 0.0, -50.0), tcp.translation());
  expect_stiff(press_for(physics, press, 1.0), "the table");
}

// The fingers close on a 20 mm post with the gripper's largest force, 28 N: the pads meet it as
// they meet a part (rounded boxes at 100x scale, scaled_contact.hpp) and press it as stiffly.
TEST(StiffContact, FingersGrippingAPostWith28N) {
  Scene scene = load_scene(scene_file("empty_cell.yaml"));
  const Eigen::Isometry3d tcp = tool_down(Eigen::Vector3d(0.45, 0.0, 0.10), scene);
  SceneObject post;
  post.name = "post";
  post.shape.kind = ShapeKind::kBox;
  post.shape.half_extents = Eigen::Vector3d(0.01, 0.01, 0.008);  // clear of the gripper body above the pads
  post.pose.translation() = Eigen::Vector3d(0.45, 0.0, 0.10 + 0.012);  // between the pads (tool z points down)
  scene.objects.push_back(post);
  CellPhysics physics(scene, model());
  physics.command_fingers(0.0, 0.05, 28.0);
  Press press(physics, tcp);
  expect_stiff(press_for(physics, press, 1.5), "the post", 1e-7);
  EXPECT_NEAR(physics.finger_width(), 0.020, 1e-4) << "the pads stop at the post";
}

// At the thesis's fit a peg pushed down with 10 N, held across and in attitude as a servo holds
// it, goes in only when it is aligned: coaxial it slides in; tilted by 1 degree (17 times the 0.06
// degrees the play allows at 30 mm) it jams within a few millimetres of the entrance; 1.5 mm off
// the axis, beyond the entrance's 1 mm chamfer, it rests on the entrance face.
TEST(StiffContact, ThePegEntersTheH7h7HoleOnlyWhenAligned) {
  const auto tip_depth_after_push = [&](double offset, double tilt) {
    PegInHole cell(-0.0005);  // tip 0.5 mm above the entrance
    Eigen::Isometry3d target = cell.tcp;
    target.translation().x() += offset;
    // Tilted about the tip, so the tip starts on the axis.
    const Eigen::Vector3d tip = cell.tcp * Eigen::Vector3d(0, 0, 0.065);
    const Eigen::AngleAxisd turn(tilt, Eigen::Vector3d::UnitY());
    target.linear() = turn * target.linear();
    target.translation() = turn * (target.translation() - tip) + tip;
    core::VectorJ q;
    const Eigen::Map<const Eigen::VectorXd> seed(cell.scene.robot.initial_joints.data(), 6);
    if (!core::AnalyticIk(model()).solve_nearest(target, seed, q)) throw std::runtime_error("out of reach");
    cell.scene.robot.initial_joints.assign(q.data(), q.data() + 6);
    CellPhysics physics(cell.scene, model());
    // The hold keeps the peg's place across and its attitude; down, the push of 10 N alone.
    Press press(physics, target);
    press.free_along_z();
    press.with_integral_action();
    for (int k = 0; k < int(6.0 / kDt); ++k) {
      if (k == int(0.5 / kDt)) press.push(Eigen::Vector3d(0, 0, -10.0), tip);  // once the hold has settled
      press.step(kDt);
    }
    Eigen::VectorXd qk, qdk;
    physics.joint_state(qk, qdk);
    core::RobotData data(model());
    core::forward_kinematics(model(), data, qk);
    const Eigen::Vector3d now = core::frame_pose(model(), data, model().tool_frame) * Eigen::Vector3d(0, 0, 0.065);
    return cell.scene.peg_hole.pose.translation().z() - now.z();
  };
  EXPECT_GT(tip_depth_after_push(0.0, 0.0), 0.012) << "aligned: it slides in";
  const double tilted = tip_depth_after_push(0.0, M_PI / 180.0);
  EXPECT_GT(tilted, 0.0005) << "tilted: the tip enters";
  EXPECT_LT(tilted, 0.003) << "and jams";
  EXPECT_NEAR(tip_depth_after_push(0.0015, 0.0), 0.0, 5e-5) << "off the axis: on the entrance face";
}

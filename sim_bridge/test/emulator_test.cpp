// The emulator in lockstep on simulated time: drive-train dynamics, the amplifier's contract
// through the whole loop, the gripper, and determinism.
#include <gtest/gtest.h>

#include <cmath>
#include <iostream>

#include "emulator.hpp"
#include "workcell/frame_tree.hpp"
#include "workcell/core/dynamics.hpp"
#include "workcell/core/kinematics.hpp"

using namespace workcell;
using namespace workcell::sim;

namespace {

Scene scene(bool gripper = false) {
  Scene s;
  s.name = "test";
  s.robot.initial_joints = {0.0, 0.2, -0.3, 0.0, -1.0, 0.0};
  s.gripper.present = gripper;
  s.physics.substeps = 4;
  return s;
}

core::RobotModel model() { return core::load_default_robot_model(); }

// A master's command answering the latest status. Its position reference is where the encoders
// read now: these masters command torques, not motions, and the following-error alarm is not
// what they test.
dsa_command_t command(const Emulator& e, const Eigen::VectorXd& torque, bool release = true) {
  dsa_command_t c;
  c.status_seq = e.cycle();
  c.session = 0x5e5510a;
  c.num_axes = 6;
  c.mode = dsa_command_t::MODE_TORQUE;
  c.motor_torque.assign(torque.data(), torque.data() + 6);
  c.motor_current.assign(6, 0.0);
  c.motor_position_reference = e.dsa_status().motor_position;
  c.servo_on = true;
  c.brake_release.assign(6, release);
  c.alarm_reset = false;
  return c;
}

Eigen::VectorXd joint_angles(const Emulator& e) {
  Eigen::VectorXd q(6);
  for (int i = 0; i < 6; ++i) q[i] = e.dsa_status().motor_position[i] / e.model().drive.gear_ratio[i];
  return q;
}

}  // namespace

// A torque step on joint 1's motor (all other motors braked, no friction or damping, no gravity)
// rings at the two-mass natural frequency w^2 = K_J (1/(N^2 J_m) + 1/J_l), J_l = M_11(q).
TEST(Emulator, TwoMassStepResponseRingsAtTheNaturalFrequency) {
  Scene s = scene();
  s.physics.gravity.setZero();
  core::RobotModel m = model();
  for (auto* v : {&m.drive.joint_damping, &m.drive.link_viscous, &m.drive.link_coulomb, &m.drive.motor_viscous, &m.drive.motor_coulomb}) v->setZero();
  // Undamped, the step runs joint 1 past its speed limit within the 0.4 s, where the
  // amplifier's overspeed alarm would stop the ringing this test measures.
  m.joints[0].velocity_limit = 100.0;
  Emulator e(s, m, 1);
  core::RobotData d(m);
  Eigen::MatrixXd M(6, 6);
  Eigen::VectorXd q0(6);
  for (int i = 0; i < 6; ++i) q0[i] = s.robot.initial_joints[i];
  core::mass_matrix(m, d, q0, M);
  const double w_expected = e.drive_train().natural_frequency(0, M(0, 0));

  Eigen::VectorXd torque = Eigen::VectorXd::Zero(6);
  torque[0] = 0.5;
  std::vector<double> deflection;
  for (int k = 0; k < 400; ++k) {
    dsa_command_t c = command(e, torque, false);
    c.brake_release[0] = true;
    e.set_dsa_command(c);
    e.tick();
    Eigen::VectorXd q, qd;
    e.physics().joint_state(q, qd);
    deflection.push_back(e.drive_train().motor_position()[0] / m.drive.gear_ratio[0] - q[0]);
  }
  // The deflection oscillates about its mean; count the period from upward mean crossings.
  double mean = 0.0;
  for (double x : deflection) mean += x;
  mean /= deflection.size();
  std::vector<double> crossings;
  for (size_t k = 1; k < deflection.size(); ++k) {
    if (deflection[k - 1] < mean && deflection[k] >= mean) {
      crossings.push_back((k - 1) + (mean - deflection[k - 1]) / (deflection[k] - deflection[k - 1]));
    }
  }
  ASSERT_GE(crossings.size(), 4u);
  const double period = (crossings.back() - crossings.front()) / (crossings.size() - 1) * 1e-3;
  const double w_measured = 2 * M_PI / period;
  EXPECT_NEAR(w_measured / w_expected, 1.0, 0.02) << "measured " << w_measured << " rad/s, expected " << w_expected;
}

TEST(Emulator, WatchdogTripsWhenTheMasterGoesQuiet) {
  Scene s = scene();
  s.watchdog_cycles = 4;
  Emulator e(s, model(), 1);
  for (int k = 0; k < 10; ++k) {
    e.set_dsa_command(command(e, Eigen::VectorXd::Zero(6)));
    e.tick();
  }
  EXPECT_EQ(e.dsa_status().servo_state, dsa_status_t::SERVO_ON);
  for (int k = 0; k < 4; ++k) e.tick();
  EXPECT_EQ(e.dsa_status().servo_state, dsa_status_t::SERVO_ON) << "tripped before the 5th silent cycle";
  e.tick();
  EXPECT_EQ(e.dsa_status().servo_state, dsa_status_t::SERVO_ALARM);
  EXPECT_TRUE(e.dsa_status().alarm & dsa_status_t::ALARM_WATCHDOG);
  for (int i = 0; i < 6; ++i) EXPECT_FALSE(e.dsa_status().brake_released[i]);
  // Latched: commands alone do not restart it.
  for (int k = 0; k < 5; ++k) {
    e.set_dsa_command(command(e, Eigen::VectorXd::Zero(6)));
    e.tick();
  }
  EXPECT_EQ(e.dsa_status().servo_state, dsa_status_t::SERVO_ALARM);
}

// The runaway, from the armed master itself: 1 N·m on motor 1 (brake released, the other
// axes braked) speeds joint 1 past its limit. The amplifier's overspeed alarm comes within two
// cycles of the cycle in which the true motor speed (the drive train's, not the encoder's)
// crossed the trip level, and brakes the arm.
TEST(Emulator, OverspeedTripsWithinTwoCyclesOfTheTrueSpeedCrossing) {
  Emulator e(scene(), model(), 1);
  const DsaConfig& c = e.amplifier().config();
  const double level = c.overspeed_margin * c.joint_speed_limit[0] * c.gear_ratio[0];
  Eigen::VectorXd torque = Eigen::VectorXd::Zero(6);
  torque[0] = 1.0;
  int crossed = -1, alarmed = -1;
  for (int k = 1; k <= 3000 && alarmed < 0; ++k) {
    dsa_command_t cmd = command(e, torque, false);
    cmd.brake_release[0] = true;
    e.set_dsa_command(cmd);
    e.tick();
    if (crossed < 0 && std::abs(e.drive_train().motor_velocity()[0]) > level) crossed = k;
    if (e.dsa_status().alarm & dsa_status_t::ALARM_OVERSPEED) alarmed = k;
    if (crossed < 0) {
      ASSERT_LT(alarmed, 0) << "overspeed below the trip level at cycle " << k;
    }
  }
  ASSERT_GT(crossed, 0) << "1 N·m never took joint 1 past its limit";
  ASSERT_GT(alarmed, 0) << "no overspeed alarm";
  EXPECT_LE(alarmed - crossed, 2) << "true speed crossed at cycle " << crossed << ", alarm at " << alarmed;
  std::cout << "emulator overspeed: true motor speed crossed " << level << " rad/s in cycle " << crossed
            << ", alarm on the status of cycle " << alarmed << "\n";
  EXPECT_EQ(e.dsa_status().servo_state, dsa_status_t::SERVO_ALARM);
  EXPECT_NE(e.dsa_status().alarm_text.find("overspeed: axis 1"), std::string::npos) << e.dsa_status().alarm_text;
  for (int i = 0; i < 6; ++i) EXPECT_FALSE(e.dsa_status().brake_released[i]);
  e.tick();
  EXPECT_EQ(e.drive_train().motor_velocity()[0], 0.0) << "the brake holds the motor";
}

// The scene's amplifier levels are the amplifier's: the following error in joint radians times
// each gear ratio, the overspeed margin, the overcurrent count; the speed limits from the model.
TEST(Emulator, AmplifierLevelsComeFromTheSceneAndTheModel) {
  Scene s = scene();
  s.amplifier.overspeed_margin = 1.3;
  s.amplifier.following_error = 0.1;
  s.amplifier.overcurrent_cycles = 20;
  const core::RobotModel m = model();
  Emulator e(s, m, 1);
  const DsaConfig& c = e.amplifier().config();
  EXPECT_EQ(c.overspeed_margin, 1.3);
  EXPECT_EQ(c.overcurrent_cycles, 20);
  for (int i = 0; i < 6; ++i) {
    EXPECT_DOUBLE_EQ(c.following_error_limit[i], 0.1 * m.drive.gear_ratio[i]);
    EXPECT_DOUBLE_EQ(c.motor_speed_limit[i], m.joints[i].velocity_limit * m.drive.gear_ratio[i]);
  }
}

// A reference that runs away from a braked motor at 0.05 motor rad per cycle: the following
// error passes the amplifier's limit at a cycle known in advance, and the alarm is on that status.
TEST(Emulator, FollowingErrorTripsWithinTwoCyclesOfTheLimit) {
  Emulator e(scene(), model(), 1);
  const double limit = e.amplifier().config().following_error_limit[2];
  const double p0 = e.dsa_status().motor_position[2], rate = 0.05;
  const int crossing = static_cast<int>(std::floor(limit / rate)) + 1;  // first k with k*rate > limit
  int alarmed = -1;
  for (int k = 1; k <= crossing + 5 && alarmed < 0; ++k) {
    dsa_command_t cmd = command(e, Eigen::VectorXd::Zero(6), false);  // braked: the motor stays
    cmd.motor_position_reference[2] = p0 + rate * k;
    e.set_dsa_command(cmd);
    e.tick();
    if (e.dsa_status().alarm & dsa_status_t::ALARM_FOLLOWING_ERROR) alarmed = k;
  }
  ASSERT_GT(alarmed, 0) << "no following-error alarm";
  std::cout << "emulator following error: the reference passed " << limit << " rad from the encoder in cycle "
            << crossing << ", alarm on the status of cycle " << alarmed << "\n";
  EXPECT_GE(alarmed, crossing - 1) << "tripped within the limit";  // -1: the encoder's quantum
  EXPECT_LE(alarmed, crossing + 2);
  EXPECT_NE(e.dsa_status().alarm_text.find("following error: axis 3"), std::string::npos) << e.dsa_status().alarm_text;
  EXPECT_EQ(e.dsa_status().servo_state, dsa_status_t::SERVO_ALARM);
}

TEST(Emulator, NanCommandIsRejectedNotIntegrated) {
  Emulator e(scene(), model(), 1);
  Eigen::VectorXd torque = Eigen::VectorXd::Zero(6);
  torque[1] = std::nan("");
  e.set_dsa_command(command(e, torque));
  e.tick();
  EXPECT_TRUE(e.dsa_status().alarm & dsa_status_t::ALARM_BAD_COMMAND);
  for (int i = 0; i < 6; ++i) EXPECT_EQ(e.dsa_status().motor_torque_applied[i], 0.0);
  for (int i = 0; i < 6; ++i) EXPECT_TRUE(std::isfinite(e.drive_train().motor_position()[i]));
}

TEST(Emulator, BrakedArmHoldsAgainstGravity) {
  Emulator e(scene(), model(), 1);
  const Eigen::VectorXd q0 = joint_angles(e);
  for (int k = 0; k < 500; ++k) e.tick();  // no master at all: servo off, brakes on
  Eigen::VectorXd q, qd;
  e.physics().joint_state(q, qd);
  EXPECT_LT((q - q0).cwiseAbs().maxCoeff(), 5e-3);  // only the gears' compliance gives way
  EXPECT_LT(qd.norm(), 1e-2);
}

// Two runs with the same scene, seed and command stream publish bit-identical messages.
TEST(Emulator, LockstepRunsAreDeterministic) {
  auto run = [] {
    Scene s = scene(true);
    s.ft_sensor.noise_force = 0.1;
    Emulator e(s, model(), 7);
    std::vector<uint8_t> bytes;
    for (int k = 0; k < 300; ++k) {
      Eigen::VectorXd torque = Eigen::VectorXd::Constant(6, 0.05 * std::sin(0.01 * k));
      e.set_dsa_command(command(e, torque));
      e.tick();
      for (const auto* msg : {static_cast<const void*>(&e.dsa_status()), static_cast<const void*>(&e.wrench())}) {
        (void)msg;
      }
      std::vector<uint8_t> a(e.dsa_status().getEncodedSize()), b(e.wrench().getEncodedSize());
      dsa_status_t status = e.dsa_status();
      status.boot_id = 0;  // random at each power-up by design: the one field two runs must not share
      status.encode(a.data(), 0, static_cast<int>(a.size()));
      e.wrench().encode(b.data(), 0, static_cast<int>(b.size()));
      bytes.insert(bytes.end(), a.begin(), a.end());
      bytes.insert(bytes.end(), b.begin(), b.end());
    }
    return bytes;
  };
  const auto first = run(), second = run();
  ASSERT_EQ(first.size(), second.size());
  EXPECT_TRUE(first == second);
}

// The gripper closing on a 30 mm box stops at 30 mm and pushes with the commanded force.
TEST(Emulator, GripperClosesOnA30mmBox) {
  Scene s = scene(true);
  const core::RobotModel m = model();
  core::RobotData d(m);
  Eigen::VectorXd q0(6);
  for (int i = 0; i < 6; ++i) q0[i] = s.robot.initial_joints[i];
  core::forward_kinematics(m, d, q0);
  const Eigen::Isometry3d tcp = core::frame_pose(m, d, m.tool_frame);
  SceneObject box;
  box.name = "box";
  box.shape.kind = ShapeKind::kBox;
  box.shape.half_extents = Eigen::Vector3d(0.01, 0.015, 0.01);  // 30 mm between the fingers (tcp y)
  box.pose = tcp * Eigen::Translation3d(0, 0, -0.012);            // centred on the finger pads
  box.friction = 0.8;
  s.objects.push_back(box);
  Emulator e(s, m, 1);
  gripper_command_t c{};
  // Runs step-data (width, speed, force) for `ticks` cycles and returns the gripper's status.
  auto run = [&](double width, double speed, double force, int ticks) {
    ++c.seq;
    c.action = gripper_command_t::ACTION_EXECUTE;
    c.mode = 3;
    c.width = width;
    c.speed = speed;
    c.force = force;
    e.set_gripper_command(c);
    for (int k = 0; k < ticks; ++k) e.tick();
    gripper_status_t st;
    e.gripper_status(c.seq, st);
    return st;
  };
  c.seq = 1;
  c.action = gripper_command_t::ACTION_HOME;
  e.set_gripper_command(c);
  for (int k = 0; k < 800; ++k) e.tick();
  gripper_status_t st;
  e.gripper_status(0, st);
  EXPECT_TRUE(st.homed);
  EXPECT_NEAR(st.width, 0.048, 1e-3);
  st = run(0.0, 0.05, 20.0, 1500);
  EXPECT_TRUE(st.grasped);
  EXPECT_FALSE(st.moving);
  EXPECT_NEAR(st.width, 0.030, 0.0015);
  EXPECT_NEAR(st.force, 20.0, 2.0);
  EXPECT_EQ(st.alarm, gripper_status_t::ALARM_NONE) << st.alarm_text;
  // Slowly, too: the push is the set force, not what a blocked velocity servo's solver iterations
  // add up to (4 N at 0.02 m/s and 10 iterations before the explicit push).
  run(0.048, 0.05, 20.0, 1000);
  st = run(0.0, 0.005, 11.0, 5000);
  EXPECT_TRUE(st.grasped);
  EXPECT_NEAR(st.width, 0.030, 0.0015);
  EXPECT_NEAR(st.force, 11.0, 0.5);
  // Force 0 is a positioning step: it stops at its width, pushing on nothing, and fingers blocked
  // short of it raise ALARM_OVERLOAD instead of grasping.
  st = run(0.040, 0.05, 0.0, 600);
  EXPECT_NEAR(st.width, 0.040, 1e-3);
  EXPECT_FALSE(st.moving);
  EXPECT_EQ(st.alarm, gripper_status_t::ALARM_NONE) << st.alarm_text;
  st = run(0.010, 0.05, 0.0, 1000);
  EXPECT_FALSE(st.grasped);
  EXPECT_NEAR(st.width, 0.030, 0.0015);
  EXPECT_TRUE(st.alarm & gripper_status_t::ALARM_OVERLOAD) << st.alarm_text;
  // Out-of-range force is refused with an alarm.
  c.seq = 50;
  c.force = 50.0;
  e.set_gripper_command(c);
  e.gripper_status(c.seq, st);
  EXPECT_TRUE(st.alarm & gripper_status_t::ALARM_BAD_COMMAND);
}

// The demonstration device: the hand holds it where commanded, its sensor reads the tool side's
// weight, and motion capture fits its pose from noisy markers.
TEST(Emulator, DemonstrationDeviceFollowsTheHandAndSensesItsWeight) {
  Scene s;
  s.name = "hdd";
  s.has_robot = false;
  s.gripper.present = false;
  s.hdd.present = true;
  s.hdd.mass = 0.8;
  s.hdd.markers = {{0, 0, -0.1}, {0.03, 0, 0.02}, {0, 0.03, 0.02}, {-0.03, 0, 0.02}};
  s.hdd.initial_pose.translation() = Eigen::Vector3d(0.4, 0.0, 0.5);
  s.ft_sensor.noise_force = 0.0;
  s.ft_sensor.noise_torque = 0.0;
  Emulator e(s, model(), 1);
  hdd_command_t c{};
  c.target.position[0] = 0.45;
  c.target.position[1] = 0.05;
  c.target.position[2] = 0.45;
  c.target.orientation[0] = 1.0;
  e.set_hdd_command(c);
  for (int k = 0; k < 3000; ++k) e.tick();
  const Eigen::Isometry3d T = e.physics().hdd_pose();
  EXPECT_LT((T.translation() - Eigen::Vector3d(0.45, 0.05, 0.45)).norm(), 2e-3);
  // At rest the tool side hangs on the sensor: its weight, in the device frame (z up here).
  EXPECT_NEAR(e.hdd_wrench().force[2], -0.8 * 9.81, 0.05);
  mocap_t frame;
  e.hdd_mocap(0, frame);
  EXPECT_EQ(frame.num_markers, 4);
  const Eigen::Vector3d fitted(frame.body_pose.position[0], frame.body_pose.position[1], frame.body_pose.position[2]);
  EXPECT_LT((fitted - T.translation()).norm(), 1e-3);
  EXPECT_GT(frame.fit_residual, 0.0);
  c.target.position[2] = std::nan("");
  EXPECT_THROW(e.set_hdd_command(c), std::invalid_argument);
}

// Brakes off, zero torque, friction and damping zero: the arm swings on its compliant gears and
// the whole drive train's energy — links (kinetic + potential), motors (kinetic), gears (spring) —
// stays constant to the integrator's tolerance.
TEST(Emulator, PassiveSwingThroughTheDriveTrainConservesEnergy) {
  Scene s = scene();
  s.physics.substeps = 4;
  core::RobotModel m = model();
  for (auto* v : {&m.drive.joint_damping, &m.drive.link_viscous, &m.drive.link_coulomb, &m.drive.motor_viscous,
                  &m.drive.motor_coulomb}) {
    v->setZero();
  }
  s.robot.initial_joints = {0.0, 0.8, 0.3, 0.5, -0.4, 0.2};
  Emulator e(s, m, 1);
  auto energy = [&] {
    Eigen::VectorXd q, qd;
    e.physics().joint_state(q, qd);
    double total = e.physics().arm_energy();
    const auto& dt = m.drive;
    for (int i = 0; i < 6; ++i) {
      const double qm = e.drive_train().motor_position()[i], qdm = e.drive_train().motor_velocity()[i];
      total += 0.5 * dt.motor_inertia[i] * qdm * qdm + 0.5 * dt.joint_stiffness[i] * std::pow(qm / dt.gear_ratio[i] - q[i], 2);
    }
    return total;
  };
  const double e0 = energy();
  double lo = e0, hi = e0;
  for (int k = 0; k < 350; ++k) {  // 0.35 s: a long swing that stops short of the joint stops
    e.set_dsa_command(command(e, Eigen::VectorXd::Zero(6), true));
    e.tick();
    lo = std::min(lo, energy());
    hi = std::max(hi, energy());
  }
  Eigen::VectorXd q, qd;
  e.physics().joint_state(q, qd);
  EXPECT_GT(std::abs(q[1] - 0.8), 0.5) << "it should have swung";
  // Measured: 0.02 J of 73 J. A wrong sign or a missing term in the coupling moves it by joules.
  EXPECT_LT(hi - lo, 0.1) << "energy " << lo << " .. " << hi << " (start " << e0 << ")";
}

// FRAMES as a calibration would give them: the base and each camera's optical frames in the world,
// the tool's frames on the flange from the model; every list accepted by the receivers' checks.
TEST(Emulator, FramesPlaceTheBaseTheCamerasAndTheTool) {
  Scene s = scene();
  s.robot.base_pose.translation() = Eigen::Vector3d(0.1, -0.2, 0.0);
  s.robot.base_pose.linear() = Eigen::AngleAxisd(0.5, Eigen::Vector3d::UnitZ()).toRotationMatrix();
  CameraSpec cam;
  cam.name = "TOP";
  cam.pose.translation() = Eigen::Vector3d(0.5, 0.0, 1.5);
  cam.pose.linear() = Eigen::AngleAxisd(3.0, Eigen::Vector3d(1, 0.1, 0).normalized()).toRotationMatrix();
  s.cameras.push_back(cam);
  Emulator e(s, model(), 1);
  frame_list_t msg;
  e.frames(4, msg);
  EXPECT_EQ(msg.seq, 4);
  EXPECT_EQ(msg.source, "sim_bridge:test");
  EXPECT_EQ(msg.num_frames, static_cast<int32_t>(msg.frames.size()));
  std::string why;
  const auto tree = FrameTree::from_message(msg, &why);
  ASSERT_TRUE(tree) << why;
  Eigen::Isometry3d got;
  ASSERT_TRUE(tree->lookup("base_link", "top_depth_optical", got, &why)) << why;
  EXPECT_TRUE(got.isApprox(s.robot.base_pose.inverse() * cam.pose, 1e-12));
  ASSERT_TRUE(tree->lookup("world", "top_rgb_optical", got, &why)) << why;
  EXPECT_TRUE(got.isApprox(cam.pose, 1e-12));
  // The URDF: the sensing frame 15.7 mm out of the flange, the TCP 150 mm beyond it, both z out.
  ASSERT_TRUE(tree->lookup("ft_sensor", "tcp", got, &why)) << why;
  EXPECT_TRUE(got.translation().isApprox(Eigen::Vector3d(0, 0, 0.15), 1e-12));
  EXPECT_TRUE(got.linear().isApprox(Eigen::Matrix3d::Identity(), 1e-12));
  EXPECT_FALSE(tree->lookup("base_link", "tcp", got, &why));  // the arm moves: no static link
}

// SIM_TRUTH: the objects where the physics has them, and the peg-hole task with the payload's peg.
TEST(Emulator, TruthCarriesTheBodiesAndThePegHole) {
  Scene s = scene();
  SceneObject box;
  box.name = "box";
  box.shape.kind = ShapeKind::kBox;
  box.shape.half_extents = Eigen::Vector3d(0.02, 0.02, 0.02);
  box.pose.translation() = Eigen::Vector3d(0.6, 0.3, 0.02);
  box.movable = true;
  box.mass = 0.1;
  s.objects.push_back(box);
  s.peg_hole.present = true;
  s.peg_hole.pose.translation() = Eigen::Vector3d(0.45, 0.0, 0.04);
  s.peg_hole.diameter = 0.026;
  s.peg_hole.depth = 0.035;
  Shape peg;
  peg.kind = ShapeKind::kCylinder;
  peg.radius = 0.0125;
  peg.half_length = 0.04;
  s.payload.mass = 0.1;
  s.payload.shape = peg;
  s.payload.shape_pose.translation() = Eigen::Vector3d(0, 0, 0.025);
  Emulator e(s, model(), 1);
  sim_truth_t t;
  e.truth(2, t);
  EXPECT_EQ(t.seq, 2);
  EXPECT_EQ(t.frame, "world");
  ASSERT_EQ(t.num_bodies, 1);
  EXPECT_EQ(t.bodies[0].name, "box");
  EXPECT_TRUE(t.bodies[0].movable);
  Eigen::Isometry3d pose;
  EXPECT_EQ(pose_from_message(t.bodies[0].pose, pose), "");
  EXPECT_LT((pose.translation() - box.pose.translation()).norm(), 1e-3);
  EXPECT_TRUE(t.has_peg_hole);
  EXPECT_DOUBLE_EQ(t.hole_pose.position[0], 0.45);
  EXPECT_DOUBLE_EQ(t.hole_diameter, 0.026);
  EXPECT_DOUBLE_EQ(t.hole_depth, 0.035);
  EXPECT_DOUBLE_EQ(t.peg_diameter, 0.025);
  EXPECT_DOUBLE_EQ(t.peg_length, 0.08);
  EXPECT_NEAR(t.peg_tip_in_tool[2], 0.065, 1e-12);
}

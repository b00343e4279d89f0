// The Bullet multibody against the core's model, the F/T sensor joint, energy, and the gripper.
#include <gtest/gtest.h>

#include <random>

#include "physics.hpp"
#include "workcell/core/dynamics.hpp"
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

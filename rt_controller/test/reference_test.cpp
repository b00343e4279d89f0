// Tests of the reference generators (JointTrajectory, CartesianPath, VelocityOtg) and the safety
// monitor (SafetyMonitor, StreamWatchdog) of rt_controller.
#include <gtest/gtest.h>

#include <atomic>
#include <cmath>
#include <cstdlib>
#include <cstring>
#include <new>
#include <limits>
#include <random>
#include <string>

#include "cartesian_path.hpp"
#include "joint_trajectory.hpp"
#include "safety.hpp"
#include "velocity_otg.hpp"
#include "workcell/core/kinematics.hpp"

using workcell::core::VectorJ;
using workcell::rt::CartesianPath;
using workcell::rt::JointTrajectory;
using workcell::rt::SafetyMonitor;
using workcell::rt::Status;
using workcell::rt::StreamWatchdog;
using workcell::rt::Vector6d;
namespace bits = workcell::rt::limit_bits;

// GCC pairs the replaced operator delete's free() with the built-in new and warns; the pair below
// is consistent (malloc/free), so that diagnostic is a false positive in this file.
#pragma GCC diagnostic ignored "-Wmismatched-new-delete"

// Counts every plain operator new of the process, so a test can assert that the per-cycle
// functions never touch the heap.
static std::atomic<long> g_allocations{0};
void* operator new(std::size_t n) {
  ++g_allocations;
  if (void* p = std::malloc(n ? n : 1)) return p;
  throw std::bad_alloc();
}
void operator delete(void* p) noexcept { std::free(p); }
void operator delete(void* p, std::size_t) noexcept { std::free(p); }

namespace {

constexpr double kNaN = std::numeric_limits<double>::quiet_NaN();

// A trajectory message with `knots` knots of `dof` joints; values are smooth but not trivial.
workcell::joint_trajectory_t make_trajectory(int knots, int dof, bool with_acc) {
  workcell::joint_trajectory_t msg;
  msg.utime = 0;
  msg.num_joints = dof;
  msg.num_knots = knots;
  for (int j = 0; j < dof; ++j) msg.joint_names.push_back("joint_" + std::to_string(j + 1));
  double t = 0.0;
  for (int k = 0; k < knots; ++k) {
    msg.time_from_start.push_back(t);
    t += 0.3 + 0.1 * (k % 3);  // uneven segment lengths
    std::vector<double> p(dof), v(dof), a(dof);
    for (int j = 0; j < dof; ++j) {
      p[j] = 0.5 * std::sin(0.7 * k + j);
      v[j] = 0.8 * std::cos(1.3 * k - j);
      a[j] = with_acc ? 2.0 * std::sin(2.1 * k + 0.5 * j) : 0.0;
    }
    msg.positions.push_back(p);
    msg.velocities.push_back(v);
    msg.accelerations.push_back(a);
  }
  return msg;
}

// configure() must throw std::invalid_argument whose message contains `expected`.
void expect_rejected(JointTrajectory& traj, const workcell::joint_trajectory_t& msg, int dof,
                     const std::string& expected) {
  try {
    traj.configure(msg, dof);
    ADD_FAILURE() << "accepted; expected an error containing '" << expected << "'";
  } catch (const std::invalid_argument& e) {
    EXPECT_NE(std::string(e.what()).find(expected), std::string::npos) << e.what();
  }
}

}  // namespace

// ---------------------------------------------------------------- JointTrajectory

TEST(JointTrajectory, CubicPassesThroughKnotsExactly) {
  const auto msg = make_trajectory(6, 6, false);
  JointTrajectory traj;
  traj.configure(msg, 6);
  EXPECT_EQ(traj.interpolation(), JointTrajectory::Interpolation::kCubic);
  EXPECT_DOUBLE_EQ(traj.duration(), msg.time_from_start.back());
  VectorJ q, qd, qdd;
  for (int k = 0; k < 6; ++k) {
    traj.sample(msg.time_from_start[k], q, qd, qdd);
    ASSERT_EQ(q.size(), 6);
    for (int j = 0; j < 6; ++j) {
      EXPECT_NEAR(q[j], msg.positions[k][j], 1e-12) << "knot " << k << " joint " << j;
      if (k < 5) {
        EXPECT_NEAR(qd[j], msg.velocities[k][j], 1e-12) << "knot " << k << " joint " << j;
      }
    }
  }
}

TEST(JointTrajectory, CubicIsContinuousAndDerivativesAreConsistent) {
  const auto msg = make_trajectory(5, 6, false);
  JointTrajectory traj;
  traj.configure(msg, 6);
  VectorJ q0, qd0, qdd0, q1, qd1, qdd1, qm, qdm, qddm;
  // Left and right limits at interior knots agree in q and qd (C1).
  for (int k = 1; k < 4; ++k) {
    const double t = msg.time_from_start[k];
    traj.sample(t - 1e-9, q0, qd0, qdd0);
    traj.sample(t + 1e-9, q1, qd1, qdd1);
    EXPECT_LT((q1 - q0).cwiseAbs().maxCoeff(), 1e-7) << "knot " << k;
    EXPECT_LT((qd1 - qd0).cwiseAbs().maxCoeff(), 1e-6) << "knot " << k;
  }
  // qd and qdd are the time derivatives of q and qd (central differences inside segments).
  const double h = 1e-6;
  for (double t = 0.05; t < traj.duration(); t += 0.137) {
    traj.sample(t - h, q0, qd0, qdd0);
    traj.sample(t + h, q1, qd1, qdd1);
    traj.sample(t, qm, qdm, qddm);
    EXPECT_LT(((q1 - q0) / (2 * h) - qdm).cwiseAbs().maxCoeff(), 1e-5) << "t " << t;
    EXPECT_LT(((qd1 - qd0) / (2 * h) - qddm).cwiseAbs().maxCoeff(), 1e-4) << "t " << t;
  }
}

TEST(JointTrajectory, QuinticMatchesAccelerationsAndIsC2) {
  const auto msg = make_trajectory(5, 6, true);
  JointTrajectory traj;
  traj.configure(msg, 6);
  EXPECT_EQ(traj.interpolation(), JointTrajectory::Interpolation::kQuintic);
  VectorJ q, qd, qdd, q0, qd0, qdd0, q1, qd1, qdd1;
  for (int k = 0; k < 4; ++k) {
    traj.sample(msg.time_from_start[k], q, qd, qdd);
    for (int j = 0; j < 6; ++j) {
      EXPECT_NEAR(q[j], msg.positions[k][j], 1e-12);
      EXPECT_NEAR(qd[j], msg.velocities[k][j], 1e-11);
      EXPECT_NEAR(qdd[j], msg.accelerations[k][j], 1e-10);
    }
  }
  for (int k = 1; k < 4; ++k) {
    const double t = msg.time_from_start[k];
    traj.sample(t - 1e-9, q0, qd0, qdd0);
    traj.sample(t + 1e-9, q1, qd1, qdd1);
    EXPECT_LT((q1 - q0).cwiseAbs().maxCoeff(), 1e-7);
    EXPECT_LT((qd1 - qd0).cwiseAbs().maxCoeff(), 1e-6);
    EXPECT_LT((qdd1 - qdd0).cwiseAbs().maxCoeff(), 1e-5) << "acceleration jumps at knot " << k;
  }
  const double h = 1e-6;
  for (double t = 0.05; t < traj.duration(); t += 0.137) {
    traj.sample(t - h, q0, qd0, qdd0);
    traj.sample(t + h, q1, qd1, qdd1);
    traj.sample(t, q, qd, qdd);
    EXPECT_LT(((q1 - q0) / (2 * h) - qd).cwiseAbs().maxCoeff(), 1e-5) << "t " << t;
    EXPECT_LT(((qd1 - qd0) / (2 * h) - qdd).cwiseAbs().maxCoeff(), 1e-4) << "t " << t;
  }
  // The same knots without accelerations interpolate cubically, whose acceleration does jump:
  // the C2 check above is not trivially satisfied.
  auto cubic = msg;
  for (auto& row : cubic.accelerations) std::fill(row.begin(), row.end(), 0.0);
  traj.configure(cubic, 6);
  traj.sample(msg.time_from_start[2] - 1e-9, q0, qd0, qdd0);
  traj.sample(msg.time_from_start[2] + 1e-9, q1, qd1, qdd1);
  EXPECT_GT((qdd1 - qdd0).cwiseAbs().maxCoeff(), 0.1);
}

TEST(JointTrajectory, HoldsTheEndsAndSingleKnot) {
  const auto msg = make_trajectory(4, 6, true);
  JointTrajectory traj;
  traj.configure(msg, 6);
  VectorJ q, qd, qdd;
  for (double t : {traj.duration() + 1e-9, traj.duration() + 5.0, 1e9}) {
    traj.sample(t, q, qd, qdd);
    for (int j = 0; j < 6; ++j) EXPECT_EQ(q[j], msg.positions[3][j]);
    EXPECT_EQ(qd.cwiseAbs().maxCoeff(), 0.0);
    EXPECT_EQ(qdd.cwiseAbs().maxCoeff(), 0.0);
  }
  for (double t : {-1.0, kNaN}) {
    traj.sample(t, q, qd, qdd);
    for (int j = 0; j < 6; ++j) EXPECT_EQ(q[j], msg.positions[0][j]);
    EXPECT_EQ(qd.cwiseAbs().maxCoeff(), 0.0);
  }
  const auto one = make_trajectory(1, 6, false);
  traj.configure(one, 6);
  EXPECT_EQ(traj.duration(), 0.0);
  traj.sample(0.5, q, qd, qdd);
  for (int j = 0; j < 6; ++j) EXPECT_EQ(q[j], one.positions[0][j]);
}

TEST(JointTrajectory, AccelerationsAbsentOrNaNMeanCubic) {
  JointTrajectory traj;
  auto msg = make_trajectory(3, 6, true);
  msg.accelerations.clear();
  traj.configure(msg, 6);
  EXPECT_EQ(traj.interpolation(), JointTrajectory::Interpolation::kCubic);
  msg = make_trajectory(3, 6, true);
  for (auto& row : msg.accelerations) std::fill(row.begin(), row.end(), kNaN);
  traj.configure(msg, 6);
  EXPECT_EQ(traj.interpolation(), JointTrajectory::Interpolation::kCubic);
}

TEST(JointTrajectory, RejectsBadTrajectoriesWithMessages) {
  JointTrajectory traj;
  const auto good = make_trajectory(5, 6, false);
  traj.configure(good, 6);

  expect_rejected(traj, good, 5, "num_joints 6 does not match the robot's 5 joints");
  auto m = good;
  m.time_from_start[3] = m.time_from_start[2];
  char expected[96];
  std::snprintf(expected, sizeof expected, "knot 3 time %g s is not after knot 2's %g s", m.time_from_start[3],
                m.time_from_start[2]);
  expect_rejected(traj, m, 6, expected);
  m = good;
  m.time_from_start[0] = 0.1;
  expect_rejected(traj, m, 6, "knot 0 time 0.1 s is not 0");
  m = good;
  m.positions[2][4] = kNaN;
  expect_rejected(traj, m, 6, "positions of knot 2 joint 5 is nan");
  m = good;
  m.velocities[1].pop_back();
  expect_rejected(traj, m, 6, "velocities of knot 1 has 5 entries");
  m = good;
  m.time_from_start.pop_back();
  expect_rejected(traj, m, 6, "time_from_start has 4 entries");
  m = make_trajectory(0, 6, false);
  expect_rejected(traj, m, 6, "no knots");
  m = good;
  m.accelerations[1][1] = kNaN;
  m.accelerations[0][0] = 1.0;
  expect_rejected(traj, m, 6, "partly NaN");
  m = make_trajectory(JointTrajectory::kMaxKnots + 1, 2, false);
  expect_rejected(traj, m, 2, "4097 knots exceed the capacity of 4096");

  // The rejected messages left the good trajectory in place.
  EXPECT_EQ(traj.num_knots(), 5);
  EXPECT_EQ(traj.dof(), 6);
  VectorJ q, qd, qdd;
  traj.sample(good.time_from_start[4], q, qd, qdd);
  EXPECT_NEAR(q[0], good.positions[4][0], 1e-12);
}

TEST(JointTrajectory, CapacityIsUsable) {
  JointTrajectory traj;
  const auto big = make_trajectory(JointTrajectory::kMaxKnots, 6, true);
  traj.configure(big, 6);
  VectorJ q, qd, qdd;
  traj.sample(big.time_from_start[4000], q, qd, qdd);
  EXPECT_NEAR(q[3], big.positions[4000][3], 1e-12);
}

// ---------------------------------------------------------------- SafetyMonitor

namespace {

const workcell::core::RobotModel& robot() {
  static const workcell::core::RobotModel model = workcell::core::load_default_robot_model();
  return model;
}

workcell::rt::SafetyConfig cell_config() {
  workcell::rt::SafetyConfig c;
  c.use_keep_in = true;
  c.keep_in.name = "cell";
  c.keep_in.pose.translation() = Eigen::Vector3d(0.2, 0.0, 0.4);
  c.keep_in.half_extents = Eigen::Vector3d(0.8, 0.8, 0.8);
  workcell::rt::SafetyBox fixture;
  fixture.name = "fixture";
  fixture.pose.translation() = Eigen::Vector3d(0.5, -0.3, 0.1);
  fixture.half_extents = Eigen::Vector3d(0.1, 0.1, 0.1);
  c.keep_out.push_back(fixture);
  return c;
}

struct SafetyFixture : ::testing::Test {
  void SetUp() override {
    monitor.configure(robot(), cell_config());
    q = VectorJ::Zero(6);
    qd = VectorJ::Zero(6);
    tau = VectorJ::Zero(6);
    tcp = Eigen::Vector3d(0.4, 0.0, 0.4);
  }
  Status run() { return monitor.check(q, qd, tau, tcp, violated, reason, sizeof reason); }

  SafetyMonitor monitor;
  VectorJ q, qd, tau;
  Eigen::Vector3d tcp;
  uint32_t violated = 0xffffffff;
  char reason[SafetyMonitor::kReasonCapacity];
};

bool contains(const char* text, const char* part) { return std::strstr(text, part) != nullptr; }

}  // namespace

TEST_F(SafetyFixture, NominalIsOk) {
  EXPECT_EQ(run(), Status::kOk);
  EXPECT_EQ(violated, 0u);
  EXPECT_STREQ(reason, "");
  // At the limits exactly is still fine.
  q = monitor.upper();
  qd = monitor.velocity_limit();
  tau = -monitor.motor_torque_limit();
  EXPECT_EQ(run(), Status::kOk) << reason;
}

TEST_F(SafetyFixture, LimitsComeFromTheModel) {
  for (int j = 0; j < 6; ++j) {
    EXPECT_EQ(monitor.lower()[j], robot().joints[j].lower);
    EXPECT_EQ(monitor.upper()[j], robot().joints[j].upper);
    EXPECT_EQ(monitor.velocity_limit()[j], robot().joints[j].velocity_limit);
    EXPECT_EQ(monitor.motor_torque_limit()[j], robot().drive.motor_torque_limit[j]);
  }
}

TEST_F(SafetyFixture, PositionBeyondLimit) {
  q[2] = monitor.upper()[2] + 0.05;
  EXPECT_EQ(run(), Status::kInfeasible);
  EXPECT_EQ(violated, bits::kJointPosition);
  EXPECT_TRUE(contains(reason, "joint_3 position 3.768 rad beyond upper limit 3.718")) << reason;
  q[2] = 0.0;
  q[0] = monitor.lower()[0] - 0.01;
  EXPECT_EQ(run(), Status::kInfeasible);
  EXPECT_TRUE(contains(reason, "joint_1 position") && contains(reason, "lower limit")) << reason;
}

TEST_F(SafetyFixture, VelocityBeyondLimit) {
  qd[2] = -7.9;
  EXPECT_EQ(run(), Status::kInfeasible);
  EXPECT_EQ(violated, bits::kJointVelocity);
  EXPECT_STREQ(reason, "joint_3 velocity -7.9 rad/s beyond 7.156");
}

TEST_F(SafetyFixture, MotorTorqueBeyondLimit) {
  tau[1] = 2.5;  // joint_2 motor limit 2.4 N.m
  EXPECT_EQ(run(), Status::kInfeasible);
  EXPECT_EQ(violated, bits::kJointTorque);
  EXPECT_STREQ(reason, "joint_2 motor torque 2.5 N.m beyond 2.4");
}

TEST_F(SafetyFixture, TcpOutsideKeepIn) {
  tcp = Eigen::Vector3d(1.05, 0.0, 0.4);  // cell spans x in [-0.6, 1.0]
  EXPECT_EQ(run(), Status::kInfeasible);
  EXPECT_EQ(violated, bits::kWorkspace);
  EXPECT_TRUE(contains(reason, "outside keep-in box 'cell'")) << reason;
  tcp = Eigen::Vector3d(0.99, 0.79, 1.19);  // just inside
  EXPECT_EQ(run(), Status::kOk) << reason;
}

TEST_F(SafetyFixture, TcpInsideKeepOut) {
  tcp = Eigen::Vector3d(0.55, -0.25, 0.15);
  EXPECT_EQ(run(), Status::kInfeasible);
  EXPECT_EQ(violated, bits::kWorkspace);
  EXPECT_STREQ(reason, "TCP (0.550, -0.250, 0.150) m inside keep-out box 'fixture'");
  tcp = Eigen::Vector3d(0.55, -0.25, 0.25);  // above the fixture
  EXPECT_EQ(run(), Status::kOk) << reason;
}

TEST(Safety, RotatedKeepOutBox) {
  auto config = cell_config();
  config.keep_out[0].pose.linear() = Eigen::AngleAxisd(M_PI / 4, Eigen::Vector3d::UnitZ()).toRotationMatrix();
  config.keep_out[0].half_extents = Eigen::Vector3d(0.2, 0.02, 0.1);  // a thin wall along x' = (1, 1)/sqrt 2
  SafetyMonitor monitor;
  monitor.configure(robot(), config);
  const VectorJ z = VectorJ::Zero(6);
  uint32_t violated = 0;
  char reason[128];
  const Eigen::Vector3d c(0.5, -0.3, 0.1);
  // On the wall's diagonal: inside. Same offset along the other diagonal: outside.
  EXPECT_EQ(monitor.check(z, z, z, c + Eigen::Vector3d(0.1, 0.1, 0.0), violated, reason, 128), Status::kInfeasible);
  EXPECT_EQ(monitor.check(z, z, z, c + Eigen::Vector3d(0.1, -0.1, 0.0), violated, reason, 128), Status::kOk);
}

TEST_F(SafetyFixture, NaNIsBadInput) {
  q[4] = kNaN;
  EXPECT_EQ(run(), Status::kBadInput);
  EXPECT_EQ(violated, bits::kJointPosition);
  EXPECT_TRUE(contains(reason, "joint_5 position reference is nan")) << reason;
  q[4] = 0.0;
  qd[0] = kNaN;
  EXPECT_EQ(run(), Status::kBadInput);
  EXPECT_EQ(violated, bits::kJointVelocity);
  qd[0] = 0.0;
  tau[5] = -std::numeric_limits<double>::infinity();
  EXPECT_EQ(run(), Status::kBadInput);
  EXPECT_EQ(violated, bits::kJointTorque);
  tau[5] = 0.0;
  tcp.y() = kNaN;
  EXPECT_EQ(run(), Status::kBadInput);
  EXPECT_EQ(violated, bits::kWorkspace);
  tcp.y() = 0.0;
  q.resize(5);
  EXPECT_EQ(run(), Status::kBadInput);
  EXPECT_TRUE(contains(reason, "sizes 5/6/6")) << reason;
}

TEST_F(SafetyFixture, SeveralViolationsSetAllBits) {
  q[0] = 4.0;
  qd[3] = 20.0;
  tcp.x() = 2.0;
  EXPECT_EQ(run(), Status::kInfeasible);
  EXPECT_EQ(violated, bits::kJointPosition | bits::kJointVelocity | bits::kWorkspace);
  EXPECT_TRUE(contains(reason, "joint_1 position")) << reason;
  EXPECT_TRUE(contains(reason, "(+2 more)")) << reason;
}

TEST_F(SafetyFixture, ReasonNeverOverflowsTheBuffer) {
  qd[2] = 9.0;
  char small[12];
  std::memset(small, 'x', sizeof small);
  EXPECT_EQ(monitor.check(q, qd, tau, tcp, violated, small, 8), Status::kInfeasible);
  EXPECT_EQ(std::strlen(small), 7u);
  EXPECT_EQ(small[8], 'x');  // beyond the declared capacity: untouched
  EXPECT_EQ(monitor.check(q, qd, tau, tcp, violated, nullptr, 0), Status::kInfeasible);
  EXPECT_EQ(violated, bits::kJointVelocity);
}

TEST_F(SafetyFixture, ClampIntoLimits) {
  q[1] = 3.0;   // above 2.5307
  qd[1] = 1.0;  // outward at the limit: zeroed
  q[2] = -2.0;  // below -1.2217
  qd[2] = 0.5;  // inward: kept
  qd[3] = -50.0;
  EXPECT_TRUE(monitor.clamp(q, qd));
  EXPECT_EQ(q[1], monitor.upper()[1]);
  EXPECT_EQ(qd[1], 0.0);
  EXPECT_EQ(q[2], monitor.lower()[2]);
  EXPECT_EQ(qd[2], 0.5);
  EXPECT_EQ(qd[3], -monitor.velocity_limit()[3]);
  EXPECT_EQ(run(), Status::kOk) << reason;
  EXPECT_FALSE(monitor.clamp(q, qd));  // already inside: unchanged
}

// Motor torques beyond the limit are clamped to it (sign kept), a NaN becomes no torque; the
// reason names the first clamped joint.
TEST_F(SafetyFixture, ClampTorqueIntoTheMotorLimits) {
  EXPECT_FALSE(monitor.clamp_torque(tau, reason, sizeof reason));
  tau[1] = -5.0;  // joint_2's motor: 2.4 N.m
  tau[2] = 1.0;   // within joint_3's 1.2
  tau[5] = std::numeric_limits<double>::quiet_NaN();
  EXPECT_TRUE(monitor.clamp_torque(tau, reason, sizeof reason));
  EXPECT_EQ(tau[1], -monitor.motor_torque_limit()[1]);
  EXPECT_EQ(tau[2], 1.0);
  EXPECT_EQ(tau[5], 0.0);
  EXPECT_TRUE(contains(reason, "joint_2 motor torque -5 N.m clamped to -2.4")) << reason;
  EXPECT_EQ(run(), Status::kOk) << reason;
}

TEST(Safety, MarginAndScalesShrinkTheLimits) {
  auto config = cell_config();
  config.joint_position_margin = 0.1;
  config.velocity_scale = 0.5;
  config.torque_scale = 0.25;
  SafetyMonitor monitor;
  monitor.configure(robot(), config);
  EXPECT_NEAR(monitor.upper()[0], robot().joints[0].upper - 0.1, 1e-15);
  EXPECT_NEAR(monitor.lower()[0], robot().joints[0].lower + 0.1, 1e-15);
  EXPECT_NEAR(monitor.velocity_limit()[2], 0.5 * robot().joints[2].velocity_limit, 1e-15);
  EXPECT_NEAR(monitor.motor_torque_limit()[1], 0.6, 1e-15);
}

TEST(Safety, ConfigureRejectsBadZonesAndScales) {
  SafetyMonitor monitor;
  auto config = cell_config();
  config.keep_out[0].half_extents.y() = 0.0;
  try {
    monitor.configure(robot(), config);
    ADD_FAILURE() << "accepted a flat box";
  } catch (const std::invalid_argument& e) {
    EXPECT_TRUE(contains(e.what(), "keep-out box 'fixture' half_extents")) << e.what();
  }
  config = cell_config();
  config.velocity_scale = 0.0;
  EXPECT_THROW(monitor.configure(robot(), config), std::invalid_argument);
  config = cell_config();
  config.joint_position_margin = 10.0;
  EXPECT_THROW(monitor.configure(robot(), config), std::invalid_argument);
  EXPECT_FALSE(monitor.configured());
  const VectorJ z = VectorJ::Zero(6);
  uint32_t violated = 0;
  EXPECT_EQ(monitor.check(z, z, z, Eigen::Vector3d::Zero(), violated, nullptr, 0), Status::kBadInput);
}

TEST(Safety, ControlPointsOfTheCapsules) {
  const auto& model = robot();
  workcell::core::RobotData data(model);
  VectorJ q = VectorJ::Zero(6);
  q[2] = -0.3;
  q[4] = -1.0;
  workcell::core::forward_kinematics(model, data, q);
  // The tool capsule's far end in the base frame.
  const workcell::core::Capsule* tool = nullptr;
  for (const auto& c : model.collision)
    if (c.name == "tool") tool = &c;
  ASSERT_NE(tool, nullptr);
  const Eigen::Vector3d tip = data.link_rotation[tool->link] * tool->b + data.link_position[tool->link];
  const Eigen::Vector3d axis = data.link_rotation[tool->link] * (tool->b - tool->a).normalized();

  // A small box beyond the tip, on the capsule's axis, aligned with it.
  auto config = cell_config();
  config.keep_in.half_extents = Eigen::Vector3d(2.0, 2.0, 2.0);
  config.keep_out[0].pose.linear() = Eigen::Quaterniond::FromTwoVectors(Eigen::Vector3d::UnitZ(), axis).toRotationMatrix();
  config.keep_out[0].pose.translation() = tip + axis * (tool->radius + 0.05);
  config.keep_out[0].half_extents = Eigen::Vector3d(0.03, 0.03, 0.03);  // 2 cm beyond the capsule's skin
  SafetyMonitor monitor;
  monitor.configure(model, config);
  uint32_t violated = 0;
  char reason[128];
  EXPECT_EQ(monitor.check_control_points(data, violated, reason, 128), Status::kOk) << reason;
  config.keep_out[0].half_extents = Eigen::Vector3d(0.03, 0.03, 0.06);  // now reaches into the radius
  monitor.configure(model, config);
  EXPECT_EQ(monitor.check_control_points(data, violated, reason, 128), Status::kInfeasible);
  EXPECT_EQ(violated, bits::kWorkspace);
  EXPECT_TRUE(contains(reason, "tool end b") && contains(reason, "keep-out box 'fixture'")) << reason;

  // Keep-in: a big axis-aligned box whose face lies 2 cm past the tip's centre (inside the tool
  // capsule's radius), on the side where the tip sticks out furthest: the centre point is inside,
  // the capsule is not.
  Eigen::Vector3d out = Eigen::Vector3d::Zero();
  double best = -1e9;
  for (int d = 0; d < 6; ++d) {
    const Eigen::Vector3d dir = (d < 3 ? 1.0 : -1.0) * Eigen::Vector3d::Unit(d % 3);
    double ahead = -1e9;  // how far the other control points reach past the tip along dir
    for (const auto& c : model.collision)
      for (const Eigen::Vector3d& e : {c.a, c.b}) {
        const Eigen::Vector3d p = data.link_rotation[c.link] * e + data.link_position[c.link];
        if (&c != tool || e != tool->b) ahead = std::max(ahead, dir.dot(p - tip) + c.radius);
      }
    if (-ahead > best) best = -ahead, out = dir;
  }
  ASSERT_GT(best, -0.02) << "no side where the tool tip is the foremost control point";
  config.keep_out.clear();
  config.keep_in.pose = Eigen::Isometry3d::Identity();
  config.keep_in.half_extents = Eigen::Vector3d(2.0, 2.0, 2.0);
  config.keep_in.pose.translation() = tip + out * (0.02 - 2.0);
  monitor.configure(model, config);
  EXPECT_EQ(monitor.check_control_points(data, violated, reason, 128), Status::kInfeasible);
  EXPECT_TRUE(contains(reason, "tool end b") && contains(reason, "outside keep-in box 'cell'")) << reason;
  config.keep_in.pose.translation() = tip + out * (tool->radius + 0.01 - 2.0);
  monitor.configure(model, config);
  EXPECT_EQ(monitor.check_control_points(data, violated, reason, 128), Status::kOk) << reason;
}

TEST(StreamWatchdog, Staleness) {
  StreamWatchdog dog;
  EXPECT_TRUE(dog.stale(0, 100000));  // never fed
  dog.fed(1000000);
  EXPECT_FALSE(dog.stale(1000000, 100000));
  EXPECT_FALSE(dog.stale(1100000, 100000));
  EXPECT_TRUE(dog.stale(1100001, 100000));
  dog.fed(1150000);
  EXPECT_FALSE(dog.stale(1200000, 100000));
  dog.reset();
  EXPECT_TRUE(dog.stale(1200000, 100000));
}

// ---------------------------------------------------------------- VelocityOtg

namespace {
workcell::rt::VelocityOtg make_otg() {
  workcell::rt::VelocityOtg otg;
  Vector6d vmax, amax;
  vmax << 0.25, 0.25, 0.25, 1.0, 1.0, 1.0;
  amax << 1.0, 1.0, 2.0, 4.0, 4.0, 4.0;
  otg.configure(vmax, amax);
  return otg;
}
}  // namespace

TEST(VelocityOtg, LimitsAreNeverExceeded) {
  auto otg = make_otg();
  const double dt = 0.001;
  std::mt19937 rng(7);
  std::uniform_real_distribution<double> u(-2.0, 2.0);
  Vector6d target = Vector6d::Zero(), v, prev = Vector6d::Zero();
  for (int i = 0; i < 20000; ++i) {
    if (i % 150 == 0)
      for (int a = 0; a < 6; ++a) target[a] = u(rng);
    otg.update(target, dt, v);
    for (int a = 0; a < 6; ++a) {
      ASSERT_LE(std::abs(v[a]), otg.velocity_limit()[a] * (1 + 1e-12)) << "step " << i;
      ASSERT_LE(std::abs(v[a] - prev[a]), otg.acceleration_limit()[a] * dt * (1 + 1e-9)) << "step " << i;
    }
    prev = v;
  }
}

TEST(VelocityOtg, ReachesTargetAlongAStraightLine) {
  auto otg = make_otg();
  Vector6d target, v;
  target << 0.1, -0.05, 0.0, 0.0, 0.0, 0.5;
  // x needs 0.1 m/s / 1 m/s^2 = 100 steps, wz 0.5 / 4 = 125 steps: synchronised, both take 125.
  int steps = 0;
  Status s = Status::kLimited;
  while (s != Status::kOk && steps < 1000) {
    s = otg.update(target, 0.001, v);
    ++steps;
    // Synchronised: every intermediate output is a multiple of the target.
    EXPECT_NEAR(v[0] * target[5] - v[5] * target[0], 0.0, 1e-12);
  }
  EXPECT_EQ(steps, 125);
  EXPECT_EQ(v, target);
}

TEST(VelocityOtg, SaturatesKeepingDirection) {
  auto otg = make_otg();
  Vector6d target, v;
  target << 1.0, 0.5, 0.0, 0.0, 0.0, 0.0;  // 4x the x limit
  Status s = Status::kOk;
  for (int i = 0; i < 2000; ++i) s = otg.update(target, 0.001, v);
  EXPECT_EQ(s, Status::kLimited);
  EXPECT_NEAR(v[0], 0.25, 1e-12);
  EXPECT_NEAR(v[1], 0.125, 1e-12);
}

TEST(VelocityOtg, StopTakesVelocityOverAcceleration) {
  auto otg = make_otg();
  Vector6d start = Vector6d::Zero(), v;
  start[0] = 0.2;  // 0.2 m/s at 1 m/s^2: 0.2 s
  otg.reset(start);
  EXPECT_NEAR(otg.stop_time(), 0.2, 1e-15);
  otg.stop();
  const double dt = 0.001;
  int steps = 0;
  Vector6d target = Vector6d::Constant(0.1);  // ignored while stopping
  while (!otg.at_rest() && steps < 10000) {
    otg.update(target, dt, v);
    ++steps;
  }
  EXPECT_NEAR(steps * dt, 0.2, dt + 1e-12);

  // Several axes: the slowest one sets the time and the twist keeps its direction.
  start << 0.2, 0.1, 0.0, 0.0, 0.0, 1.0;  // x: 0.2 s, y: 0.1 s, wz: 0.25 s
  otg.reset(start);
  otg.stop();
  steps = 0;
  while (!otg.at_rest() && steps < 10000) {
    otg.update(target, dt, v);
    ++steps;
    EXPECT_NEAR(v[0] * start[5] - v[5] * start[0], 0.0, 1e-12);
    EXPECT_NEAR(v[1] * start[0] - v[0] * start[1], 0.0, 1e-12);
  }
  EXPECT_NEAR(steps * dt, 0.25, dt + 1e-12);
  EXPECT_EQ(v, Vector6d::Zero());
  EXPECT_TRUE(otg.stopping());
  otg.reset(Vector6d::Zero());  // clears the stop
  EXPECT_EQ(otg.update(Vector6d::Constant(0.0005), dt, v), Status::kOk);
}

TEST(VelocityOtg, BadInputChangesNothing) {
  auto otg = make_otg();
  Vector6d target = Vector6d::Constant(0.1), v;
  otg.update(target, 0.001, v);
  const Vector6d before = v;
  target[2] = kNaN;
  EXPECT_EQ(otg.update(target, 0.001, v), Status::kBadInput);
  EXPECT_EQ(v, before);
  EXPECT_EQ(otg.update(Vector6d::Zero(), 0.0, v), Status::kBadInput);
  EXPECT_EQ(otg.update(Vector6d::Zero(), kNaN, v), Status::kBadInput);
  EXPECT_EQ(otg.velocity(), before);
  Vector6d bad = Vector6d::Constant(1.0);
  bad[4] = 0.0;
  workcell::rt::VelocityOtg other;
  EXPECT_THROW(other.configure(bad, bad), std::invalid_argument);
}

TEST(JointVelocityOtg, StopsAJointMotionSmoothly) {
  const auto& model = robot();
  workcell::rt::JointVelocityOtg otg;
  const VectorJ amax = VectorJ::Constant(6, 10.0);
  otg.configure(model.velocity_limits(), amax);
  VectorJ v0(6), v;
  v0 << 1.0, -2.0, 0.5, 3.0, 0.0, 1.0;  // joint_4 at 3 rad/s: 0.3 s
  otg.reset(v0);
  otg.stop();
  const double dt = 0.001;
  int steps = 0;
  VectorJ prev = v0;
  while (!otg.at_rest() && steps < 10000) {
    ASSERT_NE(otg.update(VectorJ::Zero(6), dt, v), Status::kBadInput);
    ++steps;
    EXPECT_LE((v - prev).cwiseAbs().maxCoeff(), 10.0 * dt * (1 + 1e-9));
    prev = v;
  }
  EXPECT_NEAR(steps * dt, 0.3, dt + 1e-12);
  EXPECT_EQ(v.size(), 6);
  EXPECT_EQ(v.cwiseAbs().maxCoeff(), 0.0);
  VectorJ wrong = VectorJ::Zero(5);
  otg.reset(VectorJ::Zero(6));
  EXPECT_EQ(otg.update(wrong, dt, v), Status::kBadInput);
}

// ---------------------------------------------------------------- CartesianPath

namespace {
Eigen::Isometry3d make_pose(const Eigen::Vector3d& p, double angle, const Eigen::Vector3d& axis) {
  Eigen::Isometry3d x = Eigen::Isometry3d::Identity();
  x.linear() = Eigen::AngleAxisd(angle, axis.normalized()).toRotationMatrix();
  x.translation() = p;
  return x;
}

// Three key points: a 0.3 m move with a 90 degree turn about z, then a 0.2 m move with a tilt.
struct PathFixture : ::testing::Test {
  void SetUp() override {
    poses = {make_pose({0.4, 0.0, 0.3}, 0.0, Eigen::Vector3d::UnitZ()),
             make_pose({0.4, 0.3, 0.3}, M_PI / 2, Eigen::Vector3d::UnitZ()),
             make_pose({0.5, 0.3, 0.12}, 0.6, Eigen::Vector3d(1, 1, 0))};
    times = {0.0, 1.0, 1.8};
    path.configure(poses, times);
  }
  std::vector<Eigen::Isometry3d> poses;
  std::vector<double> times;
  CartesianPath path;
};
}  // namespace

TEST_F(PathFixture, EndpointsAndKeyPoints) {
  Eigen::Isometry3d x;
  Vector6d twist;
  EXPECT_DOUBLE_EQ(path.duration(), 1.8);
  for (int k = 0; k < 3; ++k) {
    path.sample(times[k], x, twist);
    EXPECT_TRUE(x.isApprox(poses[k], 1e-12)) << "key point " << k;
    EXPECT_EQ(twist, Vector6d::Zero()) << "key point " << k;
  }
  path.sample(10.0, x, twist);
  EXPECT_TRUE(x.isApprox(poses[2], 1e-12));
  EXPECT_EQ(twist, Vector6d::Zero());
  path.sample(-1.0, x, twist);
  EXPECT_TRUE(x.isApprox(poses[0], 1e-12));
}

TEST_F(PathFixture, StopsAtEveryKeyPoint) {
  Eigen::Isometry3d x;
  Vector6d twist;
  for (int k = 0; k < 3; ++k)
    for (double dt : {-1e-3, 1e-3}) {
      path.sample(times[k] + dt, x, twist);
      EXPECT_LT(twist.norm(), 1e-4) << "key point " << k << " dt " << dt;  // ~ 30 dt^2 / h^2
    }
}

TEST_F(PathFixture, StraightLinesAndPeakSpeed) {
  Eigen::Isometry3d x;
  Vector6d twist;
  double peak = 0.0, t_peak = 0.0;
  for (double t = 0.0; t <= 1.0; t += 1e-4) {
    path.sample(t, x, twist);
    // On the segment's line x = 0.4, z = 0.3, moving along +y only.
    EXPECT_NEAR(x.translation().x(), 0.4, 1e-12);
    EXPECT_NEAR(x.translation().z(), 0.3, 1e-12);
    EXPECT_GE(twist[1], -1e-12);
    if (twist.head<3>().norm() > peak) peak = twist.head<3>().norm(), t_peak = t;
  }
  EXPECT_NEAR(peak, CartesianPath::kPeakSpeedFactor * 0.3 / 1.0, 1e-6);
  EXPECT_NEAR(t_peak, 0.5, 1e-3);
}

TEST_F(PathFixture, OrientationSlerpAndAngularVelocity) {
  Eigen::Isometry3d x, x0, x1;
  Vector6d twist, unused;
  path.sample(0.5, x, twist);  // s = 0.5 at mid-segment: half of the 90 degree turn
  EXPECT_TRUE(x.linear().isApprox(Eigen::AngleAxisd(M_PI / 4, Eigen::Vector3d::UnitZ()).toRotationMatrix(), 1e-12));
  EXPECT_NEAR(twist[5], 1.875 * (M_PI / 2), 1e-9);
  // Twist = finite difference of the pose, both segments (the second rotates about a tilted axis).
  const double h = 1e-6;
  for (double t : {0.2, 0.7, 1.1, 1.4, 1.75}) {
    path.sample(t - h, x0, unused);
    path.sample(t + h, x1, unused);
    path.sample(t, x, twist);
    const Eigen::Vector3d v = (x1.translation() - x0.translation()) / (2 * h);
    const Eigen::AngleAxisd d(x1.linear() * x0.linear().transpose());
    const Eigen::Vector3d w = d.axis() * d.angle() / (2 * h);
    EXPECT_LT((v - twist.head<3>()).norm(), 1e-6) << "t " << t;
    EXPECT_LT((w - twist.tail<3>()).norm(), 1e-6) << "t " << t;
  }
}

TEST(CartesianPath, TakesTheShortWayRound) {
  CartesianPath path;
  // 270 degrees about +z is 90 degrees about -z.
  path.configure({make_pose({0, 0, 0}, 0.0, Eigen::Vector3d::UnitZ()),
                  make_pose({0, 0, 0}, 1.5 * M_PI, Eigen::Vector3d::UnitZ())},
                 {0.0, 1.0});
  Eigen::Isometry3d x;
  Vector6d twist;
  path.sample(0.5, x, twist);
  EXPECT_TRUE(x.linear().isApprox(Eigen::AngleAxisd(-M_PI / 4, Eigen::Vector3d::UnitZ()).toRotationMatrix(), 1e-12));
  EXPECT_LT(twist[5], 0.0);
}

TEST(CartesianPath, TimeBySpeedRespectsTheLimits) {
  const std::vector<Eigen::Isometry3d> poses = {make_pose({0.4, 0.0, 0.3}, 0.0, Eigen::Vector3d::UnitZ()),
                                                make_pose({0.4, 0.5, 0.3}, 0.1, Eigen::Vector3d::UnitZ()),
                                                make_pose({0.4, 0.5, 0.3}, 1.6, Eigen::Vector3d::UnitZ())};
  const auto times = CartesianPath::time_by_speed(poses, 0.25, 1.0);
  ASSERT_EQ(times.size(), 3u);
  EXPECT_NEAR(times[1], 1.875 * 0.5 / 0.25, 1e-12);          // linear speed binds
  EXPECT_NEAR(times[2] - times[1], 1.875 * 1.5 / 1.0, 1e-12);  // angular speed binds
  CartesianPath path;
  path.configure(poses, times);
  Eigen::Isometry3d x;
  Vector6d twist;
  double peak_v = 0.0, peak_w = 0.0;
  for (double t = 0.0; t <= path.duration(); t += 1e-3) {
    path.sample(t, x, twist);
    peak_v = std::max(peak_v, twist.head<3>().norm());
    peak_w = std::max(peak_w, twist.tail<3>().norm());
  }
  EXPECT_LE(peak_v, 0.25 + 1e-12);
  EXPECT_GT(peak_v, 0.2499);
  EXPECT_LE(peak_w, 1.0 + 1e-12);
  EXPECT_GT(peak_w, 0.9999);
}

TEST(CartesianPath, RejectsBadPaths) {
  CartesianPath path;
  const auto a = make_pose({0, 0, 0}, 0.0, Eigen::Vector3d::UnitZ());
  const auto b = make_pose({0.1, 0, 0}, 0.0, Eigen::Vector3d::UnitZ());
  auto expect = [&](const std::vector<Eigen::Isometry3d>& p, const std::vector<double>& t, const char* part) {
    try {
      path.configure(p, t);
      ADD_FAILURE() << "accepted; expected '" << part << "'";
    } catch (const std::invalid_argument& e) {
      EXPECT_TRUE(contains(e.what(), part)) << e.what();
    }
  };
  expect({a, b, a}, {0.0, 0.5, 0.5}, "key point 2 time 0.500000 s is not after key point 1's 0.500000 s");
  expect({a, b}, {0.1, 0.5}, "key point 0 time");
  expect({a, b}, {0.0}, "1 times for 2 key points");
  expect({}, {}, "no key points");
  auto skew = b;
  skew.linear()(0, 1) = 0.3;
  expect({a, skew}, {0.0, 1.0}, "key point 1 rotation is not orthonormal");
  auto nan = b;
  nan.translation().y() = kNaN;
  expect({a, nan}, {0.0, 1.0}, "key point 1 pose is not finite");
  EXPECT_FALSE(path.configured());
}

// ---------------------------------------------------------------- real-time contract

TEST(RealTime, CycleFunctionsDoNotAllocate) {
  JointTrajectory traj;
  const auto msg = make_trajectory(50, 6, true);
  CartesianPath path;
  const std::vector<Eigen::Isometry3d> poses = {make_pose({0.4, 0.0, 0.3}, 0.0, Eigen::Vector3d::UnitZ()),
                                                make_pose({0.4, 0.3, 0.3}, 1.0, Eigen::Vector3d::UnitX())};
  const std::vector<double> times = {0.0, 1.0};
  SafetyMonitor monitor;
  monitor.configure(robot(), cell_config());
  workcell::core::RobotData data(robot());
  auto otg = make_otg();
  workcell::rt::JointVelocityOtg jotg;
  jotg.configure(robot().velocity_limits(), VectorJ::Constant(6, 10.0));
  VectorJ q, qd, qdd, tau = VectorJ::Zero(6);
  Eigen::Isometry3d x;
  Vector6d twist, v;
  uint32_t violated = 0;
  char reason[SafetyMonitor::kReasonCapacity];
  StreamWatchdog dog;

  const long before = g_allocations.load();
  traj.configure(msg, 6);  // storage preallocated: steady configure does not allocate either
  path.configure(poses, times);
  for (int i = 0; i < 2000; ++i) {
    const double t = i * 1e-3;
    traj.sample(t, q, qd, qdd);
    qd[2] = (i % 2) ? 9.0 : 0.0;  // a violation every other cycle: reason formatting too
    monitor.check(q, qd, tau, Eigen::Vector3d(0.5, -0.3, 0.1), violated, reason, sizeof reason);
    monitor.clamp(q, qd);
    workcell::core::forward_kinematics(robot(), data, q);
    monitor.check_control_points(data, violated, reason, sizeof reason);
    path.sample(t, x, twist);
    if (i == 1500) otg.stop(), jotg.stop();
    otg.update(twist, 1e-3, v);
    jotg.update(qd, 1e-3, q);
    dog.fed(i);
    (void)dog.stale(i + 5, 3);
  }
  EXPECT_EQ(g_allocations.load() - before, 0);
  // The counter does count: a std::string of this size allocates.
  const long probe = g_allocations.load();
  std::string big(100, 'x');
  EXPECT_GT(g_allocations.load(), probe);
}

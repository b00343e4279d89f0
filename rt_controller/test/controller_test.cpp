// The chained controller (Controller::step) against the real-time contract: in every mode, once a
// command has been taken (on the receive side), the cycle — step() and the decimated
// fill_status() — does not touch the heap; and a malformed amplifier status never crashes it.
#include <cstdlib>  // first: defines __GLIBC__ for the allocation counter below
#include <gtest/gtest.h>

#include <algorithm>
#include <cmath>
#include <cstdio>
#include <fstream>
#include <limits>
#include <sstream>
#include <vector>

#include "controller.hpp"
#include "workcell/core/kinematics.hpp"
#include "allocation_counter.hpp"  // last: after every header that declares malloc & co.

namespace {

using workcell::controller_command_t;
using workcell::controller_status_t;
using workcell::dsa_command_t;
using workcell::dsa_status_t;
using namespace workcell;

class ControllerCycle : public ::testing::Test {
 protected:
  ControllerCycle()
      : model_(core::load_default_robot_model()),
        controller_(model_, rt::load_controller_config(std::string(WORKCELL_RT_CONFIG_DIR) + "/controller.yaml", model_),
                    kSession) {
    q_home_.resize(6);  // a default VectorJ has no entries: the comma initializer would write past its size
    q_home_ << 0.0, 0.0, 0.0, 0.0, -1.5707963, 0.0;
    set_joints(q_home_);
    status_.servo_state = dsa_status_t::SERVO_ON;
    command_.motor_torque.resize(6);
  }

  void set_joints(const core::VectorJ& q) {
    status_.num_axes = 6;
    status_.motor_position.assign(6, 0.0);
    status_.motor_position_counts.assign(6, 0);
    status_.motor_velocity.assign(6, 0.0);
    status_.motor_torque_applied.assign(6, 0.0);
    for (int i = 0; i < 6; ++i) status_.motor_position[i] = q[i] * model_.drive.gear_ratio[i];
  }

  // Runs `cycles` servo cycles (status every 10th, as the process does) and returns the number
  // of heap allocations they made.
  long allocations_over(int cycles) {
    run(20);  // first cycles of a mode may settle lazily-sized state: not counted
    g_allocations = 0;
    g_counting = true;
    run(cycles);
    g_counting = false;
    return g_allocations.load();
  }

  void run(int cycles) {
    for (int k = 0; k < cycles; ++k) {
      ++status_.seq;
      status_.utime += 1000;
      controller_.step(status_, command_);
      if (k % 10 == 0) controller_.fill_status(report_);
    }
  }

  controller_command_t command(int8_t mode) {
    controller_command_t c{};
    c.seq = ++seq_;
    c.session = kSession;
    c.mode = mode;
    c.speed_scale = 1.0;
    return c;
  }

  pose_t tcp_pose_at(const core::VectorJ& q, const Eigen::Vector3d& offset) {
    core::RobotData data(model_);
    core::forward_kinematics(model_, data, q);
    const Eigen::Isometry3d T = core::frame_pose(model_, data, model_.tool_frame);
    const Eigen::Quaterniond r(T.linear());
    pose_t p{};
    const Eigen::Vector3d x = T.translation() + offset;
    for (int i = 0; i < 3; ++i) p.position[i] = x[i];
    p.orientation[0] = r.w(), p.orientation[1] = r.x(), p.orientation[2] = r.y(), p.orientation[3] = r.z();
    return p;
  }

  void give_wrench_and_obstacles() {
    wrench_t w{};
    w.frame = "ft_sensor";
    w.force[2] = -5.6;  // about the tool's weight
    w.utime = status_.utime;
    controller_.set_wrench(w);
    obstacle_list_t list{};
    list.frame = "base_link";
    for (int k = 0; k < 4; ++k) {
      obstacle_t o{};
      o.id = "sphere_" + std::to_string(k);
      o.shape = obstacle_t::SHAPE_SPHERE;
      o.radius = 0.05;
      o.pose.position[0] = 0.45;
      o.pose.position[1] = -0.3 + 0.2 * k;
      o.pose.position[2] = 0.35;
      o.pose.orientation[0] = 1.0;
      list.obstacles.push_back(o);
    }
    list.num_obstacles = 4;
    controller_.set_obstacles(list);
  }

  // One Gaussian over (x, y, fz) centred on x = x_c: E[fz | x, y] = f_c + slope (x - x_c), over
  // x_c +- 0.3 m (the input box of 3 sigma).
  static skill_model_t pose_to_force_model(double x_c, double f_c, double slope) {
    skill_model_t m{};
    m.name = "grinding";
    m.frame = "base_link";
    m.seq = 7;
    m.num_components = 1, m.input_dim = 2, m.output_dim = 1, m.dim = 3;
    m.variable_names = {"x", "y", "fz"};
    m.weights = {1.0};
    const double var_x = 0.01;
    m.means = {{x_c, 0.0, f_c}};
    m.covariances = {{{var_x, 0.0, slope * var_x}, {0.0, 0.01, 0.0}, {slope * var_x, 0.0, slope * slope * var_x + 1.0}}};
    return m;
  }

  void run_with_wrench(int cycles) {
    for (int k = 0; k < cycles; ++k) {
      give_wrench_and_obstacles();
      run(1);
    }
  }

  Eigen::Isometry3d reference_pose() {
    core::RobotData data(model_);
    core::forward_kinematics(model_, data, controller_.reference());
    return core::frame_pose(model_, data, model_.tool_frame);
  }
  Eigen::Vector3d tcp_of_reference() { return reference_pose().translation(); }
  Eigen::Vector3d tool_z() { return reference_pose().linear().col(2); }

  static constexpr int64_t kSession = 0x5e55105e55105e5;
  core::RobotModel model_;
  rt::Controller controller_;
  core::VectorJ q_home_;
  dsa_status_t status_{};
  dsa_command_t command_{};
  controller_status_t report_{};
  int64_t seq_ = 0;
};

#ifdef WORKCELL_TEST_COUNTS_ALLOCATIONS

TEST_F(ControllerCycle, HoldAndJointTargetDoNotAllocate) {
  run(50);
  EXPECT_EQ(allocations_over(500), 0);
  controller_command_t c = command(controller_command_t::MODE_JOINT_TARGET);
  c.num_joints = 6;
  c.joint_target = {0.2, 0.1, -0.1, 0.3, -1.4, 0.5};
  ASSERT_TRUE(controller_.submit(c)) << report_.rejection;
  EXPECT_EQ(allocations_over(500), 0);
}

TEST_F(ControllerCycle, TrajectoryAndKeyPointPathDoNotAllocate) {
  run(50);
  controller_command_t c = command(controller_command_t::MODE_JOINT_TRAJECTORY);
  auto& t = c.trajectory;
  t.num_joints = 6;
  t.num_knots = 21;
  t.joint_names = {"joint_1", "joint_2", "joint_3", "joint_4", "joint_5", "joint_6"};
  for (int k = 0; k < t.num_knots; ++k) {
    t.time_from_start.push_back(0.05 * k);
    std::vector<double> q(q_home_.data(), q_home_.data() + 6);
    q[0] += 0.1 * std::sin(0.1 * k);
    t.positions.push_back(q);
    t.velocities.push_back(std::vector<double>(6, 0.0));
    t.accelerations.push_back(std::vector<double>(6, 0.0));
  }
  ASSERT_TRUE(controller_.submit(c)) << report_.rejection;
  EXPECT_EQ(allocations_over(800), 0);

  c = command(controller_command_t::MODE_CARTESIAN_PATH);
  c.num_path_points = 2;
  c.path = {tcp_pose_at(q_home_, {0.05, 0.0, -0.05}), tcp_pose_at(q_home_, {0.05, 0.08, -0.05})};
  c.path_time = {0.0, 0.0};
  ASSERT_TRUE(controller_.submit(c)) << report_.rejection;
  EXPECT_EQ(allocations_over(800), 0);
}

TEST_F(ControllerCycle, StreamedTwistLeadThroughAndHybridForceDoNotAllocate) {
  run(50);
  give_wrench_and_obstacles();
  controller_command_t c = command(controller_command_t::MODE_CARTESIAN_VELOCITY);
  c.twist[0] = 0.02;
  ASSERT_TRUE(controller_.submit(c)) << report_.rejection;
  EXPECT_EQ(allocations_over(300), 0);  // the stream goes stale within its timeout: a smooth stop too

  ASSERT_TRUE(controller_.submit(command(controller_command_t::MODE_LEAD_THROUGH))) << report_.rejection;
  give_wrench_and_obstacles();
  EXPECT_EQ(allocations_over(500), 0);

  // One Gaussian: a corrective twist whatever the wrench.
  skill_model_t m{};
  m.name = "test";
  m.num_components = 1, m.input_dim = 6, m.output_dim = 6, m.dim = 12;
  m.variable_names = {"fx", "fy", "fz", "tx", "ty", "tz", "vx", "vy", "vz", "wx", "wy", "wz"};
  m.weights = {1.0};
  m.means = {std::vector<double>(12, 0.0)};
  m.means[0][6] = 0.01;
  std::vector<std::vector<double>> S(12, std::vector<double>(12, 0.0));
  for (int i = 0; i < 12; ++i) S[i][i] = 1.0;
  m.covariances = {S};
  ASSERT_TRUE(controller_.set_skill_model(m));
  c = command(controller_command_t::MODE_HYBRID_FORCE);
  c.force_axes[2] = true;
  c.force_reference[2] = 5.0;
  c.num_path_points = 1;
  c.path = {tcp_pose_at(q_home_, {0.0, 0.0, 0.0})};
  c.path_time = {0.0};
  ASSERT_TRUE(controller_.submit(c)) << report_.rejection;
  EXPECT_EQ(allocations_over(500), 0);

  // The pose -> force kind sets the force reference from the TCP's x, y each cycle.
  ASSERT_TRUE(controller_.set_skill_model(pose_to_force_model(0.4, 10.0, 1.0)));
  EXPECT_EQ(allocations_over(500), 0);
}

#endif  // WORKCELL_TEST_COUNTS_ALLOCATIONS

// A pose -> force model (inputs x, y, output fz) is the force reference on tool z: the admittance
// moves the tool along z at force_gain (fz(x, y) - applied), and the model is evaluated at the TCP's
// x, y every cycle. The 6 -> 6 kind is untouched; other shapes and names are refused with a reason
// and the previous model stays.
TEST_F(ControllerCycle, PoseToForceModelSetsTheToolZForceReferenceFromTheTcpPosition) {
  run(50);
  const double applied = 5.6;  // the wrench below reads -5.6 N on tool z: the tool pushes 5.6 N
  const double gain = 0.001;   // rt_controller/config/controller.yaml hybrid.force_gain
  controller_command_t c = command(controller_command_t::MODE_HYBRID_FORCE);
  c.force_axes[2] = true;
  c.force_reference[2] = applied;  // alone: no motion along z
  ASSERT_TRUE(controller_.submit(c)) << report_.rejection;
  const Eigen::Vector3d p0 = tcp_of_reference(), z = tool_z();
  run_with_wrench(200);
  EXPECT_NEAR((tcp_of_reference() - p0).dot(z), 0.0, 1e-6);

  // fz = 15.6 + 100 (x - x0) N: at the start 10 N beyond what is applied, 0.02 m/s along tool z.
  const double x0 = tcp_of_reference().x();
  ASSERT_TRUE(controller_.set_skill_model(pose_to_force_model(x0, applied + 10.0, 100.0)));
  const Eigen::Vector3d p1 = tcp_of_reference();
  run_with_wrench(500);
  const Eigen::Vector3d p2 = tcp_of_reference();
  const double moved = (p2 - p1).dot(z);
  const double expected = 0.5 * gain * 10.0;  // 0.5 s at 0.02 m/s (x hardly changes: tool z is vertical here)
  EXPECT_NEAR(moved, expected, 0.05 * expected);
  EXPECT_LT(std::abs(p2.x() - p1.x()), 1e-4);

  // Refused: the wrong names for a 2 -> 1 model, and a 3 -> 3 one; the model in force stays.
  skill_model_t bad = pose_to_force_model(0.0, 0.0, 0.0);
  bad.seq = 41;
  bad.variable_names = {"y", "x", "fz"};
  EXPECT_FALSE(controller_.set_skill_model(bad));
  controller_.fill_status(report_);
  EXPECT_EQ(report_.rejected_seq, 41);
  EXPECT_NE(report_.rejection.find("must name its variables x, y"), std::string::npos) << report_.rejection;
  const Eigen::Vector3d p3 = tcp_of_reference();
  run_with_wrench(200);
  EXPECT_GT((tcp_of_reference() - p3).dot(z), 0.5 * 0.2 * gain * 10.0);  // still the 15.6 N model
}

// A moment axis under force control turns the tool at hybrid.torque_gain times the moment error
// (its own gain: the force axes' 0.001 m/(N s) would turn a peg by 0.06 degrees a second per
// N m). The wrench below puts no moment at the TCP; asking 0.3 N m about tool x turns the tool
// about tool x at 0.1 x 0.3 rad/s, and nothing else.
TEST_F(ControllerCycle, HybridForceTurnsAMomentAxisAtTheTorqueGain) {
  run(50);
  const double torque_gain = 0.1;  // rt_controller/config/controller.yaml hybrid.torque_gain
  controller_command_t c = command(controller_command_t::MODE_HYBRID_FORCE);
  c.force_axes[3] = true;
  c.force_reference[3] = 0.3;
  ASSERT_TRUE(controller_.submit(c)) << report_.rejection;
  run_with_wrench(10);
  const Eigen::Isometry3d before = reference_pose();
  run_with_wrench(500);
  const Eigen::Isometry3d after = reference_pose();
  const Eigen::AngleAxisd turn(before.linear().transpose() * after.linear());  // in tool axes
  const Eigen::Vector3d rotation = turn.angle() * turn.axis();
  const double expected = 0.5 * torque_gain * 0.3;
  EXPECT_NEAR(rotation.x(), expected, 0.05 * expected);
  EXPECT_LT(std::hypot(rotation.y(), rotation.z()), 0.02 * expected);
  EXPECT_LT((after.translation() - before.translation()).norm(), 1e-4) << "the position axes hold";
}

// The wrench -> twist skill corrects only where its demonstrations were. One Gaussian over the
// wrench at the TCP (tool axes) and the twist: fx and fy strongly correlated (1 N each, rho 0.995),
// the moments and fz broad, and a constant corrective vy of 5 mm/s. A wrench along that
// correlation is demonstrated: the held pose walks along tool y at 5 mm/s. fx = -fy = 1.5 N is
// inside the per-axis input box (+-3 N) but 30 standard deviations from the data (the peg on the
// entrance face: every axis seen, the combination never): no correction, the pose stays.
TEST_F(ControllerCycle, SkillCorrectsOnlyWithinTheDemonstratedWrenches) {
  skill_model_t m{};
  m.name = "peg_in_hole";
  m.frame = "tool";
  m.num_components = 1, m.input_dim = 6, m.output_dim = 6, m.dim = 12;
  m.variable_names = {"fx", "fy", "fz", "tx", "ty", "tz", "vx", "vy", "vz", "wx", "wy", "wz"};
  m.weights = {1.0};
  m.means = {std::vector<double>(12, 0.0)};
  m.means[0][7] = 0.005;
  std::vector<std::vector<double>> S(12, std::vector<double>(12, 0.0));
  for (int i = 0; i < 12; ++i) S[i][i] = i < 6 ? 100.0 : 1e-6;
  S[0][0] = S[1][1] = 1.0;
  S[0][1] = S[1][0] = 0.995;
  m.covariances = {S};
  ASSERT_TRUE(controller_.set_skill_model(m)) << report_.rejection;

  auto sideways_after = [&](double fx, double fy) {
    controller_command_t c = command(controller_command_t::MODE_HYBRID_FORCE);
    c.force_axes[2] = true;
    c.force_reference[2] = 0.0;  // nothing applied, nothing asked: tool z stays too
    EXPECT_TRUE(controller_.submit(c)) << report_.rejection;
    const Eigen::Isometry3d before = reference_pose();
    for (int k = 0; k < 500; ++k) {
      wrench_t w{};
      w.frame = "ft_sensor";
      w.force[0] = fx, w.force[1] = fy;  // the sensor's axes are the tool's (URDF)
      w.utime = status_.utime;
      controller_.set_wrench(w);
      run(1);
    }
    return (reference_pose().translation() - before.translation()).dot(before.linear().col(1));
  };
  run(50);
  const double demonstrated = sideways_after(1.0, 1.0);
  EXPECT_NEAR(demonstrated, 0.5 * 0.005, 0.1 * 0.5 * 0.005);   // 0.5 s at 5 mm/s (less the filter's lag)
  const double never_shown = sideways_after(1.5, -1.5);
  EXPECT_LT(std::abs(never_shown), 0.02 * demonstrated);          // only while the filtered wrench passed near 0
}

// A DSA_STATUS sequence number that skips ahead means cycles the controller never saw: the status
// says so for that cycle (LIMIT_MISSED_CYCLES) and counts them (overruns); a status that follows
// its predecessor clears the bit and keeps the count.
TEST_F(ControllerCycle, SkippedStatusesAreReportedAsMissedCycles) {
  run(50);
  controller_.fill_status(report_);
  EXPECT_EQ(report_.overruns, 0);
  EXPECT_EQ(report_.safety_limits & controller_status_t::LIMIT_MISSED_CYCLES, 0);
  status_.seq += 3;  // statuses seq+1 .. seq+3 lost
  run(1);
  controller_.fill_status(report_);
  EXPECT_TRUE(report_.safety_limits & controller_status_t::LIMIT_MISSED_CYCLES);
  EXPECT_EQ(report_.overruns, 3);
  EXPECT_EQ(report_.cycles, 51);
  run(1);
  controller_.fill_status(report_);
  EXPECT_EQ(report_.safety_limits & controller_status_t::LIMIT_MISSED_CYCLES, 0);
  EXPECT_EQ(report_.overruns, 3);
  status_.seq += 10;
  run(1);
  controller_.fill_status(report_);
  EXPECT_EQ(report_.overruns, 13);
}

// The timing statistics from known durations: 1 us bins, a percentile is the upper edge of the
// bin holding rank p (n - 1); mean and max per status window; values beyond the range land in
// the end bins and the max keeps the true value.
TEST(TimingHistogram, PercentilesMeanAndMaxOfKnownDurations) {
  rt::TimingHistogram h;
  EXPECT_EQ(h.percentile(0.5), 0.0);
  for (int k = 0; k < 1000; ++k) h.add(k + 0.5);  // 0.5 .. 999.5 us, one per bin
  EXPECT_EQ(h.count(), 1000);
  EXPECT_EQ(h.percentile(0.5), 500.0);   // rank 499 -> bin 499
  EXPECT_EQ(h.percentile(0.99), 990.0);  // rank 989
  EXPECT_EQ(h.percentile(0.0), 1.0);
  EXPECT_EQ(h.percentile(1.0), 1000.0);
  EXPECT_EQ(h.max(), 999.5);
  EXPECT_DOUBLE_EQ(h.window_mean(), 500.0);
  EXPECT_EQ(h.window_max(), 999.5);
  h.reset_window();
  EXPECT_EQ(h.window_mean(), 0.0);
  h.add(3.0);
  h.add(5.0);
  EXPECT_DOUBLE_EQ(h.window_mean(), 4.0);
  EXPECT_EQ(h.window_max(), 5.0);
  EXPECT_EQ(h.max(), 999.5);  // the all-time max stays
  h.add(50000.0);
  h.add(-2.0);
  EXPECT_EQ(h.max(), 50000.0);
  EXPECT_EQ(h.percentile(1.0), rt::TimingHistogram::kBins);
  EXPECT_EQ(h.count(), 1004);
}

// The same statistics as the status channel carries them (latency fed through the controller).
TEST_F(ControllerCycle, StatusCarriesTheLatencyStatistics) {
  run(20);
  for (int k = 0; k < 100; ++k) controller_.record_latency(k < 98 ? 40.2 : 300.7);
  controller_.fill_status(report_);
  EXPECT_EQ(report_.latency_p50_us, 41.0);
  EXPECT_EQ(report_.latency_p99_us, 301.0);
  EXPECT_DOUBLE_EQ(report_.latency_max_us, 300.7);
  EXPECT_GT(report_.cycle_time_p50_us, 0.0);  // 20 cycles timed
  EXPECT_GE(report_.cycle_time_max_us, report_.cycle_time_mean_us);
}

// The configuration is read strictly: a misspelt field would otherwise start the controller with
// the default it meant to change (here the stream timeout) without a word.
TEST(ControllerConfig, MisspeltAndMalformedFieldsAreRefusedWithFileLineAndField) {
  const core::RobotModel model = core::load_default_robot_model();
  std::ifstream in(std::string(WORKCELL_RT_CONFIG_DIR) + "/controller.yaml");
  std::stringstream shipped;
  shipped << in.rdbuf();
  auto error_of = [&](const std::string& text) -> std::string {
    const std::string path = ::testing::TempDir() + "controller_config_test.yaml";
    std::ofstream(path) << text;
    std::string what;
    try {
      rt::load_controller_config(path, model);
    } catch (const std::runtime_error& e) {
      what = e.what();
    }
    std::remove(path.c_str());
    if (!what.empty()) {
      EXPECT_EQ(what.rfind(path + ":", 0), 0u) << what;  // names the file first
    }
    return what;
  };
  EXPECT_EQ(error_of(shipped.str()), "") << "the shipped file loads";
  const std::string file = shipped.str();
  const int lines = static_cast<int>(std::count(file.begin(), file.end(), '\n'));

  std::string what = error_of(shipped.str() + "stream_timout: 0.5\n");
  EXPECT_NE(what.find(":" + std::to_string(lines + 1) + ": field 'stream_timout': unknown field"), std::string::npos) << what;

  std::string text = shipped.str();
  text.replace(text.find("  alpha: 6.0"), 11, "  alfa: 6.0");
  what = error_of(text);
  EXPECT_NE(what.find("field 'collision_filter.alfa': unknown field"), std::string::npos) << what;

  text = shipped.str();
  text.replace(text.find("stream_timeout: 0.1"), 19, "stream_timeout: -1");
  what = error_of(text);
  EXPECT_NE(what.find("field 'stream_timeout': must lie in [0, inf]"), std::string::npos) << what;

  text = shipped.str();
  text.replace(text.find("kp: [8640, 15840, 3600, 295, 320, 115]"), 38, "kp: [8640, 15840, 3600]");
  what = error_of(text);
  EXPECT_NE(what.find("field 'servo.kp': must be a list of 6 numbers"), std::string::npos) << what;
}

// A status the controller cannot read: it commands nothing (servo off, zero torque, brakes on),
// says why, and leaves the stop to the amplifier's watchdog; a good status brings it back.
TEST_F(ControllerCycle, UnreadableAmplifierStatusCommandsNothingAndSaysWhy) {
  run(50);
  auto expect_nothing_commanded = [&](const dsa_status_t& bad, const char* what) {
    controller_.step(bad, command_);
    controller_.fill_status(report_);
    EXPECT_FALSE(command_.servo_on) << what;
    for (double tau : command_.motor_torque) EXPECT_EQ(tau, 0.0) << what;
    for (bool released : command_.brake_release) EXPECT_FALSE(released) << what;
    EXPECT_TRUE(report_.safety_limits & controller_status_t::LIMIT_DSA_ALARM) << what;
    EXPECT_NE(report_.safety_text.find("unreadable DSA status"), std::string::npos) << report_.safety_text;
  };
  dsa_status_t bad = status_;
  ++bad.seq;  // a new tick (a repeated one is not answered at all)
  bad.num_axes = 5;  // lengths disagree with the robot
  bad.motor_position.resize(5);
  expect_nothing_commanded(bad, "five axes");
  bad = status_;
  bad.seq += 2;
  bad.motor_velocity[2] = std::numeric_limits<double>::quiet_NaN();
  expect_nothing_commanded(bad, "NaN velocity");
  status_.seq = bad.seq;
  run(5);
  EXPECT_TRUE(command_.servo_on);
  EXPECT_EQ(report_.safety_limits & controller_status_t::LIMIT_DSA_ALARM, 0);
}

// ---------------------------------------------------------------------------------------------
// Command authority and freshness (issue: "anyone on the bus commands", "stale and replayed
// amplifier status is used as current", "quiet acceptance").

// Each run draws its own non-zero session; it goes out on every DSA_COMMAND and every status.
TEST_F(ControllerCycle, TheSessionIsRandomNonZeroAndOnEveryCommandAndStatus) {
  const rt::ControllerConfig config = rt::load_controller_config(std::string(WORKCELL_RT_CONFIG_DIR) + "/controller.yaml", model_);
  const rt::Controller a(model_, config), b(model_, config);
  EXPECT_NE(a.session(), 0);
  EXPECT_NE(b.session(), 0);
  EXPECT_NE(a.session(), b.session());  // 2^-64 to fail by chance
  EXPECT_EQ(controller_.session(), kSession);
  run(3);
  EXPECT_EQ(command_.session, kSession);
  controller_.fill_status(report_);
  EXPECT_EQ(report_.session, kSession);
}

// A command for another session (a client of an earlier run, a replayed log) is refused naming
// both; every refusal is counted, the robot holds.
TEST_F(ControllerCycle, ACommandForAnotherSessionIsRefusedNamingBoth) {
  run(20);
  controller_command_t c = command(controller_command_t::MODE_JOINT_TARGET);
  c.num_joints = 6;
  c.joint_target = {0.2, 0.1, -0.1, 0.3, -1.4, 0.5};
  c.session = 12345;
  EXPECT_FALSE(controller_.submit(c));
  run(1);
  controller_.fill_status(report_);
  EXPECT_EQ(report_.rejected_seq, c.seq);
  EXPECT_NE(report_.rejection.find("command for controller session 12345; this controller is session " +
                                   std::to_string(kSession)),
            std::string::npos)
      << report_.rejection;
  EXPECT_EQ(report_.refused_commands, 1);
  EXPECT_EQ(report_.mode, controller_command_t::MODE_HOLD);
  EXPECT_FALSE(controller_.submit(command(42)));  // any reason counts
  controller_.fill_status(report_);
  EXPECT_EQ(report_.refused_commands, 2);
  c.session = kSession;
  EXPECT_TRUE(controller_.submit(c)) << report_.rejection;
  run(1);
  controller_.fill_status(report_);
  EXPECT_EQ(report_.mode, controller_command_t::MODE_JOINT_TARGET);
  EXPECT_EQ(report_.refused_commands, 2);
}

// Undecodable packets are counted on the status (from either thread) and the receive side's
// latest is the rejection, with no seq to name.
TEST_F(ControllerCycle, UndecodablePacketsAreCountedAndTheLatestReported) {
  run(5);
  controller_.fill_status(report_);
  EXPECT_EQ(report_.undecodable_packets, 0);
  controller_.undecodable("CONTROLLER_COMMAND", 157);
  controller_.undecodable_on_cycle();
  controller_.fill_status(report_);
  EXPECT_EQ(report_.undecodable_packets, 2);
  EXPECT_EQ(report_.rejection, "undecodable CONTROLLER_COMMAND (157 bytes)");
  EXPECT_EQ(report_.rejected_seq, -1);
  EXPECT_EQ(report_.refused_commands, 0);  // not a command: nothing was refused, it never arrived
}

// Duplicated, old and replayed statuses (case 4 of the issue: the controller ran more cycles than
// the amplifier ticked, its overrun counter read 9,922,488): none is answered, the loop runs one
// cycle per tick and counts them; and the command of the real tick is unchanged by them.
TEST_F(ControllerCycle, DuplicatedOldAndReplayedStatusesDoNotClockTheLoop) {
  status_.boot_id = 77;
  std::vector<dsa_status_t> captured;
  for (int k = 0; k < 100; ++k) {
    run(1);
    captured.push_back(status_);
  }
  controller_.fill_status(report_);
  ASSERT_EQ(report_.cycles, 100);
  EXPECT_FALSE(controller_.step(status_, command_));  // the same tick twice
  EXPECT_FALSE(controller_.step(captured[10], command_));  // an old one
  int answered = 0, ticks = 0;
  for (int k = 0; k < 300; ++k) {  // the capture replayed, looped, between the amplifier's own ticks
    ++status_.seq, status_.utime += 1000, ++ticks;
    answered += controller_.step(status_, command_);
    const dsa_command_t real = command_;
    answered += controller_.step(captured[k % captured.size()], command_);
    answered += controller_.step(status_, command_);  // and each tick duplicated
    EXPECT_EQ(command_.status_seq, real.status_seq);
  }
  controller_.fill_status(report_);
  EXPECT_EQ(answered, ticks);
  EXPECT_EQ(report_.cycles, 100 + ticks);
  EXPECT_EQ(report_.overruns, 0);
  EXPECT_EQ(report_.stale_dsa_status, 2 + 2 * ticks);
  EXPECT_EQ(report_.safety_limits & controller_status_t::LIMIT_MISSED_CYCLES, 0);
  EXPECT_EQ(report_.seq, status_.seq);
}

// The amplifier restarted (a new boot_id; its seq starts again): no lost or stale cycles are
// counted for the jump, the reference re-bases on the measured joints (no jump), and the
// controller stays stopped, saying why, until an explicit alarm_reset.
TEST_F(ControllerCycle, AnAmplifierRestartRebasesAndStopsUntilAnAlarmReset) {
  status_.boot_id = 1;
  run(50);
  core::VectorJ sagged = q_home_;
  sagged[1] += 0.02;  // the arm moved while the amplifier was down
  set_joints(sagged);
  status_.boot_id = 2;
  status_.seq = 0;  // run() counts on from here: seq 1, 2, ...
  run(30);
  controller_.fill_status(report_);
  EXPECT_EQ(report_.state, controller_status_t::STATE_STOPPED);
  EXPECT_TRUE(report_.safety_limits & controller_status_t::LIMIT_DSA_ALARM);
  EXPECT_NE(report_.safety_text.find("amplifier restarted (boot 2 after 1): send alarm_reset to re-arm"), std::string::npos)
      << report_.safety_text;
  EXPECT_EQ(report_.overruns, 0);
  EXPECT_EQ(report_.stale_dsa_status, 0);
  EXPECT_EQ(report_.cycles, 80);
  EXPECT_FALSE(command_.servo_on);
  for (double tau : command_.motor_torque) EXPECT_EQ(tau, 0.0);
  // While stopped, any other command is refused, saying how to go on (not ignored without a word).
  controller_command_t move = command(controller_command_t::MODE_JOINT_TARGET);
  move.num_joints = 6;
  move.joint_target.assign(q_home_.data(), q_home_.data() + 6);
  EXPECT_FALSE(controller_.submit(move));
  run(1);
  controller_.fill_status(report_);
  EXPECT_EQ(report_.rejected_seq, move.seq);
  EXPECT_NE(report_.rejection.find("the controller is stopped"), std::string::npos) << report_.rejection;
  controller_command_t reset = command(controller_command_t::MODE_HOLD);
  reset.alarm_reset = true;
  ASSERT_TRUE(controller_.submit(reset));
  run(1);
  EXPECT_TRUE(command_.alarm_reset);
  EXPECT_TRUE(command_.servo_on);
  run(10);
  controller_.fill_status(report_);
  EXPECT_NE(report_.state, controller_status_t::STATE_STOPPED);
  EXPECT_EQ(report_.safety_text, "");
  EXPECT_LT((controller_.reference() - sagged).cwiseAbs().maxCoeff(), 1e-12) << controller_.reference().transpose();  // held where the arm is
}

// An amplifier armed to another session obeys that one: this controller stops and says so; an
// operator's alarm_reset makes it send the amplifier's alarm_reset (the explicit re-arm), and once
// the amplifier reports this session it runs again. Unarmed (0) or armed to this session is fine.
TEST_F(ControllerCycle, AnAmplifierArmedToAnotherSessionStopsItUntilTheReArm) {
  status_.armed_session = 0;
  run(20);
  status_.armed_session = kSession;
  run(20);
  controller_.fill_status(report_);
  EXPECT_NE(report_.state, controller_status_t::STATE_STOPPED);
  status_.armed_session = 999;
  run(20);
  controller_.fill_status(report_);
  EXPECT_EQ(report_.state, controller_status_t::STATE_STOPPED);
  EXPECT_NE(report_.safety_text.find("amplifier armed to session 999, not this controller's " + std::to_string(kSession)),
            std::string::npos)
      << report_.safety_text;
  EXPECT_FALSE(command_.servo_on);
  EXPECT_FALSE(command_.alarm_reset);
  controller_command_t reset = command(controller_command_t::MODE_HOLD);
  reset.alarm_reset = true;
  ASSERT_TRUE(controller_.submit(reset));
  run(1);
  EXPECT_TRUE(command_.alarm_reset);
  EXPECT_EQ(command_.session, kSession);
  status_.armed_session = kSession;  // the amplifier honoured it
  run(20);
  controller_.fill_status(report_);
  EXPECT_NE(report_.state, controller_status_t::STATE_STOPPED);
  EXPECT_TRUE(command_.servo_on);
}

// Commands the amplifier ignored (another session's) or refused (undecodable, bad signature)
// are said on the status for the period in which its counters grew.
TEST_F(ControllerCycle, TheAmplifiersIgnoredAndRefusedCommandsAreReported) {
  status_.foreign_commands = 5;  // from before this controller: not news
  run(20);
  controller_.fill_status(report_);
  EXPECT_EQ(report_.safety_limits & controller_status_t::LIMIT_DSA_ALARM, 0);
  status_.foreign_commands = 8;
  run(1);
  controller_.fill_status(report_);
  EXPECT_TRUE(report_.safety_limits & controller_status_t::LIMIT_DSA_ALARM);
  EXPECT_NE(report_.safety_text.find("amplifier ignored 8 commands of another session and refused 0 packets"),
            std::string::npos)
      << report_.safety_text;
  EXPECT_NE(report_.state, controller_status_t::STATE_STOPPED);  // its own commands still apply
  run(3);
  controller_.fill_status(report_);
  EXPECT_EQ(report_.safety_limits & controller_status_t::LIMIT_DSA_ALARM, 0);
  status_.refused_commands = 1;
  run(1);
  controller_.fill_status(report_);
  EXPECT_NE(report_.safety_text.find("refused 1 packets"), std::string::npos) << report_.safety_text;
}

// Nothing beyond the model's limits leaves the controller. A knot 0.2 rad away 20 ms later asks
// joint 1 for ~15 rad/s (its limit 6.46): the reference goes at the limit and arrives later. An
// arm held 0.3 rad from its reference asks the PID for more than the motors have: the torque is
// clamped to each motor's limit.
TEST_F(ControllerCycle, NoReferenceSpeedOrTorqueBeyondTheLimitsIsSent) {
  run(20);
  controller_command_t c = command(controller_command_t::MODE_JOINT_TRAJECTORY);
  auto& t = c.trajectory;
  t.num_joints = 6, t.num_knots = 2;
  t.joint_names = {"joint_1", "joint_2", "joint_3", "joint_4", "joint_5", "joint_6"};
  t.time_from_start = {0.0, 0.02};
  std::vector<double> q0(q_home_.data(), q_home_.data() + 6), q1 = q0;
  q1[0] += 0.2;
  t.positions = {q0, q1};
  t.velocities.assign(2, std::vector<double>(6, 0.0));
  t.accelerations.assign(2, std::vector<double>(6, 0.0));
  ASSERT_TRUE(controller_.submit(c)) << report_.rejection;
  const double limit = model_.joints[0].velocity_limit, N = model_.drive.gear_ratio[0];
  double previous = q0[0], fastest = 0.0;
  int flagged = 0;
  for (int k = 0; k < 60; ++k) {
    run(1);
    const double q_ref = command_.motor_position_reference[0] / N;
    fastest = std::max(fastest, std::abs(q_ref - previous) / 1e-3);
    previous = q_ref;
    for (int i = 0; i < 6; ++i)
      EXPECT_LE(std::abs(command_.motor_torque[i]), model_.drive.motor_torque_limit[i] * (1 + 1e-12)) << "joint " << i + 1;
    controller_.fill_status(report_);
    if (report_.safety_limits & controller_status_t::LIMIT_JOINT_VELOCITY) {
      ++flagged;
      EXPECT_NE(report_.safety_text.find("joint_1"), std::string::npos) << report_.safety_text;
    }
  }
  EXPECT_GE(flagged, 25);  // 31 ms at the limit instead of 20 ms
  EXPECT_LE(fastest, limit * (1 + 1e-9));
  EXPECT_GT(fastest, 0.99 * limit);
  EXPECT_NEAR(previous, q1[0], 1e-12);  // it got there

  ASSERT_TRUE(controller_.submit(command(controller_command_t::MODE_HOLD)));
  run(5);
  core::VectorJ away = q_home_;
  away[1] += 0.3;
  set_joints(away);
  run(1);
  controller_.fill_status(report_);
  EXPECT_TRUE(report_.safety_limits & controller_status_t::LIMIT_JOINT_TORQUE);
  EXPECT_NE(report_.safety_text.find("motor torque"), std::string::npos) << report_.safety_text;
  EXPECT_NE(report_.safety_text.find("clamped to"), std::string::npos) << report_.safety_text;
  EXPECT_EQ(std::abs(command_.motor_torque[1]), model_.drive.motor_torque_limit[1]);
}

// Quiet acceptance, no more: a trajectory whose columns name another joint, and a 6 -> 6 skill
// model whose variables are not the wrench and twist the learner writes, are refused with the
// name that is wrong; the model in force stays.
TEST_F(ControllerCycle, MisnamedTrajectoryJointsAndSkillVariablesAreRefused) {
  run(20);
  controller_command_t c = command(controller_command_t::MODE_JOINT_TRAJECTORY);
  auto& t = c.trajectory;
  t.num_joints = 6, t.num_knots = 2;
  t.joint_names = {"joint_1", "joint_2", "bogus", "joint_4", "joint_5", "joint_6"};
  t.time_from_start = {0.0, 1.0};
  const std::vector<double> q0(q_home_.data(), q_home_.data() + 6);
  t.positions = {q0, q0};
  t.velocities.assign(2, std::vector<double>(6, 0.0));
  t.accelerations.assign(2, std::vector<double>(6, 0.0));
  EXPECT_FALSE(controller_.submit(c));
  controller_.fill_status(report_);
  EXPECT_EQ(report_.rejected_seq, c.seq);
  EXPECT_EQ(report_.rejection, "trajectory joint_names[2] is 'bogus', expected 'joint_3' (the robot's joints in order)");
  t.joint_names[2] = "joint_4", t.joint_names[3] = "joint_3";  // the right joints in another order
  EXPECT_FALSE(controller_.submit(c));
  t.joint_names[2] = "joint_3", t.joint_names[3] = "joint_4";
  EXPECT_TRUE(controller_.submit(c)) << report_.rejection;

  skill_model_t m{};
  m.name = "peg_in_hole";
  m.seq = 12;
  m.num_components = 1, m.input_dim = 6, m.output_dim = 6, m.dim = 12;
  m.variable_names = {"fx", "fy", "fz", "tx", "ty", "tz", "vx", "vy", "vz", "wx", "wy", "wz"};
  m.weights = {1.0};
  m.means = {std::vector<double>(12, 0.0)};
  std::vector<std::vector<double>> S(12, std::vector<double>(12, 0.0));
  for (int i = 0; i < 12; ++i) S[i][i] = 1.0;
  m.covariances = {S};
  ASSERT_TRUE(controller_.set_skill_model(m));
  m.seq = 13;
  m.variable_names[2] = "force_z";  // a renamed input
  EXPECT_FALSE(controller_.set_skill_model(m));
  controller_.fill_status(report_);
  EXPECT_EQ(report_.rejected_seq, 13);
  EXPECT_NE(report_.rejection.find("variable 2 is 'force_z', expected 'fz'"), std::string::npos) << report_.rejection;
  m.variable_names = {"vx", "vy", "vz", "wx", "wy", "wz", "fx", "fy", "fz", "tx", "ty", "tz"};  // outputs first
  EXPECT_FALSE(controller_.set_skill_model(m));
}

}  // namespace

// A saturated F/T sample reads the gauge's range limit, not the load: lead-through must not take
// it as a push (290 N on fz moved the tool 4 cm in 0.2 s), and the status names the axis.
TEST_F(ControllerCycle, ASaturatedWrenchIsNoPushAndIsReported) {
  run(50);
  give_wrench_and_obstacles();
  ASSERT_TRUE(controller_.submit(command(controller_command_t::MODE_LEAD_THROUGH))) << report_.rejection;
  run_with_wrench(20);
  const Eigen::Vector3d before = tcp_of_reference();
  wrench_t w{};
  w.frame = "ft_sensor";
  w.force[2] = 290.0;
  w.saturated[2] = true;
  for (int k = 0; k < 200; ++k) {
    w.utime = status_.utime;
    controller_.set_wrench(w);
    run(1);
  }
  controller_.fill_status(report_);
  EXPECT_LT((tcp_of_reference() - before).norm(), 1e-3);  // the stop of the motion before it; 290 N moved 4 cm
  EXPECT_TRUE(report_.safety_limits & controller_status_t::LIMIT_FORCE);
  EXPECT_NE(report_.safety_text.find("saturated (fz"), std::string::npos) << report_.safety_text;
  run_with_wrench(20);  // good samples again: the flag goes
  controller_.fill_status(report_);
  EXPECT_FALSE(report_.safety_limits & controller_status_t::LIMIT_FORCE);
}

// Hybrid force without a wrench (sensor silent or saturated): the force axes hold still instead
// of pushing toward the reference with nothing to stop them.
TEST_F(ControllerCycle, HybridForceWithoutAWrenchHoldsItsForceAxes) {
  run(50);
  give_wrench_and_obstacles();
  controller_command_t c = command(controller_command_t::MODE_HYBRID_FORCE);
  c.force_axes[2] = true;
  c.force_reference[2] = 15.0;
  c.num_path_points = 1;
  c.path = {tcp_pose_at(q_home_, {0.0, 0.0, 0.0})};
  c.path_time = {0.0};
  ASSERT_TRUE(controller_.submit(c)) << report_.rejection;
  run(5);
  const Eigen::Vector3d before = tcp_of_reference();
  run(500);  // no wrench for 0.5 s: stale after stream_timeout
  EXPECT_LT((tcp_of_reference() - before).norm(), 2e-3);  // at most the stale window's push
}

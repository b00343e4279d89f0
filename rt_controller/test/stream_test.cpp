// MODE_STREAM: the jerk-limited joint generator on its own (limits never exceeded, no overshoot of
// a fixed target, a smooth stop), then the TELEOP_TARGET path through Controller::submit_stream
// and Controller::step in a lockstep loop whose amplifier follows the reference: refusals with
// their reasons, deadman and stale-stream stops, unreachable poses, IK continuity, the latency
// figure, and a cycle that does not touch the heap.
#include <cstdlib>  // first: defines __GLIBC__ for the allocation counter below
#include <gtest/gtest.h>

#include <chrono>
#include <cmath>
#include <limits>
#include <random>
#include <string>
#include <vector>

#include "controller.hpp"
#include "joint_position_otg.hpp"
#include "workcell/core/kinematics.hpp"
#include "allocation_counter.hpp"  // last: after every header that declares malloc & co.

namespace {

using namespace workcell;
using rt::JointPositionOtg;

constexpr double kDt = 1e-3;

// Runs the generator and checks every step's output against its limits (the output's velocity
// and acceleration are its finite differences, and the jerk theirs).
struct Checked {
  JointPositionOtg otg;
  core::VectorJ q, qd, qdd, qdd_before;
  double worst_speed = 0, worst_acceleration = 0, worst_jerk = 0;  // as fractions of the limits

  void configure(const core::VectorJ& v, const core::VectorJ& a, const core::VectorJ& j) {
    otg.configure(v, a, j, kDt);
    const int n = static_cast<int>(v.size());
    q.setZero(n), qd.setZero(n), qdd.setZero(n), qdd_before.setZero(n);
  }
  rt::Status step(const core::VectorJ& target) {
    qdd_before = otg.acceleration();
    const rt::Status s = otg.update(target, q, qd, qdd);
    for (int i = 0; i < q.size(); ++i) {
      worst_speed = std::max(worst_speed, std::abs(qd[i]) / otg.speed_limit()[i]);
      worst_acceleration = std::max(worst_acceleration, std::abs(qdd[i]) / otg.acceleration_limit()[i]);
      worst_jerk = std::max(worst_jerk, std::abs(qdd[i] - qdd_before[i]) / kDt / otg.jerk_limit()[i]);
    }
    return s;
  }
  void expect_within_limits() const {
    EXPECT_LE(worst_speed, 1.0 + 1e-6);
    EXPECT_LE(worst_acceleration, 1.0 + 1e-6);
    EXPECT_LE(worst_jerk, 1.0 + 1e-6);
  }
};

core::VectorJ vec(std::initializer_list<double> x) {
  core::VectorJ v(static_cast<int>(x.size()));
  int i = 0;
  for (double e : x) v[i++] = e;
  return v;
}

TEST(JointPositionOtg, BrakingVelocityStopsWithinTheDistanceAndNoFasterOneDoes) {
  const double u = 5.0 * kDt;  // A dt
  for (double d : {1e-9, 1e-6, 3e-6, 1e-4, 0.01, 0.3, 2.0}) {
    const double v = JointPositionOtg::braking_velocity(d, u, kDt);
    auto travel = [&](double v0) {  // the step at v0, then braking in steps of u
      double x = 0;
      for (double w = v0; w > 0; w -= u) x += kDt * w;
      return x;
    };
    EXPECT_LE(travel(v), d * (1 + 1e-12) + 1e-18) << d;
    EXPECT_GT(travel(v * (1 + 1e-6) + 1e-12), d) << d;
  }
  EXPECT_EQ(JointPositionOtg::braking_velocity(0.0, u, kDt), 0.0);
  EXPECT_GT(JointPositionOtg::braking_velocity(1e308, u, kDt), 1e100);  // no overflow, no endless loop
  EXPECT_EQ(JointPositionOtg::braking_velocity(-1.0, u, kDt), 0.0);
}

// From rest to a fixed target, for random limits and distances: never beyond a limit, never past
// the target (monotone), exactly there and at rest in a time close to the optimum.
TEST(JointPositionOtg, RestToRestMovesStayWithinTheLimitsNeverOvershootAndArriveExactly) {
  std::mt19937 rng(7);
  std::uniform_real_distribution<double> U(0.0, 1.0);
  for (int trial = 0; trial < 40; ++trial) {
    const double V = 0.2 + 3.0 * U(rng), A = 1.0 + 20.0 * U(rng), J = 20.0 + 400.0 * U(rng);
    Checked c;
    c.configure(vec({V, 0.5 * V}), vec({A, A}), vec({J, 2 * J}));
    const double d0 = (U(rng) - 0.5) * 4.0, d1 = (U(rng) - 0.5) * 0.01;  // a long and a short move
    const core::VectorJ target = vec({d0, d1});
    core::VectorJ before = c.otg.position();
    int steps = 0;
    while (!c.otg.at_rest() || steps == 0) {
      c.step(target);
      for (int i = 0; i < 2; ++i) {
        const double s = std::copysign(1.0, target[i]);
        ASSERT_LE(s * (c.q[i] - target[i]), 1e-12) << "past the target, trial " << trial << " joint " << i;
        ASSERT_GE(s * (c.q[i] - before[i]), -1e-12) << "moved back, trial " << trial << " joint " << i;
      }
      before = c.q;
      ASSERT_LT(++steps, 100000);
    }
    c.expect_within_limits();
    EXPECT_EQ(c.q[0], target[0]);
    EXPECT_EQ(c.q[1], target[1]);
    EXPECT_EQ(c.qd.norm(), 0.0);
    // Bound: the (V, A) optimum of the longer move plus 2 A / J of the average, and a few steps.
    const double d = std::abs(d0), Vb = std::min(V, std::sqrt(d * A));
    const double t_va = d / Vb + Vb / A;
    EXPECT_LE(steps * kDt, t_va + 2 * A / J + 0.01) << trial;
  }
}

// Targets that jump every few tens of ms, behind and ahead, big and small: the limits hold at
// every step; the last target held is reached.
TEST(JointPositionOtg, JumpingTargetsAreFollowedWithinTheLimits) {
  std::mt19937 rng(11);
  std::uniform_real_distribution<double> U(-1.0, 1.0);
  Checked c;
  c.configure(vec({1.5, 1.5, 2.0, 2.4, 2.4, 3.5}), vec({6, 6, 8, 10, 10, 14}), vec({120, 120, 160, 200, 200, 280}));
  core::VectorJ target = core::VectorJ::Zero(6);
  for (int k = 0; k < 8000; ++k) {
    if (k % 37 == 0) {
      for (int i = 0; i < 6; ++i) target[i] = (k % 5 == 0 ? 2.0 : 0.05) * U(rng);
    }
    c.step(target);
  }
  int steps = 0;
  while (!c.otg.at_rest() && steps < 20000) c.step(target), ++steps;
  c.expect_within_limits();
  EXPECT_TRUE(c.otg.at_rest());
  for (int i = 0; i < 6; ++i) EXPECT_EQ(c.q[i], target[i]);
}

// stop() at full speed: the joints decelerate within the limits and come to rest; resume() goes on
// to the target from there without a jump.
TEST(JointPositionOtg, AStopIsSmoothEndsAtRestAndResumesWithoutAJump) {
  Checked c;
  c.configure(vec({2.0}), vec({8.0}), vec({160.0}));
  const core::VectorJ target = vec({5.0});
  for (int k = 0; k < 1000; ++k) c.step(target);
  ASSERT_NEAR(c.qd[0], 2.0, 1e-9);  // cruising
  c.otg.stop();
  const double at_stop = c.q[0];
  int steps = 0;
  while (!c.otg.at_rest()) {
    c.step(target);
    ASSERT_GE(c.qd[0], -1e-12);  // decelerates, never reverses
    ASSERT_LT(++steps, 5000);
  }
  c.expect_within_limits();
  // Braking from 2 rad/s at 8 rad/s² covers 0.25 rad; the average adds up to 2 A / J of speed.
  EXPECT_LE(c.q[0] - at_stop, 0.25 + 2.0 * 2 * 8.0 / 160.0 + 0.01);
  const double rest = c.q[0];
  for (int k = 0; k < 100; ++k) c.step(target);
  EXPECT_EQ(c.q[0], rest);  // holds while stopped
  c.otg.resume();
  double before = rest;
  for (int k = 0; k < 3000; ++k) {
    c.step(target);
    ASSERT_LE(std::abs(c.q[0] - before), 2.0 * kDt + 1e-12);
    before = c.q[0];
  }
  c.expect_within_limits();
  EXPECT_EQ(c.q[0], 5.0);
}

// Position limits: a target beyond one ends exactly at it, and targets jumping about near both
// limits never take a joint past them (braked for, within the other limits).
TEST(JointPositionOtg, ThePositionLimitsAreBrakedForNeverPassed) {
  Checked c;
  c.configure(vec({2.0, 3.0}), vec({8.0, 12.0}), vec({160.0, 240.0}));
  c.otg.set_position_limits(vec({-1.0, -0.5}), vec({1.0, 0.5}));
  for (int k = 0; k < 3000; ++k) c.step(vec({5.0, -5.0}));
  EXPECT_EQ(c.q[0], 1.0);
  EXPECT_EQ(c.q[1], -0.5);
  std::mt19937 rng(5);
  std::uniform_real_distribution<double> U(-1.6, 1.6);
  core::VectorJ target = vec({0.0, 0.0});
  double highest = -1e9, lowest = 1e9;
  for (int k = 0; k < 20000; ++k) {
    if (k % 53 == 0) target = vec({U(rng), U(rng)});
    c.step(target);
    for (int i = 0; i < 2; ++i) {
      const double bound = i == 0 ? 1.0 : 0.5;
      highest = std::max(highest, c.q[i] / bound);
      lowest = std::min(lowest, c.q[i] / bound);
    }
  }
  c.expect_within_limits();
  EXPECT_LE(highest, 1.0);
  EXPECT_GE(lowest, -1.0);
  EXPECT_GT(highest, 0.999);  // the limits were reached
  EXPECT_THROW(c.otg.set_position_limits(vec({0.0, 1.0}), vec({0.0, 2.0})), std::invalid_argument);
}

TEST(JointPositionOtg, ResetContinuesTheGivenMotionAndBadInputsAreRefused) {
  Checked c;
  c.configure(vec({2.0, 2.0}), vec({8.0, 8.0}), vec({160.0, 160.0}));
  c.otg.reset(vec({0.3, -0.2}), vec({1.0, -0.5}));
  c.step(vec({0.3, -0.2}));
  EXPECT_NEAR(c.q[0], 0.3 + 1.0 * kDt, 1e-6);  // goes on moving, brakes only as the jerk allows
  EXPECT_NEAR(c.q[1], -0.2 - 0.5 * kDt, 1e-6);
  EXPECT_LE(c.worst_jerk, 1.0 + 1e-6);
  core::VectorJ q, qd, qdd;
  EXPECT_EQ(c.otg.update(vec({std::nan(""), 0.0}), q, qd, qdd), rt::Status::kBadInput);
  EXPECT_EQ(c.otg.update(vec({0.0}), q, qd, qdd), rt::Status::kBadInput);
  EXPECT_EQ(q, c.q);
  try {
    JointPositionOtg g;
    g.configure(vec({1.0, 1.0}), vec({1.0, -1.0}), vec({1.0, 1.0}), kDt);
    FAIL() << "a negative acceleration limit was taken";
  } catch (const std::invalid_argument& e) {
    EXPECT_NE(std::string(e.what()).find("acceleration limit of joint 1"), std::string::npos) << e.what();
  }
}

// ---------------------------------------------------------------------------------------------
// The stream through the controller.

int64_t steady_ns() {
  return std::chrono::duration_cast<std::chrono::nanoseconds>(std::chrono::steady_clock::now().time_since_epoch()).count();
}

class StreamCell : public ::testing::Test {
 protected:
  StreamCell()
      : model_(core::load_default_robot_model()),
        config_(rt::load_controller_config(std::string(WORKCELL_RT_CONFIG_DIR) + "/controller.yaml", model_)),
        controller_(model_, config_, kSession),
        data_(model_) {
    q_home_ = vec({0.0, 0.0, 0.0, 0.0, -1.5707963, 0.0});
    status_.num_axes = 6;
    status_.servo_state = dsa_status_t::SERVO_ON;
    status_.boot_id = 0xb007;
    status_.armed_session = kSession;
    status_.motor_position.assign(6, 0.0);
    status_.motor_position_counts.assign(6, 0);
    status_.motor_velocity.assign(6, 0.0);
    status_.motor_torque_applied.assign(6, 0.0);
    for (int i = 0; i < 6; ++i) status_.motor_position[i] = q_home_[i] * model_.drive.gear_ratio[i];
    command_.motor_torque.resize(6);
    speed_ = config_.stream_speed_fraction * model_.velocity_limits();
    acceleration_ = speed_ / config_.stream_acceleration_time;
    jerk_ = acceleration_ / config_.stream_jerk_time;
    run(5);
    prev_ = controller_.reference();
    prev_qd_.setZero(6);
    prev_qdd_.setZero(6);
  }

  // Cycles of a lockstep cell: the amplifier follows the reference exactly. Every cycle's
  // reference is checked against the stream's limits; the union of the limit bits is kept.
  void run(int cycles, bool publish = true) {
    for (int k = 0; k < cycles; ++k) {
      ++status_.seq;
      status_.utime += 1000;
      ASSERT_TRUE(controller_.step(status_, command_));
      if (publish) controller_.command_published(steady_ns());
      for (int i = 0; i < 6; ++i) {
        status_.motor_velocity[i] = (command_.motor_position_reference[i] - status_.motor_position[i]) / kDt;
        status_.motor_position[i] = command_.motor_position_reference[i];
      }
      controller_.fill_status(report_);
      limits_seen_ |= report_.safety_limits;
      if (!report_.safety_text.empty()) last_text_ = report_.safety_text;
      const core::VectorJ& q = controller_.reference();
      if (prev_.size() == 6 && checking_) {
        const core::VectorJ qd = (q - prev_) / kDt, qdd = (qd - prev_qd_) / kDt, jerk = (qdd - prev_qdd_) / kDt;
        for (int i = 0; i < 6; ++i) {
          worst_speed_ = std::max(worst_speed_, std::abs(qd[i]) / speed_[i]);
          worst_acceleration_ = std::max(worst_acceleration_, std::abs(qdd[i]) / acceleration_[i]);
          worst_jerk_ = std::max(worst_jerk_, std::abs(jerk[i]) / jerk_[i]);
        }
        prev_qd_ = qd;
        prev_qdd_ = qdd;
      }
      prev_ = q;
    }
  }
  void expect_within_limits() {
    EXPECT_LE(worst_speed_, 1.0 + 1e-6);
    EXPECT_LE(worst_acceleration_, 1.0 + 1e-6);
    EXPECT_LE(worst_jerk_, 1.0 + 1e-5);
  }
  // Checks start once the mode runs (entering it from the hold of the fixture is at rest anyway).
  void enter_stream() {
    controller_command_t c{};
    c.seq = ++command_seq_;
    c.session = kSession;
    c.mode = controller_command_t::MODE_STREAM;
    ASSERT_TRUE(controller_.submit(c)) << report_.rejection;
    run(1);
    checking_ = true;
  }

  teleop_target_t joints(const core::VectorJ& q, bool deadman = true) {
    teleop_target_t t{};
    t.seq = ++target_seq_;
    t.session = kSession;
    t.deadman = deadman;
    t.kind = teleop_target_t::TARGET_JOINTS;
    t.num_joints = 6;
    t.joints.assign(q.data(), q.data() + 6);
    t.joint_velocities.assign(6, 0.0);
    t.pose.orientation[0] = 1.0;
    return t;
  }
  teleop_target_t pose(const Eigen::Isometry3d& T, bool deadman = true) {
    teleop_target_t t{};
    t.seq = ++target_seq_;
    t.session = kSession;
    t.deadman = deadman;
    t.kind = teleop_target_t::TARGET_POSE;
    const Eigen::Quaterniond r(T.linear());
    for (int i = 0; i < 3; ++i) t.pose.position[i] = T.translation()[i];
    t.pose.orientation[0] = r.w(), t.pose.orientation[1] = r.x(), t.pose.orientation[2] = r.y(), t.pose.orientation[3] = r.z();
    return t;
  }
  bool send(const teleop_target_t& t) { return controller_.submit_stream(t, steady_ns()); }
  // The stream renewed every `period` cycles (fresh seq) for `cycles`.
  void stream(const teleop_target_t& t, int cycles, int period = 20) {
    for (int k = 0; k < cycles; k += period) {
      teleop_target_t fresh = t;
      fresh.seq = ++target_seq_;
      ASSERT_TRUE(send(fresh)) << report_.stream_rejection;
      run(std::min(period, cycles - k));
    }
  }
  Eigen::Isometry3d tcp(const core::VectorJ& q) {
    core::forward_kinematics(model_, data_, q);
    return core::frame_pose(model_, data_, model_.tool_frame);
  }

  static constexpr int64_t kSession = 0x57e4a3;
  core::RobotModel model_;
  rt::ControllerConfig config_;
  rt::Controller controller_;
  core::RobotData data_;
  core::VectorJ q_home_, speed_, acceleration_, jerk_, prev_, prev_qd_, prev_qdd_;
  dsa_status_t status_{};
  dsa_command_t command_{};
  controller_status_t report_{};
  int64_t command_seq_ = 0, target_seq_ = 0;
  int32_t limits_seen_ = 0;
  std::string last_text_;
  bool checking_ = false;
  double worst_speed_ = 0, worst_acceleration_ = 0, worst_jerk_ = 0;
};

TEST_F(StreamCell, MalformedForeignAndStaleTargetsAreRefusedNamingTheField) {
  enter_stream();
  ASSERT_TRUE(send(joints(q_home_)));
  run(2);
  EXPECT_EQ(report_.stream_seq, target_seq_);
  const int64_t taken = target_seq_;
  struct Case {
    teleop_target_t t;
    const char* says;
  };
  std::vector<Case> cases;
  teleop_target_t t = joints(q_home_);
  t.session = 42;
  cases.push_back({t, "for controller session 42"});
  t = joints(q_home_);
  t.seq = taken;  // not newer
  cases.push_back({t, "stale: seq not newer than the last taken"});
  t = joints(q_home_);
  t.joints[3] = std::nan("");
  cases.push_back({t, "joints has a non-finite entry"});
  t = joints(q_home_);
  t.joint_velocities[1] = std::numeric_limits<double>::infinity();
  cases.push_back({t, "joint_velocities has a non-finite entry"});
  t = joints(q_home_);
  t.num_joints = 5;
  t.joints.resize(5);
  t.joint_velocities.resize(5);
  cases.push_back({t, "num_joints is 5"});
  t = joints(q_home_);
  t.joints[1] = 4.0;
  cases.push_back({t, "joints[1] (joint_2) = 4 rad outside"});
  t = pose(tcp(q_home_));
  t.pose.orientation[0] = 0.5;
  cases.push_back({t, "pose.orientation is not a unit quaternion"});
  t = pose(tcp(q_home_));
  t.pose.position[2] = std::nan("");
  cases.push_back({t, "pose.position has a non-finite entry"});
  t = joints(q_home_);
  t.kind = 9;
  cases.push_back({t, "unknown kind 9"});
  Eigen::Isometry3d low = tcp(q_home_);
  low.translation().z() = -0.2;  // below the keep-in zone's floor (the table), within reach
  cases.push_back({pose(low), "its TCP (0."});
  cases.push_back({pose(low), "outside keep-in box"});
  int64_t refused = report_.stream_refused;
  for (const Case& c : cases) {
    EXPECT_FALSE(send(c.t)) << c.says;
    run(1);
    EXPECT_EQ(report_.stream_refused, ++refused) << c.says;
    EXPECT_NE(report_.stream_rejection.find(c.says), std::string::npos) << report_.stream_rejection;
    EXPECT_NE(report_.stream_rejection.find("seq " + std::to_string(c.t.seq)), std::string::npos) << report_.stream_rejection;
    EXPECT_EQ(report_.stream_seq, taken);
  }
  // A refused target does not advance the seq: the next one of the stream is still taken.
  EXPECT_TRUE(send(joints(q_home_)));
  run(1);
  EXPECT_EQ(report_.stream_seq, target_seq_);
}

TEST_F(StreamCell, TheModeHoldsUntilATargetThenFollowsItWithinTheLimits) {
  enter_stream();
  const core::VectorJ start = controller_.reference();
  run(200);
  EXPECT_EQ(controller_.reference(), start);
  EXPECT_EQ(report_.mode, controller_command_t::MODE_STREAM);
  const core::VectorJ goal = vec({0.6, 0.3, -0.2, 0.8, -1.2, -1.0});
  stream(joints(goal), 3000);
  expect_within_limits();
  EXPECT_LT((controller_.reference() - goal).cwiseAbs().maxCoeff(), 1e-12);
  EXPECT_EQ(limits_seen_ & ~controller_status_t::LIMIT_MISSED_CYCLES, 0) << last_text_;
}

TEST_F(StreamCell, ReleasingTheDeadmanStopsSmoothlyAndHoldsAndARePressResumesWithoutAJump) {
  enter_stream();
  const core::VectorJ goal = vec({1.5, 0.5, -0.5, 1.5, -1.0, 2.0});
  stream(joints(goal), 500);
  const core::VectorJ before = controller_.reference();
  run(1);
  const double moving = (controller_.reference() - before).norm();
  ASSERT_GT(moving, 1e-4);  // well under way
  stream(joints(goal, false), 1000);
  EXPECT_TRUE(report_.safety_limits & controller_status_t::LIMIT_DEADMAN);
  EXPECT_NE(report_.safety_text.find("deadman released"), std::string::npos) << report_.safety_text;
  const core::VectorJ held = controller_.reference();
  stream(joints(goal, false), 300);
  EXPECT_EQ(controller_.reference(), held);
  EXPECT_GT((goal - held).cwiseAbs().maxCoeff(), 0.1);  // stopped short
  stream(joints(goal), 4000);
  expect_within_limits();  // the stop and the restart included
  EXPECT_LT((controller_.reference() - goal).cwiseAbs().maxCoeff(), 1e-12);
  EXPECT_FALSE(report_.safety_limits & controller_status_t::LIMIT_DEADMAN);
}

TEST_F(StreamCell, AStaleStreamStopsSmoothlyAndANewTargetResumesFromRest) {
  enter_stream();
  const core::VectorJ goal = vec({-1.2, 0.4, 0.3, -1.0, -1.3, 1.0});
  stream(joints(goal), 400);
  // The operator's device goes silent.
  run(1500);
  EXPECT_TRUE(report_.safety_limits & controller_status_t::LIMIT_COMMAND_TIMEOUT);
  EXPECT_NE(report_.safety_text.find("stream stale"), std::string::npos) << report_.safety_text;
  const core::VectorJ held = controller_.reference();
  run(100);
  EXPECT_EQ(controller_.reference(), held);
  stream(joints(goal), 4000);
  expect_within_limits();
  EXPECT_LT((controller_.reference() - goal).cwiseAbs().maxCoeff(), 1e-12);
}

TEST_F(StreamCell, AnUnreachablePoseHoldsAtTheNearestReachablePoseAndSaysSo) {
  enter_stream();
  const Eigen::Isometry3d from = tcp(controller_.reference());
  Eigen::Isometry3d far = from;
  far.translation() += Eigen::Vector3d(0.0, 0.0, 1.5);  // straight up, beyond the arm's reach
  ASSERT_TRUE(send(pose(far)));
  stream(pose(far), 6000);
  EXPECT_TRUE(report_.safety_limits & controller_status_t::LIMIT_UNREACHABLE) << report_.safety_text;
  EXPECT_NE(report_.safety_text.find("target out of reach by"), std::string::npos) << report_.safety_text;
  EXPECT_NE(report_.safety_text.find("holding at the nearest reachable pose"), std::string::npos);
  expect_within_limits();
  // Held at the edge of the reach (each target's bisection runs from where the reference is, so
  // the edge is reached on the line from there): 5 mm further towards the target has no IK.
  const Eigen::Isometry3d at = tcp(controller_.reference());
  EXPECT_GT(at.translation().z() - from.translation().z(), 0.1);
  core::AnalyticIk ik(model_);
  core::VectorJ q;
  Eigen::Isometry3d further = at;
  further.translation() += 0.005 * (far.translation() - at.translation()).normalized();
  // ... or, when a joint limit is what ends the reach, stopped by the generator's margin inside it.
  const core::VectorJ lo = model_.lower_limits().array() + config_.stream_limit_margin;
  const core::VectorJ hi = model_.upper_limits().array() - config_.stream_limit_margin;
  const core::VectorJ& ref = controller_.reference();
  const double to_margin = std::min((ref - lo).minCoeff(), (hi - ref).minCoeff());
  EXPECT_TRUE(!ik.solve_nearest(further, ref, q) || to_margin < 1e-6) << "inside the margin by " << to_margin;
  const double shortfall_mm = (far.translation() - at.translation()).norm() * 1e3;
  EXPECT_NE(report_.safety_text.find("by " + std::to_string(static_cast<int>(std::lround(shortfall_mm))) + " mm"),
            std::string::npos)
      << report_.safety_text << " vs " << shortfall_mm;
  const core::VectorJ held = controller_.reference();
  stream(pose(far), 200);
  EXPECT_LT((controller_.reference() - held).norm(), 1e-9);
  // Far in front with the tool's orientation kept: held stretched out towards it, the orientation
  // as asked (the search runs from the last target taken, on the line to this one), and the same
  // answer for every repetition of the target whatever the reference did meanwhile.
  stream(pose(from), 6000);
  Eigen::Isometry3d ahead = from;
  ahead.translation() += Eigen::Vector3d(2.0, 0.0, 0.0);
  stream(pose(ahead), 8000);
  const Eigen::Isometry3d there = tcp(controller_.reference());
  EXPECT_TRUE(report_.safety_limits & controller_status_t::LIMIT_UNREACHABLE);
  EXPECT_LT(Eigen::Quaterniond(there.linear()).angularDistance(Eigen::Quaterniond(ahead.linear())), 1e-6);
  EXPECT_GT(there.translation().x() - from.translation().x(), 0.25) << "not stretched out towards the target";
  Eigen::Isometry3d beyond = there;
  beyond.translation().x() += 0.005;
  EXPECT_FALSE(ik.solve_nearest(beyond, controller_.reference(), q));  // the edge of the reach
  EXPECT_LT((there.translation() - from.translation()).cross(Eigen::Vector3d::UnitX()).norm(), 1e-6);  // on the line
  EXPECT_EQ(report_.safety_text.find("deg"), std::string::npos) << report_.safety_text;
  // A reachable target again clears it.
  stream(pose(from), 6000);
  EXPECT_FALSE(report_.safety_limits & controller_status_t::LIMIT_UNREACHABLE);
  EXPECT_LT((tcp(controller_.reference()).translation() - from.translation()).norm(), 1e-6);
}

// A pose stream moving the TCP along a line: each target's IK is the one nearest the reference
// (no branch or 2 pi wrist flip), so the joints move continuously and the TCP ends on the pose.
TEST_F(StreamCell, PoseTargetsFollowTheIkSolutionNearestTheReference) {
  const core::VectorJ start = vec({0.3, 0.2, -0.3, 0.5, -1.0, 2.9});  // joint 6 near +pi: a flip would show
  controller_command_t c{};
  c.seq = ++command_seq_;
  c.session = kSession;
  c.mode = controller_command_t::MODE_JOINT_TARGET;
  c.num_joints = 6;
  c.joint_target.assign(start.data(), start.data() + 6);
  c.speed_scale = 1.0;
  ASSERT_TRUE(controller_.submit(c)) << report_.rejection;
  run(4000);
  ASSERT_LT((controller_.reference() - start).norm(), 1e-9);
  prev_ = controller_.reference();
  enter_stream();
  Eigen::Isometry3d T = tcp(start);
  for (int k = 0; k < 100; ++k) {
    T.translation() += Eigen::Vector3d(0.001, -0.0015, 0.0005);
    T.linear() = T.linear() * Eigen::AngleAxisd(0.004, Eigen::Vector3d::UnitZ()).toRotationMatrix();
    ASSERT_TRUE(send(pose(T))) << report_.stream_rejection;
    run(20);
    EXPECT_LT((controller_.reference() - start).cwiseAbs().maxCoeff(), 0.6) << "a jump to another branch at " << k;
  }
  stream(pose(T), 2000);
  expect_within_limits();
  const Eigen::Isometry3d at = tcp(controller_.reference());
  EXPECT_LT((at.translation() - T.translation()).norm(), 1e-6);
  EXPECT_LT(Eigen::Quaterniond(at.linear()).angularDistance(Eigen::Quaterniond(T.linear())), 1e-6);
  EXPECT_EQ(limits_seen_ & ~controller_status_t::LIMIT_MISSED_CYCLES, 0) << last_text_;
}

// From each taken target's arrival to the first command computed from it: one sample per target
// taken in the mode, none for targets that arrive while another mode runs.
TEST_F(StreamCell, TheLatencyFromATargetToItsFirstCommandIsMeasured) {
  for (int k = 0; k < 5; ++k) {  // in HOLD: not the stream's commands
    ASSERT_TRUE(send(joints(q_home_)));
    run(3);
  }
  EXPECT_EQ(controller_.stream_latency().count(), 0);
  enter_stream();
  for (int k = 0; k < 50; ++k) {
    ASSERT_TRUE(send(joints(q_home_)));
    run(3);
  }
  EXPECT_EQ(controller_.stream_latency().count(), 50);
  EXPECT_GT(report_.stream_latency_p50_us, 0.0);
  EXPECT_GE(report_.stream_latency_p99_us, report_.stream_latency_p50_us);
  EXPECT_GE(report_.stream_latency_max_us, report_.stream_latency_p99_us - 1.0);
  // Two targets before one cycle: the older was never a command's, the newer counts once.
  ASSERT_TRUE(send(joints(q_home_)));
  ASSERT_TRUE(send(joints(q_home_)));
  run(3);
  EXPECT_EQ(controller_.stream_latency().count(), 51);
}

// The chapter-4 filter stays on: a target behind a sphere is approached without the robot's
// capsules reaching it (the filter acts, LIMIT_CLEARANCE), the clearance positive throughout.
TEST_F(StreamCell, TheCollisionFilterStaysActive) {
  enter_stream();
  const core::VectorJ goal = vec({0.0, 0.6, -0.3, 0.0, -1.0, 0.0});
  const Eigen::Vector3d midway = 0.5 * (tcp(controller_.reference()).translation() + tcp(goal).translation());
  obstacle_list_t list{};
  list.frame = "base_link";
  obstacle_t o{};
  o.id = "ball";
  o.shape = obstacle_t::SHAPE_SPHERE;
  o.radius = 0.06;
  for (int i = 0; i < 3; ++i) o.pose.position[i] = midway[i];
  o.pose.orientation[0] = 1.0;
  list.obstacles = {o};
  list.num_obstacles = 1;
  controller_.set_obstacles(list);
  double closest = std::numeric_limits<double>::infinity();
  for (int k = 0; k < 150; ++k) {
    stream(joints(goal), 20);
    closest = std::min(closest, report_.clearance);
  }
  EXPECT_TRUE(limits_seen_ & controller_status_t::LIMIT_CLEARANCE);
  EXPECT_GT(closest, 0.0);
}

// A random stream as a careless device sends it: small pose steps, big jumps, poses out of reach,
// random joint targets, NaN, broken quaternions, foreign sessions, replays, released deadman,
// silent gaps. Every refusal is counted and said; the reference keeps the generator's limits
// throughout (no safety stop is ever needed: targets stay inside the keep-in zone).
TEST_F(StreamCell, ARandomStreamOfGoodAndBadTargetsKeepsEveryLimitAndSaysEveryRefusal) {
  enter_stream();
  std::mt19937 rng(3);
  std::uniform_real_distribution<double> U(0.0, 1.0);
  const Eigen::Isometry3d home = tcp(q_home_);
  Eigen::Isometry3d T = home;
  int expected_refusals = 0, unreachable = 0;
  const int64_t refused_before = report_.stream_refused;
  for (int k = 0; k < 2000; ++k) {
    const double r = U(rng);
    teleop_target_t t;
    bool bad = false;
    if (r < 0.45) {  // a jog step
      T.translation() += 0.004 * Eigen::Vector3d(U(rng) - 0.5, U(rng) - 0.5, U(rng) - 0.5);
      T.linear() = T.linear() * Eigen::AngleAxisd(0.02 * (U(rng) - 0.5), Eigen::Vector3d::UnitX()).toRotationMatrix();
      t = pose(T);
    } else if (r < 0.55) {  // a jump
      T = home;
      T.translation() += Eigen::Vector3d(0.2 * (U(rng) - 0.5), 0.3 * (U(rng) - 0.5), 0.2 * (U(rng) - 0.5));
      t = pose(T);
    } else if (r < 0.6) {  // out of reach
      Eigen::Isometry3d far = home;
      far.translation() += Eigen::Vector3d(0.0, 0.0, 0.8 + U(rng));
      t = pose(far);
      ++unreachable;
    } else if (r < 0.65) {  // joints
      core::VectorJ q = q_home_;
      for (int i = 0; i < 6; ++i) q[i] += 0.3 * (U(rng) - 0.5);
      t = joints(q);
    } else if (r < 0.7) {
      t = pose(T);
      t.pose.position[k % 3] = std::nan("");
      bad = true;
    } else if (r < 0.74) {
      t = pose(T);
      t.pose.orientation[1] += 0.3;
      bad = true;
    } else if (r < 0.77) {
      t = pose(T);
      t.session = kSession + 1;
      bad = true;
    } else if (r < 0.8) {
      t = pose(T);
      t.seq = target_seq_ - 3;  // a replay
      bad = true;
    } else if (r < 0.9) {
      t = pose(T, false);
    } else {
      t = pose(T);
      run(150);  // the device went silent first
    }
    const bool taken = send(t);
    EXPECT_EQ(taken, !bad) << k << ": " << report_.stream_rejection;
    expected_refusals += bad;
    run(5 + static_cast<int>(20 * U(rng)));
    if (bad) EXPECT_NE(report_.stream_rejection.find("seq " + std::to_string(t.seq) + ":"), std::string::npos);
  }
  EXPECT_EQ(report_.stream_refused - refused_before, expected_refusals);
  EXPECT_GT(unreachable, 50);
  EXPECT_TRUE(limits_seen_ & controller_status_t::LIMIT_UNREACHABLE);
  EXPECT_TRUE(limits_seen_ & controller_status_t::LIMIT_DEADMAN);
  EXPECT_TRUE(limits_seen_ & controller_status_t::LIMIT_COMMAND_TIMEOUT);
  const int32_t safety = controller_status_t::LIMIT_JOINT_POSITION | controller_status_t::LIMIT_JOINT_VELOCITY |
                         controller_status_t::LIMIT_WORKSPACE | controller_status_t::LIMIT_DSA_ALARM;
  EXPECT_EQ(limits_seen_ & safety, 0) << last_text_;
  expect_within_limits();
  EXPECT_GT(worst_speed_, 0.5);  // the limits were approached, not just respected
  EXPECT_GT(worst_jerk_, 0.9);
}

TEST_F(StreamCell, TheModesAfterTheLastAreUnknown) {
  controller_command_t c{};
  c.seq = ++command_seq_;
  c.session = kSession;
  c.mode = controller_command_t::MODE_LQ_TRACKING + 1;
  EXPECT_FALSE(controller_.submit(c));
  run(1);
  EXPECT_EQ(report_.rejection, "unknown mode 9");
}

// MODE_LQ_TRACKING is wired to the same stream: taken by a command, it tracks a joint target
// (its own tests are lq_test's), and its commands count in the latency figure.
TEST_F(StreamCell, LqTrackingFollowsTheSameStream) {
  controller_command_t c{};
  c.seq = ++command_seq_;
  c.session = kSession;
  c.mode = controller_command_t::MODE_LQ_TRACKING;
  ASSERT_TRUE(controller_.submit(c)) << report_.rejection;
  run(1);
  EXPECT_EQ(report_.mode, controller_command_t::MODE_LQ_TRACKING);
  core::VectorJ goal = q_home_;
  goal[1] += 0.1;
  goal[2] -= 0.1;
  stream(joints(goal), 3000);
  EXPECT_LT((controller_.reference() - goal).cwiseAbs().maxCoeff(), 1e-3);
  EXPECT_EQ(controller_.stream_latency().count(), 150);
  run(500);  // silent: stale
  EXPECT_TRUE(report_.safety_limits & controller_status_t::LIMIT_COMMAND_TIMEOUT) << report_.safety_text;
}

#ifdef WORKCELL_TEST_COUNTS_ALLOCATIONS
TEST_F(StreamCell, TheStreamModesCycleDoesNotAllocate) {
  enter_stream();
  obstacle_list_t list{};
  obstacle_t o{};
  o.shape = obstacle_t::SHAPE_SPHERE;
  o.radius = 0.05;
  o.pose.position[0] = 0.45, o.pose.position[2] = 0.35, o.pose.orientation[0] = 1.0;
  list.obstacles = {o};
  list.num_obstacles = 1;
  controller_.set_obstacles(list);
  // The process's cycle: step, publish, the status every 10th.
  auto cycles = [&](int count) {
    for (int k = 0; k < count; ++k) {
      ++status_.seq;
      status_.utime += 1000;
      controller_.step(status_, command_);
      controller_.command_published(steady_ns());
      for (int i = 0; i < 6; ++i) status_.motor_position[i] = command_.motor_position_reference[i];
      if (k % 10 == 0) controller_.fill_status(report_);
    }
  };
  const core::VectorJ goal = vec({0.4, 0.2, -0.2, 0.4, -1.2, 0.5});
  ASSERT_TRUE(send(joints(goal)));
  cycles(20);
  g_allocations = 0;
  g_counting = true;
  cycles(300);  // moving, then stale: the stop too
  g_counting = false;
  EXPECT_EQ(g_allocations.load(), 0);
  ASSERT_TRUE(send(pose(tcp(q_home_))));
  g_allocations = 0;
  g_counting = true;
  cycles(300);
  g_counting = false;
  EXPECT_EQ(g_allocations.load(), 0);
}
#endif

}  // namespace

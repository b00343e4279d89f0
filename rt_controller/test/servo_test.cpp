// The servo of Fig. 2.3 on its own: the model feedforward (2.3)-(2.4), the PID on the joint error
// through the gear ratios, the clamped integrator (anti-windup), its reset and switch-off, and the
// refusal of bad input and bad gains.
#include <gtest/gtest.h>

#include <cmath>
#include <limits>

#include "servo.hpp"
#include "workcell/core/dynamics.hpp"

namespace {

using namespace workcell;
using rt::Servo;
using rt::ServoGains;
using rt::Status;

class ServoTest : public ::testing::Test {
 protected:
  ServoTest() : model_(core::load_default_robot_model()), data_(model_) {
    const int n = model_.dof();
    gains_.kp = core::VectorJ::Constant(n, 1000.0);
    gains_.ki = core::VectorJ::Constant(n, 2000.0);
    gains_.kd = core::VectorJ::Constant(n, 30.0);
    gains_.integral_limit = core::VectorJ::Constant(n, 5.0);
    q_.setZero(n);
    q_ << 0.1, 0.2, -0.3, 0.4, -1.2, 0.6;
    qd_.setZero(n);
    zero_ = core::VectorJ::Zero(n);
  }

  // The model's motor torque for the reference motion at the measured q (what the servo adds the PID to).
  core::VectorJ feedforward(const core::VectorJ& qd_ref, const core::VectorJ& qdd_ref) {
    core::VectorJ tau(model_.dof());
    core::motor_torque(model_, data_, q_, qd_ref, qdd_ref, Eigen::Matrix<double, 6, 1>::Zero(), tau);
    return tau;
  }

  core::RobotModel model_;
  core::RobotData data_;
  ServoGains gains_;
  core::VectorJ q_, qd_, zero_;
  const Eigen::Matrix<double, 6, 1> no_wrench_ = Eigen::Matrix<double, 6, 1>::Zero();
  const double dt_ = 1e-3;
};

TEST_F(ServoTest, OnTheReferenceItCommandsTheFeedforwardAlone) {
  Servo servo(model_, gains_);
  core::VectorJ qd_ref(6), qdd_ref(6), tau;
  qd_ref << 0.1, -0.2, 0.3, 0.0, 0.5, -0.1;
  qdd_ref << 1.0, 0.5, -0.5, 2.0, 0.0, 1.0;
  qd_ = qd_ref;
  ASSERT_EQ(servo.update(q_, qd_, q_, qd_ref, qdd_ref, no_wrench_, dt_, tau), Status::kOk);
  const core::VectorJ expected = feedforward(qd_ref, qdd_ref);
  for (int i = 0; i < 6; ++i) EXPECT_NEAR(tau[i], expected[i], 1e-9 * (1.0 + std::abs(expected[i]))) << "joint " << i + 1;
  EXPECT_NEAR((servo.feedforward() - expected).norm(), 0.0, 1e-9);
}

// A position error e and a velocity error on joint i alone: (kp e + ki e dt + kd de) / N_i on that
// motor, nothing on the others (beyond the feedforward).
TEST_F(ServoTest, PidActsOnTheJointErrorThroughTheGearRatio) {
  for (int i = 0; i < 6; ++i) {
    Servo servo(model_, gains_);
    core::VectorJ q_ref = q_, qd_ref = zero_, tau;
    q_ref[i] += 0.001;
    qd_ref[i] = 0.01;
    ASSERT_EQ(servo.update(q_, qd_, q_ref, qd_ref, zero_, no_wrench_, dt_, tau), Status::kOk);
    // The feedforward is evaluated with the reference velocity: take it from the servo.
    const double joint = 1000.0 * 0.001 + 2000.0 * 0.001 * dt_ + 30.0 * 0.01;
    EXPECT_NEAR(tau[i] - servo.feedforward()[i], joint / model_.drive.gear_ratio[i], 1e-12) << "joint " << i + 1;
    for (int j = 0; j < 6; ++j)
      if (j != i) EXPECT_NEAR(tau[j], servo.feedforward()[j], 1e-12) << "joint " << j + 1 << " moved for joint " << i + 1;
  }
}

// The integrator grows by ki e dt per cycle up to integral_limit and no further; reset() and
// set_integral(false) clear it.
TEST_F(ServoTest, IntegratorIsClampedResetAndSwitchedOff) {
  Servo servo(model_, gains_);
  core::VectorJ q_ref = q_, tau;
  q_ref[0] += 0.01;  // ki e = 20 N·m/s: 5 N·m (the limit) after 250 cycles
  const double N = model_.drive.gear_ratio[0];
  auto integral_part = [&] {
    servo.update(q_, qd_, q_ref, zero_, zero_, no_wrench_, dt_, tau);
    return (tau[0] - servo.feedforward()[0]) * N - 1000.0 * 0.01;
  };
  double last = 0;
  for (int k = 1; k <= 100; ++k) last = integral_part();
  EXPECT_NEAR(last, 100 * 2000.0 * 0.01 * dt_, 1e-9);
  for (int k = 0; k < 1000; ++k) last = integral_part();
  EXPECT_NEAR(last, 5.0, 1e-9);  // clamped
  servo.reset();
  EXPECT_NEAR(integral_part(), 2000.0 * 0.01 * dt_, 1e-9);  // one cycle's worth after the reset
  servo.set_integral(false);
  for (int k = 0; k < 10; ++k) EXPECT_NEAR(integral_part(), 0.0, 1e-9);
  servo.set_integral(true);
  EXPECT_NEAR(integral_part(), 2000.0 * 0.01 * dt_, 1e-9);
}

TEST_F(ServoTest, NonFiniteInputIsRefusedAndBadGainsThrow) {
  Servo servo(model_, gains_);
  core::VectorJ tau = core::VectorJ::Constant(6, 7.0);
  core::VectorJ bad = q_;
  bad[3] = std::numeric_limits<double>::quiet_NaN();
  EXPECT_EQ(servo.update(bad, qd_, q_, zero_, zero_, no_wrench_, dt_, tau), Status::kBadInput);
  EXPECT_EQ(servo.update(q_, qd_, q_, zero_, bad, no_wrench_, dt_, tau), Status::kBadInput);
  Eigen::Matrix<double, 6, 1> wrench = no_wrench_;
  wrench[2] = std::numeric_limits<double>::infinity();
  EXPECT_EQ(servo.update(q_, qd_, q_, zero_, zero_, wrench, dt_, tau), Status::kBadInput);

  ServoGains g = gains_;
  g.kp = core::VectorJ::Constant(5, 1.0);
  EXPECT_THROW(Servo(model_, g), std::invalid_argument);
  g = gains_;
  g.kd[2] = -1.0;
  EXPECT_THROW(Servo(model_, g), std::invalid_argument);
  g = gains_;
  g.integral_limit[0] = std::numeric_limits<double>::quiet_NaN();
  EXPECT_THROW(Servo(model_, g), std::invalid_argument);
}

}  // namespace

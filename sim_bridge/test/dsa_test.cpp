// The servo amplifier's contract with its master: watchdog, bad commands, clipping, encoders.
#include <gtest/gtest.h>

#include <cmath>

#include "dsa.hpp"

using namespace workcell;
using namespace workcell::sim;

namespace {

DsaConfig config(int watchdog = 4) {
  DsaConfig c;
  c.num_axes = 6;
  c.watchdog_cycles = watchdog;
  c.torque_limit = Eigen::VectorXd::Constant(6, 2.0);
  c.torque_constant = Eigen::VectorXd::Constant(6, 0.5);
  c.counts_per_rev.assign(6, 1 << 20);
  return c;
}

dsa_command_t command(int64_t status_seq, double torque = 0.5) {
  dsa_command_t c;
  c.status_seq = status_seq;
  c.num_axes = 6;
  c.mode = dsa_command_t::MODE_TORQUE;
  c.motor_torque.assign(6, torque);
  c.motor_current.assign(6, 0.0);
  c.motor_position_reference.assign(6, 0.0);
  c.servo_on = true;
  c.brake_release.assign(6, true);
  c.alarm_reset = false;
  return c;
}

}  // namespace

TEST(Dsa, AppliesValidCommands) {
  ServoAmplifier dsa(config());
  const dsa_command_t c = command(0, 1.5);
  dsa.update(&c, 0);
  EXPECT_EQ(dsa.servo_state(), dsa_status_t::SERVO_ON);
  EXPECT_DOUBLE_EQ(dsa.applied_torque()[3], 1.5);
  EXPECT_FALSE(dsa.brake_engaged(3));
  EXPECT_EQ(dsa.alarms(), 0);
}

TEST(Dsa, WatchdogTripsAfterConfiguredCyclesAndLatches) {
  for (int watchdog : {1, 4, 10}) {
    ServoAmplifier dsa(config(watchdog));
    const dsa_command_t c = command(0);
    dsa.update(&c, 0);
    for (int k = 1; k <= watchdog; ++k) {
      dsa.update(nullptr, k);
      EXPECT_EQ(dsa.servo_state(), dsa_status_t::SERVO_ON) << "tripped early after " << k << " silent cycles";
    }
    dsa.update(nullptr, watchdog + 1);
    EXPECT_EQ(dsa.servo_state(), dsa_status_t::SERVO_ALARM);
    EXPECT_TRUE(dsa.alarms() & dsa_status_t::ALARM_WATCHDOG);
    EXPECT_TRUE(dsa.brake_engaged(0));
    EXPECT_EQ(dsa.applied_torque().norm(), 0.0);
    // Commands do not restart it...
    const dsa_command_t again = command(watchdog + 2);
    dsa.update(&again, watchdog + 2);
    EXPECT_EQ(dsa.servo_state(), dsa_status_t::SERVO_ALARM);
    // ...until an explicit reset, after which servo_on is needed again.
    dsa_command_t reset = command(watchdog + 3);
    reset.alarm_reset = true;
    reset.servo_on = false;
    dsa.update(&reset, watchdog + 3);
    EXPECT_EQ(dsa.servo_state(), dsa_status_t::SERVO_OFF);
    EXPECT_EQ(dsa.alarms(), 0);
    const dsa_command_t on = command(watchdog + 4);
    dsa.update(&on, watchdog + 4);
    EXPECT_EQ(dsa.servo_state(), dsa_status_t::SERVO_ON);
  }
}

TEST(Dsa, NanAndWrongLengthCommandsAreRejected) {
  {
    ServoAmplifier dsa(config());
    dsa_command_t c = command(0);
    c.motor_torque[2] = std::nan("");
    dsa.update(&c, 0);
    EXPECT_EQ(dsa.servo_state(), dsa_status_t::SERVO_ALARM);
    EXPECT_TRUE(dsa.alarms() & dsa_status_t::ALARM_BAD_COMMAND);
    EXPECT_NE(dsa.alarm_text().find("axis 3"), std::string::npos) << dsa.alarm_text();
    EXPECT_EQ(dsa.applied_torque().norm(), 0.0);  // never integrated
  }
  {
    ServoAmplifier dsa(config());
    dsa_command_t c = command(0);
    c.num_axes = 5;
    c.motor_torque.resize(5);
    c.motor_current.resize(5);
    c.brake_release.resize(5);
    c.motor_position_reference.resize(5);
    dsa.update(&c, 0);
    EXPECT_TRUE(dsa.alarms() & dsa_status_t::ALARM_BAD_COMMAND);
    EXPECT_NE(dsa.alarm_text().find("num_axes 5"), std::string::npos) << dsa.alarm_text();
  }
  {
    ServoAmplifier dsa(config());
    dsa_command_t c = command(0);
    c.mode = 7;
    dsa.update(&c, 0);
    EXPECT_TRUE(dsa.alarms() & dsa_status_t::ALARM_BAD_COMMAND);
  }
}

TEST(Dsa, ClipsAndFlagsTorqueBeyondTheLimit) {
  ServoAmplifier dsa(config());
  dsa_command_t c = command(0, 5.0);
  c.motor_torque[1] = -9.0;
  dsa.update(&c, 0);
  EXPECT_EQ(dsa.servo_state(), dsa_status_t::SERVO_ON);  // clipping is a warning, not a trip
  EXPECT_DOUBLE_EQ(dsa.applied_torque()[0], 2.0);
  EXPECT_DOUBLE_EQ(dsa.applied_torque()[1], -2.0);
  EXPECT_TRUE(dsa.alarms() & dsa_status_t::ALARM_TORQUE_CLIPPED);
}

TEST(Dsa, CurrentModeUsesTheTorqueConstant) {
  ServoAmplifier dsa(config());
  dsa_command_t c = command(0);
  c.mode = dsa_command_t::MODE_CURRENT;
  c.motor_current.assign(6, 2.0);
  dsa.update(&c, 0);
  EXPECT_DOUBLE_EQ(dsa.applied_torque()[0], 1.0);
}

TEST(Dsa, LateCommandsAreFlagged) {
  ServoAmplifier dsa(config());
  const dsa_command_t c = command(3);
  dsa.update(&c, 5);
  EXPECT_TRUE(dsa.alarms() & dsa_status_t::ALARM_LATE_COMMAND);
  EXPECT_EQ(dsa.servo_state(), dsa_status_t::SERVO_ON);
}

TEST(Dsa, EncoderIsQuantisedAndVelocityFromCounts) {
  ServoAmplifier dsa(config());
  dsa_status_t s;
  const double per_count = 2 * M_PI / (1 << 20);
  Eigen::VectorXd p = Eigen::VectorXd::Constant(6, 1.0);
  dsa.fill_status(0, 0, p, s);
  EXPECT_EQ(s.motor_position_counts[0], std::llround(1.0 / per_count));
  EXPECT_LE(std::abs(s.motor_position[0] - 1.0), per_count / 2);
  p.array() += 0.002;  // 2 mrad in one 1 ms cycle = 2 rad/s
  dsa.fill_status(1000, 1, p, s);
  EXPECT_NEAR(s.motor_velocity[0], 2.0, per_count / 0.001);
  EXPECT_EQ(s.seq, 1);
  EXPECT_EQ(s.num_axes, 6);
}

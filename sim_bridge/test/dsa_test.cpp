// The servo amplifier's contract with its master: watchdog, bad commands, clipping, encoders.
#include <gtest/gtest.h>

#include <cmath>
#include <iostream>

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

constexpr int64_t kMaster = 0x5e5510a;   // the controller's session
constexpr int64_t kStranger = 0x0bad;    // another publisher's

dsa_command_t command(int64_t status_seq, double torque = 0.5, int64_t session = kMaster) {
  dsa_command_t c;
  c.status_seq = status_seq;
  c.session = session;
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

// ---- Command authority: the amplifier obeys the one session it armed to ----

TEST(DsaAuthority, PowersUpUnarmedWithARandomBootIdAndArmsToTheFirstServoOn) {
  ServoAmplifier a(config()), b(config());
  EXPECT_NE(a.boot_id(), 0);
  EXPECT_NE(a.boot_id(), b.boot_id());  // 64 random bits: equal once in 2^64
  DsaConfig injected = config();
  injected.boot_id = 77;
  ServoAmplifier dsa(injected);
  dsa_status_t s;
  dsa.fill_status(0, 0, Eigen::VectorXd::Zero(6), s);
  EXPECT_EQ(s.boot_id, 77);
  EXPECT_EQ(s.armed_session, 0);
  dsa_command_t off = command(0, 0.0, kStranger);
  off.servo_on = false;
  dsa.update(&off, 0);  // a servo-off command does not arm
  EXPECT_EQ(dsa.armed_session(), 0);
  const dsa_command_t on = command(1);
  dsa.update(&on, 1);
  EXPECT_EQ(dsa.armed_session(), kMaster);
  EXPECT_EQ(dsa.servo_state(), dsa_status_t::SERVO_ON);
  dsa.fill_status(1000, 1, Eigen::VectorXd::Zero(6), s);
  EXPECT_EQ(s.armed_session, kMaster);
}

// The attack: while the master commands zero torque, a second publisher streams 1 N·m on
// motor 1 (before and after the master's command of each cycle) and tries to switch the servo off
// and reset. Nothing of it is applied; every packet is counted.
TEST(DsaAuthority, ForeignStreamIsIgnoredAndCounted) {
  ServoAmplifier dsa(config());
  dsa_command_t clipped = command(0, 9.0);  // a warning the stranger's reset must not clear
  dsa.update(&clipped, 0);
  ASSERT_TRUE(dsa.alarms() & dsa_status_t::ALARM_TORQUE_CLIPPED);
  int64_t sent = 0;
  for (int64_t k = 1; k <= 500; ++k) {
    dsa_command_t foreign = command(k, 0.0, kStranger);
    foreign.motor_torque[0] = 1.0;
    foreign.servo_on = k % 2;
    foreign.alarm_reset = k % 3 == 0;
    dsa.receive(foreign);
    dsa.receive(command(k, 0.0));
    dsa.receive(foreign);
    sent += 2;
    dsa.update(k);
    ASSERT_EQ(dsa.applied_torque().norm(), 0.0) << "cycle " << k;
    ASSERT_EQ(dsa.servo_state(), dsa_status_t::SERVO_ON) << "cycle " << k;
  }
  EXPECT_TRUE(dsa.alarms() & dsa_status_t::ALARM_TORQUE_CLIPPED) << "a foreign reset cleared the master's alarms";
  dsa_status_t s;
  dsa.fill_status(0, 501, Eigen::VectorXd::Zero(6), s);
  EXPECT_EQ(s.foreign_commands, sent);
  EXPECT_EQ(s.armed_session, kMaster);
  EXPECT_EQ(s.missed_commands, 0);
  EXPECT_EQ(s.refused_commands, 0);
}

// Foreign commands do not feed the watchdog: a stranger cannot keep a dead master's servo alive.
TEST(DsaAuthority, ForeignCommandsDoNotFeedTheWatchdog) {
  ServoAmplifier dsa(config(4));
  const dsa_command_t on = command(0);
  dsa.update(&on, 0);
  for (int64_t k = 1; k <= 5; ++k) {
    const dsa_command_t foreign = command(k, 0.0, kStranger);
    dsa.update(&foreign, k);
  }
  EXPECT_EQ(dsa.servo_state(), dsa_status_t::SERVO_ALARM);
  EXPECT_TRUE(dsa.alarms() & dsa_status_t::ALARM_WATCHDOG);
  EXPECT_EQ(dsa.missed_commands(), 5);
  EXPECT_EQ(dsa.foreign_commands(), 5);
}

// Re-arm is explicit: another session's alarm_reset, and only once the armed session has been
// quiet for more than watchdog_cycles. Then the old session is the foreign one.
TEST(DsaAuthority, RearmOnlyAfterTheArmedSessionWentQuietAndAReset) {
  const int watchdog = 4;
  ServoAmplifier dsa(config(watchdog));
  const dsa_command_t on = command(0);
  dsa.update(&on, 0);
  int64_t k = 1;
  dsa_command_t reset = command(0, 0.0, kStranger);
  reset.alarm_reset = true;
  reset.servo_on = false;
  // Quiet for 1..watchdog cycles: not yet quiet enough, the stranger's reset is refused.
  for (; k <= watchdog; ++k) {
    dsa.update(k);
    reset.status_seq = k;
    dsa.receive(reset);
    EXPECT_EQ(dsa.armed_session(), kMaster) << "re-armed after " << k << " quiet cycles";
  }
  dsa.update(k++);  // watchdog + 1 quiet cycles: the watchdog trips
  ASSERT_EQ(dsa.servo_state(), dsa_status_t::SERVO_ALARM);
  const int64_t foreign_before = dsa.foreign_commands();
  // Quiet enough, but without a reset: still foreign.
  const dsa_command_t plain = command(k, 0.0, kStranger);
  dsa.update(&plain, k++);
  EXPECT_EQ(dsa.armed_session(), kMaster);
  EXPECT_EQ(dsa.foreign_commands(), foreign_before + 1);
  // With a reset: re-armed, alarms cleared, servo off until the new session switches it on.
  reset.status_seq = k;
  dsa.update(&reset, k++);
  EXPECT_EQ(dsa.armed_session(), kStranger);
  EXPECT_EQ(dsa.alarms(), 0);
  EXPECT_EQ(dsa.servo_state(), dsa_status_t::SERVO_OFF);
  const dsa_command_t successor = command(k, 1.0, kStranger);
  dsa.update(&successor, k++);
  EXPECT_EQ(dsa.servo_state(), dsa_status_t::SERVO_ON);
  EXPECT_DOUBLE_EQ(dsa.applied_torque()[0], 1.0);
  // The old master, back: foreign now, not applied.
  const dsa_command_t old = command(k, 0.0);
  dsa.update(&old, k++);
  EXPECT_DOUBLE_EQ(dsa.applied_torque()[0], 1.0);
  EXPECT_EQ(dsa.foreign_commands(), foreign_before + 2);
}

// A live session is never displaced: a master that answers every cycle, or that misses fewer
// than watchdog_cycles in a row, keeps the amplifier against a stranger resetting every cycle.
TEST(DsaAuthority, ALiveSessionIsNotDisplaced) {
  const int watchdog = 4;
  ServoAmplifier dsa(config(watchdog));
  const dsa_command_t on = command(0);
  dsa.update(&on, 0);
  for (int64_t k = 1; k <= 300; ++k) {
    dsa_command_t reset = command(k, 0.0, kStranger);
    reset.alarm_reset = true;
    dsa.receive(reset);
    if (k % watchdog == 0) dsa.receive(command(k));  // watchdog - 1 quiet cycles between commands
    dsa.update(k);
    ASSERT_EQ(dsa.armed_session(), kMaster) << "cycle " << k;
    ASSERT_EQ(dsa.servo_state(), dsa_status_t::SERVO_ON) << "cycle " << k;
  }
  EXPECT_EQ(dsa.foreign_commands(), 300);
  EXPECT_EQ(dsa.missed_commands(), 300 - 300 / watchdog);
}

// Session 0 is nobody's: unarmed it is a bad command (an alarm that says why), armed it is
// refused and counted without an alarm (a stranger cannot stop the master's servo with it).
TEST(DsaAuthority, SessionZeroIsRefused) {
  {
    ServoAmplifier dsa(config());
    const dsa_command_t c = command(0, 0.5, 0);
    dsa.update(&c, 0);
    EXPECT_EQ(dsa.armed_session(), 0);
    EXPECT_EQ(dsa.servo_state(), dsa_status_t::SERVO_ALARM);
    EXPECT_TRUE(dsa.alarms() & dsa_status_t::ALARM_BAD_COMMAND);
    EXPECT_NE(dsa.alarm_text().find("session 0"), std::string::npos) << dsa.alarm_text();
    EXPECT_EQ(dsa.refused_commands(), 1);
  }
  {
    ServoAmplifier dsa(config());
    const dsa_command_t on = command(0);
    dsa.update(&on, 0);
    dsa.receive(command(1, 2.0, 0));
    dsa.receive(command(1));
    dsa.update(1);
    EXPECT_EQ(dsa.servo_state(), dsa_status_t::SERVO_ON);
    EXPECT_EQ(dsa.alarms(), 0);
    EXPECT_DOUBLE_EQ(dsa.applied_torque()[0], 0.5);
    EXPECT_EQ(dsa.refused_commands(), 1);
    EXPECT_EQ(dsa.foreign_commands(), 0);
  }
}

TEST(DsaAuthority, UndecodablePacketsAndMissedCyclesAreCounted) {
  ServoAmplifier dsa(config(10));
  const dsa_command_t on = command(0);
  dsa.update(&on, 0);
  dsa.refuse();
  dsa.refuse();
  dsa.update(1);
  dsa.update(2);
  const dsa_command_t next = command(3);
  dsa.update(&next, 3);
  dsa_status_t s;
  dsa.fill_status(0, 4, Eigen::VectorXd::Zero(6), s);
  EXPECT_EQ(s.refused_commands, 2);
  EXPECT_EQ(s.missed_commands, 2);
  EXPECT_EQ(s.servo_state, dsa_status_t::SERVO_ON);
}

// ---- Protection: overspeed, following error, overcurrent ----

namespace {

constexpr double kGear = 100.0, kJointLimit = 5.0, kMargin = 1.15, kFollowing = 0.5;
constexpr int kOvercurrent = 10;

DsaConfig protected_config() {
  DsaConfig c = config(4);
  c.gear_ratio = Eigen::VectorXd::Constant(6, kGear);
  c.joint_speed_limit = Eigen::VectorXd::Constant(6, kJointLimit);
  c.overspeed_margin = kMargin;
  c.following_error_limit = Eigen::VectorXd::Constant(6, kFollowing);
  c.overcurrent_cycles = kOvercurrent;
  return c;
}

// The master of one cycle and the arm's true motor angles: command, cycle, encoder sample.
struct Rig {
  ServoAmplifier dsa{protected_config()};
  dsa_status_t status;
  int64_t cycle = 0;

  void step(const Eigen::VectorXd& motor_position, double torque = 0.0, const Eigen::VectorXd* reference = nullptr) {
    dsa_command_t c = command(cycle, torque);
    for (int i = 0; i < 6; ++i) c.motor_position_reference[i] = reference ? (*reference)[i] : motor_position[i];
    dsa.update(&c, cycle);
    ++cycle;
    dsa.fill_status(cycle * 1000, cycle, motor_position, status);
  }
  bool tripped(int32_t alarm) const { return status.servo_state == dsa_status_t::SERVO_ALARM && (status.alarm & alarm); }
};

// After a trip: latched (commands do not restart it), braked, no torque, named in alarm_text;
// alarm_reset clears it and servo_on runs again.
void expect_latched_braked_named_and_reset(Rig& rig, int32_t alarm, const std::string& name, const Eigen::VectorXd& at) {
  EXPECT_NE(rig.status.alarm_text.find(name), std::string::npos) << rig.status.alarm_text;
  for (int k = 0; k < 20; ++k) rig.step(at, 1.0);
  EXPECT_TRUE(rig.tripped(alarm)) << "not latched";
  for (int i = 0; i < 6; ++i) EXPECT_FALSE(rig.status.brake_released[i]);
  EXPECT_EQ(rig.dsa.applied_torque().norm(), 0.0);
  dsa_command_t reset = command(rig.cycle, 0.0);
  reset.alarm_reset = true;
  reset.servo_on = false;
  reset.motor_position_reference.assign(at.data(), at.data() + 6);
  rig.dsa.update(&reset, rig.cycle++);
  rig.dsa.fill_status(rig.cycle * 1000, rig.cycle, at, rig.status);
  EXPECT_EQ(rig.status.alarm, 0);
  EXPECT_EQ(rig.status.alarm_text, "");
  EXPECT_EQ(rig.status.servo_state, dsa_status_t::SERVO_OFF);
  rig.step(at, 0.5);
  EXPECT_EQ(rig.status.servo_state, dsa_status_t::SERVO_ON);
  EXPECT_DOUBLE_EQ(rig.dsa.applied_torque()[0], 0.5);
}

}  // namespace

// Axis 2's motor accelerates at a constant 2e5 rad/s² (true speed a*t): it crosses the trip level
// (1.15 x 5 rad/s x 100 = 575 rad/s) at t = 2.875 ms, during cycle 3 (true 600 rad/s at its
// sample). The encoder's speed is the count difference of one cycle, a*(k - 1/2)*dt at sample k:
// 500 rad/s at sample 3, 700 at sample 4, so the alarm comes one cycle after the crossing.
TEST(DsaProtection, OverspeedTripsWithinTwoCyclesOfTheLimit) {
  const double a = 2e5, dt = 1e-3, level = kMargin * kJointLimit * kGear;
  Rig rig;
  Eigen::VectorXd p = Eigen::VectorXd::Zero(6);
  rig.step(p);
  int crossed = -1, alarmed = -1;
  for (int k = 1; k <= 20 && alarmed < 0; ++k) {
    const double t = k * dt;
    p[1] = 0.5 * a * t * t;
    rig.step(p);
    if (crossed < 0 && a * t > level) crossed = k;
    if (rig.tripped(dsa_status_t::ALARM_OVERSPEED)) alarmed = k;
    if (crossed < 0) {
      ASSERT_LT(alarmed, 0) << "tripped below the limit at cycle " << k;
    }
  }
  ASSERT_GT(crossed, 0);
  ASSERT_GT(alarmed, 0) << "no overspeed alarm";
  EXPECT_LE(alarmed - crossed, 2) << "crossed at cycle " << crossed << ", alarm at " << alarmed;
  std::cout << "overspeed: true speed crossed the trip level in cycle " << crossed << ", alarm on the status of cycle "
            << alarmed << " (latency " << alarmed - crossed << " cycles)\n";
  EXPECT_NE(rig.status.alarm_text.find("axis 2"), std::string::npos) << rig.status.alarm_text;
  expect_latched_braked_named_and_reset(rig, dsa_status_t::ALARM_OVERSPEED, "overspeed", p);
}

// The motor's own limit, when the drive train has one below joint limit x gear ratio, trips too.
TEST(DsaProtection, OverspeedOnTheMotorLimit) {
  DsaConfig c = protected_config();
  c.motor_speed_limit = Eigen::VectorXd::Constant(6, 200.0);  // below 5 x 100 rad/s
  ServoAmplifier dsa(c);
  dsa_status_t s;
  Eigen::VectorXd p = Eigen::VectorXd::Zero(6);
  dsa.fill_status(0, 0, p, s);
  p[4] = 0.22;  // 220 rad/s for one cycle: below the motor's level 1.15 x 200 = 230 (and the joint's)
  dsa.fill_status(1000, 1, p, s);
  EXPECT_FALSE(s.alarm & dsa_status_t::ALARM_OVERSPEED) << s.alarm_text;
  p[4] += 0.24;  // 240 rad/s: above the motor's level, still below the joint's 1.15 x 5 x 100
  dsa.fill_status(2000, 2, p, s);
  EXPECT_TRUE(s.alarm & dsa_status_t::ALARM_OVERSPEED);
  EXPECT_NE(s.alarm_text.find("overspeed: axis 5 motor at 240"), std::string::npos) << s.alarm_text;
  EXPECT_NE(s.alarm_text.find("trips above 230 rad/s"), std::string::npos) << s.alarm_text;
}

// The encoder drifts from a held reference at 0.12 rad per cycle: 0.5 rad is passed at cycle 5.
TEST(DsaProtection, FollowingErrorTripsWithinTwoCyclesOfTheLimit) {
  Rig rig;
  const Eigen::VectorXd reference = Eigen::VectorXd::Constant(6, 1.0);
  Eigen::VectorXd p = reference;
  int crossed = -1, alarmed = -1;
  for (int k = 1; k <= 20 && alarmed < 0; ++k) {
    p[3] = reference[3] - 0.12 * k;  // 0.12, 0.24, ... rad behind
    rig.step(p, 0.0, &reference);
    if (crossed < 0 && std::abs(p[3] - reference[3]) > kFollowing) crossed = k;
    if (rig.tripped(dsa_status_t::ALARM_FOLLOWING_ERROR)) alarmed = k;
    if (crossed < 0) {
      ASSERT_LT(alarmed, 0) << "tripped within the limit at cycle " << k;
    }
  }
  ASSERT_GT(alarmed, 0) << "no following-error alarm";
  EXPECT_LE(alarmed - crossed, 2);
  std::cout << "following error: limit passed in cycle " << crossed << ", alarm on the status of cycle " << alarmed
            << " (latency " << alarmed - crossed << " cycles)\n";
  EXPECT_NE(rig.status.alarm_text.find("axis 4"), std::string::npos) << rig.status.alarm_text;
  expect_latched_braked_named_and_reset(rig, dsa_status_t::ALARM_FOLLOWING_ERROR, "following error", p);
}

// A cycle without a command has no fresh reference: a lost command is the watchdog's business,
// not a following error against the last reference while the arm moves on.
TEST(DsaProtection, FollowingErrorOnlyAgainstThisCyclesReference) {
  Rig rig;
  Eigen::VectorXd p = Eigen::VectorXd::Zero(6);
  rig.step(p);
  p[0] = 2.0;  // far from the last reference, but no command this cycle
  rig.dsa.update(rig.cycle++);
  rig.dsa.fill_status(rig.cycle * 1000, rig.cycle, p, rig.status);
  EXPECT_FALSE(rig.status.alarm & dsa_status_t::ALARM_FOLLOWING_ERROR) << rig.status.alarm_text;
}

TEST(DsaProtection, NonFiniteReferenceIsABadCommand) {
  for (double bad : {std::nan(""), HUGE_VAL}) {
    ServoAmplifier dsa(protected_config());
    dsa_command_t c = command(0);
    c.motor_position_reference[5] = bad;
    dsa.update(&c, 0);
    EXPECT_TRUE(dsa.alarms() & dsa_status_t::ALARM_BAD_COMMAND);
    EXPECT_NE(dsa.alarm_text().find("axis 6 position reference"), std::string::npos) << dsa.alarm_text();
    EXPECT_EQ(dsa.refused_commands(), 1);
  }
}

// Beyond the limit: clipped (a warning) for overcurrent_cycles commands in a row, tripped on the
// next. A request within the limit starts the count again.
TEST(DsaProtection, OvercurrentAfterNCyclesBeyondTheLimitNotBefore) {
  Rig rig;
  const Eigen::VectorXd p = Eigen::VectorXd::Zero(6);
  for (int round = 0; round < 3; ++round) {
    for (int k = 0; k < kOvercurrent; ++k) {
      rig.step(p, 2.5);  // limit 2 N·m
      ASSERT_EQ(rig.status.servo_state, dsa_status_t::SERVO_ON) << "tripped after " << k + 1 << " cycles";
      ASSERT_TRUE(rig.status.alarm & dsa_status_t::ALARM_TORQUE_CLIPPED);
      ASSERT_DOUBLE_EQ(rig.dsa.applied_torque()[0], 2.0);
    }
    rig.step(p, 1.0);  // within: the count starts again
  }
  for (int k = 0; k < kOvercurrent; ++k) rig.step(p, -3.0);
  EXPECT_EQ(rig.status.servo_state, dsa_status_t::SERVO_ON);
  rig.step(p, -3.0);
  EXPECT_TRUE(rig.tripped(dsa_status_t::ALARM_OVERCURRENT)) << rig.status.alarm_text;
  EXPECT_NE(rig.status.alarm_text.find("axis 1"), std::string::npos) << rig.status.alarm_text;
  expect_latched_braked_named_and_reset(rig, dsa_status_t::ALARM_OVERCURRENT, "overcurrent", p);
}

// The FANUC digital servo adapter (DSA) as its master sees it: it takes one motor-torque command
// per servo cycle from the one controller session it is armed with, refuses bad ones, clips what
// exceeds the motor limits, trips safe when the master goes quiet or the arm runs away (overspeed,
// following error, overcurrent), and reports quantised encoder readings. Transport-free: the
// emulator hands it the decoded commands and publishes the status it fills.
#pragma once

#include <Eigen/Core>

#include <cstdint>
#include <string>
#include <vector>

#include "workcell/dsa_command_t.hpp"
#include "workcell/dsa_status_t.hpp"

namespace workcell::sim {

struct DsaConfig {
  int num_axes = 6;
  int watchdog_cycles = 4;             // cycles without a command before the amplifier trips
  Eigen::VectorXd torque_limit;        // N·m, motor side
  Eigen::VectorXd torque_constant;     // N·m/A, for MODE_CURRENT
  std::vector<int> counts_per_rev;     // encoder resolution
  double cycle_time = 0.001;           // s
  int64_t boot_id = 0;                 // 0: drawn at random at construction (power-up); tests inject one

  // Protection. An empty vector switches that check off (a bare amplifier in a unit test).
  // Overspeed: |motor speed| > overspeed_margin * motor_speed_limit, or |motor speed| / gear_ratio >
  // overspeed_margin * joint_speed_limit. The margin puts the trip above the controller's own
  // limit (the joint limit of the URDF), as a real amplifier's overspeed level sits above the
  // speed its master commands.
  Eigen::VectorXd joint_speed_limit;   // rad/s at the joint (URDF velocity limits)
  Eigen::VectorXd gear_ratio;          // motor turns per joint turn, to see the joint speed
  Eigen::VectorXd motor_speed_limit;   // rad/s at the motor; empty: joint_speed_limit * gear_ratio
  double overspeed_margin = 1.15;
  // Following error: |encoder - motor_position_reference| in motor rad, per axis.
  Eigen::VectorXd following_error_limit;
  // Overcurrent: a request beyond torque_limit is clipped (ALARM_TORQUE_CLIPPED, a warning); one
  // beyond it on more than overcurrent_cycles consecutive commands (a stalled or fighting motor)
  // trips ALARM_OVERCURRENT. 0 switches the trip off.
  int overcurrent_cycles = 0;
};

class ServoAmplifier {
 public:
  explicit ServoAmplifier(DsaConfig config);

  // Receive side: one decoded command, applied by the next update(). Commands of the armed
  // session (or, unarmed, of any session) replace each other, the latest wins; a command of
  // another session is counted and dropped here, so a foreign stream cannot displace the
  // master's command of this cycle. The one exception is a re-arm candidate (alarm_reset while
  // the armed session has gone quiet), which update() decides on. True when the command was kept
  // for the next update() (what a lockstep master's answer is), false when it was dropped.
  bool receive(const dsa_command_t& command);
  // A DSA_COMMAND packet the process could not decode (or whose signature failed): counted.
  void refuse() { ++refused_; }

  // One servo cycle with the command received since the previous cycle (if any); `cycle` is the
  // seq of the status the master should be answering. Afterwards applied_torque() and
  // brake_engaged() say what the drives do during this cycle.
  void update(int64_t cycle);
  // receive(*command) when there is one, then update(cycle).
  void update(const dsa_command_t* command, int64_t cycle);

  const Eigen::VectorXd& applied_torque() const { return applied_; }
  bool brake_engaged(int axis) const { return !brake_released_[axis]; }
  int8_t servo_state() const { return state_; }
  int32_t alarms() const { return alarms_; }
  const std::string& alarm_text() const { return alarm_text_; }
  int64_t boot_id() const { return config_.boot_id; }
  int64_t armed_session() const { return armed_session_; }
  int64_t foreign_commands() const { return foreign_; }
  int64_t refused_commands() const { return refused_; }
  int64_t missed_commands() const { return missed_; }
  const DsaConfig& config() const { return config_; }

  // Encoder sampling of the true motor angles at the end of the cycle: quantised position,
  // velocity from the count difference over one cycle (as the amplifier measures it). The
  // encoder-based protection (overspeed, following error) acts on this sample, so the status
  // that first shows a speed or an error beyond its limit also shows the alarm.
  void fill_status(int64_t utime, int64_t seq, const Eigen::VectorXd& motor_position, dsa_status_t& status);

 private:
  void trip(int32_t alarm, const std::string& why);
  void raise(int32_t alarm, const std::string& why);  // latched, servo keeps running
  // The reason a command is unusable, "" when it is fine.
  std::string invalid(const dsa_command_t& c) const;
  void apply(const dsa_command_t& c, int64_t cycle);
  void supervise(const Eigen::VectorXd& velocity, const Eigen::VectorXd& position);

  DsaConfig config_;
  Eigen::VectorXd applied_, requested_, reference_, velocity_, position_;
  std::vector<bool> brake_released_;
  std::vector<int> over_limit_cycles_;  // consecutive commands beyond the torque limit, per axis
  bool reference_fresh_ = false;        // a command of this cycle set reference_
  int8_t state_ = dsa_status_t::SERVO_OFF;
  int32_t alarms_ = dsa_status_t::ALARM_NONE;
  std::string alarm_text_;
  dsa_command_t pending_;  // reused, so a command's arrays keep their capacity
  bool has_pending_ = false;
  int64_t armed_session_ = 0;
  int64_t foreign_ = 0, refused_ = 0, missed_ = 0;
  int64_t cycles_without_command_ = 0;  // without the armed session's command; 64 bits: an idle amplifier runs for months
  std::vector<int64_t> last_counts_;
  bool have_last_counts_ = false;
};

}  // namespace workcell::sim

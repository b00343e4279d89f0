// The FANUC digital servo adapter (DSA) as its master sees it: it takes one motor-torque command
// per servo cycle, refuses bad ones, clips what exceeds the motor limits, trips safe when the
// master goes quiet, and reports quantised encoder readings. Transport-free: the emulator hands it
// the decoded command of each cycle and publishes the status it fills.
#pragma once

#include <Eigen/Core>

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
};

class ServoAmplifier {
 public:
  explicit ServoAmplifier(DsaConfig config);

  // One servo cycle. `command` is the latest command received since the previous cycle, or
  // nullptr when none came; `cycle` is the seq of the status the master should be answering.
  // Afterwards applied_torque() and brake_engaged() say what the drives do during this cycle.
  void update(const dsa_command_t* command, int64_t cycle);

  const Eigen::VectorXd& applied_torque() const { return applied_; }
  bool brake_engaged(int axis) const { return !brake_released_[axis]; }
  int8_t servo_state() const { return state_; }
  int32_t alarms() const { return alarms_; }
  const std::string& alarm_text() const { return alarm_text_; }

  // Encoder sampling of the true motor angles: quantised position, velocity from the count
  // difference over one cycle (as the amplifier measures it).
  void fill_status(int64_t utime, int64_t seq, const Eigen::VectorXd& motor_position, dsa_status_t& status);

 private:
  void trip(int32_t alarm, const std::string& why);
  void raise(int32_t alarm, const std::string& why);  // latched, servo keeps running
  bool validate(const dsa_command_t& c, Eigen::VectorXd& torque);

  DsaConfig config_;
  Eigen::VectorXd applied_, requested_;
  std::vector<bool> brake_released_;
  int8_t state_ = dsa_status_t::SERVO_OFF;
  int32_t alarms_ = dsa_status_t::ALARM_NONE;
  std::string alarm_text_;
  int cycles_without_command_ = 0;
  bool ever_commanded_ = false;
  std::vector<int64_t> last_counts_;
  bool have_last_counts_ = false;
};

}  // namespace workcell::sim

#include "dsa.hpp"

#include <cmath>
#include <sstream>

namespace workcell::sim {

namespace {
constexpr double kTwoPi = 6.283185307179586;
}

ServoAmplifier::ServoAmplifier(DsaConfig config) : config_(std::move(config)) {
  const int n = config_.num_axes;
  if (config_.torque_limit.size() != n || config_.counts_per_rev.size() != static_cast<size_t>(n)) {
    throw std::invalid_argument("DsaConfig: torque_limit and counts_per_rev need one entry per axis");
  }
  if (config_.torque_constant.size() != n) config_.torque_constant = Eigen::VectorXd::Ones(n);
  applied_ = Eigen::VectorXd::Zero(n);
  requested_ = Eigen::VectorXd::Zero(n);
  brake_released_.assign(n, false);
  last_counts_.assign(n, 0);
}

void ServoAmplifier::raise(int32_t alarm, const std::string& why) {
  if (!(alarms_ & alarm)) alarm_text_ += (alarm_text_.empty() ? "" : "; ") + why;
  alarms_ |= alarm;
}

void ServoAmplifier::trip(int32_t alarm, const std::string& why) {
  raise(alarm, why);
  state_ = dsa_status_t::SERVO_ALARM;
  applied_.setZero();
  brake_released_.assign(config_.num_axes, false);
}

// Checks one command and converts it to motor torques; false (and an alarm) when it is unusable.
bool ServoAmplifier::validate(const dsa_command_t& c, Eigen::VectorXd& torque) {
  const int n = config_.num_axes;
  std::ostringstream why;
  if (c.num_axes != n || static_cast<int>(c.brake_release.size()) != c.num_axes ||
      static_cast<int>(c.motor_torque.size()) != c.num_axes || static_cast<int>(c.motor_current.size()) != c.num_axes) {
    why << "bad command: num_axes " << c.num_axes << ", expected " << n;
  } else if (c.mode != dsa_command_t::MODE_TORQUE && c.mode != dsa_command_t::MODE_CURRENT) {
    why << "bad command: unknown mode " << static_cast<int>(c.mode);
  } else {
    const std::vector<double>& v = c.mode == dsa_command_t::MODE_TORQUE ? c.motor_torque : c.motor_current;
    for (int i = 0; i < n; ++i) {
      if (!std::isfinite(v[i])) {
        why << "bad command: axis " << i + 1 << " setpoint is " << v[i];
        break;
      }
      torque[i] = c.mode == dsa_command_t::MODE_TORQUE ? v[i] : v[i] * config_.torque_constant[i];
    }
  }
  const std::string text = why.str();
  if (text.empty()) return true;
  trip(dsa_status_t::ALARM_BAD_COMMAND, text);
  return false;
}

void ServoAmplifier::update(const dsa_command_t* command, int64_t cycle) {
  const int n = config_.num_axes;
  if (!command) {
    // The master went quiet: a running amplifier trips after watchdog_cycles silent cycles.
    ++cycles_without_command_;
    if (state_ == dsa_status_t::SERVO_ON && cycles_without_command_ > config_.watchdog_cycles) {
      trip(dsa_status_t::ALARM_WATCHDOG,
           "watchdog: no command for " + std::to_string(cycles_without_command_) + " cycles");
    }
    return;  // keep applying the last command until the watchdog trips (as a real DSA holds its setpoint)
  }
  cycles_without_command_ = 0;
  ever_commanded_ = true;

  if (command->alarm_reset && state_ == dsa_status_t::SERVO_ALARM) {
    alarms_ = dsa_status_t::ALARM_NONE;
    alarm_text_.clear();
    state_ = dsa_status_t::SERVO_OFF;
  } else if (command->alarm_reset) {
    alarms_ = dsa_status_t::ALARM_NONE;  // warnings (clipping, late commands) clear too
    alarm_text_.clear();
  }
  if (!validate(*command, requested_)) return;
  if (state_ == dsa_status_t::SERVO_ALARM) return;  // stays stopped until an explicit reset

  if (command->status_seq != cycle) {
    raise(dsa_status_t::ALARM_LATE_COMMAND, "late command: answers cycle " + std::to_string(command->status_seq) +
                                                ", current " + std::to_string(cycle));
  }
  if (!command->servo_on) {
    state_ = dsa_status_t::SERVO_OFF;
    applied_.setZero();
    brake_released_.assign(n, false);
    return;
  }
  state_ = dsa_status_t::SERVO_ON;
  bool clipped = false;
  for (int i = 0; i < n; ++i) {
    const double limit = config_.torque_limit[i];
    applied_[i] = std::clamp(requested_[i], -limit, limit);
    clipped |= applied_[i] != requested_[i];
    brake_released_[i] = command->brake_release[i];
  }
  if (clipped) raise(dsa_status_t::ALARM_TORQUE_CLIPPED, "torque command beyond the motor limit, clipped");
}

void ServoAmplifier::fill_status(int64_t utime, int64_t seq, const Eigen::VectorXd& motor_position, dsa_status_t& s) {
  const int n = config_.num_axes;
  s.utime = utime;
  s.seq = seq;
  s.num_axes = n;
  s.motor_position.resize(n);
  s.motor_position_counts.resize(n);
  s.motor_velocity.resize(n);
  s.motor_torque_applied.resize(n);
  s.brake_released.resize(n);
  for (int i = 0; i < n; ++i) {
    const double per_count = kTwoPi / config_.counts_per_rev[i];
    const int64_t counts = static_cast<int64_t>(std::llround(motor_position[i] / per_count));
    s.motor_position_counts[i] = counts;
    s.motor_position[i] = counts * per_count;
    s.motor_velocity[i] = have_last_counts_ ? (counts - last_counts_[i]) * per_count / config_.cycle_time : 0.0;
    last_counts_[i] = counts;
    s.motor_torque_applied[i] = applied_[i];
    s.brake_released[i] = brake_released_[i];
  }
  have_last_counts_ = true;
  s.servo_state = state_;
  s.alarm = alarms_;
  s.alarm_text = alarm_text_;
}

}  // namespace workcell::sim

#include "dsa.hpp"

#include <algorithm>
#include <cmath>
#include <random>
#include <sstream>
#include <stdexcept>

namespace workcell::sim {

namespace {
constexpr double kTwoPi = 6.283185307179586;

// A power-up's identity: 64 random bits, never 0 (0 means "no amplifier" to the controller).
int64_t random_boot_id() {
  std::random_device rd;
  for (;;) {
    const uint64_t id = (static_cast<uint64_t>(rd()) << 32) ^ rd();
    if (id != 0) return static_cast<int64_t>(id);
  }
}

void check_size(const Eigen::VectorXd& v, int n, const char* name) {
  if (v.size() != 0 && v.size() != n) throw std::invalid_argument(std::string("DsaConfig: ") + name + " needs one entry per axis");
}
}  // namespace

ServoAmplifier::ServoAmplifier(DsaConfig config) : config_(std::move(config)) {
  const int n = config_.num_axes;
  if (config_.torque_limit.size() != n || config_.counts_per_rev.size() != static_cast<size_t>(n)) {
    throw std::invalid_argument("DsaConfig: torque_limit and counts_per_rev need one entry per axis");
  }
  if (config_.torque_constant.size() != n) config_.torque_constant = Eigen::VectorXd::Ones(n);
  check_size(config_.joint_speed_limit, n, "joint_speed_limit");
  check_size(config_.motor_speed_limit, n, "motor_speed_limit");
  check_size(config_.following_error_limit, n, "following_error_limit");
  if (config_.joint_speed_limit.size() == n) {
    if (config_.gear_ratio.size() != n) throw std::invalid_argument("DsaConfig: a joint speed limit needs the gear ratios");
    if (config_.motor_speed_limit.size() == 0) config_.motor_speed_limit = config_.joint_speed_limit.cwiseProduct(config_.gear_ratio);
  }
  if (!(config_.overspeed_margin >= 1.0)) throw std::invalid_argument("DsaConfig: overspeed_margin must be at least 1");
  if (config_.overcurrent_cycles < 0) throw std::invalid_argument("DsaConfig: overcurrent_cycles must be non-negative");
  if (config_.boot_id == 0) config_.boot_id = random_boot_id();
  applied_ = Eigen::VectorXd::Zero(n);
  requested_ = Eigen::VectorXd::Zero(n);
  reference_ = Eigen::VectorXd::Zero(n);
  velocity_ = Eigen::VectorXd::Zero(n);
  position_ = Eigen::VectorXd::Zero(n);
  brake_released_.assign(n, false);
  over_limit_cycles_.assign(n, 0);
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
  reference_fresh_ = false;
}

std::string ServoAmplifier::invalid(const dsa_command_t& c) const {
  const int n = config_.num_axes;
  std::ostringstream why;
  const auto sized = [&](size_t size) { return static_cast<int>(size) == c.num_axes; };
  if (c.num_axes != n || !sized(c.brake_release.size()) || !sized(c.motor_torque.size()) ||
      !sized(c.motor_current.size()) || !sized(c.motor_position_reference.size())) {
    why << "bad command: num_axes " << c.num_axes << ", expected " << n;
  } else if (c.session == 0) {
    why << "bad command: session 0 (a controller draws a non-zero session at start)";
  } else if (c.mode != dsa_command_t::MODE_TORQUE && c.mode != dsa_command_t::MODE_CURRENT) {
    why << "bad command: unknown mode " << static_cast<int>(c.mode);
  } else {
    const std::vector<double>& v = c.mode == dsa_command_t::MODE_TORQUE ? c.motor_torque : c.motor_current;
    for (int i = 0; i < n; ++i) {
      if (!std::isfinite(v[i])) {
        why << "bad command: axis " << i + 1 << " setpoint is " << v[i];
        break;
      }
      if (!std::isfinite(c.motor_position_reference[i])) {
        why << "bad command: axis " << i + 1 << " position reference is " << c.motor_position_reference[i];
        break;
      }
    }
  }
  return why.str();
}

bool ServoAmplifier::receive(const dsa_command_t& c) {
  if (armed_session_ == 0 || c.session == armed_session_) {
    // A re-arm candidate waiting for this cycle loses to its live armed session.
    if (has_pending_ && pending_.session != armed_session_ && armed_session_ != 0) ++foreign_;
    pending_ = c;
    has_pending_ = true;
    return true;
  }
  if (c.session == 0) {
    ++refused_;  // never a session; not worth an alarm from a stranger while a master is armed
    return false;
  }
  const bool quiet = cycles_without_command_ > config_.watchdog_cycles;
  const bool armed_pending = has_pending_ && pending_.session == armed_session_;
  if (c.alarm_reset && quiet && !armed_pending) {
    if (has_pending_) ++foreign_;  // an earlier candidate of this cycle: the latest one wins
    pending_ = c;
    has_pending_ = true;
    return true;
  }
  ++foreign_;
  return false;
}

void ServoAmplifier::update(const dsa_command_t* command, int64_t cycle) {
  if (command) receive(*command);
  update(cycle);
}

void ServoAmplifier::update(int64_t cycle) {
  reference_fresh_ = false;
  if (has_pending_) {
    has_pending_ = false;
    const bool rearm = armed_session_ != 0 && pending_.session != armed_session_;
    if (!rearm) {
      apply(pending_, cycle);
      return;
    }
    // Explicit re-arm (receive() let only an alarm_reset through, and only while the armed
    // session was quiet): the dead controller's successor takes over after an operator's reset.
    if (invalid(pending_).empty()) {
      armed_session_ = pending_.session;
      apply(pending_, cycle);
      return;
    }
    ++foreign_;  // a broken command from another session: not applied, and no alarm for it
  }
  // No command of the armed session this cycle.
  if (armed_session_ != 0) ++missed_;
  ++cycles_without_command_;
  if (state_ == dsa_status_t::SERVO_ON && cycles_without_command_ > config_.watchdog_cycles) {
    trip(dsa_status_t::ALARM_WATCHDOG, "watchdog: no command for " + std::to_string(cycles_without_command_) + " cycles");
  }
  // Until then the last setpoint stays applied, as a real DSA holds it.
}

void ServoAmplifier::apply(const dsa_command_t& c, int64_t cycle) {
  const int n = config_.num_axes;
  cycles_without_command_ = 0;
  if (c.alarm_reset) {
    alarms_ = dsa_status_t::ALARM_NONE;  // warnings (clipping, late commands) clear too
    alarm_text_.clear();
    if (state_ == dsa_status_t::SERVO_ALARM) state_ = dsa_status_t::SERVO_OFF;
  }
  const std::string why = invalid(c);
  if (!why.empty()) {
    ++refused_;
    trip(dsa_status_t::ALARM_BAD_COMMAND, why);
    return;
  }
  if (state_ == dsa_status_t::SERVO_ALARM) return;  // stays stopped until an explicit reset

  if (c.status_seq != cycle) {
    raise(dsa_status_t::ALARM_LATE_COMMAND,
          "late command: answers cycle " + std::to_string(c.status_seq) + ", current " + std::to_string(cycle));
  }
  if (!c.servo_on) {
    state_ = dsa_status_t::SERVO_OFF;
    applied_.setZero();
    brake_released_.assign(n, false);
    std::fill(over_limit_cycles_.begin(), over_limit_cycles_.end(), 0);
    return;
  }
  if (armed_session_ == 0) armed_session_ = c.session;  // the first servo-on command arms the amplifier
  state_ = dsa_status_t::SERVO_ON;
  bool clipped = false;
  int overloaded = -1;
  for (int i = 0; i < n; ++i) {
    requested_[i] = c.mode == dsa_command_t::MODE_TORQUE ? c.motor_torque[i] : c.motor_current[i] * config_.torque_constant[i];
    const double limit = config_.torque_limit[i];
    applied_[i] = std::clamp(requested_[i], -limit, limit);
    const bool over = applied_[i] != requested_[i];
    clipped |= over;
    over_limit_cycles_[i] = over ? over_limit_cycles_[i] + 1 : 0;
    if (config_.overcurrent_cycles > 0 && over_limit_cycles_[i] > config_.overcurrent_cycles && overloaded < 0) overloaded = i;
    brake_released_[i] = c.brake_release[i];
    reference_[i] = c.motor_position_reference[i];
  }
  reference_fresh_ = true;
  if (clipped) raise(dsa_status_t::ALARM_TORQUE_CLIPPED, "torque command beyond the motor limit, clipped");
  if (overloaded >= 0) {
    std::ostringstream why;
    why << "overcurrent: axis " << overloaded + 1 << " asked " << requested_[overloaded] << " N·m, beyond its "
        << config_.torque_limit[overloaded] << " N·m limit, for " << over_limit_cycles_[overloaded] << " cycles";
    trip(dsa_status_t::ALARM_OVERCURRENT, why.str());
  }
}

// The encoder-side protection of one sample: the speed the amplifier measures (count difference
// over a cycle) against the speed limits, and the position against the reference of the command
// applied this cycle (a cycle without a fresh command has no reference to follow).
void ServoAmplifier::supervise(const Eigen::VectorXd& velocity, const Eigen::VectorXd& position) {
  const int n = config_.num_axes;
  const double margin = config_.overspeed_margin;
  if (config_.motor_speed_limit.size() == n && !(alarms_ & dsa_status_t::ALARM_OVERSPEED)) {
    for (int i = 0; i < n; ++i) {
      const double motor = std::abs(velocity[i]);
      // Compared at the motor, in the very product the default motor limit is: the two checks
      // agree to the last bit when the drive train has no motor limit of its own.
      const bool joint_over =
          config_.joint_speed_limit.size() == n && motor > margin * (config_.joint_speed_limit[i] * config_.gear_ratio[i]);
      if (!joint_over && motor <= margin * config_.motor_speed_limit[i]) continue;
      std::ostringstream why;
      why << "overspeed: axis " << i + 1 << " motor at " << motor << " rad/s";
      if (joint_over) {
        why << ", joint at " << motor / config_.gear_ratio[i] << " rad/s (trips above " << margin * config_.joint_speed_limit[i]
            << " rad/s)";
      } else {
        why << " (trips above " << margin * config_.motor_speed_limit[i] << " rad/s)";
      }
      trip(dsa_status_t::ALARM_OVERSPEED, why.str());
      break;
    }
  }
  if (reference_fresh_ && state_ == dsa_status_t::SERVO_ON && config_.following_error_limit.size() == n) {
    for (int i = 0; i < n; ++i) {
      const double error = position[i] - reference_[i];
      if (std::abs(error) <= config_.following_error_limit[i]) continue;
      std::ostringstream why;
      why << "following error: axis " << i + 1 << " encoder " << error << " rad from the reference, limit "
          << config_.following_error_limit[i] << " rad";
      trip(dsa_status_t::ALARM_FOLLOWING_ERROR, why.str());
      break;
    }
  }
  reference_fresh_ = false;
}

void ServoAmplifier::fill_status(int64_t utime, int64_t seq, const Eigen::VectorXd& motor_position, dsa_status_t& s) {
  const int n = config_.num_axes;
  s.utime = utime;
  s.seq = seq;
  s.boot_id = config_.boot_id;
  s.num_axes = n;
  s.motor_position.resize(n);
  s.motor_position_counts.resize(n);
  s.motor_velocity.resize(n);
  s.motor_torque_applied.resize(n);
  s.brake_released.resize(n);
  for (int i = 0; i < n; ++i) {
    const double per_count = kTwoPi / config_.counts_per_rev[i];
    const int64_t counts = static_cast<int64_t>(std::llround(motor_position[i] / per_count));
    position_[i] = counts * per_count;
    velocity_[i] = have_last_counts_ ? (counts - last_counts_[i]) * per_count / config_.cycle_time : 0.0;
    last_counts_[i] = counts;
    s.motor_position_counts[i] = counts;
    s.motor_position[i] = position_[i];
    s.motor_velocity[i] = velocity_[i];
    s.motor_torque_applied[i] = applied_[i];  // what the drives gave during this cycle
  }
  have_last_counts_ = true;
  supervise(velocity_, position_);
  for (int i = 0; i < n; ++i) s.brake_released[i] = brake_released_[i];
  s.servo_state = state_;
  s.alarm = alarms_;
  s.alarm_text = alarm_text_;
  s.armed_session = armed_session_;
  s.foreign_commands = foreign_;
  s.refused_commands = refused_;
  s.missed_commands = missed_;
}

}  // namespace workcell::sim

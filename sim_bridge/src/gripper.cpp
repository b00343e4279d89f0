#include "gripper.hpp"

#include <cmath>
#include <sstream>

namespace workcell::sim {

namespace {
// The fingers count as stopped once the width has stayed within kStallBand of one value for
// kStallTime (below 2.5 mm/s): fingers pressing a part tremble a little in the contact solver,
// and an instantaneous speed test could then miss the stall for seconds.
constexpr double kStallBand = 0.00005;  // m
constexpr double kStallTime = 0.02;     // s
constexpr double kInPosition = 0.0005;  // m from the target
constexpr double kHomingForce = 40.0;   // N: positioning moves are not force limited below this
}  // namespace

Gripper::Gripper(const GripperSpec& spec) : spec_(spec) {}

void Gripper::alarm(int32_t bit, const std::string& why) {
  if (!(alarm_ & bit)) alarm_text_ += (alarm_text_.empty() ? "" : "; ") + why;
  alarm_ |= bit;
}

void Gripper::command(const gripper_command_t& c) {
  command_seq_ = c.seq;
  switch (c.action) {
    case gripper_command_t::ACTION_RESET_ALARM:
      alarm_ = gripper_status_t::ALARM_NONE;
      alarm_text_.clear();
      return;
    case gripper_command_t::ACTION_STOP:
      running_ = false;
      return;
    case gripper_command_t::ACTION_HOME:
      active_ = {spec_.max_width, spec_.max_speed, kHomingForce};
      running_ = true;
      pushing_ = false;
      grasped_ = false;
      mode_ = -1;
      homed_ = true;  // the origin return completes with the move; the LECP6 reports it at once
      return;
    case gripper_command_t::ACTION_EXECUTE:
      break;
    default:
      alarm(gripper_status_t::ALARM_BAD_COMMAND, "unknown action " + std::to_string(c.action));
      return;
  }
  std::ostringstream bad;
  if (c.mode < 0 || c.mode >= gripper_command_t::NUM_MODES) bad << "mode " << int(c.mode) << " not in 0..63";
  else if (!std::isfinite(c.width) || c.width < 0 || c.width > spec_.max_width) bad << "width " << c.width << " m not in 0.." << spec_.max_width;
  else if (!std::isfinite(c.speed) || c.speed <= 0 || c.speed > spec_.max_speed) bad << "speed " << c.speed << " m/s not in (0, " << spec_.max_speed << "]";
  else if (!std::isfinite(c.force) || (c.force != 0.0 && (c.force < spec_.min_force || c.force > spec_.max_force))) {
    bad << "force " << c.force << " N not in " << spec_.min_force << ".." << spec_.max_force << " (or 0: positioning)";
  }
  if (!bad.str().empty()) {
    alarm(gripper_status_t::ALARM_BAD_COMMAND, "bad command: " + bad.str());
    return;
  }
  if (!homed_) {
    alarm(gripper_status_t::ALARM_NOT_HOMED, "EXECUTE before HOME");
    return;
  }
  mode_ = c.mode;
  steps_[c.mode] = {c.width, c.speed, c.force};
  active_ = steps_[c.mode];
  running_ = true;
  pushing_ = false;  // decided on the first update, from the direction of motion
  grasped_ = false;
  stalled_for_ = 0.0;
  stall_width_ = -1.0;  // no window yet
}

void Gripper::update(double dt, CellPhysics& physics, int robot) {
  const double width = physics.finger_width(robot);
  if (!running_) {
    physics.command_fingers(width, spec_.max_speed, grasped_ ? active_.force : kHomingForce, robot);  // hold
    moving_ = false;
    return;
  }
  // Closing with a force is a pushing step; opening, or force 0, is a positioning step.
  if (!pushing_ && mode_ >= 0 && active_.force > 0 && active_.width < width - kInPosition) pushing_ = true;
  physics.command_fingers(active_.width, active_.speed, pushing_ ? active_.force : kHomingForce, robot);
  if (std::abs(width - stall_width_) > kStallBand) {
    stall_width_ = width;
    stalled_for_ = 0.0;
  } else {
    stalled_for_ += dt;
  }
  const bool stopped = stalled_for_ >= kStallTime;
  moving_ = !stopped;
  if (std::abs(width - active_.width) < kInPosition && stopped) {
    if (pushing_) alarm(gripper_status_t::ALARM_NO_OBJECT, "pushing step reached its width without an object");
    running_ = false;
    moving_ = false;
  } else if (pushing_ && stopped) {
    grasped_ = true;  // stalled on an object short of the target: holding it with the step's force
    moving_ = false;
  } else if (stopped && mode_ >= 0) {
    alarm(gripper_status_t::ALARM_OVERLOAD, "positioning step blocked short of its width");
    running_ = false;
    moving_ = false;
  }
}

void Gripper::fill_status(int64_t utime, int64_t seq, const CellPhysics& physics, gripper_status_t& s, int robot) const {
  s.utime = utime;
  s.seq = seq;
  s.command_seq = command_seq_;
  s.mode = static_cast<int8_t>(mode_);
  s.width = physics.finger_width(robot);
  s.force = pushing_ ? physics.finger_force(robot) : 0.0;
  s.homed = homed_;
  s.moving = moving_;
  s.grasped = grasped_;
  s.alarm = alarm_;
  s.alarm_text = alarm_text_;
}

}  // namespace workcell::sim

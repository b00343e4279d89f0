// The SMC LEHF20K2 gripper behind its LECP6 controller: 64 step-data entries (width, speed,
// force), an origin return after power-on, positioning when opening, pushing when closing, and
// grasp detection when the fingers stall on an object at the commanded force.
#pragma once

#include <array>
#include <string>

#include "physics.hpp"
#include "scene.hpp"
#include "workcell/gripper_command_t.hpp"
#include "workcell/gripper_status_t.hpp"

namespace workcell::sim {

class Gripper {
 public:
  explicit Gripper(const GripperSpec& spec);

  // A command from GRIPPER_COMMAND; an invalid one latches ALARM_BAD_COMMAND and is not executed.
  void command(const gripper_command_t& c);

  // One control period: drives the finger servos of robot `robot` of `physics` and watches them.
  void update(double dt, CellPhysics& physics, int robot = 0);

  void fill_status(int64_t utime, int64_t seq, const CellPhysics& physics, gripper_status_t& s, int robot = 0) const;

  bool grasped() const { return grasped_; }
  bool moving() const { return moving_; }

 private:
  void alarm(int32_t bit, const std::string& why);

  struct Step {
    double width = 0, speed = 0, force = 0;
  };
  GripperSpec spec_;
  std::array<Step, gripper_command_t::NUM_MODES> steps_{};  // what each mode was last run with
  Step active_;
  int mode_ = -1;
  int64_t command_seq_ = -1;
  bool homed_ = false, moving_ = false, grasped_ = false, pushing_ = false, running_ = false;
  double stalled_for_ = 0.0;
  double stall_width_ = -1.0;  // m: the width the current stall window started at
  int32_t alarm_ = gripper_status_t::ALARM_NONE;
  std::string alarm_text_;
};

}  // namespace workcell::sim

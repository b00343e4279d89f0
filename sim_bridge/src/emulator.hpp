// The emulated cell without its transport: scene physics, drive train, servo amplifier, F/T
// sensor and gripper, advanced one 1 ms servo cycle per tick(). The LCM process (main.cpp) and
// the tests feed it decoded commands and read the messages it fills, so every behaviour can be
// tested in lockstep on simulated time.
#pragma once

#include <memory>
#include <optional>
#include <random>

#include "drive_train.hpp"
#include "dsa.hpp"
#include "faults.hpp"
#include "ft_sensor.hpp"
#include "gripper.hpp"
#include "physics.hpp"
#include "scene.hpp"
#include "workcell/external_wrench_t.hpp"
#include "workcell/frame_list_t.hpp"
#include "workcell/hdd_command_t.hpp"
#include "workcell/mocap_t.hpp"
#include "workcell/obstacle_list_t.hpp"
#include "workcell/sim_truth_t.hpp"
#include "workcell/core/model.hpp"

namespace workcell::sim {

class Emulator {
 public:
  static constexpr int64_t kCycleMicros = 1000;

  // The scene's robots (robots_of(scene)) all are this model's arm; each gets its own amplifier,
  // drive train, F/T sensor and gripper.
  Emulator(Scene scene, core::RobotModel model, uint32_t seed, int64_t start_utime = 0);

  // The robots, in the scene's order; `robot` below is an index into them (0 for the only one).
  // An index beyond them throws std::out_of_range.
  int robots() const { return static_cast<int>(robots_.size()); }
  const std::string& robot_name(int robot) const { return at(robot).spec.name; }

  // Inputs, consumed by the next tick(): the latest of each wins. DSA commands go straight to
  // the amplifier's receive side, which keeps the armed session's latest and counts the others:
  // false when it dropped this one (another session's), which then answers no status.
  bool set_dsa_command(const dsa_command_t& c, int robot = 0) { return at(robot).dsa.receive(c); }
  // A DSA_COMMAND packet that could not be decoded: the amplifier counts it (refused_commands).
  void refuse_dsa_command(int robot = 0) { at(robot).dsa.refuse(); }
  void set_gripper_command(const gripper_command_t& c, int robot = 0) { at(robot).gripper.command(c); }
  void set_operator_wrench(const external_wrench_t& w, int robot = 0);
  void set_hdd_command(const hdd_command_t& c);

  // One servo cycle: each amplifier applies its pending command (or notes its absence), the drive
  // trains and the multibodies advance by the scene's substeps, the sensors sample.
  void tick();

  int64_t cycle() const { return cycle_; }  // seq of the latest status
  int64_t utime() const { return utime_; }  // simulated time of the latest status
  bool has_robot() const { return !robots_.empty(); }

  const dsa_status_t& dsa_status(int robot = 0) const { return at(robot).status; }
  const wrench_t& wrench(int robot = 0) const { return at(robot).wrench; }
  void gripper_status(int64_t seq, gripper_status_t& out, int robot = 0) const {
    at(robot).gripper.fill_status(utime_, seq, *physics_, out, robot);
  }
  // The demonstration device's sensor and motion capture (scenes with an HDD).
  bool has_hdd() const { return physics_->has_hdd(); }
  const wrench_t& hdd_wrench() const { return hdd_wrench_; }
  // A motion-capture frame of the device's markers at the current tick (noisy, with the fit).
  void hdd_mocap(int64_t seq, mocap_t& out);
  // The scene's objects marked `obstacle: true`, at their current poses; false when there are none.
  // In base_link with one robot (whose base is the world's origin in every such scene), else in
  // "world" (each controller turns them into its own base frame with FRAMES).
  bool known_obstacles(int64_t seq, obstacle_list_t& out) const;
  // The cell's static frames, as a hardware cell's calibration would give them: world -> each
  // robot's base_link, world -> each camera's optical frames, and each robot's flange -> F/T
  // sensor and tool frames. A named robot's frames carry its name (left_base_link, left_flange).
  void frames(int64_t seq, frame_list_t& out) const;
  // The ground truth for evaluation: every object's current pose in the world, the scene's
  // peg-hole task with the payload's peg, each robot's joints and true tool pose and the deepest
  // its tool overlapped the scene since the previous call, and the deepest the robots overlapped
  // each other (both counts start again). Never an input of a process under test.
  void truth(int64_t seq, sim_truth_t& out);

  const Scene& scene() const { return scene_; }
  const core::RobotModel& model() const { return model_; }
  CellPhysics& physics() { return *physics_; }
  const FlexibleDriveTrain& drive_train(int robot = 0) const { return at(robot).drive; }
  const ServoAmplifier& amplifier(int robot = 0) const { return at(robot).dsa; }
  const Gripper& gripper(int robot = 0) const { return at(robot).gripper; }

  // Sensor faults to inject (sim_bridge --faults, faults.hpp), scheduled on this emulator's cycles.
  // They act on the first robot's encoders and F/T sensor.
  void set_sensor_faults(SensorFaults faults) { faults_ = std::move(faults); }
  const SensorFaults& sensor_faults() const { return faults_; }

 private:
  // One robot's devices and the state they keep between ticks.
  struct Robot {
    Robot(const RobotScene& s, const Scene& scene, const core::RobotModel& model, uint32_t seed);
    RobotScene spec;
    FlexibleDriveTrain drive;
    ServoAmplifier dsa;
    ForceTorqueSensor ft;
    Gripper gripper;
    std::unique_ptr<core::RobotData> data;
    std::optional<external_wrench_t> operator_wrench;
    int64_t operator_until = 0;  // utime; 0 = until replaced
    int operator_frame = -1;
    dsa_status_t status;
    wrench_t wrench;
    Eigen::VectorXd q, qd, tau_link;
    std::vector<bool> braked;
    double deepest_penetration = 0.0;  // m, since the last truth()
  };
  Robot& at(int robot) { return const_cast<Robot&>(static_cast<const Emulator*>(this)->at(robot)); }
  const Robot& at(int robot) const;

  Scene scene_;
  core::RobotModel model_;
  std::unique_ptr<CellPhysics> physics_;
  std::vector<std::unique_ptr<Robot>> robots_;
  ForceTorqueSensor hdd_ft_;
  std::mt19937 mocap_rng_;

  int64_t cycle_ = 0, utime_ = 0;
  wrench_t hdd_wrench_;
  SensorFaults faults_;
  Eigen::VectorXd encoder_reading_;  // the encoders as the faults make them read
  double deepest_hdd_penetration_ = 0.0;  // m, since the last truth()
  double deepest_arm_contact_ = 0.0;      // m, since the last truth()
};

}  // namespace workcell::sim

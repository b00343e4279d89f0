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

  Emulator(Scene scene, core::RobotModel model, uint32_t seed, int64_t start_utime = 0);

  // Inputs, consumed by the next tick(): the latest of each wins. DSA commands go straight to
  // the amplifier's receive side, which keeps the armed session's latest and counts the others:
  // false when it dropped this one (another session's), which then answers no status.
  bool set_dsa_command(const dsa_command_t& c) { return dsa_.receive(c); }
  // A DSA_COMMAND packet that could not be decoded: the amplifier counts it (refused_commands).
  void refuse_dsa_command() { dsa_.refuse(); }
  void set_gripper_command(const gripper_command_t& c) { gripper_.command(c); }
  void set_operator_wrench(const external_wrench_t& w);
  void set_hdd_command(const hdd_command_t& c);

  // One servo cycle: the amplifier applies the pending command (or notes its absence), the drive
  // train and the multibody advance by the scene's substeps, the sensors sample.
  void tick();

  int64_t cycle() const { return cycle_; }  // seq of the latest status
  int64_t utime() const { return utime_; }  // simulated time of the latest status
  bool has_robot() const { return scene_.has_robot; }

  const dsa_status_t& dsa_status() const { return status_; }
  const wrench_t& wrench() const { return wrench_; }
  void gripper_status(int64_t seq, gripper_status_t& out) const { gripper_.fill_status(utime_, seq, *physics_, out); }
  // The demonstration device's sensor and motion capture (scenes with an HDD).
  bool has_hdd() const { return physics_->has_hdd(); }
  const wrench_t& hdd_wrench() const { return hdd_wrench_; }
  // A motion-capture frame of the device's markers at the current tick (noisy, with the fit).
  void hdd_mocap(int64_t seq, mocap_t& out);
  // The scene's objects marked `obstacle: true`, at their current poses; false when there are none.
  bool known_obstacles(int64_t seq, obstacle_list_t& out) const;
  // The cell's static frames, as a hardware cell's calibration would give them: world -> base_link,
  // world -> each camera's optical frames, and with a robot flange -> F/T sensor and tool frames.
  void frames(int64_t seq, frame_list_t& out) const;
  // The ground truth for evaluation: every object's current pose in the world, the scene's
  // peg-hole task with the payload's peg, the robot's true tool pose and the deepest its tool
  // overlapped the scene since the previous call (which starts that count again). Never an input
  // of a process under test.
  void truth(int64_t seq, sim_truth_t& out);

  const Scene& scene() const { return scene_; }
  const core::RobotModel& model() const { return model_; }
  CellPhysics& physics() { return *physics_; }
  const FlexibleDriveTrain& drive_train() const { return drive_; }
  const ServoAmplifier& amplifier() const { return dsa_; }
  const Gripper& gripper() const { return gripper_; }

  // Sensor faults to inject (sim_bridge --faults, faults.hpp), scheduled on this emulator's cycles.
  void set_sensor_faults(SensorFaults faults) { faults_ = std::move(faults); }
  const SensorFaults& sensor_faults() const { return faults_; }

 private:
  Scene scene_;
  core::RobotModel model_;
  std::unique_ptr<CellPhysics> physics_;
  FlexibleDriveTrain drive_;
  ServoAmplifier dsa_;
  ForceTorqueSensor ft_, hdd_ft_;
  std::mt19937 mocap_rng_;
  Gripper gripper_;
  std::unique_ptr<core::RobotData> data_;

  std::optional<external_wrench_t> operator_;
  int64_t operator_until_ = 0;  // utime; 0 = until replaced
  int operator_frame_ = -1;

  int64_t cycle_ = 0, utime_ = 0;
  dsa_status_t status_;
  wrench_t wrench_, hdd_wrench_;
  Eigen::VectorXd q_, qd_, tau_link_;
  std::vector<bool> braked_;
  SensorFaults faults_;
  Eigen::VectorXd encoder_reading_;  // the encoders as the faults make them read
  double deepest_penetration_ = 0.0;  // m, since the last truth()
};

}  // namespace workcell::sim

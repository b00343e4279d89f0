// sim_bridge's servo amplifier (ServoAmplifier, sim_devices) with a DSA_COMMAND packet from the
// bus. The input is the packet. It goes to two fresh amplifiers configured as the emulator
// configures one for the project's robot: one unarmed (the packet may arm it), one already armed
// by a valid command of another session (the packet is foreign, or a re-arm). Each then runs a
// few cycles with the packet repeated, as a stream, and fills its status each cycle.
#include <cstdint>
#include <cstdio>
#include <cstdlib>

#include "dsa.hpp"
#include "workcell/core/model.hpp"

namespace {

using namespace workcell;
using namespace workcell::sim;

constexpr int64_t kSession = 0x5e55;
constexpr int kCycles = 4;

DsaConfig* config = nullptr;

dsa_command_t valid_command(int64_t status_seq) {
  dsa_command_t c{};
  c.status_seq = status_seq;
  c.session = kSession;
  c.num_axes = 6;
  c.mode = dsa_command_t::MODE_TORQUE;
  c.motor_torque.assign(6, 0.1);
  c.motor_current.assign(6, 0.0);
  c.motor_position_reference.assign(6, 0.0);
  c.servo_on = true;
  c.brake_release.assign(6, true);
  return c;
}

void run(ServoAmplifier& dsa, const dsa_command_t& command, int64_t& cycle) {
  const Eigen::VectorXd motor_position = Eigen::VectorXd::Zero(6);
  dsa_status_t status{};
  for (int k = 0; k < kCycles; ++k) {
    dsa.receive(command);
    dsa.update(cycle);
    dsa.fill_status(cycle * 1000, cycle, motor_position, status);
    ++cycle;
  }
}

}  // namespace

extern "C" int LLVMFuzzerInitialize(int*, char***) {
  try {
    const core::RobotModel model = core::load_default_robot_model();
    config = new DsaConfig;
    config->num_axes = model.dof();
    config->watchdog_cycles = 4;
    config->torque_limit = Eigen::VectorXd(model.drive.motor_torque_limit);
    config->torque_constant = Eigen::VectorXd::Constant(model.dof(), 0.5);
    config->counts_per_rev = model.drive.encoder_counts_per_rev;
    config->boot_id = 0xb007;
    config->gear_ratio = Eigen::VectorXd(model.drive.gear_ratio);
    config->joint_speed_limit = Eigen::VectorXd::Constant(model.dof(), 6.0);
    config->following_error_limit = Eigen::VectorXd::Constant(model.dof(), 5.0);
    config->overcurrent_cycles = 3;
  } catch (const std::exception& e) {
    std::fprintf(stderr, "fuzz: cannot load the robot model: %s\n", e.what());
    std::exit(2);
  }
  return 0;
}

extern "C" int LLVMFuzzerTestOneInput(const uint8_t* data, size_t size) {
  if (size > (1u << 20)) return -1;
  dsa_command_t command;
  if (command.decode(data, 0, static_cast<int>(size)) != static_cast<int>(size)) return 0;

  // The amplifier's cycle is its own count, as in the emulator; the packet's status_seq is data.
  int64_t cycle = 1;
  ServoAmplifier unarmed(*config);
  run(unarmed, command, cycle);

  cycle = 1;
  ServoAmplifier armed(*config);
  run(armed, valid_command(cycle), cycle);
  run(armed, command, cycle);
  return 0;
}

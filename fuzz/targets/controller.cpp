// rt_controller's receive side with a packet from the bus, then the cycles that execute what it
// accepted. Built three times (fuzz/CMakeLists.txt), WORKCELL_FUZZ_ENTRY naming the channel:
//   1  controller_command  CONTROLLER_COMMAND -> Controller::submit
//   2  skill_model         SKILL_MODEL        -> Controller::set_skill_model, then a hybrid-force
//                                                command so the accepted model is evaluated
//   3  obstacle_list       OBSTACLES          -> Controller::set_obstacles, then a joint target
//                                                so the collision filter uses them
//   4  teleop_target       TELEOP_TARGET      -> Controller::submit_stream in MODE_STREAM (the
//                                                IK of a pose, the generator, the filter)
// The input is the packet; one that does not decode is refused as the process refuses it. One
// Controller serves every input of a run, as one serves every packet of a process (building one
// per input took ~0.1 s under the sanitizers): after each input a hold command and a few cycles
// bring it back to holding still, so what an input does depends little on the ones before. (A
// finding that needs them does not reproduce from its artifact alone; -runs of the corpus
// in order does.) A command is given the controller's session: the session check itself is one
// comparison, and the validation behind it is what is fuzzed. So is the stream's seq, for every
// other target: with the fuzzed one most targets would be stale after the first large seq.
#include <cstdint>
#include <cstdio>
#include <cstdlib>
#include <memory>
#include <string>

#include "controller.hpp"
#include "workcell/core/kinematics.hpp"

namespace {

using namespace workcell;

constexpr int64_t kSession = 0x5e55;
constexpr int64_t kBootId = 0xb007;
constexpr int kCycles = 8;

struct Fixture {
  core::RobotModel model = core::load_default_robot_model();
  rt::ControllerConfig config = rt::load_controller_config(WORKCELL_RT_CONFIG_FILE, model);
};
Fixture* fixture = nullptr;

struct Cell {
  rt::Controller controller{fixture->model, fixture->config, kSession};
  dsa_status_t status{};
  dsa_command_t command{};
  controller_status_t report{};
  int64_t seq = 1000;

  Cell() {
    const double home[6] = {0.0, 0.0, 0.0, 0.0, -1.5707963, 0.0};
    status.num_axes = 6;
    status.servo_state = dsa_status_t::SERVO_ON;
    status.boot_id = kBootId;
    status.armed_session = kSession;
    status.motor_position.assign(6, 0.0);
    status.motor_position_counts.assign(6, 0);
    status.motor_velocity.assign(6, 0.0);
    status.motor_torque_applied.assign(6, 0.0);
    for (int i = 0; i < 6; ++i) status.motor_position[i] = home[i] * fixture->model.drive.gear_ratio[i];
    command.motor_torque.resize(6);
  }

  void run(int cycles) {
    for (int k = 0; k < cycles; ++k) {
      ++status.seq;
      status.utime += 1000;
      wrench_t w{};
      w.frame = "ft_sensor";
      w.force[2] = -5.6;
      w.utime = status.utime;
      controller.set_wrench(w);
      controller.step(status, command);
      // The amplifier follows the command's reference, so the next cycle sees it moved.
      for (int i = 0; i < 6 && i < static_cast<int>(command.motor_position_reference.size()); ++i) {
        status.motor_position[i] = command.motor_position_reference[i];
      }
    }
    controller.fill_status(report);
  }

  controller_command_t command_of(int8_t mode) {
    controller_command_t c{};
    c.seq = ++seq;
    c.session = kSession;
    c.mode = mode;
    c.speed_scale = 1.0;
    return c;
  }
};

template <class Msg>
bool decode_whole(const uint8_t* data, size_t size, Msg& msg) {
  return msg.decode(data, 0, static_cast<int>(size)) == static_cast<int>(size);
}

}  // namespace

extern "C" int LLVMFuzzerInitialize(int*, char***) {
  try {
    fixture = new Fixture;
  } catch (const std::exception& e) {
    std::fprintf(stderr, "fuzz: cannot load the robot model or %s: %s\n", WORKCELL_RT_CONFIG_FILE, e.what());
    std::exit(2);
  }
  return 0;
}

extern "C" int LLVMFuzzerTestOneInput(const uint8_t* data, size_t size) {
  if (size > (4u << 20)) return -1;  // rt_controller's own bound on these channels
  static Cell cell;
  cell.run(1);
#if WORKCELL_FUZZ_ENTRY == 1
  controller_command_t msg;
  if (!decode_whole(data, size, msg)) return 0;
  msg.session = kSession;
  cell.controller.submit(msg);
#elif WORKCELL_FUZZ_ENTRY == 2
  skill_model_t msg;
  if (!decode_whole(data, size, msg)) return 0;
  if (cell.controller.set_skill_model(msg)) {
    controller_command_t c = cell.command_of(controller_command_t::MODE_HYBRID_FORCE);
    c.force_axes[2] = true;
    c.force_reference[2] = 5.0;
    cell.controller.submit(c);
  }
#elif WORKCELL_FUZZ_ENTRY == 3
  obstacle_list_t msg;
  if (!decode_whole(data, size, msg)) return 0;
  cell.controller.set_obstacles(msg);
  controller_command_t c = cell.command_of(controller_command_t::MODE_JOINT_TARGET);
  c.num_joints = 6;
  c.joint_target = {0.2, 0.1, -0.1, 0.3, -1.4, 0.5};
  cell.controller.submit(c);
#elif WORKCELL_FUZZ_ENTRY == 4
  teleop_target_t msg;
  if (!decode_whole(data, size, msg)) return 0;
  static int64_t stream_seq = 0;
  msg.session = kSession;
  if (msg.seq % 2 == 0) msg.seq = ++stream_seq;
  else if (msg.seq > stream_seq) stream_seq = msg.seq;
  cell.controller.submit(cell.command_of(controller_command_t::MODE_STREAM));
  cell.run(1);
  cell.controller.submit_stream(msg, 0);
#else
#error "WORKCELL_FUZZ_ENTRY: 1, 2, 3 or 4"
#endif
  cell.run(kCycles);
  cell.controller.submit(cell.command_of(controller_command_t::MODE_HOLD));
  cell.run(2);
  return 0;
}

// sim_bridge: the emulated hardware of the cell on LCM. One tick per 1 ms servo cycle; each tick
// publishes DSA_STATUS, FT_WRENCH and SIM_CLOCK, and at their rates GRIPPER_STATUS, the scene's
// known OBSTACLES, the cameras, the static FRAMES (1 Hz) and the evaluation's SIM_TRUTH (10 Hz). Time is kept in one of three ways (--mode):
//   realtime  paced to the wall clock (absolute deadlines, late ticks counted, no catch-up)
//   lockstep  each tick waits for the DSA_COMMAND answering the previous status (as an EtherCAT
//             master and its drives stay in step); deterministic, faster than real time
//   freerun   no controller: ticks as fast as possible on simulated time
#include <lcm/lcm-cpp.hpp>
#include <sched.h>
#include <sys/mman.h>
#include <sys/select.h>

#include <atomic>
#include <chrono>
#include <csignal>
#include <cstring>
#include <iostream>
#include <cmath>
#include <map>
#include <optional>
#include <sstream>
#include <string>
#include <thread>

#include "camera_rig.hpp"
#include "emulator.hpp"
#include "workcell/core/arguments.hpp"
#include "workcell/lcm_url.hpp"
#include "workcell/packet_decoder.hpp"
#include "workcell/sim_clock_t.hpp"

using namespace workcell;
using namespace workcell::sim;

namespace {

std::atomic<bool> g_stop{false};
void on_signal(int) { g_stop = true; }

struct Options {
  std::string scene;
  std::string mode = "lockstep";
  double duration = 0.0;  // s of simulated time; 0 = until stopped
  int seed = 1;
  std::string lcm_url = default_lcm_url();
  int lockstep_timeout_ms = 100;
  double max_speed = 0.0;  // lockstep/freerun: at most this many times real time; 0 = no limit
  double start_utime = 0;  // us; a double holds every integer utime of this millennium exactly
};

// nullopt to go on, else the exit code (0 after --help, 2 for a refused argument).
std::optional<int> parse(int argc, char** argv, Options& o) {
  Arguments args("sim_bridge",
                 "Emulates the cell's hardware (DSA, F/T sensor, gripper, cameras) on LCM; see docs/sim_bridge.md.");
  args.text("--scene", &o.scene, "the scene file (docs/scenes.md); required");
  args.choice("--mode", &o.mode, {"realtime", "lockstep", "freerun"},
              "realtime: 1 kHz on the wall clock; lockstep (default): each tick waits for the controller's DSA_COMMAND "
              "(at most --lockstep-timeout-ms, then it advances without one); freerun: as fast as possible "
              "(the default for scenes without a robot)");
  args.number("--duration", &o.duration, 0.0, 1e9, "simulated seconds to run (default 0: until SIGINT/SIGTERM)");
  args.integer("--seed", &o.seed, 0, 2147483647, "seed of every noise source (default 1)");
  args.text("--lcm-url", &o.lcm_url, std::string("default $LCM_DEFAULT_URL if set, else ") + kDefaultLcmUrl + " (nothing leaves the host)");
  args.integer("--lockstep-timeout-ms", &o.lockstep_timeout_ms, 1, 60000, "lockstep: longest wait for a command (default 100)");
  args.number("--max-speed", &o.max_speed, 0.0, 1e6,
              "lockstep and freerun: never more than X times faster than real time (e.g. 1: deterministic like lockstep, "
              "paced like real time); default 0, no limit");
  args.number("--start-utime", &o.start_utime, 0.0, 9e15, "simulated time of tick 0 in us (default 0)");
  if (auto code = args.parse(argc, argv)) return code;
  if (o.scene.empty()) {
    std::cerr << "sim_bridge: --scene FILE is required\n";
    args.usage(std::cerr);
    return 2;
  }
  if (o.start_utime != std::floor(o.start_utime)) {
    std::cerr << "sim_bridge: --start-utime must be a whole number of microseconds\n";
    return 2;
  }
  return std::nullopt;
}

// Receives the command channels. Packets are decoded here, on the receive side; a packet that is
// truncated, of another type, or of an implausible size is counted and dropped, never fatal.
class Inbox {
 public:
  Inbox(lcm::LCM& lcm, Emulator& emulator) : emulator_(emulator) {
    lcm.subscribe("DSA_COMMAND", &Inbox::on_dsa, this);
    lcm.subscribe("GRIPPER_COMMAND", &Inbox::on_gripper, this);
    lcm.subscribe("OPERATOR_WRENCH", &Inbox::on_wrench, this);
    lcm.subscribe("HDD_COMMAND", &Inbox::on_hdd, this);
  }

  int64_t last_command_answer = -1;  // status_seq of the latest DSA command
  void report(std::ostream& out) const { packets_.report(out); }

 private:
  template <class Msg>
  bool decode(const lcm::ReceiveBuffer* rbuf, const std::string& channel, Msg& msg, size_t max_size) {
    return packets_.decode(rbuf, channel, msg, max_size);
  }

  void on_dsa(const lcm::ReceiveBuffer* rbuf, const std::string& channel) {
    dsa_command_t c;
    if (!decode(rbuf, channel, c, 4096)) return;
    last_command_answer = c.status_seq;
    emulator_.set_dsa_command(c);  // the amplifier itself validates sizes and values (alarms)
  }
  void on_gripper(const lcm::ReceiveBuffer* rbuf, const std::string& channel) {
    gripper_command_t c;
    if (decode(rbuf, channel, c, 256)) emulator_.set_gripper_command(c);
  }
  void on_wrench(const lcm::ReceiveBuffer* rbuf, const std::string& channel) {
    external_wrench_t w;
    if (!decode(rbuf, channel, w, 1024)) return;
    bool finite = std::isfinite(w.duration);
    for (int i = 0; i < 3; ++i) finite = finite && std::isfinite(w.force[i]) && std::isfinite(w.torque[i]);
    try {
      if (!finite) throw std::invalid_argument("non-finite value");
      emulator_.set_operator_wrench(w);
    } catch (const std::exception& e) {
      packets_.reject(channel, std::string("an operator wrench (") + e.what() + ")");
    }
  }

  void on_hdd(const lcm::ReceiveBuffer* rbuf, const std::string& channel) {
    hdd_command_t c;
    if (!decode(rbuf, channel, c, 256)) return;
    try {
      emulator_.set_hdd_command(c);
    } catch (const std::exception& e) {
      packets_.reject(channel, std::string("an HDD command (") + e.what() + ")");
    }
  }

  Emulator& emulator_;
  PacketDecoder packets_{"sim_bridge"};
};

// Waits up to `timeout_us` for LCM traffic and handles what arrived; returns false on timeout.
bool handle_for(lcm::LCM& lcm, int64_t timeout_us) {
  const int fd = lcm.getFileno();
  fd_set fds;
  FD_ZERO(&fds);
  FD_SET(fd, &fds);
  timeval tv{static_cast<time_t>(timeout_us / 1000000), static_cast<suseconds_t>(timeout_us % 1000000)};
  if (select(fd + 1, &fds, nullptr, nullptr, &tv) <= 0) return false;
  lcm.handle();
  return true;
}

void try_realtime_policy() {
  sched_param p{};
  p.sched_priority = 80;
  if (sched_setscheduler(0, SCHED_FIFO, &p) != 0) {
    std::cerr << "sim_bridge: warning: SCHED_FIFO refused (" << std::strerror(errno) << "); running with normal priority\n";
  }
  if (mlockall(MCL_CURRENT | MCL_FUTURE) != 0) {
    std::cerr << "sim_bridge: warning: mlockall refused (" << std::strerror(errno) << ")\n";
  }
}

}  // namespace

int main(int argc, char** argv) {
  Options opt;
  if (auto code = parse(argc, argv, opt)) return *code;
  std::unique_ptr<Emulator> emulator;
  try {
    Scene scene = load_scene(opt.scene);
    // A scene without a robot still gets the project's model: the emulator's devices are sized by it.
    core::RobotModel model = scene.has_robot ? core::load_robot_model(scene.robot.urdf, scene.robot.drivetrain,
                                                                      scene.robot.collision, scene.robot.tool_frame)
                                             : core::load_default_robot_model();
    if (!scene.has_robot && opt.mode == "lockstep") opt.mode = "freerun";  // nothing to be in step with
    emulator = std::make_unique<Emulator>(std::move(scene), std::move(model), static_cast<uint32_t>(opt.seed),
                                          static_cast<int64_t>(opt.start_utime));
  } catch (const std::exception& e) {
    std::cerr << "sim_bridge: " << e.what() << "\n";
    return 1;
  }
  lcm::LCM lcm(opt.lcm_url);
  if (!lcm.good()) {
    std::cerr << "sim_bridge: cannot open LCM at " << opt.lcm_url << " (try tools/workcell doctor)\n";
    return 1;
  }
  std::signal(SIGINT, on_signal);
  std::signal(SIGTERM, on_signal);
  Inbox inbox(lcm, *emulator);

  const int8_t mode = opt.mode == "realtime" ? sim_clock_t::MODE_REALTIME
                      : opt.mode == "lockstep" ? sim_clock_t::MODE_LOCKSTEP
                                               : sim_clock_t::MODE_FREERUN;
  if (mode == sim_clock_t::MODE_REALTIME) try_realtime_policy();
  std::cerr << "sim_bridge: scene '" << emulator->scene().name << "', mode " << opt.mode << ", seed " << opt.seed << "\n";
  if (emulator->has_robot()) {  // the truth an F/T identification should recover
    const Eigen::Vector3d c = emulator->physics().sensor_payload_com();
    std::cerr << "sim_bridge: beyond the F/T sensor: mass " << emulator->physics().sensor_payload_mass() << " kg, centre of mass ("
              << c.x() << ", " << c.y() << ", " << c.z() << ") m in " << emulator->scene().ft_sensor.frame << "\n";
  }

  CameraRig cameras(emulator->scene(), emulator->physics(), static_cast<uint32_t>(opt.seed) + 100);
  image_t rgb_msg;
  depth_image_t depth_msg;
  point_cloud_t cloud_msg;
  skeleton_t skeleton_msg;
  std::vector<int64_t> frames(cameras.size(), 0), camera_bytes(cameras.size(), 0);

  const int64_t end_cycle = opt.duration > 0 ? static_cast<int64_t>(opt.duration * 1e6 / Emulator::kCycleMicros) : -1;
  sim_clock_t clock{};
  clock.mode = mode;
  gripper_status_t gripper;
  obstacle_list_t obstacles;
  int64_t gripper_seq = 0, obstacle_seq = 0, mocap_seq = 0, last_mocap_frame = -1;
  mocap_t mocap;
  frame_list_t frames_msg;
  sim_truth_t truth_msg;
  int64_t frames_seq = 0, truth_seq = 0;
  auto frames_wall = std::chrono::steady_clock::now();  // FRAMES goes out at tick 0 regardless (seq 0)
  int64_t frames_cycle = 0;
  const auto wall_start = std::chrono::steady_clock::now();
  auto rate_window_start = wall_start;
  int64_t rate_window_cycle = 0;
  auto deadline = wall_start;

  auto publish = [&]() {
    Emulator& e = *emulator;
    if (e.has_robot()) {
      lcm.publish("DSA_STATUS", &e.dsa_status());
      lcm.publish("FT_WRENCH", &e.wrench());
      if (e.cycle() % 10 == 0) {
        e.gripper_status(gripper_seq++, gripper);
        lcm.publish("GRIPPER_STATUS", &gripper);
      }
    }
    if (e.has_hdd()) {
      lcm.publish("HDD_WRENCH", &e.hdd_wrench());
      // Capture frames at the capture rate, on the ticks nearest to its period.
      const double rate = e.scene().hdd.mocap_rate_hz;
      const int64_t frame = static_cast<int64_t>(e.utime() * 1e-6 * rate);
      if (frame != last_mocap_frame) {
        last_mocap_frame = frame;
        emulator->hdd_mocap(mocap_seq++, mocap);
        lcm.publish("HDD_MOCAP", &mocap);
      }
    }
    // FRAMES at start and every second of simulated or of wall time, whichever comes first: a
    // lockstep cell waiting for its controller still tells late joiners where the cameras are.
    const auto wall_now = std::chrono::steady_clock::now();
    if (frames_seq == 0 || e.cycle() - frames_cycle >= 1000 || wall_now - frames_wall >= std::chrono::seconds(1)) {
      e.frames(frames_seq++, frames_msg);
      lcm.publish("FRAMES", &frames_msg);
      frames_wall = wall_now;
      frames_cycle = e.cycle();
    }
    if (e.cycle() % 100 == 0) {
      e.truth(truth_seq++, truth_msg);
      lcm.publish("SIM_TRUTH", &truth_msg);
    }
    if (e.cycle() % 100 == 0 && e.known_obstacles(obstacle_seq, obstacles)) {
      ++obstacle_seq;
      lcm.publish("OBSTACLES", &obstacles);
    }
    for (int c = 0; c < cameras.size(); ++c) {
      if (!cameras.due(c, e.utime())) continue;
      const std::string& name = cameras.spec(c).name;
      cameras.capture(c, e.utime());
      cameras.fill_rgb(c, e.utime(), rgb_msg);
      cameras.fill_depth(c, e.utime(), depth_msg);
      lcm.publish(name + "_RGB", &rgb_msg);
      lcm.publish(name + "_DEPTH", &depth_msg);
      camera_bytes[c] += rgb_msg.size + depth_msg.size;
      if (cameras.spec(c).publish_point_cloud) {
        cameras.fill_points(c, e.utime(), cloud_msg);
        lcm.publish(name + "_POINTS", &cloud_msg);
      }
      if (cameras.fill_skeleton(c, e.utime(), skeleton_msg)) lcm.publish(name + "_SKELETON", &skeleton_msg);
      ++frames[c];
    }
    clock.utime = e.utime();
    clock.seq = e.cycle();
    lcm.publish("SIM_CLOCK", &clock);
  };

  publish();  // the status of cycle 0: the master answers it
  while (!g_stop && (end_cycle < 0 || emulator->cycle() < end_cycle)) {
    if (mode == sim_clock_t::MODE_LOCKSTEP) {
      const auto wait_until = std::chrono::steady_clock::now() + std::chrono::milliseconds(opt.lockstep_timeout_ms);
      while (!g_stop && inbox.last_command_answer < emulator->cycle()) {
        const auto left = std::chrono::duration_cast<std::chrono::microseconds>(wait_until - std::chrono::steady_clock::now()).count();
        if (left <= 0) {
          ++clock.missed_commands;
          break;
        }
        handle_for(lcm, left);
      }
    } else if (mode == sim_clock_t::MODE_REALTIME) {
      deadline += std::chrono::microseconds(Emulator::kCycleMicros);
      for (;;) {  // handle traffic until the deadline, never past it
        const auto left = std::chrono::duration_cast<std::chrono::microseconds>(deadline - std::chrono::steady_clock::now()).count();
        if (left <= 0 || !handle_for(lcm, left)) break;
      }
      const auto now = std::chrono::steady_clock::now();
      if (now - deadline > std::chrono::microseconds(Emulator::kCycleMicros)) {
        ++clock.late_cycles;
        deadline = now;  // skip ahead instead of catching up with a burst of ticks
      }
    } else {
      while (handle_for(lcm, 0)) {
      }
    }
    if (g_stop) break;
    if (opt.max_speed > 0.0 && mode != sim_clock_t::MODE_REALTIME) {
      // Not ahead of max_speed x real time: handle traffic until this tick's earliest wall time.
      const auto earliest = wall_start + std::chrono::microseconds(static_cast<int64_t>(
                                             (emulator->cycle() + 1) * Emulator::kCycleMicros / opt.max_speed));
      for (;;) {
        const auto left = std::chrono::duration_cast<std::chrono::microseconds>(earliest - std::chrono::steady_clock::now()).count();
        if (left <= 0 || g_stop) break;
        handle_for(lcm, left);
      }
    }
    emulator->tick();
    const auto now = std::chrono::steady_clock::now();
    const double window = std::chrono::duration<double>(now - rate_window_start).count();
    if (window >= 1.0) {
      clock.real_time_factor = (emulator->cycle() - rate_window_cycle) * Emulator::kCycleMicros * 1e-6 / window;
      rate_window_start = now;
      rate_window_cycle = emulator->cycle();
    }
    publish();
  }
  const double wall = std::chrono::duration<double>(std::chrono::steady_clock::now() - wall_start).count();
  const double simulated = emulator->cycle() * Emulator::kCycleMicros * 1e-6;
  std::cerr << "sim_bridge: stopped after " << emulator->cycle() << " ticks (" << simulated << " s simulated, " << wall
            << " s wall, real-time factor " << (wall > 0 ? simulated / wall : 0.0) << "), late ticks " << clock.late_cycles
            << ", ticks without a command " << clock.missed_commands << "\n";
  for (int c = 0; c < cameras.size(); ++c) {
    std::cerr << "sim_bridge: camera " << cameras.spec(c).name << ": " << frames[c] << " frames, "
              << (frames[c] ? camera_bytes[c] / frames[c] : 0) << " bytes of image and depth per frame"
              << " (receivers see lost frames as gaps in seq)\n";
  }
  inbox.report(std::cerr);
  return 0;
}

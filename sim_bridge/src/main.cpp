// sim_bridge: the emulated hardware of the cell on LCM. One tick per 1 ms servo cycle; each tick
// publishes every robot's DSA_STATUS and FT_WRENCH and the SIM_CLOCK, and at their rates each
// robot's GRIPPER_STATUS, the scene's known OBSTACLES, the cameras, the static FRAMES (1 Hz) and the
// evaluation's SIM_TRUTH (100 Hz). A robot's channels carry its prefix (robot_channels.hpp): the
// scene's robot names in a cell of several, --prefix for a scene of one. Time is kept in one of
// three ways (--mode):
//   realtime  paced to the wall clock (absolute deadlines, late ticks counted, no catch-up)
//   lockstep  each tick waits for the DSA_COMMANDs answering the previous statuses, one per robot
//             (as an EtherCAT master and its drives stay in step); deterministic, faster than real time
//   freerun   no controller: ticks as fast as possible on simulated time
// --faults FILE injects a lossy bus and sensor faults (faults.hpp, docs/faults.md).
#include <lcm/lcm-cpp.hpp>
#include <sched.h>
#include <sys/mman.h>
#include <sys/select.h>

#include <algorithm>
#include <atomic>
#include <chrono>
#include <csignal>
#include <cstring>
#include <iostream>
#include <cmath>
#include <map>
#include <memory>
#include <optional>
#include <sstream>
#include <string>
#include <thread>
#include <vector>

#include "camera_rig.hpp"
#include "emulator.hpp"
#include "faults.hpp"
#include "workcell/core/arguments.hpp"
#include "workcell/core/command_mac.hpp"
#include "workcell/lcm_url.hpp"
#include "workcell/packet_decoder.hpp"
#include "workcell/robot_channels.hpp"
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
  std::string faults;      // fault file, "" = none
  std::string command_key; // key file: DSA_COMMAND must carry its HMAC (core/command_mac.hpp); "" = none
  std::string prefix;      // a one-robot scene's channel prefix ("" = the plain names)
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
  args.text("--faults", &o.faults,
            "a fault file (docs/faults.md): a lossy bus per channel and scheduled sensor faults; default none (\"\" too)");
  args.text("--command-key", &o.command_key,
            "the cell's command key (as rt_controller --command-key): a DSA_COMMAND without its valid HMAC-SHA256 is "
            "refused (DSA_STATUS.refused_commands); default none (docs/safety.md)");
  args.text("--prefix", &o.prefix,
            "a scene of one robot: the prefix of its channels (LEFT_ -> LEFT_DSA_STATUS; default none). A scene of "
            "several robots names each (robots: name), and their channels take those names");
  if (auto code = args.parse(argc, argv)) return code;
  try {
    RobotChannels::check(o.prefix);
  } catch (const std::invalid_argument& e) {
    std::cerr << "sim_bridge: --prefix: " << e.what() << "\n";
    return 2;
  }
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
//
// With a fault plan, each packet first crosses its channel's LossyLink: a lost packet is exactly one
// that never arrived, a delayed one arrives at a later cycle's release(). A DSA_COMMAND the link
// takes (lost, delayed, held back) still counts as the answer to its status for lockstep: the tick
// goes on at once instead of waiting out the lockstep timeout for a command that cannot come.
class Inbox {
 public:
  // The channels of one robot's commands; HDD_COMMAND is the cell's.
  static constexpr const char* kRobotInputs[] = {"DSA_COMMAND", "GRIPPER_COMMAND", "OPERATOR_WRENCH"};

  Inbox(lcm::LCM& lcm, Emulator& emulator, const std::vector<RobotChannels>& robots, const FaultPlan& plan, uint32_t seed)
      : last_command_answer(robots.size(), -1), emulator_(emulator) {
    const Handler handlers[] = {&Inbox::on_dsa, &Inbox::on_gripper, &Inbox::on_wrench};
    for (std::size_t r = 0; r < robots.size(); ++r) {
      const std::string names[] = {robots[r].dsa_command, robots[r].gripper_command, robots[r].operator_wrench};
      for (int k = 0; k < 3; ++k) add(names[k], handlers[k], static_cast<int>(r), k == 0, plan, seed);
    }
    add("HDD_COMMAND", &Inbox::on_hdd, -1, false, plan, seed);
    for (const Input& in : inputs_) lcm.subscribe(in.channel, &Inbox::on_packet, this);
  }

  // Per robot: status_seq of its latest DSA command (or of one the bus fault took).
  std::vector<int64_t> last_command_answer;
  const core::CommandMac* mac = nullptr;  // with a command key: only signed DSA commands are applied
  std::vector<std::string> channels() const {
    std::vector<std::string> out;
    for (const Input& in : inputs_) out.push_back(in.channel);
    return out;
  }
  void report(std::ostream& out) const {
    packets_.report(out);
    for (const Input& in : inputs_)
      if (in.link) in.link->report(out, "received");
  }
  // Hands on the delayed packets due by the emulator's current cycle.
  void release() {
    for (Input& in : inputs_) {
      if (in.link) in.link->release(emulator_.cycle(), [&](const uint8_t* d, int n, int64_t) { deliver(in, d, n); });
    }
  }

 private:
  using Handler = void (Inbox::*)(const lcm::ReceiveBuffer*, const std::string&, int robot);
  struct Input {
    std::string channel;
    Handler handler = nullptr;
    int robot = -1;       // whose command, -1 for the cell's
    bool dsa = false;     // a DSA command: it answers a status
    std::unique_ptr<LossyLink> link;
  };

  void add(const std::string& channel, Handler handler, int robot, bool dsa, const FaultPlan& plan, uint32_t seed) {
    Input in;
    in.channel = channel;
    in.handler = handler;
    in.robot = robot;
    in.dsa = dsa;
    if (const BusFault* f = plan.channel(channel)) in.link = std::make_unique<LossyLink>(*f, seed);
    inputs_.push_back(std::move(in));
  }

  void deliver(Input& in, const uint8_t* data, int size) {
    lcm::ReceiveBuffer rbuf{};
    rbuf.data = const_cast<uint8_t*>(data);
    rbuf.data_size = static_cast<uint32_t>(size);
    (this->*in.handler)(&rbuf, in.channel, in.robot);
  }

  void on_packet(const lcm::ReceiveBuffer* rbuf, const std::string& channel) {
    const auto it = std::find_if(inputs_.begin(), inputs_.end(), [&](const Input& in) { return in.channel == channel; });
    if (it == inputs_.end()) return;
    Input& in = *it;
    if (!in.link) {
      (this->*in.handler)(rbuf, channel, in.robot);
      return;
    }
    int64_t answers = -1;  // the status a DSA command of the master answers, if it decodes
    if (in.dsa) {
      try {
        if (rbuf->data_size <= 4096 && peek_.decode(rbuf->data, 0, static_cast<int>(rbuf->data_size)) == static_cast<int>(rbuf->data_size) &&
            answers_status(peek_.session, in.robot)) {
          answers = peek_.status_seq;
        }
      } catch (const std::exception&) {
      }
    }
    in.link->pass(static_cast<const uint8_t*>(rbuf->data), static_cast<int>(rbuf->data_size), emulator_.cycle(), answers,
                  [&](const uint8_t* d, int n, int64_t) { deliver(in, d, n); });
    if (answers >= 0) last_command_answer[in.robot] = answers;
  }

  template <class Msg>
  bool decode(const lcm::ReceiveBuffer* rbuf, const std::string& channel, Msg& msg, size_t max_size) {
    return packets_.decode(rbuf, channel, msg, max_size);
  }

  void on_dsa(const lcm::ReceiveBuffer* rbuf, const std::string& channel, int robot) {
    dsa_command_t c;
    if (!decode(rbuf, channel, c, 4096)) return emulator_.refuse_dsa_command(robot);
    if (mac && (c.mac_length == 0 || !mac->verify(c, mac_scratch_))) return emulator_.refuse_dsa_command(robot);  // unsigned or forged
    // The amplifier itself validates sizes and values (alarms).
    const bool answers = answers_status(c.session, robot);
    if (emulator_.set_dsa_command(c, robot) || answers) last_command_answer[robot] = c.status_seq;
  }
  // Whether a command of `session` ends a lockstep tick's wait for `robot`. While the servo is on,
  // only the armed session's: a stranger must not pace the arm's motion. While it applies no
  // torque (off, or stopped by an alarm) any session's does: a restarted controller that is not
  // re-armed yet then keeps the simulated clock going at its own pace instead of one tick per
  // lockstep timeout, and pacing a braked arm moves nothing.
  bool answers_status(int64_t session, int robot) const {
    const ServoAmplifier& amplifier = emulator_.amplifier(robot);
    return amplifier.servo_state() != dsa_status_t::SERVO_ON || amplifier.armed_session() == 0 ||
           session == amplifier.armed_session();
  }
  void on_gripper(const lcm::ReceiveBuffer* rbuf, const std::string& channel, int robot) {
    gripper_command_t c;
    if (decode(rbuf, channel, c, 256)) emulator_.set_gripper_command(c, robot);
  }
  void on_wrench(const lcm::ReceiveBuffer* rbuf, const std::string& channel, int robot) {
    external_wrench_t w;
    if (!decode(rbuf, channel, w, 1024)) return;
    bool finite = std::isfinite(w.duration);
    for (int i = 0; i < 3; ++i) finite = finite && std::isfinite(w.force[i]) && std::isfinite(w.torque[i]);
    try {
      if (!finite) throw std::invalid_argument("non-finite value");
      emulator_.set_operator_wrench(w, robot);
    } catch (const std::exception& e) {
      packets_.reject(channel, std::string("an operator wrench (") + e.what() + ")");
    }
  }

  void on_hdd(const lcm::ReceiveBuffer* rbuf, const std::string& channel, int) {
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
  std::vector<Input> inputs_;  // sized in the constructor: deliver() keeps references into it
  dsa_command_t peek_;  // reused: its arrays keep their capacity
  std::vector<uint8_t> mac_scratch_;
};

// The publishing side: a message on a channel with a bus fault is encoded and crosses its
// LossyLink; other channels go straight to LCM. Keeps, for lockstep, whether this tick put a new
// DSA_STATUS of each robot on the bus (one its controller can answer).
class Outbox {
 public:
  Outbox(lcm::LCM& lcm, const std::vector<RobotChannels>& robots, const std::vector<std::string>& inputs, const FaultPlan& plan,
         uint32_t seed)
      : lcm_(lcm), newest_status_(robots.size(), -1), fresh_status_(robots.size(), false) {
    for (const RobotChannels& r : robots) status_channels_.push_back(r.dsa_status);
    for (const BusFault& f : plan.bus) {
      if (std::find(inputs.begin(), inputs.end(), f.channel) == inputs.end()) {
        links_.emplace(f.channel, std::make_unique<LossyLink>(f, seed));
      }
    }
  }

  // A new tick: the delayed messages due by `cycle` go out first.
  void begin(int64_t cycle) {
    cycle_ = cycle;
    std::fill(fresh_status_.begin(), fresh_status_.end(), false);
    for (auto& [channel, link] : links_) {
      const std::string& name = channel;
      link->release(cycle, [&](const uint8_t* d, int n, int64_t tag) { send(name, d, n, tag); });
    }
  }

  template <class Msg>
  void publish(const std::string& channel, const Msg& msg, int64_t tag = 0) {
    const auto it = links_.find(channel);
    if (it == links_.end()) {
      lcm_.publish(channel, &msg);
      sent(channel, tag);
      return;
    }
    const int size = msg.getEncodedSize();
    if (static_cast<int>(buffer_.size()) < size) buffer_.resize(size);
    msg.encode(buffer_.data(), 0, size);
    it->second->pass(buffer_.data(), size, cycle_, tag, [&](const uint8_t* d, int n, int64_t t) { send(channel, d, n, t); });
  }

  // The seq of robot `r`'s DSA_STATUS newer than every one before that went out in this tick, or -1.
  int64_t fresh_status(int r) const { return fresh_status_[r] ? newest_status_[r] : -1; }

  void report(std::ostream& out) const {
    for (const auto& [channel, link] : links_) link->report(out, "published");
  }

 private:
  void send(const std::string& channel, const uint8_t* data, int size, int64_t tag) {
    lcm_.publish(channel, data, static_cast<unsigned>(size));
    sent(channel, tag);
  }
  void sent(const std::string& channel, int64_t seq) {
    for (std::size_t r = 0; r < status_channels_.size(); ++r) {
      if (channel != status_channels_[r] || seq <= newest_status_[r]) continue;
      newest_status_[r] = seq;
      fresh_status_[r] = true;
    }
  }

  lcm::LCM& lcm_;
  std::map<std::string, std::unique_ptr<LossyLink>> links_;
  std::vector<uint8_t> buffer_;
  std::vector<std::string> status_channels_;  // per robot
  int64_t cycle_ = 0;
  std::vector<int64_t> newest_status_;
  std::vector<bool> fresh_status_;
};

// The channels a fault file may name in this scene: what sim_bridge receives and publishes.
FaultTargets fault_targets(const Emulator& e, const std::vector<RobotChannels>& robots) {
  FaultTargets t;
  t.num_axes = e.model().dof();
  t.channels.push_back("HDD_COMMAND");
  for (const RobotChannels& r : robots) {
    t.channels.insert(t.channels.end(), {r.dsa_command, r.gripper_command, r.operator_wrench, r.dsa_status, r.ft_wrench, r.gripper_status});
  }
  if (e.has_hdd()) t.channels.insert(t.channels.end(), {"HDD_WRENCH", "HDD_MOCAP"});
  t.channels.insert(t.channels.end(), {"FRAMES", "SIM_TRUTH", "OBSTACLES", "SIM_CLOCK"});
  for (const CameraSpec& c : e.scene().cameras) {
    t.cameras.push_back(c.name);
    t.channels.insert(t.channels.end(), {c.name + "_RGB", c.name + "_DEPTH"});
    if (c.publish_point_cloud) t.channels.push_back(c.name + "_POINTS");
    if (c.kind == CameraSpec::Kind::kKinect) t.channels.insert(t.channels.end(), {c.name + "_SKELETON", c.name + "_SKELETON_TRUTH"});
  }
  return t;
}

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
  std::vector<RobotChannels> robots;  // each robot's channel names, in the scene's order
  FaultPlan plan;
  std::unique_ptr<core::CommandMac> mac;
  try {
    if (!opt.command_key.empty()) mac = std::make_unique<core::CommandMac>(core::read_command_key(opt.command_key));
    Scene scene = load_scene(opt.scene);
    // A scene without a robot still gets the project's model: the emulator's devices are sized by it.
    core::RobotModel model = scene.has_robot ? core::load_robot_model(scene.robot.urdf, scene.robot.drivetrain,
                                                                      scene.robot.collision, scene.robot.tool_frame)
                                             : core::load_default_robot_model();
    if (!scene.has_robot && opt.mode == "lockstep") opt.mode = "freerun";  // nothing to be in step with
    emulator = std::make_unique<Emulator>(std::move(scene), std::move(model), static_cast<uint32_t>(opt.seed),
                                          static_cast<int64_t>(opt.start_utime));
    if (!opt.prefix.empty() && emulator->robots() != 1)
      throw std::invalid_argument("--prefix names the channels of a scene's one robot; scene '" + emulator->scene().name +
                                  "' has " + std::to_string(emulator->robots()) + " (a scene of several names each robot)");
    for (int r = 0; r < emulator->robots(); ++r) {
      const std::string& name = emulator->robot_name(r);
      std::string prefix = opt.prefix;
      if (!name.empty()) {
        prefix = name + "_";
        for (char& c : prefix) c = static_cast<char>(std::toupper(static_cast<unsigned char>(c)));
      }
      robots.emplace_back(prefix);
    }
    if (!opt.faults.empty()) plan = load_fault_plan(opt.faults, fault_targets(*emulator, robots));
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
  const uint32_t fault_seed = plan.seed.value_or(static_cast<uint32_t>(opt.seed));
  Inbox inbox(lcm, *emulator, robots, plan, fault_seed);
  inbox.mac = mac.get();
  Outbox outbox(lcm, robots, inbox.channels(), plan, fault_seed);
  emulator->set_sensor_faults(SensorFaults(plan));

  const int8_t mode = opt.mode == "realtime" ? sim_clock_t::MODE_REALTIME
                      : opt.mode == "lockstep" ? sim_clock_t::MODE_LOCKSTEP
                                               : sim_clock_t::MODE_FREERUN;
  if (mode == sim_clock_t::MODE_REALTIME) try_realtime_policy();
  std::cerr << "sim_bridge: scene '" << emulator->scene().name << "', mode " << opt.mode << ", seed " << opt.seed << "\n";
  if (emulator->has_robot()) {
    std::cerr << "sim_bridge: amplifier watchdog: trips after more than " << emulator->scene().watchdog_cycles
              << " cycles without a command\n";
  }
  if (!plan.empty()) {
    std::cerr << "sim_bridge: faults from " << plan.file << ", seed " << fault_seed << "\n";
    describe(plan, std::cerr);
  }
  if (emulator->has_robot()) {  // the truth an F/T identification should recover
    const Eigen::Vector3d c = emulator->physics().sensor_payload_com();
    std::cerr << "sim_bridge: beyond the F/T sensor: mass " << emulator->physics().sensor_payload_mass() << " kg, centre of mass ("
              << c.x() << ", " << c.y() << ", " << c.z() << ") m in " << emulator->scene().ft_sensor.frame << "\n";
  }

  CameraRig cameras(emulator->scene(), emulator->physics(), static_cast<uint32_t>(opt.seed) + 100);
  image_t rgb_msg{};
  depth_image_t depth_msg{};
  point_cloud_t cloud_msg{};
  skeleton_t skeleton_msg{};
  std::vector<int64_t> frames(cameras.size(), 0), camera_bytes(cameras.size(), 0), dropped_frames(cameras.size(), 0);

  const int64_t end_cycle = opt.duration > 0 ? static_cast<int64_t>(opt.duration * 1e6 / Emulator::kCycleMicros) : -1;
  sim_clock_t clock{};
  clock.mode = mode;
  gripper_status_t gripper{};
  obstacle_list_t obstacles{};
  int64_t gripper_seq = 0, obstacle_seq = 0, mocap_seq = 0, last_mocap_frame = -1;
  mocap_t mocap{};
  frame_list_t frames_msg{};
  sim_truth_t truth_msg{};
  int64_t frames_seq = 0, truth_seq = 0;
  auto frames_wall = std::chrono::steady_clock::now();  // FRAMES goes out at tick 0 regardless (seq 0)
  int64_t frames_cycle = 0;
  const auto wall_start = std::chrono::steady_clock::now();
  auto rate_window_start = wall_start;
  int64_t rate_window_cycle = 0;
  auto deadline = wall_start;

  auto publish = [&]() {
    Emulator& e = *emulator;
    outbox.begin(e.cycle());
    for (int r = 0; r < e.robots(); ++r) {
      outbox.publish(robots[r].dsa_status, e.dsa_status(r), e.dsa_status(r).seq);
      outbox.publish(robots[r].ft_wrench, e.wrench(r));
      if (e.cycle() % 10 == 0) {
        e.gripper_status(gripper_seq, gripper, r);
        outbox.publish(robots[r].gripper_status, gripper);
      }
    }
    if (e.cycle() % 10 == 0) ++gripper_seq;
    if (e.has_hdd()) {
      outbox.publish("HDD_WRENCH", e.hdd_wrench());
      // Capture frames at the capture rate, on the ticks nearest to its period.
      const double rate = e.scene().hdd.mocap_rate_hz;
      const int64_t frame = static_cast<int64_t>(e.utime() * 1e-6 * rate);
      if (frame != last_mocap_frame) {
        last_mocap_frame = frame;
        emulator->hdd_mocap(mocap_seq++, mocap);
        outbox.publish("HDD_MOCAP", mocap);
      }
    }
    // FRAMES at start and every second of simulated or of wall time, whichever comes first: a
    // lockstep cell waiting for its controller still tells late joiners where the cameras are.
    const auto wall_now = std::chrono::steady_clock::now();
    if (frames_seq == 0 || e.cycle() - frames_cycle >= 1000 || wall_now - frames_wall >= std::chrono::seconds(1)) {
      e.frames(frames_seq++, frames_msg);
      outbox.publish("FRAMES", frames_msg);
      frames_wall = wall_now;
      frames_cycle = e.cycle();
    }
    if (e.cycle() % 10 == 0) {  // 100 Hz: a trial judges a contact's depth on it
      e.truth(truth_seq++, truth_msg);
      outbox.publish("SIM_TRUTH", truth_msg);
    }
    if (e.cycle() % 100 == 0 && e.known_obstacles(obstacle_seq, obstacles)) {
      ++obstacle_seq;
      outbox.publish("OBSTACLES", obstacles);
    }
    for (int c = 0; c < cameras.size(); ++c) {
      if (!cameras.due(c, e.utime())) continue;
      const std::string& name = cameras.spec(c).name;
      if (e.sensor_faults().frame_dropped(e.cycle(), name)) {
        cameras.drop(c);
        ++dropped_frames[c];
        continue;
      }
      cameras.capture(c, e.utime());
      cameras.fill_rgb(c, e.utime(), rgb_msg);
      cameras.fill_depth(c, e.utime(), depth_msg);
      outbox.publish(name + "_RGB", rgb_msg);
      outbox.publish(name + "_DEPTH", depth_msg);
      camera_bytes[c] += rgb_msg.size + depth_msg.size;
      if (cameras.spec(c).publish_point_cloud) {
        cameras.fill_points(c, e.utime(), cloud_msg);
        outbox.publish(name + "_POINTS", cloud_msg);
      }
      if (cameras.fill_skeleton(c, e.utime(), skeleton_msg)) {
        outbox.publish(name + "_SKELETON", skeleton_msg);
        // The person's true motion beside it, for the imitation figures only (docs/channels.md).
        cameras.fill_skeleton_truth(c, e.utime(), skeleton_msg);
        outbox.publish(name + "_SKELETON_TRUTH", skeleton_msg);
      }
      ++frames[c];
    }
    clock.utime = e.utime();
    clock.seq = e.cycle();
    outbox.publish("SIM_CLOCK", clock);
  };

  publish();  // the status of cycle 0: the master answers it
  while (!g_stop && (end_cycle < 0 || emulator->cycle() < end_cycle)) {
    if (mode == sim_clock_t::MODE_LOCKSTEP) {
      const auto wait_until = std::chrono::steady_clock::now() + std::chrono::milliseconds(opt.lockstep_timeout_ms);
      // The answers awaited are to the DSA_STATUS of each robot this tick put on the bus; when a bus
      // fault kept one off (lost, delayed, held back), none can come for it and it is not awaited.
      const auto answered = [&] {
        for (int r = 0; r < emulator->robots(); ++r)
          if (inbox.last_command_answer[r] < outbox.fresh_status(r)) return false;
        return true;
      };
      while (!g_stop && !answered()) {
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
    inbox.release();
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
              << " (receivers see lost frames as gaps in seq)";
    if (!plan.cameras.empty()) std::cerr << ", " << dropped_frames[c] << " frames dropped by the fault plan";
    std::cerr << "\n";
  }
  inbox.report(std::cerr);
  outbox.report(std::cerr);
  if (!emulator->sensor_faults().empty()) {
    const SensorFaults::Counts& n = emulator->sensor_faults().counts();
    std::cerr << "sim_bridge: sensor faults: F/T samples biased " << n.ft_biased << ", noisy " << n.ft_noisy << ", saturated "
              << n.ft_saturated << "; encoder cycles with a jump " << n.encoder_jumps << ", frozen " << n.encoder_frozen << "\n";
  }
  return 0;
}

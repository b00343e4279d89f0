// rt_controller benchmark: (1) the per-cycle compute of workcell::rt::Controller in LEAD_THROUGH
// mode (servo + model feedforward + compliance + the chapter-4 collision filter against 4
// obstacles), in-process on synthetic DSA statuses, beside GmrModel::predict (10 components, 6 -> 6);
// (2) the rt_controller process against sim_bridge --mode realtime over LCM for S seconds, beside a
// bare 1 kHz clock_nanosleep loop and LCM's own round trip measured in the same run; (3) the same
// processes during a joint-trajectory motion, with and without large CONTROLLER_COMMANDs arriving
// mid-motion (a 10,000-knot trajectory, ~1.4 MB: what its decoding and preparation do to the cycle).
//
//   bench_rt [--seconds S] [--compute-cycles N] [--command-seconds S] [--part 1|2|3] [--controller BINARY]
//
// Times are per call, from std::chrono::steady_clock (the clock's own cost is printed); tables
// give p50 / p99 / p99.9 / max. See bench/README.md.
#include <fcntl.h>
#include <lcm/lcm-cpp.hpp>
#include <pthread.h>
#include <sched.h>
#include <signal.h>
#include <spawn.h>
#include <sys/mman.h>
#include <sys/wait.h>
#include <unistd.h>

#include <algorithm>
#include <atomic>
#include <chrono>
#include <cmath>
#include <cstdio>
#include <cstring>
#include <filesystem>
#include <fstream>
#include <iostream>
#include <random>
#include <sstream>
#include <string>
#include <thread>
#include <vector>

#include "bare_timer.hpp"
#include "workcell/core/arguments.hpp"
#include "controller.hpp"
#include "workcell/kernels/gmr.hpp"
#include "payload_identification.hpp"
#include "workcell/controller_command_t.hpp"
#include "workcell/core/command_mac.hpp"
#include "workcell/dsa_command_t.hpp"
#include "workcell/controller_status_t.hpp"
#include "workcell/core/collision.hpp"
#include "workcell/core/kinematics.hpp"
#include "workcell/core/model.hpp"
#include "workcell/external_wrench_t.hpp"

extern char** environ;

using namespace workcell;
using Clock = std::chrono::steady_clock;

namespace {

const char* kLcmUrl = "udpm://239.255.76.67:7701?ttl=0";
std::string g_controller = WORKCELL_RT_CONTROLLER;  // --controller: another build, for a before/after
// Part 3's own port, with receive buffers large enough for a 1.4 MB command (the kernel's default
// of ~200 kB drops its fragments whenever a receiver is a little late).
const char* kCommandLcmUrl = "udpm://239.255.76.67:7703?ttl=0&recv_buf_size=4194304";

double us_between(Clock::time_point a, Clock::time_point b) { return std::chrono::duration<double, std::micro>(b - a).count(); }

struct Pct {
  long n = 0;
  double p50 = 0, p99 = 0, p999 = 0, max = 0;
};
Pct percentiles(std::vector<double> v) {
  Pct p;
  p.n = static_cast<long>(v.size());
  if (v.empty()) return p;
  std::sort(v.begin(), v.end());
  auto at = [&](double q) { return v[static_cast<size_t>(q * (v.size() - 1) + 0.5)]; };
  p.p50 = at(0.5);
  p.p99 = at(0.99);
  p.p999 = at(0.999);
  p.max = v.back();
  return p;
}

void row(const char* name, const Pct& p, const std::string& tail = "") {
  std::printf("%-52s %9ld %9.2f %9.2f %9.2f %9.1f  %s\n", name, p.n, p.p50, p.p99, p.p999, p.max, tail.c_str());
}

bool set_fifo(int priority) {
  sched_param p{};
  p.sched_priority = priority;
  return pthread_setschedparam(pthread_self(), SCHED_FIFO, &p) == 0;
}

// ---------------------------------------------------------------------------------------------
// Part 1: compute in-process.

// The shipped model splits into 8 capsules: upper arm and forearm each in two halves covering the
// same segments (the same envelope): 8 control points, the size the per-cycle compute goal is
// stated for (bench/README.md).
core::RobotModel eight_capsule_model(const core::RobotModel& m) {
  core::RobotModel r = m;
  r.collision.clear();
  for (const core::Capsule& c : m.collision) {
    if (c.name == "upper_arm" || c.name == "forearm") {
      core::Capsule a = c, b = c;
      const Eigen::Vector3d mid = 0.5 * (c.a + c.b);
      a.name = c.name + "_lower";
      a.b = mid;
      b.name = c.name + "_upper";
      b.a = mid;
      r.collision.push_back(a);
      r.collision.push_back(b);
    } else {
      r.collision.push_back(c);
    }
  }
  return r;
}

Eigen::Vector3d capsule_middle(const core::RobotModel& m, const core::RobotData& d, const std::string& name) {
  for (const core::Capsule& c : m.collision) {
    if (c.name != name) continue;
    return d.link_rotation[c.link] * (0.5 * (c.a + c.b)) + d.link_position[c.link];
  }
  throw std::runtime_error("no capsule " + name);
}

obstacle_t sphere(const Eigen::Vector3d& centre, double radius, const std::string& id) {
  obstacle_t o{};
  o.id = id;
  o.shape = obstacle_t::SHAPE_SPHERE;
  o.pose.orientation[0] = 1.0;
  for (int i = 0; i < 3; ++i) o.pose.position[i] = centre[i];
  o.radius = radius;
  return o;
}

// Samples of the compute runs; several calls append (the two models alternate, so that both see
// the same machine state).
struct ComputeSamples {
  int capsules = 0;
  std::vector<double> step, gmr, sum, clearance;
  std::vector<int> constraints;
  long active = 0, probes = 0;
};

void run_compute(const core::RobotModel& model, const rt::ControllerConfig& config, long cycles, const kernels::GmrModel& gmr,
                 const std::vector<std::array<double, 6>>& gmr_inputs, ComputeSamples& out) {
  const int n = model.dof();
  core::VectorJ q0(n);
  q0 << 0.0, 0.1, -0.1, 0.0, -1.4, 0.0;  // the home pose, arm leant a little forward
  core::RobotData data(model);
  core::forward_kinematics(model, data, q0);

  // Four spheres of 4 cm radius, each 5 cm from a capsule's surface: in front of the tool (which
  // points down), below the forearm, beside the wrist, in front of the upper arm. Each is within
  // d0 = 0.15 m of several capsules, so the filter carries several constraints.
  struct Place {
    const char* capsule;
    Eigen::Vector3d direction;
  };
  const bool split = model.collision.size() == 8;
  const Place places[4] = {{"tool", {1, 0, 0}},
                           {split ? "forearm_upper" : "forearm", {0, 0, -1}},
                           {"wrist", {0, 1, 0}},
                           {split ? "upper_arm_upper" : "upper_arm", {1, 0, 0}}};
  obstacle_list_t list{};
  std::vector<core::Obstacle> obstacles;
  for (const Place& p : places) {
    double radius = 0;
    for (const auto& c : model.collision)
      if (c.name == p.capsule) radius = c.radius;
    list.obstacles.push_back(sphere(capsule_middle(model, data, p.capsule) + p.direction * (radius + 0.04 + 0.05), 0.04, p.capsule));
    core::Obstacle ob;
    ob.type = core::ShapeType::kSphere;
    ob.pose.translation() = capsule_middle(model, data, p.capsule) + p.direction * (radius + 0.04 + 0.05);
    ob.radius = 0.04;
    obstacles.push_back(ob);
  }
  if (core::minimum_distance(model, data, obstacles).result.distance <= 0.0) throw std::runtime_error("an obstacle touches the arm");
  list.num_obstacles = static_cast<int>(list.obstacles.size());
  list.frame = "base_link";

  // Operator push of 3 N (1 N beyond the deadband: 0.07 m/s) towards the obstacles, given in the
  // sensor frame as the F/T sensor would report it (no payload file: no compensation).
  const Eigen::Vector3d push_base = Eigen::Vector3d(1.0, 0.3, -0.5).normalized() * 3.0;
  const Eigen::Matrix3d R_sensor = core::frame_pose(model, data, model.frame_id("ft_sensor")).linear();
  const Eigen::Vector3d push_sensor = R_sensor.transpose() * push_base;
  wrench_t wrench{};
  wrench.frame = "ft_sensor";
  for (int i = 0; i < 3; ++i) wrench.force[i] = push_sensor[i];

  // A constraint count for the report: the same filter on the controller's reference, outside the timing.
  rt::CollisionFilter::Params fp;
  fp.alpha = config.filter_alpha;
  fp.d0 = config.filter_d0;
  rt::CollisionFilter probe(model, fp);
  probe.set_obstacles(obstacles.data(), static_cast<int>(obstacles.size()));
  core::RobotData probe_data(model);
  rt::FilterReport probe_report;
  core::VectorJ probe_qd(n);

  dsa_status_t status{};
  status.num_axes = n;
  status.motor_position.resize(n);
  status.motor_position_counts.assign(n, 0);
  status.motor_velocity.resize(n);
  status.motor_torque_applied.assign(n, 0.0);
  status.brake_released.assign(n, true);
  status.servo_state = dsa_status_t::SERVO_ON;
  status.alarm = 0;
  dsa_command_t command;
  controller_status_t cstatus;
  controller_command_t lead{};
  lead.mode = controller_command_t::MODE_LEAD_THROUGH;
  lead.speed_scale = 1.0;

  out.capsules = static_cast<int>(model.collision.size());
  out.step.reserve(out.step.size() + cycles);
  out.gmr.reserve(out.gmr.size() + cycles);
  out.sum.reserve(out.sum.size() + cycles);
  double y[6];
  volatile double sink = 0;

  // Blocks of 1000 cycles (1 s) from the same start, each with a fresh controller: a steady push
  // would otherwise carry the arm away from the obstacles. The first 20 cycles of a block (the
  // twist generator's ramp, cold caches after construction) are run but not timed.
  const int kBlock = 1000, kWarm = 20;
  int64_t seq = 0;
  long timed = 0;
  for (int block = 0; timed < cycles; ++block) {
    // 2 ms of sleep per ~10 ms block keeps a SCHED_FIFO thread under the kernel's real-time
    // throttling (95 % of each second), which would otherwise stop it for 50 ms once a second.
    std::this_thread::sleep_for(std::chrono::milliseconds(2));
    rt::Controller controller(model, config);
    lead.session = controller.session();  // each controller its own
    controller.set_obstacles(list);
    bool submitted = false;
    for (int k = 0; k < kWarm + kBlock && timed < cycles; ++k) {
      ++seq;
      status.seq = seq;
      status.utime = seq * 1000;
      // The measured state: the reference of the last cycle plus a small motion (the robot tracks).
      const core::VectorJ& ref = k == 0 ? q0 : controller.reference();
      for (int i = 0; i < n; ++i) {
        const double N = model.drive.gear_ratio[i];
        const double wiggle = 1e-4 * std::sin(0.013 * seq + i);
        status.motor_position[i] = N * (ref[i] + wiggle);
        status.motor_velocity[i] = N * 1e-4 * 13.0 * std::cos(0.013 * seq + i);
      }
      if (k == 1 && !submitted) submitted = controller.submit(lead);  // after the first (initialising) cycle
      if (k % 10 == 0) {
        wrench.utime = status.utime;
        controller.set_wrench(wrench);
      }
      const auto& x = gmr_inputs[seq % gmr_inputs.size()];
      const auto t0 = Clock::now();
      controller.step(status, command);
      const auto t1 = Clock::now();
      gmr.predict(x.data(), y);
      const auto t2 = Clock::now();
      sink = sink + y[0];
      if (k < kWarm) continue;
      ++timed;
      out.step.push_back(us_between(t0, t1));
      out.gmr.push_back(us_between(t1, t2));
      out.sum.push_back(us_between(t0, t2));
      if (k % 100 == 50) {  // probes, outside the timing
        controller.fill_status(cstatus);
        ++out.probes;
        if (cstatus.filter_active) ++out.active;
        out.clearance.push_back(cstatus.clearance);
        core::forward_kinematics(model, probe_data, controller.reference());
        Eigen::Matrix<double, 6, 1> twist;
        twist << push_base * 0.07 / 3.0, 0, 0, 0;
        probe.update(probe_data, twist, model.tool_frame, probe_qd, probe_report);
        out.constraints.push_back(probe_report.constraints);
      }
    }
    // A controller left in HOLD (the command refused) would time the wrong thing.
    if (controller.mode() != controller_command_t::MODE_LEAD_THROUGH) throw std::runtime_error("the controller did not enter LEAD_THROUGH");
  }
}

// The cost of the timing itself: two steady_clock reads back to back.
Pct clock_cost() {
  std::vector<double> t;
  t.reserve(100000);
  for (int i = 0; i < 100000; ++i) {
    const auto a = Clock::now();
    const auto b = Clock::now();
    t.push_back(us_between(a, b));
  }
  return percentiles(t);
}


// What rt_controller --command-key adds to each cycle: signing the DSA_COMMAND (encode with
// mac_length 0, HMAC-SHA256, put the MAC in), on a command as the controller fills it.
Pct signing_cost(size_t& bytes) {
  const std::vector<uint8_t> key(32, 0x5a);
  const core::CommandMac mac(key);
  std::vector<uint8_t> scratch;
  scratch.reserve(4096);
  dsa_command_t d{};
  d.num_axes = 6;
  d.motor_torque.assign(6, 0.1);
  d.motor_current.assign(6, 0.0);
  d.brake_release.assign(6, true);
  d.motor_position_reference.assign(6, 1.0);
  d.session = 0x5e55;
  std::vector<double> t;
  t.reserve(100000);
  for (int i = 0; i < 100000; ++i) {
    d.seq = i;
    const auto a = Clock::now();
    mac.sign(d, scratch);
    const auto b = Clock::now();
    t.push_back(us_between(a, b));
  }
  bytes = static_cast<size_t>(d.getEncodedSize());
  return percentiles(t);
}

// ---------------------------------------------------------------------------------------------
// Part 2: the processes over LCM in real time.

pid_t spawn(const std::vector<std::string>& args, const std::string& log) {
  posix_spawn_file_actions_t actions;
  posix_spawn_file_actions_init(&actions);
  posix_spawn_file_actions_addopen(&actions, 1, log.c_str(), O_WRONLY | O_CREAT | O_TRUNC, 0644);
  posix_spawn_file_actions_adddup2(&actions, 1, 2);
  std::vector<char*> argv;
  for (const std::string& a : args) argv.push_back(const_cast<char*>(a.c_str()));
  argv.push_back(nullptr);
  pid_t pid = -1;
  const int err = posix_spawn(&pid, argv[0], &actions, nullptr, argv.data(), environ);
  posix_spawn_file_actions_destroy(&actions);
  if (err != 0) throw std::runtime_error("cannot start " + args[0] + ": " + std::strerror(err));
  return pid;
}

// SIGTERM, then up to 20 s for a clean exit (SIGKILL after that). Returns the exit status.
int stop(pid_t pid) {
  if (pid <= 0) return -1;
  kill(pid, SIGTERM);
  int status = 0;
  for (int i = 0; i < 2000; ++i) {
    if (waitpid(pid, &status, WNOHANG) == pid) return WIFEXITED(status) ? WEXITSTATUS(status) : -1;
    std::this_thread::sleep_for(std::chrono::milliseconds(10));
  }
  kill(pid, SIGKILL);
  waitpid(pid, &status, 0);
  return -1;
}

std::string slurp(const std::string& path) {
  std::ifstream f(path);
  std::stringstream s;
  s << f.rdbuf();
  return s.str();
}

int64_t be64(const uint8_t* p) {
  uint64_t v = 0;
  for (int i = 0; i < 8; ++i) v = (v << 8) | p[i];
  return static_cast<int64_t>(v);
}

// LCM's round trip between two LCM instances (two receive threads, the kernel's multicast loopback
// in between), paced at 1 kHz like the servo traffic, with a 256-byte payload (a DSA_STATUS is
// about 250 bytes).
Pct lcm_round_trip(int count) {
  lcm::LCM a(kLcmUrl), b(kLcmUrl);
  if (!a.good() || !b.good()) throw std::runtime_error(std::string("cannot open LCM at ") + kLcmUrl);
  struct Echo {
    lcm::LCM* out;
    void on_ping(const lcm::ReceiveBuffer* rb, const std::string&) { out->publish("BENCH_RT_PONG", rb->data, rb->data_size); }
  } echo{&b};
  b.subscribe("BENCH_RT_PING", &Echo::on_ping, &echo);
  struct Pong {
    int64_t last = -1;
    void on_pong(const lcm::ReceiveBuffer* rb, const std::string&) {
      if (rb->data_size >= 8) std::memcpy(&last, rb->data, 8);
    }
  } pong;
  a.subscribe("BENCH_RT_PONG", &Pong::on_pong, &pong);
  std::atomic<bool> done{false};
  std::thread echo_thread([&] {
    while (!done) b.handleTimeout(20);
  });
  std::vector<double> rtt;
  uint8_t payload[256] = {0};
  auto next = Clock::now();
  for (int64_t k = -50; k < count; ++k) {  // 50 unrecorded warm-up round trips
    next += std::chrono::milliseconds(1);
    std::this_thread::sleep_until(next);
    std::memcpy(payload, &k, 8);
    const auto t0 = Clock::now();
    a.publish("BENCH_RT_PING", payload, sizeof payload);
    while (pong.last != k) {
      if (a.handleTimeout(100) <= 0) break;  // lost: not recorded
    }
    if (pong.last == k && k >= 0) rtt.push_back(us_between(t0, Clock::now()));
  }
  done = true;
  echo_thread.join();
  return percentiles(rtt);
}

// The bench's view of the bus during the real-time run: CONTROLLER_STATUS, and the LCM receive
// time stamps of DSA_STATUS and of the DSA_COMMAND answering it (parsed from the raw packets:
// fingerprint, utime, seq[, status_seq]).
class Observer {
 public:
  explicit Observer(lcm::LCM& lcm) : lcm_(lcm) {
    lcm.subscribe("CONTROLLER_STATUS", &Observer::on_status, this);
    lcm.subscribe("DSA_STATUS", &Observer::on_dsa_status, this);
    lcm.subscribe("DSA_COMMAND", &Observer::on_dsa_command, this);
    wire_us.reserve(1 << 20);
  }
  bool recording = false;
  controller_status_t last;
  bool have_status = false;
  long statuses = 0, filter_active = 0, dsa_statuses = 0, answered = 0;
  std::vector<double> clearance, wire_us;

  // Handles what arrives for `s` s of wall time.
  void spin_for(double s) {
    const auto end = Clock::now() + std::chrono::duration<double>(s);
    while (Clock::now() < end) lcm_.handleTimeout(5);
  }
  // Waits up to 10 s for the first CONTROLLER_STATUS, then 1 s more for the processes to settle;
  // false if none came.
  bool wait_for_controller() {
    for (int i = 0; i < 1000 && !have_status; ++i) lcm_.handleTimeout(10);
    if (!have_status) return false;
    spin_for(1.0);
    return true;
  }

 private:
  void on_status(const lcm::ReceiveBuffer* rb, const std::string&) {
    if (last.decode(rb->data, 0, static_cast<int>(rb->data_size)) < 0) return;
    have_status = true;
    if (!recording) return;
    ++statuses;
    if (last.filter_active) ++filter_active;
    clearance.push_back(last.clearance);
  }
  void on_dsa_status(const lcm::ReceiveBuffer* rb, const std::string&) {
    if (rb->data_size < 24) return;
    const int64_t seq = be64(static_cast<const uint8_t*>(rb->data) + 16);
    ring_[seq & kMask] = {seq, rb->recv_utime, recording};
    if (recording) ++dsa_statuses;
  }
  void on_dsa_command(const lcm::ReceiveBuffer* rb, const std::string&) {
    if (rb->data_size < 32) return;
    const int64_t status_seq = be64(static_cast<const uint8_t*>(rb->data) + 24);
    const Slot& s = ring_[status_seq & kMask];
    if (s.seq != status_seq || !s.recorded || s.answered) return;
    ring_[status_seq & kMask].answered = true;
    ++answered;
    wire_us.push_back(static_cast<double>(rb->recv_utime - s.recv_utime));
  }
  struct Slot {
    int64_t seq = -1, recv_utime = 0;
    bool recorded = false, answered = false;
  };
  static constexpr int64_t kMask = 4095;
  lcm::LCM& lcm_;
  Slot ring_[kMask + 1];
};


struct Summary {
  long cycles = -1;
  double c50 = 0, c99 = 0, c999 = 0, cmax = 0, l50 = 0, l99 = 0, l999 = 0, lmax = 0;
  double cpu50 = 0, cpu99 = 0, cpu999 = 0, cpumax = 0;  // compute as thread CPU time (-1: not printed)
};

Summary parse_controller(const std::string& log) {
  Summary s;
  const auto at = log.find(" cycles; compute us");
  if (at == std::string::npos) return s;
  const auto start = log.rfind("rt_controller: ", at);
  if (start == std::string::npos) return s;
  if (std::sscanf(log.c_str() + start,
                  "rt_controller: %ld cycles; compute us p50 %lf p99 %lf p99.9 %lf max %lf; status-to-command us p50 %lf p99 "
                  "%lf p99.9 %lf max %lf",
                  &s.cycles, &s.c50, &s.c99, &s.c999, &s.cmax, &s.l50, &s.l99, &s.l999, &s.lmax) != 9)
    s.cycles = -1;
  const auto cpu = log.find("compute as thread CPU time us", at);
  if (cpu == std::string::npos ||
      std::sscanf(log.c_str() + cpu, "compute as thread CPU time us p50 %lf p99 %lf p99.9 %lf max %lf", &s.cpu50, &s.cpu99,
                  &s.cpu999, &s.cpumax) != 4)
    s.cpu50 = s.cpu99 = s.cpu999 = s.cpumax = -1;
  return s;
}

long parse_after(const std::string& log, const std::string& key) {
  const auto at = log.find(key);
  return at == std::string::npos ? -1 : std::stol(log.substr(at + key.size()));
}

const char* yes(bool ok) { return ok ? "yes" : "NO"; }

// ---------------------------------------------------------------------------------------------
// Part 3: large commands arriving during a joint-trajectory motion.

// A trajectory of `knots` knots over `duration` s from q0: joint 1 moves by `swing` rad and back
// on a cosine (at most 0.5 * swing * pi / duration rad/s), the other joints stay.
controller_command_t trajectory_command(const std::vector<double>& q0, int knots, double duration, double swing, int64_t seq) {
  controller_command_t c{};
  c.seq = seq;
  c.mode = controller_command_t::MODE_JOINT_TRAJECTORY;
  c.speed_scale = 1.0;
  joint_trajectory_t& t = c.trajectory;
  const int n = static_cast<int>(q0.size());
  t.num_joints = n;
  t.num_knots = knots;
  for (int i = 0; i < n; ++i) t.joint_names.push_back("joint_" + std::to_string(i + 1));
  const double w = 2.0 * M_PI / duration;
  for (int k = 0; k < knots; ++k) {
    const double s = duration * k / (knots - 1);
    t.time_from_start.push_back(s);
    std::vector<double> q = q0, v(n, 0.0), a(n, 0.0);
    q[0] += 0.5 * swing * (1.0 - std::cos(w * s));
    v[0] = 0.5 * swing * w * std::sin(w * s);
    a[0] = 0.5 * swing * w * w * std::cos(w * s);
    t.positions.push_back(q);
    t.velocities.push_back(v);
    t.accelerations.push_back(a);
  }
  return c;
}

struct CommandPhase {
  Summary s;        // rt_controller's own histograms (the whole run of the process)
  Pct wire;         // status-to-command on the bus, during the phase
  long sent = 0, refused = 0, overruns = 0, unanswered = 0, trips = 0;
  bool moving = false;
};

// One phase: fresh sim_bridge (realtime) and rt_controller; the arm starts a slow 10 s trajectory
// (1,000 knots, accepted), and for `seconds` s the bench sends a `big_knots`-knot trajectory every
// `every_ms` ms (none if big_knots = 0). Figures are per phase: each phase is its own process run.
CommandPhase run_command_phase(double seconds, int big_knots, int every_ms, const std::filesystem::path& dir) {
  CommandPhase r;
  const std::string sim_log = (dir / "sim_bridge.log").string(), ctl_log = (dir / "rt_controller.log").string();
  const std::string scene = std::string(WORKCELL_SCENE_DIR) + "/cylinders_scenario_1.yaml";
  const pid_t sim = spawn({WORKCELL_SIM_BRIDGE, "--scene", scene, "--mode", "realtime", "--lcm-url", kCommandLcmUrl}, sim_log);
  const pid_t ctl = spawn({g_controller, "--lcm-url", kCommandLcmUrl}, ctl_log);
  auto fail = [&](const std::string& why) {
    stop(sim);
    stop(ctl);
    throw std::runtime_error(why + " (logs in " + dir.string() + ")");
  };
  lcm::LCM lcm(kCommandLcmUrl);
  if (!lcm.good()) fail("cannot open LCM");
  Observer obs(lcm);
  if (!obs.wait_for_controller()) fail("no CONTROLLER_STATUS within 10 s");
  int64_t seq = 0;
  // The motion: accepted once it starts where the reference is (the status's joint_reference).
  for (int tries = 0; tries < 20 && obs.last.mode != controller_command_t::MODE_JOINT_TRAJECTORY; ++tries) {
    controller_command_t c = trajectory_command(obs.last.joint_reference, 1000, 10.0, 0.3, ++seq);
    c.session = obs.last.session;  // the controller refuses a command for another session
    c.alarm_reset = true;  // a loaded host may have tripped the amplifier while the processes started
    lcm.publish("CONTROLLER_COMMAND", &c);
    obs.spin_for(0.2);
  }
  if (obs.last.mode != controller_command_t::MODE_JOINT_TRAJECTORY)
    fail("rt_controller did not take the trajectory (rejection '" + obs.last.rejection + "')");
  const int64_t overruns0 = obs.last.overruns;
  // The large command, encoded once (its content does not matter: it is decoded, checked, refused
  // for its knot count); a sequence number is patched in per send (bytes 8..15 after the fingerprint).
  std::vector<uint8_t> big;
  if (big_knots > 0) {
    controller_command_t c = trajectory_command(obs.last.joint_reference, big_knots, 10.0, 0.3, 0);
    c.session = obs.last.session;
    big.resize(c.getEncodedSize());
    c.encode(big.data(), 0, static_cast<int>(big.size()));
  }
  const int64_t first_big = seq + 1;
  obs.recording = true;
  const auto end = Clock::now() + std::chrono::duration<double>(seconds);
  auto next = Clock::now() + std::chrono::milliseconds(every_ms);
  bool was_stopped = false;
  while (Clock::now() < end) {
    if (!big.empty() && Clock::now() >= next) {
      const int64_t s = ++seq;
      for (int b = 0; b < 8; ++b) big[16 + b] = static_cast<uint8_t>(static_cast<uint64_t>(s) >> (56 - 8 * b));
      lcm.publish("CONTROLLER_COMMAND", big.data(), static_cast<unsigned>(big.size()));
      ++r.sent;
      next += std::chrono::milliseconds(every_ms);
    }
    lcm.handleTimeout(2);
    const bool stopped = obs.last.state == controller_status_t::STATE_STOPPED;
    if (stopped && !was_stopped) ++r.trips;
    was_stopped = stopped;
  }
  obs.recording = false;
  obs.spin_for(0.05);
  r.moving = obs.last.mode == controller_command_t::MODE_JOINT_TRAJECTORY;
  r.refused = obs.last.rejected_seq >= first_big ? obs.last.rejected_seq - first_big + 1 : 0;  // the last refused one's rank
  r.overruns = obs.last.overruns - overruns0;
  r.unanswered = obs.dsa_statuses - obs.answered;
  r.wire = percentiles(obs.wire_us);
  stop(sim);
  stop(ctl);
  r.s = parse_controller(slurp(ctl_log));
  if (r.s.cycles < 0) fail("could not parse rt_controller's summary");
  return r;
}

void run_command_part(double seconds) {
  std::printf("3. large commands mid-motion, %.0f s per row: sim_bridge --mode realtime and rt_controller (a fresh pair per row),\n"
              "   the arm on a slow 1,000-knot joint trajectory; rows with commands get a 10,000-knot MODE_JOINT_TRAJECTORY\n"
              "   (1.4 MB on the bus; decoded, then refused for its knot count) every 100 ms\n",
              seconds);
  const std::filesystem::path dir = std::filesystem::temp_directory_path() / ("bench_rt_commands." + std::to_string(getpid()));
  std::filesystem::create_directories(dir);
  const CommandPhase quiet = run_command_phase(seconds, 0, 100, dir);
  const CommandPhase loaded = run_command_phase(seconds, 10000, 100, dir);
  std::printf("%-52s %9s %9s %9s %9s %9s  %s\n", "us", "cycles", "p50", "p99", "p99.9", "max", "");
  for (const auto* p : {&quiet, &loaded}) {
    const char* tag = p == &quiet ? "no commands" : "10,000-knot commands";
    const Summary& s = p->s;
    char name[96];
    std::snprintf(name, sizeof name, "compute in step(), %s", tag);
    row(name, Pct{s.cycles, s.c50, s.c99, s.c999, s.cmax});
    std::snprintf(name, sizeof name, "status-to-command in the process, %s", tag);
    row(name, Pct{s.cycles, s.l50, s.l99, s.l999, s.lmax});
    std::snprintf(name, sizeof name, "status-to-command on the bus, %s", tag);
    row(name, p->wire,
        std::to_string(p->overruns) + " missed, " + std::to_string(p->unanswered) + " unanswered, " + std::to_string(p->trips) + " trips");
  }
  std::printf("   commands sent %ld, refused (as reported in rejected_seq) %ld; still moving at the end: %s, %s\n", loaded.sent, loaded.refused,
              yes(quiet.moving), yes(loaded.moving));
  std::printf("goal: the commands do not move the p99.9 status-to-command in the process (from the packet's arrival): %.0f us\n"
              "      without, %.0f us with, %s; amplifier trips with them: %ld\n\n",
              quiet.s.l999, loaded.s.l999, yes(loaded.s.l999 <= 1.5 * quiet.s.l999 + 50), loaded.trips);
  std::filesystem::remove_all(dir);
}

}  // namespace

int main(int argc, char** argv) {
  double seconds = 60.0;
  int compute_cycles_arg = 200000;
  double command_seconds = 8.0;
  int part = 0;        // 0 = all
  std::string python;  // with --python: run bench/python_load.py beside the processes
  Arguments args("bench_rt", "the rt_controller benchmark (bench/README.md)");
  args.number("--seconds", &seconds, 1.0, 3600.0, "part 2: seconds over LCM in real time (default 60)");
  args.integer("--compute-cycles", &compute_cycles_arg, 1000, 100000000, "part 1: timed cycles (default 200000)");
  args.number("--command-seconds", &command_seconds, 1.0, 600.0, "part 3: seconds per row (default 8)");
  args.integer("--part", &part, 0, 3, "only this part (1, 2 or 3; default 0: all)");
  args.text("--controller", &g_controller, "the rt_controller binary for parts 2 and 3 (default this build's)");
  args.text("--python", &python, "the interpreter that runs bench/python_load.py beside the processes (the Python side's load)");
  if (auto code = args.parse(argc, argv)) return *code;
  const long compute_cycles = compute_cycles_arg;
  try {
    const core::RobotModel shipped = core::load_default_robot_model();
    const core::RobotModel eight = eight_capsule_model(shipped);
    const rt::ControllerConfig config = rt::load_controller_config(std::string(WORKCELL_RT_CONFIG_DIR) + "/controller.yaml", shipped);

    // GMR, K = 10 components over 6 inputs and 6 outputs, SPD covariances from a fixed seed; the
    // inputs cycle through 1024 points near the components' means.
    const int K = 10, dx = 6, dy = 6, D = dx + dy;
    std::mt19937 rng(20240611);
    std::normal_distribution<double> normal;
    std::vector<double> weights(K, 1.0 / K), means(K * D), cov(K * D * D);
    for (double& m : means) m = normal(rng);
    for (int k = 0; k < K; ++k) {
      Eigen::MatrixXd A(D, D);
      for (int i = 0; i < D * D; ++i) A(i) = normal(rng);
      const Eigen::MatrixXd S = A * A.transpose() / D + 0.2 * Eigen::MatrixXd::Identity(D, D);
      for (int i = 0; i < D; ++i)
        for (int j = 0; j < D; ++j) cov[k * D * D + i * D + j] = S(i, j);
    }
    kernels::GmrModel gmr;
    gmr.configure(K, dx, dy, weights.data(), means.data(), cov.data());
    std::vector<std::array<double, 6>> gmr_inputs(1024);
    for (size_t i = 0; i < gmr_inputs.size(); ++i)
      for (int j = 0; j < dx; ++j) gmr_inputs[i][j] = means[(i % K) * D + j] + 0.5 * normal(rng);

    std::printf("rt_controller benchmark (%u cores)\n\n", std::thread::hardware_concurrency());
    if (part == 0 || part == 1) {
      std::printf("1. compute in-process: Controller::step in LEAD_THROUGH (servo PID + model feedforward, compliance, collision filter),\n"
                  "   4 spheres 5 cm from the capsules, 3 N push towards them (blocks of 1000 cycles from the same pose), %ld timed cycles; GmrModel::predict (K = %d, %d -> %d)\n"
                  "   timed beside it. LEAD_THROUGH does not call GMR (MODE_HYBRID_FORCE does): the sum is step() then predict(), timed together.\n",
                  compute_cycles, K, dx, dy);
      std::printf("%-52s %9s %9s %9s %9s %9s\n", "us per cycle", "cycles", "p50", "p99", "p99.9", "max");
      // As rt_controller runs its loop: SCHED_FIFO 80 if permitted (it keeps the compilers and
      // editors of a shared machine off this core while it computes), memory locked.
      const bool compute_fifo = set_fifo(80);
      const bool locked = mlockall(MCL_CURRENT | MCL_FUTURE) == 0;
      ComputeSamples samples[2];
      const core::RobotModel* models[2] = {&eight, &shipped};
      const int kRounds = 10;
      for (int round = 0; round < kRounds; ++round)
        for (int m = 0; m < 2; ++m) run_compute(*models[m], config, (compute_cycles + kRounds - 1) / kRounds, gmr, gmr_inputs, samples[m]);
      Pct sum8;
      for (int m = 0; m < 2; ++m) {
        const ComputeSamples& r = samples[m];
        char name[96];
        std::snprintf(name, sizeof name, "step(): servo + feedforward + filter, %d capsules", r.capsules);
        row(name, percentiles(r.step));
        std::snprintf(name, sizeof name, "GMR predict, K = 10, 6 -> 6 (%d-capsule run)", r.capsules);
        row(name, percentiles(r.gmr));
        std::snprintf(name, sizeof name, "step() + GMR, %d capsules", r.capsules);
        const Pct sum = percentiles(r.sum);
        if (m == 0) sum8 = sum;
        row(name, sum);
        const auto [cmin, cmax] = std::minmax_element(r.constraints.begin(), r.constraints.end());
        double total = 0;
        for (int c : r.constraints) total += c;
        std::vector<double> cl = r.clearance;
        std::sort(cl.begin(), cl.end());
        std::printf("   %d capsules x 4 obstacles: constraints (pairs closer than d0) per cycle mean %.1f, min %d, max %d; filter acting\n"
                    "   in %.0f%% of the sampled cycles; clearance median %.3f m, min %.3f m\n",
                    r.capsules, total / r.constraints.size(), *cmin, *cmax, 100.0 * r.active / r.probes, cl[cl.size() / 2], cl.front());
      }
      row("clock: two steady_clock::now() back to back", clock_cost());
      size_t signed_bytes = 0;
      const Pct signing = signing_cost(signed_bytes);
      char signing_name[96];
      std::snprintf(signing_name, sizeof signing_name, "DSA_COMMAND signing (HMAC-SHA256, %zu-byte packet)", signed_bytes);
      row(signing_name, signing);
      sched_param other{};
      pthread_setschedparam(pthread_self(), SCHED_OTHER, &other);
      std::printf("   policy: %s, memory %s\n", compute_fifo ? "SCHED_FIFO 80" : "normal priority (SCHED_FIFO refused)",
                  locked ? "locked" : "not locked (mlockall refused)");
      std::printf("goal: p99 compute (step + GMR, 8 capsules) <= 50 us: %.2f us, %s\n\n", sum8.p99, yes(sum8.p99 <= 50.0));
    }
    if (part == 0 || part == 2) {
      // 2. Real time over LCM.
      std::printf("2. real time over LCM, %.0f s: sim_bridge --mode realtime (cylinders_scenario_1) and rt_controller (MODE_LEAD_THROUGH,\n"
                  "   4 N on the handle towards the cylinder, refreshed every 50 ms) on %s, beside a bare 1 kHz\n"
                  "   clock_nanosleep loop in this process\n",
                  seconds, kLcmUrl);
      const Pct rtt = lcm_round_trip(3000);

      const std::filesystem::path dir = std::filesystem::temp_directory_path() / ("bench_rt." + std::to_string(getpid()));
      std::filesystem::create_directories(dir);
      const std::string sim_log = (dir / "sim_bridge.log").string(), ctl_log = (dir / "rt_controller.log").string();
      const std::string scene = std::string(WORKCELL_SCENE_DIR) + "/cylinders_scenario_1.yaml";
      const pid_t sim = spawn({WORKCELL_SIM_BRIDGE, "--scene", scene, "--mode", "realtime", "--lcm-url", kLcmUrl}, sim_log);
      pid_t ctl = -1;
      pid_t py = -1;
      auto fail = [&](const std::string& why) {
        stop(sim);
        stop(ctl);
        stop(py);
        throw std::runtime_error(why + " (logs in " + dir.string() + ")");
      };
      // The payload beyond the F/T sensor as sim_bridge states it (what ft_calibrate identifies
      // within 2 %): the controller compensates the tool's weight, so only the operator moves it.
      std::string log;
      for (int i = 0; i < 500 && (log = slurp(sim_log)).find("centre of mass (") == std::string::npos; ++i)
        std::this_thread::sleep_for(std::chrono::milliseconds(10));
      const auto at = log.find("beyond the F/T sensor: mass ");
      if (at == std::string::npos) fail("sim_bridge did not state its payload");
      rt::PayloadEstimate payload;
      double cx = 0, cy = 0, cz = 0;
      if (std::sscanf(log.c_str() + at, "beyond the F/T sensor: mass %lf kg, centre of mass (%lf, %lf, %lf)", &payload.mass, &cx, &cy, &cz) != 4)
        fail("cannot parse sim_bridge's payload line");
      payload.com << cx, cy, cz;
      payload.gravity_force = shipped.gravity * payload.mass;
      payload.poses = 3;
      const std::string payload_file = (dir / "payload.yaml").string(), config_file = (dir / "controller.yaml").string();
      rt::save_payload(payload_file, payload);
      {
        std::ofstream c(config_file);
        c << slurp(std::string(WORKCELL_RT_CONFIG_DIR) + "/controller.yaml") << "\npayload_file: " << payload_file << "\n";
      }
      ctl = spawn({g_controller, "--config", config_file, "--lcm-url", kLcmUrl}, ctl_log);
      const std::string py_log = (dir / "python_load.log").string();
      py = python.empty() ? -1 : spawn({python, WORKCELL_PYTHON_LOAD, "--lcm-url", kLcmUrl}, py_log);

      lcm::LCM lcm(kLcmUrl);
      if (!lcm.good()) fail("cannot open LCM");
      Observer obs(lcm);
      int64_t command_seq = 0;
      auto send = [&](int8_t mode, bool reset) {
        controller_command_t c{};
        c.utime = std::chrono::duration_cast<std::chrono::microseconds>(Clock::now().time_since_epoch()).count();
        c.seq = ++command_seq;
        c.session = obs.last.session;  // the controller refuses a command for another session
        c.mode = mode;
        c.speed_scale = 1.0;
        c.alarm_reset = reset;
        lcm.publish("CONTROLLER_COMMAND", &c);
      };
      external_wrench_t push{};
      push.frame = "handle";
      push.force[2] = -4.0;  // the cylinder is below the tool
      push.duration = 0.2;
      int64_t push_seq = 0;
      // Servo on and settled in HOLD, then lead-through.
      if (!obs.wait_for_controller()) fail("no CONTROLLER_STATUS within 10 s");
      for (int tries = 0; tries < 20 && obs.last.mode != controller_command_t::MODE_LEAD_THROUGH; ++tries) {
        send(controller_command_t::MODE_LEAD_THROUGH, false);
        obs.spin_for(0.2);
      }
      if (obs.last.mode != controller_command_t::MODE_LEAD_THROUGH)
        fail("rt_controller did not enter MODE_LEAD_THROUGH (last status: mode " + std::to_string(obs.last.mode) + ", state " +
             std::to_string(obs.last.state) + ", command_seq " + std::to_string(obs.last.command_seq) + " of " +
             std::to_string(command_seq) + ", rejection '" + obs.last.rejection + "', limits '" + obs.last.safety_text + "')");

      const int64_t overruns0 = obs.last.overruns, cycles0 = obs.last.cycles;
      obs.recording = true;
      std::atomic<bool> bare_done{false};
      bench::BareTimerResult bare;
      bool bare_fifo = false;
      std::thread bare_thread([&] {
        bare_fifo = set_fifo(80);  // the priority rt_controller and sim_bridge ask for
        bare = bench::bare_timer_loop(seconds);
        bare_done = true;
      });
      long trips = 0, restarts = 0;
      auto last_push = Clock::now() - std::chrono::seconds(1), last_fix = Clock::now();
      bool was_stopped = false;
      while (!bare_done) {
        const auto now = Clock::now();
        if (now - last_push >= std::chrono::milliseconds(50)) {
          push.utime = std::chrono::duration_cast<std::chrono::microseconds>(now.time_since_epoch()).count();
          push.seq = ++push_seq;
          lcm.publish("OPERATOR_WRENCH", &push);
          last_push = now;
        }
        lcm.handleTimeout(5);
        // An amplifier trip (e.g. its watchdog, after 4 cycles without a command) stops the
        // controller: count it, reset, resume lead-through.
        const bool stopped = obs.last.state == controller_status_t::STATE_STOPPED;
        if (stopped && !was_stopped) ++trips;
        was_stopped = stopped;
        if (now - last_fix > std::chrono::milliseconds(300)) {
          if (stopped) {
            send(controller_command_t::MODE_HOLD, true);
            last_fix = now;
          } else if (obs.last.mode != controller_command_t::MODE_LEAD_THROUGH) {
            send(controller_command_t::MODE_LEAD_THROUGH, false);
            ++restarts;
            last_fix = now;
          }
        }
      }
      bare_thread.join();
      obs.recording = false;
      obs.spin_for(0.05);
      const controller_status_t final_status = obs.last;
      const int sim_rc = stop(sim);
      const int ctl_rc = stop(ctl);
      stop(py);
      const std::string sim_out = slurp(sim_log), ctl_out = slurp(ctl_log);
      const std::string py_out = python.empty() ? "" : slurp(py_log);
      const Summary s = parse_controller(ctl_out);
      const long sim_ticks = parse_after(sim_out, "stopped after "), sim_late = parse_after(sim_out, "late ticks ");
      if (s.cycles < 0 || sim_late < 0) {
        std::printf("could not parse the processes' summaries (exit %d, %d):\n--- sim_bridge\n%s--- rt_controller\n%s", sim_rc, ctl_rc,
                    sim_out.c_str(), ctl_out.c_str());
        return 1;
      }
      const long overruns = final_status.overruns - overruns0;
      const Pct bare_pct = percentiles(bare.late_us);
      // Stalls long enough to trip the amplifier's watchdog (4 cycles without a command) if they hit rt_controller.
      const long bare_stalls = std::count_if(bare.late_us.begin(), bare.late_us.end(), [](double us) { return us > 4000.0; });
      const Pct wire = percentiles(obs.wire_us);
      auto policy = [](const std::string& out) { return out.find("SCHED_FIFO refused") == std::string::npos ? "SCHED_FIFO 80" : "normal priority"; };

      std::printf("%-52s %9s %9s %9s %9s %9s  %s\n", "loop (us)", "cycles", "p50", "p99", "p99.9", "max", "missed");
      row("bare 1 kHz loop: wake-up after the deadline", bare_pct, std::to_string(bare.late) + " (> 1 ms late)");
      std::printf("%-52s %9ld %9s %9s %9s %9s  %ld (late ticks)\n", "sim_bridge realtime: ticks", sim_ticks, "-", "-", "-", "-", sim_late);
      Pct c{s.cycles, s.c50, s.c99, s.c999, s.cmax}, l{s.cycles, s.l50, s.l99, s.l999, s.lmax};
      row("rt_controller: compute in step() (1 us bins)", c);
      if (s.cpu50 >= 0) row("rt_controller: compute, thread CPU time (own cost)", Pct{s.cycles, s.cpu50, s.cpu99, s.cpu999, s.cpumax});
      row("rt_controller: status-to-command in the process", l, std::to_string(overruns) + " (DSA_STATUS periods missed)");
      row("status-to-command on the bus (LCM recv stamps)", wire,
          std::to_string(obs.dsa_statuses - obs.answered) + " (statuses unanswered)");
      row("reference: LCM round trip, 2 instances, 1 kHz", rtt);
      std::printf("   policies: bare loop %s, sim_bridge %s, rt_controller %s; %ld amplifier trips, %ld lead-through restarts\n",
                  bare_fifo ? "SCHED_FIFO 80" : "normal priority", policy(sim_out), policy(ctl_out), trips, restarts);
      std::sort(obs.clearance.begin(), obs.clearance.end());
      std::printf("   CONTROLLER_STATUS: %ld received in the window, filter acting in %.0f%%, clearance median %.3f m, min %.3f m;\n"
                  "   last: %lld cycles, %lld overruns (%lld cycles in the window), mode %d, state %d\n",
                  obs.statuses, obs.statuses ? 100.0 * obs.filter_active / obs.statuses : 0.0,
                  obs.clearance.empty() ? 0.0 : obs.clearance[obs.clearance.size() / 2], obs.clearance.empty() ? 0.0 : obs.clearance.front(),
                  static_cast<long long>(final_status.cycles), static_cast<long long>(final_status.overruns),
                  static_cast<long long>(final_status.cycles - cycles0), final_status.mode, final_status.state);
      const auto py_line = py_out.find("python load: ");
      std::printf("   Python side: %s\n", python.empty() ? "not run (pass --python PYTHON)"
                  : py_line == std::string::npos ? "bench/python_load.py printed no summary (see its log)"
                  : py_out.substr(py_line, py_out.find('\n', py_line) - py_line).c_str());
      std::printf("goal: p99 compute <= 50 us: %.0f us wall, %.0f us thread CPU time, %s\n", s.c99, s.cpu99, yes(s.c99 <= 50));
      std::printf("goal: p99 status-to-command <= 100 us: in the process %.0f us, %s; on the bus %.0f us, %s\n", s.l99, yes(s.l99 <= 100),
                  wire.p99, yes(wire.p99 <= 100));
      std::printf("goal: the controller adds no misses beyond the bare loop's %ld: DSA_STATUS periods missed %ld, %s;\n"
                  "      amplifier watchdog trips %ld <= bare loop stalls > 4 ms %ld: %s; sim_bridge late ticks %ld <= bare loop's: %s\n",
                  bare.late, overruns, yes(overruns <= bare.late), trips, bare_stalls, yes(trips <= bare_stalls), sim_late,
                  yes(sim_late <= bare.late));
      std::filesystem::remove_all(dir);
    }
    if (part == 0 || part == 3) run_command_part(command_seconds);
  } catch (const std::exception& e) {
    std::cerr << "bench_rt: " << e.what() << "\n";
    return 1;
  }
  return 0;
}

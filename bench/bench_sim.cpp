// sim_bridge benchmark: real-time factor of the emulator in lockstep for (a) the robot alone,
// (b) the robot pressing a peg into the peg-hole block (contact-rich), (c) the robot with a Kinect
// rendering 320x240 at 30 Hz; and real-time mode beside a bare 1 kHz timer loop on this host.
//
//   bench_sim [--realtime-seconds S] [--lockstep-seconds S]
//
// Lockstep figures: the emulator in-process, driven by a PD hold on the motor encoders (the
// master's cost is included and small); medians over repeated runs. Real-time figure: the
// sim_bridge process in --mode realtime for S seconds while this process runs a bare
// clock_nanosleep loop with absolute 1 ms deadlines; both count a cycle late when it starts more
// than 1 ms after its deadline.

#include <algorithm>
#include <array>
#include <chrono>
#include <cstdio>
#include <cstring>
#include <iostream>
#include <memory>
#include <string>
#include <thread>
#include <vector>

#include "bare_timer.hpp"
#include "camera.hpp"
#include "emulator.hpp"
#include "workcell/core/arguments.hpp"
#include "workcell/core/dynamics.hpp"
#include "workcell/core/inverse_kinematics.hpp"
#include "workcell/core/kinematics.hpp"

using namespace workcell;
using namespace workcell::sim;

namespace {

// A PD hold on the motor side with gravity feedforward: what a simple master would send.
class HoldMaster {
 public:
  HoldMaster(const core::RobotModel& model, const Eigen::VectorXd& q_target) : model_(model), data_(model), target_(q_target) {}

  dsa_command_t command(const dsa_status_t& s) {
    const int n = model_.dof();
    Eigen::VectorXd q(n), g(n);
    for (int i = 0; i < n; ++i) q[i] = s.motor_position[i] / model_.drive.gear_ratio[i];
    core::gravity_torque(model_, data_, q, g);
    dsa_command_t c;
    c.status_seq = s.seq;
    c.seq = s.seq;
    c.session = 1;  // the amplifier obeys one non-zero session
    c.num_axes = n;
    c.mode = dsa_command_t::MODE_TORQUE;
    c.motor_torque.resize(n);
    c.motor_current.assign(n, 0.0);
    c.motor_position_reference = s.motor_position;  // a torque master: no motion for the following-error alarm
    for (int i = 0; i < n; ++i) {
      const double N = model_.drive.gear_ratio[i];
      c.motor_torque[i] = 0.3 * (N * target_[i] - s.motor_position[i]) - 0.002 * s.motor_velocity[i] + g[i] / N;
    }
    c.servo_on = true;
    c.brake_release.assign(n, true);
    c.alarm_reset = false;
    return c;
  }

 private:
  const core::RobotModel& model_;
  core::RobotData data_;
  Eigen::VectorXd target_;
};

struct LockstepResult {
  double rtf = 0.0;
  double contacts_per_tick = 0.0;
  double frames = 0.0;
};

std::string scene_path(const std::string& name) { return std::string(WORKCELL_SCENE_DIR) + "/" + name + ".yaml"; }

// Runs `seconds` of simulated time; cameras render at their rate when `render` is set.
LockstepResult run_lockstep(const Scene& scene, const Eigen::VectorXd& q_start, const Eigen::VectorXd& q_target,
                            double seconds, bool render) {
  Scene s = scene;
  s.robot.initial_joints.assign(q_start.data(), q_start.data() + q_start.size());
  const core::RobotModel model = core::load_robot_model(s.robot.urdf, s.robot.drivetrain, s.robot.collision, s.robot.tool_frame);
  Emulator emulator(s, model, 1);
  HoldMaster master(model, q_target);
  std::vector<std::unique_ptr<Rasteriser>> cameras;
  if (render) {
    for (const CameraSpec& c : s.cameras) cameras.push_back(std::make_unique<Rasteriser>(c));
  }
  RgbImage rgb;
  DepthImage depth;
  std::vector<CellPhysics::BodyView> views;
  std::vector<RenderItem> items;
  std::vector<TriangleMesh> meshes;
  std::mt19937 rng(1);
  LockstepResult r;
  const int64_t ticks = static_cast<int64_t>(seconds * 1000);
  long contacts = 0;
  const auto t0 = std::chrono::steady_clock::now();
  for (int64_t k = 0; k < ticks; ++k) {
    emulator.set_dsa_command(master.command(emulator.dsa_status()));
    emulator.tick();
    contacts += emulator.physics().robot_contacts();
    for (size_t c = 0; c < cameras.size(); ++c) {
      const double period_ticks = 1000.0 / s.cameras[c].rate_hz;
      if (static_cast<int64_t>(k / period_ticks) == static_cast<int64_t>((k + 1) / period_ticks)) continue;
      emulator.physics().bodies(views);
      if (meshes.size() != views.size()) {
        meshes.clear();
        for (const auto& v : views) meshes.push_back(tessellate(*v.shape));
      }
      items.clear();
      for (size_t i = 0; i < views.size(); ++i) items.push_back({&meshes[i], views[i].pose, views[i].color});
      cameras[c]->render(items, rgb, depth);
      r.frames += 1;
    }
  }
  const double wall = std::chrono::duration<double>(std::chrono::steady_clock::now() - t0).count();
  if (emulator.dsa_status().servo_state != dsa_status_t::SERVO_ON) {  // else the figures are of a braked arm
    throw std::runtime_error("the amplifier stopped the hold master: " + emulator.dsa_status().alarm_text);
  }
  r.rtf = seconds / wall;
  r.contacts_per_tick = static_cast<double>(contacts) / ticks;
  return r;
}

double median(std::vector<double> v) {
  std::sort(v.begin(), v.end());
  return v[v.size() / 2];
}

}  // namespace

int main(int argc, char** argv) {
  double realtime_seconds = 60.0, lockstep_seconds = 3.0;
  Arguments args("bench_sim", "the emulator's real-time factor and its real-time mode (bench/README.md)");
  args.number("--realtime-seconds", &realtime_seconds, 0.1, 3600.0, "the real-time run beside the bare loop (default 60)");
  args.number("--lockstep-seconds", &lockstep_seconds, 0.1, 600.0, "simulated seconds per lockstep run (default 3)");
  if (auto code = args.parse(argc, argv)) return *code;
  std::printf("sim_bridge benchmark (%u cores), lockstep %.1f s simulated per run, median of 3 runs\n\n",
              std::thread::hardware_concurrency(), lockstep_seconds);

  // (a) robot alone, holding a pose.
  const Scene empty = load_scene(scene_path("empty_cell"));
  Eigen::VectorXd q_empty = Eigen::Map<const Eigen::VectorXd>(empty.robot.initial_joints.data(), 6);

  // (b) the peg pressed onto the bottom of the hole and against its wall: IK puts the tip 2 mm
  // above the bottom, the hold's target 3 mm below it and 1 mm to the side, so the contacts carry
  // a steady force.
  const Scene peg = load_scene(scene_path("peg_hole"));
  const core::RobotModel model = core::load_default_robot_model();
  const core::AnalyticIk ik(model);
  Eigen::Isometry3d tcp = Eigen::Isometry3d::Identity();
  tcp.linear() = Eigen::AngleAxisd(M_PI, Eigen::Vector3d::UnitX()).toRotationMatrix();  // tool z down
  const double tip_offset = peg.payload.shape_pose.translation().z() + peg.payload.shape->half_length;
  core::VectorJ q_peg_start, q_peg_target;
  tcp.translation() = Eigen::Vector3d(0.45, 0.0, 0.005 + 0.002 + tip_offset);
  const bool ok1 = ik.solve_nearest(tcp, q_empty, q_peg_start);
  tcp.translation().z() -= 0.005;
  tcp.translation().x() += 0.001;  // and 1 mm sideways: it leans on the wall as well
  const bool ok2 = ik.solve_nearest(tcp, q_peg_start, q_peg_target);
  if (!ok1 || !ok2) {
    std::cerr << "bench_sim: no IK solution for the peg-hole pose\n";
    return 1;
  }

  // (c) the Kinect scene, rendering at 30 Hz and 320x240.
  Scene kinect = load_scene(scene_path("kinect_obstacles"));
  for (auto& c : kinect.cameras) {
    c.width = 320;
    c.height = 240;
    c.rate_hz = 30.0;
    const double f = (c.width / 2.0) / std::tan(c.horizontal_fov_deg * M_PI / 360.0);
    c.fx = c.fy = f;
    c.cx = (c.width - 1) / 2.0;
    c.cy = (c.height - 1) / 2.0;
  }
  Eigen::VectorXd q_kinect = Eigen::Map<const Eigen::VectorXd>(kinect.robot.initial_joints.data(), 6);

  struct Row {
    const char* name;
    double goal;
    std::vector<LockstepResult> runs;
  };
  std::array<Row, 3> rows{{{"(a) robot only (empty_cell)", 20.0, {}},
                           {"(b) robot + peg pressed into the hole (peg_hole)", 5.0, {}},
                           {"(c) robot + Kinect 320x240 at 30 Hz (kinect_obstacles)", 2.0, {}}}};
  for (int rep = 0; rep < 3; ++rep) {
    rows[0].runs.push_back(run_lockstep(empty, q_empty, q_empty, lockstep_seconds, false));
    rows[1].runs.push_back(run_lockstep(peg, q_peg_start, q_peg_target, lockstep_seconds, false));
    rows[2].runs.push_back(run_lockstep(kinect, q_kinect, q_kinect, lockstep_seconds, true));
  }
  std::printf("%-58s %10s %8s %6s %16s %12s\n", "lockstep scenario", "RTF (med)", "goal", "met?", "contacts/tick", "frames/run");
  for (const Row& r : rows) {
    std::vector<double> rtf, contacts, frames;
    for (const auto& x : r.runs) {
      rtf.push_back(x.rtf);
      contacts.push_back(x.contacts_per_tick);
      frames.push_back(x.frames);
    }
    const double m = median(rtf);
    std::printf("%-58s %9.1fx %7.0fx %6s %16.1f %12.0f\n", r.name, m, r.goal, m >= r.goal ? "yes" : "NO", median(contacts), median(frames));
  }

  // Real time: the sim_bridge process beside a bare timer loop, same seconds, same host.
  std::printf("\nreal-time mode, %.0f s: sim_bridge --mode realtime beside a bare 1 kHz clock_nanosleep loop\n", realtime_seconds);
  const std::string cmd = std::string(WORKCELL_SIM_BRIDGE) + " --scene " + scene_path("empty_cell") +
                          " --mode realtime --lcm-url 'udpm://239.255.76.67:7699?ttl=0' --duration " + std::to_string(realtime_seconds) + " 2>&1";
  bench::BareTimerResult bare_result;
  std::thread bare([&] { bare_result = bench::bare_timer_loop(realtime_seconds); });
  std::string output;
  if (FILE* p = popen(cmd.c_str(), "r")) {
    char buf[512];
    while (fgets(buf, sizeof buf, p)) output += buf;
    pclose(p);
  }
  bare.join();
  const long bare_cycles = bare_result.cycles, bare_late = bare_result.late;
  long sim_late = -1;
  const auto at = output.find("late ticks ");
  if (at != std::string::npos) sim_late = std::stol(output.substr(at + 11));
  const long cycles = static_cast<long>(realtime_seconds * 1000);
  std::printf("%-30s %10s %12s %10s\n", "loop", "cycles", "late (>1ms)", "late %");
  std::printf("%-30s %10ld %12ld %9.3f%%\n", "bare timer loop", bare_cycles, bare_late, 100.0 * bare_late / bare_cycles);
  std::printf("%-30s %10ld %12ld %9.3f%%\n", "sim_bridge realtime", cycles, sim_late, 100.0 * sim_late / cycles);
  std::printf("goal: sim_bridge late <= bare loop late: %s\n", (sim_late >= 0 && sim_late <= bare_late) ? "yes" : "NO");
  if (sim_late < 0) std::printf("sim_bridge output:\n%s\n", output.c_str());
  return 0;
}

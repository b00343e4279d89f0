// ft_calibrate: the F/T identification routine (thesis 3.3, eqs. 3.15-3.20). With rt_controller
// running, it moves the robot through a set of wrist orientations (JOINT_TARGET commands), lets
// each settle, averages FT_WRENCH there, identifies the payload (weight, centre of mass) and the
// sensor bias by least squares, and writes them to a file rt_controller loads (payload_file).
//
//   ft_calibrate --output FILE [--lcm-url URL] [--settle S] [--average S]
//
// Time follows the DSA_STATUS stamps, so the routine runs as fast as a lockstep emulator allows.
#include <lcm/lcm-cpp.hpp>

#include <cmath>
#include <iostream>
#include <memory>
#include <vector>

#include "payload_identification.hpp"
#include "workcell/core/arguments.hpp"
#include "workcell/controller_command_t.hpp"
#include "workcell/core/command_mac.hpp"
#include "workcell/controller_status_t.hpp"
#include "workcell/core/kinematics.hpp"
#include "workcell/dsa_status_t.hpp"
#include "workcell/lcm_url.hpp"
#include "workcell/wrench_t.hpp"

using namespace workcell;

namespace {

struct Listener {
  controller_status_t status;
  bool have_status = false;
  int64_t utime = 0;
  Eigen::Matrix<double, 6, 1> sum = Eigen::Matrix<double, 6, 1>::Zero();
  int samples = 0;
  bool averaging = false;

  void on_status(const lcm::ReceiveBuffer*, const std::string&, const controller_status_t* s) {
    status = *s;
    have_status = true;
  }
  void on_dsa(const lcm::ReceiveBuffer*, const std::string&, const dsa_status_t* s) { utime = s->utime; }
  void on_wrench(const lcm::ReceiveBuffer*, const std::string&, const wrench_t* w) {
    if (!averaging) return;
    Eigen::Matrix<double, 6, 1> v;
    v << w->force[0], w->force[1], w->force[2], w->torque[0], w->torque[1], w->torque[2];
    sum += v;
    ++samples;
  }
};

}  // namespace

int main(int argc, char** argv) {
  std::string output, url = default_lcm_url();
  double settle = 1.0, average = 0.5;
  std::string key_path;
  Arguments args("ft_calibrate", "F/T identification through a running rt_controller; writes the payload file it loads.");
  args.text("--output", &output, "the payload file to write (required)");
  args.text("--lcm-url", &url, std::string("default $LCM_DEFAULT_URL if set, else ") + kDefaultLcmUrl);
  args.number("--settle", &settle, 0.0, 60.0, "seconds (DSA_STATUS time) to let each pose settle (default 1)");
  args.number("--average", &average, 0.001, 60.0, "seconds of FT_WRENCH averaged per pose (default 0.5)");
  args.text("--command-key", &key_path, "the cell's command key, when rt_controller has one: commands are signed with it");
  if (auto code = args.parse(argc, argv)) return *code;
  std::unique_ptr<core::CommandMac> mac;
  try {
    if (!key_path.empty()) mac = std::make_unique<core::CommandMac>(core::read_command_key(key_path));
  } catch (const std::exception& e) {
    std::cerr << "ft_calibrate: " << e.what() << "\n";
    return 1;
  }
  std::vector<uint8_t> scratch;
  if (output.empty()) {
    std::cerr << "ft_calibrate: --output is required\n";
    return 2;
  }
  const core::RobotModel model = core::load_default_robot_model();
  core::RobotData data(model);
  const int sensor = model.frame_id("ft_sensor");
  lcm::LCM lcm(url);
  Listener l;
  lcm.subscribe("CONTROLLER_STATUS", &Listener::on_status, &l);
  lcm.subscribe("DSA_STATUS", &Listener::on_dsa, &l);
  lcm.subscribe("FT_WRENCH", &Listener::on_wrench, &l);
  auto wait_until = [&](auto predicate, double wall_timeout) {
    for (int k = 0; k < wall_timeout * 100 && !predicate(); ++k) lcm.handleTimeout(10);
    return predicate();
  };
  auto wait_sim = [&](double seconds) {
    const int64_t end = l.utime + static_cast<int64_t>(seconds * 1e6);
    return wait_until([&] { return l.utime >= end; }, 60.0 + 10 * seconds);
  };
  if (!wait_until([&] { return l.have_status && l.status.state != controller_status_t::STATE_STOPPED; }, 30)) {
    std::cerr << "ft_calibrate: no running rt_controller on " << url << "\n";
    return 1;
  }
  // The arm in front of the robot, the wrist through orientations that excite every axis of (3.16)
  // and (3.20): the tool pointing down, forward, sideways and up, rolled.
  const std::vector<std::vector<double>> wrists = {
      {0.0, -1.57, 0.0}, {0.0, 0.0, 0.0},    {0.0, 1.2, 0.0},   {1.57, -0.8, 0.0}, {-1.57, -0.8, 1.0},
      {0.0, -0.5, 1.57}, {0.8, 0.6, -1.57},  {-0.8, 0.9, 3.0},  {2.5, -1.0, 0.5},  {0.0, -1.2, -2.0}};
  std::vector<Eigen::Matrix3d> rotations;
  std::vector<Eigen::Matrix<double, 6, 1>> wrenches;
  int64_t seq = 1000;
  for (const auto& w : wrists) {
    controller_command_t c{};
    c.seq = ++seq;
    c.session = l.status.session;  // the running controller's: it refuses any other
    c.mode = controller_command_t::MODE_JOINT_TARGET;
    c.speed_scale = 1.0;
    c.num_joints = 6;
    c.joint_target = {0.0, 0.3, -0.3, w[0], w[1], w[2]};
    if (mac) mac->sign(c, scratch);
    lcm.publish("CONTROLLER_COMMAND", &c);
    if (!wait_until([&] { return l.status.command_seq == c.seq && l.status.state == controller_status_t::STATE_DONE; }, 60)) {
      std::cerr << "ft_calibrate: the robot did not reach pose " << rotations.size() + 1 << ": " << l.status.rejection << "\n";
      return 1;
    }
    wait_sim(settle);
    l.sum.setZero();
    l.samples = 0;
    l.averaging = true;
    wait_sim(average);
    l.averaging = false;
    if (l.samples == 0) {
      std::cerr << "ft_calibrate: no FT_WRENCH received\n";
      return 1;
    }
    Eigen::VectorXd q = Eigen::Map<const Eigen::VectorXd>(l.status.joint_position.data(), 6);
    core::forward_kinematics(model, data, q);
    rotations.push_back(core::frame_pose(model, data, sensor).linear());
    wrenches.push_back(l.sum / l.samples);
  }
  try {
    const rt::PayloadEstimate est = rt::identify_payload(rotations, wrenches);
    rt::save_payload(output, est);
    std::cout << "ft_calibrate: " << est.poses << " poses: mass " << est.mass << " kg, centre of mass (" << est.com.transpose()
              << ") m, force bias (" << est.force_bias.transpose() << ") N, torque bias (" << est.torque_bias.transpose()
              << ") N m; residual rms " << est.force_residual_rms << " N, " << est.torque_residual_rms << " N m -> " << output
              << "\n";
  } catch (const std::exception& e) {
    std::cerr << "ft_calibrate: " << e.what() << "\n";
    return 1;
  }
  return 0;
}

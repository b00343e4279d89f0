// rt_controller: the 1 kHz controller on LCM. Its cycle is driven by each DSA_STATUS (as a real
// controller is clocked by its fieldbus): decode, step, publish the DSA_COMMAND at once, and every
// 10th cycle the CONTROLLER_STATUS. Commands, F/T readings and obstacles are decoded on arrival
// and kept as the latest; undecodable packets are counted, never fatal.
#include <lcm/lcm-cpp.hpp>
#include <sched.h>
#include <sys/mman.h>

#include <atomic>
#include <chrono>
#include <csignal>
#include <cstring>
#include <iostream>
#include <map>

#include "controller.hpp"
#include "workcell/lcm_url.hpp"
#include "workcell/packet_decoder.hpp"
#include "workcell/core/model.hpp"

using namespace workcell;
using namespace workcell::rt;

namespace {

std::atomic<bool> g_stop{false};
void on_signal(int) { g_stop = true; }

int64_t wall_utime() {
  return std::chrono::duration_cast<std::chrono::microseconds>(std::chrono::system_clock::now().time_since_epoch()).count();
}

void usage(std::ostream& out) {
  out << "usage: rt_controller [--config FILE] [--lcm-url URL] [--status-every N]\n"
         "The 1 kHz controller: answers each DSA_STATUS with a DSA_COMMAND; takes CONTROLLER_COMMAND,\n"
         "FT_WRENCH, OBSTACLES and SKILL_MODEL; publishes CONTROLLER_STATUS every N cycles (default 10).\n"
         "  --config   default rt_controller/config/controller.yaml of the source tree\n"
         "  --lcm-url  default $LCM_DEFAULT_URL if set, else "
      << kDefaultLcmUrl << "\n";
}

class Node {
 public:
  Node(lcm::LCM& lcm, Controller& controller, int status_every) : lcm_(lcm), controller_(controller), status_every_(status_every) {
    lcm.subscribe("DSA_STATUS", &Node::on_status, this);
    lcm.subscribe("CONTROLLER_COMMAND", &Node::on_command, this);
    lcm.subscribe("FT_WRENCH", &Node::on_wrench, this);
    lcm.subscribe("OBSTACLES", &Node::on_obstacles, this);
    lcm.subscribe("SKILL_MODEL", &Node::on_skill_model, this);
  }

  PacketDecoder packets{"rt_controller"};

 private:
  template <class Msg>
  bool decode(const lcm::ReceiveBuffer* rbuf, const std::string& channel, Msg& msg, size_t max_size) {
    return packets.decode(rbuf, channel, msg, max_size);
  }

  void on_status(const lcm::ReceiveBuffer* rbuf, const std::string& channel) {
    if (!decode(rbuf, channel, status_, 4096)) return;
    controller_.step(status_, command_);
    lcm_.publish("DSA_COMMAND", &command_);
    // From the packet's arrival (LCM's receive thread stamps it on its wall clock), so that a
    // status waiting behind other work on this thread counts.
    controller_.record_latency(static_cast<double>(wall_utime() - rbuf->recv_utime));
    if (++cycle_ % status_every_ == 0) {
      controller_.fill_status(controller_status_);
      lcm_.publish("CONTROLLER_STATUS", &controller_status_);
    }
  }
  void on_command(const lcm::ReceiveBuffer* rbuf, const std::string& channel) {
    controller_command_t c;
    if (!decode(rbuf, channel, c, 4 << 20)) return;
    if (!controller_.submit(c)) {  // the reason goes on CONTROLLER_STATUS; publish it right away
      controller_.fill_status(controller_status_);
      lcm_.publish("CONTROLLER_STATUS", &controller_status_);
    }
  }
  void on_wrench(const lcm::ReceiveBuffer* rbuf, const std::string& channel) {
    if (decode(rbuf, channel, wrench_, 512)) controller_.set_wrench(wrench_);
  }
  void on_obstacles(const lcm::ReceiveBuffer* rbuf, const std::string& channel) {
    obstacle_list_t list;
    if (decode(rbuf, channel, list, 1 << 20)) controller_.set_obstacles(list);
  }

  void on_skill_model(const lcm::ReceiveBuffer* rbuf, const std::string& channel) {
    skill_model_t m;
    if (decode(rbuf, channel, m, 1 << 20) && !controller_.set_skill_model(m)) {
      controller_.fill_status(controller_status_);
      lcm_.publish("CONTROLLER_STATUS", &controller_status_);
    }
  }

  lcm::LCM& lcm_;
  Controller& controller_;
  int status_every_;
  int64_t cycle_ = 0;
  dsa_status_t status_;
  dsa_command_t command_;
  wrench_t wrench_;
  controller_status_t controller_status_;
};

}  // namespace

int main(int argc, char** argv) {
  std::string config_path = std::string(WORKCELL_RT_CONFIG_DIR) + "/controller.yaml";
  std::string url = default_lcm_url();
  int status_every = 10;
  for (int i = 1; i < argc; ++i) {
    const std::string a = argv[i];
    if ((a == "--config" || a == "--lcm-url" || a == "--status-every") && i + 1 < argc) {
      const std::string v = argv[++i];
      if (a == "--config") config_path = v;
      else if (a == "--lcm-url") url = v;
      else status_every = std::max(1, std::atoi(v.c_str()));
    } else if (a == "-h" || a == "--help") {
      usage(std::cout);
      return 0;
    } else {
      std::cerr << "rt_controller: unknown argument '" << a << "'\n";
      usage(std::cerr);
      return 2;
    }
  }
  std::unique_ptr<core::RobotModel> model;
  std::unique_ptr<Controller> controller;
  try {
    model = std::make_unique<core::RobotModel>(core::load_default_robot_model());
    controller = std::make_unique<Controller>(*model, load_controller_config(config_path, *model));
  } catch (const std::exception& e) {
    std::cerr << "rt_controller: " << e.what() << "\n";
    return 1;
  }
  lcm::LCM lcm(url);
  if (!lcm.good()) {
    std::cerr << "rt_controller: cannot open LCM at " << url << "\n";
    return 1;
  }
  sched_param p{};
  p.sched_priority = 80;
  if (sched_setscheduler(0, SCHED_FIFO, &p) != 0) {
    std::cerr << "rt_controller: warning: SCHED_FIFO refused (" << std::strerror(errno) << "); normal priority\n";
  }
  if (mlockall(MCL_CURRENT | MCL_FUTURE) != 0) std::cerr << "rt_controller: warning: mlockall refused\n";
  std::signal(SIGINT, on_signal);
  std::signal(SIGTERM, on_signal);
  Node node(lcm, *controller, status_every);
  std::cerr << "rt_controller: waiting for DSA_STATUS on " << url << "\n";
  while (!g_stop) lcm.handleTimeout(100);
  const auto& c = controller->compute_time();
  const auto& l = controller->latency();
  const auto& cpu = controller->compute_cpu_time();
  std::cerr << "rt_controller: " << c.count() << " cycles; compute us p50 " << c.percentile(0.5) << " p99 " << c.percentile(0.99)
            << " p99.9 " << c.percentile(0.999) << " max " << c.max() << "; status-to-command us p50 " << l.percentile(0.5)
            << " p99 " << l.percentile(0.99) << " p99.9 " << l.percentile(0.999) << " max " << l.max()
            << "; compute as thread CPU time us p50 " << cpu.percentile(0.5) << " p99 " << cpu.percentile(0.99) << " p99.9 "
            << cpu.percentile(0.999) << " max " << cpu.max() << "\n";
  node.packets.report(std::cerr);
  return 0;
}

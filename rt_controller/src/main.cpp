// rt_controller: the 1 kHz controller on LCM, on three threads. The cycle's thread is driven by each
// DSA_STATUS (as a real controller is clocked by its fieldbus): decode, step, publish the
// DSA_COMMAND at once, and every 10th cycle the CONTROLLER_STATUS; the F/T reading, small and
// periodic, arrives there too. The receive thread, with its own LCM instance at normal priority,
// decodes commands, obstacle lists and skill models (up to MiBs) and prepares them (Controller's
// receive side), so that none of that work sits between two cycles. The stream's thread, at a
// real-time priority below the cycle's, takes TELEOP_TARGET (checks, a target pose's IK), so that
// a target does not wait behind a large command. Undecodable packets are
// counted, never fatal. With --command-key, CONTROLLER_COMMAND must carry the key's HMAC (checked
// here, on the receive thread), and so must TELEOP_TARGET; every DSA_COMMAND is signed with it
// (core/command_mac.hpp).
#include <lcm/lcm-cpp.hpp>
#include <pthread.h>
#include <sched.h>
#include <sys/mman.h>

#include <algorithm>
#include <atomic>
#include <chrono>
#include <csignal>
#include <cstring>
#include <iostream>
#include <map>
#include <thread>

#include "controller.hpp"
#include "workcell/core/arguments.hpp"
#include "workcell/core/command_mac.hpp"
#include "workcell/lcm_url.hpp"
#include "workcell/packet_decoder.hpp"
#include "workcell/robot_channels.hpp"
#include "workcell/core/model.hpp"

using namespace workcell;
using namespace workcell::rt;

namespace {

std::atomic<bool> g_stop{false};
void on_signal(int) { g_stop = true; }

int64_t wall_utime() {
  return std::chrono::duration_cast<std::chrono::microseconds>(std::chrono::system_clock::now().time_since_epoch()).count();
}
int64_t steady_ns() {
  return std::chrono::duration_cast<std::chrono::nanoseconds>(std::chrono::steady_clock::now().time_since_epoch()).count();
}

// The cycle's thread: DSA_STATUS and FT_WRENCH.
class CycleNode {
 public:
  CycleNode(lcm::LCM& lcm, const RobotChannels& channels, Controller& controller, int status_every, std::atomic<bool>& status_now,
            const core::CommandMac* mac)
      : lcm_(lcm), channels_(channels), controller_(controller), status_every_(status_every), status_now_(status_now), mac_(mac) {
    mac_scratch_.reserve(4096);  // a DSA_COMMAND is ~250 bytes: signing never allocates after the first
    lcm.subscribe(channels_.dsa_status, &CycleNode::on_status, this);
    lcm.subscribe(channels_.ft_wrench, &CycleNode::on_wrench, this);
  }

  PacketDecoder packets{"rt_controller"};

 private:
  void on_status(const lcm::ReceiveBuffer* rbuf, const std::string& channel) {
    if (!packets.decode(rbuf, channel, status_, 4096)) return controller_.undecodable_on_cycle();
    // A duplicated or replayed status has no answer: the amplifier's tick it repeats was answered.
    if (!controller_.step(status_, command_)) return;
    // The generated message types leave their numbers uninitialised: an unsigned command says so.
    if (mac_) mac_->sign(command_, mac_scratch_); else command_.mac_length = 0;
    lcm_.publish(channels_.dsa_command, &command_);
    controller_.command_published(steady_ns());
    // From the packet's arrival (LCM's receive thread stamps it on its wall clock), so that a
    // status waiting behind other work on this thread counts.
    controller_.record_latency(static_cast<double>(wall_utime() - rbuf->recv_utime));
    // A refused command's reason goes out with the next cycle rather than waiting for the 10th.
    if (++cycle_ % status_every_ == 0 || status_now_.exchange(false, std::memory_order_relaxed)) {
      controller_.fill_status(controller_status_);
      lcm_.publish(channels_.controller_status, &controller_status_);
    }
  }
  void on_wrench(const lcm::ReceiveBuffer* rbuf, const std::string& channel) {
    if (packets.decode(rbuf, channel, wrench_, 512))
      controller_.set_wrench(wrench_);
    else
      controller_.undecodable_on_cycle();
  }

  lcm::LCM& lcm_;
  const RobotChannels& channels_;
  Controller& controller_;
  int status_every_;
  std::atomic<bool>& status_now_;
  const core::CommandMac* mac_;
  std::vector<uint8_t> mac_scratch_;
  int64_t cycle_ = 0;
  dsa_status_t status_{};
  dsa_command_t command_{};
  wrench_t wrench_{};
  controller_status_t controller_status_{};
};

// The receive thread: CONTROLLER_COMMAND, OBSTACLES, SKILL_MODEL, FRAMES and the other arm's
// CONTROLLER_STATUS, decoded and prepared off the cycle.
class ReceiveNode {
 public:
  ReceiveNode(lcm::LCM& lcm, const RobotChannels& channels, const std::string& other_status, Controller& controller,
              std::atomic<bool>& status_now, const core::CommandMac* mac)
      : controller_(controller), status_now_(status_now), mac_(mac) {
    lcm.subscribe(channels.controller_command, &ReceiveNode::on_command, this);
    lcm.subscribe("OBSTACLES", &ReceiveNode::on_obstacles, this);
    lcm.subscribe("SKILL_MODEL", &ReceiveNode::on_skill_model, this);
    lcm.subscribe("FRAMES", &ReceiveNode::on_frames, this);
    if (!other_status.empty()) lcm.subscribe(other_status, &ReceiveNode::on_other_arm, this);
  }

  PacketDecoder packets{"rt_controller"};

 private:
  void on_command(const lcm::ReceiveBuffer* rbuf, const std::string& channel) {
    if (!decode(rbuf, channel, command_, 4 << 20)) return;
    if (mac_ && command_.mac_length == 0) {
      controller_.refuse(command_.seq, "unsigned command: this controller takes only commands signed with the cell's command key");
      status_now_ = true;
    } else if (mac_ && !mac_->verify(command_, mac_scratch_)) {
      controller_.refuse(command_.seq, "bad signature: the command's HMAC-SHA256 does not match the cell's command key");
      status_now_ = true;
    } else if (!controller_.submit(command_)) {
      status_now_ = true;
    }
  }
  void on_obstacles(const lcm::ReceiveBuffer* rbuf, const std::string& channel) {
    if (decode(rbuf, channel, obstacles_, 1 << 20)) controller_.set_obstacles(obstacles_);
  }
  void on_skill_model(const lcm::ReceiveBuffer* rbuf, const std::string& channel) {
    if (decode(rbuf, channel, skill_, 1 << 20) && !controller_.set_skill_model(skill_)) status_now_ = true;
  }
  void on_frames(const lcm::ReceiveBuffer* rbuf, const std::string& channel) {
    if (decode(rbuf, channel, frames_, 1 << 20)) controller_.set_frames(frames_);
  }
  void on_other_arm(const lcm::ReceiveBuffer* rbuf, const std::string& channel) {
    if (decode(rbuf, channel, other_status_, 64 << 10)) controller_.set_other_arm_status(other_status_);
  }
  // An undecodable packet is said on CONTROLLER_STATUS (at once) as well as counted on stderr: a
  // sender whose command never decodes learns it there.
  template <class Msg>
  bool decode(const lcm::ReceiveBuffer* rbuf, const std::string& channel, Msg& msg, size_t max_size) {
    if (packets.decode(rbuf, channel, msg, max_size)) return true;
    controller_.undecodable(channel.c_str(), rbuf->data_size);
    status_now_ = true;
    return false;
  }

  Controller& controller_;
  std::atomic<bool>& status_now_;
  const core::CommandMac* mac_;
  std::vector<uint8_t> mac_scratch_;
  controller_command_t command_{};
  obstacle_list_t obstacles_{};
  skill_model_t skill_{};
  frame_list_t frames_{};
  controller_status_t other_status_{};
};

// The stream's thread: TELEOP_TARGET alone, on its own LCM instance, at a real-time priority
// below the cycle's (when permitted). A target's work is small and bounded (64 KiB, a MAC, at
// most 26 IK solves) and its latency is a figure of the interface: it must not wait behind a
// trajectory of thousands of knots being prepared, nor behind the host's other work.
class StreamNode {
 public:
  StreamNode(lcm::LCM& lcm, const RobotChannels& channels, Controller& controller, std::atomic<bool>& status_now,
             const core::CommandMac* mac)
      : controller_(controller), status_now_(status_now), mac_(mac) {
    lcm.subscribe(channels.teleop_target, &StreamNode::on_target, this);
  }

  PacketDecoder packets{"rt_controller"};

 private:
  void on_target(const lcm::ReceiveBuffer* rbuf, const std::string& channel) {
    // The arrival on the steady clock: LCM stamps the packet on the wall clock when its own thread
    // receives it, so the time the packet waited for this thread counts in the stream's latency.
    const int64_t received_ns = steady_ns() - 1000 * std::max<int64_t>(0, wall_utime() - rbuf->recv_utime);
    if (!packets.decode(rbuf, channel, target_, 64 << 10)) {
      controller_.undecodable_stream(rbuf->data_size);
      status_now_ = true;
      return;
    }
    if (mac_ && target_.mac_length == 0) {
      controller_.refuse_stream(target_.seq, "unsigned target: this controller takes only targets signed with the cell's command key");
      status_now_ = true;
    } else if (mac_ && !mac_->verify(target_, mac_scratch_)) {
      controller_.refuse_stream(target_.seq, "bad signature: the target's HMAC-SHA256 does not match the cell's command key");
      status_now_ = true;
    } else if (!controller_.submit_stream(target_, received_ns)) {
      status_now_ = true;
    }
  }

  Controller& controller_;
  std::atomic<bool>& status_now_;
  const core::CommandMac* mac_;
  std::vector<uint8_t> mac_scratch_;
  teleop_target_t target_{};
};

}  // namespace

int main(int argc, char** argv) {
  std::string config_path = std::string(WORKCELL_RT_CONFIG_DIR) + "/controller.yaml";
  std::string url = default_lcm_url();
  int status_every = 10;
  std::string key_path, prefix, other_prefix;
  Arguments args("rt_controller",
                 "The 1 kHz controller: answers each DSA_STATUS with a DSA_COMMAND; takes CONTROLLER_COMMAND,\n"
                 "TELEOP_TARGET, FT_WRENCH, OBSTACLES and SKILL_MODEL; publishes CONTROLLER_STATUS every N cycles.");
  args.text("--config", &config_path, "controller configuration (default rt_controller/config/controller.yaml of the source tree)");
  args.text("--lcm-url", &url, std::string("default $LCM_DEFAULT_URL if set, else ") + kDefaultLcmUrl);
  args.integer("--status-every", &status_every, 1, 1000, "publish CONTROLLER_STATUS every N cycles (default 10)");
  args.text("--command-key", &key_path,
            "the cell's command key (32+ bytes, mode 0600/0400, this user's): CONTROLLER_COMMAND must carry its\n"
            "HMAC-SHA256 and every DSA_COMMAND is signed with it (default none: docs/safety.md)");
  args.text("--prefix", &prefix,
            "this robot's channel prefix in a cell of several (LEFT_: LEFT_DSA_STATUS, LEFT_CONTROLLER_COMMAND, ...; its base\n"
            "frame left_base_link); default none, the plain names");
  args.text("--other-arm", &other_prefix,
            "the prefix of the arm sharing the workspace (RIGHT_): its RIGHT_CONTROLLER_STATUS, placed by FRAMES, joins\n"
            "the collision filter's obstacles; default none");
  if (auto code = args.parse(argc, argv)) return *code;
  std::unique_ptr<RobotChannels> channels, other;
  try {
    channels = std::make_unique<RobotChannels>(prefix);
    if (!other_prefix.empty()) other = std::make_unique<RobotChannels>(other_prefix);
  } catch (const std::invalid_argument& e) {
    std::cerr << "rt_controller: " << e.what() << "\n";
    return 2;
  }
  if (other && other->prefix == channels->prefix) {
    std::cerr << "rt_controller: --other-arm names this arm itself (" << prefix << ")\n";
    return 2;
  }
  std::unique_ptr<core::RobotModel> model;
  std::unique_ptr<Controller> controller;
  std::unique_ptr<core::CommandMac> mac;
  try {
    if (!key_path.empty()) mac = std::make_unique<core::CommandMac>(core::read_command_key(key_path));
    model = std::make_unique<core::RobotModel>(core::load_default_robot_model());
    controller = std::make_unique<Controller>(*model, load_controller_config(config_path, *model));
    controller->set_base_frame(channels->frame("base_link"));
    if (other) {
      controller->watch_other_arm(std::make_unique<OtherArm>(*model, channels->frame("base_link"), other->frame("base_link"),
                                                             other->controller_status));
    }
  } catch (const std::exception& e) {
    std::cerr << "rt_controller: " << e.what() << "\n";
    return 1;
  }
  // The receive side first: the thread's creation under mlockall takes a while, and the cycle's
  // LCM instance, once open, queues statuses that would be answered late.
  lcm::LCM receive_lcm(url);
  if (!receive_lcm.good()) {
    std::cerr << "rt_controller: cannot open LCM at " << url << "\n";
    return 1;
  }
  if (mlockall(MCL_CURRENT | MCL_FUTURE) != 0) std::cerr << "rt_controller: warning: mlockall refused\n";
  std::signal(SIGINT, on_signal);
  std::signal(SIGTERM, on_signal);
  std::atomic<bool> status_now{false};
  ReceiveNode receive(receive_lcm, *channels, other ? other->controller_status : std::string(), *controller, status_now, mac.get());
  // Started before this thread takes SCHED_FIFO, so that it keeps the normal policy.
  std::thread receiver([&] {
    while (!g_stop) receive_lcm.handleTimeout(100);
  });
  // The stream's thread takes SCHED_FIFO 70 itself and only then opens its LCM instance, whose
  // own receive thread (it stamps each packet's arrival) inherits the policy.
  std::atomic<bool> stream_ready{false}, stream_failed{false};
  std::unique_ptr<StreamNode> stream_node;
  std::thread streamer([&] {
    sched_param sp{};
    sp.sched_priority = 70;
    if (const int error = pthread_setschedparam(pthread_self(), SCHED_FIFO, &sp))
      std::cerr << "rt_controller: warning: SCHED_FIFO refused for the stream's thread (" << std::strerror(error) << ")\n";
    lcm::LCM stream_lcm(url);
    if (!stream_lcm.good()) {
      std::cerr << "rt_controller: cannot open LCM at " << url << " for TELEOP_TARGET\n";
      stream_failed = true;
      stream_ready = true;
      return;
    }
    stream_node = std::make_unique<StreamNode>(stream_lcm, *channels, *controller, status_now, mac.get());
    stream_ready = true;
    while (!g_stop) stream_lcm.handleTimeout(100);
  });
  while (!stream_ready) std::this_thread::sleep_for(std::chrono::milliseconds(1));
  if (stream_failed) {
    g_stop = true;
    receiver.join();
    streamer.join();
    return 1;
  }
  // SCHED_FIFO before the cycle's LCM instance subscribes: LCM's own receive thread, which
  // wakes the cycle, is created then and inherits the policy (the receive side's keeps the normal one).
  sched_param p{};
  p.sched_priority = 80;
  if (const int error = pthread_setschedparam(pthread_self(), SCHED_FIFO, &p)) {
    std::cerr << "rt_controller: warning: SCHED_FIFO refused (" << std::strerror(error) << "); normal priority\n";
  }
  lcm::LCM lcm(url);
  if (!lcm.good()) {
    std::cerr << "rt_controller: cannot open LCM at " << url << "\n";
    g_stop = true;
    receiver.join();
    streamer.join();
    return 1;
  }
  CycleNode cycle(lcm, *channels, *controller, status_every, status_now, mac.get());
  std::cerr << "rt_controller: waiting for " << channels->dsa_status << " on " << url << "\n";
  while (!g_stop) lcm.handleTimeout(100);
  receiver.join();
  streamer.join();
  const auto& c = controller->compute_time();
  const auto& l = controller->latency();
  const auto& cpu = controller->compute_cpu_time();
  const auto& st = controller->stream_latency();
  std::cerr << "rt_controller: " << c.count() << " cycles; compute us p50 " << c.percentile(0.5) << " p99 " << c.percentile(0.99)
            << " p99.9 " << c.percentile(0.999) << " max " << c.max() << "; status-to-command us p50 " << l.percentile(0.5)
            << " p99 " << l.percentile(0.99) << " p99.9 " << l.percentile(0.999) << " max " << l.max()
            << "; compute as thread CPU time us p50 " << cpu.percentile(0.5) << " p99 " << cpu.percentile(0.99) << " p99.9 "
            << cpu.percentile(0.999) << " max " << cpu.max() << "; stream target-to-command us (" << st.count() << ") p50 "
            << st.percentile(0.5) << " p99 " << st.percentile(0.99) << " max " << st.max() << "\n";
  cycle.packets.report(std::cerr);
  receive.packets.report(std::cerr);
  stream_node->packets.report(std::cerr);
  return 0;
}

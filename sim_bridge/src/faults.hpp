// Fault injection for the emulated cell (sim_bridge --faults FILE, docs/faults.md): a lossy bus per
// channel (loss, bursts, delay, duplication, reordering) and scheduled sensor faults (F/T bias step,
// noise burst and saturation; encoder count jump and freeze; camera frame drops). Everything is
// seeded and counted on servo cycles, so the same seed and file give the same faults in lockstep.
// Transport-free like the emulator: a LossyLink passes byte strings to a callback, main.cpp puts
// them on LCM.
#pragma once

#include <Eigen/Core>

#include <array>
#include <algorithm>
#include <cstdint>
#include <iosfwd>
#include <optional>
#include <random>
#include <string>
#include <vector>

namespace workcell::sim {

// ---- The plan, as the fault file gives it ----

// One channel's link: what happens to each message that crosses it (received by sim_bridge for
// the command channels, published by it for the others).
struct BusFault {
  std::string channel;
  double loss = 0.0;       // probability that a message is lost
  double duplicate = 0.0;  // probability that a message goes out twice (the copy right after it)
  double reorder = 0.0;    // probability that a message is held and goes out after the next one
  int delay = 0;           // servo cycles every message is held before it goes out
  struct Burst {
    int64_t at = 0;  // servo cycle from which ...
    int count = 0;   // ... this many consecutive messages are lost
  };
  std::vector<Burst> bursts;
};

struct FtFault {
  enum class Kind { kBiasStep, kNoiseBurst, kSaturation } kind = Kind::kBiasStep;
  int64_t at = 0;             // servo cycle it begins
  int64_t cycles = 0;         // how long (noise burst, saturation); a bias step stays
  std::array<double, 6> bias{};  // bias step: N, N·m added to Fx..Tz
  double force_sigma = 0.0, torque_sigma = 0.0;  // noise burst: extra white noise, N and N·m
  std::array<bool, 6> axes{};  // saturation: the gauge axes at their range limit
};

struct EncoderFault {
  enum class Kind { kJump, kFreeze } kind = Kind::kJump;
  int64_t at = 0;      // servo cycle
  int64_t cycles = 1;  // jump: one cycle; freeze: how long
  int axis = -1;       // 0-based motor; -1 = every axis (freeze only)
  int64_t counts = 0;  // jump: added to the encoder counts for that one cycle
};

struct CameraDrop {
  int64_t at = 0, cycles = 0;
  std::string camera;  // "" = every camera
};

struct FaultPlan {
  std::string file;             // where it came from, for messages
  std::optional<uint32_t> seed;  // else sim_bridge's --seed
  std::vector<BusFault> bus;
  std::vector<FtFault> ft;
  std::vector<EncoderFault> encoder;
  std::vector<CameraDrop> cameras;

  bool empty() const { return bus.empty() && ft.empty() && encoder.empty() && cameras.empty(); }
  const BusFault* channel(const std::string& name) const;
};

// What the file may name: the channels sim_bridge receives or publishes in this scene, the
// scene's cameras, and the number of motors.
struct FaultTargets {
  std::vector<std::string> channels;
  std::vector<std::string> cameras;
  int num_axes = 6;
};

// Reads a fault file through workcell::config (strict: an unknown key, a channel or camera this
// cell does not have, a value out of range each throw ConfigError "file:line: field 'x': what").
FaultPlan load_fault_plan(const std::string& path, const FaultTargets& targets);
FaultPlan parse_fault_plan(const std::string& text, const std::string& name, const FaultTargets& targets);

// One line per fault, for sim_bridge's start-up output.
void describe(const FaultPlan& plan, std::ostream& out);

// ---- The lossy link of one channel ----

// Messages go in with the servo cycle they enter at and a tag (DSA_STATUS: its seq), and come out
// through `send(data, size, tag)` now or on a later cycle's release(). Per message, in this order:
// a burst or the loss draw drops it; the duplicate draw sends it twice; after `delay` cycles the
// reorder draw may hold it until the next message of the link has gone out. Three uniform draws per
// message whatever happens, so one fault's decision never shifts another's.
//
// Buffers are reused: after the first messages of each size, passing one allocates nothing.
class LossyLink {
 public:
  LossyLink(BusFault fault, uint32_t seed);

  template <class Send>
  void pass(const uint8_t* data, int size, int64_t cycle, int64_t tag, Send&& send);
  // Sends the messages whose delay has elapsed by `cycle`.
  template <class Send>
  void release(int64_t cycle, Send&& send);

  struct Counts {
    int64_t messages = 0;      // that entered the link
    int64_t lost_random = 0, lost_burst = 0, duplicated = 0, delayed = 0, reordered = 0;
    // the most messages lost in a row: a watchdog that trips although no run of lost commands
    // exceeded its count tripped falsely
    int64_t longest_loss_run = 0;
    int64_t lost() const { return lost_random + lost_burst; }
  };
  const Counts& counts() const { return counts_; }
  const BusFault& fault() const { return fault_; }
  // Messages inside the link (delayed or held) that have not gone out.
  int in_flight() const { return count_ + (held_ ? 1 : 0); }
  // "sim_bridge: bus faults on CHANNEL (direction): N messages, ..."; direction "received"/"published".
  void report(std::ostream& out, const std::string& direction) const;

 private:
  struct Entry {
    std::vector<uint8_t> bytes;
    int size = 0;
    int64_t due = 0, tag = 0;
    bool reorder = false;
  };
  void push(const uint8_t* data, int size, int64_t due, int64_t tag, bool reorder);
  template <class Send>
  void out(const uint8_t* data, int size, int64_t tag, bool reorder, Send& send);

  BusFault fault_;
  std::mt19937_64 rng_;
  std::uniform_real_distribution<double> uniform_{0.0, 1.0};
  std::vector<Entry> ring_;  // FIFO of delayed messages (the delay is the same for all: due never decreases)
  int head_ = 0, count_ = 0;
  Entry held_entry_;  // the message a reorder holds back
  bool held_ = false;
  size_t burst_ = 0;        // the burst now or next
  int64_t loss_run_ = 0;    // messages lost in a row up to now
  int burst_lost_ = 0;      // messages lost in it so far
  Counts counts_;
};

// ---- The sensor faults, as the emulator applies them each cycle ----

// What the F/T faults do to one sample.
struct FtDisturbance {
  std::array<double, 6> bias{};
  double force_sigma = 0.0, torque_sigma = 0.0;
  std::array<bool, 6> saturate{};
  bool active = false;
};

class SensorFaults {
 public:
  SensorFaults() = default;
  explicit SensorFaults(const FaultPlan& plan) : ft_(plan.ft), encoder_(plan.encoder), cameras_(plan.cameras) {}

  bool empty() const { return ft_.empty() && encoder_.empty() && cameras_.empty(); }
  // The F/T faults of the sample at `cycle`.
  FtDisturbance ft(int64_t cycle) const;
  // The encoder reading of the motors at `cycle`: `truth` with a jump or a freeze applied into
  // `out` (sized by the caller). `counts_per_rev` gives a count's angle.
  void encoders(int64_t cycle, const Eigen::VectorXd& truth, const std::vector<int>& counts_per_rev, Eigen::VectorXd& out);
  // True when `camera`'s frame at `cycle` is dropped.
  bool frame_dropped(int64_t cycle, const std::string& camera) const;

  struct Counts {
    int64_t ft_biased = 0, ft_noisy = 0, ft_saturated = 0;  // samples
    int64_t encoder_jumps = 0, encoder_frozen = 0;          // cycles
  };
  const Counts& counts() const { return counts_; }
  void count_ft(const FtDisturbance& d);

 private:
  std::vector<FtFault> ft_;
  std::vector<EncoderFault> encoder_;
  std::vector<CameraDrop> cameras_;
  Eigen::VectorXd frozen_;  // the reading a freeze holds, per axis
  std::vector<bool> was_frozen_;
  Counts counts_;
};

// ---- LossyLink's templates ----

template <class Send>
void LossyLink::out(const uint8_t* data, int size, int64_t tag, bool reorder, Send& send) {
  if (reorder && !held_) {
    ++counts_.reordered;
    held_entry_.bytes.assign(data, data + size);  // within the capacity of earlier messages: no allocation
    held_entry_.size = size;
    held_entry_.tag = tag;
    held_ = true;
    return;
  }
  send(data, size, tag);
  if (held_) {
    held_ = false;
    send(held_entry_.bytes.data(), held_entry_.size, held_entry_.tag);
  }
}

template <class Send>
void LossyLink::pass(const uint8_t* data, int size, int64_t cycle, int64_t tag, Send&& send) {
  ++counts_.messages;
  const double u_loss = uniform_(rng_), u_duplicate = uniform_(rng_), u_reorder = uniform_(rng_);
  while (burst_ < fault_.bursts.size() && burst_lost_ >= fault_.bursts[burst_].count) {
    ++burst_;
    burst_lost_ = 0;
  }
  if (burst_ < fault_.bursts.size() && cycle >= fault_.bursts[burst_].at) {
    ++burst_lost_;
    ++counts_.lost_burst;
    counts_.longest_loss_run = std::max(counts_.longest_loss_run, ++loss_run_);
    return;
  }
  if (u_loss < fault_.loss) {
    ++counts_.lost_random;
    counts_.longest_loss_run = std::max(counts_.longest_loss_run, ++loss_run_);
    return;
  }
  loss_run_ = 0;
  const int copies = u_duplicate < fault_.duplicate ? 2 : 1;
  counts_.duplicated += copies - 1;
  const bool reorder = u_reorder < fault_.reorder;
  for (int k = 0; k < copies; ++k) {
    // Only the first copy may be held back: the second then goes out before it.
    if (fault_.delay > 0) {
      ++counts_.delayed;
      push(data, size, cycle + fault_.delay, tag, reorder && k == 0);
    } else {
      out(data, size, tag, reorder && k == 0, send);
    }
  }
}

template <class Send>
void LossyLink::release(int64_t cycle, Send&& send) {
  while (count_ > 0 && ring_[head_].due <= cycle) {
    Entry& e = ring_[head_];
    head_ = (head_ + 1) % static_cast<int>(ring_.size());
    --count_;
    out(e.bytes.data(), e.size, e.tag, e.reorder, send);
  }
}

}  // namespace workcell::sim

#include "faults.hpp"

#include <algorithm>
#include <cmath>
#include <ostream>

#include "workcell/core/config.hpp"

namespace workcell::sim {

namespace {

constexpr double kCycle = 1e-3;  // s, the emulator's servo cycle
constexpr double kLongest = 1e6;  // s of simulated time a fault file may name

int64_t cycles(double seconds) { return static_cast<int64_t>(std::llround(seconds / kCycle)); }

// FNV-1a: a channel's stream of draws depends on its name the same way on every build (std::hash
// may not).
uint64_t name_hash(const std::string& s) {
  uint64_t h = 1469598103934665603ull;
  for (unsigned char c : s) h = (h ^ c) * 1099511628211ull;
  return h;
}

std::string joined(const std::vector<std::string>& names) {
  std::string out;
  for (const auto& n : names) out += (out.empty() ? "" : ", ") + n;
  return out.empty() ? "none" : out;
}

BusFault read_bus(const config::Section& s, const std::string& channel) {
  BusFault f;
  f.channel = channel;
  f.loss = s.number_in("loss", 0.0, 1.0, 0.0);
  f.duplicate = s.number_in("duplicate", 0.0, 1.0, 0.0);
  f.reorder = s.number_in("reorder", 0.0, 1.0, 0.0);
  f.delay = static_cast<int>(s.number_in("delay", 0, 10000, 0));
  if (f.delay != s.number("delay", 0)) s.fail("delay", "a whole number of servo cycles");
  if (s.has("bursts")) {
    for (const config::Section& b : s.sections("bursts")) {
      BusFault::Burst burst;
      burst.at = cycles(b.number_in("at", 0.0, kLongest));
      burst.count = b.integer("count");
      if (burst.count < 1) b.fail("count", "at least 1 message");
      if (!f.bursts.empty() && burst.at < f.bursts.back().at + f.bursts.back().count) {
        b.fail("at", "bursts must be in time order and not overlap the one before");
      }
      b.finish();
      f.bursts.push_back(burst);
    }
  }
  s.finish();
  return f;
}

FtFault read_ft(const config::Section& s) {
  FtFault f;
  const std::string kind = s.choice("kind", {"bias_step", "noise_burst", "saturation"});
  f.at = cycles(s.number_in("at", 0.0, kLongest));
  if (kind == "bias_step") {
    f.kind = FtFault::Kind::kBiasStep;
    const auto force = s.numbers_if("force", 3).value_or(std::vector<double>(3, 0.0));
    const auto torque = s.numbers_if("torque", 3).value_or(std::vector<double>(3, 0.0));
    for (int i = 0; i < 3; ++i) {
      f.bias[i] = force[i];
      f.bias[3 + i] = torque[i];
    }
  } else {
    f.cycles = cycles(s.number_in("duration", kCycle, kLongest));
    if (kind == "noise_burst") {
      f.kind = FtFault::Kind::kNoiseBurst;
      f.force_sigma = s.number_in("force_sigma", 0.0, 1e4, 0.0);
      f.torque_sigma = s.number_in("torque_sigma", 0.0, 1e3, 0.0);
      if (f.force_sigma == 0.0 && f.torque_sigma == 0.0) s.fail("force_sigma", "a noise burst needs force_sigma or torque_sigma > 0");
    } else {
      f.kind = FtFault::Kind::kSaturation;
      static const std::vector<std::string> names{"fx", "fy", "fz", "tx", "ty", "tz"};
      const auto axes = s.has("axes") ? s.texts("axes") : names;
      if (axes.empty()) s.fail("axes", "name at least one of fx, fy, fz, tx, ty, tz");
      for (const auto& a : axes) {
        const auto it = std::find(names.begin(), names.end(), a);
        if (it == names.end()) s.fail("axes", "unknown axis '" + a + "' (fx, fy, fz, tx, ty, tz)");
        f.axes[it - names.begin()] = true;
      }
    }
  }
  s.finish();
  return f;
}

EncoderFault read_encoder(const config::Section& s, int num_axes) {
  EncoderFault f;
  const std::string kind = s.choice("kind", {"jump", "freeze"});
  f.at = cycles(s.number_in("at", 0.0, kLongest));
  const auto axis = [&](bool required) {
    if (!required && !s.has("axis")) return -1;
    const int a = s.integer("axis");
    if (a < 1 || a > num_axes) s.fail("axis", "a motor 1.." + std::to_string(num_axes));
    return a - 1;
  };
  if (kind == "jump") {
    f.kind = EncoderFault::Kind::kJump;
    f.axis = axis(true);
    f.counts = s.integer("counts");
    if (f.counts == 0) s.fail("counts", "a jump of 0 counts is no fault");
    f.cycles = 1;
  } else {
    f.kind = EncoderFault::Kind::kFreeze;
    f.axis = axis(false);
    f.cycles = cycles(s.number_in("duration", kCycle, kLongest));
  }
  s.finish();
  return f;
}

FaultPlan read_plan(const config::Document& doc, const FaultTargets& targets) {
  FaultPlan plan;
  plan.file = doc.path();
  const config::Section root = doc.root();
  if (root.has("seed")) {
    const int seed = root.integer("seed");
    if (seed < 0) root.fail("seed", "0 or more");
    plan.seed = static_cast<uint32_t>(seed);
  }
  if (auto bus = root.section_if("bus")) {
    for (const std::string& channel : bus->keys()) {
      if (std::find(targets.channels.begin(), targets.channels.end(), channel) == targets.channels.end()) {
        bus->fail(channel, "sim_bridge neither receives nor publishes " + channel + " in this scene (its channels: " +
                               joined(targets.channels) + ")");
      }
      plan.bus.push_back(read_bus(bus->section(channel), channel));
    }
    bus->finish();
  }
  if (root.has("ft_sensor")) {
    for (const config::Section& s : root.sections("ft_sensor")) plan.ft.push_back(read_ft(s));
  }
  if (root.has("encoder")) {
    for (const config::Section& s : root.sections("encoder")) plan.encoder.push_back(read_encoder(s, targets.num_axes));
  }
  if (root.has("cameras")) {
    for (const config::Section& s : root.sections("cameras")) {
      CameraDrop d;
      d.at = cycles(s.number_in("at", 0.0, kLongest));
      d.cycles = cycles(s.number_in("duration", kCycle, kLongest));
      d.camera = s.text("camera", "");
      if (!d.camera.empty() && std::find(targets.cameras.begin(), targets.cameras.end(), d.camera) == targets.cameras.end()) {
        s.fail("camera", "the scene has no camera '" + d.camera + "' (its cameras: " + joined(targets.cameras) + ")");
      }
      s.finish();
      plan.cameras.push_back(d);
    }
  }
  root.finish();
  return plan;
}

}  // namespace

const BusFault* FaultPlan::channel(const std::string& name) const {
  for (const BusFault& f : bus)
    if (f.channel == name) return &f;
  return nullptr;
}

FaultPlan load_fault_plan(const std::string& path, const FaultTargets& targets) {
  return read_plan(config::Document(path), targets);
}

FaultPlan parse_fault_plan(const std::string& text, const std::string& name, const FaultTargets& targets) {
  return read_plan(config::Document::from_text(text, name), targets);
}

void describe(const FaultPlan& plan, std::ostream& out) {
  const auto t = [](int64_t cycle) { return cycle * kCycle; };
  for (const BusFault& f : plan.bus) {
    out << "sim_bridge: fault: " << f.channel << ": loss " << f.loss << ", duplicate " << f.duplicate << ", reorder "
        << f.reorder << ", delay " << f.delay << " cycles";
    for (const auto& b : f.bursts) out << ", burst of " << b.count << " at " << t(b.at) << " s";
    out << "\n";
  }
  for (const FtFault& f : plan.ft) {
    out << "sim_bridge: fault: F/T ";
    switch (f.kind) {
      case FtFault::Kind::kBiasStep:
        out << "bias step (" << f.bias[0] << ", " << f.bias[1] << ", " << f.bias[2] << ") N, (" << f.bias[3] << ", "
            << f.bias[4] << ", " << f.bias[5] << ") N·m at " << t(f.at) << " s\n";
        break;
      case FtFault::Kind::kNoiseBurst:
        out << "noise burst sigma " << f.force_sigma << " N, " << f.torque_sigma << " N·m from " << t(f.at) << " s for "
            << t(f.cycles) << " s\n";
        break;
      case FtFault::Kind::kSaturation:
        out << "saturation from " << t(f.at) << " s for " << t(f.cycles) << " s\n";
        break;
    }
  }
  for (const EncoderFault& f : plan.encoder) {
    const std::string axis = f.axis < 0 ? "every motor" : "motor " + std::to_string(f.axis + 1);
    if (f.kind == EncoderFault::Kind::kJump) {
      out << "sim_bridge: fault: encoder of " << axis << " jumps " << f.counts << " counts for one cycle at " << t(f.at) << " s\n";
    } else {
      out << "sim_bridge: fault: encoder of " << axis << " frozen from " << t(f.at) << " s for " << t(f.cycles) << " s\n";
    }
  }
  for (const CameraDrop& d : plan.cameras) {
    out << "sim_bridge: fault: frames of " << (d.camera.empty() ? std::string("every camera") : d.camera) << " dropped from "
        << t(d.at) << " s for " << t(d.cycles) << " s\n";
  }
}

// ---- LossyLink ----

LossyLink::LossyLink(BusFault fault, uint32_t seed) : fault_(std::move(fault)), rng_(seed ^ name_hash(fault_.channel)) {}

void LossyLink::push(const uint8_t* data, int size, int64_t due, int64_t tag, bool reorder) {
  if (count_ == static_cast<int>(ring_.size())) {  // grow (rare: the link's depth is delay x rate)
    std::vector<Entry> bigger(std::max<size_t>(8, 2 * ring_.size()));
    for (int k = 0; k < count_; ++k) bigger[k] = std::move(ring_[(head_ + k) % ring_.size()]);
    ring_ = std::move(bigger);
    head_ = 0;
  }
  Entry& e = ring_[(head_ + count_) % ring_.size()];
  ++count_;
  e.bytes.assign(data, data + size);
  e.size = size;
  e.due = due;
  e.tag = tag;
  e.reorder = reorder;
}

void LossyLink::report(std::ostream& out, const std::string& direction) const {
  out << "sim_bridge: bus faults on " << fault_.channel << " (" << direction << "): " << counts_.messages << " messages, "
      << counts_.lost() << " lost (" << counts_.lost_random << " at random, " << counts_.lost_burst << " in bursts), "
      << counts_.duplicated << " duplicated, " << counts_.delayed << " delayed, " << counts_.reordered << " reordered, "
      << in_flight() << " still in flight; at most " << counts_.longest_loss_run << " lost in a row\n";
}

// ---- SensorFaults ----

FtDisturbance SensorFaults::ft(int64_t cycle) const {
  FtDisturbance d;
  for (const FtFault& f : ft_) {
    if (cycle < f.at) continue;
    if (f.kind == FtFault::Kind::kBiasStep) {
      for (int i = 0; i < 6; ++i) d.bias[i] += f.bias[i];
      d.active = true;
      continue;
    }
    if (cycle >= f.at + f.cycles) continue;
    d.active = true;
    if (f.kind == FtFault::Kind::kNoiseBurst) {
      // Independent bursts add in variance.
      d.force_sigma = std::hypot(d.force_sigma, f.force_sigma);
      d.torque_sigma = std::hypot(d.torque_sigma, f.torque_sigma);
    } else {
      for (int i = 0; i < 6; ++i) d.saturate[i] = d.saturate[i] || f.axes[i];
    }
  }
  return d;
}

void SensorFaults::count_ft(const FtDisturbance& d) {
  if (!d.active) return;
  if (std::any_of(d.bias.begin(), d.bias.end(), [](double b) { return b != 0.0; })) ++counts_.ft_biased;
  if (d.force_sigma > 0 || d.torque_sigma > 0) ++counts_.ft_noisy;
  if (std::any_of(d.saturate.begin(), d.saturate.end(), [](bool s) { return s; })) ++counts_.ft_saturated;
}

void SensorFaults::encoders(int64_t cycle, const Eigen::VectorXd& truth, const std::vector<int>& counts_per_rev,
                            Eigen::VectorXd& out) {
  const int n = static_cast<int>(truth.size());
  out = truth;  // same size every cycle: no allocation after the first
  if (frozen_.size() != n) {
    frozen_ = truth;
    was_frozen_.assign(n, false);
  }
  bool jumped = false, froze = false;
  for (int i = 0; i < n; ++i) {
    bool frozen = false;
    for (const EncoderFault& f : encoder_) {
      if (cycle < f.at || cycle >= f.at + f.cycles || (f.axis >= 0 && f.axis != i)) continue;
      if (f.kind == EncoderFault::Kind::kFreeze) {
        frozen = true;
      } else {
        out[i] += f.counts * 6.283185307179586 / counts_per_rev[i];
        jumped = true;
      }
    }
    if (frozen) {
      if (!was_frozen_[i]) frozen_[i] = truth[i];  // the reading at the first frozen cycle stays
      out[i] = frozen_[i];
      froze = true;
    }
    was_frozen_[i] = frozen;
  }
  counts_.encoder_jumps += jumped;
  counts_.encoder_frozen += froze;
}

bool SensorFaults::frame_dropped(int64_t cycle, const std::string& camera) const {
  for (const CameraDrop& d : cameras_) {
    if (cycle >= d.at && cycle < d.at + d.cycles && (d.camera.empty() || d.camera == camera)) return true;
  }
  return false;
}

}  // namespace workcell::sim

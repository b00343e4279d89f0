// Fault injection: the fault file's strict reader, the lossy link's loss, bursts, delay,
// duplication and reordering (and their determinism), the F/T and encoder faults in the emulator.
#include <gtest/gtest.h>

#include <cmath>
#include <sstream>

#include "emulator.hpp"
#include "faults.hpp"
#include "workcell/core/config.hpp"

using namespace workcell;
using namespace workcell::sim;

namespace {

FaultTargets targets() {
  FaultTargets t;
  t.channels = {"DSA_COMMAND", "DSA_STATUS", "FT_WRENCH", "KINECT_RGB"};
  t.cameras = {"KINECT"};
  return t;
}

FaultPlan parse(const std::string& text) { return parse_fault_plan(text, "faults.yaml", targets()); }

std::string refusal(const std::string& text) {
  try {
    parse(text);
  } catch (const config::ConfigError& e) {
    return e.what();
  }
  return "";
}

// Passes messages 0..count-1 (one per cycle, tag = index, the byte is the index too) and returns
// the tags in the order they came out.
std::vector<int64_t> run(LossyLink& link, int count) {
  std::vector<int64_t> out;
  const auto send = [&](const uint8_t* d, int n, int64_t tag) {
    EXPECT_EQ(n, 1);
    EXPECT_EQ(d[0], static_cast<uint8_t>(tag));
    out.push_back(tag);
  };
  for (int k = 0; k < count; ++k) {
    link.release(k, send);
    const uint8_t byte = static_cast<uint8_t>(k);
    link.pass(&byte, 1, k, k, send);
  }
  for (int k = count; k < count + 10000; ++k) link.release(k, send);
  return out;
}

BusFault channel(double loss = 0, double duplicate = 0, double reorder = 0, int delay = 0) {
  BusFault f;
  f.channel = "DSA_STATUS";
  f.loss = loss;
  f.duplicate = duplicate;
  f.reorder = reorder;
  f.delay = delay;
  return f;
}

}  // namespace

TEST(FaultFile, ReadsEveryKindOfFault) {
  const FaultPlan p = parse(R"(
seed: 7
bus:
  DSA_COMMAND: {loss: 0.05, bursts: [{at: 1.0, count: 20}, {at: 2.0, count: 3}]}
  DSA_STATUS: {duplicate: 0.01, reorder: 0.02, delay: 3}
ft_sensor:
  - {kind: bias_step, at: 0.5, force: [0, 0, 5]}
  - {kind: noise_burst, at: 1.0, duration: 0.25, force_sigma: 2.0}
  - {kind: saturation, at: 2.0, duration: 0.1, axes: [fz, tx]}
encoder:
  - {kind: jump, at: 1.5, axis: 2, counts: 4000}
  - {kind: freeze, at: 3.0, duration: 0.05}
cameras:
  - {at: 1.0, duration: 0.5, camera: KINECT}
  - {at: 4.0, duration: 0.1}
)");
  EXPECT_EQ(p.seed.value(), 7u);
  ASSERT_EQ(p.bus.size(), 2u);
  const BusFault* c = p.channel("DSA_COMMAND");
  ASSERT_TRUE(c);
  EXPECT_DOUBLE_EQ(c->loss, 0.05);
  ASSERT_EQ(c->bursts.size(), 2u);
  EXPECT_EQ(c->bursts[0].at, 1000);
  EXPECT_EQ(c->bursts[0].count, 20);
  EXPECT_EQ(p.channel("DSA_STATUS")->delay, 3);
  ASSERT_EQ(p.ft.size(), 3u);
  EXPECT_EQ(p.ft[0].kind, FtFault::Kind::kBiasStep);
  EXPECT_DOUBLE_EQ(p.ft[0].bias[2], 5.0);
  EXPECT_EQ(p.ft[1].cycles, 250);
  EXPECT_TRUE(p.ft[2].axes[2] && p.ft[2].axes[3] && !p.ft[2].axes[0]);
  ASSERT_EQ(p.encoder.size(), 2u);
  EXPECT_EQ(p.encoder[0].axis, 1);  // 1-based in the file, as in the amplifier's texts
  EXPECT_EQ(p.encoder[1].axis, -1);
  ASSERT_EQ(p.cameras.size(), 2u);
  EXPECT_EQ(p.cameras[1].camera, "");
}

TEST(FaultFile, RefusesWhatItDoesNotKnowWithFileLineAndField) {
  EXPECT_NE(refusal("bus:\n  DSA_COMMAND: {los: 0.05}\n").find("faults.yaml:2: field 'bus.DSA_COMMAND.los'"), std::string::npos)
      << refusal("bus:\n  DSA_COMMAND: {los: 0.05}\n");
  EXPECT_NE(refusal("bus:\n  DSA_COMAND: {loss: 0.05}\n").find("neither receives nor publishes DSA_COMAND"), std::string::npos);
  EXPECT_NE(refusal("bus:\n  DSA_COMMAND: {loss: 1.5}\n").find("bus.DSA_COMMAND.loss"), std::string::npos);
  EXPECT_NE(refusal("bus:\n  DSA_STATUS: {delay: 2.5}\n").find("whole number"), std::string::npos);
  EXPECT_NE(refusal("ft_sensor:\n  - {kind: bias_step, at: 1, duration: 2}\n").find("ft_sensor[0].duration"), std::string::npos);
  EXPECT_NE(refusal("ft_sensor:\n  - {kind: saturation, at: 1, duration: 1, axes: [fw]}\n").find("unknown axis 'fw'"),
            std::string::npos);
  EXPECT_NE(refusal("encoder:\n  - {kind: jump, at: 1, axis: 7, counts: 5}\n").find("a motor 1..6"), std::string::npos);
  EXPECT_NE(refusal("cameras:\n  - {at: 1, duration: 1, camera: TOP}\n").find("no camera 'TOP'"), std::string::npos);
  EXPECT_NE(refusal("wind: 3\n").find("field 'wind'"), std::string::npos);
  EXPECT_NE(refusal("bus:\n  DSA_COMMAND: {bursts: [{at: 2, count: 5}, {at: 1, count: 5}]}\n").find("time order"), std::string::npos);
}

TEST(LossyLink, LosesTheConfiguredFractionAndBurstsExactly) {
  BusFault f = channel(0.05);
  f.bursts = {{1000, 20}, {5000, 3}};
  LossyLink link(f, 1);
  const auto out = run(link, 100000);
  const LossyLink::Counts& n = link.counts();
  EXPECT_EQ(n.messages, 100000);
  EXPECT_EQ(n.lost_burst, 23);
  EXPECT_EQ(static_cast<int64_t>(out.size()), n.messages - n.lost());
  // Binomial: 5 % of 99977, sigma 69; within 5 sigma.
  EXPECT_NEAR(n.lost_random, 0.05 * 99977, 350);
  // The bursts are whole: 20 consecutive messages from cycle 1000, 3 from 5000.
  const auto has = [&](int64_t t) { return std::find(out.begin(), out.end(), t) != out.end(); };
  for (int k = 1000; k < 1020; ++k) EXPECT_FALSE(has(k)) << k;
  for (int k = 5000; k < 5003; ++k) EXPECT_FALSE(has(k)) << k;
  EXPECT_TRUE(std::is_sorted(out.begin(), out.end()));
}

TEST(LossyLink, SameSeedSameFaultsAnotherSeedOthers) {
  const BusFault f = channel(0.05, 0.02, 0.02, 2);
  LossyLink a(f, 7), b(f, 7), c(f, 8);
  const auto ra = run(a, 20000), rb = run(b, 20000), rc = run(c, 20000);
  EXPECT_EQ(ra, rb);
  EXPECT_NE(ra, rc);
}

TEST(LossyLink, DelaysByWholeCycles) {
  LossyLink link(channel(0, 0, 0, 3), 1);
  std::vector<std::pair<int64_t, int64_t>> out;  // (cycle it went out, tag)
  int64_t now = 0;
  const auto send = [&](const uint8_t*, int, int64_t tag) { out.emplace_back(now, tag); };
  for (now = 0; now < 100; ++now) {
    link.release(now, send);
    const uint8_t byte = 0;
    link.pass(&byte, 1, now, now, send);
  }
  ASSERT_EQ(out.size(), 97u);
  for (const auto& [cycle, tag] : out) EXPECT_EQ(cycle, tag + 3);
  EXPECT_EQ(link.in_flight(), 3);
}

TEST(LossyLink, DuplicatesFollowTheOriginalAndReorderedMessagesTheNextOne) {
  LossyLink dup(channel(0, 0.1), 3);
  const auto d = run(dup, 10000);
  EXPECT_EQ(static_cast<int64_t>(d.size()), 10000 + dup.counts().duplicated);
  EXPECT_NEAR(dup.counts().duplicated, 1000, 150);
  for (size_t k = 1; k < d.size(); ++k) EXPECT_TRUE(d[k] == d[k - 1] || d[k] == d[k - 1] + 1);

  LossyLink re(channel(0, 0, 0.1), 3);
  const auto r = run(re, 10000);
  EXPECT_NEAR(re.counts().reordered, 1000, 150);
  // Every message goes out once (the last may still be held); a held one right after its successor.
  std::vector<int64_t> sorted = r;
  std::sort(sorted.begin(), sorted.end());
  EXPECT_EQ(std::adjacent_find(sorted.begin(), sorted.end()), sorted.end());
  EXPECT_GE(r.size() + re.in_flight(), 10000u);
  int swaps = 0;
  for (size_t k = 1; k < r.size(); ++k) {
    if (r[k] < r[k - 1]) {
      EXPECT_EQ(r[k] + 1, r[k - 1]);
      ++swaps;
    }
  }
  EXPECT_EQ(swaps + re.in_flight(), re.counts().reordered);
}

namespace {

Scene scene() {
  Scene s;
  s.name = "test";
  s.robot.initial_joints = {0.0, 0.2, -0.3, 0.0, -1.0, 0.0};
  s.gripper.present = false;
  s.physics.substeps = 4;
  s.physics.gravity.setZero();  // braked and weightless: the truth stays put
  return s;
}

}  // namespace

TEST(SensorFaults, FtBiasNoiseAndSaturationAsScheduled) {
  Emulator e(scene(), core::load_default_robot_model(), 1);
  const FaultPlan p = parse(R"(
ft_sensor:
  - {kind: bias_step, at: 0.010, force: [0, 0, 5], torque: [0.1, 0, 0]}
  - {kind: noise_burst, at: 0.020, duration: 0.010, force_sigma: 20}
  - {kind: saturation, at: 0.040, duration: 0.005, axes: [fz]}
)");
  e.set_sensor_faults(SensorFaults(p));
  std::vector<wrench_t> w;
  for (int k = 0; k < 60; ++k) {
    e.tick();
    w.push_back(e.wrench());  // w[k] is the sample of cycle k + 1
  }
  const auto fz = [&](int cycle) { return w[cycle - 1].force[2]; };
  const double before = fz(9), after = fz(11);
  EXPECT_NEAR(after - before, 5.0, 0.5);  // the sensor's own noise is 0.06 N
  EXPECT_NEAR(w[10].torque[0] - w[8].torque[0], 0.1, 0.01);
  double spread = 0;
  for (int c = 20; c < 30; ++c) spread = std::max(spread, std::abs(w[c - 1].force[0] - w[8].force[0]));
  EXPECT_GT(spread, 5.0);  // sigma 20 N: ten samples all within 5 N is p < 1e-9
  for (int c = 31; c < 40; ++c) EXPECT_LT(std::abs(w[c - 1].force[0] - w[8].force[0]), 0.5) << c;
  const double range = ForceSensorSpec{}.force_range[2];
  for (int c = 40; c < 45; ++c) {
    EXPECT_EQ(std::abs(fz(c)), range) << c;
    EXPECT_TRUE(w[c - 1].saturated[2]);
    EXPECT_FALSE(w[c - 1].saturated[0]);
  }
  EXPECT_LT(std::abs(fz(45)), 50.0);
  EXPECT_FALSE(w[44].saturated[2]);
  const SensorFaults::Counts& n = e.sensor_faults().counts();
  EXPECT_EQ(n.ft_saturated, 5);
  EXPECT_EQ(n.ft_noisy, 10);
  EXPECT_EQ(n.ft_biased, 51);
}

TEST(SensorFaults, EncoderJumpsForOneCycleAndFreezes) {
  Emulator e(scene(), core::load_default_robot_model(), 1);
  const FaultPlan p = parse(R"(
encoder:
  - {kind: jump, at: 0.005, axis: 2, counts: 1000}
  - {kind: freeze, at: 0.010, duration: 0.003, axis: 3}
)");
  e.set_sensor_faults(SensorFaults(p));
  std::vector<dsa_status_t> s;
  for (int k = 0; k < 20; ++k) {
    e.tick();
    s.push_back(e.dsa_status());  // s[k] is cycle k + 1
  }
  const auto counts = [&](int cycle, int axis) { return s[cycle - 1].motor_position_counts[axis]; };
  EXPECT_EQ(counts(5, 1) - counts(4, 1), 1000);
  EXPECT_EQ(counts(6, 1), counts(4, 1));  // braked and weightless: back to the true reading
  EXPECT_EQ(counts(5, 0), counts(4, 0));
  EXPECT_EQ(e.sensor_faults().counts().encoder_jumps, 1);
  EXPECT_EQ(e.sensor_faults().counts().encoder_frozen, 3);
}

TEST(SensorFaults, CameraFramesDropForTheirWindowOnly) {
  const SensorFaults f(parse("cameras:\n  - {at: 1.0, duration: 0.5, camera: KINECT}\n"));
  EXPECT_FALSE(f.frame_dropped(999, "KINECT"));
  EXPECT_TRUE(f.frame_dropped(1000, "KINECT"));
  EXPECT_TRUE(f.frame_dropped(1499, "KINECT"));
  EXPECT_FALSE(f.frame_dropped(1500, "KINECT"));
  EXPECT_FALSE(f.frame_dropped(1200, "OTHER"));
}

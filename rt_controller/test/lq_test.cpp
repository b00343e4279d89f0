// MODE_LQ_TRACKING (lq_tracking_mode.hpp): the gain (3.8) against the Riccati recursion (3.7) and
// the continuous-time closed form, the reference's closed loop (the double integrator (3.4) the
// mode integrates) on steps and ramps, the stale / deadman / malformed-target holds, the limits,
// the parameters' refusals, and no allocation in the cycle.
#include <cstdlib>  // first: defines __GLIBC__ for the allocation counter below
#include <gtest/gtest.h>

#include <cmath>
#include <string>

#include "lq_tracking_mode.hpp"
#include "servo.hpp"
#include "workcell/controller_status_t.hpp"
#include "workcell/core/config.hpp"
#include "workcell/core/dynamics.hpp"
#include "allocation_counter.hpp"  // last: after every header that declares malloc & co.

using namespace workcell;
using namespace workcell::rt;

namespace {

constexpr double kDt = 1e-3;

class LqTest : public ::testing::Test {
 protected:
  LqTest() : model_(core::load_default_robot_model()) {
    const int n = model_.dof();
    ref_.q.setZero(n);
    ref_.q[1] = 0.3;  // an ordinary pose of the LR Mate, inside every joint's range
    ref_.q[2] = 0.2;
    ref_.qd.setZero(n);
    ref_.qdd.setZero(n);
    target_.seq = 1;
    target_.deadman = true;
    target_.q = ref_.q;
    target_.qd.setZero(n);
    in_.dt = kDt;
    in_.stream = &target_;
  }

  // One cycle: the mode moves the reference on; the stream's age grows by dt.
  uint32_t step(LqTrackingMode& mode) {
    ref_.limits = 0;
    mode.update(in_, ref_);
    in_.stream_age += kDt;
    return ref_.limits;
  }
  // A new target sample (age 0 at the next cycle).
  void send(const core::VectorJ& q, const core::VectorJ& qd) {
    target_.q = q;
    target_.qd = qd;
    ++target_.seq;
    in_.stream_age = 0.0;
  }

  core::RobotModel model_;
  Reference ref_;
  StreamTarget target_;
  CycleInput in_;
};

// (3.7) run until it stops changing, for one joint: the slow, obviously right reference.
Eigen::RowVector2d recursion_gain(double q, double qv, double r, double T) {
  Eigen::Matrix2d A, P, Q;
  A << 1, T, 0, 1;
  Eigen::Vector2d B(0.5 * T * T, T);
  Q << q, 0, 0, qv;
  P = Q;
  for (int k = 0; k < 40000; ++k) {
    const double s = r + B.dot(P * B);
    P = Q + A.transpose() * P * A - (A.transpose() * P * B) * (B.transpose() * P * A) / s;
    P = 0.5 * (P + P.transpose()).eval();
  }
  return (B.transpose() * P * A) / (r + B.dot(P * B));
}

// The defaults with the extrapolation on: the tests' streams carry exact velocities.
LqTrackingMode::Params clean_stream(const core::RobotModel& model) {
  LqTrackingMode::Params p = LqTrackingMode::defaults(model);
  p.max_extrapolation = 0.1;
  return p;
}

}  // namespace

static_assert(noexcept(std::declval<LqTrackingMode&>().update(std::declval<const CycleInput&>(), std::declval<Reference&>())));
static_assert(noexcept(std::declval<LqTrackingMode&>().enter(std::declval<const PreparedCommand&>(), std::declval<const CycleInput&>(),
                                                             std::declval<Reference&>())));

TEST_F(LqTest, GainIsTheStationaryRiccatiSolutionsAndMatchesTheClosedForm) {
  LqTrackingMode::Params p = LqTrackingMode::defaults(model_);
  p.velocity_weight[4] = 50.0;  // one joint with a velocity weight as well
  p.acceleration_weight[5] = 4.0;
  const LqTrackingMode mode(model_, p);
  for (int i = 0; i < model_.dof(); ++i) {
    const Eigen::RowVector2d K = recursion_gain(p.position_weight[i], p.velocity_weight[i], p.acceleration_weight[i], kDt);
    EXPECT_NEAR(mode.position_gain()[i], K[0], 1e-8 * K[0]) << i;
    EXPECT_NEAR(mode.velocity_gain()[i], K[1], 1e-8 * K[1]) << i;
    // Continuous-time limit: k_p = sqrt(q / r) = w^2, k_v = sqrt(qv / r + 2 w^2); a few per cent
    // off at w T = 0.03.
    const double w2 = std::sqrt(p.position_weight[i] / p.acceleration_weight[i]);
    EXPECT_NEAR(mode.position_gain()[i], w2, 0.05 * w2) << i;
    const double kv = std::sqrt(p.velocity_weight[i] / p.acceleration_weight[i] + 2.0 * w2);
    EXPECT_NEAR(mode.velocity_gain()[i], kv, 0.05 * kv) << i;
  }
  // The defaults: w_n = 30 rad/s and damping 1 on every joint.
  const LqTrackingMode standard(model_, LqTrackingMode::defaults(model_));
  for (int i = 0; i < model_.dof(); ++i) {
    const double w = std::sqrt(standard.position_gain()[i]);
    EXPECT_NEAR(w, 30.0, 1.0) << i;
    EXPECT_NEAR(standard.velocity_gain()[i] / (2 * w), 1.0, 0.03) << i;
  }
}

TEST_F(LqTest, SmallStepConvergesLikeTheSecondOrderLoop) {
  const LqTrackingMode::Params p = LqTrackingMode::defaults(model_);
  LqTrackingMode mode(model_, p);
  const double q0 = ref_.q[1];
  core::VectorJ goal = ref_.q;
  goal[1] += 0.01;  // inside the linear region (error limit k_v * 1 rad/s / k_p = 0.067 rad)
  send(goal, core::VectorJ::Zero(model_.dof()));
  double peak = 0.0, at_100ms = 0.0, at_250ms = 0.0;
  for (int k = 0; k < 1000; ++k) {
    in_.stream_age = 0.0;  // a steady target: the same sample, always fresh
    EXPECT_EQ(step(mode), 0u) << k;
    peak = std::max(peak, ref_.q[1] - q0);
    if (k == 99) at_100ms = ref_.q[1] - q0;
    if (k == 249) at_250ms = ref_.q[1] - q0;
    EXPECT_LE(std::abs(ref_.qdd[1]), p.acceleration_limit[1] + 1e-12);
  }
  // Damping 1, w_n = 30 rad/s: 1 - (1 + w t) e^(-w t) of the step, 80 % at 0.1 s, 99.5 % at
  // 0.25 s, no overshoot.
  EXPECT_NEAR(at_100ms, 0.01 * (1 - 4 * std::exp(-3.0)), 0.01 * 0.03);
  EXPECT_NEAR(at_250ms, 0.01, 0.01 * 0.01);
  EXPECT_LE(peak, 0.01 + 1e-12);
  EXPECT_NEAR(ref_.q[1], goal[1], 1e-9);
  EXPECT_NEAR(ref_.qd[1], 0.0, 1e-8);
  for (int i : {0, 2, 3, 4, 5}) EXPECT_NEAR(ref_.q[i], goal[i], 1e-12) << i;  // the others hold
}

TEST_F(LqTest, LargeStepStaysWithinTheLimitsWithoutOvershoot) {
  const LqTrackingMode::Params p = LqTrackingMode::defaults(model_);
  LqTrackingMode mode(model_, p);
  core::VectorJ goal = ref_.q;
  goal[1] += 0.5;
  goal[2] -= 0.4;
  send(goal, core::VectorJ::Zero(model_.dof()));
  double overshoot = 0.0;
  int k = 0;
  for (; k < 5000 && (ref_.q - goal).cwiseAbs().maxCoeff() > 1e-6; ++k) {
    in_.stream_age = 0.0;
    step(mode);
    for (int i = 0; i < model_.dof(); ++i) {
      ASSERT_LE(std::abs(ref_.qdd[i]), p.acceleration_limit[i] + 1e-9) << i << " at " << k;
      ASSERT_LE(std::abs(ref_.qd[i]), p.velocity_fraction * model_.joints[i].velocity_limit + 1e-9) << i;
    }
    overshoot = std::max({overshoot, ref_.q[1] - goal[1], goal[2] - ref_.q[2]});
  }
  EXPECT_LT(k, 5000) << "did not converge";
  // The clamped error closes the gap at catch_up_speed, 1 rad/s: 0.5 rad in ~0.5 s, then the
  // critically damped tail.
  EXPECT_GT(k, 500);
  EXPECT_LT(k, 1500);
  EXPECT_LT(overshoot, 1e-9);
}

TEST_F(LqTest, RampIsTrackedWithVelocityFeedforwardAndLagsWithoutIt) {
  for (const bool track : {true, false}) {
    LqTrackingMode::Params p = clean_stream(model_);
    p.track_velocity = track;
    LqTrackingMode mode(model_, p);
    ref_.q[1] = 0.3;
    ref_.qd.setZero();
    const double v = 0.5;  // rad/s on J2
    core::VectorJ q = ref_.q, qd = core::VectorJ::Zero(model_.dof());
    qd[1] = v;
    double error = 0.0;
    for (int k = 0; k < 2000; ++k) {
      // Samples at 30 Hz, like the skeleton: between them the mode extrapolates q + qd * age.
      if (k % 33 == 0) {
        q[1] = 0.3 + v * k * kDt;
        send(q, qd);
      }
      EXPECT_EQ(step(mode), 0u);
      error = ref_.q[1] - (0.3 + v * (k + 1) * kDt);
    }
    if (track) {
      EXPECT_NEAR(error, 0.0, 1e-9);
      EXPECT_NEAR(ref_.qd[1], v, 1e-9);
    } else {
      // The thesis's desired velocity 0: the law balances k_p e = -k_v v, a lag of (k_v / k_p) v.
      EXPECT_NEAR(error, -mode.velocity_gain()[1] / mode.position_gain()[1] * v, 1e-4);
      EXPECT_LT(error, -0.02);
    }
  }
}

TEST_F(LqTest, SinusoidErrorIsTheClosedLoopsSecondOrderResponse) {
  for (const int every : {1, 33}) {  // a target every cycle; at 30 Hz like the skeleton
    LqTrackingMode mode(model_, clean_stream(model_));
    ref_.q[1] = 0.3;
    ref_.qd.setZero();
    // A human-like motion of J2: 0.3 rad at 0.5 Hz, with its velocity.
    const double a = 0.3, w = 2 * M_PI * 0.5;
    auto truth = [&](double t) { return 0.3 + a * std::sin(w * t); };
    core::VectorJ q = ref_.q, qd = core::VectorJ::Zero(model_.dof());
    double sum2 = 0.0;
    int samples = 0;
    for (int k = 0; k < 6000; ++k) {
      const double t = k * kDt;
      if (k % every == 0) {
        q[1] = truth(t);
        qd[1] = a * w * std::cos(w * t);
        send(q, qd);
      }
      step(mode);
      if (k >= 2000) {
        const double e = ref_.q[1] - truth(t + kDt);
        sum2 += e * e;
        ++samples;
      }
    }
    const double rms = std::sqrt(sum2 / samples);
    // Velocity feedforward without acceleration: E / X = s^2 / (s^2 + k_v s + k_p) at s = j w,
    // 1.1 % of the amplitude (2.3 mrad RMS) at w / w_n = 0.1.
    const double kp = mode.position_gain()[1], kv = mode.velocity_gain()[1];
    const double predicted = a / std::sqrt(2.0) * w * w / std::hypot(kp - w * w, kv * w);
    if (every == 1) {
      EXPECT_NEAR(rms, predicted, 0.05 * predicted);
    } else {
      // 33 ms of straight-line extrapolation off a curve: up to a w^2 (0.033 s)^2 / 2 = 1.6 mrad
      // behind before each sample, and the sample's jump then kicks the loop (5.0 mrad measured,
      // the same order as the law's own error and within the 10 mrad budget).
      EXPECT_GT(rms, predicted);
      EXPECT_LT(rms, 2.5 * predicted);
    }
  }
}

TEST_F(LqTest, StaleStreamStopsSmoothlyAndHolds) {
  const LqTrackingMode::Params p = clean_stream(model_);
  LqTrackingMode mode(model_, p);
  core::VectorJ q = ref_.q, qd = core::VectorJ::Zero(model_.dof());
  qd[1] = 0.5;
  for (int k = 0; k < 500; ++k) {
    if (k % 33 == 0) {
      q[1] = 0.3 + 0.5 * k * kDt;
      send(q, qd);
    }
    step(mode);
  }
  ASSERT_NEAR(ref_.qd[1], 0.5, 1e-3);
  // The stream stops: the last sample ages past stream_timeout.
  uint32_t bits = 0;
  int first_stale = -1;
  for (int k = 0; k < 600; ++k) {
    bits = step(mode);
    if (bits & controller_status_t::LIMIT_COMMAND_TIMEOUT) {
      if (first_stale < 0) first_stale = k;
    } else {
      EXPECT_LT(first_stale, 0) << "fresh again at " << k;
    }
    EXPECT_LE(std::abs(ref_.qdd[1]), p.acceleration_limit[1] + 1e-12);
  }
  // Stale once the sample's age exceeds 0.1 s (it was up to 33 ms old when the stream stopped).
  EXPECT_GT(first_stale, 60);
  EXPECT_LT(first_stale, 102);
  EXPECT_TRUE(bits & controller_status_t::LIMIT_COMMAND_TIMEOUT);
  EXPECT_STREQ(mode.limit_text(), "LQ tracking: stream stale, stopping and holding");
  EXPECT_NEAR(ref_.qd[1], 0.0, 1e-6);
  const double held = ref_.q[1];
  for (int k = 0; k < 200; ++k) step(mode);
  EXPECT_NEAR(ref_.q[1], held, 1e-8);
  EXPECT_NEAR(ref_.qd[1], 0.0, 1e-9);
  // A fresh sample resumes the tracking.
  q[1] = held + 0.005;
  send(q, core::VectorJ::Zero(model_.dof()));
  for (int k = 0; k < 150; ++k) {
    in_.stream_age = 0.0;
    EXPECT_EQ(step(mode), 0u);
  }
  EXPECT_GT(ref_.q[1], held + 0.0045);  // 1 - (1 + 4.5) e^-4.5 = 94 % of the way
}

TEST_F(LqTest, DeadmanReleasedStopsAndHolds) {
  const LqTrackingMode::Params p = LqTrackingMode::defaults(model_);
  LqTrackingMode mode(model_, p);
  ref_.qd[2] = -0.8;  // moving when the operator lets go
  target_.deadman = false;
  target_.q[2] = 1.0;  // a far target that must not be followed
  for (int k = 0; k < 400; ++k) {
    in_.stream_age = 0.0;
    EXPECT_EQ(step(mode), static_cast<uint32_t>(controller_status_t::LIMIT_DEADMAN));
    EXPECT_LE(ref_.qd[2], 1e-12);  // it brakes, it never turns round towards the target
  }
  EXPECT_NEAR(ref_.qd[2], 0.0, 1e-6);
  // Braking at most 40 rad/s^2 from 0.8 rad/s, at least v^2 / 2a = 8 mrad; u = -k_v qd takes
  // over below 40 / 58.7 = 0.68 rad/s and adds 0.68 / 58.7 = 11.6 mrad: 13.9 mrad in all.
  EXPECT_NEAR(ref_.q[2], 0.2 - 0.0139, 0.0005);
  EXPECT_STREQ(mode.limit_text(), "LQ tracking: deadman released, stopping and holding");
}

TEST_F(LqTest, NoTargetOrAMalformedOneHolds) {
  const LqTrackingMode::Params p = LqTrackingMode::defaults(model_);
  LqTrackingMode mode(model_, p);
  const core::VectorJ start = ref_.q;
  in_.stream = nullptr;
  EXPECT_EQ(step(mode), static_cast<uint32_t>(controller_status_t::LIMIT_COMMAND_TIMEOUT));
  in_.stream = &target_;
  target_.seq = -1;  // no target yet
  EXPECT_EQ(step(mode), static_cast<uint32_t>(controller_status_t::LIMIT_COMMAND_TIMEOUT));
  target_.seq = 3;
  target_.q[1] = std::nan("");
  in_.stream_age = 0.0;
  EXPECT_EQ(step(mode), static_cast<uint32_t>(controller_status_t::LIMIT_BAD_COMMAND));
  target_.q.resize(3);
  EXPECT_EQ(step(mode), static_cast<uint32_t>(controller_status_t::LIMIT_BAD_COMMAND));
  target_.q = start;
  target_.q[1] += 0.01;
  in_.stream_age = std::nan("");
  EXPECT_EQ(step(mode), static_cast<uint32_t>(controller_status_t::LIMIT_COMMAND_TIMEOUT));
  EXPECT_EQ(ref_.q, start);
  EXPECT_TRUE(ref_.qd.isZero());
  EXPECT_TRUE(ref_.q.allFinite());
}

TEST_F(LqTest, TargetBeyondAJointLimitIsHeldInsideIt) {
  const LqTrackingMode::Params p = LqTrackingMode::defaults(model_);
  LqTrackingMode mode(model_, p);
  const double upper = model_.joints[2].upper;
  ref_.q[2] = upper - 0.1;
  core::VectorJ q = ref_.q;
  q[2] = upper + 0.3;
  send(q, core::VectorJ::Zero(model_.dof()));
  uint32_t bits = 0;
  double highest = -1e9;
  for (int k = 0; k < 3000; ++k) {
    in_.stream_age = 0.0;
    bits = step(mode);
    highest = std::max(highest, ref_.q[2]);
  }
  EXPECT_TRUE(bits & controller_status_t::LIMIT_JOINT_POSITION);
  EXPECT_NEAR(ref_.q[2], upper - p.limit_margin, 1e-6);
  EXPECT_LT(highest, upper - p.limit_margin + 1e-4);  // no overshoot into the margin
}

TEST_F(LqTest, SpeedLimitIsKeptAndSaid) {
  LqTrackingMode::Params p = LqTrackingMode::defaults(model_);
  p.velocity_fraction = 0.02;  // J2: 0.108 rad/s, below the 1 rad/s catch-up speed
  LqTrackingMode mode(model_, p);
  core::VectorJ q = ref_.q;
  q[1] += 0.3;
  send(q, core::VectorJ::Zero(model_.dof()));
  bool said = false;
  const double limit = 0.02 * model_.joints[1].velocity_limit;
  for (int k = 0; k < 1000; ++k) {
    in_.stream_age = 0.0;
    said = said || (step(mode) & controller_status_t::LIMIT_JOINT_VELOCITY);
    ASSERT_LE(std::abs(ref_.qd[1]), limit + 1e-12);
  }
  EXPECT_TRUE(said);
  EXPECT_NEAR(ref_.qd[1], limit, 1e-9);
}

TEST_F(LqTest, CycleDoesNotAllocate) {
  LqTrackingMode mode(model_, LqTrackingMode::defaults(model_));
  core::VectorJ q = ref_.q, qd = core::VectorJ::Zero(model_.dof());
  qd[1] = 0.2;
#ifdef WORKCELL_TEST_COUNTS_ALLOCATIONS
  g_allocations = 0;
  g_counting = true;
#endif
  PreparedCommand* none = nullptr;
  (void)none;
  for (int k = 0; k < 2000; ++k) {
    if (k % 33 == 0) {
      q[1] = 0.3 + 0.2 * k * kDt;
      target_.q = q;
      target_.qd = qd;
      in_.stream_age = 0.0;
    }
    target_.deadman = k < 1500;
    step(mode);
  }
#ifdef WORKCELL_TEST_COUNTS_ALLOCATIONS
  g_counting = false;
  EXPECT_EQ(g_allocations.load(), 0);
#endif
}

TEST_F(LqTest, ParametersAreChecked) {
  auto refuses = [&](auto edit, const std::string& words) {
    LqTrackingMode::Params p = LqTrackingMode::defaults(model_);
    edit(p);
    try {
      LqTrackingMode mode(model_, p);
      ADD_FAILURE() << "accepted; expected: " << words;
    } catch (const std::invalid_argument& e) {
      EXPECT_NE(std::string(e.what()).find(words), std::string::npos) << e.what();
    }
  };
  refuses([](auto& p) { p.acceleration_weight[2] = 0.0; }, "acceleration_weight joint_3");
  refuses([](auto& p) { p.position_weight[0] = -1.0; }, "position_weight joint_1");
  refuses([](auto& p) { p.position_weight[0] = std::nan(""); }, "position_weight joint_1");
  refuses([](auto& p) { p.acceleration_limit.resize(3); }, "acceleration_limit: needs 6 entries");
  refuses([](auto& p) { p.velocity_fraction = 0.0; }, "velocity_fraction");
  refuses([](auto& p) { p.limit_margin = 10.0; }, "leaves no range");
}

TEST_F(LqTest, ConfigSectionIsReadStrictly) {
  const config::Document doc = config::Document::from_text(
      "lq_tracking:\n"
      "  position_weight: [1.0e4, 1.0e4, 1.0e4, 1.0e4, 1.0e4, 1.0e4]\n"
      "  acceleration_limit: [10, 10, 10, 20, 20, 20]\n"
      "  track_velocity: false\n"
      "  max_extrapolation: 0.05\n",
      "controller.yaml");
  const LqTrackingMode::Params p = LqTrackingMode::from_config(doc.root().section("lq_tracking"), model_, 0.2);
  EXPECT_EQ(p.position_weight[3], 1.0e4);
  EXPECT_EQ(p.acceleration_limit[4], 20.0);
  EXPECT_FALSE(p.track_velocity);
  EXPECT_EQ(p.max_extrapolation, 0.05);
  EXPECT_EQ(p.stream_timeout, 0.2);
  EXPECT_EQ(p.acceleration_weight[0], 1.0);  // a default
  const config::Document typo = config::Document::from_text("lq_tracking:\n  track_velocty: true\n", "controller.yaml");
  EXPECT_THROW(LqTrackingMode::from_config(typo.root().section("lq_tracking"), model_, 0.1), config::ConfigError);
  const config::Document zero_r =
      config::Document::from_text("lq_tracking:\n  acceleration_weight: [1, 0, 1, 1, 1, 1]\n", "controller.yaml");
  try {
    LqTrackingMode::from_config(zero_r.root().section("lq_tracking"), model_, 0.1);
    ADD_FAILURE() << "accepted R = 0";
  } catch (const config::ConfigError& e) {
    EXPECT_NE(std::string(e.what()).find("controller.yaml:"), std::string::npos) << e.what();
    EXPECT_NE(std::string(e.what()).find("joint_2"), std::string::npos) << e.what();
  }
}

namespace {

// The LR Mate behind its flexible gears, eqs. (2.1)-(2.2), as the emulator models it (without its
// contact engine): link side M(q) q'' + C q' + G = K_J (q_m/N - q) + D_J (q_m'/N - q') - D_l q'
// - F_lc sgn(q'); motor side J_m q_m'' = tau_m - (coupling)/N - D_m q_m' - F_mc sgn(q_m'), the
// signs smoothed over 1 mrad/s. Semi-implicit Euler at 0.25 ms (the wrist's gear modes are near
// 800 rad/s without the tool). The encoders read q_m / N, as the controller's.
class FlexibleArm {
 public:
  explicit FlexibleArm(const core::RobotModel& model) : model_(model), data_(model) {}
  void rest_at(const Eigen::VectorXd& q) {
    const int n = model_.dof();
    q_ = q;
    qd_ = qm_ = qdm_ = Eigen::VectorXd::Zero(n);
    Eigen::VectorXd g(n);
    core::gravity_torque(model_, data_, q_, g);
    for (int i = 0; i < n; ++i) qm_[i] = model_.drive.gear_ratio[i] * (q_[i] + g[i] / model_.drive.joint_stiffness[i]);  // preloaded
  }
  void step(const Eigen::VectorXd& tau_m, double dt) {
    const int n = model_.dof();
    const core::DriveTrain& d = model_.drive;
    Eigen::VectorXd bias(n), coupling(n), qdd(n);
    Eigen::MatrixXd M(n, n);
    core::rnea(model_, data_, q_, qd_, Eigen::VectorXd::Zero(n), bias);  // C q' + G
    core::mass_matrix(model_, data_, q_, M);
    for (int i = 0; i < n; ++i) {
      const double N = d.gear_ratio[i];
      coupling[i] = d.joint_stiffness[i] * (qm_[i] / N - q_[i]) + d.joint_damping[i] * (qdm_[i] / N - qd_[i]);
      const double motor = tau_m[i] - coupling[i] / N - d.motor_viscous[i] * qdm_[i] - d.motor_coulomb[i] * std::tanh(qdm_[i] / (N * 1e-3));
      qdm_[i] += dt * motor / d.motor_inertia[i];
      qm_[i] += dt * qdm_[i];
    }
    for (int i = 0; i < n; ++i) coupling[i] -= d.link_viscous[i] * qd_[i] + d.link_coulomb[i] * std::tanh(qd_[i] / 1e-3);
    qdd = M.ldlt().solve(coupling - bias);
    qd_ += dt * qdd;
    q_ += dt * qd_;
  }
  core::VectorJ encoder_q() const { return (qm_.array() / model_.drive.gear_ratio.array()).matrix(); }
  core::VectorJ encoder_qd() const { return (qdm_.array() / model_.drive.gear_ratio.array()).matrix(); }
  const Eigen::VectorXd& q() const { return q_; }

 private:
  const core::RobotModel& model_;
  core::RobotData data_;
  Eigen::VectorXd q_, qd_, qm_, qdm_;
};

ServoGains controller_yaml_gains() {
  // config/controller.yaml's servo section (w = 60 rad/s on the reflected inertias).
  ServoGains g;
  g.kp.resize(6);
  g.ki.resize(6);
  g.kd.resize(6);
  g.integral_limit.resize(6);
  g.kp << 8640, 15840, 3600, 295, 320, 115;
  g.ki << 17000, 32000, 7200, 600, 640, 230;
  g.kd << 230, 422, 96, 7.9, 8.5, 3.1;
  g.integral_limit << 40, 60, 20, 4, 4, 2;
  return g;
}

}  // namespace

// The chain the controller runs — the mode's reference, the servo's PID and model feedforward
// (3.9), the motor torque limits — on the flexible-gear arm, imitating a human-like motion of
// J2 and J3 (the imitation's joints) sampled at 30 Hz with velocities: the link (not the
// encoder) follows the true motion well inside the thesis's 0.0103 / 0.0305 rad, without
// exciting the gears.
TEST_F(LqTest, ServoFollowsTheReferenceOnTheFlexibleDriveTrain) {
  LqTrackingMode mode(model_, clean_stream(model_));
  Servo servo(model_, controller_yaml_gains());
  FlexibleArm arm(model_);
  Eigen::VectorXd q0 = ref_.q;
  arm.rest_at(q0);
  const double a2 = 0.3, w2 = 2 * M_PI * 0.5, a3 = 0.4, w3 = 2 * M_PI * 0.35;
  auto truth = [&](double t, int j) { return j == 1 ? q0[1] + a2 * std::sin(w2 * t) : q0[2] + a3 * (1 - std::cos(w3 * t)); };
  auto truth_velocity = [&](double t, int j) { return j == 1 ? a2 * w2 * std::cos(w2 * t) : a3 * w3 * std::sin(w3 * t); };
  core::VectorJ q = ref_.q, qd = core::VectorJ::Zero(model_.dof()), tau(model_.dof());
  double sum2[2] = {0, 0}, worst_torque = 0.0, worst_other = 0.0;
  int samples = 0;
  for (int k = 0; k < 8000; ++k) {
    const double t = k * kDt;
    if (k % 33 == 0) {
      for (int j : {1, 2}) {
        q[j] = truth(t, j);
        qd[j] = truth_velocity(t, j);
      }
      send(q, qd);
    }
    step(mode);
    ASSERT_EQ(servo.update(arm.encoder_q(), arm.encoder_qd(), ref_.q, ref_.qd, ref_.qdd, Vector6d::Zero(), kDt, tau), Status::kOk);
    for (int i = 0; i < model_.dof(); ++i) {
      worst_torque = std::max(worst_torque, std::abs(tau[i]) / model_.drive.motor_torque_limit[i]);
      tau[i] = std::clamp(tau[i], -model_.drive.motor_torque_limit[i], model_.drive.motor_torque_limit[i]);
    }
    for (int sub = 0; sub < 4; ++sub) arm.step(tau, kDt / 4);
    ASSERT_TRUE(arm.q().allFinite());
    if (t >= 2.0) {
      for (int j : {1, 2}) {
        const double e = arm.q()[j] - truth(t + kDt, j);
        sum2[j - 1] += e * e;
      }
      for (int i : {0, 3, 4, 5}) worst_other = std::max(worst_other, std::abs(arm.q()[i] - q0[i]));
      ++samples;
    }
  }
  const double rms2 = std::sqrt(sum2[0] / samples), rms3 = std::sqrt(sum2[1] / samples);
  std::printf("flexible-gear arm, 30 Hz targets: RMS J2 %.4f rad, J3 %.4f rad; peak |tau_m| %.0f %% of the limit; "
              "held joints within %.1e rad\n", rms2, rms3, 100 * worst_torque, worst_other);
  EXPECT_LT(rms2, 0.0103 / 2);
  EXPECT_LT(rms3, 0.0305 / 4);
  EXPECT_LT(worst_torque, 0.8);  // the motion is well within what the motors give
  EXPECT_LT(worst_other, 1e-3);  // the held joints stay (coupling torques are fed forward)
}

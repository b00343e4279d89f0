// Tests of rt_force: F/T payload identification (thesis 3.14-3.20), compliance lead-through
// (3.10-3.13), and the skill model's GMR (kernels/, tested there) on a message as received. One
// section per unit.
#include "compliance.hpp"
#include "payload_identification.hpp"
#include "workcell/kernels/gmr.hpp"

#include <workcell/skill_model_t.hpp>

#include <gtest/gtest.h>

#include "error_of.hpp"  // core/test

#include <Eigen/Geometry>
#include <Eigen/Eigenvalues>
#include <Eigen/LU>

#include <cmath>
#include <cstdio>
#include <cstdlib>
#include <cstring>
#include <fstream>
#include <functional>
#include <iterator>
#include <limits>
#include <new>
#include <random>
#include <string>
#include <vector>

// ---------------------------------------------------------------------------------------------
// Allocation counting. operator new is replaced, and malloc/calloc/realloc are interposed and
// forwarded to glibc's own entry points, because Eigen allocates with malloc, not new: a real-time
// function that allocates either way is caught.
namespace {
bool g_counting = false;
long g_allocations = 0;
}  // namespace
extern "C" {
void* __libc_malloc(std::size_t);
void* __libc_calloc(std::size_t, std::size_t);
void* __libc_realloc(void*, std::size_t);
void* malloc(std::size_t n) noexcept {
  if (g_counting) ++g_allocations;
  return __libc_malloc(n);
}
void* calloc(std::size_t n, std::size_t s) noexcept {
  if (g_counting) ++g_allocations;
  return __libc_calloc(n, s);
}
void* realloc(void* p, std::size_t n) noexcept {
  if (g_counting) ++g_allocations;
  return __libc_realloc(p, n);
}
}
#pragma GCC diagnostic ignored "-Wmismatched-new-delete"
void* operator new(std::size_t n) {
  if (g_counting) ++g_allocations;
  if (void* p = __libc_malloc(n ? n : 1)) return p;
  throw std::bad_alloc();
}
void* operator new[](std::size_t n) { return operator new(n); }
void operator delete(void* p) noexcept { std::free(p); }
void operator delete(void* p, std::size_t) noexcept { std::free(p); }
void operator delete[](void* p) noexcept { std::free(p); }
void operator delete[](void* p, std::size_t) noexcept { std::free(p); }

namespace workcell::rt {
namespace {

// Counts allocations made by f(); nothing else may run in between (no gtest macros).
template <typename F>
long allocations_during(F&& f) {
  g_allocations = 0;
  g_counting = true;
  f();
  g_counting = false;
  return g_allocations;
}

using workcell::testing::error_of;

Eigen::Matrix3d random_rotation(std::mt19937& rng) {
  std::normal_distribution<double> n(0.0, 1.0);
  return Eigen::Quaterniond(n(rng), n(rng), n(rng), n(rng)).normalized().toRotationMatrix();
}

TEST(AllocationCounter, SeesOperatorNewAndEigenMalloc) {
  long sink = 0;
  EXPECT_GE(allocations_during([&] { sink += static_cast<long>(std::vector<int>(100).size()); }), 1);
  EXPECT_GE(allocations_during([&] { sink += Eigen::VectorXd::Zero(100).eval().size(); }), 1);
  EXPECT_EQ(sink, 200);
}

// =============================================================================================
// 1. Payload identification

constexpr double kG = 9.81;

struct TruePayload {
  double mass = 0.87;
  Eigen::Vector3d com{0.01, -0.02, 0.06};
  Eigen::Vector3d f_bias{1.5, -0.8, 3.2};
  Eigen::Vector3d t_bias{0.05, -0.12, 0.03};
  Eigen::Vector3d f_p() const { return {0.0, 0.0, -mass * kG}; }

  // (3.14) with F_E = 0: what the sensor reads in orientation R, plus noise.
  Wrench reading(const Eigen::Matrix3d& R, std::mt19937* rng = nullptr, double sf = 0.0,
                 double st = 0.0) const {
    const Eigen::Vector3d f = R.transpose() * f_p();
    Wrench w;
    w << f + f_bias, com.cross(f) + t_bias;
    if (rng) {
      std::normal_distribution<double> nf(0.0, sf), nt(0.0, st);
      for (int i = 0; i < 3; ++i) w(i) += nf(*rng);
      for (int i = 3; i < 6; ++i) w(i) += nt(*rng);
    }
    return w;
  }
};

TEST(PayloadIdentification, RecoversMassComAndBiasesFromNoisyPoses) {
  std::mt19937 rng(7);
  const TruePayload truth;
  std::vector<Eigen::Matrix3d> Rs;
  std::vector<Wrench> ws;
  for (int i = 0; i < 10; ++i) {
    Rs.push_back(random_rotation(rng));
    ws.push_back(truth.reading(Rs.back(), &rng, 0.05, 0.002));
  }
  const PayloadEstimate est = identify_payload(Rs, ws);
  std::printf("  mass %.5f kg (err %.3f %%), com err %.3f %%, |df_B| %.4f N, |dtau_B| %.5f N.m, "
              "residual rms %.4f N / %.5f N.m\n",
              est.mass, 100 * std::abs(est.mass - truth.mass) / truth.mass,
              100 * (est.com - truth.com).norm() / truth.com.norm(), (est.force_bias - truth.f_bias).norm(),
              (est.torque_bias - truth.t_bias).norm(), est.force_residual_rms, est.torque_residual_rms);
  EXPECT_EQ(est.poses, 10);
  EXPECT_NEAR(est.mass, truth.mass, 0.02 * truth.mass);
  EXPECT_LT((est.com - truth.com).norm(), 0.02 * truth.com.norm()) << est.com.transpose();
  EXPECT_LT((est.gravity_force - truth.f_p()).norm(), 0.1);
  EXPECT_LT((est.force_bias - truth.f_bias).norm(), 0.1) << est.force_bias.transpose();
  EXPECT_LT((est.torque_bias - truth.t_bias).norm(), 0.005) << est.torque_bias.transpose();
  // Residuals are of the order of the noise (sqrt(3) sigma per pose, less the fitted dofs).
  EXPECT_GT(est.force_residual_rms, 0.02);
  EXPECT_LT(est.force_residual_rms, 0.15);
  EXPECT_GT(est.torque_residual_rms, 0.0008);
  EXPECT_LT(est.torque_residual_rms, 0.006);

  // In a new pose, a push by the operator is recovered from the raw reading.
  const Eigen::Matrix3d R = random_rotation(rng);
  Wrench push;
  push << 5.0, -3.0, 8.0, 0.4, 0.1, -0.2;
  const Wrench fe = external_wrench(est, R, truth.reading(R) + push);
  EXPECT_LT((fe - push).head<3>().norm(), 0.2);
  EXPECT_LT((fe - push).tail<3>().norm(), 0.02);
}

TEST(PayloadIdentification, NoiseFreeIsExactAndExternalWrenchIsZeroWithoutContact) {
  std::mt19937 rng(11);
  const TruePayload truth;
  std::vector<Eigen::Matrix3d> Rs;
  std::vector<Wrench> ws;
  for (int i = 0; i < 4; ++i) {
    Rs.push_back(random_rotation(rng));
    ws.push_back(truth.reading(Rs.back()));
  }
  const PayloadEstimate est = identify_payload(Rs, ws);
  EXPECT_NEAR(est.mass, truth.mass, 1e-12);
  EXPECT_LT((est.com - truth.com).norm(), 1e-12);
  EXPECT_LT((est.force_bias - truth.f_bias).norm(), 1e-11);
  EXPECT_LT((est.torque_bias - truth.t_bias).norm(), 1e-12);
  EXPECT_LT(est.force_residual_rms, 1e-11);
  const Eigen::Matrix3d R = random_rotation(rng);
  EXPECT_LT(external_wrench(est, R, truth.reading(R)).norm(), 1e-11);
}

TEST(PayloadIdentification, RejectsBadInputWithAClearMessage) {
  std::mt19937 rng(3);
  const TruePayload truth;
  std::vector<Eigen::Matrix3d> Rs{random_rotation(rng), random_rotation(rng)};
  std::vector<Wrench> ws{truth.reading(Rs[0]), truth.reading(Rs[1])};
  EXPECT_NE(error_of([&] { identify_payload(Rs, ws); }).find("at least 3"), std::string::npos);

  Rs.push_back(random_rotation(rng));
  EXPECT_NE(error_of([&] { identify_payload(Rs, ws); }).find("3 sensor_rotations but 2 wrenches"),
            std::string::npos);

  ws.push_back(truth.reading(Rs[2]));
  ws[1](4) = std::numeric_limits<double>::quiet_NaN();
  EXPECT_NE(error_of([&] { identify_payload(Rs, ws); }).find("wrenches[1] is not finite"),
            std::string::npos);
  ws[1] = truth.reading(Rs[1]);
  Rs[2] *= 1.1;
  EXPECT_NE(error_of([&] { identify_payload(Rs, ws); }).find("sensor_rotations[2] is not a rotation"),
            std::string::npos);
  EXPECT_THROW(identify_payload(Rs, ws), std::invalid_argument);
}

TEST(PayloadIdentification, DegeneratePosesNameTheUnobservableQuantity) {
  std::mt19937 rng(5);
  const TruePayload truth;
  const Eigen::Matrix3d R0 = random_rotation(rng);
  // Only rotations about the vertical: gravity is fixed in the sensor frame, so its vertical
  // component f_P cannot be separated from the force bias.
  std::vector<Eigen::Matrix3d> Rs;
  std::vector<Wrench> ws;
  for (int i = 0; i < 6; ++i) {
    Rs.push_back(Eigen::AngleAxisd(0.9 * i, Eigen::Vector3d::UnitZ()).toRotationMatrix() * R0);
    ws.push_back(truth.reading(Rs.back()));
  }
  std::string msg = error_of([&] { identify_payload(Rs, ws); });
  std::printf("  %s\n", msg.c_str());
  EXPECT_NE(msg.find("poses too alike"), std::string::npos) << msg;
  EXPECT_NE(msg.find("f_P along base direction"), std::string::npos) << msg;
  EXPECT_NE(msg.find("force bias f_B"), std::string::npos) << msg;
  // ... and the reported direction is the vertical, up to sign.
  EXPECT_NE(msg.find("(0, 0, 1)"), std::string::npos) << msg;

  // Gravity along only two directions in the sensor frame (a third pose only spins about the
  // vertical): f_P is observable, but r_P along their difference is not.
  const Eigen::Matrix3d R1 = Eigen::AngleAxisd(0.8, Eigen::Vector3d::UnitX()).toRotationMatrix() * R0;
  Rs = {R0, Eigen::AngleAxisd(1.5, Eigen::Vector3d::UnitZ()).toRotationMatrix() * R0, R1};
  ws.clear();
  for (const auto& R : Rs) ws.push_back(truth.reading(R));
  msg = error_of([&] { identify_payload(Rs, ws); });
  std::printf("  %s\n", msg.c_str());
  EXPECT_NE(msg.find("centre of mass r_P along sensor direction"), std::string::npos) << msg;
  EXPECT_NE(msg.find("torque bias"), std::string::npos) << msg;

  // A fourth, independent tilt makes it observable again.
  Rs.push_back(Eigen::AngleAxisd(0.7, Eigen::Vector3d::UnitY()).toRotationMatrix() * R0);
  ws.push_back(truth.reading(Rs.back()));
  EXPECT_NEAR(identify_payload(Rs, ws).mass, truth.mass, 1e-9);
}

std::string temp_file(const std::string& name, const std::string& text = "") {
  const std::string path = ::testing::TempDir() + "force_test_" + name;
  if (!text.empty()) std::ofstream(path) << text;
  return path;
}

TEST(PayloadIdentification, FileRoundTripIsExact) {
  PayloadEstimate est;
  est.gravity_force = {0.1, -0.2, -8.5347};
  est.mass = 0.8700305810397553;
  est.com = {0.0101, -0.0199, 0.0601};
  est.force_bias = {1.5, -0.8, 3.2};
  est.torque_bias = {0.05, -0.12, 1.0 / 3.0};
  est.force_residual_rms = 0.071;
  est.torque_residual_rms = 0.0029;
  est.poses = 10;
  const std::string path = temp_file("payload.yaml");
  save_payload(path, est);
  const PayloadEstimate back = load_payload(path);
  EXPECT_EQ(back.gravity_force, est.gravity_force);
  EXPECT_EQ(back.mass, est.mass);
  EXPECT_EQ(back.com, est.com);
  EXPECT_EQ(back.force_bias, est.force_bias);
  EXPECT_EQ(back.torque_bias, est.torque_bias);
  EXPECT_EQ(back.force_residual_rms, est.force_residual_rms);
  EXPECT_EQ(back.torque_residual_rms, est.torque_residual_rms);
  EXPECT_EQ(back.poses, est.poses);
  std::remove(path.c_str());
}

TEST(PayloadIdentification, MalformedFileNamesFileLineAndField) {
  const std::string good =
      "gravity_force: [0, 0, -8.5]\n"
      "mass: 0.87\n"
      "com: [0.01, -0.02, 0.06]\n"
      "force_bias: [1, 2, 3]\n"
      "torque_bias: [0.1, 0.2, 0.3]\n"
      "force_residual_rms: 0.07\n"
      "torque_residual_rms: 0.003\n"
      "poses: 10\n";
  EXPECT_NEAR(load_payload(temp_file("good.yaml", good)).mass, 0.87, 0.0);

  auto load_error = [&](const std::string& name, const std::string& text) {
    const std::string path = temp_file(name, text);
    const std::string msg = error_of([&] { load_payload(path); });
    std::remove(path.c_str());
    EXPECT_NE(msg.find(path), std::string::npos) << msg;
    return msg;
  };
  std::string text = good;
  text.replace(text.find("com: [0.01, -0.02, 0.06]"), 24, "com: [0.01, -0.02]");
  std::string msg = load_error("short.yaml", text);
  EXPECT_NE(msg.find(":3: field 'com': must be a list of 3 numbers"), std::string::npos) << msg;

  text = good;
  text.replace(text.find("mass: 0.87"), 10, "mass: heavy");
  msg = load_error("mass.yaml", text);
  EXPECT_NE(msg.find(":2: field 'mass': must be a number"), std::string::npos) << msg;

  text = good;
  text.replace(text.find("[1, 2, 3]"), 9, "[1, .nan, 3]");
  msg = load_error("nan.yaml", text);
  EXPECT_NE(msg.find(":4: field 'force_bias[1]': must be finite"), std::string::npos) << msg;

  text = good;
  text.erase(text.find("poses: 10\n"));
  msg = load_error("missing.yaml", text);
  EXPECT_NE(msg.find("field 'poses': missing"), std::string::npos) << msg;

  msg = load_error("syntax.yaml", "mass: [0.87\ncom: {");
  EXPECT_NE(msg.find("malformed YAML"), std::string::npos) << msg;

  // A misspelt field is refused, not ignored (the identification would silently lose it).
  msg = load_error("misspelt.yaml", good + "torque_residual_rsm: 0.003\n");
  EXPECT_NE(msg.find(":9: field 'torque_residual_rsm': unknown field"), std::string::npos) << msg;

  EXPECT_NE(error_of([] { load_payload("/nonexistent/payload.yaml"); }).find("cannot open"),
            std::string::npos);
}

// =============================================================================================
// 2. Compliance

core::Matrix6J well_conditioned_jacobian(int n, unsigned seed) {
  std::mt19937 rng(seed);
  std::uniform_real_distribution<double> u(-0.5, 0.5);
  core::Matrix6J J(6, n);
  for (int r = 0; r < 6; ++r)
    for (int c = 0; c < n; ++c) J(r, c) = u(rng) + (r == c ? 1.0 : 0.0);
  return J;
}

double smallest_singular_value(const core::Matrix6J& J) {
  return std::sqrt(Eigen::SelfAdjointEigenSolver<Eigen::Matrix<double, 6, 6>>(J * J.transpose())
                       .eigenvalues()(0));
}

Compliance::Params no_deadband() {
  Compliance::Params p;
  p.force_deadband = 0.0;
  p.torque_deadband = 0.0;
  p.max_linear_speed = 10.0;
  p.max_angular_speed = 10.0;
  return p;
}

TEST(Compliance, ConstantWrenchGivesTwistCFAndExactJointVelocity) {
  for (int n : {6, 7}) {
    const core::Matrix6J J = well_conditioned_jacobian(n, 40 + n);
    ASSERT_GT(smallest_singular_value(J), 0.2);  // far from the damping zone
    Compliance c(no_deadband());
    Vector6 F;
    F << 4.0, -2.0, 7.0, 0.3, -0.5, 0.8;
    Vector6 twist;
    core::VectorJ qd;
    for (int cycle = 0; cycle < 3; ++cycle) {  // stateless: same answer every cycle
      ASSERT_EQ(c.update(J, F, twist, qd), Status::kOk);
      Vector6 expected;
      expected << 0.07 * F.head<3>(), 0.06 * F.tail<3>();  // (3.12), the thesis's gains
      EXPECT_LT((twist - expected).cwiseAbs().maxCoeff(), 1e-12);
      ASSERT_EQ(qd.size(), n);
      EXPECT_LT((J * qd - twist).cwiseAbs().maxCoeff(), 1e-12);  // (3.13)
    }
    if (n == 7) {
      // Pseudo-inverse = minimum norm: no component along the null space of J.
      const Eigen::FullPivLU<Eigen::MatrixXd> lu{Eigen::MatrixXd(J)};
      const Eigen::VectorXd null = lu.kernel().col(0);
      EXPECT_LT(std::abs(null.dot(Eigen::VectorXd(qd))) / null.norm(), 1e-12);
    }
  }
}

TEST(Compliance, DeadbandIsContinuousAndSilencesNoise) {
  const core::Matrix6J J = well_conditioned_jacobian(6, 1);
  Compliance::Params p;
  p.max_linear_speed = 10.0;
  Compliance c(p);
  Vector6 twist = Vector6::Constant(9.0), F = Vector6::Zero();
  core::VectorJ qd = core::VectorJ::Constant(6, 9.0);
  F << 1.2, -1.0, 1.0, 0.1, 0.0, -0.15;  // |f| = 1.85 N < 2, |tau| = 0.18 < 0.2
  EXPECT_EQ(c.update(J, F, twist, qd), Status::kInactive);
  EXPECT_TRUE(twist.isZero(0.0));
  EXPECT_TRUE(qd.isZero(0.0));
  EXPECT_EQ(qd.size(), 6);

  // 5 N along y: the magnitude beyond the band (3 N) moves the robot, direction kept.
  F << 0.0, 5.0, 0.0, 0.0, 0.0, 0.0;
  EXPECT_EQ(c.update(J, F, twist, qd), Status::kOk);
  EXPECT_NEAR(twist(1), 0.07 * 3.0, 1e-15);
  EXPECT_TRUE(twist.tail<5>().isZero(0.0) || twist.tail<4>().isZero(0.0));
  EXPECT_EQ(twist(0), 0.0);
  // Just above the threshold the velocity is just above zero (no jump).
  F << 0.0, 2.0 + 1e-6, 0.0, 0.0, 0.0, 0.25;
  EXPECT_EQ(c.update(J, F, twist, qd), Status::kOk);
  EXPECT_NEAR(twist(1), 0.07e-6, 1e-15);
  EXPECT_NEAR(twist(5), 0.06 * 0.05, 1e-15);
}

TEST(Compliance, SaturatesTwistKeepingDirection) {
  const core::Matrix6J J = well_conditioned_jacobian(6, 2);
  Compliance::Params p = no_deadband();
  p.max_linear_speed = 0.25;
  p.max_angular_speed = 0.5;
  Compliance c(p);
  Vector6 F, twist;
  core::VectorJ qd;
  F << 60.0, 0.0, -80.0, 20.0, 0.0, 0.0;  // C f = 7 m/s, C tau = 1.2 rad/s
  EXPECT_EQ(c.update(J, F, twist, qd), Status::kLimited);
  EXPECT_NEAR(twist.head<3>().norm(), 0.25, 1e-12);
  EXPECT_NEAR(twist(0) / twist(2), -0.75, 1e-12);
  EXPECT_NEAR(twist(3), 0.5, 1e-12);
  EXPECT_LT((J * qd - twist).norm(), 1e-12);

  // Joint velocity limits scale joints and twist together.
  p.max_joint_velocity = core::VectorJ::Constant(6, 0.05);
  Compliance cj(p);
  EXPECT_EQ(cj.update(J, F, twist, qd), Status::kLimited);
  EXPECT_NEAR(qd.cwiseAbs().maxCoeff(), 0.05, 1e-12);
  EXPECT_LT((J * qd - twist).norm(), 1e-12);
  EXPECT_NEAR(twist(0) / twist(2), -0.75, 1e-12);
  p.max_joint_velocity = core::VectorJ::Constant(7, 0.05);  // wrong size for a 6-joint J
  Compliance c7(p);
  EXPECT_EQ(c7.update(J, F, twist, qd), Status::kBadInput);
}

TEST(Compliance, DampedNearSingularityStaysBounded) {
  core::Matrix6J J = well_conditioned_jacobian(6, 3);
  J.col(5) = J.col(4);  // two aligned axes: rank 5 (a wrist singularity)
  Compliance c(no_deadband());
  Vector6 F, twist;
  core::VectorJ qd;
  F << 10.0, -5.0, 3.0, 0.5, 0.5, -0.5;
  EXPECT_EQ(c.update(J, F, twist, qd), Status::kLimited);
  ASSERT_TRUE(qd.allFinite());
  // |q_dot| <= |x_dot| / (2 lambda) with lambda^2 = 1e-4.
  EXPECT_LE(qd.norm(), twist.norm() / (2.0 * 1e-2) + 1e-9);
  // Slightly off the singularity the damping still bounds the gain instead of 1/s_min.
  J.col(5) = J.col(4) + 1e-6 * Eigen::Matrix<double, 6, 1>::UnitX();
  EXPECT_EQ(c.update(J, F, twist, qd), Status::kLimited);
  EXPECT_LE(qd.norm(), twist.norm() / (2.0 * 1e-2) + 1e-9);
}

TEST(Compliance, NonFiniteInputIsRejectedAndOutputsUntouched) {
  const core::Matrix6J J = well_conditioned_jacobian(6, 4);
  Compliance c(Compliance::Params{});
  Vector6 F = Vector6::Constant(10.0), twist = Vector6::Constant(3.0);
  core::VectorJ qd = core::VectorJ::Constant(6, 4.0);
  F(3) = std::numeric_limits<double>::quiet_NaN();
  EXPECT_EQ(c.update(J, F, twist, qd), Status::kBadInput);
  EXPECT_EQ(twist, Vector6::Constant(3.0));
  EXPECT_EQ(qd, core::VectorJ::Constant(6, 4.0));
  core::Matrix6J Jbad = J;
  Jbad(2, 2) = std::numeric_limits<double>::infinity();
  F(3) = 0.0;
  EXPECT_EQ(c.update(Jbad, F, twist, qd), Status::kBadInput);
  EXPECT_EQ(twist, Vector6::Constant(3.0));
  EXPECT_EQ(c.update(core::Matrix6J(6, 0), F, twist, qd), Status::kBadInput);
}

TEST(Compliance, UpdateDoesNotAllocate) {
  const core::Matrix6J J = well_conditioned_jacobian(6, 5);
  Compliance::Params p;
  p.max_joint_velocity = core::VectorJ::Constant(6, 1.0);
  Compliance c(p);
  Vector6 twist;
  core::VectorJ qd(6);
  core::Matrix6J Js = J;
  Js.col(5) = Js.col(4);
  int statuses = 0;
  const long n = allocations_during([&] {
    for (int i = 0; i < 200; ++i) {
      Vector6 F = Vector6::Constant(0.1 * i - 10.0);
      statuses += static_cast<int>(c.update(i % 2 ? J : Js, F, twist, qd));
    }
  });
  EXPECT_EQ(n, 0);
  EXPECT_GT(statuses, 0);
}

TEST(Compliance, RejectsBadParamsAndMovesWrenchesToTheTcp) {
  Compliance::Params p;
  p.compliance(4) = -0.1;
  EXPECT_NE(error_of([&] { Compliance c(p); }).find("compliance"), std::string::npos);
  p = Compliance::Params{};
  p.max_linear_speed = 0.0;
  EXPECT_NE(error_of([&] { Compliance c(p); }).find("max_linear_speed"), std::string::npos);

  // Sensor 1 m up, turned 90 deg about z; TCP 10 cm below it.
  Eigen::Isometry3d sensor = Eigen::Isometry3d::Identity();
  sensor.linear() = Eigen::AngleAxisd(M_PI / 2, Eigen::Vector3d::UnitZ()).toRotationMatrix();
  sensor.translation() = Eigen::Vector3d(0.2, 0.0, 1.0);
  Vector6 ws;
  ws << 1.0, 0.0, 0.0, 0.0, 0.0, 0.3;  // sensor x = base y
  const Vector6 w = wrench_at(sensor, Eigen::Vector3d(0.2, 0.0, 0.9), ws);
  Vector6 expected;
  expected << 0.0, 1.0, 0.0, -0.1, 0.0, 0.3;  // (0,0,0.1) x (0,1,0) = (-0.1,0,0)
  EXPECT_LT((w - expected).norm(), 1e-15);
}

// =============================================================================================
// 3. The skill model as the controller receives it

// The C++ half of the skill model round trip file -> LCM -> controller (test/test_reproduction.py):
// with WORKCELL_GMR_ROUNDTRIP=DIR, DIR/model.lcm is a skill_model_t exactly as it was received on
// SKILL_MODEL, DIR/queries.f64 N x input_dim doubles (native byte order); the outputs of
// rt_controller's GmrModel go to DIR/outputs.f64, for the Python side to compare with its own.
// Without the variable there is nothing to do.
TEST(Gmr, EvaluatesAReceivedSkillModelMessageForTheRoundTripTest) {
  const char* dir = std::getenv("WORKCELL_GMR_ROUNDTRIP");
  if (!dir) GTEST_SKIP() << "WORKCELL_GMR_ROUNDTRIP not set: run by test/test_reproduction.py";
  auto read = [](const std::string& path) {
    std::ifstream in(path, std::ios::binary);
    return std::vector<char>((std::istreambuf_iterator<char>(in)), std::istreambuf_iterator<char>());
  };
  const std::vector<char> packet = read(std::string(dir) + "/model.lcm");
  ASSERT_FALSE(packet.empty()) << dir << "/model.lcm";
  workcell::skill_model_t msg;
  ASSERT_EQ(msg.decode(packet.data(), 0, static_cast<int>(packet.size())), static_cast<int>(packet.size()));
  kernels::GmrModel g;
  g.configure(msg);
  const std::vector<char> raw = read(std::string(dir) + "/queries.f64");
  const int dx = g.input_dim(), dy = g.output_dim();
  ASSERT_EQ(raw.size() % (sizeof(double) * dx), 0u);
  const std::size_t n = raw.size() / (sizeof(double) * dx);
  std::vector<double> x(n * dx), y(n * dy);
  std::memcpy(x.data(), raw.data(), raw.size());
  for (std::size_t i = 0; i < n; ++i) ASSERT_TRUE(g.predict(&x[i * dx], &y[i * dy])) << "query " << i;
  std::ofstream out(std::string(dir) + "/outputs.f64", std::ios::binary);
  out.write(reinterpret_cast<const char*>(y.data()), static_cast<std::streamsize>(y.size() * sizeof(double)));
}

}  // namespace
}  // namespace workcell::rt

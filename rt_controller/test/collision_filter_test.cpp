// Chapter-4 collision filter: λ(d) of (4.13) against Fig. 4.5, the single-obstacle projection,
// the trigger conditions of §4.4, optimality of the multi-constraint QP against brute-force
// enumeration of active sets, a Table 4.1 scenario-I lead-through run (relaxed vs. equality),
// input rejection and the no-heap promise of update().
#include <cstdlib>  // first: defines __GLIBC__ for the allocation counter below

#include <gtest/gtest.h>

#include <Eigen/LU>

#include <atomic>
#include <cmath>
#include <cstdio>
#include <functional>
#include <limits>
#include <random>
#include <vector>

#include "collision_filter.hpp"
#include "obstacles.hpp"
#include "workcell/core/collision.hpp"
#include "workcell/core/kinematics.hpp"

using namespace workcell;
using core::Obstacle;
using core::ShapeType;
using Eigen::Vector3d;
using rt::CollisionFilter;
using rt::FilterReport;
using rt::Status;
using Twist = Eigen::Matrix<double, 6, 1>;

#include "allocation_counter.hpp"  // core/test: counts heap allocations

using core::testing::capsule;
using core::testing::sphere;

namespace {

const core::RobotModel& robot() {
  static const core::RobotModel model = core::load_default_robot_model();
  return model;
}

// Home of the scene files: upper arm vertical, forearm horizontal, tool pointing down.
Eigen::VectorXd home() {
  Eigen::VectorXd q(6);
  q << 0.0, 0.0, 0.0, 0.0, -1.5707963, 0.0;
  return q;
}

Twist twist(double vx, double vy, double vz, double wx = 0, double wy = 0, double wz = 0) {
  Twist t;
  t << vx, vy, vz, wx, wy, wz;
  return t;
}

Eigen::MatrixXd tcp_jacobian(const core::RobotData& d) {
  Eigen::MatrixXd j(6, robot().dof());
  core::frame_jacobian(robot(), d, robot().tool_frame, j);
  return j;
}

// An independent build of (4.11b): rows nᵀ J_lin(point) from core's distance gradient.
struct Constraint {
  Eigen::VectorXd a;
  double distance;
};
std::vector<Constraint> reference_constraints(const core::RobotData& d, const std::vector<Obstacle>& obs,
                                              double d0) {
  std::vector<Constraint> out;
  Eigen::VectorXd g(robot().dof());
  for (int c = 0; c < static_cast<int>(robot().collision.size()); ++c) {
    for (const Obstacle& o : obs) {
      const core::DistanceResult r = core::capsule_distance_gradient(robot(), d, c, o, g);
      if (r.distance < d0 && g.norm() > 1e-9) out.push_back({g, r.distance});
    }
  }
  return out;
}

// ---------------------------------------------------------------------------------------------

TEST(CollisionFilterLambda, ShapeOfFigure45) {
  const double a = 6.0, d0 = 0.15;
  EXPECT_NEAR(CollisionFilter::lambda(0.0, a, d0), 1.0, 1e-12);
  EXPECT_NEAR(CollisionFilter::lambda(-0.01, a, d0), 1.0, 1e-12);  // penetration: full avoidance
  EXPECT_NEAR(CollisionFilter::lambda(d0 / 2, a, d0), (1 + std::exp(-a)) / 2, 1e-12);
  EXPECT_LT(CollisionFilter::lambda(d0, a, d0), 0.003);
  EXPECT_LT(CollisionFilter::lambda(1.0, a, d0), 1e-12);
  // The formula as printed, exp(α d (2/d0) − 1), would give ≈ 0.73 at d = 0.
  EXPECT_GT(CollisionFilter::lambda(0.0, a, d0) - (1 + std::exp(-a)) / (1 + std::exp(-1.0)), 0.2);
  double prev = 2.0;
  for (double d = 0.0; d <= 0.3; d += 0.001) {
    const double l = CollisionFilter::lambda(d, a, d0);
    EXPECT_LT(l, prev) << d;
    EXPECT_GE(l, 0.0);
    EXPECT_LE(l, 1.0);
    prev = l;
  }
  // A larger α makes the transition steeper (Fig. 4.5).
  EXPECT_GT(CollisionFilter::lambda(0.03, 10.0, d0), CollisionFilter::lambda(0.03, 3.0, d0));
  EXPECT_LT(CollisionFilter::lambda(0.12, 10.0, d0), CollisionFilter::lambda(0.12, 3.0, d0));
}

// A sphere right under the tool capsule's end: the normal is +z at the tool axis, the only pair
// within d0 is the tool's.
struct SingleSphere : ::testing::Test {
  void SetUp() override {
    core::forward_kinematics(robot(), d, home());
    const core::Capsule& tool = robot().collision.back();
    ASSERT_EQ(tool.name, "tool");
    const Vector3d b = core::link_pose(d, tool.link) * tool.b;
    obstacle = sphere(b - Vector3d(0, 0, tool.radius + gap + 0.03), 0.03);
    filter.set_obstacles(&obstacle, 1);
  }
  core::RobotData d{robot()};
  double gap = 0.02;
  Obstacle obstacle;
  CollisionFilter filter{robot()};
};

TEST_F(SingleSphere, RemovesTheApproachAndKeepsTheTangentialPart) {
  const Twist x = twist(0.05, 0.03, -0.1, 0.1, -0.05, 0.2);
  rt::VectorJ qd;
  FilterReport rep;
  ASSERT_EQ(filter.update(d, x, robot().tool_frame, qd, rep), Status::kLimited);
  EXPECT_TRUE(rep.active);
  EXPECT_EQ(rep.constraints, 1);
  EXPECT_EQ(rep.active_constraints, 1);
  EXPECT_EQ(rep.closest_capsule, static_cast<int>(robot().collision.size()) - 1);
  EXPECT_NEAR(rep.min_distance, gap, 1e-9);
  EXPECT_NEAR(rep.lambda, CollisionFilter::lambda(gap, 6.0, 0.15), 1e-15);
  EXPECT_EQ(rep.damping, 0.0);

  const Eigen::MatrixXd j = tcp_jacobian(d);
  EXPECT_LT((j * rep.qd_lead - x).norm(), 1e-9);  // nonsingular: J† = J⁻¹
  // q̇*: no TCP velocity towards the obstacle (normal +z); the tangential and angular parts of the
  // lead twist survive — the control point is on the tool axis, so the constraint is on v_z alone.
  const Twist v_opt = j * rep.qd_opt;
  EXPECT_GE(v_opt(2), -1e-9);
  EXPECT_NEAR(v_opt(2), 0.0, 1e-9);  // active: the closest feasible twist has v_z = 0
  EXPECT_NEAR(v_opt(0), x(0), 1e-9);
  EXPECT_NEAR(v_opt(1), x(1), 1e-9);
  EXPECT_LT((v_opt.tail<3>() - x.tail<3>()).norm(), 1e-9);
  // (4.12): the command blends q̇* and q̇_lead by λ; its approach speed is (1 − λ) of the lead's.
  EXPECT_LT((qd - (rep.lambda * rep.qd_opt + (1 - rep.lambda) * rep.qd_lead)).norm(), 1e-12);
  const Twist v_cmd = j * qd;
  EXPECT_NEAR(v_cmd(2), (1 - rep.lambda) * x(2), 1e-9);
  EXPECT_NEAR(rep.velocity_difference, (v_cmd - x).norm(), 1e-9);
  EXPECT_NEAR(rep.velocity_difference, rep.lambda * 0.1, 1e-9);
}

TEST_F(SingleSphere, LeadAwayOrTangentialIsInactive) {
  for (const Twist& x : {twist(0.05, 0.03, 0.1, 0.1, 0.0, -0.2), twist(0.1, -0.05, 0.0)}) {
    rt::VectorJ qd;
    FilterReport rep;
    ASSERT_EQ(filter.update(d, x, robot().tool_frame, qd, rep), Status::kInactive);
    EXPECT_FALSE(rep.active);
    EXPECT_EQ(rep.constraints, 1);  // within the margin: only the second condition fails
    EXPECT_TRUE(qd == rep.qd_lead);  // bit for bit
    EXPECT_LT((tcp_jacobian(d) * qd - x).norm(), 1e-9);
    EXPECT_EQ(rep.velocity_difference, 0.0);
  }
}

TEST_F(SingleSphere, FarObstacleIsInactive) {
  const Obstacle far = sphere({0.47, 0.0, 0.2}, 0.03);
  filter.set_obstacles(&far, 1);
  rt::VectorJ qd;
  FilterReport rep;
  EXPECT_EQ(filter.update(d, twist(0, 0, -0.1), robot().tool_frame, qd, rep), Status::kInactive);
  EXPECT_EQ(rep.constraints, 0);
  EXPECT_GT(rep.min_distance, 0.15);
  EXPECT_EQ(rep.lambda, 0.0);
}

TEST_F(SingleSphere, EqualityVersionHoldsTheRepulsiveVelocity) {
  CollisionFilter::Params p;
  p.relaxed = false;
  CollisionFilter eq(robot(), p);
  eq.set_obstacles(&obstacle, 1);
  rt::VectorJ qd;
  FilterReport rep;
  // Classic repulsion acts on distance alone, even when the lead moves away.
  ASSERT_EQ(eq.update(d, twist(0.05, 0.0, 0.1), robot().tool_frame, qd, rep), Status::kLimited);
  // (4.9b): the control point (tool axis end, n = 6) moves at v_rep = 0.1 m/s along the normal.
  const core::Capsule& tool = robot().collision.back();
  const Vector3d point = core::link_pose(d, tool.link) * tool.b;
  Eigen::MatrixXd jo(6, robot().dof());
  core::point_jacobian(robot(), d, tool.link, point, jo);
  EXPECT_LT((jo.topRows<3>() * rep.qd_opt - Vector3d(0, 0, 0.1)).norm(), 1e-9);
}

// Several obstacles hugging the arm, random configurations and lead twists: q̇* satisfies every
// (4.11b) row and equals the optimum found by enumerating all active sets.
TEST(CollisionFilterQp, MatchesActiveSetEnumeration) {
  std::mt19937 rng(20240611);
  std::uniform_real_distribution<double> u(-1.0, 1.0);
  core::RobotData d(robot());
  const int n = robot().dof();
  int checked = 0, multi = 0;
  for (int trial = 0; trial < 60; ++trial) {
    Eigen::VectorXd q = home();
    for (int i = 0; i < n; ++i) q(i) += 0.4 * u(rng);
    core::forward_kinematics(robot(), d, q);
    // Obstacles 1–8 cm off random capsules' surfaces, in random directions.
    std::vector<Obstacle> obs;
    for (int k = 0; k < 4; ++k) {
      const int c = 1 + static_cast<int>(rng() % (robot().collision.size() - 1));
      const core::Capsule& cap = robot().collision[c];
      const double s = 0.5 * (u(rng) + 1.0);
      const Vector3d axis_point = core::link_pose(d, cap.link) * (cap.a + s * (cap.b - cap.a));
      const Vector3d dir = Vector3d(u(rng), u(rng), u(rng)).normalized();
      const double r = 0.02 + 0.03 * (u(rng) + 1.0);
      const double gap = 0.01 + 0.035 * (u(rng) + 1.0);
      const Vector3d centre = axis_point + dir * (cap.radius + gap + r);
      if (k % 2 == 0) {
        obs.push_back(sphere(centre, r));
      } else {
        obs.push_back(capsule(centre, dir.cross(Vector3d(u(rng), u(rng), u(rng))).normalized(), 0.1, r));
      }
    }
    CollisionFilter filter(robot());
    ASSERT_EQ(filter.set_obstacles(obs.data(), static_cast<int>(obs.size())), 4);
    const Twist x = twist(0.2 * u(rng), 0.2 * u(rng), 0.2 * u(rng), 0.5 * u(rng), 0.5 * u(rng), 0.5 * u(rng));
    rt::VectorJ qd;
    FilterReport rep;
    const Status st = filter.update(d, x, robot().tool_frame, qd, rep);
    ASSERT_TRUE(st == Status::kLimited || st == Status::kInactive) << rt::to_string(st);

    const std::vector<Constraint> cons = reference_constraints(d, obs, 0.15);
    ASSERT_EQ(static_cast<int>(cons.size()), rep.constraints);
    const Eigen::MatrixXd j = tcp_jacobian(d);
    const Eigen::MatrixXd h = j.transpose() * j + rep.damping * Eigen::MatrixXd::Identity(n, n);
    const Eigen::VectorXd g = j.transpose() * x;
    auto cost = [&](const Eigen::VectorXd& v) { return 0.5 * v.dot(h * v) - g.dot(v); };
    auto feasible = [&](const Eigen::VectorXd& v) {
      for (const Constraint& c : cons) {
        if (c.a.dot(v) < -1e-9 * c.a.norm()) return false;
      }
      return true;
    };
    const Eigen::VectorXd qopt = rep.qd_opt;
    EXPECT_TRUE(feasible(qopt)) << trial;
    if (st == Status::kInactive) {
      EXPECT_TRUE(feasible(rep.qd_lead)) << trial;
      continue;
    }
    // Every subset S of at most n rows: the optimum with A_S q̇ = 0 (KKT system); the best feasible
    // one is the QP optimum (a convex QP's optimum solves the equality problem of its active set).
    const int m = static_cast<int>(cons.size());
    auto strictly_feasible = [&](const Eigen::VectorXd& v) {
      for (const Constraint& c : cons) {
        if (c.a.dot(v) < -1e-11 * c.a.norm()) return false;
      }
      return true;
    };
    double best = std::numeric_limits<double>::infinity();
    Eigen::VectorXd best_q;
    std::vector<int> subset;
    std::function<void(int)> enumerate = [&](int next) {
      const int k = static_cast<int>(subset.size());
      Eigen::MatrixXd kkt = Eigen::MatrixXd::Zero(n + k, n + k);
      Eigen::VectorXd rhs = Eigen::VectorXd::Zero(n + k);
      kkt.topLeftCorner(n, n) = h;
      rhs.head(n) = g;
      for (int r = 0; r < k; ++r) {
        kkt.block(n + r, 0, 1, n) = cons[subset[r]].a.transpose();
        kkt.block(0, n + r, n, 1) = cons[subset[r]].a;
      }
      Eigen::FullPivLU<Eigen::MatrixXd> lu(kkt);
      if (lu.isInvertible()) {  // dependent rows: a smaller subset covers the same point
        const Eigen::VectorXd v = lu.solve(rhs).head(n);
        if (strictly_feasible(v) && cost(v) < best) {
          best = cost(v);
          best_q = v;
        }
      }
      if (k == n) return;
      for (int i = next; i < m; ++i) {
        subset.push_back(i);
        enumerate(i + 1);
        subset.pop_back();
      }
    };
    enumerate(0);
    ASSERT_TRUE(std::isfinite(best)) << trial;
    EXPECT_NEAR(cost(qopt), best, 1e-10) << trial;
    EXPECT_LT((qopt - best_q).norm(), 1e-6) << trial;
    // Not trivially the lead: the filter changed something and the change was needed.
    EXPECT_FALSE(feasible(rep.qd_lead)) << trial;
    ++checked;
    if (rep.active_constraints >= 2) ++multi;
  }
  std::printf("QP enumeration: %d active cases, %d with >= 2 active constraints\n", checked, multi);
  EXPECT_GE(checked, 15);
  EXPECT_GE(multi, 3);
}

// Thesis Table 4.1 scenario I (sim_bridge/scenes/cylinders_scenario_1.yaml): a 70 mm bar along y
// at (0.48, 0, 0.343) in base_link, half length 0.5 m, as a capsule. The operator leads the tool
// forward and down onto it for 4 s; Euler steps at 1 kHz.
struct RunResult {
  double min_distance = std::numeric_limits<double>::infinity();
  double delta_v = 0.0;  // ∫ ‖J (q̇_cmd − q̇_lead)‖ dt
  Vector3d tcp_end = Vector3d::Zero();
  int active_cycles = 0;
};

RunResult lead_through(const CollisionFilter::Params* params) {
  const Obstacle bar = capsule({0.480, 0.0, 0.343}, Vector3d::UnitY(), 0.5, 0.035);
  const std::vector<Obstacle> obs = {bar};
  const Twist x = twist(0.03, 0.0, -0.08);
  const double dt = 1e-3;
  core::RobotData d(robot());
  Eigen::VectorXd q = home();
  CollisionFilter filter(robot(), params ? *params : CollisionFilter::Params{});
  filter.set_obstacles(obs.data(), 1);
  RunResult out;
  for (int step = 0; step < 4000; ++step) {
    core::forward_kinematics(robot(), d, q);
    const double dist = core::minimum_distance(robot(), d, obs).result.distance;
    out.min_distance = std::min(out.min_distance, dist);
    rt::VectorJ qd;
    FilterReport rep;
    const Status st = filter.update(d, x, robot().tool_frame, qd, rep);
    EXPECT_TRUE(st == Status::kLimited || st == Status::kInactive) << rt::to_string(st);
    if (params == nullptr) qd = rep.qd_lead;  // no filter: the lead alone
    out.delta_v += (params ? rep.velocity_difference : 0.0) * dt;
    out.active_cycles += rep.active ? 1 : 0;
    q += qd * dt;
  }
  core::forward_kinematics(robot(), d, q);
  out.min_distance = std::min(out.min_distance, core::minimum_distance(robot(), d, obs).result.distance);
  out.tcp_end = core::frame_pose(robot(), d, robot().tool_frame).translation();
  return out;
}

TEST(CollisionFilterScenario, TableFourOneScenarioOne) {
  const RunResult free = lead_through(nullptr);
  CollisionFilter::Params relaxed;
  const RunResult rel = lead_through(&relaxed);
  CollisionFilter::Params equality;
  equality.relaxed = false;
  const RunResult eq = lead_through(&equality);
  std::printf("scenario I, 4 s: lead only min d = %.4f m; relaxed min d = %.4f m, dV = %.5f m, "
              "%d active cycles, TCP end (%.3f %.3f %.3f); equality min d = %.4f m, dV = %.5f m, %d active cycles\n",
              free.min_distance, rel.min_distance, rel.delta_v, rel.active_cycles, rel.tcp_end.x(),
              rel.tcp_end.y(), rel.tcp_end.z(), eq.min_distance, eq.delta_v, eq.active_cycles);
  EXPECT_LT(free.min_distance, 0.0);  // unfiltered, the lead drives the tool through the bar
  EXPECT_GT(rel.min_distance, 0.0);
  EXPECT_GT(rel.active_cycles, 100);
  EXPECT_GT(rel.tcp_end.x(), 0.47 + 0.1);  // the forward motion went on (over the bar)
  EXPECT_GT(eq.min_distance, 0.0);
  EXPECT_LT(rel.delta_v, eq.delta_v);
}

TEST(CollisionFilterInput, NonFiniteInputIsRejectedUntouched) {
  core::RobotData d(robot());
  core::forward_kinematics(robot(), d, home());
  const Obstacle o = sphere({0.47, 0.0, 0.45}, 0.03);
  CollisionFilter filter(robot());
  filter.set_obstacles(&o, 1);
  rt::VectorJ qd = rt::VectorJ::Constant(6, 42.0);
  FilterReport rep;
  Twist x = twist(0, 0, -0.1);
  x(4) = std::numeric_limits<double>::quiet_NaN();
  EXPECT_EQ(filter.update(d, x, robot().tool_frame, qd, rep), Status::kBadInput);
  EXPECT_TRUE(qd == rt::VectorJ::Constant(6, 42.0));
  EXPECT_EQ(filter.update(d, twist(0, 0, -0.1), -1, qd, rep), Status::kBadInput);
  EXPECT_EQ(filter.update(d, twist(0, 0, -0.1), 10000, qd, rep), Status::kBadInput);
  Eigen::VectorXd q = home();
  q(2) = std::numeric_limits<double>::quiet_NaN();
  core::forward_kinematics(robot(), d, q);
  EXPECT_EQ(filter.update(d, twist(0, 0, -0.1), robot().tool_frame, qd, rep), Status::kBadInput);
  EXPECT_TRUE(qd == rt::VectorJ::Constant(6, 42.0));
}

TEST(CollisionFilterInput, ObstacleCapacityAndValidation) {
  CollisionFilter::Params p;
  p.max_obstacles = 3;
  CollisionFilter filter(robot(), p);
  std::vector<Obstacle> obs(5, sphere({0.47, 0.0, 0.2}, 0.03));
  obs[1].radius = std::numeric_limits<double>::quiet_NaN();
  EXPECT_EQ(filter.set_obstacles(obs.data(), 5), 3);
  EXPECT_EQ(filter.dropped_obstacles(), 2);  // the invalid one and the one beyond capacity
  core::RobotData d(robot());
  core::forward_kinematics(robot(), d, home());
  rt::VectorJ qd;
  FilterReport rep;
  filter.update(d, twist(0, 0, -0.1), robot().tool_frame, qd, rep);
  EXPECT_EQ(rep.dropped_obstacles, 2);
  EXPECT_EQ(filter.set_obstacles(nullptr, 0), 0);
  EXPECT_EQ(filter.dropped_obstacles(), 0);
  EXPECT_THROW(CollisionFilter(robot(), [] { CollisionFilter::Params b; b.d0 = 0.0; return b; }()),
               std::invalid_argument);
}

TEST(CollisionFilterRealTime, NoHeapAllocationInUpdate) {
#ifndef WORKCELL_TEST_COUNTS_ALLOCATIONS
  GTEST_SKIP() << "allocation counting needs glibc and no sanitizer";
#else
  core::RobotData d(robot());
  Eigen::VectorXd q = home();
  q(1) += 0.2;
  core::forward_kinematics(robot(), d, q);
  const core::Capsule& tool = robot().collision.back();
  const Vector3d b = core::link_pose(d, tool.link) * tool.b;
  const std::vector<Obstacle> obs = {sphere(b - Vector3d(0, 0, 0.1), 0.03),
                                     capsule(b + Vector3d(0.1, 0.0, 0.0), Vector3d::UnitY(), 0.3, 0.03),
                                     sphere(b + Vector3d(0.0, 0.12, 0.05), 0.04)};
  CollisionFilter::Params pe;
  pe.relaxed = false;
  CollisionFilter relaxed(robot()), equality(robot(), pe);
  rt::VectorJ qd(6);
  FilterReport rep;
  rep.qd_lead.resize(6);
  rep.qd_opt.resize(6);
  double sink = 0.0;
  g_allocations = 0;
  g_counting = true;
  void* probe = std::malloc(16);  // the counter must see an allocation when there is one
  g_counting = false;
  std::free(probe);
  ASSERT_EQ(g_allocations.load(), 1);

  g_allocations = 0;
  g_counting = true;
  relaxed.set_obstacles(obs.data(), 3);
  equality.set_obstacles(obs.data(), 3);
  int limited = 0;
  for (const Twist& x : {twist(0.1, 0.05, -0.1, 0.2, 0, 0), twist(0, 0, 0.1), twist(0.1, 0.1, 0.1, 0, 0, 1)}) {
    limited += relaxed.update(d, x, robot().tool_frame, qd, rep) == Status::kLimited;
    sink += qd.sum();
    limited += equality.update(d, x, robot().tool_frame, qd, rep) == Status::kLimited;
    sink += qd.sum();
  }
  g_counting = false;
  EXPECT_EQ(g_allocations.load(), 0);
  EXPECT_GE(limited, 2);
  EXPECT_TRUE(std::isfinite(sink));
#endif
}

}  // namespace

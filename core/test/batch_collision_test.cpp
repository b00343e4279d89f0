// The batch kernels (batch_collision.hpp) against the scalar path: distances and gradients of
// random configurations for every obstacle type equal FK + capsule_distance(_gradient) to 1e-12,
// also in the degenerate lanes the kernel hands to the scalar routine; gradients against finite
// differences; step_minima against a brute-force scan of check_path's samples; the lever arms
// bound the motion of the capsules; bad input gives an error naming what is wrong.
#include <cstdlib>  // first: defines __GLIBC__ for the allocation counter below

#include <gtest/gtest.h>

#include <cmath>
#include <limits>
#include <random>
#include <string>
#include <vector>

#include "error_of.hpp"
#include "obstacles.hpp"
#include "test_helpers.hpp"
#include "workcell/core/batch_collision.hpp"
#include "workcell/core/collision.hpp"
#include "workcell/core/kinematics.hpp"

using namespace workcell::core;

#include "allocation_counter.hpp"

using workcell::core::testing::random_configuration;
using workcell::core::testing::robot;
using workcell::testing::error_of;
using Eigen::Matrix3d;
using Eigen::Vector3d;

using workcell::core::testing::box;
using workcell::core::testing::capsule;
using workcell::core::testing::plane;
using workcell::core::testing::sphere;

namespace {

using RowMatrix = Eigen::Matrix<double, Eigen::Dynamic, Eigen::Dynamic, Eigen::RowMajor>;
using Pairs = Eigen::Matrix<int, Eigen::Dynamic, 2, Eigen::RowMajor>;

// Every type, placed in the robot's reach so that some configurations penetrate each obstacle.
std::vector<Obstacle> cell() {
  const Matrix3d tilted = Eigen::AngleAxisd(0.4, Vector3d(1, 2, 3).normalized()).toRotationMatrix();
  return {sphere({0.4, 0.1, 0.3}, 0.08),
          capsule({0.3, -0.3, 0.2}, Vector3d(0.2, 0.1, 1.0).normalized(), 0.25, 0.05),
          capsule({0.2, 0.35, 0.5}, Vector3d::UnitX(), 0.0, 0.06),  // a capsule of length 0: a sphere
          box({0.45, 0.0, 0.1}, tilted, {0.1, 0.15, 0.08}),
          box({0.0, -0.4, 0.4}, Matrix3d::Identity(), {0.3, 0.05, 0.3}),
          plane({0.0, 0.0, -0.05}, Vector3d::UnitZ()),
          plane({0.0, 0.55, 0.0}, Vector3d(0.1, -1.0, 0.2).normalized())};
}

Pairs all_pairs(const RobotModel& model, int n_obstacles) {
  Pairs pairs(static_cast<int>(model.collision.size()) * n_obstacles, 2);
  int k = 0;
  for (int c = 0; c < static_cast<int>(model.collision.size()); ++c) {
    for (int o = 0; o < n_obstacles; ++o) pairs.row(k++) << c, o;
  }
  return pairs;
}

RowMatrix random_configurations(const RobotModel& model, int m, unsigned seed) {
  std::mt19937 rng(seed);
  RowMatrix Q(m, model.dof());
  for (int t = 0; t < m; ++t) Q.row(t) = random_configuration(model, rng).transpose();
  return Q;
}

// The scalar path: one FK per row, capsule_distance_gradient per pair.
void scalar_distances(const RobotModel& model, const RowMatrix& Q, const std::vector<Obstacle>& obstacles,
                      const Pairs& pairs, std::vector<double>& D, std::vector<double>& G) {
  RobotData data(model);
  const int P = static_cast<int>(pairs.rows()), dof = model.dof();
  D.assign(Q.rows() * P, 0.0);
  G.assign(Q.rows() * P * dof, 0.0);
  for (int t = 0; t < Q.rows(); ++t) {
    forward_kinematics(model, data, Q.row(t).transpose());
    for (int k = 0; k < P; ++k) {
      Eigen::Map<Eigen::VectorXd> g(&G[(t * P + k) * dof], dof);
      D[t * P + k] = capsule_distance_gradient(model, data, pairs(k, 0), obstacles[pairs(k, 1)], g).distance;
      EXPECT_EQ(capsule_distance(model, data, pairs(k, 0), obstacles[pairs(k, 1)]).distance, D[t * P + k]);
    }
  }
}

void expect_equal_to_scalar(const RobotModel& model, const RowMatrix& Q, const std::vector<Obstacle>& obstacles,
                            const Pairs& pairs) {
  BatchData data(model);
  const int P = static_cast<int>(pairs.rows()), dof = model.dof();
  std::vector<double> D(Q.rows() * P, std::nan("")), G(Q.rows() * P * dof, std::nan("")), D2(Q.rows() * P);
  batch_pair_distances(model, data, Q, obstacles, pairs, D.data(), G.data());
  batch_pair_distances(model, data, Q, obstacles, pairs, D2.data(), nullptr);
  std::vector<double> D_ref, G_ref;
  scalar_distances(model, Q, obstacles, pairs, D_ref, G_ref);
  for (int t = 0; t < Q.rows(); ++t) {
    for (int k = 0; k < P; ++k) {
      const int i = t * P + k;
      ASSERT_NEAR(D[i], D_ref[i], 1e-12) << "row " << t << " pair " << k << " (obstacle " << pairs(k, 1) << ")";
      ASSERT_EQ(D2[i], D[i]) << "row " << t << " pair " << k << ": without gradients";
      for (int j = 0; j < dof; ++j) {
        ASSERT_NEAR(G[i * dof + j], G_ref[i * dof + j], 1e-12) << "row " << t << " pair " << k << " joint " << j;
      }
    }
  }
}

}  // namespace

TEST(BatchDistances, EqualTheScalarPathForEveryObstacleType) {
  const RobotModel& model = robot();
  const std::vector<Obstacle> obstacles = cell();
  const Pairs pairs = all_pairs(model, static_cast<int>(obstacles.size()));
  // 403 rows: full blocks and a short last one.
  const RowMatrix Q = random_configurations(model, 403, 1);
  expect_equal_to_scalar(model, Q, obstacles, pairs);
  // Some of them do collide, with every obstacle: the penetrating branches are covered too.
  BatchData data(model);
  std::vector<double> D(Q.rows() * pairs.rows());
  batch_pair_distances(model, data, Q, obstacles, pairs, D.data(), nullptr);
  for (int o = 0; o < static_cast<int>(obstacles.size()); ++o) {
    double lowest = std::numeric_limits<double>::infinity();
    for (int t = 0; t < Q.rows(); ++t) {
      for (int k = 0; k < pairs.rows(); ++k) {
        if (pairs(k, 1) == o) lowest = std::min(lowest, D[t * pairs.rows() + k]);
      }
    }
    EXPECT_LT(lowest, 0.0) << "obstacle " << o << " is never penetrated";
  }
}

TEST(BatchDistances, AnyJointAngleAsTheScalarPath) {
  // The kernel's own sin and cos over many turns, and libm's beyond 1e5 rad.
  const RobotModel& model = robot();
  const std::vector<Obstacle> obstacles = cell();
  const Pairs pairs = all_pairs(model, static_cast<int>(obstacles.size()));
  RowMatrix Q = random_configurations(model, 64, 13);
  std::mt19937 rng(14);
  for (int t = 0; t < 48; ++t) {
    for (int j = 0; j < model.dof(); ++j) Q(t, j) += std::uniform_real_distribution<double>(-60.0, 60.0)(rng);
  }
  for (int j = 0; j < model.dof(); ++j) Q(48 + j, j) = j % 2 ? 3e6 : -2e5;                        // libm's lanes
  for (int t = 56; t < 64; ++t) Q(t, t % model.dof()) = (t - 58) * M_PI / 4;  // octant boundaries
  expect_equal_to_scalar(model, Q, obstacles, pairs);
}

TEST(BatchDistances, FewerRowsThanABlockAndPairsInAnyOrder) {
  const RobotModel& model = robot();
  const std::vector<Obstacle> obstacles = cell();
  Pairs pairs(4, 2);
  pairs << 5, 3, 0, 6, 5, 3, 2, 1;  // repeated and unordered pairs
  for (const int m : {0, 1, 2, 3, 5}) expect_equal_to_scalar(model, random_configurations(model, m, 7), obstacles, pairs);
}

TEST(BatchDistances, DegenerateContactsGetTheScalarFallbacks) {
  // Capsules on the base (link 0): their link-frame segments are base-frame segments, placed onto
  // the degenerate cases of each primitive.
  RobotModel model = robot();
  model.collision = {
      Capsule{"through_centre", 0, {0.0, 0.0, 0.0}, {0.0, 0.0, 0.4}, 0.05},     // axis through the sphere centre
      Capsule{"sphere_at_centre", 0, {0.5, 0.5, 0.5}, {0.5, 0.5, 0.5}, 0.05},   // robot sphere on it
      Capsule{"parallel", 0, {1.0, 0.0, 0.0}, {1.0, 0.0, 0.5}, 0.02},           // parallel to the capsule obstacle
      Capsule{"parallel_apart", 0, {0.7, 0.3, 0.6}, {0.7, 0.3, 0.9}, 0.02},   // parallel, no overlap
      Capsule{"crossing", 0, {0.7, -0.2, 0.25}, {0.7, 0.2, 0.25}, 0.02},        // crosses its axis
      Capsule{"on_the_floor", 0, {0.0, 0.0, 0.0}, {0.3, 0.2, 0.0}, 0.02},       // parallel to the plane
      Capsule{"in_the_box", 0, {2.0, -0.05, 0.0}, {2.0, 0.05, 0.0}, 0.02},      // inside the box
      Capsule{"box_ridge", 0, {2.0, -0.5, -0.5}, {2.0, 0.5, 0.5}, 0.02},        // across the box's ridge
  };
  const std::vector<Obstacle> obstacles = {
      sphere({0.0, 0.0, 0.2}, 0.1), sphere({0.5, 0.5, 0.5}, 0.1), capsule({0.7, 0.0, 0.25}, Vector3d::UnitZ(), 0.2, 0.05),
      plane({0.0, 0.0, 0.0}, Vector3d::UnitZ()), box({2.0, 0.0, 0.0}, Matrix3d::Identity(), {0.2, 0.2, 0.2})};
  const Pairs pairs = all_pairs(model, static_cast<int>(obstacles.size()));
  expect_equal_to_scalar(model, random_configurations(model, 9, 3), obstacles, pairs);
}

TEST(BatchDistances, GradientsMatchFiniteDifferences) {
  const RobotModel& model = robot();
  const std::vector<Obstacle> obstacles = cell();
  const Pairs pairs = all_pairs(model, static_cast<int>(obstacles.size()));
  const int P = static_cast<int>(pairs.rows()), dof = model.dof();
  const RowMatrix Q = random_configurations(model, 40, 11);
  BatchData data(model);
  std::vector<double> D(Q.rows() * P), G(Q.rows() * P * dof), Dp(Q.rows() * P), Dm(Q.rows() * P);
  batch_pair_distances(model, data, Q, obstacles, pairs, D.data(), G.data());
  const double h = 1e-6;
  int checked = 0;
  for (int j = 0; j < dof; ++j) {
    RowMatrix Qp = Q, Qm = Q;
    Qp.col(j).array() += h;
    Qm.col(j).array() -= h;
    batch_pair_distances(model, data, Qp, obstacles, pairs, Dp.data(), nullptr);
    batch_pair_distances(model, data, Qm, obstacles, pairs, Dm.data(), nullptr);
    for (int i = 0; i < Q.rows() * P; ++i) {
      const double fd = (Dp[i] - Dm[i]) / (2 * h);
      // A closest pair that switches between two candidates within +-h has a kink: skip those,
      // recognisable by one-sided differences that disagree.
      const double forward = (Dp[i] - D[i]) / h, backward = (D[i] - Dm[i]) / h;
      if (std::abs(forward - backward) > 1e-4) continue;
      EXPECT_NEAR(G[i * dof + j], fd, 1e-6) << "entry " << i << " joint " << j;
      ++checked;
    }
  }
  EXPECT_GT(checked, 0.95 * Q.rows() * P * dof);
}

TEST(BatchDistances, BadInputIsNamed) {
  const RobotModel& model = robot();
  BatchData data(model);
  const std::vector<Obstacle> obstacles = cell();
  Pairs pairs(1, 2);
  pairs << 0, 0;
  double out[64];
  RowMatrix Q = random_configurations(model, 2, 5);
  EXPECT_NE(error_of<ModelError>([&] {
              batch_pair_distances(model, data, RowMatrix::Zero(2, 5), obstacles, pairs, out, nullptr);
            }).find("configurations: expected 6 columns, got 5"),
            std::string::npos);
  Q(1, 3) = std::nan("");
  EXPECT_NE(error_of<ModelError>([&] { batch_pair_distances(model, data, Q, obstacles, pairs, out, nullptr); })
                .find("configurations: row 1 is not finite"),
            std::string::npos);
  Q(1, 3) = 0.0;
  pairs << 0, 7;
  EXPECT_NE(error_of<ModelError>([&] { batch_pair_distances(model, data, Q, obstacles, pairs, out, nullptr); })
                .find("pairs: row 0 (0, 7) is not a (capsule, obstacle) index pair"),
            std::string::npos);
  pairs << 0, 0;
  std::vector<Obstacle> bad = obstacles;
  bad[0].radius = -1.0;
  EXPECT_NE(error_of<ModelError>([&] { batch_pair_distances(model, data, Q, bad, pairs, out, nullptr); })
                .find("sphere radius must be finite and positive"),
            std::string::npos);
}

TEST(LeverArms, BoundTheMotionOfEveryCapsuleEnd) {
  const RobotModel& model = robot();
  const Eigen::VectorXd arms = lever_arms(model);
  ASSERT_EQ(arms.size(), model.dof());
  EXPECT_TRUE((arms.array() > 0.0).all());
  std::mt19937 rng(2);
  RobotData da(model), db(model);
  double tightest = 0.0;  // the largest ratio travel / bound seen: the bound is not loose
  for (int trial = 0; trial < 300; ++trial) {
    const Eigen::VectorXd a = random_configuration(model, rng);
    Eigen::VectorXd b = a;
    const int j = trial % model.dof();
    b[j] += std::uniform_real_distribution<double>(-0.05, 0.05)(rng);  // one joint: the bound is per joint
    forward_kinematics(model, da, a);
    forward_kinematics(model, db, b);
    for (const Capsule& c : model.collision) {
      for (const Vector3d& p : {c.a, c.b}) {
        const double travel = ((db.link_rotation[c.link] * p + db.link_position[c.link]) -
                               (da.link_rotation[c.link] * p + da.link_position[c.link])).norm();
        const double bound = arms.dot((b - a).cwiseAbs()) - c.radius * std::abs(b[j] - a[j]);
        EXPECT_LE(travel, bound + 1e-12);
        if (bound > 0) tightest = std::max(tightest, travel / bound);
      }
    }
  }
  EXPECT_GT(tightest, 0.5);
}

namespace {

// check_path's samples of one step, scanned pair by pair with the scalar path.
struct ScanResult {
  std::vector<double> d, s, g;
};
ScanResult brute_force_scan(const RobotModel& model, const RowMatrix& knots, const std::vector<Obstacle>& obstacles,
                            const Pairs& pairs, double resolution) {
  const Eigen::VectorXd arms = lever_arms(model);
  const int P = static_cast<int>(pairs.rows()), dof = model.dof();
  RobotData data(model);
  ScanResult r;
  for (int k = 0; k + 1 < knots.rows(); ++k) {
    const Eigen::VectorXd a = knots.row(k).transpose(), b = knots.row(k + 1).transpose();
    const int count = std::max(1, static_cast<int>(std::ceil(arms.dot((b - a).cwiseAbs()) / resolution)));
    std::vector<double> best(P, std::numeric_limits<double>::infinity()), where(P, 0.0), grad(P * dof, 0.0);
    for (int i = 0; i <= count; ++i) {
      const double s = static_cast<double>(i) / count;
      const Eigen::VectorXd q = a + s * (b - a);
      forward_kinematics(model, data, q);
      for (int p = 0; p < P; ++p) {
        Eigen::VectorXd g(dof);
        const double d = capsule_distance_gradient(model, data, pairs(p, 0), obstacles[pairs(p, 1)], g).distance;
        if (d < best[p]) {
          best[p] = d;
          where[p] = s;
          for (int j = 0; j < dof; ++j) grad[p * dof + j] = g[j];
        }
      }
    }
    r.d.insert(r.d.end(), best.begin(), best.end());
    r.s.insert(r.s.end(), where.begin(), where.end());
    r.g.insert(r.g.end(), grad.begin(), grad.end());
  }
  return r;
}

}  // namespace

TEST(StepMinima, EqualABruteForceScanOfTheSamples) {
  const RobotModel& model = robot();
  const std::vector<Obstacle> obstacles = cell();
  const Pairs pairs = all_pairs(model, static_cast<int>(obstacles.size()));
  const int P = static_cast<int>(pairs.rows()), dof = model.dof();
  std::mt19937 rng(4);
  RowMatrix knots(7, dof);
  knots.row(0) = random_configuration(model, rng).transpose();
  for (int k = 1; k < knots.rows(); ++k) {
    // Steps of every size, one of them zero (one sample pair: c = 1).
    const double size = k == 3 ? 0.0 : 0.05 * k;
    Eigen::VectorXd step = Eigen::VectorXd::Random(dof) * size;
    knots.row(k) = knots.row(k - 1) + step.transpose();
  }
  const double resolution = 0.01;
  BatchData data(model);
  const int K = static_cast<int>(knots.rows()) - 1;
  std::vector<double> D(K * P), S(K * P), G(K * P * dof);
  step_minima(model, data, knots, obstacles, pairs, resolution, D.data(), S.data(), G.data());
  const ScanResult ref = brute_force_scan(model, knots, obstacles, pairs, resolution);
  int at_an_end = 0, inside = 0;
  for (int i = 0; i < K * P; ++i) {
    ASSERT_NEAR(D[i], ref.d[i], 1e-12) << "step " << i / P << " pair " << i % P;
    ASSERT_EQ(S[i], ref.s[i]) << "step " << i / P << " pair " << i % P;
    for (int j = 0; j < dof; ++j) ASSERT_NEAR(G[i * dof + j], ref.g[i * dof + j], 1e-12);
    (S[i] == 0.0 || S[i] == 1.0 ? at_an_end : inside) += 1;
  }
  EXPECT_GT(at_an_end, 0);  // both kinds of minima occur: the scan includes both ends
  EXPECT_GT(inside, 0);
}

TEST(StepMinima, OneKnotHasNoStepsAndBadInputIsNamed) {
  const RobotModel& model = robot();
  BatchData data(model);
  const std::vector<Obstacle> obstacles = cell();
  Pairs pairs(1, 2);
  pairs << 1, 2;
  double D[8], S[8], G[64];
  RowMatrix knots = RowMatrix::Zero(1, 6);
  EXPECT_EQ(error_of<ModelError>([&] { step_minima(model, data, knots, obstacles, pairs, 0.01, D, S, G); }),
            "(no exception)");
  knots = RowMatrix::Zero(2, 6);
  knots(1, 0) = 0.3;
  auto message = [&](const RowMatrix& k, double resolution) {
    return error_of<ModelError>([&] { step_minima(model, data, k, obstacles, pairs, resolution, D, S, G); });
  };
  EXPECT_NE(message(RowMatrix::Zero(0, 6), 0.01).find("knots: need at least one row"), std::string::npos);
  EXPECT_NE(message(RowMatrix::Zero(3, 4), 0.01).find("knots: expected 6 columns, got 4"), std::string::npos);
  for (const double bad : {0.0, -0.01, std::nan(""), std::numeric_limits<double>::infinity()}) {
    EXPECT_NE(message(knots, bad).find("resolution_m: must be finite and > 0"), std::string::npos) << bad;
  }
  EXPECT_NE(message(knots, 1e-12).find("more than 10^7"), std::string::npos);
  RowMatrix nan_knots = knots;
  nan_knots(1, 2) = std::nan("");
  EXPECT_NE(message(nan_knots, 0.01).find("knots: row 1 is not finite"), std::string::npos);
  pairs << 6, 0;
  EXPECT_NE(message(knots, 0.01).find("pairs: row 0 (6, 0)"), std::string::npos);
}

TEST(StepMinima, TheMaskSkipsStepsAndPairDistancesAtRevisitsTheMinima) {
  const RobotModel& model = robot();
  const std::vector<Obstacle> obstacles = cell();
  const Pairs pairs = all_pairs(model, static_cast<int>(obstacles.size()));
  const int P = static_cast<int>(pairs.rows()), dof = model.dof();
  std::mt19937 rng(8);
  RowMatrix knots(4, dof);
  for (int k = 0; k < 4; ++k) knots.row(k) = random_configuration(model, rng).transpose() * 0.3;
  BatchData data(model);
  std::vector<double> D(3 * P), S(3 * P), G(3 * P * dof), Dm(3 * P), Sm(3 * P), Gm(3 * P * dof, 7.0);
  step_minima(model, data, knots, obstacles, pairs, 0.01, D.data(), S.data(), G.data());
  const bool mask[3] = {false, true, false};
  step_minima(model, data, knots, obstacles, pairs, 0.01, Dm.data(), Sm.data(), Gm.data(), mask);
  for (int i = 0; i < 3 * P; ++i) {
    if (i / P == 1) {
      EXPECT_EQ(Dm[i], D[i]);
      EXPECT_EQ(Sm[i], S[i]);
    } else {
      EXPECT_EQ(Dm[i], std::numeric_limits<double>::infinity());
      EXPECT_EQ(Sm[i], -1.0);
      for (int j = 0; j < dof; ++j) EXPECT_EQ(Gm[i * dof + j], 0.0);
    }
  }
  // Every step's minimum of every pair, revisited at its s (in reverse order: grouping by point
  // must not depend on the order of the entries).
  const int M = 3 * P;
  std::vector<std::int64_t> steps(M), index(M);
  std::vector<double> s(M), Da(M), Ga(M * dof);
  for (int n = 0; n < M; ++n) {
    const int i = M - 1 - n;
    steps[n] = i / P;
    index[n] = i % P;
    s[n] = S[i];
  }
  pair_distances_at(model, data, knots, obstacles, pairs, steps.data(), s.data(), index.data(), M, Da.data(), Ga.data());
  for (int n = 0; n < M; ++n) {
    const int i = M - 1 - n;
    EXPECT_NEAR(Da[n], D[i], 1e-12);
    for (int j = 0; j < dof; ++j) EXPECT_NEAR(Ga[n * dof + j], G[i * dof + j], 1e-12);
  }
  auto message = [&](std::int64_t step, double at, std::int64_t pair) {
    return error_of<ModelError>([&] {
      pair_distances_at(model, data, knots, obstacles, pairs, &step, &at, &pair, 1, Da.data(), Ga.data());
    });
  };
  EXPECT_NE(message(3, 0.5, 0).find("steps: entry 0 is 3, not a step in [0, 3)"), std::string::npos);
  EXPECT_NE(message(0, 1.5, 0).find("s: entry 0 is 1.5"), std::string::npos);
  EXPECT_NE(message(0, std::nan(""), 0).find("s: entry 0"), std::string::npos);
  EXPECT_NE(message(0, 0.5, P).find("pair_index: entry 0"), std::string::npos);
}

TEST(BatchRealTime, NoHeapAllocationOnceTheWorkspaceHasGrown) {
#ifndef WORKCELL_TEST_COUNTS_ALLOCATIONS
  GTEST_SKIP() << "allocation counting needs glibc and no sanitizer";
#else
  const RobotModel& model = robot();
  const std::vector<Obstacle> obstacles = cell();
  const Pairs pairs = all_pairs(model, static_cast<int>(obstacles.size()));
  const int P = static_cast<int>(pairs.rows()), dof = model.dof();
  const RowMatrix Q = random_configurations(model, 10, 9);
  BatchData data(model);
  std::vector<double> D(10 * P), G(10 * P * dof), S(9 * P);
  const double* rows[3] = {&Q(0, 0), &Q(1, 0), &Q(2, 0)};
  auto calls = [&] {
    batch_pair_distances(model, data, Q, obstacles, pairs, D.data(), G.data());
    batch_block_distances(model, data, rows, 3, obstacles, pairs, D.data());
    step_minima(model, data, Q, obstacles, pairs, 0.01, D.data(), S.data(), G.data());
    step_minima(model, data, Q, obstacles, pairs, 0.01, D.data(), S.data(), G.data(), nullptr, 0.1);
    const std::int64_t steps[3] = {0, 4, 4}, index[3] = {1, 0, 5};
    const double at[3] = {0.5, 0.0, 0.25};
    pair_distances_at(model, data, Q, obstacles, pairs, steps, at, index, 3, D.data(), G.data());
  };
  calls();  // the workspace grows to these sizes once
  g_allocations = 0;
  g_counting = true;
  void* probe = std::malloc(16);  // the counter sees an allocation when there is one
  g_counting = false;
  std::free(probe);
  ASSERT_EQ(g_allocations.load(), 1);
  g_allocations = 0;
  g_counting = true;
  calls();
  g_counting = false;
  EXPECT_EQ(g_allocations.load(), 0);
#endif
}

TEST(StepMinima, AboveSkipsOnlyWhatProvablyStaysAbove) {
  const RobotModel& model = robot();
  const std::vector<Obstacle> obstacles = cell();
  const Pairs pairs = all_pairs(model, static_cast<int>(obstacles.size()));
  const int P = static_cast<int>(pairs.rows()), dof = model.dof();
  std::mt19937 rng(21);
  RowMatrix knots(9, dof);
  knots.row(0) = random_configuration(model, rng).transpose();
  for (int k = 1; k < knots.rows(); ++k) {
    knots.row(k) = knots.row(k - 1) + (Eigen::VectorXd::Random(dof) * 0.15).transpose();
  }
  const int K = static_cast<int>(knots.rows()) - 1;
  BatchData data(model);
  std::vector<double> D(K * P), S(K * P), G(K * P * dof), Da(K * P), Sa(K * P), Ga(K * P * dof);
  step_minima(model, data, knots, obstacles, pairs, 0.005, D.data(), S.data(), G.data());
  for (const double above : {0.05, 0.2}) {
    const bool mask[8] = {true, true, false, true, true, true, true, true};
    step_minima(model, data, knots, obstacles, pairs, 0.005, Da.data(), Sa.data(), Ga.data(), mask, above);
    int skipped = 0, sampled = 0;
    for (int i = 0; i < K * P; ++i) {
      if (i / P == 2) {  // the mask still applies
        EXPECT_EQ(Da[i], std::numeric_limits<double>::infinity());
        continue;
      }
      if (Sa[i] == -1.0) {
        ++skipped;
        EXPECT_GT(Da[i], above);       // a bound above the threshold
        EXPECT_LE(Da[i], D[i] + 1e-15) << "entry " << i;  // and a lower bound of the minimum
        for (int j = 0; j < dof; ++j) EXPECT_EQ(Ga[i * dof + j], 0.0);
      } else {
        ++sampled;
        EXPECT_EQ(Da[i], D[i]);
        EXPECT_EQ(Sa[i], S[i]);
        for (int j = 0; j < dof; ++j) EXPECT_EQ(Ga[i * dof + j], G[i * dof + j]);
      }
      if (D[i] <= above) {
        EXPECT_NE(Sa[i], -1.0) << "entry " << i << ": a minimum below `above` was skipped";
      }
    }
    EXPECT_GT(skipped, 0) << above;
    EXPECT_GT(sampled, 0) << above;
  }
  Pairs one(1, 2);
  one << 0, 0;
  double d[8], s[8], g[48];
  EXPECT_NE(error_of<ModelError>([&] {
              step_minima(model, data, knots, obstacles, one, 0.005, d, s, g, nullptr, std::nan(""));
            }).find("above: must not be NaN"),
            std::string::npos);
}

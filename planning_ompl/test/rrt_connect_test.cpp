// RRTConnect on the core's capsule distances: a path found around a ball that blocks the straight
// line, collision-free by the core's own distances sampled far more densely than the planner's
// motion validator; the same seed, the same path; a query without a path answered with kTimeout
// naming its time limit; bad queries and invalid ends refused, naming what is wrong.
#include "workcell/planning_ompl/rrt_connect.hpp"

#include <gtest/gtest.h>

#include <cmath>
#include <functional>
#include <limits>
#include <string>

#include "error_of.hpp"  // core/test
#include "workcell/core/kinematics.hpp"

namespace workcell::planning_ompl {
namespace {

using core::ModelError;
using core::Obstacle;
using core::RobotData;
using core::RobotModel;

const RobotModel& robot() {
  static const RobotModel model = core::load_default_robot_model();
  return model;
}

// A bound on every capsule point's distance from any joint axis: the arm reaches about 0.9 m
// with its tool, so 1.5 m is safe (a larger bound only samples motions more densely).
constexpr double kLeverArm = 1.5;

Eigen::VectorXd configuration(double q1) {
  Eigen::VectorXd q = Eigen::VectorXd::Zero(robot().dof());
  q[0] = q1;
  q[4] = -M_PI / 2;  // tool pointing down
  return q;
}

// Joint 1 swings the tool from -0.6 to 0.6 rad; a 5 cm ball sits where the tool passes at 0.
Query ball_across_the_swing() {
  const RobotModel& model = robot();
  RobotData data(model);
  core::forward_kinematics(model, data, configuration(0.0));
  Obstacle ball;
  ball.type = core::ShapeType::kSphere;
  ball.pose.translation() = core::frame_pose(model, data, model.tool_frame).translation();
  ball.radius = 0.05;
  Query query;
  query.model = &model;
  query.obstacles = {ball};
  query.obstacle_names = {"ball"};
  for (int c = 0; c < static_cast<int>(model.collision.size()); ++c) query.pairs.emplace_back(c, 0);
  query.lower = model.lower_limits();
  query.upper = model.upper_limits();
  query.lever_arms = Eigen::VectorXd::Constant(model.dof(), kLeverArm);
  query.d_min = 0.02;
  return query;
}

// The smallest distance over the query's pairs at q, by the core's capsule_distance.
double clearance(const Query& query, const Eigen::VectorXd& q) {
  RobotData data(*query.model);
  core::forward_kinematics(*query.model, data, q);
  double best = std::numeric_limits<double>::infinity();
  for (const auto& [c, o] : query.pairs) {
    best = std::min(best, core::capsule_distance(*query.model, data, c, query.obstacles[o]).distance);
  }
  return best;
}

// The smallest clearance along the piecewise-linear path, sampled every `travel` m of robot motion.
double clearance_along(const Query& query, const Eigen::MatrixXd& path, double travel) {
  double best = std::numeric_limits<double>::infinity();
  for (int i = 0; i + 1 < path.rows(); ++i) {
    const Eigen::VectorXd a = path.row(i).transpose(), b = path.row(i + 1).transpose();
    const double sweep = query.lever_arms.dot((b - a).cwiseAbs());
    const int n = std::max(1, static_cast<int>(std::ceil(sweep / travel)));
    for (int k = 0; k <= n; ++k) best = std::min(best, clearance(query, a + (b - a) * (static_cast<double>(k) / n)));
  }
  return best;
}

using workcell::testing::error_of;

TEST(RrtConnect, FindsACollisionFreePathAroundABallAcrossTheStraightLine) {
  const Query query = ball_across_the_swing();
  const Eigen::VectorXd start = configuration(-0.6), goal = configuration(0.6);
  Eigen::MatrixXd straight(2, robot().dof());
  straight << start.transpose(), goal.transpose();
  ASSERT_LT(clearance_along(query, straight, 0.001), 0.0);  // the straight line goes through the ball

  Options options;
  options.time_limit_s = 10.0;  // a budget, not a measurement: planning stops once solved
  const PlanResult result = plan(query, start, goal, options);
  ASSERT_TRUE(result.solved()) << result.message;
  EXPECT_STREQ(to_string(result.status), "solved");
  EXPECT_TRUE(result.message.empty());
  ASSERT_GE(result.path.rows(), 3);  // around, not through
  EXPECT_EQ(result.path.row(0).transpose(), start);
  EXPECT_EQ(result.path.row(result.path.rows() - 1).transpose(), goal);
  for (int i = 0; i < result.path.rows(); ++i) {
    for (int j = 0; j < robot().dof(); ++j) {
      EXPECT_GE(result.path(i, j), query.lower[j]);
      EXPECT_LE(result.path(i, j), query.upper[j]);
    }
  }
  // Every motion keeps d_min - resolution / 2 (distance is 1-Lipschitz in the robot's travel),
  // checked at samples 1 mm of travel apart, five times denser than the planner's.
  EXPECT_GE(clearance_along(query, result.path, 0.001), query.d_min - query.resolution_m / 2);
  EXPECT_GE(result.min_clearance_m, query.d_min);
  EXPECT_GT(result.validity_checks, 0);
  EXPECT_GE(result.tree_states, 2);
  EXPECT_GE(result.raw_vertices, result.path.rows());

  // The same seed gives the same path; another seed plans too.
  const PlanResult again = plan(query, start, goal, options);
  EXPECT_EQ(again.path, result.path);
  EXPECT_EQ(again.validity_checks, result.validity_checks);
  options.seed = 7;
  EXPECT_TRUE(plan(query, start, goal, options).solved());
}

TEST(RrtConnect, AQueryWithoutAPathTimesOut) {
  // Only joint 1 may move (the others pinned by the box): the ball blocks the only way.
  Query query = ball_across_the_swing();
  const Eigen::VectorXd start = configuration(-0.6), goal = configuration(0.6);
  query.lower = start.array() - 1e-3;
  query.upper = start.array() + 1e-3;
  query.lower[0] = -1.0;
  query.upper[0] = 1.0;
  Options options;
  options.time_limit_s = 0.3;
  options.range = 0.25;
  const PlanResult result = plan(query, start, goal, options);
  EXPECT_EQ(result.status, PlanStatus::kTimeout);
  EXPECT_FALSE(result.solved());
  EXPECT_NE(result.message.find("no collision-free path within the time limit of 0.3 s"), std::string::npos)
      << result.message;
  EXPECT_EQ(result.path.rows(), 0);
  EXPECT_EQ(result.path.cols(), robot().dof());
  EXPECT_GT(result.tree_states, 2);  // it searched, and the status says why it stopped
}

TEST(RrtConnect, InvalidEndsAreRefusedNamingTheJointOrThePair) {
  const Query query = ball_across_the_swing();
  const Eigen::VectorXd start = configuration(-0.6), goal = configuration(0.6), inside = configuration(0.0);
  std::string msg = error_of([&] { plan(query, inside, goal); });
  EXPECT_EQ(msg.rfind("start: in collision: capsule '", 0), 0u) << msg;
  EXPECT_NE(msg.find("from obstacle 'ball' (d_min 0.02 m)"), std::string::npos) << msg;
  EXPECT_THROW(plan(query, start, inside), InvalidStateError);
  Eigen::VectorXd outside = start;
  outside[0] = 3.5;
  msg = error_of([&] { plan(query, outside, goal); });
  EXPECT_NE(msg.find("start: joint_1 = 3.5 rad is outside its bounds"), std::string::npos) << msg;
}

TEST(RrtConnect, BadQueriesAndOptionsAreRefusedNamingTheArgument) {
  const Eigen::VectorXd start = configuration(-0.6), goal = configuration(0.6);
  auto refused = [&](const std::function<void(Query&, Options&)>& change, Eigen::VectorXd from) {
    Query query = ball_across_the_swing();
    Options options;
    change(query, options);
    try {
      plan(query, from, goal, options);
    } catch (const InvalidStateError& e) {
      return std::string("invalid state, not a bad argument: ") + e.what();
    } catch (const ModelError& e) {
      return std::string(e.what());
    }
    return std::string("(no exception)");
  };
  auto keep = [](Query&, Options&) {};
  EXPECT_NE(refused([](Query& q, Options&) { q.model = nullptr; }, start).find("model"), std::string::npos);
  EXPECT_NE(refused([](Query&, Options& o) { o.seed = 0; }, start).find("seed: must be > 0"), std::string::npos);
  EXPECT_NE(refused([](Query&, Options& o) { o.time_limit_s = -1.0; }, start).find("time_limit_s"), std::string::npos);
  EXPECT_NE(refused([](Query&, Options& o) { o.range = std::nan(""); }, start).find("range"), std::string::npos);
  EXPECT_NE(refused([](Query& q, Options&) { q.lever_arms = Eigen::VectorXd::Ones(5); }, start).find("lever_arms"),
            std::string::npos);
  EXPECT_NE(refused([](Query& q, Options&) { q.lever_arms[2] = 0.0; }, start).find("lever_arms: must be > 0"),
            std::string::npos);
  EXPECT_NE(refused([](Query& q, Options&) { q.upper[1] = q.lower[1]; }, start).find("lower: must be below upper"),
            std::string::npos);
  EXPECT_NE(refused([](Query& q, Options&) { q.obstacle_names.push_back("x"); }, start).find("obstacle_names: 2 names"),
            std::string::npos);
  EXPECT_NE(refused([](Query& q, Options&) { q.pairs.emplace_back(99, 0); }, start).find("pairs: (99, 0)"),
            std::string::npos);
  EXPECT_NE(refused([](Query& q, Options&) { q.d_min = -0.1; }, start).find("d_min"), std::string::npos);
  EXPECT_NE(refused([](Query& q, Options&) { q.resolution_m = 0.0; }, start).find("resolution_m"), std::string::npos);
  EXPECT_NE(refused([](Query& q, Options&) { q.obstacles[0].radius = -1.0; }, start), "(no exception)");
  Eigen::VectorXd nan = start;
  nan[1] = std::nan("");
  EXPECT_NE(refused(keep, nan).find("start"), std::string::npos);
}

}  // namespace
}  // namespace workcell::planning_ompl

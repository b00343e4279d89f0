#include "test_helpers.hpp"
#include "workcell/core/inverse_kinematics.hpp"
#include "workcell/core/kinematics.hpp"

using namespace workcell::core;
using namespace workcell::core::testing;

namespace {
double pose_distance(const Eigen::Isometry3d& a, const Eigen::Isometry3d& b) {
  return (a.translation() - b.translation()).norm();
}
double rotation_distance(const Eigen::Isometry3d& a, const Eigen::Isometry3d& b) {
  return Eigen::AngleAxisd(a.linear() * b.linear().transpose()).angle();
}
}  // namespace

// 10,000 random reachable poses (FK of random configurations): every returned solution reaches
// the pose to < 1e-9 m, and the generating configuration is among the solutions.
TEST(InverseKinematics, RoundTripTenThousandPoses) {
  const RobotModel& m = robot();
  RobotData d(m);
  const AnalyticIk ik(m);
  std::mt19937 rng(42);
  int total_solutions = 0;
  double worst_position = 0.0, worst_rotation = 0.0;
  for (int trial = 0; trial < 10000; ++trial) {
    const Eigen::VectorXd q = random_configuration(m, rng, 1e-3);
    forward_kinematics(m, d, q);
    const Eigen::Isometry3d target = frame_pose(m, d, m.tool_frame);
    const std::vector<IkSolution> solutions = ik.solve_all(target);
    ASSERT_FALSE(solutions.empty()) << "trial " << trial;
    double nearest = 1e9;
    for (const IkSolution& s : solutions) {
      forward_kinematics(m, d, s.q);
      const Eigen::Isometry3d reached = frame_pose(m, d, m.tool_frame);
      worst_position = std::max(worst_position, pose_distance(reached, target));
      worst_rotation = std::max(worst_rotation, rotation_distance(reached, target));
      for (int i = 0; i < 6; ++i) {
        ASSERT_GE(s.q[i], m.joints[i].lower - 1e-9);
        ASSERT_LE(s.q[i], m.joints[i].upper + 1e-9);
      }
      nearest = std::min(nearest, (s.q - q).norm());
    }
    EXPECT_LT(nearest, 1e-6) << "trial " << trial << ": the generating configuration was not found";
    total_solutions += static_cast<int>(solutions.size());
  }
  EXPECT_LT(worst_position, 1e-9);
  EXPECT_LT(worst_rotation, 1e-9);
  RecordProperty("mean_solutions", total_solutions / 10000.0);
}

TEST(InverseKinematics, NearestReturnsTheSeedBranch) {
  const RobotModel& m = robot();
  RobotData d(m);
  const AnalyticIk ik(m);
  Eigen::VectorXd q(6);
  q << 0.2, 0.3, -0.4, 1.0, -0.7, 2.0;
  forward_kinematics(m, d, q);
  VectorJ solution;
  ASSERT_TRUE(ik.solve_nearest(frame_pose(m, d, m.tool_frame), q + Eigen::VectorXd::Constant(6, 0.05), solution));
  EXPECT_LT((solution - q).norm(), 1e-9);
}

TEST(InverseKinematics, UnreachablePoseHasNoSolution) {
  const AnalyticIk ik(robot());
  Eigen::Isometry3d far = Eigen::Isometry3d::Identity();
  far.translation() << 2.0, 0.0, 0.5;
  EXPECT_TRUE(ik.solve_all(far).empty());
  VectorJ q;
  EXPECT_FALSE(ik.solve_nearest(far, Eigen::VectorXd::Zero(6), q));
}

TEST(InverseKinematics, WristSingularPose) {
  const RobotModel& m = robot();
  RobotData d(m);
  const AnalyticIk ik(m);
  Eigen::VectorXd q(6);
  q << 0.1, 0.2, 0.3, 0.0, 0.0, 0.4;  // joint 5 at zero: joints 4 and 6 aligned
  forward_kinematics(m, d, q);
  const Eigen::Isometry3d target = frame_pose(m, d, m.tool_frame);
  const auto solutions = ik.solve_all(target);
  ASSERT_FALSE(solutions.empty());
  for (const auto& s : solutions) {
    forward_kinematics(m, d, s.q);
    EXPECT_LT(pose_distance(frame_pose(m, d, m.tool_frame), target), 1e-9);
  }
}

TEST(InverseKinematics, RefineConvergesFromNearby) {
  const RobotModel& m = robot();
  RobotData d(m);
  const AnalyticIk ik(m);
  Eigen::VectorXd q(6);
  q << -0.5, 0.4, 0.2, -1.0, 0.9, 0.3;
  forward_kinematics(m, d, q);
  const Eigen::Isometry3d target = frame_pose(m, d, m.tool_frame);
  VectorJ start = q + Eigen::VectorXd::Constant(6, 0.02);
  EXPECT_LT(ik.refine(target, start, 30), 1e-12);
}

TEST(InverseKinematics, RejectsNonMatchingRobots) {
  RobotModel m = robot();
  m.joints[1].axis = Eigen::Vector3d::UnitZ();
  EXPECT_THROW(AnalyticIk{m}, ModelError);
  VectorJ q;
  const AnalyticIk ik(robot());
  Eigen::VectorXd bad_seed = Eigen::VectorXd::Constant(6, std::nan(""));
  EXPECT_THROW(ik.solve_nearest(Eigen::Isometry3d::Identity(), bad_seed, q), ModelError);
}

// The joint limits of joints 4 and 6 reach past ±pi: the nearest solution takes the 2*pi turn
// of each joint that is nearest the seed, not the wrapped angle.
TEST(InverseKinematics, NearestTakesTheTurnNearestTheSeed) {
  const RobotModel& m = robot();
  RobotData d(m);
  const AnalyticIk ik(m);
  Eigen::VectorXd q(6);
  q << 0.2, 0.3, -0.4, 3.25, -0.7, 4.0;  // joint 4 above pi, joint 6 above pi
  ASSERT_LT(q[3], m.joints[3].upper);
  forward_kinematics(m, d, q);
  VectorJ solution;
  ASSERT_TRUE(ik.solve_nearest(frame_pose(m, d, m.tool_frame), q + Eigen::VectorXd::Constant(6, 0.05), solution));
  EXPECT_LT((solution - q).norm(), 1e-9);
}

// solve_nearest chooses among the branches and turns without enumerating solve_all's list: it
// must return the element of that list nearest the seed, for seeds near and far. The overload
// with a caller's workspace returns the same as the one with its own.
TEST(InverseKinematics, NearestIsTheNearestOfAllSolutions) {
  const RobotModel& m = robot();
  RobotData d(m), workspace(m);
  const AnalyticIk ik(m);
  std::mt19937 rng(7);
  std::vector<IkSolution> reused;
  for (int trial = 0; trial < 2000; ++trial) {
    const Eigen::VectorXd q = random_configuration(m, rng, 1e-3);
    forward_kinematics(m, d, q);
    const Eigen::Isometry3d target = frame_pose(m, d, m.tool_frame);
    const Eigen::VectorXd seed = trial % 2 == 0 ? Eigen::VectorXd(q + Eigen::VectorXd::Constant(6, 0.3))
                                                : random_configuration(m, rng);
    const std::vector<IkSolution> all = ik.solve_all(target);
    ASSERT_FALSE(all.empty());
    const IkSolution* nearest = &all.front();
    for (const IkSolution& s : all) {
      if ((s.q - seed).squaredNorm() < (nearest->q - seed).squaredNorm()) nearest = &s;
    }
    VectorJ got, got_ws;
    ASSERT_TRUE(ik.solve_nearest(target, seed, got)) << "trial " << trial;
    ASSERT_TRUE(ik.solve_nearest(target, seed, workspace, got_ws)) << "trial " << trial;
    EXPECT_LT((got - nearest->q).norm(), 1e-9) << "trial " << trial;
    EXPECT_EQ(got, got_ws) << "trial " << trial;
    ik.solve_all(target, workspace, reused);
    ASSERT_EQ(reused.size(), all.size()) << "trial " << trial;
    for (std::size_t i = 0; i < all.size(); ++i) EXPECT_EQ(reused[i].q, all[i].q) << "trial " << trial;
  }
}

// refine() reports the pose error it starts from (no step allowed) as |position| and rotation
// angle combined, for small, medium and large (> pi/2) rotation errors.
TEST(InverseKinematics, RefineReportsThePoseError) {
  const RobotModel& m = robot();
  RobotData d(m);
  const AnalyticIk ik(m);
  Eigen::VectorXd q(6);
  q << -0.5, 0.4, 0.2, -1.0, 0.9, 0.3;
  forward_kinematics(m, d, q);
  const Eigen::Isometry3d target = frame_pose(m, d, m.tool_frame);
  for (double offset : {1e-9, 1e-4, 0.3, 1.2, 2.4}) {
    VectorJ start = q;
    start[5] += offset;  // joint 6 turns the tool about its own axis: mostly a rotation error
    start[3] -= 0.5 * offset;
    forward_kinematics(m, d, start);
    const Eigen::Isometry3d at = frame_pose(m, d, m.tool_frame);
    const double expected = std::hypot(pose_distance(at, target), rotation_distance(at, target));
    VectorJ unchanged = start;
    EXPECT_NEAR(ik.refine(target, unchanged, 0), expected, 1e-12 * std::max(1.0, expected)) << "offset " << offset;
    EXPECT_EQ(unchanged, start);
  }
}

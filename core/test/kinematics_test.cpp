#include "test_helpers.hpp"
#include "workcell/core/kinematics.hpp"

using namespace workcell::core;
using namespace workcell::core::testing;

TEST(Kinematics, ZeroPoseFlangeAtDataSheetPosition) {
  RobotData d(robot());
  forward_kinematics(robot(), d, Eigen::VectorXd::Zero(6));
  const Eigen::Isometry3d flange = frame_pose(robot(), d, robot().frame_id("flange"));
  EXPECT_TRUE(flange.translation().isApprox(Eigen::Vector3d(0.55, 0.0, 0.805), 1e-12));
  EXPECT_TRUE(flange.linear().isIdentity(1e-12));
  // tcp: 165.7 mm out of the flange along x, z pointing out.
  const Eigen::Isometry3d tcp = frame_pose(robot(), d, robot().tool_frame);
  EXPECT_NEAR(tcp.translation().x(), 0.7157, 1e-12);
  EXPECT_TRUE(tcp.linear().col(2).isApprox(Eigen::Vector3d::UnitX(), 1e-12));
}

TEST(Kinematics, KnownConfigurations) {
  RobotData d(robot());
  Eigen::VectorXd q = Eigen::VectorXd::Zero(6);
  q[0] = M_PI / 2;  // turn the base: the flange swings to +y
  forward_kinematics(robot(), d, q);
  EXPECT_TRUE(frame_pose(robot(), d, robot().frame_id("flange")).translation().isApprox(Eigen::Vector3d(0, 0.55, 0.805), 1e-12));
  q.setZero();
  q[1] = M_PI / 2;  // joint 2 (+y) forward by 90°: the upper arm lies along +x
  forward_kinematics(robot(), d, q);
  const Eigen::Vector3d p = frame_pose(robot(), d, robot().frame_id("flange")).translation();
  EXPECT_TRUE(p.isApprox(Eigen::Vector3d(0.05 + 0.44 + 0.035, 0, 0.33 - 0.50), 1e-12)) << p.transpose();
}

TEST(Kinematics, JacobianMatchesFiniteDifferences) {
  std::mt19937 rng(7);
  const RobotModel& m = robot();
  RobotData d(m);
  const double h = 1e-6;
  for (int trial = 0; trial < 200; ++trial) {
    const Eigen::VectorXd q = random_configuration(m, rng);
    for (const char* frame : {"tcp", "link_3", "ft_sensor"}) {
      const int f = m.frame_id(frame);
      forward_kinematics(m, d, q);
      Eigen::MatrixXd J(6, 6);
      frame_jacobian(m, d, f, J);
      const Eigen::Isometry3d T0 = frame_pose(m, d, f);
      for (int j = 0; j < 6; ++j) {
        Eigen::VectorXd qp = q, qm = q;
        qp[j] += h;
        qm[j] -= h;
        forward_kinematics(m, d, qp);
        const Eigen::Isometry3d Tp = frame_pose(m, d, f);
        forward_kinematics(m, d, qm);
        const Eigen::Isometry3d Tm = frame_pose(m, d, f);
        const Eigen::Vector3d v = (Tp.translation() - Tm.translation()) / (2 * h);
        const Eigen::AngleAxisd w(Tp.linear() * Tm.linear().transpose());
        const Eigen::Vector3d omega = w.angle() * w.axis() / (2 * h);
        EXPECT_LT((J.col(j).head<3>() - v).norm(), 1e-6) << frame << " column " << j;
        EXPECT_LT((J.col(j).tail<3>() - omega).norm(), 1e-6) << frame << " column " << j;
        (void)T0;
      }
    }
  }
}

TEST(Kinematics, PointJacobianOfBaseIsZero) {
  RobotData d(robot());
  forward_kinematics(robot(), d, Eigen::VectorXd::Constant(6, 0.3));
  Eigen::MatrixXd J = Eigen::MatrixXd::Ones(6, 6);
  point_jacobian(robot(), d, 0, Eigen::Vector3d(0.1, 0.2, 0.3), J);
  EXPECT_TRUE(J.isZero());
  point_jacobian(robot(), d, 2, Eigen::Vector3d(0.1, 0.2, 0.3), J);
  EXPECT_FALSE(J.leftCols(2).isZero());
  EXPECT_TRUE(J.rightCols(4).isZero());
}

#include <Eigen/Eigenvalues>

#include "test_helpers.hpp"
#include "workcell/core/dynamics.hpp"
#include "workcell/core/kinematics.hpp"

using namespace workcell::core;
using namespace workcell::core::testing;

namespace {
// Potential energy of the arm at q (for G = dV/dq).
double potential_energy(const RobotModel& m, RobotData& d, const Eigen::VectorXd& q) {
  forward_kinematics(m, d, q);
  double V = 0.0;
  for (int b = 1; b <= m.dof(); ++b) {
    const Eigen::Vector3d com = d.link_rotation[b] * m.links[b].com + d.link_position[b];
    V -= m.links[b].mass * m.gravity.dot(com);
  }
  return V;
}
}  // namespace

TEST(Dynamics, MassMatrixSymmetricPositiveDefinite) {
  std::mt19937 rng(1);
  RobotData d(robot());
  for (int trial = 0; trial < 500; ++trial) {
    const Eigen::VectorXd q = random_configuration(robot(), rng);
    Eigen::MatrixXd M(6, 6);
    mass_matrix(robot(), d, q, M);
    EXPECT_LT((M - M.transpose()).norm(), 1e-14);
    Eigen::SelfAdjointEigenSolver<Eigen::MatrixXd> eig(M);
    EXPECT_GT(eig.eigenvalues().minCoeff(), 0.0);
  }
}

TEST(Dynamics, RneaEqualsMassCoriolisGravity) {
  std::mt19937 rng(2);
  std::normal_distribution<double> n01;
  RobotData d(robot());
  for (int trial = 0; trial < 500; ++trial) {
    const Eigen::VectorXd q = random_configuration(robot(), rng);
    Eigen::VectorXd qd(6), qdd(6);
    for (int i = 0; i < 6; ++i) { qd[i] = 2 * n01(rng); qdd[i] = 5 * n01(rng); }
    Eigen::VectorXd tau(6), c(6), g(6);
    Eigen::MatrixXd M(6, 6);
    rnea(robot(), d, q, qd, qdd, tau);
    mass_matrix(robot(), d, q, M);
    coriolis_torque(robot(), d, q, qd, c);
    gravity_torque(robot(), d, q, g);
    EXPECT_LT((tau - (M * qdd + c + g)).norm(), 1e-10 * (1 + tau.norm()));
    // The columns of M are RNEA with unit acceleration, no velocity, no gravity.
    Eigen::VectorXd e = Eigen::VectorXd::Zero(6);
    e[trial % 6] = 1.0;
    rnea(robot(), d, q, Eigen::VectorXd::Zero(6), e, tau);
    EXPECT_LT((tau - g - M.col(trial % 6)).norm(), 1e-12);
  }
}

TEST(Dynamics, GravityIsTheGradientOfPotentialEnergy) {
  std::mt19937 rng(3);
  RobotData d(robot());
  for (int trial = 0; trial < 50; ++trial) {
    const Eigen::VectorXd q = random_configuration(robot(), rng);
    Eigen::VectorXd g(6);
    gravity_torque(robot(), d, q, g);
    for (int j = 0; j < 6; ++j) {
      Eigen::VectorXd qp = q, qm = q;
      qp[j] += 1e-6;
      qm[j] -= 1e-6;
      const double dV = (potential_energy(robot(), d, qp) - potential_energy(robot(), d, qm)) / 2e-6;
      EXPECT_NEAR(g[j], dV, 1e-6);
    }
  }
}

TEST(Dynamics, CoriolisSatisfiesPassivity) {
  // q'ᵀ(Ṁ - 2C)q' = 0  <=>  q'ᵀ C q' = ½ q'ᵀ Ṁ q'.
  std::mt19937 rng(4);
  std::normal_distribution<double> n01;
  RobotData d(robot());
  for (int trial = 0; trial < 50; ++trial) {
    const Eigen::VectorXd q = random_configuration(robot(), rng);
    Eigen::VectorXd qd(6);
    for (int i = 0; i < 6; ++i) qd[i] = n01(rng);
    Eigen::VectorXd c(6);
    coriolis_torque(robot(), d, q, qd, c);
    Eigen::MatrixXd Mp(6, 6), Mm(6, 6);
    const double h = 1e-6;
    mass_matrix(robot(), d, q + h * qd, Mp);
    mass_matrix(robot(), d, q - h * qd, Mm);
    const Eigen::MatrixXd Mdot = (Mp - Mm) / (2 * h);
    EXPECT_NEAR(qd.dot(c), 0.5 * qd.dot(Mdot * qd), 1e-6);
  }
}

TEST(Dynamics, MotorTorqueFollowsEquation2_4) {
  const RobotModel& m = robot();
  RobotData d(m);
  Eigen::VectorXd q(6), qd(6), qdd(6);
  q << 0.1, -0.3, 0.4, 0.5, -0.6, 0.7;
  qd << 0.5, -0.4, 0.3, -0.2, 0.1, 0.6;
  qdd << 1.0, 2.0, -1.0, 0.5, -0.5, 3.0;
  Eigen::Matrix<double, 6, 1> f;
  f << 5.0, -3.0, 10.0, 0.2, -0.1, 0.3;
  Eigen::VectorXd tau_m(6), tau(6);
  motor_torque(m, d, q, qd, qdd, f, tau_m);
  rnea(m, d, q, qd, qdd, tau);
  Eigen::MatrixXd J(6, 6);
  forward_kinematics(m, d, q);
  frame_jacobian(m, d, m.tool_frame, J);
  const DriveTrain& dt = m.drive;
  for (int i = 0; i < 6; ++i) {
    const double N = dt.gear_ratio[i];
    const double load = tau[i] + dt.link_viscous[i] * qd[i] + dt.link_coulomb[i] * (qd[i] > 0 ? 1 : -1) + (J.transpose() * f)[i];
    const double expected = dt.motor_inertia[i] * N * qdd[i] + dt.motor_viscous[i] * N * qd[i] +
                            dt.motor_coulomb[i] * (qd[i] > 0 ? 1 : -1) + load / N;
    EXPECT_NEAR(tau_m[i], expected, 1e-12);
  }
  // At rest with no contact the motors hold gravity through the gears only.
  Eigen::VectorXd g(6);
  gravity_torque(m, d, q, g);
  motor_torque(m, d, q, Eigen::VectorXd::Zero(6), Eigen::VectorXd::Zero(6), Eigen::Matrix<double, 6, 1>::Zero(), tau_m);
  EXPECT_LT((tau_m - g.cwiseQuotient(Eigen::VectorXd(dt.gear_ratio))).norm(), 1e-12);
}

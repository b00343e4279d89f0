#include "drive_train.hpp"

#include <cmath>

namespace workcell::sim {

FlexibleDriveTrain::FlexibleDriveTrain(const core::DriveTrain& params) : p_(params) {
  const int n = static_cast<int>(p_.gear_ratio.size());
  q_m_ = Eigen::VectorXd::Zero(n);
  qd_m_ = Eigen::VectorXd::Zero(n);
}

void FlexibleDriveTrain::reset(const Eigen::VectorXd& q_link) {
  for (int i = 0; i < num_axes(); ++i) q_m_[i] = p_.gear_ratio[i] * q_link[i];
  qd_m_.setZero();
}

void FlexibleDriveTrain::link_torque(const Eigen::VectorXd& q, const Eigen::VectorXd& qd, Eigen::VectorXd& tau) const {
  for (int i = 0; i < num_axes(); ++i) {
    const double N = p_.gear_ratio[i];
    const double coupling = p_.joint_stiffness[i] * (q_m_[i] / N - q[i]) + p_.joint_damping[i] * (qd_m_[i] / N - qd[i]);
    tau[i] = coupling - p_.link_viscous[i] * qd[i];
  }
}

void FlexibleDriveTrain::step(double dt, const Eigen::VectorXd& tau_m, const std::vector<bool>& braked,
                              const Eigen::VectorXd& q, const Eigen::VectorXd& qd) {
  for (int i = 0; i < num_axes(); ++i) {
    if (braked[i]) {
      qd_m_[i] = 0.0;
      continue;
    }
    const double N = p_.gear_ratio[i];
    const double coupling = p_.joint_stiffness[i] * (q_m_[i] / N - q[i]) + p_.joint_damping[i] * (qd_m_[i] / N - qd[i]);
    // Eq. (2.2): J_m q_m'' = tau_m - D_m q_m' - F_mc sgn(q_m') - N^-1 coupling.
    const double drive = tau_m[i] - p_.motor_viscous[i] * qd_m_[i] - coupling / N;
    const double v_free = qd_m_[i] + dt * drive / p_.motor_inertia[i];
    const double dv_friction = dt * p_.motor_coulomb[i] / p_.motor_inertia[i];
    if (std::abs(v_free) <= dv_friction) {
      qd_m_[i] = 0.0;  // friction holds the motor
    } else {
      qd_m_[i] = v_free - std::copysign(dv_friction, v_free);
    }
    q_m_[i] += dt * qd_m_[i];
  }
}

double FlexibleDriveTrain::natural_frequency(int i, double link_inertia) const {
  const double N = p_.gear_ratio[i];
  return std::sqrt(p_.joint_stiffness[i] * (1.0 / (N * N * p_.motor_inertia[i]) + 1.0 / link_inertia));
}

}  // namespace workcell::sim

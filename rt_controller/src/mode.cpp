#include "mode.hpp"

#include <Eigen/Cholesky>

namespace workcell::rt {

void joint_velocity(const core::Matrix6J& jacobian, const Vector6d& twist, core::VectorJ& qd) noexcept {
  const Eigen::Matrix<double, 6, 6> A = jacobian * jacobian.transpose() + 1e-4 * Eigen::Matrix<double, 6, 6>::Identity();
  qd = jacobian.transpose() * A.ldlt().solve(twist);
}

void integrate(const core::VectorJ& qd, double dt, Reference& ref) noexcept {
  ref.qdd = (qd - ref.qd) / dt;
  ref.qd = qd;
  ref.q += ref.qd * dt;
}

}  // namespace workcell::rt

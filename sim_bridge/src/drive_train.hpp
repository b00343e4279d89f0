// The motor side of the indirect drive train, eqs. (2.1)–(2.2): per axis a motor inertia behind a
// gear with a compliant joint. The link side is the Bullet multibody; this class integrates the
// motors and gives the torque the gears put on the links.
#pragma once

#include <Eigen/Core>

#include "workcell/core/model.hpp"

namespace workcell::sim {

class FlexibleDriveTrain {
 public:
  explicit FlexibleDriveTrain(const core::DriveTrain& params);

  int num_axes() const { return static_cast<int>(q_m_.size()); }

  // Sets the motors at rest where the links are (q_m = N q): no spring preload.
  void reset(const Eigen::VectorXd& q_link);

  // Joint torque of the gear on the link, K_J (q_m/N - q) + D_J (q_m'/N - q'), minus the link-side
  // friction D_l q' (the Coulomb part F_lc is left to the physics engine, which resolves
  // stiction implicitly).
  void link_torque(const Eigen::VectorXd& q, const Eigen::VectorXd& qd, Eigen::VectorXd& tau_link) const;

  // Advances the motors by dt (semi-implicit Euler) under motor torque tau_m. A braked axis holds
  // its motor still. Coulomb friction F_mc never reverses a motor's velocity within a step
  // (it sticks instead), so the motor neither chatters nor drifts at rest.
  void step(double dt, const Eigen::VectorXd& tau_m, const std::vector<bool>& braked, const Eigen::VectorXd& q,
            const Eigen::VectorXd& qd);

  const Eigen::VectorXd& motor_position() const { return q_m_; }
  const Eigen::VectorXd& motor_velocity() const { return qd_m_; }
  const core::DriveTrain& params() const { return p_; }

  // Natural frequency (rad/s) of axis i as a two-mass system against a link inertia J_l
  // (no damping): w^2 = K_J (1/(N^2 J_m) + 1/J_l).
  double natural_frequency(int axis, double link_inertia) const;

 private:
  core::DriveTrain p_;
  Eigen::VectorXd q_m_, qd_m_;
};

}  // namespace workcell::sim

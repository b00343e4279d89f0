// Rigid-body dynamics of the load side, M(q) q'' + C(q, q') q' + G(q) (eq. 2.5), and the
// motor-side model of the indirect drive train (eqs. 2.3–2.4).
// Preconditions as in kinematics.hpp: sizes match model.dof(), entries finite (unchecked).
#pragma once

#include "workcell/core/model.hpp"

namespace workcell::core {

// Inverse dynamics by the recursive Newton–Euler algorithm: tau = M qdd + C qd + G.
void rnea(const RobotModel& model, RobotData& data, const ConstVectorRef& q, const ConstVectorRef& qd,
          const ConstVectorRef& qdd, Eigen::Ref<Eigen::VectorXd> tau);

// Joint-space inertia matrix M(q) by the composite-rigid-body algorithm (dof x dof, symmetric).
void mass_matrix(const RobotModel& model, RobotData& data, const ConstVectorRef& q,
                 Eigen::Ref<Eigen::MatrixXd> M);

// G(q), gravity torques.
void gravity_torque(const RobotModel& model, RobotData& data, const ConstVectorRef& q,
                    Eigen::Ref<Eigen::VectorXd> g);

// C(q, qd) qd, Coriolis and centrifugal torques (gravity excluded).
void coriolis_torque(const RobotModel& model, RobotData& data, const ConstVectorRef& q,
                     const ConstVectorRef& qd, Eigen::Ref<Eigen::VectorXd> c);

// Motor torque of eqs. (2.3)–(2.4) for a load-side motion (q, qd, qdd) with rigid gears
// (q_m = N q) and an external wrench f_ext = [force; moment] at the tool frame, in the base
// frame (the wrench the environment receives from the robot, as in (2.1)).
void motor_torque(const RobotModel& model, RobotData& data, const ConstVectorRef& q,
                  const ConstVectorRef& qd, const ConstVectorRef& qdd,
                  const Eigen::Matrix<double, 6, 1>& f_ext, Eigen::Ref<Eigen::VectorXd> tau_m);

}  // namespace workcell::core

#include "workcell/core/dynamics.hpp"

#include "workcell/core/inertia.hpp"
#include "workcell/core/kinematics.hpp"

namespace workcell::core {

namespace {

// Recursive Newton–Euler in link frames. Body b = i + 1 is moved by joint i; E = parent_R_b,
// r = joint origin in the parent frame, a = joint axis in the body frame. Gravity enters as an
// upward acceleration of the base. qdd == nullptr means zero acceleration.
void newton_euler(const RobotModel& model, RobotData& d, const ConstVectorRef& qd, const double* qdd,
                  bool with_gravity, Eigen::Ref<Eigen::VectorXd> tau) {
  const int n = model.dof();
  d.omega[0].setZero();
  d.omega_dot[0].setZero();
  d.accel[0] = with_gravity ? Eigen::Vector3d(-model.gravity) : Eigen::Vector3d::Zero();
  for (int i = 0; i < n; ++i) {
    const int b = i + 1;
    const Joint& joint = model.joints[i];
    const Eigen::Matrix3d& E = d.parent_rotation[b];
    const Eigen::Vector3d& r = joint.origin_translation;
    const Eigen::Vector3d& a = joint.axis;
    const Eigen::Vector3d wp = E.transpose() * d.omega[i];
    d.omega[b] = wp + a * qd[i];
    d.omega_dot[b] = E.transpose() * d.omega_dot[i] + wp.cross(a * qd[i]);
    if (qdd) d.omega_dot[b] += a * qdd[i];
    d.accel[b] = E.transpose() * (d.accel[i] + d.omega_dot[i].cross(r) + d.omega[i].cross(d.omega[i].cross(r)));
    const Inertia& I = model.links[b];
    const Eigen::Vector3d acc_com = d.accel[b] + d.omega_dot[b].cross(I.com) + d.omega[b].cross(d.omega[b].cross(I.com));
    d.force[b] = I.mass * acc_com;
    d.moment[b] = I.rotational * d.omega_dot[b] + d.omega[b].cross(I.rotational * d.omega[b]) + I.com.cross(d.force[b]);
  }
  for (int b = n; b >= 1; --b) {
    if (b < n) {
      const Eigen::Matrix3d& E = d.parent_rotation[b + 1];
      const Eigen::Vector3d f_child = E * d.force[b + 1];
      d.moment[b] += E * d.moment[b + 1] + model.joints[b].origin_translation.cross(f_child);
      d.force[b] += f_child;
    }
    tau[b - 1] = model.joints[b - 1].axis.dot(d.moment[b]);
  }
}

}  // namespace

void rnea(const RobotModel& model, RobotData& data, const ConstVectorRef& q, const ConstVectorRef& qd,
          const ConstVectorRef& qdd, Eigen::Ref<Eigen::VectorXd> tau) {
  forward_kinematics(model, data, q);
  newton_euler(model, data, qd, qdd.data(), true, tau);
}

void gravity_torque(const RobotModel& model, RobotData& data, const ConstVectorRef& q,
                    Eigen::Ref<Eigen::VectorXd> g) {
  forward_kinematics(model, data, q);
  data.tau.setZero(model.dof());
  newton_euler(model, data, data.tau, nullptr, true, g);
}

void coriolis_torque(const RobotModel& model, RobotData& data, const ConstVectorRef& q,
                     const ConstVectorRef& qd, Eigen::Ref<Eigen::VectorXd> c) {
  forward_kinematics(model, data, q);
  newton_euler(model, data, qd, nullptr, false, c);
}

// Composite-rigid-body algorithm. Walking from the tip, data.composite[b] is body b with all its
// descendants; the spatial force needed to move joint i = b - 1 at unit speed against it is carried
// up the chain, and its projection on each ancestor's axis gives a row of M.
void mass_matrix(const RobotModel& model, RobotData& data, const ConstVectorRef& q, Eigen::Ref<Eigen::MatrixXd> M) {
  forward_kinematics(model, data, q);
  const int n = model.dof();
  for (int b = 0; b <= n; ++b) data.composite[b] = model.links[b];
  for (int b = n; b >= 1; --b) {
    const int i = b - 1;
    const Inertia& C = data.composite[b];
    const Eigen::Vector3d& a = model.joints[i].axis;
    // Momentum of the composite body for a unit rotation about the joint axis through the origin.
    Eigen::Vector3d f = C.mass * a.cross(C.com);
    Eigen::Vector3d m = C.rotational * a + C.com.cross(f);
    M(i, i) = a.dot(m);
    for (int j = i - 1; j >= 0; --j) {  // carry (f, m) to the frame of body j + 1
      const Eigen::Matrix3d& E = data.parent_rotation[j + 2];
      f = E * f;
      m = E * m + model.joints[j + 1].origin_translation.cross(f);
      M(i, j) = M(j, i) = model.joints[j].axis.dot(m);
    }
    accumulate(data.composite[b - 1],
               transformed(C, data.parent_rotation[b], model.joints[i].origin_translation));
  }
}

// Eqs. (2.3)–(2.4) with rigid gears: q_m = N q, so q_m' = N q' and q_m'' = N q''.
void motor_torque(const RobotModel& model, RobotData& data, const ConstVectorRef& q, const ConstVectorRef& qd,
                  const ConstVectorRef& qdd, const Eigen::Matrix<double, 6, 1>& f_ext, Eigen::Ref<Eigen::VectorXd> tau_m) {
  const int n = model.dof();
  const DriveTrain& dt = model.drive;
  rnea(model, data, q, qd, qdd, tau_m);  // M q'' + C q' + G, load side
  frame_jacobian(model, data, model.tool_frame, data.jacobian);
  auto sgn = [](double x) { return static_cast<double>((x > 0.0) - (x < 0.0)); };
  for (int i = 0; i < n; ++i) {
    const double N = dt.gear_ratio[i];
    const double load = tau_m[i] + dt.link_viscous[i] * qd[i] + dt.link_coulomb[i] * sgn(qd[i]) +
                        data.jacobian.col(i).dot(f_ext);
    const double qd_m = N * qd[i];
    tau_m[i] = dt.motor_inertia[i] * N * qdd[i] + dt.motor_viscous[i] * qd_m + dt.motor_coulomb[i] * sgn(qd_m) + load / N;
  }
}

}  // namespace workcell::core

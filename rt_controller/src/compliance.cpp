#include "compliance.hpp"

#include <Eigen/Eigenvalues>

#include <cmath>
#include <stdexcept>
#include <string>

namespace workcell::rt {
namespace {

void require(bool ok, const char* name, const char* what) {
  if (!ok) throw std::invalid_argument(std::string("Compliance: ") + name + " " + what);
}

// Shifted deadband: keeps the direction, subtracts the threshold from the magnitude.
Eigen::Vector3d deadband(const Eigen::Vector3d& v, double band) {
  const double n = v.norm();
  if (n <= band) return Eigen::Vector3d::Zero();
  return v * ((n - band) / n);
}

// Scales v to at most max_norm; returns true if it did.
bool saturate(Eigen::Ref<Eigen::Vector3d> v, double max_norm) {
  const double n = v.norm();
  if (n <= max_norm) return false;
  v *= max_norm / n;
  return true;
}

}  // namespace

Vector6 wrench_at(const Eigen::Isometry3d& sensor_in_base, const Eigen::Vector3d& tcp_in_base,
                  const Vector6& w_sensor) noexcept {
  const Eigen::Matrix3d& R = sensor_in_base.linear();
  Vector6 w;
  w.head<3>() = R * w_sensor.head<3>();
  // Moment about the TCP = moment about the sensor origin + (sensor - tcp) x f.
  w.tail<3>() = R * w_sensor.tail<3>() + (sensor_in_base.translation() - tcp_in_base).cross(w.head<3>());
  return w;
}

Compliance::Compliance(Params p) : params_(std::move(p)) {
  const Params& q = params_;
  require(q.compliance.allFinite() && (q.compliance.array() >= 0.0).all(), "compliance",
          "must be finite and >= 0 on every axis");
  require(std::isfinite(q.force_deadband) && q.force_deadband >= 0.0, "force_deadband", "must be finite and >= 0");
  require(std::isfinite(q.torque_deadband) && q.torque_deadband >= 0.0, "torque_deadband", "must be finite and >= 0");
  require(std::isfinite(q.max_linear_speed) && q.max_linear_speed > 0.0, "max_linear_speed", "must be finite and > 0");
  require(std::isfinite(q.max_angular_speed) && q.max_angular_speed > 0.0, "max_angular_speed", "must be finite and > 0");
  require(std::isfinite(q.singular_threshold) && q.singular_threshold > 0.0, "singular_threshold", "must be finite and > 0");
  require(std::isfinite(q.max_damping_sq) && q.max_damping_sq > 0.0, "max_damping_sq", "must be finite and > 0");
  require(q.max_joint_velocity.allFinite() && (q.max_joint_velocity.array() > 0.0).all(), "max_joint_velocity",
          "entries must be finite and > 0");
}

Status Compliance::update(const core::Matrix6J& J, const Vector6& wrench, Vector6& twist_lead,
                          core::VectorJ& qd_ref) noexcept {
  const Params& p = params_;
  const Eigen::Index n = J.cols();
  if (n == 0 || !J.allFinite() || !wrench.allFinite()) return Status::kBadInput;
  if (p.max_joint_velocity.size() != 0 && p.max_joint_velocity.size() != n) return Status::kBadInput;

  Vector6 w;
  w.head<3>() = deadband(wrench.head<3>(), p.force_deadband);
  w.tail<3>() = deadband(wrench.tail<3>(), p.torque_deadband);
  if (w.isZero(0.0)) {
    twist_lead.setZero();
    qd_ref.setZero(n);
    return Status::kInactive;
  }

  // (3.12) per unit time: x_dot = C F_E.
  Vector6 twist = p.compliance.cwiseProduct(w);
  bool limited = saturate(twist.head<3>(), p.max_linear_speed);
  limited = saturate(twist.tail<3>(), p.max_angular_speed) || limited;

  // (3.13) with a damped pseudo-inverse J^T (J J^T + l2 I)^-1, through the eigen-decomposition
  // of the 6x6 J J^T (fixed size: no heap); its smallest eigenvalue is s_min^2.
  const Eigen::Matrix<double, 6, 6> JJt = J * J.transpose();
  Eigen::SelfAdjointEigenSolver<Eigen::Matrix<double, 6, 6>> eig(JJt);
  if (eig.info() != Eigen::Success) return Status::kBadInput;
  const Vector6 e = eig.eigenvalues().cwiseMax(0.0);  // ascending
  const double s_min = std::sqrt(e(0));
  double l2 = 0.0;
  if (s_min < p.singular_threshold) {
    const double r = s_min / p.singular_threshold;
    l2 = p.max_damping_sq * (1.0 - r * r);
    limited = true;
  }
  const auto& V = eig.eigenvectors();
  const Vector6 y = V * (V.transpose() * twist).cwiseQuotient((e.array() + l2).matrix());
  core::VectorJ qd = J.transpose() * y;

  // Per-joint limits: one common factor so the joint motion keeps its direction.
  if (p.max_joint_velocity.size() == n) {
    const double ratio = (qd.cwiseAbs().cwiseQuotient(p.max_joint_velocity)).maxCoeff();
    if (ratio > 1.0) {
      qd /= ratio;
      twist /= ratio;
      limited = true;
    }
  }
  twist_lead = twist;
  qd_ref = qd;
  return limited ? Status::kLimited : Status::kOk;
}

}  // namespace workcell::rt

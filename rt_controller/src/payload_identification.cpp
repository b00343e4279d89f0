#include "payload_identification.hpp"

#include <Eigen/Geometry>
#include <Eigen/LU>
#include <Eigen/SVD>

#include <cmath>
#include <fstream>
#include <limits>
#include <sstream>
#include <stdexcept>

#include "workcell/core/atomic_file.hpp"
#include "workcell/core/config.hpp"

namespace workcell::rt {
namespace {

// Smallest accepted ratio of the smallest to the largest singular value of a (column-normalised)
// regressor. Below it the poses are so alike that the noise, amplified by sigma_max/sigma_min,
// swamps the estimate: with 1e-2, roughly less than half a degree of orientation spread.
constexpr double kMinSingularRatio = 1e-2;
// Below this weight the centre of mass is meaningless (r_P multiplies f_P in (3.18)).
constexpr double kMinPayloadForce = 1e-2;  // N

Eigen::Matrix3d skew(const Eigen::Vector3d& v) {
  Eigen::Matrix3d s;
  s << 0, -v.z(), v.y(), v.z(), 0, -v.x(), -v.y(), v.x(), 0;
  return s;
}

// A unit direction for a message: rounding noise cleared, sign chosen so the largest entry is
// positive (a null direction has no sign).
std::string vec_str(Eigen::Vector3d v) {
  Eigen::Index big = 0;
  v.cwiseAbs().maxCoeff(&big);
  if (v(big) < 0.0) v = -v;
  for (int i = 0; i < 3; ++i) {
    if (std::abs(v(i)) < 1e-9) v(i) = 0.0;
  }
  std::ostringstream o;
  o.precision(3);
  o << "(" << v.x() << ", " << v.y() << ", " << v.z() << ")";
  return o.str();
}

// Least-squares solution of A x = b; throws if A (after scaling its columns by col_scale, so
// that the rank test does not depend on units) is too close to rank-deficient, with the
// unobservable direction of the first three unknowns handed to `describe`.
template <typename Describe>
Eigen::Matrix<double, 6, 1> solve_checked(const Eigen::MatrixXd& A, const Eigen::VectorXd& b,
                                          const Eigen::Matrix<double, 6, 1>& col_scale,
                                          Describe describe) {
  const Eigen::MatrixXd As = A * col_scale.asDiagonal();
  Eigen::JacobiSVD<Eigen::MatrixXd> svd(As, Eigen::ComputeThinU | Eigen::ComputeThinV);
  const auto& s = svd.singularValues();  // descending
  if (!(s(5) >= kMinSingularRatio * s(0))) {
    // The right singular vector of the smallest singular value is the combination of unknowns
    // the data cannot see; its first three entries give the direction in the first quantity.
    Eigen::Vector3d dir = svd.matrixV().col(5).head<3>();
    if (dir.norm() > 1e-9) dir.normalize();
    throw std::invalid_argument(describe(dir));
  }
  return col_scale.asDiagonal() * svd.solve(b);
}

}  // namespace

PayloadEstimate identify_payload(const std::vector<Eigen::Matrix3d>& sensor_rotations,
                                 const std::vector<Wrench>& wrenches, double gravity) {
  const std::size_t n = sensor_rotations.size();
  if (n != wrenches.size()) {
    throw std::invalid_argument("identify_payload: " + std::to_string(n) +
                                " sensor_rotations but " + std::to_string(wrenches.size()) +
                                " wrenches (one averaged wrench per pose)");
  }
  if (n < 3) {
    throw std::invalid_argument("identify_payload: " + std::to_string(n) +
                                " poses, need at least 3 distinct orientations");
  }
  if (!(std::isfinite(gravity) && gravity > 0.0)) {
    throw std::invalid_argument("identify_payload: gravity must be finite and > 0");
  }
  for (std::size_t i = 0; i < n; ++i) {
    const Eigen::Matrix3d& R = sensor_rotations[i];
    const std::string at = "[" + std::to_string(i) + "]";
    if (!R.allFinite()) throw std::invalid_argument("identify_payload: sensor_rotations" + at + " is not finite");
    if (!wrenches[i].allFinite()) throw std::invalid_argument("identify_payload: wrenches" + at + " is not finite");
    if ((R.transpose() * R - Eigen::Matrix3d::Identity()).norm() > 1e-6 || R.determinant() < 0.0) {
      throw std::invalid_argument("identify_payload: sensor_rotations" + at +
                                  " is not a rotation matrix (R^T R != I or det < 0)");
    }
  }

  // (3.16): [R_i^T  I] [f_P; f_B] = f_i, stacked over the poses; (3.17) by least squares.
  Eigen::MatrixXd A(3 * n, 6);
  Eigen::VectorXd b(3 * n);
  for (std::size_t i = 0; i < n; ++i) {
    A.block<3, 3>(3 * i, 0) = sensor_rotations[i].transpose();
    A.block<3, 3>(3 * i, 3).setIdentity();
    b.segment<3>(3 * i) = wrenches[i].head<3>();
  }
  const Eigen::Matrix<double, 6, 1> fx = solve_checked(
      A, b, Eigen::Matrix<double, 6, 1>::Ones(), [](const Eigen::Vector3d& dir) {
        return "identify_payload: poses too alike: the payload weight f_P along base direction " +
               vec_str(dir) +
               " cannot be told apart from the force bias f_B; add poses that tilt the sensor "
               "about different axes";
      });

  PayloadEstimate est;
  est.poses = static_cast<int>(n);
  est.gravity_force = fx.head<3>();
  est.force_bias = fx.tail<3>();
  est.mass = est.gravity_force.norm() / gravity;
  const double fp = est.gravity_force.norm();
  if (fp < kMinPayloadForce) {
    throw std::invalid_argument("identify_payload: estimated payload weight " + std::to_string(fp) +
                                " N is ~0, so its centre of mass r_P is unobservable");
  }

  // (3.18)-(3.20): tau_i = r_P x (R_i^T f_P) + tau_B = -[(R_i^T f_P) x] r_P + tau_B.
  // The thesis writes [f_P x] for this block; the sensor sees f_P rotated by R_i^T.
  for (std::size_t i = 0; i < n; ++i) {
    A.block<3, 3>(3 * i, 0) = -skew(sensor_rotations[i].transpose() * est.gravity_force);
    b.segment<3>(3 * i) = wrenches[i].tail<3>();
  }
  Eigen::Matrix<double, 6, 1> scale;
  scale << Eigen::Vector3d::Constant(1.0 / fp), Eigen::Vector3d::Ones();  // r_P columns ~ unit gravity
  const Eigen::Matrix<double, 6, 1> tx = solve_checked(A, b, scale, [](const Eigen::Vector3d& dir) {
    return "identify_payload: poses too alike: the centre of mass r_P along sensor direction " +
           vec_str(dir) +
           " cannot be told apart from the torque bias tau_B; gravity must point along at least "
           "three non-collinear directions in the sensor frame";
  });
  est.com = tx.head<3>();
  est.torque_bias = tx.tail<3>();

  double ef = 0.0, et = 0.0;
  for (std::size_t i = 0; i < n; ++i) {
    const Wrench e = external_wrench(est, sensor_rotations[i], wrenches[i]);
    ef += e.head<3>().squaredNorm();
    et += e.tail<3>().squaredNorm();
  }
  est.force_residual_rms = std::sqrt(ef / n);
  est.torque_residual_rms = std::sqrt(et / n);
  return est;
}

Wrench external_wrench(const PayloadEstimate& est, const Eigen::Matrix3d& R,
                       const Wrench& measured) noexcept {
  const Eigen::Vector3d f_p = R.transpose() * est.gravity_force;  // payload weight, sensor frame
  Wrench out;
  out.head<3>() = measured.head<3>() - f_p - est.force_bias;
  out.tail<3>() = measured.tail<3>() - est.com.cross(f_p) - est.torque_bias;
  return out;
}

// ---------------------------------------------------------------------------------------------
// File format

namespace {

void put_vec(std::ostream& o, const char* key, const Eigen::Vector3d& v, const char* comment) {
  o << key << ": [" << v.x() << ", " << v.y() << ", " << v.z() << "]  # " << comment << "\n";
}

}  // namespace

void save_payload(const std::string& path, const PayloadEstimate& est) {
  std::ostringstream o;
  o.precision(17);  // round-trips a double exactly
  o << "# F/T sensor payload identification (thesis eqs. 3.14-3.20)\n";
  put_vec(o, "gravity_force", est.gravity_force, "f_P, base frame, N");
  o << "mass: " << est.mass << "  # kg, |f_P| / g\n";
  put_vec(o, "com", est.com, "r_P, sensor frame, m");
  put_vec(o, "force_bias", est.force_bias, "f_B, sensor frame, N");
  put_vec(o, "torque_bias", est.torque_bias, "tau_B, sensor frame, N.m");
  o << "force_residual_rms: " << est.force_residual_rms << "  # N\n";
  o << "torque_residual_rms: " << est.torque_residual_rms << "  # N.m\n";
  o << "poses: " << est.poses << "\n";
  write_file_atomically(path, o.str());  // a killed ft_calibrate leaves the old file, not half a new one
}

PayloadEstimate load_payload(const std::string& path) {
  const config::Document doc(path);
  const config::Section r = doc.root();
  auto vec3 = [&](const char* key) {
    const std::vector<double> v = r.numbers(key, 3);
    return Eigen::Vector3d(v[0], v[1], v[2]);
  };
  PayloadEstimate est;
  est.gravity_force = vec3("gravity_force");
  est.mass = r.number_in("mass", 0.0, std::numeric_limits<double>::infinity());
  est.com = vec3("com");
  est.force_bias = vec3("force_bias");
  est.torque_bias = vec3("torque_bias");
  est.force_residual_rms = r.number("force_residual_rms");
  est.torque_residual_rms = r.number("torque_residual_rms");
  est.poses = r.integer("poses");
  if (est.poses < 3) r.fail("poses", "must be an integer >= 3");
  r.finish();
  return est;
}

}  // namespace workcell::rt

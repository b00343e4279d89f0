// Analytic IK for a six-axis arm whose joint 1 turns about z, joints 2–3 about y (a planar
// shoulder–elbow pair with a shoulder offset a1 along x), and joints 4–6 about x, y, x through one
// point (the spherical wrist centre). Axis directions (+/-) are read from the model as signs s_i,
// so θ_i = s_i q_i is the rotation about the positive axis.
//
// Geometry (metres, from the joint origins): d1 = height of joint 2 above the base, a1 = shoulder
// offset, a2 = upper arm, (D, a3) = wrist centre in the link-3 frame, d6 = wrist centre to link 6.
//
// Position: the wrist centre p_w = p_6 - d6 x_6 fixes θ1 (two shoulder branches), then the
// shoulder–wrist distance fixes θ3 through the law of cosines (two elbow branches), then θ2.
// Orientation: R_3^T R_6 = Rx(θ4) Ry(θ5) Rx(θ6), an X–Y–X Euler decomposition (two wrist branches).
#include "workcell/core/inverse_kinematics.hpp"

#include <cmath>

#include "workcell/core/kinematics.hpp"

namespace workcell::core {

namespace {

constexpr double kPi = 3.14159265358979323846;

double wrap(double a) {  // to (-pi, pi]
  a = std::fmod(a + kPi, 2.0 * kPi);
  if (a <= 0.0) a += 2.0 * kPi;
  return a - kPi;
}

Eigen::Matrix3d rot_y(double t) { return Eigen::AngleAxisd(t, Eigen::Vector3d::UnitY()).toRotationMatrix(); }
Eigen::Matrix3d rot_z(double t) { return Eigen::AngleAxisd(t, Eigen::Vector3d::UnitZ()).toRotationMatrix(); }

// 6-D pose error (position; rotation vector), both in the base frame.
Eigen::Matrix<double, 6, 1> pose_error(const Eigen::Isometry3d& target, const Eigen::Isometry3d& current) {
  Eigen::Matrix<double, 6, 1> e;
  e.head<3>() = target.translation() - current.translation();
  const Eigen::AngleAxisd aa(target.linear() * current.linear().transpose());
  e.tail<3>() = aa.angle() * aa.axis();
  return e;
}

}  // namespace

AnalyticIk::AnalyticIk(const RobotModel& model) : model_(model) {
  auto fail = [&](const std::string& why) {
    throw ModelError("analytic IK: robot '" + model.name + "' is not a shoulder-offset, spherical-wrist six-axis arm: " + why);
  };
  if (model.dof() != 6) fail("it has " + std::to_string(model.dof()) + " joints");
  const int axis_index[6] = {2, 1, 1, 0, 1, 0};  // z, y, y, x, y, x
  for (int i = 0; i < 6; ++i) {
    const Joint& j = model.joints[i];
    if (!j.origin_rotation.isIdentity(1e-12)) fail(j.name + " has a rotated origin");
    const Eigen::Vector3d& a = j.axis;
    const int k = axis_index[i];
    if (std::abs(std::abs(a[k]) - 1.0) > 1e-12) fail(j.name + " does not turn about the expected axis");
    sign_[i] = a[k] > 0 ? 1.0 : -1.0;
  }
  const auto& o = [&](int i) -> const Eigen::Vector3d& { return model.joints[i].origin_translation; };
  const auto zero = [](double v) { return std::abs(v) < 1e-12; };
  if (!(zero(o(0).x()) && zero(o(0).y()))) fail("joint_1 is not on the base z axis");
  if (!(zero(o(1).y()) && zero(o(1).z()))) fail("joint_2 is not offset along x only");
  if (!(zero(o(2).x()) && zero(o(2).y()))) fail("joint_3 is not above joint_2");
  if (!zero(o(3).y()) || !zero(o(4).y()) || !zero(o(4).z())) fail("the wrist axes do not meet in the arm plane");
  if (!(zero(o(5).y()) && zero(o(5).z()))) fail("joint_6 is not on the joint_4 axis");
  d1_ = o(0).z();
  a1_ = o(1).x();
  a2_ = o(2).z();
  a3_ = o(3).z();
  d4_ = o(3).x() + o(4).x();
  d6_ = o(5).x();
  const Frame& tool = model.frames[model.tool_frame];
  if (tool.link != 6) fail("the tool frame '" + tool.name + "' is not on the last link");
  flange_to_tool_ = tool.placement;
}

std::vector<IkSolution> AnalyticIk::solve_all(const Eigen::Isometry3d& target) const {
  std::vector<IkSolution> out;
  const Eigen::Isometry3d T6 = target * flange_to_tool_.inverse();
  const Eigen::Matrix3d R6 = T6.linear();
  const Eigen::Vector3d pw = T6.translation() - d6_ * R6.col(0);

  const double rho3 = std::hypot(d4_, a3_), phi = std::atan2(d4_, a3_);
  const VectorJ lower = model_.lower_limits(), upper = model_.upper_limits();
  for (int shoulder = 0; shoulder < 2; ++shoulder) {
    const bool front = shoulder == 0;
    double th1 = std::atan2(pw.y(), pw.x()) + (front ? 0.0 : kPi);
    if (std::hypot(pw.x(), pw.y()) < 1e-12) th1 = front ? 0.0 : kPi;  // on the joint-1 axis: any θ1 works
    const double r = pw.x() * std::cos(th1) + pw.y() * std::sin(th1) - a1_;
    const double z = pw.z() - d1_;
    const double k = (r * r + z * z - a2_ * a2_ - d4_ * d4_ - a3_ * a3_) / (2.0 * a2_);
    if (std::abs(k) > rho3 * (1.0 + 1e-12)) continue;  // out of reach in this branch
    const double c = std::acos(std::clamp(k / rho3, -1.0, 1.0));
    for (int elbow = 0; elbow < 2; ++elbow) {
      const double th3 = (elbow == 0 ? c : -c) - phi;
      const double wx = d4_ * std::cos(th3) + a3_ * std::sin(th3);
      const double wz = a2_ - d4_ * std::sin(th3) + a3_ * std::cos(th3);
      const double th2 = std::atan2(wz, wx) - std::atan2(z, r);
      const Eigen::Matrix3d R3 = rot_z(th1) * rot_y(th2 + th3);
      const Eigen::Matrix3d W = R3.transpose() * R6;  // = Rx(θ4) Ry(θ5) Rx(θ6)
      const double s5 = std::hypot(W(0, 1), W(0, 2));
      for (int flip = 0; flip < 2; ++flip) {
        double th4, th5, th6;
        if (s5 < 1e-10) {  // wrist singular: only θ4 + θ6 is fixed; put it all on θ6
          if (flip == 1) break;
          th4 = 0.0;
          th5 = W(0, 0) > 0 ? 0.0 : kPi;
          th6 = std::atan2(W(2, 1), W(1, 1));
          if (th5 != 0.0) th6 = std::atan2(-W(2, 1), -W(1, 1));
        } else {
          const double s = flip == 0 ? 1.0 : -1.0;
          th5 = std::atan2(s * s5, W(0, 0));
          th4 = std::atan2(s * W(1, 0), -s * W(2, 0));
          th6 = std::atan2(s * W(0, 1), s * W(0, 2));
        }
        const double theta[6] = {th1, th2, th3, th4, th5, th6};
        VectorJ q(6);
        for (int i = 0; i < 6; ++i) q[i] = wrap(sign_[i] * theta[i]);
        // Every 2π turn of each joint that fits in its limits is a distinct solution.
        std::vector<VectorJ> variants{q};
        for (int i = 0; i < 6; ++i) {
          std::vector<VectorJ> next;
          for (const VectorJ& v : variants) {
            for (double turn : {0.0, 2.0 * kPi, -2.0 * kPi}) {
              VectorJ w = v;
              w[i] += turn;
              if (w[i] >= lower[i] - 1e-12 && w[i] <= upper[i] + 1e-12) next.push_back(w);
            }
          }
          variants.swap(next);
        }
        for (VectorJ& v : variants) {
          refine(target, v, 3);
          out.push_back({v, front, elbow == 0, flip == 1});
        }
      }
    }
  }
  return out;
}

bool AnalyticIk::solve_nearest(const Eigen::Isometry3d& target, const ConstVectorRef& seed, VectorJ& q) const {
  check_joint_vector(model_, seed, "IK seed");
  double best = std::numeric_limits<double>::infinity();
  for (const IkSolution& s : solve_all(target)) {
    const double d = (s.q - seed).squaredNorm();
    if (d < best) {
      best = d;
      q = s.q;
    }
  }
  return std::isfinite(best);
}

double AnalyticIk::refine(const Eigen::Isometry3d& target, VectorJ& q, int max_iterations, double damping) const {
  RobotData data(model_);
  Matrix6J J(6, model_.dof());
  double err = 0.0;
  for (int it = 0;; ++it) {
    forward_kinematics(model_, data, q);
    const Eigen::Matrix<double, 6, 1> e = pose_error(target, frame_pose(model_, data, model_.tool_frame));
    err = e.norm();
    if (err < 1e-14 || it >= max_iterations) break;
    frame_jacobian(model_, data, model_.tool_frame, J);
    const Eigen::Matrix<double, 6, 6> A = J * J.transpose() + damping * damping * Eigen::Matrix<double, 6, 6>::Identity();
    q += J.transpose() * A.ldlt().solve(e);
  }
  return err;
}

}  // namespace workcell::core

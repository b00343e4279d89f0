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
//
// Polishing: the closed form is exact up to rounding, but acos and the Euler decomposition amplify
// rounding near the reach boundary and the wrist singularity. Each branch is therefore checked once
// by the model's forward kinematics, and polished by Newton steps (refine) when its pose error is
// above 1e-13; its 2π turns (same pose) share that check.
#include "workcell/core/inverse_kinematics.hpp"

#include <algorithm>
#include <cmath>
#include <limits>

#include "workcell/core/kinematics.hpp"

namespace workcell::core {

namespace {

constexpr double kPi = 3.14159265358979323846;
constexpr double kTwoPi = 2.0 * kPi;
// solve_all / solve_nearest polish a branch by Newton steps only when its pose error is above
// this, with at most this many steps.
constexpr double kAnalyticTolerance = 1e-13;
constexpr int kPolishIterations = 3;
constexpr double kPolishDamping = 1e-6;
constexpr double kLimitSlack = 1e-12;  // rad a solution may lie outside a joint limit

double wrap(double a) {  // to (-pi, pi]
  // The analytic angles are within one turn of the range; fmod only for anything else.
  if (a > kPi) {
    a -= kTwoPi;
  } else if (a <= -kPi) {
    a += kTwoPi;
  }
  if (a > kPi || a <= -kPi) {
    a = std::fmod(a + kPi, kTwoPi);
    if (a <= 0.0) a += kTwoPi;
    a -= kPi;
  }
  return a;
}

// Rotation vector (angle * axis) of the rotation matrix R.
Eigen::Vector3d rotation_vector(const Eigen::Matrix3d& R) {
  const Eigen::Vector3d v(R(2, 1) - R(1, 2), R(0, 2) - R(2, 0), R(1, 0) - R(0, 1));  // 2 sin(θ) axis
  const double c = 0.5 * (R.trace() - 1.0);                                            // cos(θ)
  if (c > 0.0) {  // θ < π/2: the skew part alone is well conditioned
    const double s = 0.5 * v.norm();  // sin(θ)
    // θ / sin(θ); its series below 1e-6 (the next term, 3 s^4 / 40, is below 1e-24).
    const double f = s < 1e-6 ? 1.0 + s * s / 6.0 : std::atan2(s, c) / s;
    return 0.5 * f * v;
  }
  const Eigen::AngleAxisd aa(R);
  return aa.angle() * aa.axis();
}

// 6-D pose error (position; rotation vector), both in the base frame.
Eigen::Matrix<double, 6, 1> pose_error(const Eigen::Isometry3d& target, const Eigen::Isometry3d& current) {
  Eigen::Matrix<double, 6, 1> e;
  e.head<3>() = target.translation() - current.translation();
  e.tail<3>() = rotation_vector(target.linear() * current.linear().transpose());
  return e;
}

// The 2*pi turns (0, +2*pi, -2*pi, in that order) of each joint of q that keep it within its
// limits. A 2*pi turn does not change the pose, so every combination is a solution.
struct Turns {
  std::array<std::array<double, 3>, kMaxDof> turn;
  std::array<int, kMaxDof> count;
  int n = 0;

  // False when some joint has no admissible turn (the branch is outside the limits).
  bool compute(const VectorJ& q, const VectorJ& lower, const VectorJ& upper) {
    n = static_cast<int>(q.size());
    for (int i = 0; i < n; ++i) {
      count[i] = 0;
      for (double t : {0.0, kTwoPi, -kTwoPi}) {
        const double w = q[i] + t;
        if (w >= lower[i] - kLimitSlack && w <= upper[i] + kLimitSlack) turn[i][count[i]++] = t;
      }
      if (count[i] == 0) return false;
    }
    return true;
  }

  int combinations() const {
    int c = 1;
    for (int i = 0; i < n; ++i) c *= count[i];
    return c;
  }
};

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
  lower_ = model.lower_limits();
  upper_ = model.upper_limits();
}

int AnalyticIk::branches(const Eigen::Isometry3d& target, std::array<IkSolution, 8>& out) const {
  // Every angle below enters through its cosine and sine, which are computed from the geometry
  // (products, square roots) rather than by trigonometric functions of the angle: one atan2 or
  // acos per angle that is output, none per rotation matrix.
  int count = 0;
  const Eigen::Isometry3d T6 = target * flange_to_tool_.inverse();
  const Eigen::Matrix3d R6 = T6.linear();
  const Eigen::Vector3d pw = T6.translation() - d6_ * R6.col(0);

  // (D, a3) = rho3 (sin φ, cos φ): the wrist centre in the link-3 frame, from the elbow.
  const double rho3 = std::hypot(d4_, a3_), phi = std::atan2(d4_, a3_);
  const double cphi = a3_ / rho3, sphi = d4_ / rho3;
  const double rho1 = std::hypot(pw.x(), pw.y());
  double th1_front = 0.0, c1_front = 1.0, s1_front = 0.0;  // on the joint-1 axis: any θ1 works
  if (rho1 >= 1e-12) {
    th1_front = std::atan2(pw.y(), pw.x());
    c1_front = pw.x() / rho1;
    s1_front = pw.y() / rho1;
  }
  for (int shoulder = 0; shoulder < 2; ++shoulder) {
    const bool front = shoulder == 0;
    // The back branch is the front one turned by π about the base z axis.
    const double th1 = front ? th1_front : th1_front + kPi;
    const double c1 = front ? c1_front : -c1_front, s1 = front ? s1_front : -s1_front;
    const double r = pw.x() * c1 + pw.y() * s1 - a1_;  // wrist centre in the arm plane (r, z) from joint 2
    const double z = pw.z() - d1_;
    const double k = (r * r + z * z - a2_ * a2_ - d4_ * d4_ - a3_ * a3_) / (2.0 * a2_);
    if (std::abs(k) > rho3 * (1.0 + 1e-12)) continue;  // out of reach in this branch
    // k = rho3 cos(θ3 + φ): θ3 = ±c - φ.
    const double cc = std::clamp(k / rho3, -1.0, 1.0), sc = std::sqrt(1.0 - cc * cc);
    const double c = std::acos(cc);
    for (int elbow = 0; elbow < 2; ++elbow) {
      const double sign = elbow == 0 ? 1.0 : -1.0;
      const double th3 = sign * c - phi;
      const double c3 = cc * cphi + sign * sc * sphi, s3 = sign * sc * cphi - cc * sphi;
      // The wrist centre from joint 2 in the link-2 frame at θ2 = 0, (wx, wz), turned by θ2 onto (r, z):
      // θ2 = atan2(wz, wx) - atan2(z, r), the angle of (wx + i wz)(r - i z).
      const double wx = d4_ * c3 + a3_ * s3;
      const double wz = a2_ - d4_ * s3 + a3_ * c3;
      const double x2 = wx * r + wz * z, y2 = wz * r - wx * z;
      const double th2 = std::atan2(y2, x2);
      const double h2 = std::sqrt(x2 * x2 + y2 * y2);
      const double c2 = h2 > 0.0 ? x2 / h2 : 1.0, s2 = h2 > 0.0 ? y2 / h2 : 0.0;
      const double c23 = c2 * c3 - s2 * s3, s23 = s2 * c3 + c2 * s3;
      Eigen::Matrix3d R3;  // Rz(θ1) Ry(θ2 + θ3)
      R3 << c1 * c23, -s1, c1 * s23,
            s1 * c23, c1, s1 * s23,
            -s23, 0.0, c23;
      const Eigen::Matrix3d W = R3.transpose() * R6;  // = Rx(θ4) Ry(θ5) Rx(θ6)
      const double s5 = std::sqrt(W(0, 1) * W(0, 1) + W(0, 2) * W(0, 2));
      // The two wrist branches: (θ4, θ5, θ6) and (θ4 + π, -θ5, θ6 + π).
      double th4 = 0.0, th5 = 0.0, th6 = 0.0;
      const bool singular = s5 < 1e-10;
      if (singular) {  // wrist singular: only θ4 + θ6 is fixed; put it all on θ6
        th5 = W(0, 0) > 0 ? 0.0 : kPi;
        th6 = th5 == 0.0 ? std::atan2(W(2, 1), W(1, 1)) : std::atan2(-W(2, 1), -W(1, 1));
      } else {
        th5 = std::atan2(s5, W(0, 0));
        th4 = std::atan2(W(1, 0), -W(2, 0));
        th6 = std::atan2(W(0, 1), W(0, 2));
      }
      for (int flip = 0; flip < (singular ? 1 : 2); ++flip) {
        const double theta[6] = {th1, th2, th3, flip == 0 ? th4 : th4 + kPi, flip == 0 ? th5 : -th5,
                                 flip == 0 ? th6 : th6 + kPi};
        IkSolution& b = out[count++];
        b.q.resize(6);
        for (int i = 0; i < 6; ++i) b.q[i] = wrap(sign_[i] * theta[i]);
        b.front = front;
        b.elbow_up = elbow == 0;
        b.wrist_flip = flip == 1;
      }
    }
  }
  return count;
}

std::vector<IkSolution> AnalyticIk::solve_all(const Eigen::Isometry3d& target) const {
  RobotData data(model_);
  std::vector<IkSolution> out;
  solve_all(target, data, out);
  return out;
}

void AnalyticIk::solve_all(const Eigen::Isometry3d& target, RobotData& data, std::vector<IkSolution>& out) const {
  out.clear();
  std::array<IkSolution, 8> branch;
  const int nb = branches(target, branch);
  // The turns are chosen on the analytic angles, before polishing, which moves them by far less
  // than the limit slack. A branch with a joint outside its limits whatever the turn is dropped.
  std::array<Turns, 8> turns;
  std::array<bool, 8> inside;
  std::size_t total = 0;
  for (int b = 0; b < nb; ++b) {
    inside[b] = turns[b].compute(branch[b].q, lower_, upper_);
    if (inside[b]) total += static_cast<std::size_t>(turns[b].combinations());
  }
  out.reserve(total);
  for (int b = 0; b < nb; ++b) {
    if (!inside[b]) continue;
    IkSolution& s = branch[b];
    const Turns& t = turns[b];
    refine(target, s.q, data, kPolishIterations, kPolishDamping, kAnalyticTolerance);
    // Every combination of the admissible turns, the first joint varying slowest.
    std::array<int, kMaxDof> pick{};
    for (;;) {
      out.push_back(s);
      for (int i = 0; i < t.n; ++i) out.back().q[i] += t.turn[i][pick[i]];
      int i = t.n - 1;
      while (i >= 0 && ++pick[i] == t.count[i]) pick[i--] = 0;
      if (i < 0) break;
    }
  }
}

bool AnalyticIk::solve_nearest(const Eigen::Isometry3d& target, const ConstVectorRef& seed, VectorJ& q) const {
  RobotData data(model_);
  return solve_nearest(target, seed, data, q);
}

bool AnalyticIk::solve_nearest(const Eigen::Isometry3d& target, const ConstVectorRef& seed, RobotData& data,
                               VectorJ& q) const {
  check_joint_vector(model_, seed, "IK seed");
  std::array<IkSolution, 8> branch;
  const int nb = branches(target, branch);
  Turns turns;
  double best = std::numeric_limits<double>::infinity();
  for (int b = 0; b < nb; ++b) {
    const VectorJ& v = branch[b].q;
    if (!turns.compute(v, lower_, upper_)) continue;
    // The squared distance is a sum over joints: the nearest combination of turns takes the
    // nearest turn of each joint (the first one on a tie, as solve_all's order would).
    double d = 0.0;
    std::array<double, kMaxDof> chosen;
    for (int i = 0; i < turns.n; ++i) {
      double di = std::numeric_limits<double>::infinity();
      for (int t = 0; t < turns.count[i]; ++t) {
        const double e = v[i] + turns.turn[i][t] - seed[i];
        if (e * e < di) {
          di = e * e;
          chosen[i] = turns.turn[i][t];
        }
      }
      d += di;
    }
    if (d < best) {
      best = d;
      q = v;
      for (int i = 0; i < turns.n; ++i) q[i] += chosen[i];
    }
  }
  if (!std::isfinite(best)) return false;
  refine(target, q, data, kPolishIterations, kPolishDamping, kAnalyticTolerance);
  return true;
}

double AnalyticIk::refine(const Eigen::Isometry3d& target, VectorJ& q, int max_iterations, double damping) const {
  RobotData data(model_);
  return refine(target, q, data, max_iterations, damping);
}

double AnalyticIk::refine(const Eigen::Isometry3d& target, VectorJ& q, RobotData& data, int max_iterations,
                          double damping, double tolerance) const {
  Matrix6J J(6, model_.dof());
  double err = 0.0;
  for (int it = 0;; ++it) {
    forward_kinematics(model_, data, q);
    const Eigen::Matrix<double, 6, 1> e = pose_error(target, frame_pose(model_, data, model_.tool_frame));
    err = e.norm();
    if (err < tolerance || it >= max_iterations) break;
    frame_jacobian(model_, data, model_.tool_frame, J);
    const Eigen::Matrix<double, 6, 6> A = J * J.transpose() + damping * damping * Eigen::Matrix<double, 6, 6>::Identity();
    q += J.transpose() * A.ldlt().solve(e);
  }
  return err;
}

}  // namespace workcell::core

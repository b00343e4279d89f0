// Pinocchio side of bench_core (see pinocchio_reference.hpp). The model is built with Model's own
// API (addJoint, appendBodyToJoint, addFrame); no parser is linked. The algorithms themselves run from
// libpinocchio_default.so, as the wheel ships them: Pinocchio's entry points forward to explicit
// instantiations for Eigen::Ref arguments (PINOCCHIO_ENABLE_TEMPLATE_INSTANTIATION).
#include "pinocchio_reference.hpp"

#include <pinocchio/algorithm/crba.hpp>
#include <pinocchio/algorithm/frames.hpp>
#include <pinocchio/algorithm/jacobian.hpp>
#include <pinocchio/algorithm/joint-configuration.hpp>
#include <pinocchio/algorithm/kinematics.hpp>
#include <pinocchio/algorithm/rnea.hpp>
#include <pinocchio/config.hpp>
#include <pinocchio/multibody.hpp>
#include <pinocchio/spatial.hpp>

#include <Eigen/Cholesky>

#include <stdexcept>

namespace workcell_bench {

namespace {
using Vec = Eigen::Map<Eigen::VectorXd>;
using ConstVec = Eigen::Map<const Eigen::VectorXd>;
using Mat6x = Eigen::Map<Eigen::Matrix<double, 6, Eigen::Dynamic>>;
using MatX = Eigen::Map<Eigen::MatrixXd>;
using Mat4 = Eigen::Map<Eigen::Matrix4d>;

using ConstMat3 = Eigen::Map<const Eigen::Matrix3d>;
using ConstVec3 = Eigen::Map<const Eigen::Vector3d>;

void write_pose(const pinocchio::SE3& M, double* T) {
  Mat4 out(T);
  out.setIdentity();
  out.topLeftCorner<3, 3>() = M.rotation();
  out.topRightCorner<3, 1>() = M.translation();
}
}  // namespace

struct PinocchioReference::Impl {
  pinocchio::Model model;
  pinocchio::Data data;
  pinocchio::FrameIndex frame = 0;
  // IK workspace, allocated once.
  Eigen::VectorXd q, q_next, dq;
  Eigen::Matrix<double, 6, Eigen::Dynamic> J_local, J_err;
  Eigen::Matrix<double, 6, 6> Jlog, JJt;
  Eigen::LDLT<Eigen::Matrix<double, 6, 6>> ldlt;

  Impl(const ArmDescription& arm, const std::string& frame_name) {
    build(arm);
    if (!model.existFrame(frame_name)) {
      throw std::runtime_error("the Pinocchio model has no frame '" + frame_name + "'");
    }
    frame = model.getFrameId(frame_name);
    data = pinocchio::Data(model);
    q.setZero(model.nv);
    q_next.setZero(model.nq);
    dq.setZero(model.nv);
    J_local.setZero(6, model.nv);
    J_err.setZero(6, model.nv);
  }

  // What pinocchio::urdf::buildModel makes of the same robot: one revolute joint per workcell
  // joint, its link's inertia on it, a frame per joint, per link and per fixed frame.
  void build(const ArmDescription& arm) {
    model = pinocchio::Model();
    model.name = "workcell";
    model.gravity = pinocchio::Motion(ConstVec3(arm.gravity), Eigen::Vector3d::Zero());
    const int n = static_cast<int>(arm.joints.size());
    std::vector<pinocchio::FrameIndex> joint_frame(static_cast<std::size_t>(n) + 1, 0);  // [0]: universe
    for (int i = 0; i < n; ++i) {
      const ArmDescription::Joint& j = arm.joints[static_cast<std::size_t>(i)];
      const ConstVec3 axis(j.axis);
      pinocchio::JointModel jmodel;
      if (axis == Eigen::Vector3d::UnitX()) {
        jmodel = pinocchio::JointModelRX();
      } else if (axis == Eigen::Vector3d::UnitY()) {
        jmodel = pinocchio::JointModelRY();
      } else if (axis == Eigen::Vector3d::UnitZ()) {
        jmodel = pinocchio::JointModelRZ();
      } else {
        jmodel = pinocchio::JointModelRevoluteUnaligned(axis);
      }
      const pinocchio::SE3 placement(ConstMat3(j.origin_rotation), ConstVec3(j.origin_translation));
      const pinocchio::JointIndex id = model.addJoint(static_cast<pinocchio::JointIndex>(i), jmodel, placement, j.name);
      model.lowerPositionLimit[i] = j.lower;
      model.upperPositionLimit[i] = j.upper;
      model.lowerVelocityLimit[i] = -j.velocity_limit;
      model.upperVelocityLimit[i] = j.velocity_limit;
      model.lowerEffortLimit[i] = -j.effort_limit;
      model.upperEffortLimit[i] = j.effort_limit;
      joint_frame[id] = model.addJointFrame(id, static_cast<int>(joint_frame[static_cast<std::size_t>(i)]));
      const ArmDescription::Link& l = arm.links[static_cast<std::size_t>(i) + 1];
      model.appendBodyToJoint(id, pinocchio::Inertia(l.mass, ConstVec3(l.com), ConstMat3(l.rotational)));
    }
    for (const ArmDescription::Frame& f : arm.frames) {
      Eigen::Map<const Eigen::Matrix4d> T(f.placement);
      const pinocchio::SE3 placement(Eigen::Matrix3d(T.topLeftCorner<3, 3>()), Eigen::Vector3d(T.topRightCorner<3, 1>()));
      const bool link_frame = f.name == arm.links[static_cast<std::size_t>(f.link)].name;
      model.addFrame(pinocchio::Frame(f.name, static_cast<pinocchio::JointIndex>(f.link), joint_frame[static_cast<std::size_t>(f.link)],
                                      placement, link_frame ? pinocchio::BODY : pinocchio::OP_FRAME));
    }
  }
};

PinocchioReference::PinocchioReference(const ArmDescription& arm, const std::string& frame)
    : impl_(std::make_unique<Impl>(arm, frame)) {}
PinocchioReference::~PinocchioReference() = default;

int PinocchioReference::nv() const { return impl_->model.nv; }
const char* PinocchioReference::version() const { return PINOCCHIO_VERSION; }

std::string PinocchioReference::joint_types() const {
  std::string out;
  for (std::size_t i = 1; i < impl_->model.joints.size(); ++i) {
    out += (i > 1 ? ", " : "") + impl_->model.joints[i].shortname();
  }
  return out;
}

void PinocchioReference::limits(double* lower, double* upper) const {
  Vec(lower, impl_->model.nq) = impl_->model.lowerPositionLimit;
  Vec(upper, impl_->model.nq) = impl_->model.upperPositionLimit;
}

void PinocchioReference::fk_pose(const double* q, double* T) {
  auto& m = impl_->model;
  auto& d = impl_->data;
  pinocchio::forwardKinematics(m, d, ConstVec(q, m.nq));
  write_pose(pinocchio::updateFramePlacement(m, d, impl_->frame), T);
}

void PinocchioReference::fk_jacobian(const double* q, double* T, double* J) {
  auto& m = impl_->model;
  auto& d = impl_->data;
  pinocchio::computeJointJacobians(m, d, ConstVec(q, m.nq));
  write_pose(pinocchio::updateFramePlacement(m, d, impl_->frame), T);
  Mat6x Jout(J, 6, m.nv);
  pinocchio::getFrameJacobian(m, d, impl_->frame, pinocchio::LOCAL_WORLD_ALIGNED, Jout);
}

void PinocchioReference::fk_jacobian_chain(const double* q, double* T, double* J) {
  auto& m = impl_->model;
  auto& d = impl_->data;
  Mat6x Jout(J, 6, m.nv);
  pinocchio::computeFrameJacobian(m, d, ConstVec(q, m.nq), impl_->frame, pinocchio::LOCAL_WORLD_ALIGNED,
                                  Jout);
  // computeFrameJacobian leaves the frame placement in data.oMf.
  write_pose(d.oMf[impl_->frame], T);
}

void PinocchioReference::rnea(const double* q, const double* qd, const double* qdd, double* tau) {
  auto& m = impl_->model;
  Vec(tau, m.nv) =
      pinocchio::rnea(m, impl_->data, ConstVec(q, m.nq), ConstVec(qd, m.nv), ConstVec(qdd, m.nv));
}

void PinocchioReference::gravity(const double* q, double* g) {
  auto& m = impl_->model;
  Vec(g, m.nv) = pinocchio::computeGeneralizedGravity(m, impl_->data, ConstVec(q, m.nq));
}

void PinocchioReference::crba(const double* q, double* M) {
  auto& m = impl_->model;
  auto& d = impl_->data;
  pinocchio::crba(m, d, ConstVec(q, m.nq), pinocchio::Convention::WORLD);
  d.M.triangularView<Eigen::StrictlyLower>() = d.M.transpose().triangularView<Eigen::StrictlyLower>();
  MatX(M, m.nv, m.nv) = d.M;
}

int PinocchioReference::ik_dls(const double* target, const double* q_seed, double* q_out,
                               int max_iterations, double tolerance, double damping) {
  auto& m = impl_->model;
  auto& d = impl_->data;
  auto& s = *impl_;
  Eigen::Map<const Eigen::Matrix4d> Tm(target);
  const pinocchio::SE3 oMdes(Tm.topLeftCorner<3, 3>(), Tm.topRightCorner<3, 1>());
  s.q = ConstVec(q_seed, m.nq);
  int result = -1;
  for (int it = 0; it <= max_iterations; ++it) {
    pinocchio::computeJointJacobians(m, d, s.q);
    const pinocchio::SE3& oMf = pinocchio::updateFramePlacement(m, d, s.frame);
    // Error in the tool frame: the motion that takes the current frame to the target.
    const pinocchio::SE3 iMd = oMf.actInv(oMdes);
    const pinocchio::Motion::Vector6 err = pinocchio::log6(iMd).toVector();
    if (err.norm() < tolerance) {
      result = it;
      break;
    }
    if (it == max_iterations) break;
    // oMf(q + dq) = oMf exp(J_local dq), so iMd(q + dq) = iMd exp(-Ad(iMd^-1) J_local dq) and
    // d err / d q = -Jlog6(iMd) Ad(iMd^-1) J_local (Jlog6 is log6's right Jacobian).
    pinocchio::getFrameJacobian(m, d, s.frame, pinocchio::LOCAL, s.J_local);
    pinocchio::Jlog6(iMd, s.Jlog);
    s.J_err.noalias() = -s.Jlog * iMd.inverse().toActionMatrix() * s.J_local;
    // Damped least squares: dq = -J^T (J J^T + damping I)^-1 err.
    s.JJt.noalias() = s.J_err * s.J_err.transpose();
    s.JJt.diagonal().array() += damping;
    s.ldlt.compute(s.JJt);
    s.dq.noalias() = -s.J_err.transpose() * s.ldlt.solve(err);
    pinocchio::integrate(m, s.q, s.dq, s.q_next);
    s.q.swap(s.q_next);
  }
  Vec(q_out, m.nq) = s.q;
  return result;
}

}  // namespace workcell_bench

#include "hybrid_force_mode.hpp"

#include <algorithm>
#include <cmath>

#include "workcell/controller_status_t.hpp"
#include "workcell/core/kinematics.hpp"

namespace workcell::rt {

HybridForceMode::HybridForceMode(const core::RobotModel& model, const Params& params)
    : model_(model), params_(params), receive_data_(model), ik_(model) {}

std::string HybridForceMode::prepare(const controller_command_t& c, const core::VectorJ& q_ref, PreparedCommand& out) {
  for (int i = 0; i < 6; ++i) {
    out.force_reference[i] = c.force_reference[i];
    out.force_axes[i] = c.mode == controller_command_t::MODE_HYBRID_FORCE && c.force_axes[i];
  }
  out.path_motion = c.mode == controller_command_t::MODE_CARTESIAN_PATH || c.num_path_points > 0;
  if (!out.path_motion) return "";
  if (c.num_path_points < 1) return "a Cartesian path needs at least one key point";
  // The path starts at the reference's TCP; key points and times come from the command.
  try {
    if (static_cast<int>(c.path.size()) != c.num_path_points || static_cast<int>(c.path_time.size()) != c.num_path_points) {
      return "path and path_time must have num_path_points entries";
    }
    core::forward_kinematics(model_, receive_data_, q_ref);
    std::vector<Eigen::Isometry3d> poses{core::frame_pose(model_, receive_data_, model_.tool_frame)};
    std::vector<double> times{0.0};
    bool timed = false;
    for (int k = 0; k < c.num_path_points; ++k) {
      const pose_t& key = c.path[k];
      const Eigen::Quaterniond quat(key.orientation[0], key.orientation[1], key.orientation[2], key.orientation[3]);
      if (!quat.coeffs().allFinite() || quat.norm() < 1e-6 || !std::isfinite(key.position[0] + key.position[1] + key.position[2])) {
        return "path key point " + std::to_string(k) + " is not a finite pose";
      }
      Eigen::Isometry3d T = Eigen::Isometry3d::Identity();
      T.linear() = quat.normalized().toRotationMatrix();
      T.translation() << key.position[0], key.position[1], key.position[2];
      core::VectorJ q;
      if (!ik_.solve_nearest(T, q_ref, q)) return "path key point " + std::to_string(k) + " is out of reach";
      poses.push_back(T);
      times.push_back(c.path_time[k]);
      timed = timed || c.path_time[k] != 0.0;
    }
    if (!timed) {
      const double scale = c.speed_scale > 0 ? c.speed_scale : 1.0;
      times = CartesianPath::time_by_speed(poses, scale * params_.twist_limit[0], scale * params_.twist_limit[3]);
    }
    out.path.configure(poses, times);
  } catch (const std::exception& e) {
    return e.what();
  }
  return "";
}

void HybridForceMode::enter(const PreparedCommand& prepared, const CycleInput& in, Reference& ref) noexcept {
  hybrid_ = prepared.mode == controller_command_t::MODE_HYBRID_FORCE;
  path_ = prepared.path_motion ? &prepared.path : nullptr;
  hold_pose_ = in.tcp;
  force_reference_ = prepared.force_reference;
  std::copy(prepared.force_axes, prepared.force_axes + 6, force_axes_);
  skill_wrench_.setZero();
  ref.twist.setZero();
}

Status HybridForceMode::update(const CycleInput& in, Reference& ref) noexcept {
  Eigen::Isometry3d desired = hold_pose_;
  Vector6d path_twist = Vector6d::Zero();
  if (path_) {
    path_->sample(in.t, desired, path_twist);
    if (!hybrid_ && in.t >= path_->duration()) ref.done = true;
  }
  const Eigen::Isometry3d& tcp = in.tcp;
  Vector6d pull;
  pull.head<3>() = desired.translation() - tcp.translation();
  const Eigen::AngleAxisd rot(desired.linear() * tcp.linear().transpose());
  pull.tail<3>() = rot.angle() * rot.axis();
  Vector6d twist = path_twist + params_.pose_gain * pull;
  if (hybrid_) {
    // Everything in the tool frame: the force axes, the skill model's input and output.
    const Eigen::Matrix3d R = tcp.linear();
    Vector6d twist_tool;
    twist_tool << R.transpose() * twist.head<3>(), R.transpose() * twist.tail<3>();
    Vector6d external_tool = Vector6d::Zero();
    if (in.wrench) {
      external_tool << R.transpose() * in.wrench->head<3>(), R.transpose() * in.wrench->tail<3>();
    } else {
      ref.limits |= controller_status_t::LIMIT_COMMAND_TIMEOUT;
    }
    // The skill model reads a low-passed wrench (skill_filter): as it was learned, and without a
    // fast loop through the payload's inertia.
    const double a = params_.skill_filter > 0.0 ? in.dt / (params_.skill_filter + in.dt) : 1.0;
    skill_wrench_ += a * (external_tool - skill_wrench_);
    Vector6d corrective = Vector6d::Zero();
    Vector6d force_reference = force_reference_;
    const SkillKind kind = in.skill ? in.skill->kind : SkillKind::kNone;
    if (kind == SkillKind::kWrenchToTwist) {
      // The answer at the wrench clamped into the demonstrated box (beyond it GMR extrapolates),
      // weighed by how far the wrench itself lies in the demonstrated region: a combination no
      // demonstration showed (resting on the entrance face) gets no correction and the push alone
      // acts (GmrModel::correction); zero where the model cannot be evaluated.
      in.skill->model.correction(skill_wrench_.data(), corrective.data());
    } else if (kind == SkillKind::kPoseToForce && force_axes_[2]) {
      const kernels::GmrModel& gmr = in.skill->model;
      // The pressing force the model gives at the TCP's place on the work (clamped onto the area
      // it was learned on); the command's own reference where it cannot be evaluated.
      const double xy[2] = {std::clamp(tcp.translation().x(), gmr.input_low(0), gmr.input_high(0)),
                            std::clamp(tcp.translation().y(), gmr.input_low(1), gmr.input_high(1))};
      double fz = 0.0;
      if (gmr.predict(xy, &fz)) force_reference[2] = fz;
    }
    for (int i = 0; i < 6; ++i) {
      // The sensor reads what the environment pushes on the tool; the tool applies the opposite.
      const double applied = -external_tool[i];
      if (force_axes_[i]) corrective[i] = 0.0;
      // Without a measurement a force axis holds still: pushing on blind would press ever harder.
      const double gain = i < 3 ? params_.force_gain : params_.torque_gain;
      const double force_twist = in.wrench ? gain * (force_reference[i] - applied) : 0.0;
      twist_tool[i] = force_axes_[i] ? force_twist : twist_tool[i] + corrective[i];
    }
    if (!path_) {  // the skill model's correction moves the held pose itself (Fig. 5.6)
      hold_pose_.translation() += R * corrective.head<3>() * in.dt;
      const Eigen::Vector3d w = R * corrective.tail<3>() * in.dt;
      if (w.norm() > 0) hold_pose_.linear() = Eigen::AngleAxisd(w.norm(), w.normalized()).toRotationMatrix() * hold_pose_.linear();
    }
    twist << R * twist_tool.head<3>(), R * twist_tool.tail<3>();
  }
  for (int i = 0; i < 6; ++i) {  // never beyond the Cartesian speed limits
    twist[i] = std::clamp(twist[i], -params_.twist_limit[i], params_.twist_limit[i]);
  }
  ref.twist = twist;
  core::VectorJ qd(model_.dof());
  joint_velocity(in.data->jacobian, twist, qd);
  integrate(qd, in.dt, ref);
  return Status::kOk;
}

}  // namespace workcell::rt

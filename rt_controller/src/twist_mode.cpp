#include "twist_mode.hpp"

#include "workcell/controller_status_t.hpp"

namespace workcell::rt {

TwistMode::TwistMode(const core::RobotModel& model, const Params& params)
    : model_(model), params_(params), compliance_(params.compliance), filter_(std::make_unique<CollisionFilter>(model, params.filter)) {
  otg_.configure(params_.twist_limit, params_.twist_acceleration);
}

std::string TwistMode::prepare(const controller_command_t& c, const core::VectorJ&, PreparedCommand& out) {
  const double scale = c.speed_scale > 0 ? c.speed_scale : 1.0;
  for (int i = 0; i < 6; ++i) out.twist_target[i] = c.twist[i] * scale;
  return "";
}

void TwistMode::enter(const PreparedCommand& prepared, const CycleInput& in, Reference& ref) noexcept {
  lead_through_ = prepared.mode == controller_command_t::MODE_LEAD_THROUGH;
  if (!lead_through_) stream(prepared, in.utime);
  otg_.reset(Vector6d::Zero());
  ref.twist.setZero();
}

void TwistMode::stream(const PreparedCommand& prepared, int64_t utime) noexcept {
  target_ = prepared.twist_target;
  stream_watchdog_.fed(utime);  // on the controller's clock: senders stamp with their own
}

Status TwistMode::update(const CycleInput& in, Reference& ref) noexcept {
  const int n = model_.dof();
  Vector6d target = Vector6d::Zero();
  if (!lead_through_) {
    if (stream_watchdog_.stale(in.utime, static_cast<int64_t>(params_.stream_timeout * 1e6))) {
      ref.limits |= controller_status_t::LIMIT_COMMAND_TIMEOUT;
    } else {
      target = target_;
    }
  } else if (in.wrench) {
    // The operator's push on the tool (payload and bias removed) through the compliance (3.13):
    // the robot yields in that direction.
    core::VectorJ unused(n);
    compliance_.update(in.data->jacobian, *in.wrench, target, unused);
  } else {
    ref.limits |= controller_status_t::LIMIT_COMMAND_TIMEOUT;
  }
  otg_.update(target, in.dt, ref.twist);
  core::VectorJ qd(n);
  joint_velocity(in.data->jacobian, ref.twist, qd);
  if (lead_through_ && params_.collision_filter && in.obstacles && !in.obstacles->empty()) {
    if (in.obstacles_version != obstacles_version_) {
      filter_->set_obstacles(in.obstacles->data(), static_cast<int>(in.obstacles->size()));
      obstacles_version_ = in.obstacles_version;
    }
    core::VectorJ filtered(n);
    const Status s = filter_->update(*in.data, ref.twist, model_.tool_frame, filtered, ref.filter);
    if (s == Status::kOk || s == Status::kLimited) {
      qd = filtered;
      if (s == Status::kLimited) ref.limits |= controller_status_t::LIMIT_CLEARANCE;
    } else if (s == Status::kInfeasible || s == Status::kBadInput) {
      qd.setZero();
      ref.limits |= controller_status_t::LIMIT_CLEARANCE;
    }
  }
  integrate(qd, in.dt, ref);
  return Status::kOk;
}

}  // namespace workcell::rt

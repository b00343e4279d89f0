#include "stream_mode.hpp"

#include <algorithm>
#include <cmath>
#include <cstdio>
#include <limits>

#include "workcell/controller_status_t.hpp"

namespace workcell::rt {

StreamMode::StreamMode(const core::RobotModel& model, const Params& params)
    : model_(model), params_(params), filter_(std::make_unique<CollisionFilter>(model, params.filter)) {
  otg_.configure(params_.speed, params_.acceleration, params_.jerk, 1e-3);
  if (params_.lower.size() > 0 || params_.upper.size() > 0) otg_.set_position_limits(params_.lower, params_.upper);
}

std::string StreamMode::prepare(const controller_command_t&, const core::VectorJ&, PreparedCommand&) { return ""; }

void StreamMode::enter(const PreparedCommand&, const CycleInput&, Reference& ref) noexcept {
  otg_.reset(ref.q, ref.qd);
  resync_ = false;
  ref.twist.setZero();
  text_[0] = '\0';
}

Status StreamMode::update(const CycleInput& in, Reference& ref) noexcept {
  const int n = model_.dof();
  text_[0] = '\0';
  // The controller replaced the reference after the last update (soft-limit clamp, workspace
  // stop, a hold): the generator goes on from what was sent, not from its own state.
  if (resync_ || (ref.q - otg_.position()).cwiseAbs().maxCoeff() > 1e-12) {
    otg_.reset(ref.q, ref.qd);
    resync_ = false;
  }
  const StreamTarget* s = in.stream;
  const double timeout = params_.stream_timeout;
  bool follow = false;
  if (!s || s->seq < 0 || s->q.size() != n) {
    // No target yet: hold where the mode was entered.
  } else if (!(in.stream_age <= timeout)) {
    ref.limits |= controller_status_t::LIMIT_COMMAND_TIMEOUT;
    std::snprintf(text_, sizeof text_, "stream stale: the last target (seq %lld) is %.0f ms old, timeout %.0f ms; stopping smoothly",
                  static_cast<long long>(s->seq), in.stream_age * 1e3, timeout * 1e3);
  } else if (!s->deadman) {
    ref.limits |= controller_status_t::LIMIT_DEADMAN;
    std::snprintf(text_, sizeof text_, "deadman released: stopping smoothly and holding");
  } else {
    follow = true;
    if (!s->reachable) {
      ref.limits |= controller_status_t::LIMIT_UNREACHABLE;
      const double degrees = s->shortfall_angle * 180.0 / M_PI;
      if (degrees >= 0.5)
        std::snprintf(text_, sizeof text_,
                      "target out of reach by %.0f mm and %.0f deg: holding at the nearest reachable pose", s->shortfall * 1e3,
                      degrees);
      else
        std::snprintf(text_, sizeof text_, "target out of reach by %.0f mm: holding at the nearest reachable pose",
                      s->shortfall * 1e3);
    }
  }
  if (follow) {
    otg_.resume();
  } else {
    otg_.stop();
  }
  core::VectorJ q(n), qd(n), qdd(n);
  otg_.update(follow ? s->q : ref.q, q, qd, qdd);
  Vector6d twist = in.data->jacobian * qd;
  if (params_.collision_filter && in.obstacles && !in.obstacles->empty()) {
    if (in.obstacles_version != obstacles_version_) {
      filter_->set_obstacles(in.obstacles->data(), static_cast<int>(in.obstacles->size()));
      obstacles_version_ = in.obstacles_version;
    }
    core::VectorJ filtered(n);
    const Status f = filter_->update(*in.data, twist, model_.tool_frame, filtered, ref.filter);
    if (f == Status::kLimited || f == Status::kInfeasible || f == Status::kBadInput) {
      // The filter's joint velocity (none when it has no answer) replaces the generator's, from
      // the reference as it was; the generator restarts from the result.
      if (f != Status::kLimited) filtered.setZero();
      // The filter knows no joint limits: towards one, no faster than the generator could brake.
      for (int i = 0; i < n; ++i) {
        const double u = params_.acceleration[i] * in.dt;
        const double lo = params_.lower.size() == n ? ref.q[i] - params_.lower[i] : std::numeric_limits<double>::infinity();
        const double hi = params_.upper.size() == n ? params_.upper[i] - ref.q[i] : std::numeric_limits<double>::infinity();
        filtered[i] = std::clamp(filtered[i], -JointPositionOtg::braking_velocity(lo, u, in.dt),
                                 JointPositionOtg::braking_velocity(hi, u, in.dt));
      }
      ref.limits |= controller_status_t::LIMIT_CLEARANCE;
      if (text_[0] == '\0')
        std::snprintf(text_, sizeof text_, "collision filter: %s at %.0f mm from an obstacle",
                      f == Status::kLimited ? "velocity limited" : "no safe velocity, holding", ref.filter.min_distance * 1e3);
      q = ref.q + filtered * in.dt;
      qdd = (filtered - ref.qd) / in.dt;
      qd = filtered;
      twist = in.data->jacobian * qd;
      otg_.reset(q, qd);
      if (!follow) otg_.stop();
    }
  }
  ref.q = q;
  ref.qd = qd;
  ref.qdd = qdd;
  ref.twist = twist;
  return follow ? Status::kOk : Status::kInactive;
}

}  // namespace workcell::rt

#include "lq_tracking_mode.hpp"

#include <algorithm>
#include <cmath>
#include <limits>
#include <stdexcept>
#include <string>

#include "workcell/controller_status_t.hpp"
#include "workcell/core/config.hpp"
#include "workcell/kernels/riccati.hpp"

namespace workcell::rt {

namespace {

void check_joint_values(const core::RobotModel& model, const core::VectorJ& v, const char* name, bool positive) {
  const int n = model.dof();
  if (v.size() != n) throw std::invalid_argument(std::string("lq_tracking.") + name + ": needs " + std::to_string(n) + " entries, got " + std::to_string(v.size()));
  for (int i = 0; i < n; ++i) {
    if (!std::isfinite(v[i]) || v[i] < 0 || (positive && v[i] == 0)) {
      throw std::invalid_argument(std::string("lq_tracking.") + name + " " + model.joints[i].name + " = " + std::to_string(v[i]) +
                                  (positive ? ": must be finite and > 0" : ": must be finite and >= 0"));
    }
  }
}

core::VectorJ constant(int n, double value) { return core::VectorJ::Constant(n, value); }

}  // namespace

LqTrackingMode::Params LqTrackingMode::defaults(const core::RobotModel& model) {
  const int n = model.dof();
  Params p;
  // w_n = 30 rad/s (4.8 Hz): (q / r)^(1/4) = 30 with r = 1, q = 30^4; damping 1 with
  // qv = 2 w_n^2 r. Why these: see controller.yaml.
  const double w = 30.0;
  p.position_weight = constant(n, w * w * w * w);
  p.velocity_weight = constant(n, 2.0 * w * w);
  p.acceleration_weight = constant(n, 1.0);
  p.acceleration_limit = constant(n, 40.0);
  if (n > 1) p.acceleration_limit[1] = 25.0;  // J2 carries the arm against gravity
  for (int i = 3; i < n; ++i) p.acceleration_limit[i] = 30.0;
  return p;
}

LqTrackingMode::Params LqTrackingMode::from_config(const config::Section& s, const core::RobotModel& model, double stream_timeout) {
  const int n = model.dof();
  Params p = defaults(model);
  auto joints = [&](const char* key, core::VectorJ& out) {
    if (const auto v = s.numbers_if(key, n)) out = Eigen::Map<const Eigen::VectorXd>(v->data(), n);
  };
  joints("position_weight", p.position_weight);
  joints("velocity_weight", p.velocity_weight);
  joints("acceleration_weight", p.acceleration_weight);
  joints("acceleration_limit", p.acceleration_limit);
  const double inf = std::numeric_limits<double>::infinity();
  p.velocity_fraction = s.number_in("velocity_fraction", 1e-3, 1.0, p.velocity_fraction);
  p.catch_up_speed = s.number_in("catch_up_speed", 1e-3, 100.0, p.catch_up_speed);
  p.max_extrapolation = s.number_in("max_extrapolation", 0.0, 1.0, p.max_extrapolation);
  p.track_velocity = s.boolean("track_velocity", p.track_velocity);
  p.limit_margin = s.number_in("limit_margin", 0.0, inf, p.limit_margin);
  p.stream_timeout = stream_timeout;
  s.finish();
  // The weights' own checks (signs, a stabilising solution) name the joint: as config errors.
  try {
    LqTrackingMode check(model, p);
  } catch (const std::invalid_argument& e) {
    s.fail(e.what());
  }
  return p;
}

LqTrackingMode::LqTrackingMode(const core::RobotModel& model, const Params& params) : model_(model), params_(params) {
  const int n = model.dof();
  check_joint_values(model, params.position_weight, "position_weight", true);
  check_joint_values(model, params.velocity_weight, "velocity_weight", false);
  check_joint_values(model, params.acceleration_weight, "acceleration_weight", true);
  check_joint_values(model, params.acceleration_limit, "acceleration_limit", true);
  if (!(params.velocity_fraction > 0 && params.velocity_fraction <= 1)) throw std::invalid_argument("lq_tracking.velocity_fraction must be in (0, 1]");
  if (!(params.catch_up_speed > 0 && std::isfinite(params.catch_up_speed))) throw std::invalid_argument("lq_tracking.catch_up_speed must be > 0");
  if (!(params.sample_time > 0 && params.sample_time < 1)) throw std::invalid_argument("lq_tracking: sample_time must be in (0, 1) s");
  if (!(params.stream_timeout > 0 && std::isfinite(params.stream_timeout))) throw std::invalid_argument("lq_tracking: stream_timeout must be > 0");
  if (!(params.max_extrapolation >= 0 && std::isfinite(params.max_extrapolation))) throw std::invalid_argument("lq_tracking.max_extrapolation must be >= 0");
  if (!(params.limit_margin >= 0 && std::isfinite(params.limit_margin))) throw std::invalid_argument("lq_tracking.limit_margin must be >= 0");
  const double T = params.sample_time;
  Eigen::MatrixXd A(2, 2), B(2, 1), Q = Eigen::MatrixXd::Zero(2, 2), R(1, 1);
  A << 1.0, T, 0.0, 1.0;
  B << 0.5 * T * T, T;
  k_position_.resize(n);
  k_velocity_.resize(n);
  error_limit_.resize(n);
  velocity_limit_.resize(n);
  lower_.resize(n);
  upper_.resize(n);
  for (int i = 0; i < n; ++i) {
    Q(0, 0) = params.position_weight[i];
    Q(1, 1) = params.velocity_weight[i];
    R(0, 0) = params.acceleration_weight[i];
    try {
      const kernels::DareSolution s = kernels::solve_lq(A, B, Q, R);  // P_s of (3.7), K of (3.8)
      k_position_[i] = s.K(0, 0);
      k_velocity_[i] = s.K(0, 1);
    } catch (const std::exception& e) {
      throw std::invalid_argument("lq_tracking " + model.joints[i].name + ": " + e.what());
    }
    error_limit_[i] = k_velocity_[i] * params.catch_up_speed / k_position_[i];
    velocity_limit_[i] = params.velocity_fraction * model.joints[i].velocity_limit;
    lower_[i] = model.joints[i].lower + params.limit_margin;
    upper_[i] = model.joints[i].upper - params.limit_margin;
    if (!(lower_[i] < upper_[i])) {
      throw std::invalid_argument("lq_tracking.limit_margin " + std::to_string(params.limit_margin) + " rad leaves no range for " +
                                  model.joints[i].name);
    }
  }
}

std::string LqTrackingMode::prepare(const controller_command_t&, const core::VectorJ&, PreparedCommand&) {
  return "";  // the command only switches the mode on: the targets come from the stream
}

void LqTrackingMode::enter(const PreparedCommand&, const CycleInput&, Reference&) noexcept {
  // Nothing to build: the reference (q, qd) the mode starts from is the LQ state.
}

Status LqTrackingMode::update(const CycleInput& in, Reference& ref) noexcept {
  const int n = model_.dof();
  const StreamTarget* target = in.stream;
  bool hold = true;
  text_ = "";
  if (!target || target->seq < 0) {
    ref.limits |= controller_status_t::LIMIT_COMMAND_TIMEOUT;
    text_ = "LQ tracking: no stream target yet, holding";
  } else if (!target->deadman) {
    ref.limits |= controller_status_t::LIMIT_DEADMAN;
    text_ = "LQ tracking: deadman released, stopping and holding";
  } else if (!(in.stream_age <= params_.stream_timeout)) {  // NaN age: stale too
    ref.limits |= controller_status_t::LIMIT_COMMAND_TIMEOUT;
    text_ = "LQ tracking: stream stale, stopping and holding";
  } else if (target->q.size() != n || target->qd.size() != n || !target->q.allFinite() || !target->qd.allFinite()) {
    ref.limits |= controller_status_t::LIMIT_BAD_COMMAND;  // the receive side checks; never trust it blindly
    text_ = "LQ tracking: malformed stream target, holding";
  } else {
    hold = false;
  }
  const double dt = in.dt > 0 && in.dt < 1 ? in.dt : params_.sample_time;
  const double age = hold ? 0.0 : std::clamp(in.stream_age, 0.0, params_.max_extrapolation);
  Status status = Status::kOk;
  for (int i = 0; i < n; ++i) {
    double q_d = ref.q[i], qd_d = 0.0;  // hold: brake to rest where the reference is
    if (!hold) {
      q_d = target->q[i] + target->qd[i] * age;
      qd_d = params_.track_velocity ? target->qd[i] : 0.0;
      if (q_d < lower_[i] || q_d > upper_[i]) {
        q_d = std::clamp(q_d, lower_[i], upper_[i]);
        qd_d = 0.0;  // at the limit the target's motion is no longer followed
        ref.limits |= controller_status_t::LIMIT_JOINT_POSITION;
        text_ = "LQ tracking: target beyond a joint limit, held inside it";
      }
    }
    // (3.8) with the position error clamped (see the header): a large error closes at
    // catch_up_speed, no faster than could be braked.
    const double e_q = std::clamp(ref.q[i] - q_d, -error_limit_[i], error_limit_[i]);
    const double e_qd = ref.qd[i] - qd_d;
    double u = -(k_position_[i] * e_q + k_velocity_[i] * e_qd);
    u = std::clamp(u, -params_.acceleration_limit[i], params_.acceleration_limit[i]);
    double qd_next = ref.qd[i] + u * dt;
    if (std::abs(qd_next) > velocity_limit_[i]) {
      qd_next = std::copysign(velocity_limit_[i], qd_next);
      u = (qd_next - ref.qd[i]) / dt;
      ref.limits |= controller_status_t::LIMIT_JOINT_VELOCITY;
      if (text_[0] == '\0') text_ = "LQ tracking: reference at the joint speed limit (velocity_fraction)";
      status = Status::kLimited;
    }
    // (3.4): x(k+1) = A x(k) + B u(k), exact for a constant acceleration over the period.
    ref.q[i] += ref.qd[i] * dt + 0.5 * u * dt * dt;
    ref.qd[i] = qd_next;
    ref.qdd[i] = u;  // the servo's feedforward evaluates (3.9) with it
  }
  ref.twist.setZero();
  return status;
}

}  // namespace workcell::rt

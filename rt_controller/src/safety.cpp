#include "safety.hpp"

#include <cmath>
#include <cstdarg>
#include <cstdio>
#include <cstring>
#include <stdexcept>

#include "workcell/controller_status_t.hpp"

namespace workcell::rt {

static_assert(limit_bits::kJointPosition == uint32_t(controller_status_t::LIMIT_JOINT_POSITION));
static_assert(limit_bits::kJointVelocity == uint32_t(controller_status_t::LIMIT_JOINT_VELOCITY));
static_assert(limit_bits::kJointTorque == uint32_t(controller_status_t::LIMIT_JOINT_TORQUE));
static_assert(limit_bits::kWorkspace == uint32_t(controller_status_t::LIMIT_WORKSPACE));

namespace {

[[noreturn]] void fail(const std::string& what) { throw std::invalid_argument("safety: " + what); }

template <size_t N>
void copy_name(std::array<char, N>& dst, const std::string& src) {
  std::snprintf(dst.data(), N, "%s", src.c_str());
}

// Collects violations: the first one's text goes to the buffer, later ones are only counted.
struct Report {
  uint32_t& bits;
  char* buf;
  int cap;
  int count = 0;
  bool bad_input = false;

  void add(uint32_t bit, const char* fmt, ...) noexcept {
    bits |= bit;
    if (count++ == 0 && buf != nullptr && cap > 0) {
      va_list args;
      va_start(args, fmt);
      std::vsnprintf(buf, static_cast<size_t>(cap), fmt, args);
      va_end(args);
    }
  }
  Status finish() noexcept {
    if (count > 1 && buf != nullptr && cap > 0) {
      const size_t used = std::strlen(buf);
      if (used + 1 < static_cast<size_t>(cap))
        std::snprintf(buf + used, static_cast<size_t>(cap) - used, " (+%d more)", count - 1);
    }
    if (bad_input) return Status::kBadInput;
    return count > 0 ? Status::kInfeasible : Status::kOk;
  }
};

bool finite_pose(const Eigen::Isometry3d& pose) {
  if (!pose.matrix().allFinite()) return false;
  const Eigen::Matrix3d r = pose.linear();
  return (r.transpose() * r - Eigen::Matrix3d::Identity()).norm() < 1e-6 && r.determinant() > 0.0;
}

}  // namespace

void SafetyMonitor::configure(const core::RobotModel& model, const SafetyConfig& config) {
  const int n = model.dof();
  if (n < 1 || n > core::kMaxDof) fail("model has " + std::to_string(n) + " joints");
  if (model.drive.motor_torque_limit.size() != n)
    fail("drive.motor_torque_limit has " + std::to_string(model.drive.motor_torque_limit.size()) +
         " entries for " + std::to_string(n) + " joints");
  if (!(config.joint_position_margin >= 0.0) || !std::isfinite(config.joint_position_margin))
    fail("joint_position_margin " + std::to_string(config.joint_position_margin) + " is not >= 0");
  if (!(config.velocity_scale > 0.0 && config.velocity_scale <= 1.0))
    fail("velocity_scale " + std::to_string(config.velocity_scale) + " is outside (0, 1]");
  if (!(config.torque_scale > 0.0 && config.torque_scale <= 1.0))
    fail("torque_scale " + std::to_string(config.torque_scale) + " is outside (0, 1]");
  if (static_cast<int>(config.keep_out.size()) > kMaxKeepOut)
    fail(std::to_string(config.keep_out.size()) + " keep-out boxes exceed the capacity of " +
         std::to_string(kMaxKeepOut));

  core::VectorJ lower(n), upper(n), vel(n), tau(n);
  for (int j = 0; j < n; ++j) {
    const core::Joint& joint = model.joints[j];
    lower[j] = joint.lower + config.joint_position_margin;
    upper[j] = joint.upper - config.joint_position_margin;
    vel[j] = joint.velocity_limit * config.velocity_scale;
    tau[j] = model.drive.motor_torque_limit[j] * config.torque_scale;
    if (!std::isfinite(lower[j]) || !std::isfinite(upper[j]) || !(lower[j] < upper[j]))
      fail(joint.name + " position range [" + std::to_string(lower[j]) + ", " + std::to_string(upper[j]) +
           "] after the margin is empty or not finite");
    if (!std::isfinite(vel[j]) || !(vel[j] > 0.0))
      fail(joint.name + " velocity limit " + std::to_string(vel[j]) + " is not positive");
    if (!std::isfinite(tau[j]) || !(tau[j] > 0.0))
      fail(joint.name + " motor torque limit " + std::to_string(tau[j]) + " is not positive");
  }

  auto make_zone = [](const SafetyBox& box, const char* kind) {
    if (!finite_pose(box.pose)) fail(std::string(kind) + " box '" + box.name + "' pose is not a finite rigid transform");
    if (!box.half_extents.allFinite() || !(box.half_extents.minCoeff() > 0.0))
      fail(std::string(kind) + " box '" + box.name + "' half_extents must be finite and > 0");
    Zone z;
    copy_name(z.name, box.name);
    z.box_from_base = box.pose.inverse(Eigen::Isometry);
    z.half_extents = box.half_extents;
    return z;
  };

  // Control points: both ends of each collision capsule, carrying its radius.
  std::array<ControlPoint, kMaxControlPoints> points{};
  int num_points = 0;
  double max_radius = 0.0;
  for (const core::Capsule& c : model.collision) {
    if (c.link < 0 || c.link > n) fail("capsule '" + c.name + "' link " + std::to_string(c.link) + " out of range");
    for (int end = 0; end < 2; ++end) {
      if (end == 1 && c.a == c.b) break;  // a sphere has one control point
      if (num_points == kMaxControlPoints)
        fail("more than " + std::to_string(kMaxControlPoints) + " capsule control points");
      ControlPoint& p = points[num_points++];
      p.link = c.link;
      p.point = end == 0 ? c.a : c.b;
      p.radius = c.radius;
      copy_name(p.name, c.name + (end == 0 ? " end a" : " end b"));
      max_radius = std::max(max_radius, c.radius);
    }
  }

  Zone keep_in;
  if (config.use_keep_in) {
    keep_in = make_zone(config.keep_in, "keep-in");
    if (config.keep_in.half_extents.minCoeff() <= max_radius)
      fail("keep-in box '" + config.keep_in.name + "' is thinner than the largest capsule radius");
  }
  std::array<Zone, kMaxKeepOut> keep_out{};
  for (size_t i = 0; i < config.keep_out.size(); ++i) keep_out[i] = make_zone(config.keep_out[i], "keep-out");

  // Commit only after everything validated.
  dof_ = n;
  lower_ = lower;
  upper_ = upper;
  velocity_limit_ = vel;
  torque_limit_ = tau;
  for (int j = 0; j < n; ++j) copy_name(joint_names_[j], model.joints[j].name);
  use_keep_in_ = config.use_keep_in;
  keep_in_ = keep_in;
  keep_out_ = keep_out;
  num_keep_out_ = static_cast<int>(config.keep_out.size());
  control_points_ = points;
  num_control_points_ = num_points;
}

int SafetyMonitor::zone_of(const Eigen::Vector3d& p, double radius) const noexcept {
  if (use_keep_in_) {
    const Eigen::Vector3d local = keep_in_.box_from_base * p;
    for (int i = 0; i < 3; ++i)
      if (std::abs(local[i]) > keep_in_.half_extents[i] - radius) return -1;
  }
  for (int z = 0; z < num_keep_out_; ++z) {
    const Eigen::Vector3d local = keep_out_[z].box_from_base * p;
    bool inside = true;
    for (int i = 0; i < 3 && inside; ++i) inside = std::abs(local[i]) < keep_out_[z].half_extents[i] + radius;
    if (inside) return 1 + z;
  }
  return 0;
}

Status SafetyMonitor::check(const core::VectorJ& q_ref, const core::VectorJ& qd_ref,
                            const core::VectorJ& tau_motor, const Eigen::Vector3d& tcp,
                            uint32_t& violated_bits, char* reason, int reason_capacity) const noexcept {
  violated_bits = 0;
  if (reason != nullptr && reason_capacity > 0) reason[0] = '\0';
  Report r{violated_bits, reason, reason_capacity};
  if (dof_ == 0) {
    r.bad_input = true;
    r.add(limit_bits::kJointPosition, "safety monitor not configured");
    return r.finish();
  }
  if (q_ref.size() != dof_ || qd_ref.size() != dof_ || tau_motor.size() != dof_) {
    r.bad_input = true;
    r.add(q_ref.size() != dof_ ? limit_bits::kJointPosition
                               : qd_ref.size() != dof_ ? limit_bits::kJointVelocity : limit_bits::kJointTorque,
          "joint vector sizes %d/%d/%d (q/qd/tau) for %d joints", static_cast<int>(q_ref.size()),
          static_cast<int>(qd_ref.size()), static_cast<int>(tau_motor.size()), dof_);
    return r.finish();
  }
  for (int j = 0; j < dof_; ++j) {
    const char* name = joint_names_[j].data();
    const double q = q_ref[j];
    if (std::isnan(q) || std::isinf(q)) {
      r.bad_input = true;
      r.add(limit_bits::kJointPosition, "%s position reference is %g", name, q);
    } else if (q > upper_[j]) {
      r.add(limit_bits::kJointPosition, "%s position %.4g rad beyond upper limit %.4g", name, q, upper_[j]);
    } else if (q < lower_[j]) {
      r.add(limit_bits::kJointPosition, "%s position %.4g rad beyond lower limit %.4g", name, q, lower_[j]);
    }
    const double qd = qd_ref[j];
    if (!std::isfinite(qd)) {
      r.bad_input = true;
      r.add(limit_bits::kJointVelocity, "%s velocity reference is %g", name, qd);
    } else if (std::abs(qd) > velocity_limit_[j]) {
      r.add(limit_bits::kJointVelocity, "%s velocity %.4g rad/s beyond %.4g", name, qd, velocity_limit_[j]);
    }
    const double tau = tau_motor[j];
    if (!std::isfinite(tau)) {
      r.bad_input = true;
      r.add(limit_bits::kJointTorque, "%s motor torque is %g", name, tau);
    } else if (std::abs(tau) > torque_limit_[j]) {
      r.add(limit_bits::kJointTorque, "%s motor torque %.4g N.m beyond %.4g", name, tau, torque_limit_[j]);
    }
  }
  if (!tcp.allFinite()) {
    r.bad_input = true;
    r.add(limit_bits::kWorkspace, "TCP position is not finite");
  } else {
    const int zone = zone_of(tcp, 0.0);
    if (zone < 0)
      r.add(limit_bits::kWorkspace, "TCP (%.3f, %.3f, %.3f) m outside keep-in box '%s'", tcp.x(), tcp.y(),
            tcp.z(), keep_in_.name.data());
    else if (zone > 0)
      r.add(limit_bits::kWorkspace, "TCP (%.3f, %.3f, %.3f) m inside keep-out box '%s'", tcp.x(), tcp.y(),
            tcp.z(), keep_out_[zone - 1].name.data());
  }
  return r.finish();
}

Status SafetyMonitor::check_control_points(const core::RobotData& data, uint32_t& violated_bits, char* reason,
                                           int reason_capacity) const noexcept {
  violated_bits = 0;
  if (reason != nullptr && reason_capacity > 0) reason[0] = '\0';
  Report r{violated_bits, reason, reason_capacity};
  for (int i = 0; i < num_control_points_; ++i) {
    const ControlPoint& c = control_points_[i];
    const Eigen::Vector3d p = data.link_rotation[c.link] * c.point + data.link_position[c.link];
    if (!p.allFinite()) {
      r.bad_input = true;
      r.add(limit_bits::kWorkspace, "%s position is not finite", c.name.data());
      continue;
    }
    const int zone = zone_of(p, c.radius);
    if (zone < 0)
      r.add(limit_bits::kWorkspace, "%s (%.3f, %.3f, %.3f) m outside keep-in box '%s'", c.name.data(), p.x(),
            p.y(), p.z(), keep_in_.name.data());
    else if (zone > 0)
      r.add(limit_bits::kWorkspace, "%s (%.3f, %.3f, %.3f) m inside keep-out box '%s'", c.name.data(), p.x(),
            p.y(), p.z(), keep_out_[zone - 1].name.data());
  }
  return r.finish();
}

bool SafetyMonitor::clamp(core::VectorJ& q_ref, core::VectorJ& qd_ref) const noexcept {
  if (dof_ == 0 || q_ref.size() != dof_ || qd_ref.size() != dof_) return false;
  bool changed = false;
  for (int j = 0; j < dof_; ++j) {
    double& q = q_ref[j];
    double& qd = qd_ref[j];
    if (q > upper_[j]) q = upper_[j], changed = true;
    if (q < lower_[j]) q = lower_[j], changed = true;
    if (qd > velocity_limit_[j]) qd = velocity_limit_[j], changed = true;
    if (qd < -velocity_limit_[j]) qd = -velocity_limit_[j], changed = true;
    // At a limit, a velocity further out would drive the integrated reference past it.
    if ((q >= upper_[j] && qd > 0.0) || (q <= lower_[j] && qd < 0.0)) qd = 0.0, changed = true;
  }
  return changed;
}

bool SafetyMonitor::clamp_torque(core::VectorJ& tau, char* reason, int reason_capacity) const noexcept {
  if (dof_ == 0 || tau.size() != dof_) return false;
  bool clamped = false;
  for (int j = 0; j < dof_; ++j) {
    const double wanted = tau[j];
    if (std::abs(wanted) <= torque_limit_[j]) continue;  // false for NaN
    tau[j] = std::isnan(wanted) ? 0.0 : std::copysign(torque_limit_[j], wanted);
    if (!clamped && reason != nullptr && reason_capacity > 0)
      std::snprintf(reason, static_cast<size_t>(reason_capacity), "%s motor torque %.4g N.m clamped to %.4g",
                    joint_names_[j].data(), wanted, tau[j]);
    clamped = true;
  }
  return clamped;
}

}  // namespace workcell::rt

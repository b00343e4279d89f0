#include "controller.hpp"

#include "workcell/frame_tree.hpp"

#include <chrono>
#include <ctime>
#include <algorithm>
#include <cmath>
#include <cstdarg>
#include <cstring>
#include <limits>
#include <random>
#include <sstream>

#include "compliance.hpp"
#include "payload_identification.hpp"
#include "workcell/core/config.hpp"
#include "workcell/core/kinematics.hpp"

namespace workcell::rt {

namespace {

using Vector6 = Eigen::Matrix<double, 6, 1>;

// A list of one non-negative number per joint.
core::VectorJ joint_gains(const config::Section& s, const std::string& key, int n) {
  const std::vector<double> v = s.numbers(key, n);
  for (int i = 0; i < n; ++i) {
    if (v[i] < 0) s.fail(key, "entry " + std::to_string(i) + " must be non-negative, got " + std::to_string(v[i]));
  }
  return Eigen::Map<const Eigen::VectorXd>(v.data(), n);
}

}  // namespace

ControllerConfig load_controller_config(const std::string& path, const core::RobotModel& model) {
  const config::Document doc(path);
  const config::Section root = doc.root();
  const double inf = std::numeric_limits<double>::infinity();
  auto non_negative = [&](const config::Section& s, const char* key, double fallback) { return s.number_in(key, 0.0, inf, fallback); };
  const int n = model.dof();
  ControllerConfig c;
  const config::Section servo = root.section("servo");
  c.gains.kp = joint_gains(servo, "kp", n);
  c.gains.ki = joint_gains(servo, "ki", n);
  c.gains.kd = joint_gains(servo, "kd", n);
  c.gains.integral_limit = joint_gains(servo, "integral_limit", n);
  servo.finish();
  c.stream_timeout = non_negative(root, "stream_timeout", c.stream_timeout);
  c.joint_speed_fraction = non_negative(root, "joint_speed_fraction", c.joint_speed_fraction);
  const double v = non_negative(root, "cartesian_speed", 0.25), w = non_negative(root, "cartesian_angular_speed", 1.0);
  const double a = non_negative(root, "cartesian_acceleration", 1.0), al = non_negative(root, "cartesian_angular_acceleration", 4.0);
  c.twist_limit << v, v, v, w, w, w;
  c.twist_acceleration << a, a, a, al, al, al;
  if (const auto lt = root.section_if("lead_through")) {
    c.linear_damping = non_negative(*lt, "linear_damping", c.linear_damping);
    c.angular_damping = non_negative(*lt, "angular_damping", c.angular_damping);
    c.force_deadband = non_negative(*lt, "force_deadband", c.force_deadband);
    c.torque_deadband = non_negative(*lt, "torque_deadband", c.torque_deadband);
    lt->finish();
  }
  if (const auto cf = root.section_if("collision_filter")) {
    c.collision_filter = cf->boolean("enabled", true);
    c.relaxed_filter = cf->boolean("relaxed", true);
    c.filter_alpha = non_negative(*cf, "alpha", c.filter_alpha);
    c.filter_d0 = non_negative(*cf, "d0", c.filter_d0);
    cf->finish();
  }
  c.payload_file = root.text("payload_file", "");
  if (const auto h = root.section_if("hybrid")) {
    c.force_gain = non_negative(*h, "force_gain", c.force_gain);
    c.torque_gain = non_negative(*h, "torque_gain", c.force_gain);
    c.pose_gain = non_negative(*h, "pose_gain", c.pose_gain);
    c.skill_filter = non_negative(*h, "skill_filter", c.skill_filter);
    h->finish();
  }
  if (const auto lq = root.section_if("lq_tracking")) c.lq_tracking = LqTrackingMode::from_config(*lq, model, c.stream_timeout);
  if (const auto st = root.section_if("stream")) {
    c.stream_speed_fraction = st->number_in("speed_fraction", 1e-3, 1.0, c.stream_speed_fraction);
    c.stream_acceleration_time = st->number_in("acceleration_time", 1e-3, 10.0, c.stream_acceleration_time);
    c.stream_jerk_time = st->number_in("jerk_time", 1e-3, 5.0, c.stream_jerk_time);
    c.stream_limit_margin = st->number_in("limit_margin", 0.0, 0.2, c.stream_limit_margin);
    st->finish();
  }
  root.finish();
  return c;
}

namespace {

TwistMode::Params twist_params(const core::RobotModel& model, const ControllerConfig& config) {
  TwistMode::Params p;
  p.twist_limit = config.twist_limit;
  p.twist_acceleration = config.twist_acceleration;
  p.stream_timeout = config.stream_timeout;
  p.compliance.compliance << config.linear_damping, config.linear_damping, config.linear_damping, config.angular_damping,
      config.angular_damping, config.angular_damping;
  p.compliance.max_linear_speed = config.twist_limit[0];
  p.compliance.max_angular_speed = config.twist_limit[3];
  p.compliance.max_joint_velocity = model.velocity_limits();
  p.compliance.force_deadband = config.force_deadband;
  p.compliance.torque_deadband = config.torque_deadband;
  p.collision_filter = config.collision_filter;
  p.filter.alpha = config.filter_alpha;
  p.filter.d0 = config.filter_d0;
  p.filter.relaxed = config.relaxed_filter;
  return p;
}

// 64 random bits, never 0 (0 is "no session": an unarmed amplifier, an unset field). Drawn once
// per run, so that a command or an armed amplifier left from an earlier run cannot pass for this one.
int64_t draw_session() {
  std::random_device device;
  uint64_t s = 0;
  while (s == 0) s = (static_cast<uint64_t>(device()) << 32) ^ device();
  return static_cast<int64_t>(s);
}

StreamMode::Params stream_params(const core::RobotModel& model, const ControllerConfig& config) {
  StreamMode::Params p;
  p.speed = config.stream_speed_fraction * model.velocity_limits();
  p.acceleration = p.speed / config.stream_acceleration_time;
  p.jerk = p.acceleration / config.stream_jerk_time;
  p.lower = model.lower_limits().array() + config.stream_limit_margin;
  p.upper = model.upper_limits().array() - config.stream_limit_margin;
  p.stream_timeout = config.stream_timeout;
  p.collision_filter = config.collision_filter;
  p.filter.alpha = config.filter_alpha;
  p.filter.d0 = config.filter_d0;
  p.filter.relaxed = config.relaxed_filter;
  return p;
}

// The analytic IK of the stream's TARGET_POSE, or none for a robot not of its family.
std::unique_ptr<core::AnalyticIk> stream_ik(const core::RobotModel& model) {
  try {
    return std::make_unique<core::AnalyticIk>(model);
  } catch (const std::exception&) {
    return nullptr;
  }
}

LqTrackingMode::Params lq_defaults(const core::RobotModel& model, double stream_timeout) {
  LqTrackingMode::Params p = LqTrackingMode::defaults(model);
  p.stream_timeout = stream_timeout;
  return p;
}

HybridForceMode::Params hybrid_params(const ControllerConfig& config) {
  HybridForceMode::Params p;
  p.twist_limit = config.twist_limit;
  p.pose_gain = config.pose_gain;
  p.force_gain = config.force_gain;
  p.torque_gain = config.torque_gain;
  p.skill_filter = config.skill_filter;
  return p;
}

}  // namespace

Controller::Controller(const core::RobotModel& model, ControllerConfig config, int64_t session)
    : model_(model),
      config_(std::move(config)),
      session_(session != 0 ? session : draw_session()),
      trajectory_mode_(model, config_.joint_speed_fraction, config_.trajectory_start_tolerance),
      twist_mode_(model, twist_params(model, config_)),
      hybrid_mode_(model, hybrid_params(config_)),
      stream_mode_(model, stream_params(model, config_)),
      lq_mode_(model, config_.lq_tracking ? *config_.lq_tracking : lq_defaults(model, config_.stream_timeout)),
      data_(model),
      servo_(model, config_.gains),
      sensor_frame_(model.frame_id("ft_sensor")) {
  const int n = model.dof();
  q_.setZero(n);
  qd_.setZero(n);
  tau_.setZero(n);
  ref_.q.setZero(n);
  ref_.qd.setZero(n);
  ref_.qdd.setZero(n);
  SafetyConfig sc;
  auto box = [](const char* name, const Eigen::Vector3d& lo, const Eigen::Vector3d& hi) {
    SafetyBox b;
    b.name = name;
    b.pose.translation() = 0.5 * (lo + hi);
    b.half_extents = 0.5 * (hi - lo);
    return b;
  };
  sc.use_keep_in = true;
  sc.keep_in = box("keep-in", config_.keep_in_min, config_.keep_in_max);
  for (const auto& [lo, hi] : config_.keep_out) sc.keep_out.push_back(box("keep-out", lo, hi));
  safety_.configure(model, sc);
  if (!config_.payload_file.empty()) payload_ = std::make_unique<PayloadEstimate>(load_payload(config_.payload_file));
  obstacles_.initialise([](std::vector<core::Obstacle>& list) { list.reserve(64); });
  published_reference_.initialise([&](core::VectorJ& q) { q = ref_.q; });
  published_reference_stream_.initialise([&](core::VectorJ& q) { q = ref_.q; });
  ik_ = stream_ik(model);
  ik_data_ = std::make_unique<core::RobotData>(model);
  input_.data = &data_;
}

Controller::~Controller() = default;

void Controller::reject(int64_t seq, const std::string& why) {
  Rejection& r = rejections_.writable();
  std::snprintf(r.text, sizeof r.text, "%s", why.c_str());  // bounded: the status copy never reallocates
  r.seq = seq;
  rejections_.publish();
}

void Controller::refuse(int64_t seq, const std::string& why) {
  refused_.fetch_add(1, std::memory_order_relaxed);
  reject(seq, why);
}

void Controller::undecodable(const char* channel, size_t bytes) {
  undecodable_.fetch_add(1, std::memory_order_relaxed);
  reject(-1, std::string("undecodable ") + channel + " (" + std::to_string(bytes) + " bytes)");
}

// Cycle side: the first reason stays until the stop is reset (the others follow from it).
void Controller::stop(const char* fmt, ...) noexcept {
  if (stopped_) return;
  stopped_ = true;
  stopped_shared_.store(true, std::memory_order_relaxed);
  va_list args;
  va_start(args, fmt);
  std::vsnprintf(stop_text_, sizeof stop_text_, fmt, args);
  va_end(args);
}

bool Controller::submit(const controller_command_t& c) {
  auto finite = [](const double* v, int k) {
    for (int i = 0; i < k; ++i)
      if (!std::isfinite(v[i])) return false;
    return true;
  };
  std::ostringstream why;
  if (c.session != session_) {
    why << "command for controller session " << c.session << "; this controller is session " << session_ << " (restarted?)";
  } else if (!c.alarm_reset && stopped_shared_.load(std::memory_order_relaxed)) {
    why << "the controller is stopped (CONTROLLER_STATUS safety_text says why): only a command with alarm_reset is "
           "taken, and it re-arms the controller";
  } else if (c.mode < controller_command_t::MODE_HOLD || c.mode > controller_command_t::MODE_LQ_TRACKING) {
    why << "unknown mode " << int(c.mode);
  } else if (c.mode == controller_command_t::MODE_CARTESIAN_PATH && c.num_path_points < 1) {
    why << "a Cartesian path needs at least one key point";
  } else if (!finite(c.force_reference, 6)) {
    why << "force_reference has a non-finite entry";
  } else if (!std::isfinite(c.speed_scale) || c.speed_scale < 0 || c.speed_scale > 1) {
    why << "speed_scale " << c.speed_scale << " not in [0, 1]";
  } else if (!finite(c.twist, 6)) {
    why << "twist has a non-finite entry";
  }
  PreparedCommand& p = commands_.writable();  // reused: every field a mode reads is set again
  p.path_motion = false;
  p.twist_target.setZero();
  p.force_reference.setZero();
  std::fill(p.force_axes, p.force_axes + 6, false);
  if (why.str().empty()) {
    if (Mode* mode = mode_for(c.mode)) {
      published_reference_.take();
      why << mode->prepare(c, published_reference_.current(), p);  // from the cycle's reference as of its last step
    }
  }
  if (!why.str().empty()) {
    refused_.fetch_add(1, std::memory_order_relaxed);
    reject(c.seq, why.str());
    return false;
  }
  p.seq = c.seq;
  p.mode = c.mode;
  p.alarm_reset = c.alarm_reset;
  commands_.publish();
  stream_from_valid_ = false;  // the robot may move elsewhere: an unreachable target's search starts from the reference
  return true;
}

void Controller::refuse_stream(int64_t seq, const std::string& why) {
  stream_refused_.fetch_add(1, std::memory_order_relaxed);
  Rejection& r = stream_rejections_.writable();
  std::snprintf(r.text, sizeof r.text, "teleop target seq %lld: %s", static_cast<long long>(seq), why.c_str());
  r.seq = seq;
  stream_rejections_.publish();
}

void Controller::undecodable_stream(size_t bytes) {
  undecodable_.fetch_add(1, std::memory_order_relaxed);
  Rejection& r = stream_rejections_.writable();
  std::snprintf(r.text, sizeof r.text, "undecodable TELEOP_TARGET (%zu bytes)", bytes);
  r.seq = -1;
  stream_rejections_.publish();
}

bool Controller::submit_stream(const teleop_target_t& t, int64_t received_ns) {
  const int n = model_.dof();
  auto finite = [](const double* v, int k) {
    for (int i = 0; i < k; ++i)
      if (!std::isfinite(v[i])) return false;
    return true;
  };
  std::ostringstream why;
  StreamTarget& out = streams_.writable();
  if (t.session != session_) {
    why << "for controller session " << t.session << "; this controller is session " << session_ << " (restarted?)";
  } else if (t.seq <= stream_taken_seq_) {
    why << "stale: seq not newer than the last taken, " << stream_taken_seq_;
  } else if (t.kind == teleop_target_t::TARGET_JOINTS) {
    if (t.num_joints != n || static_cast<int>(t.joints.size()) != n || static_cast<int>(t.joint_velocities.size()) != n) {
      why << "num_joints is " << t.num_joints << " (" << t.joints.size() << " joints, " << t.joint_velocities.size()
          << " joint_velocities), expected " << n;
    } else if (!finite(t.joints.data(), n)) {
      why << "joints has a non-finite entry";
    } else if (!finite(t.joint_velocities.data(), n)) {
      why << "joint_velocities has a non-finite entry";
    } else {
      for (int i = 0; i < n && why.str().empty(); ++i) {
        const core::Joint& j = model_.joints[i];
        if (t.joints[i] < j.lower || t.joints[i] > j.upper)
          why << "joints[" << i << "] (" << j.name << ") = " << t.joints[i] << " rad outside [" << j.lower << ", " << j.upper << "]";
        else if (std::abs(t.joint_velocities[i]) > j.velocity_limit)
          why << "joint_velocities[" << i << "] (" << j.name << ") = " << t.joint_velocities[i] << " rad/s beyond its speed limit "
              << j.velocity_limit;
      }
    }
    if (why.str().empty()) {
      out.q = Eigen::Map<const Eigen::VectorXd>(t.joints.data(), n);
      out.qd = Eigen::Map<const Eigen::VectorXd>(t.joint_velocities.data(), n);
      out.pose.setIdentity();
      out.reachable = true;
      out.shortfall = out.shortfall_angle = 0.0;
    }
  } else if (t.kind == teleop_target_t::TARGET_POSE) {
    why << solve_pose(t, out);
  } else {
    why << "unknown kind " << int(t.kind) << " (TARGET_POSE " << int(teleop_target_t::TARGET_POSE) << ", TARGET_JOINTS "
        << int(teleop_target_t::TARGET_JOINTS) << ")";
  }
  if (why.str().empty()) {
    // The cycle's workspace check would stop the robot short of a TCP outside the zones, from
    // speed: such a target is refused instead, so the stream's last good one stays in force and
    // is approached within the generator's limits. (SafetyMonitor is read-only after construction.)
    core::forward_kinematics(model_, *ik_data_, out.q);
    const Eigen::Isometry3d pose_at = core::frame_pose(model_, *ik_data_, model_.tool_frame);
    const Eigen::Vector3d at = pose_at.translation();
    uint32_t bits = 0;
    char reason[SafetyMonitor::kReasonCapacity];
    const core::VectorJ zero = core::VectorJ::Zero(n);
    safety_.check(out.q, zero, zero, at, bits, reason, sizeof reason);
    if (bits & controller_status_t::LIMIT_WORKSPACE) why << "its " << reason << " (the workspace zones of controller.yaml)";
    if (why.str().empty()) {
      stream_from_ = pose_at;
      stream_from_valid_ = true;
    }
  }
  if (!why.str().empty()) {
    refuse_stream(t.seq, why.str());
    return false;
  }
  stream_taken_seq_ = t.seq;
  out.seq = t.seq;
  out.utime = t.utime;
  out.received_ns = received_ns;
  out.deadman = t.deadman;
  out.kind = t.kind;
  streams_.publish();
  return true;
}

std::string Controller::solve_pose(const teleop_target_t& t, StreamTarget& out) {
  const int n = model_.dof();
  if (!ik_) return "TARGET_POSE: this robot has no analytic IK; send TARGET_JOINTS";
  const double* p = t.pose.position;
  const double* o = t.pose.orientation;
  for (int i = 0; i < 3; ++i)
    if (!std::isfinite(p[i])) return "pose.position has a non-finite entry";
  for (int i = 0; i < 4; ++i)
    if (!std::isfinite(o[i])) return "pose.orientation has a non-finite entry";
  const Eigen::Quaterniond r1(o[0], o[1], o[2], o[3]);
  if (std::abs(r1.norm() - 1.0) > 1e-3) {
    std::ostringstream why;
    why << "pose.orientation is not a unit quaternion (w, x, y, z): its norm is " << r1.norm();
    return why.str();
  }
  Eigen::Isometry3d target = Eigen::Isometry3d::Identity();
  target.linear() = r1.normalized().toRotationMatrix();
  target.translation() << p[0], p[1], p[2];
  out.pose = target;
  out.qd.setZero(n);
  out.reachable = true;
  out.shortfall = out.shortfall_angle = 0.0;
  published_reference_stream_.take();
  const core::VectorJ& seed = published_reference_stream_.current();
  if (ik_->solve_nearest(target, seed, *ik_data_, out.q)) return "";
  // Out of reach: the nearest reachable pose on the way from the last target taken (else from
  // where the reference is), by bisection on s in [0, 1] of (lerp, slerp)(s) between that pose
  // and the target. From the last target, not the moving reference: the reference's path between
  // targets is not the operator's, and a target held out of reach keeps its answer.
  core::forward_kinematics(model_, *ik_data_, seed);
  const Eigen::Isometry3d from = stream_from_valid_ ? stream_from_ : core::frame_pose(model_, *ik_data_, model_.tool_frame);
  const Eigen::Quaterniond r0(from.linear()), r1n = r1.normalized();
  auto along = [&](double s) {
    Eigen::Isometry3d T = Eigen::Isometry3d::Identity();
    T.linear() = r0.slerp(s, r1n).toRotationMatrix();
    T.translation() = (1.0 - s) * from.translation() + s * target.translation();
    return T;
  };
  core::VectorJ q = seed;
  double lo = 0.0, hi = 1.0;
  if (ik_->solve_nearest(from, seed, *ik_data_, q)) {
    out.q = q;
    for (int k = 0; k < 24; ++k) {
      const double mid = 0.5 * (lo + hi);
      if (ik_->solve_nearest(along(mid), seed, *ik_data_, q)) {
        lo = mid;
        out.q = q;
      } else {
        hi = mid;
      }
    }
  } else {
    out.q = seed;  // not even the reference's own pose solves (a limit): hold there
  }
  const Eigen::Isometry3d reached = along(lo);
  out.reachable = false;
  out.shortfall = (target.translation() - reached.translation()).norm();
  out.shortfall_angle = Eigen::Quaterniond(reached.linear()).angularDistance(r1n);
  return "";
}

void Controller::set_wrench(const wrench_t& w) {
  Vector6 v;
  v << w.force[0], w.force[1], w.force[2], w.torque[0], w.torque[1], w.torque[2];
  if (!v.allFinite()) return;
  wrench_saturated_ = 0;
  for (int i = 0; i < 6; ++i) wrench_saturated_ |= w.saturated[i] ? (1u << i) : 0u;
  if (wrench_saturated_) return;  // the gauge reads its range limit, not the load: no measurement
  wrench_ = v;
  wrench_watchdog_.fed(utime_);
}

void Controller::set_obstacles(const obstacle_list_t& list) {
  Eigen::Isometry3d placement = Eigen::Isometry3d::Identity();  // the list's frame in this base
  if (list.frame == "world") {
    if (!world_placed_) {
      // Kept until FRAMES says where this base stands, then placed (set_frames).
      world_obstacles_ = list;
      world_obstacles_pending_ = true;
      return reject(-1, "OBSTACLES in frame 'world' before FRAMES placed " + base_frame_ + ": held until it does");
    }
    placement = world_in_base_;
  } else if (!list.frame.empty() && list.frame != "base_link" && list.frame != base_frame_) {
    return reject(-1, "OBSTACLES in frame '" + list.frame.substr(0, 64) + "': this controller takes its own base frame (" + base_frame_ +
                          ") or 'world'; the previous obstacles stay");
  }
  world_obstacles_pending_ = false;
  std::vector<core::Obstacle> obstacles;
  obstacles.reserve(list.obstacles.size());
  for (const obstacle_t& o : list.obstacles) {
    core::Obstacle ob;
    const Eigen::Quaterniond q(o.pose.orientation[0], o.pose.orientation[1], o.pose.orientation[2], o.pose.orientation[3]);
    if (!(q.norm() > 0.5)) continue;
    ob.pose.linear() = q.normalized().toRotationMatrix();
    ob.pose.translation() << o.pose.position[0], o.pose.position[1], o.pose.position[2];
    ob.pose = placement * ob.pose;
    ob.radius = o.radius;
    ob.half_length = o.half_length;
    ob.half_extents << o.half_extents[0], o.half_extents[1], o.half_extents[2];
    switch (o.shape) {
      case obstacle_t::SHAPE_SPHERE: ob.type = core::ShapeType::kSphere; break;
      case obstacle_t::SHAPE_CAPSULE:
      case obstacle_t::SHAPE_CYLINDER: ob.type = core::ShapeType::kCapsule; break;  // conservative
      case obstacle_t::SHAPE_BOX: ob.type = core::ShapeType::kBox; break;
      case obstacle_t::SHAPE_PLANE: ob.type = core::ShapeType::kPlane; break;
      default: continue;
    }
    try {
      core::check_obstacle(ob);
    } catch (const std::exception&) {
      continue;  // a malformed obstacle is dropped; the rest still protect the robot
    }
    obstacles.push_back(ob);
  }
  static_obstacles_ = std::move(obstacles);
  publish_obstacles();
}

void Controller::set_frames(const frame_list_t& frames) {
  std::string why;
  const auto tree = FrameTree::from_message(frames, &why);
  Eigen::Isometry3d world;
  if (tree && tree->has(base_frame_) && tree->lookup(base_frame_, "world", world, &why)) {
    world_in_base_ = world;
    world_placed_ = true;
  }
  if (other_arm_) {
    const bool was_placed = other_arm_->placed();
    if (!other_arm_->set_frames(frames, why) && !was_placed) reject(-1, "FRAMES do not place the other arm: " + why);
  }
  if (world_obstacles_pending_ && world_placed_) set_obstacles(world_obstacles_);
}

void Controller::set_other_arm_status(const controller_status_t& status) {
  if (!other_arm_) return;
  std::string why;
  if (!other_arm_->update(status, cycle_utime_.load(std::memory_order_relaxed), why)) return reject(-1, why);
  other_arm_utime_.store(other_arm_->status_utime(), std::memory_order_relaxed);
  publish_obstacles();
}

void Controller::publish_obstacles() {
  std::vector<core::Obstacle>& obstacles = obstacles_.writable();
  obstacles.clear();
  // The other arm first: the filter keeps a bounded number of obstacles and must never drop it.
  if (other_arm_) obstacles.insert(obstacles.end(), other_arm_->capsules().begin(), other_arm_->capsules().end());
  obstacles.insert(obstacles.end(), static_obstacles_.begin(), static_obstacles_.end());
  obstacles_.publish();
}

void Controller::other_arm_check() noexcept {
  if (!other_arm_) return;
  const int64_t seen = other_arm_utime_.load(std::memory_order_relaxed);
  constexpr int64_t kUnseenMicros = 100000;  // ten of its status periods
  if (seen != 0 && utime_ - seen <= kUnseenMicros) return;
  limits_ |= controller_status_t::LIMIT_CLEARANCE;
  if (limit_text_[0] != '\0') return;
  if (seen == 0)
    std::snprintf(limit_text_, sizeof limit_text_, "the other arm is not seen yet (%s)", other_arm_->status_channel().c_str());
  else
    std::snprintf(limit_text_, sizeof limit_text_, "the other arm unseen for %.0f ms (%s): the filter keeps it where it was",
                  (utime_ - seen) * 1e-3, other_arm_->status_channel().c_str());
}

Mode* Controller::mode_for(int8_t mode) noexcept {
  switch (mode) {
    case controller_command_t::MODE_JOINT_TARGET:
    case controller_command_t::MODE_JOINT_TRAJECTORY: return &trajectory_mode_;
    case controller_command_t::MODE_CARTESIAN_VELOCITY:
    case controller_command_t::MODE_LEAD_THROUGH: return &twist_mode_;
    case controller_command_t::MODE_CARTESIAN_PATH:
    case controller_command_t::MODE_HYBRID_FORCE: return &hybrid_mode_;
    case controller_command_t::MODE_STREAM: return &stream_mode_;
    case controller_command_t::MODE_LQ_TRACKING: return &lq_mode_;
    default: return nullptr;  // HOLD: the reference stays
  }
}

void Controller::enter_hold(const core::VectorJ& at) noexcept {
  mode_ = controller_command_t::MODE_HOLD;
  mode_object_ = nullptr;
  ref_.q = at;
  ref_.qd.setZero();
  ref_.qdd.setZero();
  ref_.twist.setZero();
  twist_mode_.halt();
}

// Switches to a command the receive side prepared, at the start of a cycle; modes change only
// from the current reference, so the reference never jumps.
void Controller::apply(const PreparedCommand& c) noexcept {
  if (c.alarm_reset) {
    alarm_reset_request_ = true;
    stopped_ = false;
    stopped_shared_.store(false, std::memory_order_relaxed);
    stop_text_[0] = '\0';
  }
  if (stopped_) return;
  command_seq_ = c.seq;
  if (c.mode == controller_command_t::MODE_CARTESIAN_VELOCITY && mode_ == c.mode) {
    twist_mode_.stream(c, utime_);  // a stream update: the mode goes on
    return;
  }
  mode_start_ = cycles_ * 1e-3;
  if (c.mode == controller_command_t::MODE_HOLD) {
    enter_hold(ref_.q);
  } else {
    mode_ = c.mode;
    mode_object_ = mode_for(c.mode);
    mode_object_->enter(c, input_, ref_);
  }
  state_ = controller_status_t::STATE_MOVING;
  // Under force control the admittance already integrates the force error.
  bool force_control = false;
  for (bool axis : c.force_axes) force_control = force_control || axis;
  servo_.set_integral(!force_control);
}

// What the modes share, once per cycle: the reference's kinematics and the external wrench at its TCP.
void Controller::cycle_input() noexcept {
  core::forward_kinematics(model_, data_, ref_.q);
  core::frame_jacobian(model_, data_, model_.tool_frame, data_.jacobian);
  input_.tcp = core::frame_pose(model_, data_, model_.tool_frame);
  input_.utime = utime_;
  input_.wrench = nullptr;
  if (wrench_saturated_) {
    static const char* const kAxes[] = {"fx", "fy", "fz", "tx", "ty", "tz"};
    limits_ |= controller_status_t::LIMIT_FORCE;
    if (limit_text_[0] == '\0') {
      int axis = 0;
      while (!(wrench_saturated_ & (1u << axis))) ++axis;
      std::snprintf(limit_text_, sizeof limit_text_, "F/T sensor saturated (%s first): the wrench is no measurement, motion on it stops",
                    kAxes[axis]);
    }
  } else if (!wrench_watchdog_.stale(utime_, static_cast<int64_t>(config_.stream_timeout * 1e6))) {
    // The sensor reads what the tool transmits: the push on the tool once the payload and bias
    // are removed.
    const Eigen::Isometry3d sensor = core::frame_pose(model_, data_, sensor_frame_);
    const Vector6 external = payload_ ? external_wrench(*payload_, sensor.linear(), wrench_) : wrench_;
    wrench_at_tcp_ = wrench_at(sensor, input_.tcp.translation(), external);
    input_.wrench = &wrench_at_tcp_;
  }
  input_.obstacles = &obstacles_.current();
  input_.obstacles_version = obstacles_version_;
  input_.skill = &skills_.current();
  const StreamTarget& stream = streams_.current();
  input_.stream = &stream;
  input_.stream_age = stream.seq < 0 ? std::numeric_limits<double>::infinity() : (utime_ - stream_seen_utime_) * 1e-6;
  input_.q_measured = &q_;
  input_.qd_measured = &qd_;
}

// The latest stream target, its age counted on the cycle's clock from the cycle it was first seen
// (senders stamp with their own clocks), and its arrival kept until a command computed from it goes out.
void Controller::take_stream() noexcept {
  stream_pending_ns_ = 0;
  const StreamTarget* taken = streams_.take();
  if (!taken || taken->seq == stream_seen_seq_) return;
  stream_seen_seq_ = taken->seq;
  stream_seen_utime_ = utime_;
  stream_pending_ns_ = taken->received_ns;
}

void Controller::command_published(int64_t now_ns) noexcept {
  if (stream_answer_ns_ == 0) return;
  stream_latency_.add((now_ns - stream_answer_ns_) * 1e-3);
  stream_answer_ns_ = 0;
}

bool Controller::set_skill_model(const skill_model_t& m) {
  std::string why;
  SkillKind kind = SkillKind::kNone;
  const bool names_are = m.dim == 3 && static_cast<int>(m.variable_names.size()) == 3 && m.variable_names[0] == "x" &&
                         m.variable_names[1] == "y" && m.variable_names[2] == "fz";
  // The 6 -> 6 kind's variables, as the learner names them (workcell.learning.pipeline
  // WRENCH_NAMES + TWIST_NAMES): a model of other quantities, or of these in another order,
  // would be evaluated on the wrong inputs without a word.
  static const char* const kWrenchTwist[12] = {"fx", "fy", "fz", "tx", "ty", "tz", "vx", "vy", "vz", "wx", "wy", "wz"};
  int wrong_name = -1;
  if (m.input_dim == 6 && m.output_dim == 6) {
    for (int i = 0; i < 12 && wrong_name < 0; ++i)
      if (i >= static_cast<int>(m.variable_names.size()) || m.variable_names[i] != kWrenchTwist[i]) wrong_name = i;
  }
  if (m.input_dim == 6 && m.output_dim == 6 && wrong_name >= 0) {
    why = "skill model '" + m.name + "': a 6 -> 6 model must name its variables fx, fy, fz, tx, ty, tz (the wrench at "
          "the TCP) then vx, vy, vz, wx, wy, wz (the corrective twist); variable " + std::to_string(wrong_name) + " is " +
          (wrong_name < static_cast<int>(m.variable_names.size()) ? "'" + m.variable_names[wrong_name] + "'" : "missing") +
          ", expected '" + kWrenchTwist[wrong_name] + "'";
  } else if (m.input_dim == 6 && m.output_dim == 6) {
    kind = SkillKind::kWrenchToTwist;
  } else if (m.input_dim == 2 && m.output_dim == 1 && names_are) {
    kind = SkillKind::kPoseToForce;
  } else if (m.input_dim == 2 && m.output_dim == 1) {
    why = "skill model '" + m.name + "': a 2 -> 1 model must name its variables x, y (the TCP in base_link) and fz";
  } else {
    why = "skill model '" + m.name + "': expected 6 inputs (wrench) and 6 outputs (twist), or inputs x, y and "
          "output fz; got " + std::to_string(m.input_dim) + " and " + std::to_string(m.output_dim);
  }
  if (why.empty()) {
    try {
      SkillModel& skill = skills_.writable();
      skill.model.configure(m);
      skill.kind = kind;
      skills_.publish();
    } catch (const std::exception& e) {
      why = "skill model '" + m.name + "': " + e.what();
    }
  }
  if (!why.empty()) {
    reject(m.seq, why);
    return false;
  }
  return true;
}

namespace {
// CPU time of the calling thread, µs: the controller's own cost, without the time the host takes
// the core away (the wall-clock compute time includes both).
double thread_cpu_us() noexcept {
  timespec ts{};
  clock_gettime(CLOCK_THREAD_CPUTIME_ID, &ts);
  return ts.tv_sec * 1e6 + ts.tv_nsec * 1e-3;
}
}  // namespace

// The amplifier's word on who commands it: armed to another session stops this controller (its
// commands are ignored there, so holding "servo on" here would be a lie); commands it ignored or
// refused since the last status period are reported.
void Controller::authority_checks(const dsa_status_t& status) noexcept {
  if (status.armed_session != 0 && status.armed_session != session_) {
    stop("amplifier armed to session %lld, not this controller's %lld: another controller commands it; "
         "once it is gone, send alarm_reset to re-arm",
         static_cast<long long>(status.armed_session), static_cast<long long>(session_));
  }
  dsa_foreign_ = status.foreign_commands;
  dsa_refused_ = status.refused_commands;
  if (dsa_foreign_ > dsa_foreign_reported_ || dsa_refused_ > dsa_refused_reported_) {
    limits_ |= controller_status_t::LIMIT_DSA_ALARM;
    std::snprintf(limit_text_, sizeof limit_text_,
                  "amplifier ignored %lld commands of another session and refused %lld packets (since its power-up)",
                  static_cast<long long>(dsa_foreign_), static_cast<long long>(dsa_refused_));
  }
}

// A position reference that moves a joint faster than its speed limit in one period is never
// sent: it goes at most velocity_limit * dt from the last one (the mode's own reference, a
// function of time or integrated, catches up within the limit).
void Controller::limit_reference_speed(const core::VectorJ& previous, double dt) noexcept {
  const core::VectorJ& limit = safety_.velocity_limit();
  for (int i = 0; i < model_.dof(); ++i) {
    const double step = ref_.q[i] - previous[i], most = limit[i] * dt;
    if (std::abs(step) <= most) continue;
    if (!(limits_ & controller_status_t::LIMIT_JOINT_VELOCITY))
      std::snprintf(limit_text_, sizeof limit_text_, "%s reference at %.4g rad/s, limited to %.4g", model_.joints[i].name.c_str(),
                    step / dt, limit[i]);
    limits_ |= controller_status_t::LIMIT_JOINT_VELOCITY;
    ref_.q[i] = previous[i] + std::copysign(most, step);
  }
}

bool Controller::step(const dsa_status_t& status, dsa_command_t& command) noexcept {
  // Only a newer tick of the same amplifier clocks the loop: a duplicated or replayed status
  // answered here would run more cycles than the amplifier ticked, count its seq jumps back and
  // forth as overruns, and send commands for cycles long gone.
  const bool same_boot = last_seq_ >= 0 && status.boot_id == boot_id_;
  if (same_boot && status.seq <= last_seq_) {
    ++stale_dsa_status_;
    return false;
  }
  const auto t0 = std::chrono::steady_clock::now();
  const double cpu0 = thread_cpu_us();
  const int n = model_.dof();
  const double dt = 1e-3;
  limits_ = 0;
  limit_text_[0] = '\0';
  if (last_seq_ < 0 || !same_boot) {
    // The first status, or an amplifier that restarted: its seq starts again (no lost cycles),
    // and its counters too.
    if (last_seq_ >= 0)
      stop("amplifier restarted (boot %llx after %llx): send alarm_reset to re-arm",
           static_cast<unsigned long long>(status.boot_id), static_cast<unsigned long long>(boot_id_));
    boot_id_ = status.boot_id;
    last_seq_ = -1;
    dsa_foreign_reported_ = status.foreign_commands;
    dsa_refused_reported_ = status.refused_commands;
  }
  utime_ = status.utime;
  seq_ = status.seq;
  if (last_seq_ >= 0 && status.seq > last_seq_ + 1) {
    overruns_ += status.seq - last_seq_ - 1;
    limits_ |= controller_status_t::LIMIT_MISSED_CYCLES;
  }
  last_seq_ = status.seq;
  ++cycles_;

  command.utime = status.utime;
  command.seq = cycles_;
  command.status_seq = status.seq;
  command.session = session_;
  command.num_axes = n;
  command.mode = dsa_command_t::MODE_TORQUE;
  command.motor_torque.resize(n);  // sizes are stable after the first cycle: no reallocation
  command.motor_current.resize(n);
  command.brake_release.resize(n);
  command.motor_position_reference.resize(n);
  command.alarm_reset = false;

  const bool sane = status.num_axes == n && static_cast<int>(status.motor_position.size()) == n &&
                    static_cast<int>(status.motor_velocity.size()) == n;
  if (sane) {
    for (int i = 0; i < n; ++i) {
      q_[i] = status.motor_position[i] / model_.drive.gear_ratio[i];
      qd_[i] = status.motor_velocity[i] / model_.drive.gear_ratio[i];
    }
  }
  if (!sane || !q_.allFinite() || !qd_.allFinite()) {
    // A status we cannot read: command nothing and let the amplifier's watchdog decide.
    std::fill(command.motor_torque.begin(), command.motor_torque.end(), 0.0);
    std::fill(command.motor_current.begin(), command.motor_current.end(), 0.0);
    std::fill(command.brake_release.begin(), command.brake_release.end(), false);
    std::fill(command.motor_position_reference.begin(), command.motor_position_reference.end(), 0.0);
    command.servo_on = false;
    limits_ |= controller_status_t::LIMIT_DSA_ALARM;
    std::snprintf(limit_text_, sizeof limit_text_, "unreadable DSA status (num_axes %d)", status.num_axes);
    return true;
  }
  if (!initialised_) {
    enter_hold(q_);
    initialised_ = true;
  }
  if (status.servo_state == dsa_status_t::SERVO_ALARM) {
    stop("DSA alarm: %s", status.alarm_text.c_str());  // an amplifier alarm stops the servo until an explicit reset
  }
  authority_checks(status);
  cycle_utime_.store(utime_, std::memory_order_relaxed);
  other_arm_check();
  if (obstacles_.take()) ++obstacles_version_;
  skills_.take();
  take_stream();
  stream_answer_ns_ = 0;
  cycle_input();
  if (const PreparedCommand* taken = commands_.take()) apply(*taken);
  command.alarm_reset = alarm_reset_request_;
  alarm_reset_request_ = false;

  const bool servo_on = status.servo_state == dsa_status_t::SERVO_ON;
  if (stopped_ || !servo_on) {
    // Servo off or stopped: follow the measured state so that switching on does not jump.
    enter_hold(q_);
    servo_.reset();
    std::fill(command.motor_torque.begin(), command.motor_torque.end(), 0.0);
    std::fill(command.brake_release.begin(), command.brake_release.end(), false);
    for (int i = 0; i < n; ++i) command.motor_position_reference[i] = status.motor_position[i];
    command.servo_on = !stopped_;
    state_ = stopped_ ? controller_status_t::STATE_STOPPED : controller_status_t::STATE_IDLE;
    if (stopped_) {
      limits_ |= controller_status_t::LIMIT_DSA_ALARM;
      std::memcpy(limit_text_, stop_text_, sizeof limit_text_);  // why, for as long as it lasts
    }
  } else {
    const core::VectorJ previous = ref_.q;
    // The mode moves the reference one period on (HOLD keeps it).
    ref_.limits = 0;
    ref_.done = false;
    ref_.filter.active = false;
    ref_.filter.velocity_difference = 0.0;
    // Measured only where the filter runs (the Cartesian and stream modes, with obstacles): a
    // cycle without it reports no distance, not the last one measured nor a contact (0).
    ref_.filter.min_distance = std::numeric_limits<double>::infinity();
    input_.t = cycles_ * 1e-3 - mode_start_;
    if (mode_object_) {
      mode_object_->update(input_, ref_);
    } else {
      ref_.qd.setZero();
      ref_.qdd.setZero();
    }
    limits_ |= ref_.limits;
    if (mode_object_ && ref_.limits && limit_text_[0] == '\0') {
      const char* text = mode_object_->limit_text();
      if (text) std::snprintf(limit_text_, sizeof limit_text_, "%s", text);
    }
    if (ref_.done) state_ = controller_status_t::STATE_DONE;
    // This cycle's command is computed from the stream's new target: its latency ends at publication.
    if (mode_ == controller_command_t::MODE_STREAM || mode_ == controller_command_t::MODE_LQ_TRACKING)
      stream_answer_ns_ = stream_pending_ns_;
    // Safety: the reference stays within the joint limits and the TCP within its zones; a
    // violating reference is replaced by the last safe one (a stop).
    if (safety_.clamp(ref_.q, ref_.qd)) limits_ |= controller_status_t::LIMIT_JOINT_POSITION;
    limit_reference_speed(previous, dt);
    core::forward_kinematics(model_, data_, ref_.q);
    const Eigen::Vector3d tcp = core::frame_pose(model_, data_, model_.tool_frame).translation();
    uint32_t bits = 0;
    char reason[128];
    const Status s = safety_.check(ref_.q, ref_.qd, tau_, tcp, bits, reason, sizeof reason);
    if (s != Status::kOk && (bits & controller_status_t::LIMIT_WORKSPACE)) {
      ref_.q = previous;
      ref_.qd.setZero();
      ref_.qdd.setZero();
      ref_.twist.setZero();
      twist_mode_.halt();
    }
    if (bits) {
      limits_ |= bits;
      std::snprintf(limit_text_, sizeof limit_text_, "%s", reason);
    }
    const Vector6 no_contact = Vector6::Zero();
    if (servo_.update(q_, qd_, ref_.q, ref_.qd, ref_.qdd, no_contact, dt, tau_) != Status::kOk) tau_.setZero();
    // No torque beyond the motors' limits leaves the controller (the amplifier would clip it and
    // raise ALARM_TORQUE_CLIPPED; here it is limited and said).
    if (safety_.clamp_torque(tau_, reason, sizeof reason)) {
      limits_ |= controller_status_t::LIMIT_JOINT_TORQUE;
      if (limit_text_[0] == '\0') std::snprintf(limit_text_, sizeof limit_text_, "%s", reason);  // the cause first
    }
    for (int i = 0; i < n; ++i) {
      command.motor_torque[i] = tau_[i];
      command.brake_release[i] = true;
      command.motor_position_reference[i] = ref_.q[i] * model_.drive.gear_ratio[i];
    }
    command.servo_on = true;
  }
  std::fill(command.motor_current.begin(), command.motor_current.end(), 0.0);
  published_reference_.writable() = ref_.q;
  published_reference_.publish();
  published_reference_stream_.writable() = ref_.q;
  published_reference_stream_.publish();
  compute_.add(std::chrono::duration<double, std::micro>(std::chrono::steady_clock::now() - t0).count());
  compute_cpu_.add(thread_cpu_us() - cpu0);
  return true;
}

void Controller::fill_status(controller_status_t& s) {
  const int n = model_.dof();
  s.utime = utime_;
  s.seq = seq_;
  s.command_seq = command_seq_;
  s.mode = mode_;
  s.state = state_;
  s.num_joints = n;
  s.joint_position.assign(q_.data(), q_.data() + n);
  s.joint_velocity.assign(qd_.data(), qd_.data() + n);
  s.joint_reference.assign(ref_.q.data(), ref_.q.data() + n);
  s.joint_torque.resize(n);
  for (int i = 0; i < n; ++i) s.joint_torque[i] = tau_[i] * model_.drive.gear_ratio[i];
  core::forward_kinematics(model_, data_, q_);
  const Eigen::Isometry3d tcp = core::frame_pose(model_, data_, model_.tool_frame);
  const Eigen::Quaterniond quat(tcp.linear());
  s.tcp_pose.utime = utime_;
  for (int i = 0; i < 3; ++i) s.tcp_pose.position[i] = tcp.translation()[i];
  s.tcp_pose.orientation[0] = quat.w();
  s.tcp_pose.orientation[1] = quat.x();
  s.tcp_pose.orientation[2] = quat.y();
  s.tcp_pose.orientation[3] = quat.z();
  s.clearance = ref_.filter.min_distance;
  s.filter_active = ref_.filter.active;
  s.velocity_difference = ref_.filter.velocity_difference;
  s.safety_limits = static_cast<int32_t>(limits_);
  // The texts are bounded, so reserving once keeps this decimated part of the cycle off the heap.
  if (s.safety_text.capacity() < sizeof limit_text_) s.safety_text.reserve(sizeof limit_text_);
  if (s.rejection.capacity() < kMaxRejectionChars) s.rejection.reserve(kMaxRejectionChars);
  s.safety_text = limit_text_;
  rejections_.take();
  s.rejection = rejections_.current().text;
  s.rejected_seq = rejections_.current().seq;
  s.cycle_time_mean_us = compute_.window_mean();
  s.cycle_time_max_us = compute_.window_max();
  compute_.reset_window();
  s.cycle_time_p50_us = compute_.percentile(0.5);
  s.cycle_time_p99_us = compute_.percentile(0.99);
  s.latency_p50_us = latency_.percentile(0.5);
  s.latency_p99_us = latency_.percentile(0.99);
  s.latency_max_us = latency_.max();
  s.overruns = overruns_;
  s.cycles = cycles_;
  s.session = session_;
  s.stale_dsa_status = stale_dsa_status_;
  s.undecodable_packets = undecodable_.load(std::memory_order_relaxed);
  s.refused_commands = refused_.load(std::memory_order_relaxed);
  s.stream_seq = streams_.current().seq;
  s.stream_refused = stream_refused_.load(std::memory_order_relaxed);
  if (s.stream_rejection.capacity() < kMaxRejectionChars) s.stream_rejection.reserve(kMaxRejectionChars);
  stream_rejections_.take();
  s.stream_rejection = stream_rejections_.current().text;
  s.stream_latency_p50_us = stream_latency_.percentile(0.5);
  s.stream_latency_p99_us = stream_latency_.percentile(0.99);
  s.stream_latency_max_us = stream_latency_.max();
  dsa_foreign_reported_ = dsa_foreign_;
  dsa_refused_reported_ = dsa_refused_;
}

}  // namespace workcell::rt

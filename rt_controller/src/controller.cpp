#include "controller.hpp"

#include <chrono>
#include <ctime>
#include <cmath>
#include <cstring>
#include <limits>
#include <sstream>

#include "collision_filter.hpp"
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
    c.pose_gain = non_negative(*h, "pose_gain", c.pose_gain);
    c.skill_filter = non_negative(*h, "skill_filter", c.skill_filter);
    h->finish();
  }
  root.finish();
  return c;
}

Controller::Controller(const core::RobotModel& model, ControllerConfig config)
    : model_(model),
      config_(std::move(config)),
      receive_data_(model),
      ik_(model),
      data_(model),
      servo_(model, config_.gains),
      sensor_frame_(model.frame_id("ft_sensor")) {
  const int n = model.dof();
  q_.setZero(n);
  qd_.setZero(n);
  q_ref_.setZero(n);
  qd_ref_.setZero(n);
  qdd_ref_.setZero(n);
  tau_.setZero(n);
  twist_.setZero();
  otg_.configure(config_.twist_limit, config_.twist_acceleration);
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
  CollisionFilter::Params fp;
  fp.alpha = config_.filter_alpha;
  fp.d0 = config_.filter_d0;
  fp.relaxed = config_.relaxed_filter;
  filter_ = std::make_unique<CollisionFilter>(model, fp);
  Compliance::Params cp;
  cp.compliance << config_.linear_damping, config_.linear_damping, config_.linear_damping, config_.angular_damping,
      config_.angular_damping, config_.angular_damping;
  cp.max_linear_speed = config_.twist_limit[0];
  cp.max_angular_speed = config_.twist_limit[3];
  cp.max_joint_velocity = model.velocity_limits();
  cp.force_deadband = config_.force_deadband;
  cp.torque_deadband = config_.torque_deadband;
  compliance_ = std::make_unique<Compliance>(cp);
  if (!config_.payload_file.empty()) payload_ = std::make_unique<PayloadEstimate>(load_payload(config_.payload_file));
  obstacles_.initialise([](std::vector<core::Obstacle>& list) { list.reserve(64); });
  published_reference_.initialise([&](core::VectorJ& q) { q = q_ref_; });
}

Controller::~Controller() = default;

void Controller::reject(int64_t seq, const std::string& why) {
  Rejection& r = rejections_.writable();
  std::snprintf(r.text, sizeof r.text, "%s", why.c_str());  // bounded: the status copy never reallocates
  r.seq = seq;
  rejections_.publish();
}

bool Controller::submit(const controller_command_t& c) {
  const int n = model_.dof();
  auto finite = [](const double* v, int k) {
    for (int i = 0; i < k; ++i)
      if (!std::isfinite(v[i])) return false;
    return true;
  };
  published_reference_.take();
  const core::VectorJ& q_ref = published_reference_.current();  // the cycle's, as of its last step
  Prepared& p = commands_.writable();
  std::ostringstream why;
  if (c.mode < controller_command_t::MODE_HOLD || c.mode > controller_command_t::MODE_HYBRID_FORCE) {
    why << "unknown mode " << int(c.mode);
  } else if (c.mode == controller_command_t::MODE_CARTESIAN_PATH && c.num_path_points < 1) {
    why << "a Cartesian path needs at least one key point";
  } else if (!finite(c.force_reference, 6)) {
    why << "force_reference has a non-finite entry";
  } else if (!std::isfinite(c.speed_scale) || c.speed_scale < 0 || c.speed_scale > 1) {
    why << "speed_scale " << c.speed_scale << " not in [0, 1]";
  } else if (!finite(c.twist, 6)) {
    why << "twist has a non-finite entry";
  } else if (c.mode == controller_command_t::MODE_JOINT_TARGET) {
    if (c.num_joints != n || static_cast<int>(c.joint_target.size()) != n) {
      why << "joint_target has " << c.num_joints << " joints, expected " << n;
    } else if (!finite(c.joint_target.data(), n)) {
      why << "joint_target has a non-finite entry";
    } else {
      for (int i = 0; i < n && why.str().empty(); ++i) {
        if (c.joint_target[i] < model_.joints[i].lower || c.joint_target[i] > model_.joints[i].upper) {
          why << "joint_target " << model_.joints[i].name << " = " << c.joint_target[i] << " rad outside ["
              << model_.joints[i].lower << ", " << model_.joints[i].upper << "]";
        }
      }
    }
  }
  if (why.str().empty() && (c.mode == controller_command_t::MODE_JOINT_TARGET || c.mode == controller_command_t::MODE_JOINT_TRAJECTORY)) {
    // Built here, off the cycle, into the object the cycle will switch to.
    JointTrajectory& spare = p.trajectory;
    try {
      if (c.mode == controller_command_t::MODE_JOINT_TARGET) {
        // Two knots at rest, timed so that no joint exceeds its share of the speed limit (a
        // cubic's peak speed is 1.5 |dq| / T).
        double T = 0.05;
        const double scale = (c.speed_scale > 0 ? c.speed_scale : 1.0) * config_.joint_speed_fraction;
        for (int i = 0; i < n; ++i) T = std::max(T, 1.5 * std::abs(c.joint_target[i] - q_ref[i]) / (scale * model_.joints[i].velocity_limit));
        joint_trajectory_t t;
        t.num_joints = n;
        t.num_knots = 2;
        t.joint_names.resize(n);
        t.time_from_start = {0.0, T};
        t.positions = {std::vector<double>(q_ref.data(), q_ref.data() + n), c.joint_target};
        t.velocities.assign(2, std::vector<double>(n, 0.0));
        t.accelerations.assign(2, std::vector<double>(n, 0.0));
        spare.configure(t, n);
      } else {
        spare.configure(c.trajectory, n);
        core::VectorJ q0(n), v0(n), a0(n);
        spare.sample(0.0, q0, v0, a0);
        if ((q0 - q_ref).cwiseAbs().maxCoeff() > config_.trajectory_start_tolerance) {
          why << "trajectory starts " << (q0 - q_ref).cwiseAbs().maxCoeff() << " rad away from the current reference";
        }
        for (int k = 0; k < c.trajectory.num_knots && why.str().empty(); ++k) {
          for (int i = 0; i < n; ++i) {
            const double x = c.trajectory.positions[k][i];
            if (x < model_.joints[i].lower || x > model_.joints[i].upper) {
              why << "trajectory knot " << k << " " << model_.joints[i].name << " = " << x << " rad outside its limits";
              break;
            }
          }
        }
      }
    } catch (const std::exception& e) {
      why << e.what();
    }
  }
  if (why.str().empty() && (c.mode == controller_command_t::MODE_CARTESIAN_PATH ||
                            (c.mode == controller_command_t::MODE_HYBRID_FORCE && c.num_path_points > 0))) {
    // The path starts at the reference's TCP; key points and times come from the command.
    try {
      if (static_cast<int>(c.path.size()) != c.num_path_points || static_cast<int>(c.path_time.size()) != c.num_path_points) {
        throw std::invalid_argument("path and path_time must have num_path_points entries");
      }
      core::forward_kinematics(model_, receive_data_, q_ref);
      std::vector<Eigen::Isometry3d> poses{core::frame_pose(model_, receive_data_, model_.tool_frame)};
      std::vector<double> times{0.0};
      bool timed = false;
      for (int k = 0; k < c.num_path_points; ++k) {
        const pose_t& key = c.path[k];
        const Eigen::Quaterniond quat(key.orientation[0], key.orientation[1], key.orientation[2], key.orientation[3]);
        if (!quat.coeffs().allFinite() || quat.norm() < 1e-6 || !std::isfinite(key.position[0] + key.position[1] + key.position[2])) {
          throw std::invalid_argument("path key point " + std::to_string(k) + " is not a finite pose");
        }
        Eigen::Isometry3d T = Eigen::Isometry3d::Identity();
        T.linear() = quat.normalized().toRotationMatrix();
        T.translation() << key.position[0], key.position[1], key.position[2];
        core::VectorJ q;
        if (!ik_.solve_nearest(T, q_ref, q)) throw std::invalid_argument("path key point " + std::to_string(k) + " is out of reach");
        poses.push_back(T);
        times.push_back(c.path_time[k]);
        timed = timed || c.path_time[k] != 0.0;
      }
      if (!timed) {
        const double scale = c.speed_scale > 0 ? c.speed_scale : 1.0;
        times = CartesianPath::time_by_speed(poses, scale * config_.twist_limit[0], scale * config_.twist_limit[3]);
      }
      p.path.configure(poses, times);
    } catch (const std::exception& e) {
      why << e.what();
    }
  }
  if (!why.str().empty()) {
    reject(c.seq, why.str());
    return false;
  }
  const double scale = c.speed_scale > 0 ? c.speed_scale : 1.0;
  p.seq = c.seq;
  p.mode = c.mode;
  p.alarm_reset = c.alarm_reset;
  p.path_motion = c.mode == controller_command_t::MODE_CARTESIAN_PATH ||
                  (c.mode == controller_command_t::MODE_HYBRID_FORCE && c.num_path_points > 0);
  for (int i = 0; i < 6; ++i) {
    p.twist_target[i] = c.twist[i] * scale;
    p.force_reference[i] = c.force_reference[i];
    p.force_axes[i] = c.mode == controller_command_t::MODE_HYBRID_FORCE && c.force_axes[i];
  }
  commands_.publish();
  return true;
}

void Controller::set_wrench(const wrench_t& w) {
  Vector6 v;
  v << w.force[0], w.force[1], w.force[2], w.torque[0], w.torque[1], w.torque[2];
  if (!v.allFinite()) return;
  wrench_ = v;
  wrench_watchdog_.fed(utime_);
}

void Controller::set_obstacles(const obstacle_list_t& list) {
  std::vector<core::Obstacle>& obstacles = obstacles_.writable();
  obstacles.clear();
  for (const obstacle_t& o : list.obstacles) {
    core::Obstacle ob;
    const Eigen::Quaterniond q(o.pose.orientation[0], o.pose.orientation[1], o.pose.orientation[2], o.pose.orientation[3]);
    if (!(q.norm() > 0.5)) continue;
    ob.pose.linear() = q.normalized().toRotationMatrix();
    ob.pose.translation() << o.pose.position[0], o.pose.position[1], o.pose.position[2];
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
  obstacles_.publish();
}

void Controller::enter_hold(const core::VectorJ& at) {
  mode_ = controller_command_t::MODE_HOLD;
  q_ref_ = at;
  qd_ref_.setZero();
  qdd_ref_.setZero();
  twist_.setZero();
  otg_.reset(Vector6::Zero());
}

// Switches to a command the receive side prepared, at the start of a cycle; modes change only
// from the current reference, so the reference never jumps.
void Controller::apply(const Prepared& c) noexcept {
  if (c.alarm_reset) {
    alarm_reset_request_ = true;
    stopped_ = false;
  }
  if (stopped_) return;
  command_seq_ = c.seq;
  if (c.mode == controller_command_t::MODE_CARTESIAN_VELOCITY) {
    twist_target_ = c.twist_target;
    twist_watchdog_.fed(utime_);  // on the controller's clock: senders stamp with their own
    if (mode_ == c.mode) return;  // a stream update
  }
  mode_start_ = cycles_ * 1e-3;
  switch (c.mode) {
    case controller_command_t::MODE_HOLD:
      enter_hold(q_ref_);
      break;
    case controller_command_t::MODE_JOINT_TARGET:
    case controller_command_t::MODE_JOINT_TRAJECTORY:
      mode_ = c.mode;
      break;
    case controller_command_t::MODE_CARTESIAN_VELOCITY:
    case controller_command_t::MODE_LEAD_THROUGH:
      otg_.reset(Vector6::Zero());
      twist_.setZero();
      mode_ = c.mode;
      break;
    case controller_command_t::MODE_CARTESIAN_PATH:
    case controller_command_t::MODE_HYBRID_FORCE:
      path_motion_ = c.path_motion;
      core::forward_kinematics(model_, data_, q_ref_);
      hold_pose_ = core::frame_pose(model_, data_, model_.tool_frame);
      force_reference_ = c.force_reference;
      for (int i = 0; i < 6; ++i) force_axes_[i] = c.force_axes[i];
      twist_.setZero();
      skill_wrench_.setZero();
      mode_ = c.mode;
      break;
    default:
      break;
  }
  state_ = controller_status_t::STATE_MOVING;
  bool force_control = false;
  for (bool axis : force_axes_) force_control = force_control || (mode_ == controller_command_t::MODE_HYBRID_FORCE && axis);
  servo_.set_integral(!force_control);
}

void Controller::run_mode(double dt, double t) noexcept {
  const int n = model_.dof();
  filter_report_.active = false;
  filter_report_.velocity_difference = 0.0;
  switch (mode_) {
    case controller_command_t::MODE_JOINT_TARGET:
    case controller_command_t::MODE_JOINT_TRAJECTORY: {
      const double local = t - mode_start_;
      const JointTrajectory& trajectory = commands_.current().trajectory;
      trajectory.sample(local, q_ref_, qd_ref_, qdd_ref_);
      if (local >= trajectory.duration()) {
        state_ = controller_status_t::STATE_DONE;
        qd_ref_.setZero();
        qdd_ref_.setZero();
      }
      break;
    }
    case controller_command_t::MODE_CARTESIAN_VELOCITY:
    case controller_command_t::MODE_LEAD_THROUGH: {
      Vector6 target = Vector6::Zero();
      core::forward_kinematics(model_, data_, q_ref_);
      core::frame_jacobian(model_, data_, model_.tool_frame, data_.jacobian);
      if (mode_ == controller_command_t::MODE_CARTESIAN_VELOCITY) {
        if (twist_watchdog_.stale(utime_, static_cast<int64_t>(config_.stream_timeout * 1e6))) {
          limits_ |= controller_status_t::LIMIT_COMMAND_TIMEOUT;
        } else {
          target = twist_target_;
        }
      } else {
        // Lead-through: the operator's wrench (payload and bias removed) through the compliance (3.13).
        if (!wrench_watchdog_.stale(utime_, static_cast<int64_t>(config_.stream_timeout * 1e6))) {
          const Eigen::Isometry3d sensor = core::frame_pose(model_, data_, sensor_frame_);
          Vector6 external = wrench_;
          if (payload_) external = external_wrench(*payload_, sensor.linear(), wrench_);
          const Eigen::Vector3d tcp = core::frame_pose(model_, data_, model_.tool_frame).translation();
          // The sensor reads what the tool transmits: the operator's push on the tool, once the
          // payload and bias are removed. The robot yields in that direction.
          const Vector6 at_tcp = wrench_at(sensor, tcp, external);
          core::VectorJ unused(n);
          compliance_->update(data_.jacobian, at_tcp, target, unused);
        } else {
          limits_ |= controller_status_t::LIMIT_COMMAND_TIMEOUT;
        }
      }
      otg_.update(target, dt, twist_);
      core::VectorJ qd(n);
      // Damped least squares J^T (J J^T + lambda^2 I)^-1 v: well-behaved near singularities.
      const Eigen::Matrix<double, 6, 6> A = data_.jacobian * data_.jacobian.transpose() + 1e-4 * Eigen::Matrix<double, 6, 6>::Identity();
      qd = data_.jacobian.transpose() * A.ldlt().solve(twist_);
      const std::vector<core::Obstacle>& obstacles = obstacles_.current();
      if (mode_ == controller_command_t::MODE_LEAD_THROUGH && config_.collision_filter && !obstacles.empty()) {
        if (obstacles_changed_) {
          filter_->set_obstacles(obstacles.data(), static_cast<int>(obstacles.size()));
          obstacles_changed_ = false;
        }
        FilterReport& report = filter_report_;
        core::VectorJ filtered(n);
        const Status s = filter_->update(data_, twist_, model_.tool_frame, filtered, report);
        if (s == Status::kOk || s == Status::kLimited) {
          qd = filtered;
          if (s == Status::kLimited) limits_ |= controller_status_t::LIMIT_CLEARANCE;
        } else if (s == Status::kInfeasible || s == Status::kBadInput) {
          qd.setZero();
          limits_ |= controller_status_t::LIMIT_CLEARANCE;
        }
      }
      qdd_ref_ = (qd - qd_ref_) / dt;
      qd_ref_ = qd;
      q_ref_ += qd_ref_ * dt;
      break;
    }
    case controller_command_t::MODE_CARTESIAN_PATH:
    case controller_command_t::MODE_HYBRID_FORCE:
      run_cartesian(dt, t);
      break;
    default:
      qd_ref_.setZero();
      qdd_ref_.setZero();
      break;
  }
}

// Cartesian reference along a key-point path (or holding a pose), with, in MODE_HYBRID_FORCE,
// an admittance on the force-controlled tool axes and the skill model's corrective twist on the
// others (Fig. 5.6). Differential kinematics: the reference twist, plus a pull back to the path,
// through the damped pseudo-inverse.
void Controller::run_cartesian(double dt, double t) noexcept {
  const int n = model_.dof();
  Eigen::Isometry3d desired = hold_pose_;
  Vector6 path_twist = Vector6::Zero();
  const double local = t - mode_start_;
  if (path_motion_) {
    const CartesianPath& path = commands_.current().path;
    path.sample(local, desired, path_twist);
    if (mode_ == controller_command_t::MODE_CARTESIAN_PATH && local >= path.duration()) {
      state_ = controller_status_t::STATE_DONE;
    }
  }
  core::forward_kinematics(model_, data_, q_ref_);
  const Eigen::Isometry3d tcp = core::frame_pose(model_, data_, model_.tool_frame);
  core::frame_jacobian(model_, data_, model_.tool_frame, data_.jacobian);
  Vector6 pull;
  pull.head<3>() = desired.translation() - tcp.translation();
  const Eigen::AngleAxisd rot(desired.linear() * tcp.linear().transpose());
  pull.tail<3>() = rot.angle() * rot.axis();
  Vector6 twist = path_twist + config_.pose_gain * pull;
  if (mode_ == controller_command_t::MODE_HYBRID_FORCE) {
    // Everything in the tool frame: the force axes, the skill model's input and output.
    const Eigen::Matrix3d R = tcp.linear();
    Vector6 twist_tool;
    twist_tool << R.transpose() * twist.head<3>(), R.transpose() * twist.tail<3>();
    Vector6 external_tool = Vector6::Zero();
    if (!wrench_watchdog_.stale(utime_, static_cast<int64_t>(config_.stream_timeout * 1e6))) {
      const Eigen::Isometry3d sensor = core::frame_pose(model_, data_, sensor_frame_);
      Vector6 external = payload_ ? external_wrench(*payload_, sensor.linear(), wrench_) : wrench_;
      const Vector6 at_tcp = wrench_at(sensor, tcp.translation(), external);
      external_tool << R.transpose() * at_tcp.head<3>(), R.transpose() * at_tcp.tail<3>();
    } else {
      limits_ |= controller_status_t::LIMIT_COMMAND_TIMEOUT;
    }
    // The skill model reads a low-passed wrench (skill_filter): as it was learned, and without a
    // fast loop through the payload's inertia.
    const double a = config_.skill_filter > 0.0 ? dt / (config_.skill_filter + dt) : 1.0;
    skill_wrench_ += a * (external_tool - skill_wrench_);
    Vector6 corrective = Vector6::Zero();
    Vector6 force_reference = force_reference_;
    const Skill& skill = skills_.current();
    const kernels::GmrModel& gmr = skill.model;
    if (skill.kind == SkillKind::kWrenchToTwist) {
      // Queries clamped into the wrenches the model was learned on: beyond them GMR extrapolates.
      Vector6 query;
      for (int i = 0; i < 6; ++i) query[i] = std::clamp(skill_wrench_[i], gmr.input_low(i), gmr.input_high(i));
      if (!gmr.predict(query.data(), corrective.data())) corrective.setZero();
      // The box is per axis: a wrench inside it can still be a combination no demonstration
      // showed (resting on the entrance face: the bottom's axial force with a wall's moments), and
      // there GMR answers with one component's regression far from its data — a correction that,
      // integrated into the held pose, walked the peg 23-38 mm sideways. The correction counts
      // only as far as the measured wrench lies in the demonstrated region (GmrModel::support);
      // outside it the push alone acts.
      corrective *= gmr.support(skill_wrench_.data());
    } else if (skill.kind == SkillKind::kPoseToForce && force_axes_[2]) {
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
      twist_tool[i] = force_axes_[i] ? config_.force_gain * (force_reference[i] - applied) : twist_tool[i] + corrective[i];
    }
    if (!path_motion_) {  // the skill model's correction moves the held pose itself (Fig. 5.6)
      hold_pose_.translation() += R * corrective.head<3>() * dt;
      const Eigen::Vector3d w = R * corrective.tail<3>() * dt;
      if (w.norm() > 0) hold_pose_.linear() = Eigen::AngleAxisd(w.norm(), w.normalized()).toRotationMatrix() * hold_pose_.linear();
    }
    twist << R * twist_tool.head<3>(), R * twist_tool.tail<3>();
  }
  for (int i = 0; i < 6; ++i) {  // never beyond the Cartesian speed limits
    twist[i] = std::clamp(twist[i], -config_.twist_limit[i], config_.twist_limit[i]);
  }
  twist_ = twist;
  const Eigen::Matrix<double, 6, 6> A = data_.jacobian * data_.jacobian.transpose() + 1e-4 * Eigen::Matrix<double, 6, 6>::Identity();
  core::VectorJ qd(n);
  qd = data_.jacobian.transpose() * A.ldlt().solve(twist);
  qdd_ref_ = (qd - qd_ref_) / dt;
  qd_ref_ = qd;
  q_ref_ += qd_ref_ * dt;
}

bool Controller::set_skill_model(const skill_model_t& m) {
  std::string why;
  SkillKind kind = SkillKind::kNone;
  const bool names_are = m.dim == 3 && static_cast<int>(m.variable_names.size()) == 3 && m.variable_names[0] == "x" &&
                         m.variable_names[1] == "y" && m.variable_names[2] == "fz";
  if (m.input_dim == 6 && m.output_dim == 6) {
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
      Skill& skill = skills_.writable();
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

void Controller::step(const dsa_status_t& status, dsa_command_t& command) noexcept {
  const auto t0 = std::chrono::steady_clock::now();
  const double cpu0 = thread_cpu_us();
  const int n = model_.dof();
  const double dt = 1e-3;
  limits_ = 0;
  limit_text_[0] = '\0';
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
  command.num_axes = n;
  command.mode = dsa_command_t::MODE_TORQUE;
  command.motor_torque.resize(n);  // sizes are stable after the first cycle: no reallocation
  command.motor_current.resize(n);
  command.brake_release.resize(n);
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
    command.servo_on = false;
    limits_ |= controller_status_t::LIMIT_DSA_ALARM;
    std::snprintf(limit_text_, sizeof limit_text_, "unreadable DSA status (num_axes %d)", status.num_axes);
    return;
  }
  if (!initialised_) {
    enter_hold(q_);
    initialised_ = true;
  }
  const bool dsa_alarm = status.servo_state == dsa_status_t::SERVO_ALARM;
  if (dsa_alarm && !stopped_) {
    stopped_ = true;  // an amplifier alarm stops the servo until an explicit reset
    std::snprintf(limit_text_, sizeof limit_text_, "DSA alarm: %s", status.alarm_text.c_str());
  }
  if (const Prepared* taken = commands_.take()) apply(*taken);
  if (obstacles_.take()) obstacles_changed_ = true;
  skills_.take();
  command.alarm_reset = alarm_reset_request_;
  alarm_reset_request_ = false;

  const bool servo_on = status.servo_state == dsa_status_t::SERVO_ON;
  if (stopped_ || !servo_on) {
    // Servo off or stopped: follow the measured state so that switching on does not jump.
    enter_hold(q_);
    servo_.reset();
    std::fill(command.motor_torque.begin(), command.motor_torque.end(), 0.0);
    std::fill(command.brake_release.begin(), command.brake_release.end(), false);
    command.servo_on = !stopped_;
    state_ = stopped_ ? controller_status_t::STATE_STOPPED : controller_status_t::STATE_IDLE;
    if (stopped_) limits_ |= controller_status_t::LIMIT_DSA_ALARM;
  } else {
    const core::VectorJ previous = q_ref_;
    run_mode(dt, cycles_ * 1e-3);
    // Safety: the reference stays within the joint limits and the TCP within its zones; a
    // violating reference is replaced by the last safe one (a stop).
    if (safety_.clamp(q_ref_, qd_ref_)) limits_ |= controller_status_t::LIMIT_JOINT_POSITION;
    core::forward_kinematics(model_, data_, q_ref_);
    const Eigen::Vector3d tcp = core::frame_pose(model_, data_, model_.tool_frame).translation();
    uint32_t bits = 0;
    char reason[128];
    const Status s = safety_.check(q_ref_, qd_ref_, tau_, tcp, bits, reason, sizeof reason);
    if (s != Status::kOk && (bits & controller_status_t::LIMIT_WORKSPACE)) {
      q_ref_ = previous;
      qd_ref_.setZero();
      qdd_ref_.setZero();
      twist_.setZero();
      otg_.reset(Vector6::Zero());
    }
    if (bits) {
      limits_ |= bits;
      std::snprintf(limit_text_, sizeof limit_text_, "%s", reason);
    }
    const Vector6 no_contact = Vector6::Zero();
    if (servo_.update(q_, qd_, q_ref_, qd_ref_, qdd_ref_, no_contact, dt, tau_) != Status::kOk) tau_.setZero();
    for (int i = 0; i < n; ++i) {
      command.motor_torque[i] = tau_[i];
      command.brake_release[i] = true;
    }
    command.servo_on = true;
  }
  std::fill(command.motor_current.begin(), command.motor_current.end(), 0.0);
  published_reference_.writable() = q_ref_;
  published_reference_.publish();
  compute_.add(std::chrono::duration<double, std::micro>(std::chrono::steady_clock::now() - t0).count());
  compute_cpu_.add(thread_cpu_us() - cpu0);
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
  s.joint_reference.assign(q_ref_.data(), q_ref_.data() + n);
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
  s.clearance = filter_report_.min_distance;
  s.filter_active = filter_report_.active;
  s.velocity_difference = filter_report_.velocity_difference;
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
}

}  // namespace workcell::rt

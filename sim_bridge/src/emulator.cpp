#include "emulator.hpp"

#include <Eigen/SVD>

#include "camera.hpp"
#include "workcell/core/kinematics.hpp"
#include "workcell/frame_tree.hpp"

namespace workcell::sim {

namespace {

DsaConfig dsa_config(const Scene& scene, const core::RobotModel& model) {
  DsaConfig c;
  c.num_axes = model.dof();
  c.watchdog_cycles = scene.watchdog_cycles;
  c.torque_limit = Eigen::VectorXd(model.drive.motor_torque_limit);
  c.counts_per_rev = model.drive.encoder_counts_per_rev;
  c.cycle_time = Emulator::kCycleMicros * 1e-6;
  c.gear_ratio = Eigen::VectorXd(model.drive.gear_ratio);
  c.joint_speed_limit = Eigen::VectorXd(model.velocity_limits());  // the motor limit follows: x gear ratio
  c.overspeed_margin = scene.amplifier.overspeed_margin;
  c.following_error_limit = scene.amplifier.following_error * c.gear_ratio;
  c.overcurrent_cycles = scene.amplifier.overcurrent_cycles;
  return c;
}

}  // namespace

Emulator::Robot::Robot(const RobotScene& s, const Scene& scene, const core::RobotModel& model, uint32_t seed)
    : spec(s),
      drive(model.drive),
      dsa(dsa_config(scene, model)),
      ft(s.ft_sensor, seed),
      gripper(s.gripper),
      data(std::make_unique<core::RobotData>(model)) {
  const int n = model.dof();
  tau_link = Eigen::VectorXd::Zero(n);
  braked.assign(n, true);
}

Emulator::Emulator(Scene scene, core::RobotModel model, uint32_t seed, int64_t start_utime)
    : scene_(std::move(scene)),
      model_(std::move(model)),
      physics_(std::make_unique<CellPhysics>(scene_, model_)),
      hdd_ft_([this] {
        ForceSensorSpec spec = scene_.ft_sensor;
        spec.frame = "hdd";
        return spec;
      }(), seed + 1),
      mocap_rng_(seed + 2),
      utime_(start_utime) {
  const std::vector<RobotScene> specs = robots_of(scene_);
  // Each robot's sensor noise has its own stream: the first keeps the seed a one-robot cell had.
  for (std::size_t r = 0; r < specs.size(); ++r) {
    robots_.push_back(std::make_unique<Robot>(specs[r], scene_, model_, seed + (r == 0 ? 0u : 10u * static_cast<uint32_t>(r) + 3u)));
    Robot& robot = *robots_.back();
    physics_->joint_state(robot.q, robot.qd, static_cast<int>(r));
    robot.drive.reset(robot.q);
    robot.dsa.fill_status(utime_, cycle_, robot.drive.motor_position(), robot.status);
    robot.ft.measure(Wrench{}, utime_, cycle_, robot.wrench);
  }
  hdd_ft_.measure(Wrench{}, utime_, cycle_, hdd_wrench_);
}

const Emulator::Robot& Emulator::at(int robot) const {
  if (robot < 0 || robot >= static_cast<int>(robots_.size()))
    throw std::out_of_range("no robot " + std::to_string(robot) + " in scene '" + scene_.name + "' of " + std::to_string(robots_.size()));
  return *robots_[robot];
}

void Emulator::set_hdd_command(const hdd_command_t& c) {
  Eigen::Isometry3d target = Eigen::Isometry3d::Identity();
  target.translation() = Eigen::Vector3d(c.target.position[0], c.target.position[1], c.target.position[2]);
  Eigen::Quaterniond q(c.target.orientation[0], c.target.orientation[1], c.target.orientation[2], c.target.orientation[3]);
  if (!target.translation().allFinite() || !q.coeffs().allFinite() || q.norm() < 1e-6 || !std::isfinite(c.stiffness_linear) ||
      !std::isfinite(c.stiffness_angular) || c.stiffness_linear < 0 || c.stiffness_angular < 0) {
    throw std::invalid_argument("HDD command with a non-finite or degenerate pose or a negative stiffness");
  }
  target.linear() = q.normalized().toRotationMatrix();
  physics_->command_hdd(target, c.stiffness_linear, c.stiffness_angular);
}

void Emulator::hdd_mocap(int64_t seq, mocap_t& out) {
  const Eigen::Isometry3d T = physics_->hdd_pose();
  const auto& markers = scene_.hdd.markers;
  const int n = static_cast<int>(markers.size());
  std::normal_distribution<double> noise(0.0, scene_.hdd.mocap_noise);
  out.utime = utime_;
  out.seq = seq;
  out.body = "hdd";
  out.num_markers = n;
  out.positions.assign(n, std::vector<double>(3));
  out.visible.assign(n, true);  // occlusion is not modelled: the LEDs face every camera
  Eigen::Matrix3Xd measured(3, n), local(3, n);
  for (int i = 0; i < n; ++i) {
    local.col(i) = markers[i];
    measured.col(i) = T * markers[i] + Eigen::Vector3d(noise(mocap_rng_), noise(mocap_rng_), noise(mocap_rng_));
    for (int k = 0; k < 3; ++k) out.positions[i][k] = measured(k, i);
  }
  // The rigid-body fit the capture system reports: least squares (Kabsch) of the known marker
  // layout onto the measured markers.
  const Eigen::Vector3d mean_local = local.rowwise().mean(), mean_measured = measured.rowwise().mean();
  const Eigen::Matrix3d H = (local.colwise() - mean_local) * (measured.colwise() - mean_measured).transpose();
  Eigen::JacobiSVD<Eigen::Matrix3d> svd(H, Eigen::ComputeFullU | Eigen::ComputeFullV);
  Eigen::Matrix3d D = Eigen::Matrix3d::Identity();
  D(2, 2) = (svd.matrixV() * svd.matrixU().transpose()).determinant() < 0 ? -1.0 : 1.0;
  const Eigen::Matrix3d R = svd.matrixV() * D * svd.matrixU().transpose();
  const Eigen::Vector3d p = mean_measured - R * mean_local;
  double residual = 0.0;
  for (int i = 0; i < n; ++i) residual += (R * local.col(i) + p - measured.col(i)).squaredNorm();
  out.fit_residual = n > 0 ? std::sqrt(residual / n) : 0.0;
  const Eigen::Quaterniond q(R);
  out.body_pose.utime = utime_;
  for (int k = 0; k < 3; ++k) out.body_pose.position[k] = p[k];
  out.body_pose.orientation[0] = q.w();
  out.body_pose.orientation[1] = q.x();
  out.body_pose.orientation[2] = q.y();
  out.body_pose.orientation[3] = q.z();
}

void Emulator::set_operator_wrench(const external_wrench_t& w, int robot) {
  Robot& r = at(robot);
  r.operator_frame = model_.frame_id(w.frame);  // throws for an unknown frame: the caller reports it
  r.operator_wrench = w;
  r.operator_until = w.duration > 0 ? utime_ + static_cast<int64_t>(w.duration * 1e6) : 0;
}

void Emulator::tick() {
  const int n = model_.dof();
  const int count = robots();
  for (auto& r : robots_) {
    r->dsa.update(cycle_);
    for (int i = 0; i < n; ++i) r->braked[i] = r->dsa.brake_engaged(i);
    if (r->operator_wrench && r->operator_until != 0 && utime_ >= r->operator_until) r->operator_wrench.reset();
  }
  const int substeps = std::max(1, scene_.physics.substeps);
  const double dt = kCycleMicros * 1e-6 / substeps;
  for (int s = 0; s < substeps; ++s) {
    for (int k = 0; k < count; ++k) {
      Robot& r = *robots_[k];
      physics_->joint_state(r.q, r.qd, k);
      if (r.operator_wrench) {
        core::forward_kinematics(model_, *r.data, r.q);
        const Eigen::Vector3d point =
            r.spec.robot.base_pose * core::frame_pose(model_, *r.data, r.operator_frame).translation();
        Wrench w;
        w.force = Eigen::Vector3d(r.operator_wrench->force[0], r.operator_wrench->force[1], r.operator_wrench->force[2]);
        w.torque = Eigen::Vector3d(r.operator_wrench->torque[0], r.operator_wrench->torque[1], r.operator_wrench->torque[2]);
        // The operator pushes in the robot's base frame (the wrench's frame names a point of the
        // arm, not its axes): the world sees it turned by the base's rotation.
        const Eigen::Matrix3d R = r.spec.robot.base_pose.linear();
        w.force = R * w.force;
        w.torque = R * w.torque;
        physics_->set_operator_wrench(w, point, k);
      } else {
        physics_->set_operator_wrench(Wrench{}, Eigen::Vector3d::Zero(), k);
      }
      r.drive.link_torque(r.q, r.qd, r.tau_link);
      physics_->set_joint_torque(r.tau_link, k);
      r.drive.step(dt, r.dsa.applied_torque(), r.braked, r.q, r.qd);
    }
    physics_->step(dt);
    for (int k = 0; k < count; ++k)
      robots_[k]->deepest_penetration = std::max(robots_[k]->deepest_penetration, physics_->deepest_tool_penetration(k));
    if (physics_->has_hdd()) deepest_hdd_penetration_ = std::max(deepest_hdd_penetration_, physics_->deepest_tool_penetration());
    for (int a = 0; a < count; ++a)
      for (int b = a + 1; b < count; ++b) deepest_arm_contact_ = std::max(deepest_arm_contact_, physics_->arm_contact_depth(a, b));
  }
  for (int k = 0; k < count; ++k) robots_[k]->gripper.update(kCycleMicros * 1e-6, *physics_, k);
  ++cycle_;
  utime_ += kCycleMicros;
  for (int k = 0; k < count; ++k) {
    Robot& r = *robots_[k];
    // Injected sensor faults (faults.hpp) act on what the first robot's encoders and F/T sensor
    // report, never on the physics: a glitch is a wrong reading of a right arm.
    const Eigen::VectorXd* encoders = &r.drive.motor_position();
    FtDisturbance ft_fault;
    if (k == 0 && !faults_.empty()) {
      faults_.encoders(cycle_, r.drive.motor_position(), model_.drive.encoder_counts_per_rev, encoder_reading_);
      encoders = &encoder_reading_;
      ft_fault = faults_.ft(cycle_);
      faults_.count_ft(ft_fault);
    }
    r.dsa.fill_status(utime_, cycle_, *encoders, r.status);
    r.ft.measure(physics_->take_sensor_wrench(k), utime_, cycle_, r.wrench, &ft_fault);
  }
  if (physics_->has_hdd()) hdd_ft_.measure(physics_->take_hdd_wrench(), utime_, cycle_, hdd_wrench_);
}

bool Emulator::known_obstacles(int64_t seq, obstacle_list_t& out) const {
  out.utime = utime_;
  out.seq = seq;
  out.frame = robots() > 1 ? "world" : "base_link";
  out.obstacles.clear();
  for (const SceneObject& o : scene_.objects) {
    if (!o.obstacle) continue;
    obstacle_t m;
    m.utime = utime_;
    m.id = o.name;
    Eigen::Isometry3d pose = physics_->object_pose(o.name);
    Eigen::Vector3d half_extents = o.shape.half_extents;
    if (o.shape.kind == ShapeKind::kMesh) {  // a mesh obstacle is published as its bounding box
      Eigen::Vector3f lo = Eigen::Vector3f::Constant(1e9f), hi = -lo;
      for (const auto& v : o.shape.mesh.vertices) {
        lo = lo.cwiseMin(v);
        hi = hi.cwiseMax(v);
      }
      half_extents = (0.5f * (hi - lo)).cast<double>();
      pose = pose * Eigen::Translation3d((0.5f * (hi + lo)).cast<double>());
    } else if (o.shape.kind == ShapeKind::kHole) {  // and a hole block as its bounding box
      half_extents = Eigen::Vector3d(o.shape.outer_radius, o.shape.outer_radius, 0.5 * o.shape.height);
      pose = pose * Eigen::Translation3d(0.0, 0.0, -0.5 * o.shape.height);
    }
    for (int i = 0; i < 3; ++i) m.pose.position[i] = pose.translation()[i];
    const Eigen::Quaterniond q(pose.linear());
    m.pose.utime = utime_;
    m.pose.orientation[0] = q.w();
    m.pose.orientation[1] = q.x();
    m.pose.orientation[2] = q.y();
    m.pose.orientation[3] = q.z();
    m.radius = o.shape.radius;
    m.half_length = o.shape.half_length;
    for (int i = 0; i < 3; ++i) m.half_extents[i] = half_extents[i];
    switch (o.shape.kind) {
      case ShapeKind::kSphere: m.shape = obstacle_t::SHAPE_SPHERE; break;
      case ShapeKind::kCapsule: m.shape = obstacle_t::SHAPE_CAPSULE; break;
      case ShapeKind::kCylinder: m.shape = obstacle_t::SHAPE_CYLINDER; break;
      case ShapeKind::kPlane: m.shape = obstacle_t::SHAPE_PLANE; break;
      case ShapeKind::kBox:
      case ShapeKind::kMesh:
      case ShapeKind::kHole: m.shape = obstacle_t::SHAPE_BOX; break;
    }
    out.obstacles.push_back(m);
  }
  out.num_obstacles = static_cast<int32_t>(out.obstacles.size());
  return !out.obstacles.empty();
}

void Emulator::frames(int64_t seq, frame_list_t& out) const {
  out.utime = utime_;
  out.seq = seq;
  out.source = "sim_bridge:" + scene_.name;
  out.frames.clear();
  const auto add = [&](const std::string& parent, const std::string& child, const Eigen::Isometry3d& pose) {
    frame_transform_t f;
    f.utime = 0;
    f.parent = parent;
    f.child = child;
    pose_to_message(pose, 0, f.pose);
    out.frames.push_back(std::move(f));
  };
  // A named robot's frames carry its name: the same rule as its channels (robot_channels.hpp).
  const auto named = [](const RobotScene& r, const std::string& frame) { return r.name.empty() ? frame : r.name + "_" + frame; };
  if (robots_.empty()) add("world", "base_link", scene_.robot.base_pose);
  for (const auto& r : robots_) add("world", named(r->spec, "base_link"), r->spec.robot.base_pose);
  for (const CameraSpec& c : scene_.cameras) {  // registered: colour and depth share the pinhole
    add("world", rgb_frame_name(c), c.pose);
    add("world", depth_frame_name(c), c.pose);
  }
  // Each robot's tool frames fixed on its flange, from the model the arm is built from.
  const auto placement = [&](const std::string& name) -> const core::Frame* {
    for (const core::Frame& f : model_.frames)
      if (f.name == name) return &f;
    return nullptr;
  };
  const core::Frame* flange = placement("flange");
  for (const auto& r : robots_) {
    if (!flange) break;
    std::vector<std::string> added;
    for (const std::string& name : {r->spec.ft_sensor.frame, std::string("tcp"), r->spec.robot.tool_frame}) {
      const core::Frame* f = placement(name);
      const bool listed = std::find(added.begin(), added.end(), name) != added.end();
      if (f && f->link == flange->link && name != "flange" && !listed) {
        add(named(r->spec, "flange"), named(r->spec, name), flange->placement.inverse() * f->placement);
        added.push_back(name);
      }
    }
  }
  out.num_frames = static_cast<int32_t>(out.frames.size());
}

void Emulator::truth(int64_t seq, sim_truth_t& out) {
  out.utime = utime_;
  out.seq = seq;
  out.scene = scene_.name;
  out.frame = "world";
  out.bodies.resize(scene_.objects.size());
  for (std::size_t i = 0; i < scene_.objects.size(); ++i) {
    const SceneObject& o = scene_.objects[i];
    truth_body_t& b = out.bodies[i];
    b.utime = 0;
    b.name = o.name;
    b.movable = o.movable;
    pose_to_message(physics_->object_pose(o.name), 0, b.pose);
  }
  out.num_bodies = static_cast<int32_t>(out.bodies.size());
  const PegHoleSpec& hole = scene_.peg_hole;
  out.has_peg_hole = hole.present;
  pose_to_message(hole.present ? hole.pose : Eigen::Isometry3d::Identity(), 0, out.hole_pose);
  out.hole_diameter = hole.present ? hole.diameter : 0.0;
  out.hole_depth = hole.present ? hole.depth : 0.0;
  out.peg_diameter = out.peg_length = 0.0;
  for (double& x : out.peg_tip_in_tool) x = 0.0;
  const auto& peg = scene_.payload.shape;
  if (hole.present && has_robot() && peg && peg->kind == ShapeKind::kCylinder) {
    out.peg_diameter = 2.0 * peg->radius;
    out.peg_length = 2.0 * peg->half_length;
    const Eigen::Vector3d tip = scene_.payload.shape_pose * Eigen::Vector3d(0.0, 0.0, peg->half_length);
    for (int i = 0; i < 3; ++i) out.peg_tip_in_tool[i] = tip[i];
  }
  out.has_robot = has_robot();
  out.num_robots = robots();
  out.robot_names.resize(robots_.size());
  out.robot_joint_positions.assign(robots_.size(), std::vector<double>(6, 0.0));
  out.robot_tool_poses.resize(robots_.size());
  for (int k = 0; k < robots(); ++k) {
    Robot& r = *robots_[k];
    Eigen::VectorXd q, qd;
    physics_->joint_state(q, qd, k);
    core::forward_kinematics(model_, *r.data, q);
    const Eigen::Isometry3d tool = r.spec.robot.base_pose * core::frame_pose(model_, *r.data, model_.tool_frame);
    out.robot_names[k] = r.spec.name;
    for (int i = 0; i < 6 && i < q.size(); ++i) out.robot_joint_positions[k][i] = q[i];
    pose_to_message(tool, 0, out.robot_tool_poses[k]);
  }
  if (has_robot()) {
    out.tool_pose = out.robot_tool_poses[0];
    out.deepest_tool_penetration = robots_[0]->deepest_penetration;
  } else {
    pose_to_message(Eigen::Isometry3d::Identity(), 0, out.tool_pose);
    out.deepest_tool_penetration = deepest_hdd_penetration_;
  }
  // The first robot's count also covers the demonstration device, as it did in a one-robot cell.
  if (has_robot()) out.deepest_tool_penetration = std::max(out.deepest_tool_penetration, deepest_hdd_penetration_);
  out.deepest_arm_contact = deepest_arm_contact_;
  for (auto& r : robots_) r->deepest_penetration = 0.0;
  deepest_hdd_penetration_ = 0.0;
  deepest_arm_contact_ = 0.0;
}

}  // namespace workcell::sim

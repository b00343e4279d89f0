#include "trajectory_mode.hpp"

#include <cmath>
#include <sstream>

namespace workcell::rt {

std::string TrajectoryMode::prepare(const controller_command_t& c, const core::VectorJ& q_ref, PreparedCommand& out) {
  const int n = model_.dof();
  std::ostringstream why;
  try {
    if (c.mode == controller_command_t::MODE_JOINT_TARGET) {
      if (c.num_joints != n || static_cast<int>(c.joint_target.size()) != n) {
        why << "joint_target has " << c.num_joints << " joints, expected " << n;
        return why.str();
      }
      for (int i = 0; i < n; ++i) {
        if (!std::isfinite(c.joint_target[i])) return "joint_target has a non-finite entry";
      }
      for (int i = 0; i < n; ++i) {
        if (c.joint_target[i] < model_.joints[i].lower || c.joint_target[i] > model_.joints[i].upper) {
          why << "joint_target " << model_.joints[i].name << " = " << c.joint_target[i] << " rad outside ["
              << model_.joints[i].lower << ", " << model_.joints[i].upper << "]";
          return why.str();
        }
      }
      // Two knots at rest, timed so that no joint exceeds its share of the speed limit (a
      // cubic's peak speed is 1.5 |dq| / T).
      double T = 0.05;
      const double scale = (c.speed_scale > 0 ? c.speed_scale : 1.0) * joint_speed_fraction_;
      for (int i = 0; i < n; ++i) T = std::max(T, 1.5 * std::abs(c.joint_target[i] - q_ref[i]) / (scale * model_.joints[i].velocity_limit));
      joint_trajectory_t t;
      t.num_joints = n;
      t.num_knots = 2;
      t.joint_names.resize(n);
      t.time_from_start = {0.0, T};
      t.positions = {std::vector<double>(q_ref.data(), q_ref.data() + n), c.joint_target};
      t.velocities.assign(2, std::vector<double>(n, 0.0));
      t.accelerations.assign(2, std::vector<double>(n, 0.0));
      out.trajectory.configure(t, n);
      return "";
    }
    // The columns are named: a trajectory for other joints, or in another order, is not this
    // robot's (checked before configure(), which knows only the counts).
    if (c.trajectory.num_joints == n && static_cast<int>(c.trajectory.joint_names.size()) == n) {
      for (int i = 0; i < n; ++i) {
        if (c.trajectory.joint_names[i] != model_.joints[i].name) {
          why << "trajectory joint_names[" << i << "] is '" << c.trajectory.joint_names[i] << "', expected '"
              << model_.joints[i].name << "' (the robot's joints in order)";
          return why.str();
        }
      }
    }
    out.trajectory.configure(c.trajectory, n);
    core::VectorJ q0(n), v0(n), a0(n);
    out.trajectory.sample(0.0, q0, v0, a0);
    if ((q0 - q_ref).cwiseAbs().maxCoeff() > start_tolerance_) {
      why << "trajectory starts " << (q0 - q_ref).cwiseAbs().maxCoeff() << " rad away from the current reference";
      return why.str();
    }
    for (int k = 0; k < c.trajectory.num_knots; ++k) {
      for (int i = 0; i < n; ++i) {
        const double x = c.trajectory.positions[k][i];
        if (x < model_.joints[i].lower || x > model_.joints[i].upper) {
          why << "trajectory knot " << k << " " << model_.joints[i].name << " = " << x << " rad outside its limits";
          return why.str();
        }
      }
    }
  } catch (const std::exception& e) {
    return e.what();
  }
  return "";
}

void TrajectoryMode::enter(const PreparedCommand& prepared, const CycleInput&, Reference&) noexcept {
  trajectory_ = &prepared.trajectory;
}

Status TrajectoryMode::update(const CycleInput& in, Reference& ref) noexcept {
  if (!trajectory_) return Status::kInactive;
  trajectory_->sample(in.t, ref.q, ref.qd, ref.qdd);
  if (in.t >= trajectory_->duration()) {
    ref.done = true;
    ref.qd.setZero();
    ref.qdd.setZero();
  }
  return Status::kOk;
}

}  // namespace workcell::rt

// What every mode of the controller is: a reference generator. A mode turns a command into the
// joint reference the servo follows, in two halves on two threads:
// - prepare() runs on the receive side, off the cycle: it checks the command against the reference
//   the motion will start from and builds what the cycle needs (a trajectory, a key-point path)
//   into a PreparedCommand. It may allocate and solve IK; it returns the reason for a refusal
//   ("" when accepted) and never throws.
// - enter() (when the cycle switches to the command) and update() (every cycle) are noexcept and
//   allocation-free; update() moves the Reference one period on and flags what limited it.
// What several modes need is computed once per cycle by the controller into CycleInput (the
// reference's kinematics, the external wrench at the TCP or none when its stream is stale), and
// the shared steps are one function each (damped least squares, integration).
#pragma once

#include <string>
#include <vector>

#include "cartesian_path.hpp"
#include "collision_filter.hpp"
#include "joint_trajectory.hpp"
#include "status.hpp"
#include "velocity_otg.hpp"
#include "workcell/controller_command_t.hpp"
#include "workcell/teleop_target_t.hpp"
#include "workcell/core/collision.hpp"
#include "workcell/core/model.hpp"
#include "workcell/kernels/gmr.hpp"

namespace workcell::rt {

// A skill model for MODE_HYBRID_FORCE (Controller::set_skill_model says which kinds).
enum class SkillKind { kNone, kWrenchToTwist, kPoseToForce };
struct SkillModel {
  kernels::GmrModel model;
  SkillKind kind = SkillKind::kNone;
};

// A command as the receive side prepared it: checked, its reference built, ready for the cycle.
struct PreparedCommand {
  int64_t seq = -1;
  int8_t mode = controller_command_t::MODE_HOLD;
  bool alarm_reset = false;
  bool path_motion = false;                     // CARTESIAN_PATH, or HYBRID_FORCE with key points
  Vector6d twist_target = Vector6d::Zero();     // CARTESIAN_VELOCITY, speed_scale applied
  Vector6d force_reference = Vector6d::Zero();  // HYBRID_FORCE, tool frame
  bool force_axes[6] = {false, false, false, false, false, false};
  JointTrajectory trajectory;  // JOINT_TARGET, JOINT_TRAJECTORY
  CartesianPath path;          // when path_motion
};

// The latest TELEOP_TARGET the receive side took, checked (session, MAC, seq, finiteness, sizes)
// and prepared: for MODE_STREAM and MODE_LQ_TRACKING. Handed to the cycle through a
// RealtimeBuffer like a command; the cycle reads it through CycleInput::stream.
struct StreamTarget {
  int64_t seq = -1;           // teleop_target_t.seq; -1 = no target yet
  int64_t utime = 0;          // us, the target's sample time as the device stamped it
  int64_t received_ns = 0;    // steady clock at its arrival (the stream latency figure)
  bool deadman = false;       // false: hold
  int8_t kind = teleop_target_t::TARGET_JOINTS;
  core::VectorJ q, qd;        // rad, rad/s: the joint target. TARGET_POSE: the IK solution nearest
                              // the reference the cycle last published, qd zero
  Eigen::Isometry3d pose = Eigen::Isometry3d::Identity();  // TARGET_POSE as asked (base <- TCP)
  bool reachable = true;      // TARGET_POSE: false = q reaches the nearest reachable pose instead
  double shortfall = 0.0;     // m: TARGET_POSE, how far that pose is from the one asked
  double shortfall_angle = 0.0;  // rad: ... and how far its orientation is
};

// What the cycle knows before a mode's update(), computed once.
struct CycleInput {
  double dt = 1e-3;   // s
  double t = 0.0;     // s since the mode was entered
  int64_t utime = 0;  // of the status, for stream staleness
  const core::RobotData* data = nullptr;  // forward kinematics and data->jacobian (tool frame) at the reference
  Eigen::Isometry3d tcp = Eigen::Isometry3d::Identity();  // the reference's tool pose, base frame
  // The external wrench at the TCP, base frame, payload and bias removed: what the environment
  // (or the operator) applies to the tool. nullptr when the F/T stream is stale.
  const Vector6d* wrench = nullptr;
  const std::vector<core::Obstacle>* obstacles = nullptr;
  uint64_t obstacles_version = 0;  // changes whenever a new obstacle set arrived
  const SkillModel* skill = nullptr;
  // The stream's latest target (seq -1 before the first) and its age (s) on the cycle's clock:
  // since the cycle first saw that seq.
  const StreamTarget* stream = nullptr;
  double stream_age = 0.0;
  // The measured joint state of this cycle (from the encoders).
  const core::VectorJ* q_measured = nullptr;
  const core::VectorJ* qd_measured = nullptr;
};

// The joint reference the servo follows; each update() moves it one period on.
struct Reference {
  core::VectorJ q, qd, qdd;
  Vector6d twist = Vector6d::Zero();  // the Cartesian reference twist (Cartesian modes)
  uint32_t limits = 0;                // controller_status_t::LIMIT_* raised by the mode this cycle
  bool done = false;                  // the commanded motion has ended (STATE_DONE)
  FilterReport filter;                // the collision filter's, when it ran this cycle
};

// Damped least squares J^T (J J^T + lambda^2 I)^-1 v with lambda = 0.01: the joint velocity for a
// TCP twist, well-behaved near singularities. No allocation.
void joint_velocity(const core::Matrix6J& jacobian, const Vector6d& twist, core::VectorJ& qd) noexcept;
// The reference moved by qd over dt (its acceleration from the change of qd).
void integrate(const core::VectorJ& qd, double dt, Reference& ref) noexcept;

class Mode {
 public:
  virtual ~Mode() = default;
  // Receive side. `q_ref`: the reference the cycle last published (the motion starts there).
  virtual std::string prepare(const controller_command_t& command, const core::VectorJ& q_ref, PreparedCommand& out) = 0;
  // Cycle side: the command becomes the mode's; `prepared` stays valid until the next enter().
  virtual void enter(const PreparedCommand& prepared, const CycleInput& in, Reference& ref) noexcept = 0;
  virtual Status update(const CycleInput& in, Reference& ref) noexcept = 0;
  // The reference was replaced from outside (a safety stop, a hold): motion state restarts from rest.
  virtual void halt() noexcept {}
  // Why the mode raised its limit bits this cycle (the controller's safety_text when nothing else
  // set one); nullptr or "" = nothing to say.
  virtual const char* limit_text() const noexcept { return nullptr; }
};

}  // namespace workcell::rt

// Safety monitor of the servo loop, in the spirit of FANUC DCS (joint position/speed check,
// Cartesian position check with keep-in / keep-out zones), plus a staleness watchdog for streamed
// commands. Limits come from the RobotModel at configure(); check() and clamp() are real-time
// safe (noexcept, no allocation; the reason text is snprintf'ed into the caller's buffer).
#pragma once

#include <Eigen/Geometry>

#include <array>
#include <cstdint>
#include <string>

#include "status.hpp"
#include "workcell/core/model.hpp"

namespace workcell::rt {

// Bits of controller_status_t.safety_limits (kept equal to the message's LIMIT_* constants; a
// static_assert in safety.cpp checks it against the generated header).
namespace limit_bits {
constexpr uint32_t kJointPosition = 1;
constexpr uint32_t kJointVelocity = 2;
constexpr uint32_t kJointTorque = 4;
constexpr uint32_t kWorkspace = 16;
}  // namespace limit_bits

// An oriented box zone: pose (base_link <- box) and half extents along the box axes.
struct SafetyBox {
  std::string name;
  Eigen::Isometry3d pose = Eigen::Isometry3d::Identity();
  Eigen::Vector3d half_extents = Eigen::Vector3d::Zero();
};

struct SafetyConfig {
  bool use_keep_in = false;  // false = no keep-in zone
  SafetyBox keep_in;         // the TCP (and control points) must stay inside
  std::vector<SafetyBox> keep_out;  // ... and outside each of these; at most kMaxKeepOut
  // Soft limits are the model's limits shrunk by this margin (rad) and scaled by these factors.
  double joint_position_margin = 0.0;
  double velocity_scale = 1.0;  // (0, 1] of the model's joint velocity limits
  double torque_scale = 1.0;    // (0, 1] of drive.motor_torque_limit
};

class SafetyMonitor {
 public:
  static constexpr int kMaxKeepOut = 16;
  static constexpr int kReasonCapacity = 128;  // enough for one rule's text

  // Copies the limits; throws std::invalid_argument naming the bad field (sizes, non-finite or
  // non-positive limits, box extents, margins that leave no range, too many zones).
  void configure(const core::RobotModel& model, const SafetyConfig& config);

  // Checks one cycle's reference and commanded motor torques (tau_motor: motor side, compared
  // with drive.motor_torque_limit) and the TCP position (base_link). Every violated rule sets
  // its bit in violated_bits (cleared first); reason gets the first violation's text, plus
  // " (+N more)" when there are more (reason may be nullptr / capacity 0).
  // Returns kOk, kInfeasible (a limit is violated: stop), or kBadInput (NaN / wrong size; the
  // rule of the bad quantity is flagged too). Never call before configure() (returns kBadInput).
  Status check(const core::VectorJ& q_ref, const core::VectorJ& qd_ref, const core::VectorJ& tau_motor,
               const Eigen::Vector3d& tcp, uint32_t& violated_bits, char* reason,
               int reason_capacity) const noexcept;

  // Zone check of the control points: both endpoints of every collision capsule, from the last
  // forward_kinematics() in data, with the zones grown/shrunk by the capsule radius. Same
  // outputs as check() (LIMIT_WORKSPACE only).
  Status check_control_points(const core::RobotData& data, uint32_t& violated_bits, char* reason,
                              int reason_capacity) const noexcept;

  // Clamps q_ref into the soft position limits and qd_ref into the velocity limits; at a
  // position limit the velocity pointing further out is zeroed. Returns true when anything
  // changed. NaN entries are left as they are (check() reports them).
  bool clamp(core::VectorJ& q_ref, core::VectorJ& qd_ref) const noexcept;

  // Clamps each motor torque (motor side) into the motor torque limit. Returns true when any was
  // clamped; reason gets the first clamped joint, its torque and limit (may be nullptr). NaN
  // entries become 0 (no torque is the safe command), and count as clamped.
  bool clamp_torque(core::VectorJ& tau_motor, char* reason, int reason_capacity) const noexcept;

  const core::VectorJ& lower() const noexcept { return lower_; }
  const core::VectorJ& upper() const noexcept { return upper_; }
  const core::VectorJ& velocity_limit() const noexcept { return velocity_limit_; }
  const core::VectorJ& motor_torque_limit() const noexcept { return torque_limit_; }
  bool configured() const noexcept { return dof_ > 0; }

 private:
  struct Zone {
    std::array<char, 48> name{};
    Eigen::Isometry3d box_from_base = Eigen::Isometry3d::Identity();  // inverse of the pose
    Eigen::Vector3d half_extents = Eigen::Vector3d::Zero();
  };
  struct ControlPoint {
    int link = 0;
    Eigen::Vector3d point = Eigen::Vector3d::Zero();  // in the link frame
    double radius = 0.0;
    std::array<char, 48> name{};
  };
  static constexpr int kMaxControlPoints = 32;

  // Zone of a sphere (p, radius): 0 = inside the keep-in and clear of every keep-out, -1 = not
  // (entirely) inside the keep-in, 1 + i = touching keep-out box i.
  int zone_of(const Eigen::Vector3d& p, double radius) const noexcept;

  int dof_ = 0;
  core::VectorJ lower_, upper_, velocity_limit_, torque_limit_;
  std::array<std::array<char, 32>, core::kMaxDof> joint_names_{};
  bool use_keep_in_ = false;
  Zone keep_in_;
  std::array<Zone, kMaxKeepOut> keep_out_{};
  int num_keep_out_ = 0;
  std::array<ControlPoint, kMaxControlPoints> control_points_{};
  int num_control_points_ = 0;
};

// Staleness of a streamed command (MODE_CARTESIAN_VELOCITY: hold if the twist is not refreshed;
// sets LIMIT_COMMAND_TIMEOUT). Times in microseconds on one clock.
class StreamWatchdog {
 public:
  void fed(int64_t utime) noexcept {
    last_ = utime;
    fed_ = true;
  }
  void reset() noexcept { fed_ = false; }
  bool ever_fed() const noexcept { return fed_; }
  // True when never fed or more than timeout_us since the last feed. A clock that went back
  // (now < last) counts as fresh.
  bool stale(int64_t now_utime, int64_t timeout_us) const noexcept {
    return !fed_ || now_utime - last_ > timeout_us;
  }

 private:
  int64_t last_ = 0;
  bool fed_ = false;
};

}  // namespace workcell::rt

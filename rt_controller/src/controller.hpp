// The 1 kHz controller without its transport. The process (main.cpp) calls step() once per
// DSA_STATUS and publishes the command it fills. Two sides, each meant for one thread:
// - the receive side (submit, set_obstacles, set_skill_model) validates commands and prepares
//   everything the cycle will need (trajectory, key-point path, obstacle set, skill model),
//   allocating as it must, and hands each prepared object over through a RealtimeBuffer;
// - the cycle (step, set_wrench, fill_status) takes the latest prepared objects without waiting,
//   is noexcept and allocation-free.
// The receive side reads the reference the cycle last published (a trajectory must start there).
// The stream's side (submit_stream, refuse_stream, undecodable_stream) may run on a third thread
// of its own (the process gives TELEOP_TARGET one at a real-time priority below the cycle's, so
// that a target's latency does not wait behind a large command): it has its own copy of the
// published reference and its own rejection slot.
//
// step() is one chain: take what the receive side prepared -> the cycle's input (the reference's
// kinematics, the external wrench at the TCP) -> the mode's update() -> safety -> servo.
//
// Modes (controller_command_t.MODE_*), each a reference generator (mode.hpp): HOLD (the reference
// stays); TrajectoryMode: JOINT_TARGET, JOINT_TRAJECTORY; TwistMode: CARTESIAN_VELOCITY (streamed
// twist through a velocity/acceleration-limited generator, stopped smoothly when the stream goes
// stale), LEAD_THROUGH (compliance (3.13) on the identified external wrench, then the chapter-4
// collision filter); HybridForceMode: CARTESIAN_PATH (key points, Fig. 3.11-3.12), HYBRID_FORCE
// (force on chosen tool axes, position on the others, the skill model's GMR correction, Fig. 5.6);
// StreamMode: STREAM (the TELEOP_TARGET stream through the jerk-limited joint generator, collision
// filter on, submit_stream() below); LqTrackingMode: LQ_TRACKING (the same stream's joints through
// the LQ law (3.8) and computed torque (3.9), Fig. 3.5).
#pragma once

#include <atomic>
#include <memory>
#include <optional>
#include <string>

#include "hybrid_force_mode.hpp"
#include "lq_tracking_mode.hpp"
#include "mode.hpp"
#include "other_arm.hpp"
#include "realtime_buffer.hpp"
#include "safety.hpp"
#include "servo.hpp"
#include "stream_mode.hpp"
#include "timing.hpp"
#include "trajectory_mode.hpp"
#include "twist_mode.hpp"
#include "workcell/controller_command_t.hpp"
#include "workcell/controller_status_t.hpp"
#include "workcell/dsa_command_t.hpp"
#include "workcell/dsa_status_t.hpp"
#include "workcell/frame_list_t.hpp"
#include "workcell/obstacle_list_t.hpp"
#include "workcell/skill_model_t.hpp"
#include "workcell/teleop_target_t.hpp"
#include "workcell/wrench_t.hpp"
#include "workcell/core/collision.hpp"
#include "workcell/core/inverse_kinematics.hpp"
#include "workcell/core/model.hpp"

namespace workcell::rt {

struct PayloadEstimate;

struct ControllerConfig {
  ServoGains gains;
  double stream_timeout = 0.1;            // s without a new twist or wrench: smooth stop
  Eigen::Matrix<double, 6, 1> twist_limit, twist_acceleration;  // m/s, rad/s and /s², for the generator
  double joint_speed_fraction = 0.5;      // of the URDF speed limits, for JOINT_TARGET at speed_scale 1
  double trajectory_start_tolerance = 0.01;  // rad: a trajectory must start where the reference is
  double linear_damping = 0.07;           // m/(N·s), lead-through (thesis §4.4)
  double angular_damping = 0.06;          // rad/(N·m·s)
  double force_deadband = 2.0, torque_deadband = 0.2;  // N, N·m: sensor noise must not move the robot
  bool collision_filter = true;
  bool relaxed_filter = true;             // (4.11); false = the equality version (4.9)-(4.10)
  double filter_alpha = 6.0, filter_d0 = 0.15;
  Eigen::Vector3d keep_in_min{-1.0, -1.0, -0.05}, keep_in_max{1.0, 1.0, 1.4};  // TCP zone, m
  std::vector<std::pair<Eigen::Vector3d, Eigen::Vector3d>> keep_out;            // TCP boxes (min, max)
  std::string payload_file;               // F/T identification result; empty = no compensation
  double force_gain = 0.001;              // m/(N·s): hybrid force admittance on the force axes x, y, z
  double torque_gain = 0.001;             // rad/(N·m·s): the same on the moment axes (default: force_gain)
  double pose_gain = 20.0;                // 1/s: how fast a Cartesian reference pulls back to its path
  // s: time constant of the first-order low-pass on the wrench the skill model reads (0 = none).
  // The models are learned from wrenches averaged over ~10 ms bins, and an unfiltered 1 kHz
  // wrench closes a fast loop through the payload's inertia (the correction accelerates the tool,
  // its inertia shows on the sensor, the model answers).
  double skill_filter = 0.0;
  // MODE_STREAM's joint generator (section `stream:`): speed a fraction of the URDF limits, the
  // acceleration limit reached from rest to that speed in acceleration_time, the jerk limit from
  // 0 to that acceleration in jerk_time; a target older than stream_timeout stops it.
  double stream_speed_fraction = 0.25;
  double stream_acceleration_time = 0.25;  // s
  double stream_jerk_time = 0.05;          // s
  double stream_limit_margin = 0.03;       // rad: the generator brakes this far inside the joint limits
  // MODE_LQ_TRACKING (section `lq_tracking:`); none = LqTrackingMode::defaults with stream_timeout.
  std::optional<LqTrackingMode::Params> lq_tracking;
};

// Reads the controller's YAML configuration through workcell::config: a missing, malformed or
// unknown field throws config::ConfigError (a std::runtime_error) `file:line: field 'a.b': what`.
ControllerConfig load_controller_config(const std::string& path, const core::RobotModel& model);

class Controller {
 public:
  // session: this run's id on the bus (controller_status_t.session, dsa_command_t.session, and
  // what every controller_command_t must name); 0 = drawn from std::random_device, never 0. Tests
  // inject one.
  Controller(const core::RobotModel& model, ControllerConfig config, int64_t session = 0);
  ~Controller();

  int64_t session() const noexcept { return session_; }

  // Receive side (one thread, which may be another than the cycle's). A command that is
  // malformed, for another session, or inconsistent with the current state is refused: false,
  // the reason goes on the status channel (rejection, rejected_seq) and refused_commands counts
  // it. The robot keeps its last safe reference.
  bool submit(const controller_command_t& command);
  // A packet on one of the receive side's channels that did not decode: counted
  // (undecodable_packets) and reported as the latest rejection, rejected_seq -1 (there is no seq
  // to name).
  void undecodable(const char* channel, size_t bytes);
  // The same count from the cycle's thread (DSA_STATUS, FT_WRENCH): counted only, since the
  // rejection belongs to the receive side (one writer). Wait-free.
  void undecodable_on_cycle() noexcept { undecodable_.fetch_add(1, std::memory_order_relaxed); }
  // A command the process refused before submit() (its signature): counted and reported as
  // submit()'s refusals are.
  void refuse(int64_t seq, const std::string& why);
  // The obstacles the collision filter keeps the arm from: in this robot's base frame
  // ("base_link" or the name base_frame() gives it), or in "world" once FRAMES placed the base. A
  // list in another frame, or in "world" before FRAMES, is refused with its reason (rejection,
  // rejected_seq -1) and the previous one stays.
  void set_obstacles(const obstacle_list_t& obstacles);
  // Setup, before the threads start: this robot's base frame on FRAMES ("base_link" in a
  // single-arm cell, "left_base_link" for the left arm of two), and the other arm of a two-arm
  // cell whose capsules join the obstacles (other_arm.hpp).
  void set_base_frame(std::string frame) { base_frame_ = std::move(frame); }
  const std::string& base_frame() const { return base_frame_; }
  void watch_other_arm(std::unique_ptr<OtherArm> other) { other_arm_ = std::move(other); }
  // Receive side: FRAMES (where the bases stand), and the other arm's CONTROLLER_STATUS. A status
  // that cannot be used (malformed, stale, before FRAMES) is refused with its reason as above;
  // an arm whose statuses stop coming is flagged by the cycle (LIMIT_CLEARANCE) after 0.1 s.
  void set_frames(const frame_list_t& frames);
  void set_other_arm_status(const controller_status_t& status);
  // A skill model for MODE_HYBRID_FORCE, one of two kinds (chosen by its dimensions and names):
  // wrench -> corrective TCP twist in the tool frame (6 -> 6), added on the position axes; or
  // pose -> force, inputs ("x", "y") the TCP's position in base_link and output ("fz"), which
  // replaces force_reference[2] every cycle while tool z is force-controlled (grinding, Fig.
  // 5.13). False (and a reason in the status) for any other or a malformed one; the previous
  // model stays.
  bool set_skill_model(const skill_model_t& model);
  // A TELEOP_TARGET (receive side), `received_ns` its arrival on the steady clock (the stream
  // latency figure runs from there). Refused (false; counted in stream_refused, the reason in
  // stream_rejection) when it is for another session, not newer than the last taken seq, of an
  // unknown kind, of the wrong size, non-finite, with a non-unit quaternion or joints outside
  // their limits. A TARGET_POSE is solved here: the analytic IK nearest the reference the cycle
  // last published; out of reach, the IK of the nearest reachable pose on the way from the
  // reference's TCP pose to the target (position on the line, orientation by slerp), marked
  // reachable = false with the shortfall. The taken target goes to the cycle (CycleInput::stream).
  bool submit_stream(const teleop_target_t& target, int64_t received_ns);
  // A target the process refused before submit_stream() (its signature): counted and reported so.
  void refuse_stream(int64_t seq, const std::string& why);
  // A TELEOP_TARGET packet that did not decode: counted (undecodable_packets) and said in
  // stream_rejection, from the stream's side.
  void undecodable_stream(size_t bytes);

  // Cycle side: the F/T reading arrives with the servo traffic and is kept as the latest. A
  // sample with a saturated axis (or a non-finite value) is no measurement: until the next good
  // one the modes see no wrench (lead-through stops smoothly, force axes hold) and the status says
  // LIMIT_FORCE "F/T sensor saturated".
  void set_wrench(const wrench_t& wrench);
  // One servo cycle: the command answering `status`; false when there is none to send. A status
  // whose seq is not newer than the last one of the same amplifier boot (boot_id) is a duplicate
  // or a replay: ignored (false, no cycle, counted in stale_dsa_status), so that only the
  // amplifier's own ticks clock the loop. A new boot_id (the amplifier restarted, its seq starts
  // again) re-bases on the new seq and stops the controller until an explicit alarm_reset; so
  // does an amplifier armed to another session (dsa_status_t.armed_session).
  bool step(const dsa_status_t& status, dsa_command_t& command) noexcept;

  // The status message (decimated by the caller). utime and seq are those of the last cycle.
  void fill_status(controller_status_t& status);
  void record_latency(double microseconds) { latency_.add(microseconds); }
  // The DSA_COMMAND of the last step() went out at `now_ns` (steady clock): if it was the first
  // computed from a new stream target (in MODE_STREAM or MODE_LQ_TRACKING), the target's latency
  // from its arrival is recorded (stream_latency_* on the status). Cycle side, wait-free.
  void command_published(int64_t now_ns) noexcept;
  const TimingHistogram& stream_latency() const { return stream_latency_; }
  const TimingHistogram& compute_time() const { return compute_; }
  // The same per-cycle compute as thread CPU time: what the controller costs, without preemption.
  const TimingHistogram& compute_cpu_time() const { return compute_cpu_; }
  const TimingHistogram& latency() const { return latency_; }
  int8_t mode() const { return mode_; }
  int8_t state() const { return state_; }
  const core::VectorJ& reference() const { return ref_.q; }

 private:
  static constexpr size_t kMaxRejectionChars = 480;
  struct Rejection {
    char text[kMaxRejectionChars + 1] = {0};
    int64_t seq = -1;
  };

  void reject(int64_t seq, const std::string& why);
  void stop(const char* fmt, ...) noexcept __attribute__((format(printf, 2, 3)));
  void authority_checks(const dsa_status_t& status) noexcept;
  void limit_reference_speed(const core::VectorJ& previous, double dt) noexcept;
  Mode* mode_for(int8_t mode) noexcept;
  void enter_hold(const core::VectorJ& at) noexcept;
  void apply(const PreparedCommand& p) noexcept;
  void cycle_input() noexcept;
  void take_stream() noexcept;
  std::string solve_pose(const teleop_target_t& target, StreamTarget& out);
  void publish_obstacles();
  // The cycle's check of the other arm's statuses: flags LIMIT_CLEARANCE when they stopped.
  void other_arm_check() noexcept;

  const core::RobotModel& model_;
  const ControllerConfig config_;
  const int64_t session_;

  // The modes: their prepare() on the receive side, enter() and update() in the cycle.
  TrajectoryMode trajectory_mode_;
  TwistMode twist_mode_;
  HybridForceMode hybrid_mode_;
  StreamMode stream_mode_;
  LqTrackingMode lq_mode_;

  // Handed from the receive side to the cycle, and the cycle's reference back. The command the
  // cycle executes is commands_.current(): its trajectory or path stays until the next take.
  RealtimeBuffer<PreparedCommand> commands_;
  RealtimeBuffer<Rejection> rejections_;
  RealtimeBuffer<SkillModel> skills_;
  RealtimeBuffer<std::vector<core::Obstacle>> obstacles_;
  RealtimeBuffer<core::VectorJ> published_reference_;
  RealtimeBuffer<core::VectorJ> published_reference_stream_;  // the same, for the stream's side
  RealtimeBuffer<StreamTarget> streams_;
  RealtimeBuffer<Rejection> stream_rejections_;

  // Receive side only: the stream's IK (nullptr for a robot it does not solve) and its workspace.
  std::unique_ptr<core::AnalyticIk> ik_;
  std::unique_ptr<core::RobotData> ik_data_;
  int64_t stream_taken_seq_ = -1;
  // The pose of the last target taken (its TCP, or the nearest reachable one's): where the search
  // for the nearest reachable pose of an unreachable one starts, so that a target held out of reach
  // is answered with the same pose whatever the reference does meanwhile. Invalid after a command.
  Eigen::Isometry3d stream_from_ = Eigen::Isometry3d::Identity();
  std::atomic<bool> stream_from_valid_{false};  // cleared by submit() (another thread)
  // The obstacle set's parts: the last OBSTACLES list in this base frame, and the other arm.
  std::vector<core::Obstacle> static_obstacles_;
  std::unique_ptr<OtherArm> other_arm_;
  std::string base_frame_ = "base_link";
  bool world_placed_ = false;
  Eigen::Isometry3d world_in_base_ = Eigen::Isometry3d::Identity();
  obstacle_list_t world_obstacles_;  // a "world" list that came before FRAMES, placed when they come
  bool world_obstacles_pending_ = false;

  // Cycle side only.
  core::RobotData data_;
  Servo servo_;
  int sensor_frame_;  // the F/T sensor's frame, looked up once
  SafetyMonitor safety_;
  std::unique_ptr<PayloadEstimate> payload_;
  StreamWatchdog wrench_watchdog_;
  uint8_t wrench_saturated_ = 0;  // bit i: axis i of the latest sample saturated (fx..tz)
  Eigen::Matrix<double, 6, 1> wrench_ = Eigen::Matrix<double, 6, 1>::Zero();  // sensor frame, as measured
  Eigen::Matrix<double, 6, 1> wrench_at_tcp_ = Eigen::Matrix<double, 6, 1>::Zero();  // external, base frame
  CycleInput input_;
  Reference ref_;
  Mode* mode_object_ = nullptr;  // nullptr in HOLD

  // State of the loop.
  int8_t mode_ = controller_command_t::MODE_HOLD;
  int8_t state_ = controller_status_t::STATE_IDLE;
  int64_t command_seq_ = -1;
  bool initialised_ = false, stopped_ = false, alarm_reset_request_ = false;
  double mode_start_ = 0.0;
  int64_t utime_ = 0, seq_ = 0, last_seq_ = -1, cycles_ = 0, overruns_ = 0;
  uint64_t obstacles_version_ = 0;
  core::VectorJ q_, qd_, tau_;
  uint32_t limits_ = 0;
  char limit_text_[160] = {0};
  char stop_text_[160] = {0};  // why the controller is stopped: every cycle's text while it is
  int64_t boot_id_ = 0;        // of the amplifier whose statuses clock the loop; 0 before the first
  int64_t stale_dsa_status_ = 0;
  // The amplifier's refusal counters as of the last status period: growth is reported.
  int64_t dsa_foreign_ = 0, dsa_refused_ = 0, dsa_foreign_reported_ = 0, dsa_refused_reported_ = 0;
  TimingHistogram compute_, compute_cpu_, latency_;
  // The stream on the cycle: the seq it last saw and the cycle's utime then (its age), and the
  // arrival of a target not yet answered by a published command (0 = none).
  int64_t stream_seen_seq_ = -1, stream_seen_utime_ = 0, stream_pending_ns_ = 0, stream_answer_ns_ = 0;
  TimingHistogram stream_latency_;

  // Counted on the receive side (and undecodable_ on the cycle's too), read by fill_status.
  std::atomic<int64_t> refused_{0}, undecodable_{0}, stream_refused_{0};
  // The cycle's stopped_, for the receive side: a command other than an alarm_reset is refused
  // while it is set (the cycle would ignore it, and the sender would wait for an answer for ever).
  std::atomic<bool> stopped_shared_{false};
  // Between the cycle and the receive side for the other arm: the cycle's clock (a status's age is
  // measured on it) and the utime of the other arm's status the capsules are from (0: none).
  std::atomic<int64_t> cycle_utime_{0}, other_arm_utime_{0};
};

}  // namespace workcell::rt

// The robot model: an immutable description of a serial revolute arm, built once from the
// project's URDF and drive-train YAML, and the preallocated workspace (RobotData) that the
// algorithms write into. The split follows Pinocchio's model/data: the 1 kHz loop owns one
// RobotData and no algorithm allocates on the heap.
#pragma once

#include <Eigen/Core>
#include <Eigen/Geometry>

#include <array>
#include <stdexcept>
#include <string>
#include <vector>

namespace workcell::core {

// Fixed capacity for joint-sized vectors, so that they live on the stack / inside RobotData.
constexpr int kMaxDof = 8;

using VectorJ = Eigen::Matrix<double, Eigen::Dynamic, 1, 0, kMaxDof, 1>;
using MatrixJ = Eigen::Matrix<double, Eigen::Dynamic, Eigen::Dynamic, 0, kMaxDof, kMaxDof>;
using Matrix6J = Eigen::Matrix<double, 6, Eigen::Dynamic, 0, 6, kMaxDof>;
using Matrix3J = Eigen::Matrix<double, 3, Eigen::Dynamic, 0, 3, kMaxDof>;
using ConstVectorRef = Eigen::Ref<const Eigen::VectorXd>;

// Every error found while loading or validating input at an API boundary. The message names the
// file, line and field, or the argument, that was wrong.
class ModelError : public std::runtime_error {
 public:
  using std::runtime_error::runtime_error;
};

// Rigid-body inertia of one link, expressed in the link frame.
struct Inertia {
  double mass = 0.0;
  Eigen::Vector3d com = Eigen::Vector3d::Zero();              // centre of mass
  Eigen::Matrix3d rotational = Eigen::Matrix3d::Zero();       // about the centre of mass
};

// A revolute joint; joint i moves link i+1 relative to link i (link 0 is the fixed base).
struct Joint {
  std::string name;
  Eigen::Matrix3d origin_rotation = Eigen::Matrix3d::Identity();  // parent link -> joint frame at q = 0
  Eigen::Vector3d origin_translation = Eigen::Vector3d::Zero();
  Eigen::Vector3d axis = Eigen::Vector3d::UnitZ();                // unit vector in the joint frame
  double lower = 0.0, upper = 0.0;  // position limits, rad
  double velocity_limit = 0.0;      // rad/s
  double effort_limit = 0.0;        // N·m at the joint
};

// A named frame rigidly attached to a link (flange, tool centre point, F/T sensor, ...).
struct Frame {
  std::string name;
  int link = 0;  // index into RobotModel::links
  Eigen::Isometry3d placement = Eigen::Isometry3d::Identity();  // in the link frame
  // The URDF link's own inertia, in the frame of `link` (its share of links[link]); lets a
  // consumer split a merged body again, e.g. the emulator at the F/T sensor.
  Inertia inertia;
};

// The indirect drive train of eqs. (2.1)–(2.2), one entry per joint (diagonal matrices).
struct DriveTrain {
  VectorJ gear_ratio;          // N: motor turns per joint turn
  VectorJ motor_inertia;       // J_m, kg·m² at the motor
  VectorJ joint_stiffness;     // K_J, N·m/rad at the joint
  VectorJ joint_damping;       // D_J, N·m·s/rad at the joint
  VectorJ link_viscous;        // D_l, N·m·s/rad at the joint
  VectorJ link_coulomb;        // F_lc, N·m at the joint
  VectorJ motor_viscous;       // D_m, N·m·s/rad at the motor
  VectorJ motor_coulomb;       // F_mc, N·m at the motor
  VectorJ motor_torque_limit;  // |tau_m| the amplifier can deliver, N·m
  std::vector<int> encoder_counts_per_rev;  // motor encoder resolution
};

// A capsule (segment a-b swept by a sphere of radius) fixed to a link: the robot's collision
// geometry (Fig. 4.2). A sphere is a capsule with a == b.
struct Capsule {
  std::string name;
  int link = 0;
  Eigen::Vector3d a = Eigen::Vector3d::Zero();  // in the link frame
  Eigen::Vector3d b = Eigen::Vector3d::Zero();
  double radius = 0.0;
};

struct RobotModel {
  std::string name;
  std::vector<std::string> link_names;  // dof + 1 entries; fixed children merged in
  std::vector<Inertia> links;           // dof + 1 entries; links[0] is the base (never moves)
  std::vector<Joint> joints;            // dof entries, base to tip
  std::vector<Frame> frames;            // every link frame plus every fixed frame of the URDF
  Eigen::Vector3d gravity{0.0, 0.0, -9.81};  // in the base frame, m/s²
  DriveTrain drive;
  std::vector<Capsule> collision;
  int tool_frame = -1;  // index into frames: the frame IK solves for and TCP poses refer to

  int dof() const { return static_cast<int>(joints.size()); }
  // Index of a frame by name; throws ModelError naming the frame when there is none.
  int frame_id(const std::string& frame_name) const;
  VectorJ lower_limits() const;
  VectorJ upper_limits() const;
  VectorJ velocity_limits() const;
};

// Workspace of the algorithms for one model; construct once, outside any real-time loop.
struct RobotData {
  explicit RobotData(const RobotModel& model);

  // Link poses from the last forward_kinematics(), in the base frame.
  std::array<Eigen::Matrix3d, kMaxDof + 1> link_rotation;
  std::array<Eigen::Vector3d, kMaxDof + 1> link_position;
  // Joint rotation relative to the parent link (origin * axis rotation) from the last pass.
  std::array<Eigen::Matrix3d, kMaxDof + 1> parent_rotation;
  // Joint axes and origins in the base frame (for Jacobians).
  std::array<Eigen::Vector3d, kMaxDof> joint_axis_world;
  std::array<Eigen::Vector3d, kMaxDof> joint_origin_world;

  // Recursive Newton–Euler workspace, link frames.
  std::array<Eigen::Vector3d, kMaxDof + 1> omega, omega_dot, accel, force, moment;
  // Composite-rigid-body workspace.
  std::array<Inertia, kMaxDof + 1> composite;

  VectorJ tau;  // joint-space scratch
  MatrixJ mass;
  Matrix6J jacobian;
};

// Loads the robot: the URDF (kinematic tree and inertias), the drive-train YAML and the collision
// YAML. Throws ModelError naming the file, line and field of anything missing or malformed.
RobotModel load_robot_model(const std::string& urdf_path, const std::string& drivetrain_yaml_path,
                            const std::string& collision_yaml_path, const std::string& tool_frame);

// The project's robot (model/ in the source tree): FANUC LR Mate 200iD/7L with its tool.
// The folder can be moved with the WORKCELL_MODEL_DIR environment variable.
std::string default_model_dir();
RobotModel load_default_robot_model();

// Throws ModelError when q has the wrong size or a non-finite entry; `what` names the argument.
void check_joint_vector(const RobotModel& model, const ConstVectorRef& q, const char* what);

}  // namespace workcell::core

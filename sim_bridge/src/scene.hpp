// A scene of the emulated cell, as read from a scene file (YAML; format in docs/scenes.md).
// Plain data: the loader fills it and checks it, the physics, the devices and the renderer read it.
#pragma once

#include <Eigen/Core>
#include <Eigen/Geometry>

#include <array>
#include <optional>
#include <string>
#include <vector>

namespace workcell::sim {

// Thrown for every problem in a scene file; the message names the file, line and field.
class SceneError : public std::runtime_error {
 public:
  using std::runtime_error::runtime_error;
};

// kHole: a static block with a cylindrical bore (the peg-hole task's hole): its frame at the
// entrance centre, z out of the hole; the block fills outer_radius about z from -height to 0, less
// the bore of `radius` from -depth up and a 45-degree chamfer `chamfer` wide round the entrance.
// Contacts of cylinders with it are exact (cylinder_contact.hpp).
enum class ShapeKind { kBox, kSphere, kCylinder, kCapsule, kPlane, kMesh, kHole };

struct TriangleMesh {
  std::vector<Eigen::Vector3f> vertices;       // in the object frame, metres
  std::vector<std::array<int, 3>> triangles;   // counter-clockwise seen from outside
  // Convex parts ('o' groups of the OBJ file): the index of each part's first vertex, ascending.
  // Empty for a file without 'o' lines: one part. A movable mesh collides as these parts' hulls.
  std::vector<int> part_first_vertex;
};

struct Shape {
  ShapeKind kind = ShapeKind::kBox;
  Eigen::Vector3d half_extents = Eigen::Vector3d::Zero();  // box
  double radius = 0.0;                                      // sphere, cylinder, capsule; hole: the bore's
  double half_length = 0.0;                                 // cylinder, capsule: along the object's z
  double depth = 0.0, outer_radius = 0.0, height = 0.0;     // hole: bore depth, block radius and height
  double chamfer = 0.0;                                     // hole: the entrance's chamfer, m (0: sharp)
  std::string mesh_file;                                    // mesh: OBJ path, resolved against the scene file
  TriangleMesh mesh;                                        // mesh: loaded triangles
};

struct SceneObject {
  std::string name;
  Shape shape;
  Eigen::Isometry3d pose = Eigen::Isometry3d::Identity();  // object frame in the world (= base_link)
  bool movable = false;       // false: static (infinite mass)
  double mass = 0.0;          // kg, movable objects only
  double friction = 0.5;      // Coulomb coefficient
  double restitution = 0.0;
  Eigen::Vector3f color{0.6f, 0.6f, 0.6f};  // RGB 0..1, for the cameras
  bool obstacle = false;      // published on OBSTACLES as known geometry
};

struct CameraSpec {
  std::string name;               // also the channel prefix, e.g. "KINECT" -> KINECT_RGB, KINECT_DEPTH...
  enum class Kind { kKinect, kStereo } kind = Kind::kKinect;
  Eigen::Isometry3d pose = Eigen::Isometry3d::Identity();  // optical frame (x right, y down, z forward) in the world
  int width = 320, height = 240;
  double fx = 0, fy = 0, cx = 0, cy = 0;  // pixels; 0 = derived from the field of view
  double horizontal_fov_deg = 57.0;
  double rate_hz = 30.0;
  double min_range = 0.5, max_range = 4.0;  // metres
  // Depth noise: sigma(z) = noise_a + noise_b * z^2 (metres), the usual structured-light model.
  double noise_a = 0.0015, noise_b = 0.0019;
  double edge_dropout = 0.5;  // probability that a pixel on a depth discontinuity reads 0
  bool compress = true;       // JPEG RGB, PNG depth
  int jpeg_quality = 90;
  bool publish_point_cloud = true;
};

// The scripted human the Kinect tracks (20-joint skeleton): a base position and a periodic motion.
struct HumanSpec {
  bool present = false;
  Eigen::Vector3d position = Eigen::Vector3d::Zero();  // hip centre on the floor, world
  double heading = 0.0;                                 // rad about z
  std::string motion = "wave";                          // wave | walk | reach | imitate | still
  double period = 4.0;                                  // s
  double skeleton_noise = 0.01;                         // m, per joint
  double latency = 0.1;                                 // s, as the thesis measures for the Kinect
};

struct ForceSensorSpec {
  std::string frame = "ft_sensor";
  Eigen::Vector3d force_range{145.0, 145.0, 290.0};  // N (Mini45 SI-145-5)
  Eigen::Vector3d torque_range{5.0, 5.0, 5.0};       // N·m
  Eigen::Vector3d bias_force = Eigen::Vector3d::Zero();   // F_B of (3.14)
  Eigen::Vector3d bias_torque = Eigen::Vector3d::Zero();
  double noise_force = 0.06, noise_torque = 0.0015;  // standard deviation, N and N·m (F_N of 3.14)
};

struct GripperSpec {
  bool present = true;
  double max_width = 0.048;    // m, stroke
  double max_speed = 0.1;      // m/s
  double min_force = 11.0, max_force = 28.0;  // N
  double finger_friction = 1.0;
  // Torque the pad's contact patch resists per newton of grip, m (Bullet's spinning and rolling
  // friction): twisting about the grasp axis, about (2/3) mu a for a patch of radius a; tilting,
  // up to the patch's half width. 3 mm: a 6 mm patch of a 10 x 24 mm pad on a narrow handle.
  double pad_spinning_friction = 0.003;
  double pad_rolling_friction = 0.003;
};

struct PayloadSpec {  // carried by the tool beyond the URDF's tool (e.g. a peg), in the tcp frame
  double mass = 0.0;
  Eigen::Vector3d com = Eigen::Vector3d::Zero();
  Eigen::Matrix3d inertia = Eigen::Matrix3d::Zero();  // about the com
  std::optional<Shape> shape;  // collision shape of the payload (e.g. the peg cylinder)
  Eigen::Isometry3d shape_pose = Eigen::Isometry3d::Identity();  // in the tcp frame
};

// The free human demonstration device (HDD, Fig. 5.3): an F/T sensor between a handle and a tool,
// with motion-capture markers, moved by a scripted demonstrator over LCM.
struct DemonstrationDeviceSpec {
  bool present = false;
  double mass = 0.6;
  Eigen::Vector3d com{0.0, 0.0, 0.06};     // in the device frame
  std::optional<Shape> tool_shape;         // contact shape of its tool (peg, grinder)
  Eigen::Isometry3d tool_pose = Eigen::Isometry3d::Identity();
  std::vector<Eigen::Vector3d> markers;    // LED positions in the device frame
  double mocap_rate_hz = 960.0;
  double mocap_noise = 0.0002;             // m
  Eigen::Isometry3d initial_pose = Eigen::Isometry3d::Identity();
};

// The peg-hole task's hole, as the task defines it (the walls that realise it are objects): ground
// truth for evaluation, published on SIM_TRUTH, never told to the processes under test.
struct PegHoleSpec {
  bool present = false;
  Eigen::Isometry3d pose = Eigen::Isometry3d::Identity();  // entrance centre in the world, z out of the hole
  double diameter = 0.0;  // m
  double depth = 0.0;     // m, entrance to bottom
};

struct PhysicsSpec {
  double time_step = 0.001;           // s: one servo cycle
  int substeps = 2;                   // Bullet steps per servo cycle: the stiff wrist gears need 0.5 ms
  double collision_margin = 0.0005;   // m; Bullet's default 0.04 is far too coarse for mm clearances
  double contact_erp = 0.2;           // error reduction of contacts
  double contact_cfm = 0.0;
  // The contacts of what the F/T sensor carries (tool, payload, fingers) and of the demonstration
  // device: a stiff spring and damper per contact point (Bullet's implicit contact stiffness,
  // N/m and N s/m), where ERP and CFM leave a rigid contact to bounce and the sensor to read the
  // impacts. 0 for either: rigid, as the other contacts.
  double contact_stiffness = 5e6;
  double contact_damping = 30000.0;
  int solver_iterations = 10;         // contact-rich scenes (peg-hole) raise it
  Eigen::Vector3d gravity{0.0, 0.0, -9.81};
};

struct RobotSpec {
  std::string urdf, drivetrain, collision;  // resolved paths; default: the project's model/
  std::string tool_frame = "tcp";
  Eigen::Isometry3d base_pose = Eigen::Isometry3d::Identity();  // base_link in the world
  std::vector<double> initial_joints;  // rad, load side
  bool brakes_engaged_at_start = true;
};

// The emulated amplifier's protection levels (docs/safety.md lists its alarms), measured on the
// stack's own motions (test_rt_controller.py, demo cell and lead_through). The largest following
// error was 0.164 rad at the joint (axis 5, 13.1 motor rad), where test_keep_in_zone drives the
// tool 5 cm into the table against a saturated servo; lead-through, contact and hybrid force
// stayed below 0.06 rad: 0.25 rad (14 degrees) is half again above that, an arm this far off its
// reference is blocked or runs away. The encoders' speed reached 0.9994 of a joint's limit at the
// limit's full speed (joint targets at joint_speed_fraction 1): the trip sits 15 % above the limit
// the controller keeps to. The controller never asks beyond the torque limit (it clamps: the
// largest ratio of request to limit was 1.000, at the limit for up to 3086 cycles in
// test_keep_in_zone), so a request beyond it is a master that ignores the limits; 0.5 s of that
// is a stall or a fight, not an acceleration (a servo motor's peak torque is a short-time rating).
struct AmplifierSpec {
  double overspeed_margin = 1.15;  // trip above this times the joint's (and its motor's) speed limit
  double following_error = 0.25;   // rad at the joint; times the gear ratio at the motor
  int overcurrent_cycles = 500;    // consecutive commands beyond the torque limit before the trip
};

// One robot of the cell with what is mounted on it.
struct RobotScene {
  // "" for the one robot of a single-robot scene; else its name ("left"), whose upper case is the
  // prefix of its channels (LEFT_DSA_STATUS) and whose lower case that of its frames (left_base_link).
  std::string name;
  RobotSpec robot;
  ForceSensorSpec ft_sensor;
  GripperSpec gripper;
  PayloadSpec payload;
};

struct Scene {
  std::string file;  // where it was read from
  std::string name, description;
  bool has_robot = true;  // false: camera-only or demonstrator-only scene (free-running)
  // A single-robot scene's robot and its devices (a scene with `robots:` keeps its first here too).
  RobotSpec robot;
  ForceSensorSpec ft_sensor;
  GripperSpec gripper;
  PayloadSpec payload;
  // A scene with several robots (`robots:`): every one of them, in the file's order. Empty for a
  // single-robot scene; read the robots through robots_of(), which covers both.
  std::vector<RobotScene> robots;
  PhysicsSpec physics;
  std::vector<SceneObject> objects;
  std::vector<CameraSpec> cameras;
  HumanSpec human;
  DemonstrationDeviceSpec hdd;
  PegHoleSpec peg_hole;
  // DSA behaviour.
  int watchdog_cycles = 4;  // cycles without a command before the amplifier trips
  AmplifierSpec amplifier;
};

// Reads and checks a scene file; throws SceneError naming file, line and field.
Scene load_scene(const std::string& path);

// The robots of a scene: its `robots:` list, or the one robot of a single-robot scene (named ""),
// or none (robot: none).
std::vector<RobotScene> robots_of(const Scene& scene);

}  // namespace workcell::sim

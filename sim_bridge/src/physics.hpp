// The link side of the emulated cell: a Bullet multibody (Featherstone) per robot built from the
// core's robot model, with its tool and gripper fingers, and the scene's objects, in one world with
// contacts (the robots touch each other too). Bullet is private to this file pair: callers see
// Eigen types only. Methods about one robot take its index in robots_of(scene) (0 for the only one).
#pragma once

#include <Eigen/Core>
#include <Eigen/Geometry>

#include <memory>
#include <string>
#include <vector>

#include "scene.hpp"
#include "workcell/core/model.hpp"

namespace workcell::sim {

struct Wrench {
  Eigen::Vector3d force = Eigen::Vector3d::Zero();
  Eigen::Vector3d torque = Eigen::Vector3d::Zero();
};

class CellPhysics {
 public:
  // Links of the URDF that hang beyond the F/T sensor (measured by it), the rest of link 6 being
  // on the robot side.
  static std::vector<std::string> default_sensor_distal_links() { return {"gripper", "handle"}; }

  CellPhysics(const Scene& scene, const core::RobotModel& model);
  ~CellPhysics();
  CellPhysics(const CellPhysics&) = delete;
  CellPhysics& operator=(const CellPhysics&) = delete;

  int dof() const;
  bool has_robot() const;
  int robots() const;  // how many; an index beyond them throws std::out_of_range

  // Joint positions and velocities of the arm (load side), rad and rad/s.
  void joint_state(Eigen::VectorXd& q, Eigen::VectorXd& qd, int robot = 0) const;
  void set_joint_state(const Eigen::VectorXd& q, const Eigen::VectorXd& qd, int robot = 0);

  // Torques on the arm's joints for the next step (the gears' torque, eq. 2.1's right side).
  void set_joint_torque(const Eigen::VectorXd& tau, int robot = 0);

  // A wrench applied by the operator at a point of the tool (world frame), held until changed.
  void set_operator_wrench(const Wrench& wrench_world, const Eigen::Vector3d& point_world, int robot = 0);

  // Gripper fingers: each finger's servo moves at `speed` towards width/2 and pushes with at most
  // `force` (the LECP6 pushing step).
  void command_fingers(double width, double speed, double force, int robot = 0);
  double finger_width(int robot = 0) const;  // m, opening between the fingers
  double finger_force(int robot = 0) const;  // N, magnitude of the force the finger servos apply

  // Advances the world by dt.
  void step(double dt);

  // The wrench the tool (everything distal to the sensor, incl. payload) exerts on the F/T sensor,
  // in the sensor frame, averaged over the steps since the last call (an anti-alias filter).
  Wrench take_sensor_wrench(int robot = 0);
  // Truth for tests: mass and centre of mass (sensor frame) of what the sensor carries.
  double sensor_payload_mass(int robot = 0) const;
  Eigen::Vector3d sensor_payload_com(int robot = 0) const;

  Eigen::Isometry3d object_pose(const std::string& name) const;
  Eigen::Isometry3d sensor_pose(int robot = 0) const;
  // World poses of the robot's bodies (base, links 1..6, tool, fingers) with their shapes, for cameras.
  struct BodyView {
    Eigen::Isometry3d pose;
    const Shape* shape;  // in the body frame given by pose
    Eigen::Vector3f color;
  };
  void bodies(std::vector<BodyView>& out) const;

  // The free human demonstration device (scene.hdd): the demonstrator's hand pulls its frame
  // towards `target` through a critically damped spring (stiffnesses N/m and N·m/rad) and carries
  // its weight.
  bool has_hdd() const;
  void command_hdd(const Eigen::Isometry3d& target, double stiffness_linear, double stiffness_angular);
  Eigen::Isometry3d hdd_pose() const;
  // What the device's sensor measures (the tool side's wrench on it), device frame, averaged
  // over the steps since the last call.
  Wrench take_hdd_wrench();

  // Contact points between the robot (arm, tool, fingers) and the scene in the last step.
  int robot_contacts() const;
  // How deep the tool side (tool, payload, fingers) of `robot` (-1: of every robot, and the
  // demonstration device) overlaps what it touches at its deepest contact point of the last step,
  // m (0 when nothing overlaps).
  double deepest_tool_penetration(int robot = -1) const;
  // How deep two robots overlap each other at their deepest contact point of the last step, m (0
  // when they do not touch).
  double arm_contact_depth(int a, int b) const;

  // Total mechanical energy of the arm (kinetic + potential), J; for the energy test.
  double arm_energy(int robot = 0) const;

 private:
  struct Impl;
  std::unique_ptr<Impl> impl_;
};

}  // namespace workcell::sim

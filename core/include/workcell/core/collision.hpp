// Collision geometry: signed distance between the robot's capsules (model.collision) and obstacle
// primitives, with the gradient with respect to the joint angles. Positive outside, negative in
// penetration. Used by the chapter-4 collision filter and the CFS planner (chapter 7).
#pragma once

#include <vector>

#include "workcell/core/model.hpp"

namespace workcell::core {

enum class ShapeType { kSphere = 0, kCapsule = 1, kBox = 2, kPlane = 3 };

// An obstacle primitive in the base frame.
//  sphere:  center = pose.translation(), radius
//  capsule: segment along the pose's z axis, centred at pose.translation(), half_length, radius
//           (cylinders are represented by their enclosing capsule — conservative)
//  box:     pose, half_extents
//  plane:   the pose's x-y plane; the free side is +z of the pose
struct Obstacle {
  ShapeType type = ShapeType::kSphere;
  Eigen::Isometry3d pose = Eigen::Isometry3d::Identity();
  double radius = 0.0;
  double half_length = 0.0;
  Eigen::Vector3d half_extents = Eigen::Vector3d::Zero();
};

// Closest pair between one robot capsule and one obstacle at the last forward_kinematics().
struct DistanceResult {
  double distance = 0.0;                                  // signed, m
  Eigen::Vector3d point_on_robot = Eigen::Vector3d::Zero();     // base frame, on the capsule surface
  Eigen::Vector3d point_on_obstacle = Eigen::Vector3d::Zero();  // base frame
  Eigen::Vector3d normal = Eigen::Vector3d::UnitZ();  // unit, from the obstacle towards the robot
};

// Throws ModelError when an obstacle has a non-finite or non-positive size.
void check_obstacle(const Obstacle& obstacle);

// Signed distance between capsule `capsule` of the model and `obstacle`.
DistanceResult capsule_distance(const RobotModel& model, const RobotData& data, int capsule,
                                const Obstacle& obstacle);

// The same, plus d(distance)/dq (dof entries) = normal^T J_linear(point_on_robot).
DistanceResult capsule_distance_gradient(const RobotModel& model, const RobotData& data, int capsule,
                                         const Obstacle& obstacle, Eigen::Ref<Eigen::VectorXd> gradient);

// The minimum over all capsules and obstacles; capsule index and obstacle index returned.
struct MinimumDistance {
  DistanceResult result;
  int capsule = -1;
  int obstacle = -1;
};
MinimumDistance minimum_distance(const RobotModel& model, const RobotData& data,
                                 const std::vector<Obstacle>& obstacles);

}  // namespace workcell::core

// One place for the obstacle primitives the collision tests build (core and rt_controller):
// each fills an Obstacle the way collision.hpp defines its shape, without validating it, so a
// test can also build the malformed ones check_obstacle refuses.
#pragma once

#include <Eigen/Geometry>

#include "workcell/core/collision.hpp"

namespace workcell::core::testing {

inline Obstacle sphere(const Eigen::Vector3d& center, double radius) {
  Obstacle o;
  o.type = ShapeType::kSphere;
  o.pose.translation() = center;
  o.radius = radius;
  return o;
}

// A capsule whose axis points along `axis` (the pose's z axis).
inline Obstacle capsule(const Eigen::Vector3d& center, const Eigen::Vector3d& axis, double half_length,
                        double radius) {
  Obstacle o;
  o.type = ShapeType::kCapsule;
  o.pose.linear() = Eigen::Quaterniond::FromTwoVectors(Eigen::Vector3d::UnitZ(), axis).toRotationMatrix();
  o.pose.translation() = center;
  o.half_length = half_length;
  o.radius = radius;
  return o;
}

inline Obstacle box(const Eigen::Vector3d& center, const Eigen::Matrix3d& rotation,
                    const Eigen::Vector3d& half_extents) {
  Obstacle o;
  o.type = ShapeType::kBox;
  o.pose.linear() = rotation;
  o.pose.translation() = center;
  o.half_extents = half_extents;
  return o;
}

// A plane through `origin` whose free side faces `up`.
inline Obstacle plane(const Eigen::Vector3d& origin, const Eigen::Vector3d& up) {
  Obstacle o;
  o.type = ShapeType::kPlane;
  o.pose.linear() = Eigen::Quaterniond::FromTwoVectors(Eigen::Vector3d::UnitZ(), up).toRotationMatrix();
  o.pose.translation() = origin;
  return o;
}

}  // namespace workcell::core::testing

// One place for what collision.cpp shares with batch_collision.cpp: the closest pair between a
// robot capsule's axis segment, already in the base frame, and an obstacle's core. The batch
// kernel computes the segments of many configurations itself and hands the lanes its own
// lane-wise code does not cover (boxes, degenerate contacts) to this, the scalar path's routine.
#pragma once

#include <Eigen/Core>

#include "workcell/core/collision.hpp"

namespace workcell::core::detail {

// Closest pair between the robot's axis segment and an obstacle's core.
struct CoreContact {
  Eigen::Vector3d axis_point;  // c: on the robot capsule's axis segment, base frame
  Eigen::Vector3d core_point;  // o: on the obstacle core, base frame
  double separation;    // signed distance from the core to c (negative: c inside a box / below a plane)
  Eigen::Vector3d normal;      // n: unit, from the obstacle towards the robot
  // d(separation)/dc, the direction the axis point must move to increase the distance. Equal to
  // `normal` except on a ridge inside a box, where two faces are equally deep (see box_core).
  Eigen::Vector3d gradient_direction;
};

// The axis segment a + s d (s in [0, 1], base frame) against `obstacle`'s core; the obstacle's
// radius (0 for boxes and planes) is written to *obstacle_radius. The distance of the capsule of
// radius r is separation - r - *obstacle_radius. Throws ModelError for an unknown obstacle type.
CoreContact axis_contact(const Eigen::Vector3d& a, const Eigen::Vector3d& d, const Obstacle& obstacle,
                         double* obstacle_radius);

}  // namespace workcell::core::detail

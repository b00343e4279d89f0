// Forward kinematics and geometric Jacobians of the serial arm.
#pragma once

#include "workcell/core/model.hpp"

namespace workcell::core {

// Poses of every link for configuration q into data (link_rotation / link_position, joint axes).
// Precondition (unchecked, real-time safe): q.size() == model.dof() and finite; see
// check_joint_vector() for the checked edge.
void forward_kinematics(const RobotModel& model, RobotData& data, const ConstVectorRef& q);

// Pose of a frame in the base frame, from the last forward_kinematics().
Eigen::Isometry3d frame_pose(const RobotModel& model, const RobotData& data, int frame);
Eigen::Isometry3d link_pose(const RobotData& data, int link);

// Geometric Jacobian (rows: linear velocity of the point, then angular velocity, both in the base
// frame) of a point fixed to `link`, given in base coordinates at the current configuration.
// J must be 6 x dof; columns of joints that do not move the link are zero.
void point_jacobian(const RobotModel& model, const RobotData& data, int link,
                    const Eigen::Vector3d& point_world, Eigen::Ref<Eigen::MatrixXd> J);

// Jacobian of a frame's origin (same convention as point_jacobian).
void frame_jacobian(const RobotModel& model, const RobotData& data, int frame,
                    Eigen::Ref<Eigen::MatrixXd> J);

}  // namespace workcell::core

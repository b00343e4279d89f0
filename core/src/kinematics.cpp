#include "workcell/core/kinematics.hpp"

#include <cmath>

namespace workcell::core {

namespace {
// Rotation by angle about a unit axis (Rodrigues).
inline Eigen::Matrix3d axis_rotation(const Eigen::Vector3d& a, double angle) {
  const double c = std::cos(angle), s = std::sin(angle), t = 1.0 - c;
  Eigen::Matrix3d R;
  R << t * a.x() * a.x() + c, t * a.x() * a.y() - s * a.z(), t * a.x() * a.z() + s * a.y(),
      t * a.x() * a.y() + s * a.z(), t * a.y() * a.y() + c, t * a.y() * a.z() - s * a.x(),
      t * a.x() * a.z() - s * a.y(), t * a.y() * a.z() + s * a.x(), t * a.z() * a.z() + c;
  return R;
}
}  // namespace

void forward_kinematics(const RobotModel& model, RobotData& data, const ConstVectorRef& q) {
  const int n = model.dof();
  data.link_rotation[0].setIdentity();
  data.link_position[0].setZero();
  for (int i = 0; i < n; ++i) {
    const Joint& joint = model.joints[i];
    const Eigen::Matrix3d& Rp = data.link_rotation[i];
    data.parent_rotation[i + 1].noalias() = joint.origin_rotation * axis_rotation(joint.axis, q[i]);
    data.link_rotation[i + 1].noalias() = Rp * data.parent_rotation[i + 1];
    data.link_position[i + 1] = data.link_position[i];
    data.link_position[i + 1].noalias() += Rp * joint.origin_translation;
    data.joint_axis_world[i].noalias() = data.link_rotation[i + 1] * joint.axis;
    data.joint_origin_world[i] = data.link_position[i + 1];
  }
}

Eigen::Isometry3d link_pose(const RobotData& data, int link) {
  Eigen::Isometry3d T = Eigen::Isometry3d::Identity();
  T.linear() = data.link_rotation[link];
  T.translation() = data.link_position[link];
  return T;
}

Eigen::Isometry3d frame_pose(const RobotModel& model, const RobotData& data, int frame) {
  const Frame& f = model.frames[frame];
  return link_pose(data, f.link) * f.placement;
}

void point_jacobian(const RobotModel& model, const RobotData& data, int link,
                    const Eigen::Vector3d& point_world, Eigen::Ref<Eigen::MatrixXd> J) {
  const int n = model.dof();
  for (int j = 0; j < n; ++j) {
    if (j < link) {  // joint j moves link j+1 and everything after it
      const Eigen::Vector3d& z = data.joint_axis_world[j];
      J.col(j).head<3>() = z.cross(point_world - data.joint_origin_world[j]);
      J.col(j).tail<3>() = z;
    } else {
      J.col(j).setZero();
    }
  }
}

void frame_jacobian(const RobotModel& model, const RobotData& data, int frame, Eigen::Ref<Eigen::MatrixXd> J) {
  const Frame& f = model.frames[frame];
  const Eigen::Vector3d p = data.link_rotation[f.link] * f.placement.translation() + data.link_position[f.link];
  point_jacobian(model, data, f.link, p, J);
}

}  // namespace workcell::core

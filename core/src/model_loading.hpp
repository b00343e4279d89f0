// Internal to the core: the pieces load_robot_model() is made of.
#pragma once

#include <string>
#include <vector>

#include "workcell/core/model.hpp"

namespace workcell::core {

// Where a URDF link ended up: on which moving body, at which placement in that body's frame.
struct UrdfLinkPlacement {
  std::string link;
  int body;
  Eigen::Isometry3d placement;
  Inertia inertia;  // the link's own, in the body frame
};

// Fills name, links, link_names, joints and frames of `model` from a URDF file.
void read_urdf(const std::string& path, RobotModel& model, std::vector<UrdfLinkPlacement>& placements);

}  // namespace workcell::core

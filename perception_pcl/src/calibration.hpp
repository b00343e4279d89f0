// The camera's pose for perception_pcl: its depth optical frame (x right, y down, z forward) in
// base_link, taken from the cell's FRAMES (frame_list_t) — published by sim_bridge, or on hardware
// by the calibration node `python -m workcell.frames`. The process reads no scene or calibration
// file of its own.
#pragma once

#include <Eigen/Geometry>

#include <string>

#include "workcell/frame_list_t.hpp"

namespace workcell::perception {

// The optical frame a camera's depth cloud is in before it is placed, as sim_bridge and a driver
// name it: lower-case camera name + "_depth_optical".
std::string depth_optical_frame(const std::string& camera);

// The depth optical frame of `camera` in base_link from a FRAMES list. False, with `why`, for a
// list that is refused whole (a non-finite pose, a quaternion that is not unit, an empty name, a
// frame with two parents) or that does not connect the camera to base_link.
bool camera_in_base(const frame_list_t& frames, const std::string& camera, Eigen::Isometry3d& out, std::string* why);

}  // namespace workcell::perception

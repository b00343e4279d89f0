// The camera's pose for perception_pcl: its optical frame (x right, y down, z forward) in
// base_link, from a calibration file or, under emulation, from a sim_bridge scene's camera entry.
//
// Calibration file (the same format workcell.perception.camera writes and reads):
//
//     camera: STEREO            # optional: which camera it calibrates
//     frame: base_link          # optional; must be base_link
//     position: [x, y, z]       # m
//     quaternion: [w, x, y, z]  # or rpy: [r, p, y] (rad), rpy_deg, or look_at: [x, y, z] (+ up)
//
// look_at follows the scene files (docs/scenes.md): z from position towards look_at,
// x = z x up normalised (up defaults to +z), y = z x x.
#pragma once

#include <Eigen/Geometry>

#include <stdexcept>
#include <string>

namespace workcell::perception {

// A file that cannot give a camera pose; the text reads "file:line: field 'x': what is wrong".
class CalibrationError : public std::runtime_error {
 public:
  using std::runtime_error::runtime_error;
};

struct CameraCalibration {
  std::string camera;  // "" when the file does not say
  Eigen::Isometry3d optical_in_base = Eigen::Isometry3d::Identity();
};

CameraCalibration load_calibration(const std::string& path);

// The camera `camera` of a sim_bridge scene, in base_link (the scene's robot base pose applied).
CameraCalibration calibration_from_scene(const std::string& path, const std::string& camera);

// The optical frame a camera's depth cloud is in before calibration, as sim_bridge and a driver
// name it: lower-case camera name + "_depth_optical".
std::string depth_optical_frame(const std::string& camera);

}  // namespace workcell::perception

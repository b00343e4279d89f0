// The scene's cameras on the emulated cell: one render list that mirrors the physics bodies (and
// the scripted human), the cameras that capture it at their own rates, and the messages they
// fill. Frames fall on the servo tick at which their period elapses, so lockstep runs render the
// same frames every time.
#pragma once

#include <memory>
#include <random>
#include <vector>

#include "camera.hpp"
#include "human.hpp"
#include "physics.hpp"
#include "workcell/depth_image_t.hpp"
#include "workcell/image_t.hpp"
#include "workcell/point_cloud_t.hpp"
#include "workcell/skeleton_t.hpp"

namespace workcell::sim {

class CameraRig {
 public:
  CameraRig(const Scene& scene, CellPhysics& physics, uint32_t seed);

  int size() const { return static_cast<int>(cameras_.size()); }
  const CameraSpec& spec(int camera) const { return cameras_[camera]->spec(); }

  // True when camera `camera` takes a frame in the tick that ends at `utime` (µs of sim time).
  bool due(int camera, int64_t utime) const;

  // Poses every body as the physics has it now and captures one frame.
  void capture(int camera, int64_t utime);
  // The frame due now is lost (an injected fault): nothing is rendered, and its number is skipped,
  // so receivers see the loss as a gap in seq.
  void drop(int camera) { ++frame_[camera]; }

  // The messages of the latest capture; seq is the camera's frame number, from 0.
  void fill_rgb(int camera, int64_t utime, image_t& msg) {
    cameras_[camera]->fill_rgb(utime, msg);
    msg.seq = frame_[camera] - 1;
  }
  void fill_depth(int camera, int64_t utime, depth_image_t& msg) {
    cameras_[camera]->fill_depth(utime, msg);
    msg.seq = frame_[camera] - 1;
  }
  // Every 2nd pixel, in base_link (in the world in a scene of several robots).
  void fill_points(int camera, int64_t utime, point_cloud_t& msg);
  // False when the camera sees no tracked body.
  bool fill_skeleton(int camera, int64_t utime, skeleton_t& msg);
  // The person's true joints now (no latency, no noise) in the frame of the skeleton filled last,
  // with its seq: <camera>_SKELETON_TRUTH, the evaluation's reference. Call after a true
  // fill_skeleton.
  void fill_skeleton_truth(int camera, int64_t utime, skeleton_t& msg);

 private:
  void sync_poses(double t);

  const Scene& scene_;
  CellPhysics& physics_;
  std::vector<std::unique_ptr<EmulatedCamera>> cameras_;
  std::unique_ptr<ScriptedHuman> human_;
  int human_first_ = -1;
  RenderList list_;
  std::vector<CellPhysics::BodyView> views_;
  std::vector<int64_t> skeleton_seq_;
  std::vector<int64_t> frame_;  // per camera: frames due so far, captured or dropped
  std::mt19937 rng_;
};

}  // namespace workcell::sim

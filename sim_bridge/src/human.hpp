// The scripted human that the emulated Kinect tracks: a 20-joint Kinect v1 skeleton moving
// periodically (wave, walk in place, reach, still) or demonstrating with the left arm for the
// robot to imitate (imitate: no period), drawn into the camera images as capsules and a sphere,
// and reported on KINECT_SKELETON the way the tracker does: late (HumanSpec::latency), noisy (HumanSpec::skeleton_noise per
// joint and axis) and with a confidence per joint.
//
// Body frame: origin on the floor below the hip centre (HumanSpec::position), x forward (the
// direction the human faces, HumanSpec::heading about the world z from the world x), y to the
// human's left, z up. Dimensions of an adult of about 1.75 m.
#pragma once

#include "camera.hpp"
#include "scene.hpp"

#include <Eigen/Core>
#include <Eigen/Geometry>

#include <array>
#include <cstdint>
#include <random>
#include <string>

namespace workcell {
struct skeleton_t;
}

namespace workcell::sim {

// Kinect v1 joint order (NUI_SKELETON_POSITION_INDEX).
enum class SkeletonJoint : int {
  kHipCenter, kSpine, kShoulderCenter, kHead,
  kShoulderLeft, kElbowLeft, kWristLeft, kHandLeft,
  kShoulderRight, kElbowRight, kWristRight, kHandRight,
  kHipLeft, kKneeLeft, kAnkleLeft, kFootLeft,
  kHipRight, kKneeRight, kAnkleRight, kFootRight,
};
constexpr int kNumSkeletonJoints = 20;

// "hip_center", "spine", ..., "foot_right", in SkeletonJoint order.
const std::array<std::string, kNumSkeletonJoints>& skeleton_joint_names();

// Confidence values of skeleton_t, as the Kinect SDK's joint tracking states.
constexpr float kJointTracked = 1.0f;
constexpr float kJointInferred = 0.5f;  // outside the image or range, or hidden behind something

class ScriptedHuman {
 public:
  using Joints = std::array<Eigen::Vector3d, kNumSkeletonJoints>;
  static constexpr int kNumBodyParts = 16;  // render items: 15 capsules and the head

  // Throws std::invalid_argument for an unknown motion, a non-positive period, negative noise or
  // latency.
  explicit ScriptedHuman(const HumanSpec& spec);
  const HumanSpec& spec() const { return spec_; }

  // The true joint positions in the world at time t (s).
  Joints joints_at(double t) const;
  // The same in the body frame (before position and heading).
  Joints body_joints_at(double t) const;

  // Adds the body parts to a render list and returns the index of the first (kNumBodyParts
  // consecutive items); update() poses them at time t. The images show the true pose at t.
  int add_to(RenderList& list) const;
  void update(RenderList& list, int first, double t) const;

  // The tracker's message at time t: the pose at t - latency plus N(0, skeleton_noise^2) per
  // axis, in the frame `frame` whose pose in the world is frame_in_world. utime is written as
  // given (the time the message describes as the driver stamps it, normally t: the latency is
  // hidden in the data, as with the real sensor). Confidence: kJointInferred for a joint outside
  // the camera's image or range, or with a surface more than 0.2 m in front of it in the
  // camera's ideal depth (the last capture), else kJointTracked. Returns false and leaves msg
  // as it was when the body is not tracked (its hip centre out of the image or range).
  bool fill_skeleton_msg(double t, std::int64_t utime, std::int64_t seq, const EmulatedCamera& camera,
                         const Eigen::Isometry3d& frame_in_world, const std::string& frame,
                         std::mt19937& rng, skeleton_t& msg) const;
  // What the tracker would say if it were perfect: the true pose at t itself (no latency, no
  // noise, every joint kJointTracked), for the evaluation of imitation against the person's real
  // motion (KINECT_SKELETON_TRUTH). Same frame convention as fill_skeleton_msg.
  void fill_truth_msg(double t, std::int64_t utime, std::int64_t seq, const Eigen::Isometry3d& frame_in_world,
                      const std::string& frame, skeleton_t& msg) const;
  // The same in the camera's optical frame (depth_frame_name), as a Kinect driver reports it.
  bool fill_skeleton_msg(double t, std::int64_t utime, std::int64_t seq, const EmulatedCamera& camera,
                         std::mt19937& rng, skeleton_t& msg) const;

 private:
  struct Part {
    int from, to;  // joints; from == to: a sphere at the joint
    double radius;
    Eigen::Vector3f color;
  };
  HumanSpec spec_;
  Eigen::Isometry3d body_in_world_;
  std::array<Part, kNumBodyParts> parts_;
};

}  // namespace workcell::sim

// The scripted human: kinematics of the body, its render items and its skeleton messages.
#include "human.hpp"

#include "workcell/skeleton_t.hpp"

#include <algorithm>
#include <cmath>
#include <stdexcept>

namespace workcell::sim {

namespace {

constexpr double kPi = 3.14159265358979323846;
using J = SkeletonJoint;
inline int idx(J j) { return static_cast<int>(j); }

// Body dimensions (m).
constexpr double kHipCenterHeight = 0.95, kSpineHeight = 1.15, kShoulderCenterHeight = 1.45;
constexpr double kHeadHeight = 1.65;
constexpr double kShoulderHeight = 1.42, kShoulderHalfWidth = 0.19;
constexpr double kUpperArm = 0.29, kForearm = 0.25, kHand = 0.09;
constexpr double kHipHeight = 0.90, kHipHalfWidth = 0.10;
constexpr double kThigh = 0.44, kShin = 0.40;
const Eigen::Vector3d kFootOffset(0.12, 0.0, -0.04);  // ankle to foot tip, standing

Eigen::Matrix3d rot_x(double a) { return Eigen::AngleAxisd(a, Eigen::Vector3d::UnitX()).toRotationMatrix(); }
Eigen::Matrix3d rot_y(double a) { return Eigen::AngleAxisd(a, Eigen::Vector3d::UnitY()).toRotationMatrix(); }

// An arm: raised sideways by `abduct` and forwards by `flex` (rad, from hanging down), the
// forearm turned by `elbow` relative to the upper arm (a rotation in the shoulder frame).
struct ArmPose {
  double abduct = 0.14, flex = 0.08;
  Eigen::Matrix3d elbow = rot_y(-0.25);
};
struct LegPose {
  double hip_flex = 0.0, knee_flex = 0.0;
};
struct BodyPose {
  double lean = 0.0;  // forward lean of the upper body about the hip centre (rad)
  ArmPose left, right;
  LegPose left_leg, right_leg;
};

// `t` and `period` (s) for the motions that are not one periodic cycle of `phase` (imitate).
BodyPose pose_of(const std::string& motion, double phase, double t, double period) {
  BodyPose p;
  const double s = std::sin(phase);
  if (motion == "wave") {
    // Right upper arm out to the side, forearm up, waving in the frontal plane.
    p.right.abduct = 80.0 * kPi / 180.0;
    p.right.flex = 10.0 * kPi / 180.0;
    p.right.elbow = rot_x(-(95.0 + 30.0 * s) * kPi / 180.0);
  } else if (motion == "walk") {
    // Walking in place: knees lifted in turn, arms swinging against the legs.
    const double l = std::max(0.0, s), r = std::max(0.0, -s);
    p.left_leg = {0.6 * l, 1.1 * l};
    p.right_leg = {0.6 * r, 1.1 * r};
    p.left.flex = -0.35 * s;
    p.right.flex = 0.35 * s;
    p.left.elbow = p.right.elbow = rot_y(-0.35);
  } else if (motion == "imitate") {
    // Demonstrating for the robot to imitate (thesis section 3.2): the LEFT arm in the sagittal
    // plane, shoulder and elbow flexion each a sum of two sines whose periods are the motion's
    // period times irrational ratios (no common period: a predictor cannot learn one cycle and
    // replay it), a little abduction so the hand also moves sideways. Peak joint speeds about
    // 1.2 (shoulder) and 1.5 rad/s (elbow), as a person demonstrating moves.
    const double w = 2.0 * kPi / period;
    p.left.flex = 0.75 + 0.40 * std::sin(w * t) + 0.20 * std::sin(w * t / 0.618034 + 1.0);
    p.left.abduct = 0.25 + 0.12 * std::sin(w * t / 1.324718 + 2.0);
    p.left.elbow = rot_y(-(0.95 + 0.35 * std::sin(w * t / 0.75 + 0.5) + 0.20 * std::sin(w * t / 0.414214 + 2.5)));
  } else if (motion == "reach") {
    // The right hand reaches forward to shoulder height and back, the body leaning into it.
    const double k = 0.5 * (1.0 - std::cos(phase));
    p.right.abduct = 0.1;
    p.right.flex = 0.1 + 1.35 * k;
    p.right.elbow = rot_y(-(0.05 + 1.1 * (1.0 - k)));
    p.lean = 0.12 * k;
  }
  return p;
}

void place_arm(const Eigen::Vector3d& shoulder, const ArmPose& arm, double side,
               const Eigen::Matrix3d& torso, Eigen::Vector3d& elbow, Eigen::Vector3d& wrist,
               Eigen::Vector3d& hand) {
  const Eigen::Vector3d down(0.0, 0.0, -1.0);
  const Eigen::Matrix3d upper = torso * rot_x(side * arm.abduct) * rot_y(-arm.flex);
  const Eigen::Vector3d d1 = upper * down;
  const Eigen::Vector3d d2 = upper * arm.elbow * down;
  elbow = shoulder + kUpperArm * d1;
  wrist = elbow + kForearm * d2;
  hand = wrist + kHand * d2;
}

void place_leg(const Eigen::Vector3d& hip, const LegPose& leg, Eigen::Vector3d& knee,
               Eigen::Vector3d& ankle, Eigen::Vector3d& foot) {
  const Eigen::Vector3d down(0.0, 0.0, -1.0);
  const Eigen::Matrix3d thigh = rot_y(-leg.hip_flex);
  const Eigen::Matrix3d shin = rot_y(-leg.hip_flex + leg.knee_flex);
  knee = hip + kThigh * (thigh * down);
  ankle = knee + kShin * (shin * down);
  foot = ankle + shin * kFootOffset;
}

}  // namespace

const std::array<std::string, kNumSkeletonJoints>& skeleton_joint_names() {
  static const std::array<std::string, kNumSkeletonJoints> names = {
      "hip_center",     "spine",       "shoulder_center", "head",
      "shoulder_left",  "elbow_left",  "wrist_left",      "hand_left",
      "shoulder_right", "elbow_right", "wrist_right",     "hand_right",
      "hip_left",       "knee_left",   "ankle_left",      "foot_left",
      "hip_right",      "knee_right",  "ankle_right",     "foot_right"};
  return names;
}

namespace {

// What the tracker's message and its truth share: the stamp, the frame, the one body, the names.
void start_skeleton_msg(std::int64_t utime, std::int64_t seq, const std::string& frame, skeleton_t& msg) {
  msg.utime = utime;
  msg.seq = seq;
  msg.frame = frame;
  msg.body_id = 1;
  msg.num_joints = kNumSkeletonJoints;
  msg.joint_names.assign(skeleton_joint_names().begin(), skeleton_joint_names().end());
  msg.positions.resize(kNumSkeletonJoints);
}

}  // namespace

ScriptedHuman::ScriptedHuman(const HumanSpec& spec) : spec_(spec) {
  if (spec.motion != "wave" && spec.motion != "walk" && spec.motion != "reach" && spec.motion != "still" &&
      spec.motion != "imitate")
    throw std::invalid_argument("human: motion must be wave, walk, reach, imitate or still (is \"" + spec.motion + "\")");
  if (!(spec.period > 0.0)) throw std::invalid_argument("human: period must be positive");
  if (!(spec.skeleton_noise >= 0.0)) throw std::invalid_argument("human: skeleton_noise must be >= 0");
  if (!(spec.latency >= 0.0)) throw std::invalid_argument("human: latency must be >= 0");
  body_in_world_ = Eigen::Isometry3d::Identity();
  body_in_world_.translation() = spec.position;
  body_in_world_.linear() = Eigen::AngleAxisd(spec.heading, Eigen::Vector3d::UnitZ()).toRotationMatrix();

  const Eigen::Vector3f shirt(0.20f, 0.35f, 0.70f), skin(0.85f, 0.64f, 0.50f),
      trousers(0.30f, 0.34f, 0.48f), shoes(0.45f, 0.30f, 0.20f);
  parts_ = {{
      {idx(J::kHipCenter), idx(J::kShoulderCenter), 0.14, shirt},
      {idx(J::kHead), idx(J::kHead), 0.10, skin},
      {idx(J::kShoulderLeft), idx(J::kShoulderRight), 0.06, shirt},
      {idx(J::kShoulderLeft), idx(J::kElbowLeft), 0.05, shirt},
      {idx(J::kElbowLeft), idx(J::kWristLeft), 0.04, skin},
      {idx(J::kWristLeft), idx(J::kHandLeft), 0.045, skin},
      {idx(J::kShoulderRight), idx(J::kElbowRight), 0.05, shirt},
      {idx(J::kElbowRight), idx(J::kWristRight), 0.04, skin},
      {idx(J::kWristRight), idx(J::kHandRight), 0.045, skin},
      {idx(J::kHipLeft), idx(J::kHipRight), 0.09, trousers},
      {idx(J::kHipLeft), idx(J::kKneeLeft), 0.075, trousers},
      {idx(J::kKneeLeft), idx(J::kAnkleLeft), 0.055, trousers},
      {idx(J::kAnkleLeft), idx(J::kFootLeft), 0.04, shoes},
      {idx(J::kHipRight), idx(J::kKneeRight), 0.075, trousers},
      {idx(J::kKneeRight), idx(J::kAnkleRight), 0.055, trousers},
      {idx(J::kAnkleRight), idx(J::kFootRight), 0.04, shoes},
  }};
}

ScriptedHuman::Joints ScriptedHuman::body_joints_at(double t) const {
  const double phase = spec_.motion == "still" ? 0.0 : 2.0 * kPi * t / spec_.period;
  const BodyPose p = pose_of(spec_.motion, phase, t, spec_.period);
  Joints j;
  const Eigen::Vector3d hip_center(0.0, 0.0, kHipCenterHeight);
  // The upper body turns about the hip centre by the lean.
  const Eigen::Matrix3d torso = rot_y(p.lean);
  auto upper = [&](const Eigen::Vector3d& rest) { return hip_center + torso * (rest - hip_center); };
  j[idx(J::kHipCenter)] = hip_center;
  j[idx(J::kSpine)] = upper({0.0, 0.0, kSpineHeight});
  j[idx(J::kShoulderCenter)] = upper({0.0, 0.0, kShoulderCenterHeight});
  j[idx(J::kHead)] = upper({0.0, 0.0, kHeadHeight});
  j[idx(J::kShoulderLeft)] = upper({0.0, kShoulderHalfWidth, kShoulderHeight});
  j[idx(J::kShoulderRight)] = upper({0.0, -kShoulderHalfWidth, kShoulderHeight});
  place_arm(j[idx(J::kShoulderLeft)], p.left, 1.0, torso, j[idx(J::kElbowLeft)], j[idx(J::kWristLeft)],
            j[idx(J::kHandLeft)]);
  place_arm(j[idx(J::kShoulderRight)], p.right, -1.0, torso, j[idx(J::kElbowRight)],
            j[idx(J::kWristRight)], j[idx(J::kHandRight)]);
  j[idx(J::kHipLeft)] = {0.0, kHipHalfWidth, kHipHeight};
  j[idx(J::kHipRight)] = {0.0, -kHipHalfWidth, kHipHeight};
  place_leg(j[idx(J::kHipLeft)], p.left_leg, j[idx(J::kKneeLeft)], j[idx(J::kAnkleLeft)],
            j[idx(J::kFootLeft)]);
  place_leg(j[idx(J::kHipRight)], p.right_leg, j[idx(J::kKneeRight)], j[idx(J::kAnkleRight)],
            j[idx(J::kFootRight)]);
  return j;
}

ScriptedHuman::Joints ScriptedHuman::joints_at(double t) const {
  Joints j = body_joints_at(t);
  for (auto& p : j) p = body_in_world_ * p;
  return j;
}

int ScriptedHuman::add_to(RenderList& list) const {
  // Segment lengths do not change with the motion (rigid limbs), so each capsule is tessellated
  // once with the length of the rest pose.
  const Joints rest = body_joints_at(0.0);
  int first = -1;
  for (const Part& part : parts_) {
    Shape shape;
    if (part.from == part.to) {
      shape.kind = ShapeKind::kSphere;
    } else {
      shape.kind = ShapeKind::kCapsule;
      shape.half_length = 0.5 * (rest[part.to] - rest[part.from]).norm();
    }
    shape.radius = part.radius;
    const int index = list.add(shape, Eigen::Isometry3d::Identity(), part.color, 16);
    if (first < 0) first = index;
  }
  update(list, first, 0.0);
  return first;
}

void ScriptedHuman::update(RenderList& list, int first, double t) const {
  const Joints j = joints_at(t);
  for (int k = 0; k < kNumBodyParts; ++k) {
    const Part& part = parts_[k];
    Eigen::Isometry3d pose = Eigen::Isometry3d::Identity();
    pose.translation() = 0.5 * (j[part.from] + j[part.to]);
    if (part.from != part.to) {
      pose.linear() = Eigen::Quaterniond::FromTwoVectors(Eigen::Vector3d::UnitZ(), j[part.to] - j[part.from])
                          .toRotationMatrix();
    }
    list.set_pose(first + k, pose);
  }
}

namespace {
// Projects a world point into the camera; false when it is behind the camera, outside the image
// or outside the depth range.
bool project(const EmulatedCamera& camera, const Eigen::Vector3d& world, int& col, int& row, double& z) {
  const Eigen::Vector3d p = camera.pose().inverse() * world;
  z = p.z();
  if (z < camera.spec().min_range || z > camera.spec().max_range) return false;
  const Intrinsics& k = camera.intrinsics();
  const double u = k.fx * p.x() / z + k.cx, v = k.fy * p.y() / z + k.cy;
  col = static_cast<int>(std::lround(u));
  row = static_cast<int>(std::lround(v));
  return col >= 0 && row >= 0 && col < k.width && row < k.height;
}
}  // namespace

bool ScriptedHuman::fill_skeleton_msg(double t, std::int64_t utime, std::int64_t seq,
                                      const EmulatedCamera& camera,
                                      const Eigen::Isometry3d& frame_in_world, const std::string& frame,
                                      std::mt19937& rng, skeleton_t& msg) const {
  const Joints reported = joints_at(t - spec_.latency);
  const Joints now = joints_at(t);
  int col, row;
  double z;
  if (!project(camera, now[idx(J::kHipCenter)], col, row, z)) return false;

  start_skeleton_msg(utime, seq, frame, msg);
  msg.confidence.resize(kNumSkeletonJoints);
  const Eigen::Isometry3d world_to_frame = frame_in_world.inverse();
  const DepthImage& depth = camera.ideal_depth();
  const bool have_depth = depth.width == camera.intrinsics().width &&
                          depth.height == camera.intrinsics().height && !depth.z.empty();
  NormalSampler normal;
  for (int i = 0; i < kNumSkeletonJoints; ++i) {
    Eigen::Vector3d noise;
    for (int a = 0; a < 3; ++a) noise[a] = spec_.skeleton_noise * normal(rng);
    const Eigen::Vector3d p = world_to_frame * (reported[i] + noise);
    msg.positions[i].assign({p.x(), p.y(), p.z()});
    float confidence = kJointInferred;
    if (project(camera, now[i], col, row, z)) {
      const float surface = have_depth ? depth.at(col, row) : 0.0f;
      const bool hidden = surface > 0.0f && surface < z - 0.2;
      confidence = hidden ? kJointInferred : kJointTracked;
    }
    msg.confidence[i] = confidence;
  }
  return true;
}

void ScriptedHuman::fill_truth_msg(double t, std::int64_t utime, std::int64_t seq,
                                   const Eigen::Isometry3d& frame_in_world, const std::string& frame,
                                   skeleton_t& msg) const {
  const Joints now = joints_at(t);
  start_skeleton_msg(utime, seq, frame, msg);
  msg.confidence.assign(kNumSkeletonJoints, kJointTracked);
  const Eigen::Isometry3d world_to_frame = frame_in_world.inverse();
  for (int i = 0; i < kNumSkeletonJoints; ++i) {
    const Eigen::Vector3d p = world_to_frame * now[i];
    msg.positions[i].assign({p.x(), p.y(), p.z()});
  }
}

bool ScriptedHuman::fill_skeleton_msg(double t, std::int64_t utime, std::int64_t seq,
                                      const EmulatedCamera& camera, std::mt19937& rng,
                                      skeleton_t& msg) const {
  return fill_skeleton_msg(t, utime, seq, camera, camera.pose(), depth_frame_name(camera.spec()), rng, msg);
}

}  // namespace workcell::sim

// The other arm of a two-arm cell as obstacles (other_arm.hpp): its capsules placed by FRAMES in
// this arm's base, grown by its possible motion since its status, and every unusable status refused
// with its reason while the last good capsules stay.
#include <gtest/gtest.h>

#include <cmath>
#include <limits>
#include <string>

#include "other_arm.hpp"
#include "workcell/frame_tree.hpp"
#include "workcell/core/collision.hpp"
#include "workcell/core/kinematics.hpp"

using namespace workcell;
using rt::OtherArm;

namespace {

const core::RobotModel& robot() {
  static const core::RobotModel model = core::load_default_robot_model();
  return model;
}

core::VectorJ home() {
  core::VectorJ q(6);
  q << 0.0, 0.0, 0.0, 0.0, -1.5707963, 0.0;
  return q;
}

frame_transform_t edge(const std::string& parent, const std::string& child, double y) {
  frame_transform_t f{};
  f.parent = parent;
  f.child = child;
  Eigen::Isometry3d T = Eigen::Isometry3d::Identity();
  T.translation() = Eigen::Vector3d(0.0, y, 0.0);
  pose_to_message(T, 0, f.pose);
  return f;
}

// The dual_arm scene's bases: left at y = +0.45, right at y = -0.45 in the world.
frame_list_t cell_frames() {
  frame_list_t list{};
  list.frames = {edge("world", "left_base_link", 0.45), edge("world", "right_base_link", -0.45)};
  list.num_frames = 2;
  return list;
}

controller_status_t status(int64_t utime, const core::VectorJ& q, double joint_speed = 0.0) {
  controller_status_t s{};
  s.utime = utime;
  s.num_joints = 6;
  s.joint_position.assign(q.data(), q.data() + 6);
  s.joint_velocity.assign(6, joint_speed);
  s.joint_reference = s.joint_position;
  s.joint_torque.assign(6, 0.0);
  return s;
}

OtherArm left_watching_right() { return OtherArm(robot(), "left_base_link", "right_base_link", "RIGHT_CONTROLLER_STATUS"); }

}  // namespace

TEST(OtherArm, PlacesTheOtherArmsCapsulesInThisBaseFrame) {
  OtherArm other = left_watching_right();
  std::string why;
  ASSERT_TRUE(other.set_frames(cell_frames(), why)) << why;
  ASSERT_TRUE(other.update(status(1000000, home()), 1000000, why)) << why;
  ASSERT_EQ(other.capsules().size(), robot().collision.size());
  // Each capsule is the right arm's own capsule at the same joints, moved 0.9 m along -y.
  core::RobotData data(robot());
  core::forward_kinematics(robot(), data, home());
  for (std::size_t k = 0; k < robot().collision.size(); ++k) {
    const core::Capsule& c = robot().collision[k];
    const Eigen::Vector3d mid = 0.5 * (data.link_rotation[c.link] * (c.a + c.b)) + data.link_position[c.link];
    const core::Obstacle& o = other.capsules()[k];
    EXPECT_NEAR((o.pose.translation() - (mid + Eigen::Vector3d(0, -0.9, 0))).norm(), 0.0, 1e-9) << c.name;
    EXPECT_NEAR(o.radius, c.radius, 1e-12) << "at rest the capsules are not grown";
  }
  // The world of an OBSTACLES list is 0.45 m along -y in the left base.
  EXPECT_NEAR((other.world_in_own().translation() - Eigen::Vector3d(0, -0.45, 0)).norm(), 0.0, 1e-12);
}

TEST(OtherArm, GrowsTheCapsulesByTheMotionPossibleSinceTheStatus) {
  OtherArm other = left_watching_right();
  std::string why;
  ASSERT_TRUE(other.set_frames(cell_frames(), why)) << why;
  // 0.5 rad/s on every joint, a status 30 ms old: 6 x 0.5 x 1 m x (0.03 + 0.02 s) = 0.15 m.
  ASSERT_TRUE(other.update(status(1000000, home(), 0.5), 1030000, why)) << why;
  EXPECT_NEAR(other.growth(), 6 * 0.5 * OtherArm::kLeverArm * (0.03 + OtherArm::kLookAhead), 1e-12);
  EXPECT_NEAR(other.capsules()[0].radius, robot().collision[0].radius + other.growth(), 1e-12);
}

TEST(OtherArm, RefusesUnusableStatusesAndKeepsTheLastGoodCapsules) {
  OtherArm other = left_watching_right();
  std::string why;
  EXPECT_FALSE(other.update(status(1000000, home()), 1000000, why));
  EXPECT_NE(why.find("before FRAMES"), std::string::npos) << why;
  frame_list_t missing = cell_frames();
  missing.frames.pop_back();
  missing.num_frames = 1;
  EXPECT_FALSE(other.set_frames(missing, why));
  EXPECT_NE(why.find("right_base_link"), std::string::npos) << why;
  ASSERT_TRUE(other.set_frames(cell_frames(), why)) << why;
  ASSERT_TRUE(other.update(status(1000000, home()), 1000000, why)) << why;
  const Eigen::Vector3d before = other.capsules()[3].pose.translation();

  core::VectorJ nan = home();
  nan[2] = std::numeric_limits<double>::quiet_NaN();
  EXPECT_FALSE(other.update(status(1010000, nan), 1010000, why));
  EXPECT_NE(why.find("non-finite joint 3"), std::string::npos) << why;
  controller_status_t short_status = status(1020000, home());
  short_status.num_joints = 5;
  EXPECT_FALSE(other.update(short_status, 1020000, why));
  EXPECT_NE(why.find("5 joints"), std::string::npos) << why;
  EXPECT_FALSE(other.update(status(1000000, home()), 1030000, why)) << "a replayed status";
  EXPECT_NE(why.find("not newer"), std::string::npos) << why;
  EXPECT_FALSE(other.update(status(5000000, home()), 1040000, why)) << "a status from the future";
  EXPECT_NE(why.find("ahead"), std::string::npos) << why;
  EXPECT_EQ(other.status_utime(), 1000000);
  EXPECT_NEAR((other.capsules()[3].pose.translation() - before).norm(), 0.0, 1e-15);
  // A good one after all that is taken (the future one did not move the clock on).
  EXPECT_TRUE(other.update(status(1050000, home()), 1050000, why)) << why;
}

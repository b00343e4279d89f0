// Round trip of every workcell LCM type through its generated C++ code: encode/decode gives the
// same values, a truncated buffer or a buffer of another type is refused with a negative return,
// and messages survive a publish/subscribe through the in-process memq:// provider.

#include <gtest/gtest.h>

#include <lcm/lcm-cpp.hpp>

#include <cstdint>
#include <cstring>
#include <string>
#include <vector>

#include "workcell/controller_command_t.hpp"
#include "workcell/controller_status_t.hpp"
#include "workcell/depth_image_t.hpp"
#include "workcell/dsa_command_t.hpp"
#include "workcell/dsa_status_t.hpp"
#include "workcell/frame_list_t.hpp"
#include "workcell/frame_transform_t.hpp"
#include "workcell/grasp_candidate_list_t.hpp"
#include "workcell/grasp_candidate_t.hpp"
#include "workcell/gripper_command_t.hpp"
#include "workcell/gripper_status_t.hpp"
#include "workcell/image_t.hpp"
#include "workcell/joint_trajectory_t.hpp"
#include "workcell/obstacle_list_t.hpp"
#include "workcell/obstacle_t.hpp"
#include "workcell/plan_request_t.hpp"
#include "workcell/plan_result_t.hpp"
#include "workcell/point_cloud_t.hpp"
#include "workcell/pose_t.hpp"
#include "workcell/skeleton_t.hpp"
#include "workcell/sim_truth_t.hpp"
#include "workcell/skill_model_t.hpp"
#include "workcell/truth_body_t.hpp"
#include "workcell/wrench_t.hpp"

namespace {

using namespace workcell;

// ---- samples: every field set, nothing left at zero that could hide a dropped field -----------

const char* const kJointNames[6] = {"joint_1", "joint_2", "joint_3", "joint_4", "joint_5", "joint_6"};

pose_t MakePose(double k) {
  pose_t m{};
  m.utime = 1000 + static_cast<int64_t>(k);
  m.position[0] = 0.4 + k;
  m.position[1] = -0.1 * k;
  m.position[2] = 0.3;
  m.orientation[0] = 0.5;
  m.orientation[1] = -0.5;
  m.orientation[2] = 0.5 * k;
  m.orientation[3] = -0.5;
  return m;
}

joint_trajectory_t MakeTrajectory(int knots) {
  joint_trajectory_t m{};
  m.utime = 1700000000000000;
  m.num_joints = 6;
  m.num_knots = knots;
  m.joint_names.assign(kJointNames, kJointNames + 6);
  for (int k = 0; k < knots; ++k) {
    m.time_from_start.push_back(0.01 * k);
    std::vector<double> q, qd, qdd;
    for (int j = 0; j < 6; ++j) {
      q.push_back(0.1 * j + 0.001 * k);
      qd.push_back(-0.2 * j + k);
      qdd.push_back(3.0 * j - k);
    }
    m.positions.push_back(q);
    m.velocities.push_back(qd);
    m.accelerations.push_back(qdd);
  }
  return m;
}

std::vector<uint8_t> Bytes(int n, int salt) {
  std::vector<uint8_t> v(n);
  for (int i = 0; i < n; ++i) v[i] = static_cast<uint8_t>(i * 7 + salt);
  return v;
}

template <typename T> T Make();

template <> pose_t Make<pose_t>() { return MakePose(2.0); }

template <> joint_trajectory_t Make<joint_trajectory_t>() { return MakeTrajectory(4); }

template <> dsa_command_t Make<dsa_command_t>() {
  dsa_command_t m{};
  m.utime = 42;
  m.seq = 1001;
  m.status_seq = 1000;
  m.session = (int64_t{1} << 62) + 7;
  m.num_axes = 6;
  m.mode = dsa_command_t::MODE_CURRENT;
  for (int i = 0; i < 6; ++i) {
    m.motor_torque.push_back(0.25 * i - 0.5);
    m.motor_current.push_back(-1.5 * i);
    m.brake_release.push_back(i % 2 == 0);
    m.motor_position_reference.push_back(40.0 * i - 2.5);
  }
  m.servo_on = true;
  m.alarm_reset = true;
  m.mac_length = 32;
  for (int i = 0; i < 32; ++i) m.mac.push_back(static_cast<uint8_t>(7 * i + 1));
  return m;
}

template <> dsa_status_t Make<dsa_status_t>() {
  dsa_status_t m{};
  m.utime = 43;
  m.seq = 1000;
  m.num_axes = 6;
  for (int i = 0; i < 6; ++i) {
    m.motor_position.push_back(12.5 * i - 3.0);
    m.motor_position_counts.push_back((int64_t{1} << 33) + i);  // needs all 64 bits
    m.motor_velocity.push_back(-100.0 + i);
    m.motor_torque_applied.push_back(0.75 * i);
    m.brake_released.push_back(i != 2);
  }
  m.servo_state = dsa_status_t::SERVO_ALARM;
  m.alarm = dsa_status_t::ALARM_TORQUE_CLIPPED | dsa_status_t::ALARM_WATCHDOG;
  m.alarm_text = "axis 3 torque clipped to 2.4 N·m";
  m.boot_id = -(int64_t{1} << 40) - 3;
  m.armed_session = (int64_t{1} << 62) + 7;
  m.foreign_commands = 17;
  m.refused_commands = 4;
  m.missed_commands = 2;
  return m;
}

template <> wrench_t Make<wrench_t>() {
  wrench_t m{};
  m.utime = 44;
  m.seq = 7;
  m.frame = "ft_sensor";
  for (int i = 0; i < 3; ++i) {
    m.force[i] = 10.0 * i - 145.0;
    m.torque[i] = 0.5 * i - 5.0;
  }
  for (int i = 0; i < 6; ++i) m.saturated[i] = (i == 0 || i == 5);
  return m;
}

template <> gripper_command_t Make<gripper_command_t>() {
  gripper_command_t m{};
  m.utime = 45;
  m.seq = 3;
  m.action = gripper_command_t::ACTION_EXECUTE;
  m.mode = 63;
  m.width = 0.048;
  m.speed = 0.05;
  m.force = 28.0;
  return m;
}

template <> gripper_status_t Make<gripper_status_t>() {
  gripper_status_t m{};
  m.utime = 46;
  m.seq = 9;
  m.command_seq = 3;
  m.mode = 17;
  m.width = 0.021;
  m.force = 11.5;
  m.homed = true;
  m.moving = false;
  m.grasped = true;
  m.alarm = gripper_status_t::ALARM_NO_OBJECT;
  m.alarm_text = "no object";
  return m;
}

template <> controller_command_t Make<controller_command_t>() {
  controller_command_t m{};
  m.utime = 47;
  m.seq = 12;
  m.session = (int64_t{1} << 61) + 5;
  m.mode = controller_command_t::MODE_HYBRID_FORCE;
  m.speed_scale = 0.25;
  m.num_joints = 6;
  for (int j = 0; j < 6; ++j) m.joint_target.push_back(0.3 * j - 1.0);
  m.trajectory = MakeTrajectory(3);
  m.num_path_points = 2;
  m.path = {MakePose(0.0), MakePose(1.0)};
  m.path_time = {0.5, 1.25};
  for (int i = 0; i < 6; ++i) {
    m.twist[i] = 0.01 * (i + 1);
    m.force_reference[i] = i == 2 ? -15.0 : 0.0;
    m.force_axes[i] = (i == 2);
  }
  m.mac_length = 3;
  m.mac = {1, 2, 255};
  return m;
}

template <> controller_status_t Make<controller_status_t>() {
  controller_status_t m{};
  m.utime = 48;
  m.seq = 5000;
  m.command_seq = 12;
  m.mode = controller_command_t::MODE_JOINT_TRAJECTORY;
  m.state = controller_status_t::STATE_MOVING;
  m.num_joints = 6;
  for (int j = 0; j < 6; ++j) {
    m.joint_position.push_back(0.1 * j);
    m.joint_velocity.push_back(-0.2 * j);
    m.joint_torque.push_back(5.0 * j + 1.0);
    m.joint_reference.push_back(0.1 * j + 0.01);
  }
  m.tcp_pose = MakePose(3.0);
  m.clearance = 0.12;
  m.filter_active = true;
  m.velocity_difference = 0.03;
  m.rejection = "joint_target has a non-finite entry";
  m.rejected_seq = 11;
  m.cycle_time_p50_us = 20.0;
  m.cycle_time_p99_us = 41.0;
  m.latency_p50_us = 30.0;
  m.latency_p99_us = 60.0;
  m.latency_max_us = 250.0;
  m.safety_limits = controller_status_t::LIMIT_TCP_SPEED | controller_status_t::LIMIT_CLEARANCE;
  m.safety_text = "tcp speed clamped to 0.25 m/s";
  m.cycle_time_mean_us = 85.5;
  m.cycle_time_max_us = 412.0;
  m.overruns = 2;
  m.cycles = 5001;
  m.session = (int64_t{1} << 61) + 5;
  m.stale_dsa_status = 3;
  m.undecodable_packets = 1;
  m.refused_commands = 6;
  return m;
}

template <> image_t Make<image_t>() {
  image_t m{};
  m.utime = 49;
  m.seq = 30;
  m.frame = "kinect_rgb_optical";
  m.width = 4;
  m.height = 3;
  m.encoding = "rgb8";
  m.row_stride = 12;
  m.fx = 1050.0;
  m.fy = 1051.5;
  m.cx = 639.5;
  m.cy = 479.5;
  m.data = Bytes(36, 1);
  m.size = static_cast<int32_t>(m.data.size());
  return m;
}

template <> depth_image_t Make<depth_image_t>() {
  depth_image_t m{};
  m.utime = 50;
  m.seq = 31;
  m.frame = "kinect_depth_optical";
  m.width = 3;
  m.height = 2;
  m.row_stride = 6;
  m.fx = 580.0;
  m.fy = 581.0;
  m.cx = 319.5;
  m.cy = 239.5;
  m.encoding = "mono16";
  // 1234 mm, 65535 mm (top of the unsigned range), 0 (no reading), then three more.
  const uint16_t depth_mm[6] = {1234, 65535, 0, 800, 801, 4000};
  for (uint16_t d : depth_mm) {
    m.data.push_back(static_cast<uint8_t>(d & 0xff));
    m.data.push_back(static_cast<uint8_t>(d >> 8));
  }
  m.size = static_cast<int32_t>(m.data.size());
  return m;
}

template <> point_cloud_t Make<point_cloud_t>() {
  point_cloud_t m{};
  m.utime = 51;
  m.seq = 32;
  m.frame = "base_link";
  m.num_points = 5;
  m.num_colors = 5;
  for (int i = 0; i < 5; ++i) {
    m.xyz.push_back({0.1f * i, -0.2f * i, 1.5f + i});
    m.rgb.push_back({static_cast<uint8_t>(250 - i), static_cast<uint8_t>(i), 128});
  }
  return m;
}

template <> skeleton_t Make<skeleton_t>() {
  skeleton_t m{};
  m.utime = 52;
  m.seq = 33;
  m.frame = "base_link";
  m.body_id = 4;
  m.num_joints = 3;
  m.joint_names = {"head", "shoulder_left", "hand_right"};
  m.positions = {{0.0, 0.1, 1.7}, {-0.2, 0.1, 1.4}, {0.5, -0.3, 1.0}};
  m.confidence = {1.0f, 0.5f, 0.0f};
  return m;
}

template <> obstacle_t Make<obstacle_t>() {
  obstacle_t m{};
  m.utime = 53;
  m.id = "human_forearm_left";
  m.shape = obstacle_t::SHAPE_CAPSULE;
  m.pose = MakePose(4.0);
  m.radius = 0.05;
  m.half_length = 0.14;
  m.half_extents[0] = 0.1;
  m.half_extents[1] = 0.2;
  m.half_extents[2] = 0.3;
  return m;
}

template <> obstacle_list_t Make<obstacle_list_t>() {
  obstacle_list_t m{};
  m.utime = 54;
  m.seq = 34;
  m.frame = "base_link";
  obstacle_t table = Make<obstacle_t>();
  table.id = "table";
  table.shape = obstacle_t::SHAPE_PLANE;
  m.obstacles = {Make<obstacle_t>(), table};
  m.num_obstacles = 2;
  return m;
}

template <> plan_request_t Make<plan_request_t>() {
  plan_request_t m{};
  m.utime = 55;
  m.seq = 77;
  m.num_joints = 6;
  for (int j = 0; j < 6; ++j) {
    m.start_position.push_back(0.1 * j);
    m.start_velocity.push_back(0.01 * j);
    m.goal_position.push_back(-0.1 * j);
  }
  m.goal_type = plan_request_t::GOAL_POSE;
  m.goal_pose = MakePose(5.0);
  m.num_waypoints = 2;
  m.waypoints = {{1, 2, 3, 4, 5, 6}, {-1, -2, -3, -4, -5, -6}};
  m.planner = "cfs";
  m.horizon_steps = 50;
  m.duration = 2.5;
  m.d_min = 0.05;
  m.time_limit = 0.2;
  m.max_iterations = 30;
  return m;
}

template <> plan_result_t Make<plan_result_t>() {
  plan_result_t m{};
  m.utime = 56;
  m.seq = 8;
  m.request_seq = 77;
  m.status = plan_result_t::STATUS_NOT_CONVERGED;
  m.message = "30 iterations";
  m.trajectory = MakeTrajectory(5);
  m.planning_time = 0.12;
  m.iterations = 30;
  m.min_distance = 0.049;
  return m;
}

template <> grasp_candidate_t Make<grasp_candidate_t>() {
  grasp_candidate_t m{};
  m.utime = 57;
  m.pose = MakePose(6.0);
  m.width = 0.04;
  m.category = "mug";
  m.quality = 0.8;
  m.score = 0.65;
  return m;
}

template <> grasp_candidate_list_t Make<grasp_candidate_list_t>() {
  grasp_candidate_list_t m{};
  m.utime = 58;
  m.seq = 35;
  m.cloud_seq = 32;
  m.frame = "base_link";
  grasp_candidate_t second = Make<grasp_candidate_t>();
  second.score = 0.3;
  m.candidates = {Make<grasp_candidate_t>(), second};
  m.num_candidates = 2;
  return m;
}

template <> skill_model_t Make<skill_model_t>() {
  skill_model_t m{};
  m.utime = 59;
  m.seq = 2;
  m.name = "peg_in_hole";
  m.frame = "base_link";
  m.num_components = 2;
  m.input_dim = 1;
  m.output_dim = 2;
  m.dim = 3;
  m.variable_names = {"t", "x", "z"};
  m.weights = {0.3, 0.7};
  for (int k = 0; k < 2; ++k) {
    m.means.push_back({1.0 * k, 0.5 + k, -0.25 * k});
    std::vector<std::vector<double>> cov(3, std::vector<double>(3));
    for (int r = 0; r < 3; ++r)
      for (int c = 0; c < 3; ++c) cov[r][c] = (r == c ? 1.0 + k : 0.1 * (r + c + k));
    m.covariances.push_back(cov);
  }
  return m;
}

template <> frame_transform_t Make<frame_transform_t>() {
  frame_transform_t m{};
  m.utime = 7;
  m.parent = "world";
  m.child = "kinect_depth_optical";
  m.pose = MakePose(3.0);
  return m;
}

template <> frame_list_t Make<frame_list_t>() {
  frame_list_t m{};
  m.utime = 1000;
  m.seq = 3;
  m.source = "sim_bridge:test";
  frame_transform_t base = Make<frame_transform_t>();
  base.child = "base_link";
  m.frames = {base, Make<frame_transform_t>()};
  m.num_frames = 2;
  return m;
}

template <> truth_body_t Make<truth_body_t>() {
  truth_body_t m{};
  m.utime = 9;
  m.name = "hole_base";
  m.movable = true;
  m.pose = MakePose(4.0);
  return m;
}

template <> sim_truth_t Make<sim_truth_t>() {
  sim_truth_t m{};
  m.utime = 100000;
  m.seq = 1;
  m.scene = "peg_hole";
  m.frame = "world";
  m.bodies = {Make<truth_body_t>(), Make<truth_body_t>()};
  m.bodies[1].name = "table";
  m.num_bodies = 2;
  m.has_peg_hole = true;
  m.hole_pose = MakePose(5.0);
  m.hole_diameter = 0.025885;
  m.hole_depth = 0.035;
  m.peg_diameter = 0.025385;
  m.peg_length = 0.08;
  m.peg_tip_in_tool[2] = 0.065;
  return m;
}

template <typename T> std::vector<uint8_t> Encode(const T& m) {
  std::vector<uint8_t> buf(static_cast<size_t>(m.getEncodedSize()));
  const int n = m.encode(buf.data(), 0, static_cast<int>(buf.size()));
  EXPECT_EQ(n, static_cast<int>(buf.size()));
  return buf;
}

using AllTypes = ::testing::Types<pose_t, joint_trajectory_t, dsa_command_t, dsa_status_t, wrench_t,
                                  gripper_command_t, gripper_status_t, controller_command_t,
                                  controller_status_t, image_t, depth_image_t, point_cloud_t,
                                  skeleton_t, obstacle_t, obstacle_list_t, plan_request_t,
                                  plan_result_t, grasp_candidate_t, grasp_candidate_list_t,
                                  skill_model_t, frame_transform_t, frame_list_t, truth_body_t, sim_truth_t>;

class TypeNames {
 public:
  template <typename T> static std::string GetName(int) { return T::getTypeName(); }
};

template <typename T> class EveryType : public ::testing::Test {};
TYPED_TEST_SUITE(EveryType, AllTypes, TypeNames);

// ---- every type -------------------------------------------------------------------------------

TYPED_TEST(EveryType, EncodeDecodeGivesEqualValues) {
  const TypeParam original = Make<TypeParam>();
  const std::vector<uint8_t> bytes = Encode(original);
  // The sample must differ from an all-zero message, or a decoder that drops fields would pass.
  ASSERT_NE(bytes, Encode(TypeParam{}));

  TypeParam decoded{};
  ASSERT_EQ(decoded.decode(bytes.data(), 0, static_cast<int>(bytes.size())),
            static_cast<int>(bytes.size()));
  // The encoding is a complete, unambiguous image of the values: equal bytes = equal values.
  EXPECT_EQ(Encode(decoded), bytes);
  EXPECT_EQ(decoded.utime, original.utime);
}

TYPED_TEST(EveryType, EveryTruncationIsRefused) {
  const std::vector<uint8_t> bytes = Encode(Make<TypeParam>());
  for (size_t len = 0; len < bytes.size(); ++len) {
    // A copy of exactly `len` bytes, so that reading past it is a real out-of-bounds access.
    std::vector<uint8_t> cut(bytes.begin(), bytes.begin() + static_cast<std::ptrdiff_t>(len));
    TypeParam decoded{};
    EXPECT_LT(decoded.decode(cut.data(), 0, static_cast<int>(len)), 0) << "length " << len;
  }
}

TYPED_TEST(EveryType, AHostileCountAnywhereIsRefusedOrHarmless) {
  // Any four bytes of the payload overwritten with a count no packet can hold (2^28, INT_MAX) or a
  // negative one: where they land on an array count the packet is refused before anything is
  // sized from it; elsewhere they are just other values. Either way the decoder stays inside the
  // packet (a copy of exactly its length) — lcm-gen's own decoders read far beyond it.
  const std::vector<uint8_t> bytes = Encode(Make<TypeParam>());
  for (const uint32_t count : {0x10000000u, 0x7fffffffu, 0xffffffffu, 0x80000000u}) {
    for (size_t at = 8; at + 4 <= bytes.size(); ++at) {
      std::vector<uint8_t> hostile(bytes);
      for (int b = 0; b < 4; ++b) hostile[at + b] = static_cast<uint8_t>(count >> (24 - 8 * b));
      TypeParam decoded{};
      const int n = decoded.decode(hostile.data(), 0, static_cast<int>(hostile.size()));
      // A decoded message may end before the packet (a string made shorter); never beyond it.
      EXPECT_TRUE(n < 0 || (n > 0 && n <= static_cast<int>(hostile.size()))) << "byte " << at << ": " << n;
    }
  }
}

TEST(HostileCounts, ADsaCommandClaimingTwoHundredMillionAxesIsRefused) {
  // 2^28 doubles: their byte count overflows lcm-gen's int and passed its length check.
  std::vector<uint8_t> bytes = Encode(Make<dsa_command_t>());
  const size_t num_axes_at = 8 + 4 * 8;  // after the fingerprint, utime, seq, status_seq and session
  bytes[num_axes_at] = 0x10;
  bytes[num_axes_at + 1] = bytes[num_axes_at + 2] = bytes[num_axes_at + 3] = 0;
  dsa_command_t decoded{};
  EXPECT_EQ(decoded.decode(bytes.data(), 0, static_cast<int>(bytes.size())), -1);
  EXPECT_LT(decoded.motor_torque.size(), 1000u);  // refused before it was sized from the count
}

TYPED_TEST(EveryType, BufferOfAnotherTypeIsRefused) {
  // Payloads of two other types; whichever TypeParam is, at least one of them is foreign.
  const std::vector<std::vector<uint8_t>> foreign = {Encode(Make<wrench_t>()),
                                                     Encode(Make<skill_model_t>())};
  int tried = 0;
  for (const auto& bytes : foreign) {
    if (std::memcmp(bytes.data(), Encode(Make<TypeParam>()).data(), 8) == 0) continue;
    TypeParam decoded{};
    EXPECT_LT(decoded.decode(bytes.data(), 0, static_cast<int>(bytes.size())), 0);
    ++tried;
  }
  EXPECT_GE(tried, 1);
}

TYPED_TEST(EveryType, FingerprintIsUniqueAmongTypes) {
  const int64_t mine = TypeParam::getHash();
  const int64_t all[] = {pose_t::getHash(), joint_trajectory_t::getHash(), dsa_command_t::getHash(),
                         dsa_status_t::getHash(), wrench_t::getHash(), gripper_command_t::getHash(),
                         gripper_status_t::getHash(), controller_command_t::getHash(),
                         controller_status_t::getHash(), image_t::getHash(),
                         depth_image_t::getHash(), point_cloud_t::getHash(), skeleton_t::getHash(),
                         obstacle_t::getHash(), obstacle_list_t::getHash(),
                         plan_request_t::getHash(), plan_result_t::getHash(),
                         grasp_candidate_t::getHash(), grasp_candidate_list_t::getHash(),
                         skill_model_t::getHash(), frame_transform_t::getHash(), frame_list_t::getHash(),
                         truth_body_t::getHash(), sim_truth_t::getHash()};
  int same = 0;
  for (int64_t h : all) same += (h == mine);
  EXPECT_EQ(same, 1);
}

TYPED_TEST(EveryType, PublishSubscribeThroughMemq) {
  lcm::LCM bus("memq://");
  ASSERT_TRUE(bus.good());
  const std::string channel = std::string("TEST_") + TypeParam::getTypeName();
  const TypeParam original = Make<TypeParam>();

  int received = 0;
  std::vector<uint8_t> got;
  lcm::LCM::HandlerFunction<TypeParam> on_message =
      [&](const lcm::ReceiveBuffer*, const std::string& ch, const TypeParam* msg) {
        EXPECT_EQ(ch, channel);
        got = Encode(*msg);
        ++received;
      };
  ASSERT_NE(bus.subscribe(channel, on_message), nullptr);

  ASSERT_EQ(bus.publish(channel, &original), 0);
  EXPECT_EQ(bus.handleTimeout(1000), 1);
  EXPECT_EQ(received, 1);
  EXPECT_EQ(got, Encode(original));
}

// ---- specific conventions ---------------------------------------------------------------------

TEST(TypedSubscription, ForeignMessageOnTheChannelIsNotDelivered) {
  lcm::LCM bus("memq://");
  ASSERT_TRUE(bus.good());
  int received = 0;
  lcm::LCM::HandlerFunction<dsa_status_t> on_status =
      [&](const lcm::ReceiveBuffer*, const std::string&, const dsa_status_t*) { ++received; };
  bus.subscribe("DSA_STATUS", on_status);

  const dsa_command_t wrong = Make<dsa_command_t>();
  bus.publish("DSA_STATUS", &wrong);
  bus.handleTimeout(1000);
  EXPECT_EQ(received, 0);

  const dsa_status_t right = Make<dsa_status_t>();
  bus.publish("DSA_STATUS", &right);
  bus.handleTimeout(1000);
  EXPECT_EQ(received, 1);
}

TEST(DepthImage, UnsignedLittleEndianMillimetresSurviveTheRoundTrip) {
  const std::vector<uint8_t> bytes = Encode(Make<depth_image_t>());
  depth_image_t m{};
  ASSERT_GT(m.decode(bytes.data(), 0, static_cast<int>(bytes.size())), 0);
  ASSERT_EQ(m.size, 2 * m.width * m.height);
  auto depth_mm = [&](int row, int col) {
    const size_t i = static_cast<size_t>(row * m.row_stride + 2 * col);
    return static_cast<uint16_t>(m.data[i] | (m.data[i + 1] << 8));
  };
  EXPECT_EQ(depth_mm(0, 0), 1234);
  EXPECT_EQ(depth_mm(0, 1), 65535);  // above INT16_MAX: the bytes are unsigned
  EXPECT_EQ(depth_mm(0, 2), 0);
  EXPECT_EQ(depth_mm(1, 2), 4000);
}

TEST(NestedTypes, TrajectoryInsideACommandKeepsItsShape) {
  const controller_command_t original = Make<controller_command_t>();
  const std::vector<uint8_t> bytes = Encode(original);
  controller_command_t m{};
  ASSERT_EQ(m.decode(bytes.data(), 0, static_cast<int>(bytes.size())),
            static_cast<int>(bytes.size()));
  ASSERT_EQ(m.trajectory.num_knots, 3);
  ASSERT_EQ(m.trajectory.positions.size(), 3u);
  ASSERT_EQ(m.trajectory.positions[2].size(), 6u);
  EXPECT_DOUBLE_EQ(m.trajectory.positions[2][5], original.trajectory.positions[2][5]);
  EXPECT_EQ(m.trajectory.joint_names[5], "joint_6");
  ASSERT_EQ(m.path.size(), 2u);
  EXPECT_DOUBLE_EQ(m.path[1].orientation[2], 0.5);
  EXPECT_TRUE(m.force_axes[2]);
  EXPECT_FALSE(m.force_axes[0]);
}

}  // namespace

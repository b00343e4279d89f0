// Tests of the segmentation pipeline on synthetic clouds (a table plane and boxes on it), of the
// DBSCAN semantics, the bad-input statuses, the id tracker and the calibration files.
#include <gtest/gtest.h>

#include <cmath>
#include <cstdio>
#include <fstream>
#include <limits>
#include <random>
#include <set>
#include <tuple>

#include "calibration.hpp"
#include "workcell/frame_tree.hpp"
#include "segmentation.hpp"

using namespace workcell::perception;
using workcell::frame_list_t;
using workcell::frame_transform_t;
using workcell::pose_to_message;

namespace {

const Eigen::Vector3f kCamera(0.4f, -0.3f, 1.0f);  // above the table, off to one side

// The table top z = 0 over [-0.3, 0.3]^2, every 2 mm, with a little depth noise.
Points table(std::mt19937& rng) {
  std::normal_distribution<float> noise(0.0f, 0.0005f);
  Points out;
  for (float x = -0.3f; x <= 0.3f; x += 0.002f) {
    for (float y = -0.3f; y <= 0.3f; y += 0.002f) out.emplace_back(x, y, noise(rng));
  }
  return out;
}

// The top and four sides of a box standing on the table, every 2 mm (its bottom is hidden).
Points box(const Eigen::Vector3f& centre, const Eigen::Vector3f& size) {
  Points out;
  const Eigen::Vector3f lo = centre - size / 2, hi = centre + size / 2;
  const float step = 0.002f;
  for (float x = lo.x(); x <= hi.x() + 1e-6f; x += step) {
    for (float y = lo.y(); y <= hi.y() + 1e-6f; y += step) out.emplace_back(x, y, hi.z());
    for (float z = lo.z(); z <= hi.z() + 1e-6f; z += step) {
      out.emplace_back(x, lo.y(), z);
      out.emplace_back(x, hi.y(), z);
    }
  }
  for (float y = lo.y(); y <= hi.y() + 1e-6f; y += step) {
    for (float z = lo.z(); z <= hi.z() + 1e-6f; z += step) {
      out.emplace_back(lo.x(), y, z);
      out.emplace_back(hi.x(), y, z);
    }
  }
  return out;
}

Points join(std::initializer_list<Points> parts) {
  Points out;
  for (const auto& p : parts) out.insert(out.end(), p.begin(), p.end());
  return out;
}

// The mean of the points the background test keeps: what the object's centroid should be.
Eigen::Vector3f mean_above(const Points& points, float z_min) {
  Eigen::Vector3d sum = Eigen::Vector3d::Zero();
  int n = 0;
  for (const auto& p : points) {
    if (p.z() > z_min) sum += p.cast<double>(), ++n;
  }
  return (sum / n).cast<float>();
}

struct Fixture : ::testing::Test {
  std::mt19937 rng{7};
  Points plane = table(rng);
  BackgroundModel background{0.005f};
  // Off the 5 mm grid, so that no face lies on a voxel boundary (where float rounding decides).
  const Eigen::Vector3f centre_a{0.1013f, 0.1027f, 0.0307f}, size_a{0.04f, 0.04f, 0.06f};
  const Eigen::Vector3f centre_b{-0.1189f, -0.0486f, 0.0206f}, size_b{0.06f, 0.03f, 0.04f};
  Points box_a = box(centre_a, size_a), box_b = box(centre_b, size_b);
  void SetUp() override { background.add(plane); }
};

}  // namespace

TEST_F(Fixture, PlaneAndTwoBoxesGiveTwoClustersAtTheirCentroids) {
  std::mt19937 live_rng{8};  // a new frame of the table: other noise than the snapshot's
  const Points cloud = join({table(live_rng), box_a, box_b});
  const SegmentationResult r = Segmenter({}, kCamera).segment(cloud, background);
  ASSERT_EQ(r.status, Status::kOk);
  ASSERT_EQ(r.objects.size(), 2u);
  // Largest first: box a (4 x 4 x 6 cm) has more surface than box b (6 x 3 x 4 cm).
  const Eigen::Vector3f expect_a = mean_above(box_a, 0.005f), expect_b = mean_above(box_b, 0.005f);
  EXPECT_LT((r.objects[0].centroid - expect_a).norm(), 0.002f) << r.objects[0].centroid.transpose();
  EXPECT_LT((r.objects[1].centroid - expect_b).norm(), 0.002f) << r.objects[1].centroid.transpose();
  // The extent is the box's, less the bottom 5 mm that lies within the background distance.
  EXPECT_NEAR(r.objects[0].extent.x(), size_a.x(), 0.006f);
  EXPECT_NEAR(r.objects[0].extent.y(), size_a.y(), 0.006f);
  EXPECT_NEAR(r.objects[0].extent.z(), size_a.z() - 0.005f, 0.006f);
  for (const auto& o : r.objects) {
    ASSERT_EQ(o.normals.size(), o.points.size());
    for (std::size_t i = 0; i < o.points.size(); ++i) {
      EXPECT_NEAR(o.normals[i].norm(), 1.0f, 1e-4f);
      EXPECT_GE(o.normals[i].dot(kCamera - o.points[i]), 0.0f) << "a normal points away from the camera";
    }
  }
  // Points of the top face farther than normal_radius (15 mm) from its edges have normals along +z.
  int top = 0;
  for (std::size_t i = 0; i < r.objects[0].points.size(); ++i) {
    const Eigen::Vector3f& p = r.objects[0].points[i];
    if (p.z() > 0.059f && (p.head<2>() - centre_a.head<2>()).cwiseAbs().maxCoeff() < 0.0045f) {
      EXPECT_GT(r.objects[0].normals[i].z(), 0.999f);
      ++top;
    }
  }
  EXPECT_GE(top, 2);
  EXPECT_GT(r.stats.background, static_cast<int>(plane.size() * 9 / 10));
  EXPECT_EQ(r.stats.clusters_too_large, 0);
}

TEST_F(Fixture, BackgroundRemovalRemovesTheSnapshot) {
  std::mt19937 live_rng{9};
  const Points again = table(live_rng);
  const SegmentationResult r = Segmenter({}, kCamera).segment(again, background);
  EXPECT_EQ(r.status, Status::kOk);
  EXPECT_TRUE(r.objects.empty());
  EXPECT_EQ(r.stats.background, static_cast<int>(again.size()));
  EXPECT_EQ(r.stats.foreground, 0);
  // The test is the distance: 4 mm above the snapshot is background, 6 mm is not.
  EXPECT_TRUE(background.contains({0.01f, 0.02f, 0.004f}));
  EXPECT_FALSE(background.contains({0.01f, 0.02f, 0.0065f}));
  EXPECT_FALSE(background.contains({0.5f, 0.5f, 0.0f}));  // beyond the table's edge
}

TEST_F(Fixture, VoxelSizeIsRespected) {
  const Points cloud = join({plane, box_a, box_b});
  for (const float voxel : {0.005f, 0.01f}) {
    SegmentationConfig config;
    config.voxel_size = voxel;
    config.cluster_tolerance = 2.5f * voxel;
    const SegmentationResult r = Segmenter(config, kCamera).segment(cloud, background);
    ASSERT_EQ(r.status, Status::kOk);
    ASSERT_EQ(r.objects.size(), 2u) << "voxel " << voxel;
    // One point per occupied voxel of the grid (anchored at the origin, as pcl::VoxelGrid's).
    std::set<std::tuple<int, int, int>> occupied;
    int points = 0;
    for (const auto& o : r.objects) {
      for (const auto& p : o.points) {
        const Eigen::Vector3i c = (p / voxel).array().floor().cast<int>();
        EXPECT_TRUE(occupied.emplace(c.x(), c.y(), c.z()).second) << "two points in one voxel of " << voxel;
        ++points;
      }
    }
    std::set<std::tuple<int, int, int>> raw;
    for (const auto& p : join({box_a, box_b})) {
      if (background.contains(p)) continue;
      const Eigen::Vector3i c = (p / voxel).array().floor().cast<int>();
      raw.emplace(c.x(), c.y(), c.z());
    }
    EXPECT_EQ(points, static_cast<int>(raw.size())) << "voxel " << voxel;
  }
}

TEST_F(Fixture, NonFinitePointsAreDroppedAndCounted) {
  Points cloud = join({plane, box_a, box_b});
  const float nan = std::numeric_limits<float>::quiet_NaN(), inf = std::numeric_limits<float>::infinity();
  for (int i = 0; i < 500; ++i) cloud.emplace_back(nan, 0.1f * i, 0.0f);
  cloud.emplace_back(inf, 0.0f, 0.0f);
  const SegmentationResult r = Segmenter({}, kCamera).segment(cloud, background);
  ASSERT_EQ(r.status, Status::kOk);
  EXPECT_EQ(r.stats.non_finite, 501);
  EXPECT_EQ(r.objects.size(), 2u);
}

TEST_F(Fixture, BadCloudsGiveAStatusNotACrash) {
  const Segmenter segmenter({}, kCamera);
  EXPECT_EQ(segmenter.segment({}, background).status, Status::kEmptyCloud);
  const float nan = std::numeric_limits<float>::quiet_NaN();
  EXPECT_EQ(segmenter.segment(Points(100, Eigen::Vector3f(nan, nan, nan)), background).status, Status::kNoFinitePoints);
  // One point: a valid cloud with nothing that could be an object.
  const SegmentationResult one = segmenter.segment({Eigen::Vector3f(0.0f, 0.0f, 0.2f)}, background);
  EXPECT_EQ(one.status, Status::kOk);
  EXPECT_TRUE(one.objects.empty());
  EXPECT_EQ(one.stats.noise, 1);
  // No snapshot yet.
  EXPECT_EQ(segmenter.segment(box_a, BackgroundModel()).status, Status::kNoBackground);
  // Far outside the region: ignored, not handed to the voxel grid.
  const SegmentationResult far = segmenter.segment({Eigen::Vector3f(1e6f, 0.0f, 0.0f)}, background);
  EXPECT_EQ(far.status, Status::kOk);
  EXPECT_EQ(far.stats.outside_region, 1);
  for (const char* text : {status_text(Status::kEmptyCloud), status_text(Status::kNoFinitePoints)}) EXPECT_GT(std::string(text).size(), 5u);
}

TEST_F(Fixture, ConfigurationIsChecked) {
  SegmentationConfig config;
  EXPECT_EQ(check_config(config), "");
  config.voxel_size = 0.0f;
  EXPECT_NE(check_config(config).find("voxel_size"), std::string::npos);
  EXPECT_EQ(Segmenter(config, kCamera).segment(box_a, background).status, Status::kBadConfig);
  config = SegmentationConfig();
  config.voxel_size = 0.0005f;  // 8 m x 8 m x 7 m of half-millimetre voxels overflow the grid
  config.region = Eigen::AlignedBox3f(Eigen::Vector3f(-4, -4, -2), Eigen::Vector3f(4, 4, 5));
  EXPECT_NE(check_config(config).find("region is too large"), std::string::npos);
  config = SegmentationConfig();
  config.max_cluster_points = 1;
  EXPECT_NE(check_config(config).find("max_cluster_points"), std::string::npos);
}

TEST_F(Fixture, WorkPerCloudIsBounded) {
  SegmentationConfig config;
  config.max_input_points = 20000;
  const Points cloud = join({plane, box_a, box_b});
  const SegmentationResult r = Segmenter(config, kCamera).segment(cloud, background);
  ASSERT_EQ(r.status, Status::kOk);
  EXPECT_GT(r.stats.thinned, 0);
  EXPECT_LE(static_cast<int>(cloud.size()) - r.stats.thinned, 20000);
  EXPECT_EQ(r.objects.size(), 2u);  // every 5th point of 2 mm samples still fills the voxels
}

TEST_F(Fixture, TooLargeClustersAndTooManyObjectsAreDropped) {
  const Points cloud = join({plane, box_a, box_b});
  const SegmentationResult all = Segmenter({}, kCamera).segment(cloud, background);
  ASSERT_EQ(all.objects.size(), 2u);
  const std::size_t larger = all.objects[0].points.size(), smaller = all.objects[1].points.size();
  ASSERT_GT(larger, smaller);
  SegmentationConfig config;
  config.max_objects = 1;
  SegmentationResult r = Segmenter(config, kCamera).segment(cloud, background);
  ASSERT_EQ(r.objects.size(), 1u);
  EXPECT_EQ(r.objects[0].points.size(), larger);  // the largest are kept
  EXPECT_EQ(r.stats.clusters_over_limit, 1);
  config = SegmentationConfig();
  config.max_cluster_points = static_cast<int>((larger + smaller) / 2);
  r = Segmenter(config, kCamera).segment(cloud, background);
  EXPECT_EQ(r.stats.clusters_too_large, 1);
  ASSERT_EQ(r.objects.size(), 1u);
  EXPECT_EQ(r.objects[0].points.size(), smaller);
}

// Two blobs joined by a sparse chain: the chain's points have 3 neighbours within eps, fewer than
// min_samples, so they are not core points and cannot join the blobs into one cluster (single
// linkage, pcl::EuclideanClusterExtraction alone, would).
TEST(Dbscan, ChainsOfNonCorePointsDoNotMergeClusters) {
  BackgroundModel background(0.005f);
  background.add({Eigen::Vector3f(0.0f, 0.0f, -1.0f)});  // far below: nothing is background
  Points cloud = join({box({0.0f, 0.0f, 0.1f}, {0.03f, 0.03f, 0.03f}), box({0.2f, 0.0f, 0.1f}, {0.03f, 0.03f, 0.03f})});
  for (float x = 0.025f; x < 0.18f; x += 0.01f) cloud.emplace_back(x, 0.0f, 0.1f);
  SegmentationConfig config;
  config.min_cluster_points = 5;
  SegmentationResult r = Segmenter(config, kCamera).segment(cloud, background);
  ASSERT_EQ(r.status, Status::kOk);
  EXPECT_EQ(r.objects.size(), 2u);
  EXPECT_GT(r.stats.noise, 5);  // the chain's middle
  config.min_samples = 1;       // every point a core point: single linkage, one cluster
  r = Segmenter(config, kCamera).segment(cloud, background);
  EXPECT_EQ(r.objects.size(), 1u);
}

TEST(Tracker, IdsStayWhileObjectsStayPut) {
  ObjectTracker tracker(0.02f);
  SegmentedObject a, b, c;
  a.centroid = {0.0f, 0.0f, 0.0f};
  b.centroid = {0.2f, 0.0f, 0.0f};
  const auto first = tracker.assign({a, b});
  ASSERT_EQ(first.size(), 2u);
  EXPECT_NE(first[0], first[1]);
  a.centroid.x() += 0.005f;  // noise; and the order of the clusters changes
  const auto second = tracker.assign({b, a});
  EXPECT_EQ(second[0], first[1]);
  EXPECT_EQ(second[1], first[0]);
  c.centroid = {0.5f, 0.0f, 0.0f};
  const auto third = tracker.assign({a, c});  // b hidden for one cloud, c new
  EXPECT_EQ(third[0], first[0]);
  EXPECT_NE(third[1], first[0]);
  EXPECT_NE(third[1], first[1]);
  EXPECT_EQ(tracker.assign({a, b})[1], first[1]);  // b seen again keeps its id
}

namespace {
// FRAMES as sim_bridge sends it for a camera at `eye` looking along `optical` in a world where
// base_link is at `base`.
frame_list_t frames_with(const Eigen::Isometry3d& base, const Eigen::Isometry3d& optical) {
  frame_list_t msg{};
  msg.source = "test";
  const auto add = [&](const std::string& parent, const std::string& child, const Eigen::Isometry3d& pose) {
    frame_transform_t f{};
    f.parent = parent;
    f.child = child;
    pose_to_message(pose, 0, f.pose);
    msg.frames.push_back(f);
  };
  add("world", "base_link", base);
  add("world", "stereo_depth_optical", optical);
  msg.num_frames = static_cast<int32_t>(msg.frames.size());
  return msg;
}
}  // namespace

TEST(CameraPose, FromFramesThroughTheWorld) {
  EXPECT_EQ(depth_optical_frame("STEREO"), "stereo_depth_optical");
  Eigen::Isometry3d base = Eigen::Isometry3d::Identity();
  base.translate(Eigen::Vector3d(0.1, -0.2, 0.05)).rotate(Eigen::AngleAxisd(0.3, Eigen::Vector3d::UnitZ()));
  Eigen::Isometry3d optical = Eigen::Isometry3d::Identity();
  optical.translate(Eigen::Vector3d(0.75, 0.0, 1.0)).rotate(Eigen::AngleAxisd(2.9, Eigen::Vector3d(1, 0.2, 0).normalized()));
  Eigen::Isometry3d got;
  std::string why;
  ASSERT_TRUE(camera_in_base(frames_with(base, optical), "STEREO", got, &why)) << why;
  EXPECT_TRUE(got.isApprox(base.inverse() * optical, 1e-12));
  EXPECT_FALSE(camera_in_base(frames_with(base, optical), "KINECT", got, &why));
  EXPECT_NE(why.find("kinect_depth_optical"), std::string::npos) << why;
}

TEST(CameraPose, MalformedFramesAreRefusedWhole) {
  const Eigen::Isometry3d id = Eigen::Isometry3d::Identity();
  Eigen::Isometry3d got;
  std::string why;
  frame_list_t bad_q = frames_with(id, id);
  bad_q.frames[0].pose.orientation[2] = std::nan("");  // the base's entry, not the camera's: the whole list goes
  EXPECT_FALSE(camera_in_base(bad_q, "STEREO", got, &why));
  EXPECT_NE(why.find("not finite"), std::string::npos) << why;
  frame_list_t scaled = frames_with(id, id);
  for (double& q : scaled.frames[1].pose.orientation) q *= 1.01;
  EXPECT_FALSE(camera_in_base(scaled, "STEREO", got, &why));
  EXPECT_NE(why.find("not unit"), std::string::npos) << why;
  frame_list_t twice = frames_with(id, id);
  twice.frames.push_back(twice.frames[1]);
  twice.num_frames = 3;
  EXPECT_FALSE(camera_in_base(twice, "STEREO", got, &why));
  EXPECT_NE(why.find("second parent"), std::string::npos) << why;
  frame_list_t position = frames_with(id, id);
  position.frames[1].pose.position[0] = std::numeric_limits<double>::infinity();
  EXPECT_FALSE(camera_in_base(position, "STEREO", got, &why));
  EXPECT_NE(why.find("position"), std::string::npos) << why;
}

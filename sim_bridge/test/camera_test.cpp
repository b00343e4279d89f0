// Tests of the emulated cameras (camera.hpp) and the scripted human (human.hpp): geometry of the
// tessellation, the rasteriser against analytic ray casts, the depth sensor model against its
// noise model, point clouds, the image messages and their compression, colours, the skeleton.
// Fixed seeds throughout; scenes are built from structs (no scene files).
#include "camera.hpp"
#include "human.hpp"

#include "workcell/depth_image_t.hpp"
#include "workcell/image_t.hpp"
#include "workcell/point_cloud_t.hpp"
#include "workcell/skeleton_t.hpp"

#include <gtest/gtest.h>

#include <algorithm>
#include <atomic>
#include <cmath>
#include <cstdio>
#include <cstdlib>
#include <iterator>
#include <map>
#include <new>
#include <set>

// Every allocation through operator new is counted, so a test can check that a frame allocates
// nothing once the buffers exist.
// (GCC cannot see that the replaced new and delete pair malloc with free.)
#pragma GCC diagnostic ignored "-Wmismatched-new-delete"
namespace {
std::atomic<long> g_allocations{0};
}
void* operator new(std::size_t n) {
  ++g_allocations;
  if (void* p = std::malloc(n ? n : 1)) return p;
  throw std::bad_alloc();
}
void operator delete(void* p) noexcept { std::free(p); }
void operator delete(void* p, std::size_t) noexcept { std::free(p); }

namespace workcell::sim {
namespace {

constexpr double kPi = 3.14159265358979323846;

CameraSpec kinect(int width = 320, int height = 240) {
  CameraSpec spec;
  spec.name = "KINECT";
  spec.width = width;
  spec.height = height;
  return spec;  // pose: identity (the world is the optical frame)
}

Shape box_shape(double hx, double hy, double hz) {
  Shape s;
  s.kind = ShapeKind::kBox;
  s.half_extents = {hx, hy, hz};
  return s;
}
Shape sphere_shape(double r) {
  Shape s;
  s.kind = ShapeKind::kSphere;
  s.radius = r;
  return s;
}
Shape plane_shape() {
  Shape s;
  s.kind = ShapeKind::kPlane;
  return s;
}

// A plane at distance d in front of an identity camera, its free side (+z) towards the camera.
Eigen::Isometry3d plane_facing_camera(double d) {
  Eigen::Isometry3d pose = Eigen::Isometry3d::Identity();
  pose.linear() = Eigen::AngleAxisd(kPi, Eigen::Vector3d::UnitX()).toRotationMatrix();
  pose.translation() = Eigen::Vector3d(0, 0, d);
  return pose;
}

Eigen::Isometry3d translation(double x, double y, double z) {
  Eigen::Isometry3d pose = Eigen::Isometry3d::Identity();
  pose.translation() = Eigen::Vector3d(x, y, z);
  return pose;
}

// The ray through the centre of pixel (col, row), in the world, with direction scaled so that
// its z component in the optical frame is 1: the hit parameter is the depth.
void pixel_ray(const Intrinsics& k, const Eigen::Isometry3d& cam, int col, int row,
               Eigen::Vector3d& origin, Eigen::Vector3d& dir) {
  origin = cam.translation();
  dir = cam.linear() * Eigen::Vector3d((col - k.cx) / k.fx, (row - k.cy) / k.fy, 1.0);
}

// Slab test of a ray against a box (half extents h at pose); returns the entry parameter or -1.
double ray_box(const Eigen::Vector3d& o, const Eigen::Vector3d& d, const Eigen::Isometry3d& pose,
               const Eigen::Vector3d& h) {
  const Eigen::Vector3d lo = pose.inverse() * o;
  const Eigen::Vector3d ld = pose.linear().transpose() * d;
  double t0 = -1e300, t1 = 1e300;
  for (int a = 0; a < 3; ++a) {
    if (std::abs(ld[a]) < 1e-15) {
      if (std::abs(lo[a]) > h[a]) return -1;
      continue;
    }
    double ta = (-h[a] - lo[a]) / ld[a], tb = (h[a] - lo[a]) / ld[a];
    if (ta > tb) std::swap(ta, tb);
    t0 = std::max(t0, ta);
    t1 = std::min(t1, tb);
  }
  return (t0 <= t1 && t0 > 0) ? t0 : -1;
}

struct Stats {
  double mean = 0, stddev = 0;
  std::size_t n = 0;
};
Stats stats_mm(const DepthImageMm& img) {
  Stats s;
  double sum = 0, sum2 = 0;
  for (std::uint16_t v : img.mm) {
    if (v == 0) continue;
    sum += v;
    sum2 += double(v) * v;
    ++s.n;
  }
  s.mean = sum / s.n;
  s.stddev = std::sqrt(std::max(0.0, sum2 / s.n - s.mean * s.mean));
  return s;
}

// Hue in degrees [0, 360), saturation and value in [0, 1].
void rgb_to_hsv(const std::uint8_t* p, double& h, double& s, double& v) {
  const double r = p[0] / 255.0, g = p[1] / 255.0, b = p[2] / 255.0;
  const double mx = std::max({r, g, b}), mn = std::min({r, g, b}), c = mx - mn;
  v = mx;
  s = mx > 0 ? c / mx : 0;
  if (c <= 0) {
    h = 0;
    return;
  }
  if (mx == r) h = 60.0 * std::fmod((g - b) / c + 6.0, 6.0);
  else if (mx == g) h = 60.0 * ((b - r) / c + 2.0);
  else h = 60.0 * ((r - g) / c + 4.0);
}

// ---------------------------------------------------------------------------------------------
// Tessellation

double signed_volume(const TriangleMesh& m) {
  double v = 0;
  for (const auto& t : m.triangles) {
    const Eigen::Vector3d a = m.vertices[t[0]].cast<double>(), b = m.vertices[t[1]].cast<double>(),
                          c = m.vertices[t[2]].cast<double>();
    v += a.dot(b.cross(c)) / 6.0;
  }
  return v;
}

// Every directed edge appears once and its reverse once: a closed, consistently wound surface.
bool closed_and_consistent(const TriangleMesh& m) {
  std::map<std::pair<int, int>, int> edges;
  for (const auto& t : m.triangles)
    for (int i = 0; i < 3; ++i) ++edges[{t[i], t[(i + 1) % 3]}];
  for (const auto& [e, count] : edges) {
    if (count != 1) return false;
    auto back = edges.find({e.second, e.first});
    if (back == edges.end() || back->second != 1) return false;
  }
  return true;
}

TEST(Tessellate, ClosedOutwardAndOnTheSurface) {
  const int seg = 32;
  Shape cyl;
  cyl.kind = ShapeKind::kCylinder;
  cyl.radius = 0.05;
  cyl.half_length = 0.1;
  Shape cap;
  cap.kind = ShapeKind::kCapsule;
  cap.radius = 0.04;
  cap.half_length = 0.15;
  const double r = 0.1;
  struct Case {
    const char* name;
    Shape shape;
    double volume;
  } cases[] = {
      {"box", box_shape(0.1, 0.2, 0.3), 8 * 0.1 * 0.2 * 0.3},
      {"sphere", sphere_shape(r), 4.0 / 3.0 * kPi * r * r * r},
      {"cylinder", cyl, kPi * 0.05 * 0.05 * 0.2},
      {"capsule", cap, kPi * 0.04 * 0.04 * 0.3 + 4.0 / 3.0 * kPi * std::pow(0.04, 3)},
  };
  for (const Case& c : cases) {
    const TriangleMesh m = tessellate(c.shape, seg);
    EXPECT_TRUE(closed_and_consistent(m)) << c.name;
    // Positive volume: the triangles wind counter-clockwise seen from outside. Inscribed
    // polygons lose a little volume (about 1 - sin(2 pi / n) / (2 pi / n), 0.6% at n = 32).
    const double v = signed_volume(m);
    EXPECT_GT(v, 0.97 * c.volume) << c.name;
    EXPECT_LE(v, c.volume * (1 + 1e-6)) << c.name;
  }
  for (const auto& p : tessellate(sphere_shape(r), seg).vertices) EXPECT_NEAR(p.norm(), r, 1e-6);
  for (const auto& p : tessellate(cap, seg).vertices) {
    const double z = std::clamp(double(p.z()), -0.15, 0.15);
    EXPECT_NEAR((p.cast<double>() - Eigen::Vector3d(0, 0, z)).norm(), 0.04, 1e-6);
  }
  const TriangleMesh plane = tessellate(plane_shape());
  ASSERT_EQ(plane.triangles.size(), 2u);
  for (const auto& t : plane.triangles) {  // faces +z
    const Eigen::Vector3f n = (plane.vertices[t[1]] - plane.vertices[t[0]])
                                  .cross(plane.vertices[t[2]] - plane.vertices[t[0]]);
    EXPECT_GT(n.z(), 0);
  }
  EXPECT_EQ(tessellate(box_shape(1, 1, 1)).triangles.size(), 12u);
}

TEST(Intrinsics, DerivedFromFieldOfView) {
  CameraSpec spec = kinect(320, 240);
  const Intrinsics k = intrinsics_of(spec);
  EXPECT_NEAR(k.fx, 160.0 / std::tan(28.5 * kPi / 180.0), 1e-9);
  EXPECT_EQ(k.fy, k.fx);
  EXPECT_EQ(k.cx, 159.5);
  EXPECT_EQ(k.cy, 119.5);
  spec.fx = 500;
  spec.fy = 510;
  spec.cx = 150;
  spec.cy = 110;
  const Intrinsics k2 = intrinsics_of(spec);
  EXPECT_EQ(k2.fx, 500);
  EXPECT_EQ(k2.fy, 510);
  EXPECT_EQ(k2.cx, 150);
  EXPECT_EQ(k2.cy, 110);
  spec.width = 0;
  EXPECT_THROW(intrinsics_of(spec), std::invalid_argument);
  EXPECT_EQ(rgb_frame_name(kinect()), "kinect_rgb_optical");
  EXPECT_EQ(depth_frame_name(kinect()), "kinect_depth_optical");
}

TEST(LookAt, OpticalAxesPointAtTheTarget) {
  const Eigen::Vector3d eye(1.5, -0.5, 1.2), target(0.4, 0.1, 0.3);
  const Eigen::Isometry3d pose = look_at(eye, target);
  EXPECT_NEAR((pose.linear().col(2) - (target - eye).normalized()).norm(), 0, 1e-12);
  EXPECT_LT(pose.linear().col(1).z(), 0);  // image y (down) points down in the world
  EXPECT_NEAR(pose.linear().col(0).z(), 0, 1e-12);  // x right is horizontal
  EXPECT_NEAR(pose.linear().determinant(), 1, 1e-12);
  const Eigen::Vector3d p = pose.inverse() * target;
  EXPECT_NEAR(p.x(), 0, 1e-12);
  EXPECT_NEAR(p.y(), 0, 1e-12);
  EXPECT_THROW(look_at(eye, eye), std::invalid_argument);
  EXPECT_THROW(look_at(eye, eye - Eigen::Vector3d::UnitZ()), std::invalid_argument);
}

// ---------------------------------------------------------------------------------------------
// Rasteriser

TEST(Rasteriser, PlaneFacingTheCameraHasItsDistanceEverywhere) {
  const CameraSpec spec = kinect();
  Rasteriser raster(spec);
  RenderList list;
  const int plane = list.add(plane_shape(), plane_facing_camera(1.0), {0.5f, 0.5f, 0.5f});
  RgbImage rgb;
  DepthImage depth;
  for (double d : {0.3, 1.0, 2.345, 6.0}) {
    list.set_pose(plane, plane_facing_camera(d));
    raster.render(list.items(), rgb, depth);
    ASSERT_EQ(depth.width, 320);
    ASSERT_EQ(depth.height, 240);
    for (float z : depth.z) ASSERT_NEAR(z, d, 1e-6 * d) << "d = " << d;
  }
}

TEST(Rasteriser, BoxMatchesAnalyticRayCasts) {
  // An oblique camera and a rotated box: per pixel, the depth of the rasteriser against a slab
  // ray cast. Pixels next to the silhouette are left out (a triangle edge may cover a pixel
  // centre that the exact box just misses, within a pixel).
  CameraSpec spec = kinect();
  spec.pose = look_at({1.2, -0.8, 0.9}, {0.05, 0.02, 0.1});
  Rasteriser raster(spec);
  const Eigen::Vector3d h(0.12, 0.08, 0.05);
  Eigen::Isometry3d box_pose = translation(0.05, 0.02, 0.1);
  box_pose.linear() = (Eigen::AngleAxisd(0.5, Eigen::Vector3d::UnitZ()) *
                       Eigen::AngleAxisd(0.3, Eigen::Vector3d::UnitX()))
                          .toRotationMatrix();
  RenderList list;
  list.add(box_shape(h.x(), h.y(), h.z()), box_pose, {0.2f, 0.8f, 0.2f});
  RgbImage rgb;
  DepthImage depth;
  raster.render(list.items(), rgb, depth);
  const Intrinsics& k = raster.intrinsics();
  std::vector<double> truth(std::size_t(k.width) * k.height);
  for (int r = 0; r < k.height; ++r)
    for (int c = 0; c < k.width; ++c) {
      Eigen::Vector3d o, d;
      pixel_ray(k, spec.pose, c, r, o, d);
      const double t = ray_box(o, d, box_pose, h);
      truth[std::size_t(r) * k.width + c] = t > 0 ? t : 0;
    }
  int compared = 0, hits = 0;
  double worst = 0;
  for (int r = 1; r + 1 < k.height; ++r)
    for (int c = 1; c + 1 < k.width; ++c) {
      bool border = false;
      const bool hit = truth[std::size_t(r) * k.width + c] > 0;
      for (int dr = -1; dr <= 1; ++dr)
        for (int dc = -1; dc <= 1; ++dc)
          border |= (truth[std::size_t(r + dr) * k.width + c + dc] > 0) != hit;
      if (border) continue;
      ++compared;
      const double t = truth[std::size_t(r) * k.width + c];
      if (!hit) {
        ASSERT_EQ(depth.at(c, r), 0.0f) << c << "," << r;
        continue;
      }
      ++hits;
      worst = std::max(worst, std::abs(depth.at(c, r) - t));
    }
  EXPECT_GT(hits, 1000);  // the box covers a good part of the image
  EXPECT_LT(worst, 2e-5) << "max |depth - ray cast| over " << hits << " pixels";
  std::printf("box vs analytic ray casts: %d pixels compared, %d on the box, max |dz| = %.2g m\n",
              compared, hits, worst);
  // The box's centre projects where the pinhole says.
  const Eigen::Vector3d pc = spec.pose.inverse() * box_pose.translation();
  const int uc = int(std::lround(k.fx * pc.x() / pc.z() + k.cx)),
            vc = int(std::lround(k.fy * pc.y() / pc.z() + k.cy));
  EXPECT_GT(depth.at(uc, vc), 0.0f);
  EXPECT_LT(depth.at(uc, vc), pc.z());  // its front surface is nearer than its centre
  EXPECT_GT(depth.at(uc, vc), pc.z() - h.norm());
  EXPECT_EQ(rgb.at(uc, vc)[1] > rgb.at(uc, vc)[0], true);  // green
}

TEST(Rasteriser, FloorThroughTheNearPlaneIsPerspectiveCorrect) {
  // The floor quad reaches far behind the camera: its triangles are clipped at the near plane.
  // Each pixel below the horizon sees the floor at the depth of the analytic ray-plane hit.
  CameraSpec spec = kinect();
  spec.pose = look_at({0.0, 0.0, 1.0}, {3.0, 0.0, 0.2});
  Rasteriser raster(spec);
  RenderList list;
  list.add(plane_shape(), Eigen::Isometry3d::Identity(), {0.5f, 0.5f, 0.5f});
  RgbImage rgb;
  DepthImage depth;
  raster.render(list.items(), rgb, depth);
  const Intrinsics& k = raster.intrinsics();
  int floor_pixels = 0;
  double worst = 0;
  for (int r = 0; r < k.height; ++r)
    for (int c = 0; c < k.width; ++c) {
      Eigen::Vector3d o, d;
      pixel_ray(k, spec.pose, c, r, o, d);
      const double t = d.z() < 0 ? -o.z() / d.z() : -1;
      const bool inside = t > 0 && (o + t * d).cwiseAbs().maxCoeff() < kPlaneHalfSize - 0.5;
      if (!inside) continue;
      ++floor_pixels;
      worst = std::max(worst, std::abs(depth.at(c, r) - t) / t);
    }
  EXPECT_GT(floor_pixels, k.width * k.height / 2);
  EXPECT_LT(worst, 1e-5) << "relative depth error";
}

TEST(Rasteriser, NearerObjectWins) {
  CameraSpec spec = kinect();
  Rasteriser raster(spec);
  RenderList list;
  // Far red box, then a near blue box drawn after it and a second near one drawn before it,
  // both overlapping it in the image.
  list.add(box_shape(0.1, 0.1, 0.1), translation(0.05, 0.0, 1.5), {0.1f, 0.1f, 0.9f});
  list.add(box_shape(0.3, 0.3, 0.05), translation(0.0, 0.0, 2.5), {0.9f, 0.1f, 0.1f});
  list.add(box_shape(0.1, 0.1, 0.1), translation(-0.2, 0.1, 1.5), {0.1f, 0.1f, 0.9f});
  RgbImage rgb;
  DepthImage depth;
  raster.render(list.items(), rgb, depth);
  const Intrinsics& k = raster.intrinsics();
  auto pixel = [&](double x, double y, double z) {
    return std::pair<int, int>(int(std::lround(k.fx * x / z + k.cx)), int(std::lround(k.fy * y / z + k.cy)));
  };
  for (auto [x, y] : {std::pair<double, double>{0.05, 0.0}, {-0.2, 0.1}}) {
    const auto [c, r] = pixel(x, y, 1.4);
    EXPECT_NEAR(depth.at(c, r), 1.4, 1e-5);
    EXPECT_GT(rgb.at(c, r)[2], rgb.at(c, r)[0]);  // blue in front
  }
  const auto [c, r] = pixel(0.25, -0.25, 2.45);  // far box only
  EXPECT_NEAR(depth.at(c, r), 2.45, 1e-5);
  EXPECT_GT(rgb.at(c, r)[0], rgb.at(c, r)[2]);
  // Nothing behind the camera or outside is drawn.
  EXPECT_EQ(depth.at(0, 0), 0.0f);
  EXPECT_EQ(rgb.at(0, 0)[0], Rasteriser::kBackground[0]);
}

TEST(Rasteriser, ObjectBehindTheCameraIsInvisible) {
  Rasteriser raster(kinect());
  RenderList list;
  list.add(box_shape(0.5, 0.5, 0.5), translation(0, 0, -1.0), {1, 1, 1});
  RgbImage rgb;
  DepthImage depth;
  raster.render(list.items(), rgb, depth);
  for (float z : depth.z) ASSERT_EQ(z, 0.0f);
  EXPECT_EQ(raster.triangles_drawn(), 0u);
}

// ---------------------------------------------------------------------------------------------
// Sensor model

TEST(NormalSampler, IsStandardNormal) {
  // Moments and the CDF at several points (the ziggurat's layers, wedges and tail all matter:
  // P(|x| > 3.44) is the tail, 0.06%).
  NormalSampler normal;
  std::mt19937 rng(31337);
  const int n = 2000000;
  double s1 = 0, s2 = 0, s4 = 0;
  const double points[] = {-3.6, -3.0, -2.0, -1.0, -0.5, 0.0, 0.3, 1.0, 1.7, 2.5, 3.44, 4.0};
  std::vector<int> below(std::size(points), 0);
  for (int i = 0; i < n; ++i) {
    const double x = normal(rng);
    s1 += x;
    s2 += x * x;
    s4 += x * x * x * x;
    for (std::size_t k = 0; k < std::size(points); ++k) below[k] += x < points[k];
  }
  EXPECT_NEAR(s1 / n, 0.0, 5.0 / std::sqrt(n));
  EXPECT_NEAR(s2 / n, 1.0, 5.0 * std::sqrt(2.0 / n));
  EXPECT_NEAR(s4 / n, 3.0, 5.0 * std::sqrt(96.0 / n));
  for (std::size_t k = 0; k < std::size(points); ++k) {
    const double p = 0.5 * std::erfc(-points[k] / std::sqrt(2.0));
    const double tol = 5.0 * std::sqrt(p * (1 - p) / n) + 1e-6;
    EXPECT_NEAR(double(below[k]) / n, p, tol) << "P(x < " << points[k] << ")";
  }
}

TEST(SensorModel, PlaneDepthFollowsTheNoiseModel) {
  const CameraSpec spec = kinect();
  Rasteriser raster(spec);
  RenderList list;
  const int plane = list.add(plane_shape(), plane_facing_camera(1.0), {0.5f, 0.5f, 0.5f});
  RgbImage rgb;
  DepthImage ideal;
  DepthImageMm mm;
  std::mt19937 rng(12345);
  std::printf("%8s %10s %10s %10s %12s %9s\n", "d [m]", "mean [mm]", "std [mm]", "sigma [mm]",
              "expected", "readings");
  for (double d : {0.8, 1.5, 2.5, 3.5}) {
    list.set_pose(plane, plane_facing_camera(d));
    raster.render(list.items(), rgb, ideal);
    apply_depth_sensor_model(spec, ideal, rng, mm);
    const Stats s = stats_mm(mm);
    const double sigma_mm = 1000.0 * depth_sigma(spec, d);
    // Rounding to millimetres adds a uniform error of variance 1/12 mm^2.
    const double expected = std::sqrt(sigma_mm * sigma_mm + 1.0 / 12.0);
    std::printf("%8.3f %10.3f %10.3f %10.3f %12.3f %9zu\n", d, s.mean, s.stddev, sigma_mm, expected, s.n);
    EXPECT_EQ(s.n, mm.mm.size()) << "a plane filling the image has no edges: every pixel reads";
    EXPECT_NEAR(s.mean, 1000.0 * d, 1.0) << "d = " << d;
    EXPECT_NEAR(s.stddev / expected, 1.0, 0.03) << "d = " << d;
  }
}

TEST(SensorModel, OutOfRangeReadsZero) {
  const CameraSpec spec = kinect();  // range 0.5 .. 4.0 m
  Rasteriser raster(spec);
  RenderList list;
  const int plane = list.add(plane_shape(), plane_facing_camera(1.0), {0.5f, 0.5f, 0.5f});
  RgbImage rgb;
  DepthImage ideal;
  DepthImageMm mm;
  std::mt19937 rng(7);
  for (double d : {0.3, 0.45, 4.2, 6.0}) {
    list.set_pose(plane, plane_facing_camera(d));
    raster.render(list.items(), rgb, ideal);
    ASSERT_NEAR(ideal.at(160, 120), d, 1e-5);  // the surface is there
    apply_depth_sensor_model(spec, ideal, rng, mm);
    EXPECT_EQ(stats_mm(mm).n, 0u) << "d = " << d;
  }
  for (double d : {0.55, 3.9}) {
    list.set_pose(plane, plane_facing_camera(d));
    raster.render(list.items(), rgb, ideal);
    apply_depth_sensor_model(spec, ideal, rng, mm);
    EXPECT_EQ(stats_mm(mm).n, mm.mm.size()) << "d = " << d;
  }
}

TEST(SensorModel, DropoutsOnlyAtDepthDiscontinuities) {
  CameraSpec spec = kinect();
  Rasteriser raster(spec);
  RenderList list;
  list.add(plane_shape(), plane_facing_camera(2.0), {0.5f, 0.5f, 0.5f});
  list.add(box_shape(0.15, 0.1, 0.1), translation(0.1, 0.05, 1.2), {0.9f, 0.4f, 0.7f});
  RgbImage rgb;
  DepthImage ideal;
  DepthImageMm mm;
  raster.render(list.items(), rgb, ideal);
  // Silhouette of the box, from the ideal depth alone: box pixels (z < 1.5) with a background
  // neighbour and background pixels with a box neighbour.
  const int w = ideal.width, h = ideal.height;
  auto near_box = [&](int c, int r) { return ideal.at(c, r) < 1.5f; };
  std::vector<char> silhouette(std::size_t(w) * h, 0);
  std::size_t n_silhouette = 0;
  for (int r = 0; r < h; ++r)
    for (int c = 0; c < w; ++c) {
      const int dc[4] = {-1, 1, 0, 0}, dr[4] = {0, 0, -1, 1};
      for (int q = 0; q < 4; ++q) {
        const int cc = c + dc[q], rr = r + dr[q];
        if (cc < 0 || rr < 0 || cc >= w || rr >= h) continue;
        if (near_box(c, r) != near_box(cc, rr)) silhouette[std::size_t(r) * w + c] = 1;
      }
      n_silhouette += silhouette[std::size_t(r) * w + c];
      EXPECT_EQ(on_depth_edge(ideal, c, r), bool(silhouette[std::size_t(r) * w + c])) << c << "," << r;
    }
  ASSERT_GT(n_silhouette, 200u);

  for (double p : {0.0, 0.5, 1.0}) {
    spec.edge_dropout = p;
    std::mt19937 rng(99);
    apply_depth_sensor_model(spec, ideal, rng, mm);
    std::size_t dropped = 0;
    for (std::size_t i = 0; i < mm.mm.size(); ++i) {
      if (mm.mm[i] != 0) continue;
      ASSERT_TRUE(silhouette[i]) << "dropout away from an edge at pixel " << i;
      ++dropped;
    }
    std::printf("edge_dropout %.1f: %zu of %zu silhouette pixels read 0\n", p, dropped, n_silhouette);
    const double fraction = double(dropped) / n_silhouette;
    EXPECT_NEAR(fraction, p, 4.0 * std::sqrt(p * (1 - p) / n_silhouette) + 1e-9);
  }
}

TEST(SensorModel, SteepPlaneIsNoDiscontinuity) {
  // A plane seen at 75 degrees incidence: large steps between neighbours, but no edge.
  CameraSpec spec = kinect();
  spec.edge_dropout = 1.0;
  Rasteriser raster(spec);
  Eigen::Isometry3d pose = plane_facing_camera(2.0);
  pose.linear() = Eigen::AngleAxisd(75.0 * kPi / 180.0, Eigen::Vector3d::UnitY()) * pose.linear();
  RenderList list;
  list.add(plane_shape(), pose, {0.5f, 0.5f, 0.5f});
  RgbImage rgb;
  DepthImage ideal;
  DepthImageMm mm;
  raster.render(list.items(), rgb, ideal);
  spec.max_range = 100;  // keep the far side of the plane in range
  std::mt19937 rng(3);
  apply_depth_sensor_model(spec, ideal, rng, mm);
  std::size_t surface = 0, zeros = 0;
  double max_step = 0;
  for (int r = 0; r < ideal.height; ++r)
    for (int c = 0; c < ideal.width; ++c) {
      if (ideal.at(c, r) <= 0 || ideal.at(c, r) > 4.0f) continue;
      if (c + 1 < ideal.width && ideal.at(c + 1, r) > 0)
        max_step = std::max(max_step, double(std::abs(ideal.at(c + 1, r) - ideal.at(c, r))));
      ++surface;
      zeros += mm.at(c, r) == 0;
    }
  EXPECT_GT(surface, 10000u);
  EXPECT_GT(max_step, 0.01);  // the slope is real...
  EXPECT_EQ(zeros, 0u);       // ...and no dropout
}

// ---------------------------------------------------------------------------------------------
// Point clouds

TEST(PointCloud, BackProjectsAPlaneOntoItselfInTheWorld) {
  CameraSpec spec = kinect();
  spec.edge_dropout = 0;
  const double d = 1.8;
  const Eigen::Vector3d target(0.6, 0.2, 0.0);
  spec.pose = look_at(target + Eigen::Vector3d(-0.9, -1.2, 1.1).normalized() * d, target);
  // The plane through the target, facing the camera.
  const Eigen::Vector3d normal = (spec.pose.translation() - target).normalized();
  Eigen::Isometry3d plane_pose = Eigen::Isometry3d::Identity();
  plane_pose.linear() = Eigen::Quaterniond::FromTwoVectors(Eigen::Vector3d::UnitZ(), normal).toRotationMatrix();
  plane_pose.translation() = target;
  RenderList list;
  list.add(plane_shape(), plane_pose, {0.8f, 0.3f, 0.3f});
  EmulatedCamera camera(spec, 2024);
  camera.capture(list.items());
  PointCloud cloud;
  depth_to_points(camera.intrinsics(), camera.depth(), &camera.rgb(), spec.pose, 1, cloud);
  ASSERT_EQ(cloud.xyz.size(), camera.depth().mm.size());
  ASSERT_EQ(cloud.rgb.size(), cloud.xyz.size());
  double sum = 0, sum2 = 0;
  for (const auto& p : cloud.xyz) {
    const double dist = normal.dot(p.cast<double>() - target);
    sum += dist;
    sum2 += dist * dist;
  }
  const double mean = sum / cloud.xyz.size(), rms = std::sqrt(sum2 / cloud.xyz.size());
  const double sigma = std::sqrt(std::pow(depth_sigma(spec, d), 2) + 1e-6 / 12);
  std::printf("plane from the cloud: mean offset %.3f mm, rms %.3f mm (sigma %.3f mm)\n", 1e3 * mean,
              1e3 * rms, 1e3 * sigma);
  EXPECT_LT(std::abs(mean), 0.001);
  EXPECT_NEAR(rms / sigma, 1.0, 0.05);
  // Colours are those of the pixels, and the cloud is red.
  EXPECT_EQ(cloud.rgb[0][0], camera.rgb().data[0]);
  EXPECT_GT(cloud.rgb[100][0], cloud.rgb[100][1]);
  // Optical frame and subsampling: z is the reading, every 4th pixel.
  depth_to_points(camera.intrinsics(), camera.depth(), nullptr, Eigen::Isometry3d::Identity(), 4, cloud);
  EXPECT_EQ(cloud.xyz.size(), std::size_t(80 * 60));
  EXPECT_TRUE(cloud.rgb.empty());
  EXPECT_FLOAT_EQ(cloud.xyz[0].z(), camera.depth().at(0, 0) * 0.001f);
  const Intrinsics& k = camera.intrinsics();
  EXPECT_NEAR(cloud.xyz[0].x(), (0 - k.cx) * cloud.xyz[0].z() / k.fx, 1e-6);
}

// ---------------------------------------------------------------------------------------------
// Messages

// A scene like kinect_obstacles: floor, table, a pink and a black obstacle, seen from a Kinect.
struct ObstacleScene {
  CameraSpec spec = kinect();
  RenderList list;
  int pink = -1, black = -1;
  ObstacleScene() {
    spec.pose = look_at({1.6, 0.0, 1.3}, {0.5, 0.0, 0.2});
    list.add(plane_shape(), Eigen::Isometry3d::Identity(), {0.55f, 0.5f, 0.45f});
    list.add(box_shape(0.4, 0.6, 0.02), translation(0.5, 0.0, 0.2), {0.75f, 0.7f, 0.6f});
    pink = list.add(box_shape(0.05, 0.05, 0.15), translation(0.5, 0.2, 0.37), {1.0f, 0.41f, 0.71f});
    black = list.add(sphere_shape(0.08), translation(0.45, -0.2, 0.3), {0.05f, 0.05f, 0.05f});
  }
};

TEST(Messages, RawRoundTripsAreExact) {
  ObstacleScene scene;
  EmulatedCamera camera(scene.spec, 1);
  camera.capture(scene.list.items());
  CameraSpec raw = scene.spec;
  raw.compress = false;

  image_t img;
  fill_image_msg(raw, camera.rgb(), 1234, 5, img);
  EXPECT_EQ(img.encoding, "rgb8");
  EXPECT_EQ(img.row_stride, 3 * 320);
  EXPECT_EQ(img.size, 320 * 240 * 3);
  EXPECT_EQ(img.frame, "kinect_rgb_optical");
  EXPECT_EQ(img.utime, 1234);
  EXPECT_EQ(img.seq, 5);
  EXPECT_EQ(img.fx, camera.intrinsics().fx);
  // Through LCM's own encoding.
  std::vector<std::uint8_t> wire(img.getEncodedSize());
  ASSERT_EQ(img.encode(wire.data(), 0, int(wire.size())), int(wire.size()));
  image_t back;
  ASSERT_EQ(back.decode(wire.data(), 0, int(wire.size())), int(wire.size()));
  RgbImage rgb;
  ASSERT_TRUE(decode_image_msg(back, rgb));
  EXPECT_EQ(rgb.data, camera.rgb().data);

  depth_image_t dm;
  CameraSpec uncompressed = scene.spec;
  uncompressed.compress = false;
  fill_depth_msg(uncompressed, camera.depth(), 1234, 6, dm);
  EXPECT_EQ(dm.encoding, "mono16");
  EXPECT_EQ(dm.row_stride, 640);
  EXPECT_EQ(dm.size, 320 * 240 * 2);
  EXPECT_EQ(dm.frame, "kinect_depth_optical");
  // Little-endian as documented: pixel (col, row) = data[i] | data[i + 1] << 8.
  int col = 0, row = 150;
  while (col < 319 && camera.depth().at(col, row) <= 255) ++col;
  ASSERT_GT(camera.depth().at(col, row), 255) << "a reading with a non-zero high byte";
  const std::size_t i = std::size_t(row) * dm.row_stride + 2 * col;
  EXPECT_EQ(dm.data[i] | (dm.data[i + 1] << 8), camera.depth().at(col, row));
  DepthImageMm mm;
  ASSERT_TRUE(decode_depth_msg(dm, mm));
  EXPECT_EQ(mm.mm, camera.depth().mm);
  dm.size -= 2;
  EXPECT_FALSE(decode_depth_msg(dm, mm));
  // Compressed: a lossless PNG of the same pixels, a fraction of the size.
  CameraSpec png = scene.spec;
  png.compress = true;
  depth_image_t dp;
  fill_depth_msg(png, camera.depth(), 1234, 7, dp);
  EXPECT_EQ(dp.encoding, "png");
  EXPECT_LT(dp.size, 320 * 240 * 2 / 2);
  DepthImageMm from_png;
  ASSERT_TRUE(decode_depth_msg(dp, from_png));
  EXPECT_EQ(from_png.mm, camera.depth().mm);
  dp.encoding = "zstd";
  EXPECT_FALSE(decode_depth_msg(dp, from_png));
}

TEST(Messages, JpegAndPngCompression) {
  ObstacleScene scene;
  EmulatedCamera camera(scene.spec, 1);
  camera.capture(scene.list.items());

  image_t img;
  fill_image_msg(scene.spec, camera.rgb(), 0, 0, img);  // spec.compress: jpeg
  EXPECT_EQ(img.encoding, "jpeg");
  EXPECT_EQ(img.row_stride, 0);
  EXPECT_EQ(img.size, int(img.data.size()));
  RgbImage rgb;
  ASSERT_TRUE(decode_image_msg(img, rgb));
  ASSERT_EQ(rgb.width, 320);
  double abs_err = 0;
  for (std::size_t k = 0; k < rgb.data.size(); ++k) abs_err += std::abs(int(rgb.data[k]) - int(camera.rgb().data[k]));
  abs_err /= rgb.data.size();
  EXPECT_LT(abs_err, 3.0) << "mean |error| of the decoded JPEG, levels";

  const std::vector<std::uint8_t> png = encode_depth_png(camera.depth());
  DepthImageMm back;
  ASSERT_TRUE(decode_depth_png(png, back));
  EXPECT_EQ(back.width, 320);
  EXPECT_EQ(back.height, 240);
  EXPECT_EQ(back.mm, camera.depth().mm) << "16-bit PNG must be lossless";
  EXPECT_FALSE(decode_depth_png(std::vector<std::uint8_t>(img.data.begin(), img.data.end()), back))
      << "a JPEG is not a 16-bit depth PNG";

  const std::size_t raw_rgb = 3 * 320 * 240, raw_depth = 2 * 320 * 240;
  const std::size_t png9 = encode_depth_png(camera.depth(), 9).size();
  std::printf("320x240 obstacle scene: RGB raw %zu B, JPEG q%d %zu B (%.1f%%, mean |err| %.2f levels); "
              "depth raw %zu B, PNG level 1 %zu B (%.1f%%), level 9 %zu B (%.1f%%)\n",
              raw_rgb, scene.spec.jpeg_quality, img.data.size(), 100.0 * img.data.size() / raw_rgb, abs_err,
              raw_depth, png.size(), 100.0 * png.size() / raw_depth, png9, 100.0 * png9 / raw_depth);
  EXPECT_LT(img.data.size(), raw_rgb / 4);
  EXPECT_LT(png.size(), raw_depth);
}

TEST(Messages, PointCloudMessage) {
  ObstacleScene scene;
  EmulatedCamera camera(scene.spec, 1);
  camera.capture(scene.list.items());
  point_cloud_t msg;
  camera.fill_points(77, 2, Eigen::Isometry3d::Identity(), "base_link", msg);
  EXPECT_EQ(msg.frame, "base_link");
  EXPECT_EQ(msg.utime, 77);
  EXPECT_EQ(msg.seq, 0);
  EXPECT_GT(msg.num_points, 160 * 120 / 2);
  EXPECT_EQ(msg.num_points, int(msg.xyz.size()));
  EXPECT_EQ(msg.num_colors, msg.num_points);
  for (const auto& p : msg.xyz) ASSERT_EQ(p.size(), 3u);
  for (const auto& c : msg.rgb) ASSERT_EQ(c.size(), 3u);
  // In base_link the floor is at z = 0 and nothing is below it (beyond the noise).
  double lowest = 1e9;
  for (const auto& p : msg.xyz) lowest = std::min(lowest, double(p[2]));
  EXPECT_GT(lowest, -0.06);
  EXPECT_LT(lowest, 0.02);
  std::vector<std::uint8_t> wire(msg.getEncodedSize());
  EXPECT_EQ(msg.encode(wire.data(), 0, int(wire.size())), int(wire.size()));
  camera.fill_points(78, 2, Eigen::Isometry3d::Identity(), "base_link", msg);
  EXPECT_EQ(msg.seq, 1);
}

// ---------------------------------------------------------------------------------------------
// Colours

TEST(Colours, PinkStaysPinkAndBlackStaysBlack) {
  // A pink sphere shows every orientation to the light; each of its pixels must keep the hue
  // of the base colour (hot pink, 330 deg) and a high saturation, in the raw image and, away
  // from the outline, after JPEG.
  ObstacleScene scene;
  scene.list.add(sphere_shape(0.1), translation(0.6, 0.0, 0.45), {1.0f, 0.41f, 0.71f});
  EmulatedCamera camera(scene.spec, 1);
  camera.capture(scene.list.items());
  image_t img;
  fill_image_msg(scene.spec, camera.rgb(), 0, 0, img);
  RgbImage jpeg;
  ASSERT_TRUE(decode_image_msg(img, jpeg));

  // Pixels of the pink things and of the black sphere, from a render with flat colour codes.
  RenderList codes;
  for (std::size_t k = 0; k < scene.list.items().size(); ++k) {
    const RenderItem& it = scene.list.items()[k];
    codes.add_mesh(*it.mesh, it.pose, Eigen::Vector3f(0.0f, 0.0f, 0.0f));
  }
  codes.set_color(scene.pink, {1.0f, 0.0f, 0.0f});
  codes.set_color(int(scene.list.items().size()) - 1, {1.0f, 0.0f, 0.0f});
  codes.set_color(scene.black, {0.0f, 1.0f, 0.0f});
  Rasteriser raster(scene.spec);
  RgbImage code;
  DepthImage ignored;
  raster.render(codes.items(), code, ignored);
  const int w = code.width, h = code.height;
  auto is = [&](int c, int r, int ch) { return code.at(c, r)[ch] > 40; };
  double hue_min = 360, hue_max = 0, sat_min = 1, v_min = 1;
  int pink_pixels = 0, interior = 0, black_pixels = 0;
  double jpeg_worst = 0;
  for (int r = 2; r + 2 < h; ++r)
    for (int c = 2; c + 2 < w; ++c) {
      double hh, s, v;
      if (is(c, r, 0)) {
        rgb_to_hsv(camera.rgb().at(c, r), hh, s, v);
        ++pink_pixels;
        hue_min = std::min(hue_min, hh);
        hue_max = std::max(hue_max, hh);
        sat_min = std::min(sat_min, s);
        v_min = std::min(v_min, v);
        bool inner = true;
        for (int dr = -2; dr <= 2; ++dr)
          for (int dc = -2; dc <= 2; ++dc) inner &= is(c + dc, r + dr, 0);
        if (inner) {
          ++interior;
          rgb_to_hsv(jpeg.at(c, r), hh, s, v);
          jpeg_worst = std::max(jpeg_worst, std::abs(hh - 330.0));
        }
      } else if (is(c, r, 1)) {
        ++black_pixels;
        rgb_to_hsv(camera.rgb().at(c, r), hh, s, v);
        EXPECT_LT(v, 0.06) << "black obstacle at " << c << "," << r;
      }
    }
  std::printf("pink: %d pixels, hue %.1f..%.1f deg, saturation >= %.2f, value >= %.2f; after JPEG "
              "(%d interior pixels) max |hue - 330| = %.1f deg; black: %d pixels\n",
              pink_pixels, hue_min, hue_max, sat_min, v_min, interior, jpeg_worst, black_pixels);
  EXPECT_GT(pink_pixels, 300);
  EXPECT_GT(black_pixels, 100);
  EXPECT_GE(hue_min, 327.0);
  EXPECT_LE(hue_max, 333.0);
  EXPECT_GT(sat_min, 0.55);
  EXPECT_GE(v_min, Rasteriser::kAmbient - 0.01);  // the shadow side is still bright enough
  EXPECT_LT(jpeg_worst, 12.0);
}

// ---------------------------------------------------------------------------------------------
// The human

constexpr double kHumanDistance = 3.0;  // m in front of the camera, which sees all of the body

HumanSpec human_spec(const std::string& motion) {
  HumanSpec h;
  h.present = true;
  h.position = {kHumanDistance, 0.0, 0.0};
  h.heading = kPi;  // facing the camera at the origin of the world, looking along +x
  h.motion = motion;
  h.period = 4.0;
  h.skeleton_noise = 0.0;
  h.latency = 0.1;
  return h;
}

// A Kinect at 1 m height looking along the world x axis at the human.
CameraSpec human_camera() {
  CameraSpec spec = kinect();
  spec.pose = look_at({0.0, 0.0, 1.0}, {kHumanDistance, 0.0, 1.0});
  return spec;
}

TEST(Human, TwentyNamedJointsAndRigidLimbs) {
  const auto& names = skeleton_joint_names();
  EXPECT_EQ(names.size(), 20u);
  EXPECT_EQ(std::set<std::string>(names.begin(), names.end()).size(), 20u);
  EXPECT_EQ(names[0], "hip_center");
  EXPECT_EQ(names[3], "head");
  EXPECT_EQ(names[7], "hand_left");
  EXPECT_EQ(names[11], "hand_right");
  EXPECT_EQ(names[19], "foot_right");
  const std::pair<SkeletonJoint, SkeletonJoint> limbs[] = {
      {SkeletonJoint::kShoulderRight, SkeletonJoint::kElbowRight},
      {SkeletonJoint::kElbowRight, SkeletonJoint::kWristRight},
      {SkeletonJoint::kElbowLeft, SkeletonJoint::kWristLeft},
      {SkeletonJoint::kHipLeft, SkeletonJoint::kKneeLeft},
      {SkeletonJoint::kKneeRight, SkeletonJoint::kAnkleRight},
      {SkeletonJoint::kHipCenter, SkeletonJoint::kHead}};
  for (const char* motion : {"wave", "walk", "reach", "imitate", "still"}) {
    const ScriptedHuman human(human_spec(motion));
    const auto rest = human.joints_at(0.0);
    double travel = 0;
    for (double t = 0.0; t < 4.0; t += 0.05) {
      const auto j = human.joints_at(t);
      for (auto [a, b] : limbs)
        ASSERT_NEAR((j[int(a)] - j[int(b)]).norm(), (rest[int(a)] - rest[int(b)]).norm(), 1e-9) << motion;
      for (const auto& p : j) ASSERT_GT(p.z(), -0.01) << motion << ": below the floor";
      for (int k = 0; k < kNumSkeletonJoints; ++k) travel = std::max(travel, (j[k] - rest[k]).norm());
    }
    if (std::string(motion) == "still") EXPECT_EQ(travel, 0.0);
    else EXPECT_GT(travel, 0.15) << motion;
  }
  // Waving: the right hand is above the head at some time, the left one stays low.
  const ScriptedHuman wave(human_spec("wave"));
  const auto j = wave.joints_at(1.0);
  EXPECT_GT(j[int(SkeletonJoint::kHandRight)].z(), j[int(SkeletonJoint::kHead)].z() - 0.15);
  EXPECT_LT(j[int(SkeletonJoint::kHandLeft)].z(), j[int(SkeletonJoint::kHipCenter)].z());
  // Heading pi (facing -x, towards the camera): the human's left is the world's -y.
  EXPECT_LT(j[int(SkeletonJoint::kShoulderLeft)].y(), 0.0);
  EXPECT_THROW(ScriptedHuman(human_spec("dance")), std::invalid_argument);
}

TEST(Human, SkeletonIsLateByTheLatency) {
  HumanSpec spec = human_spec("wave");
  spec.period = 1.0;  // one wave a second: the hand moves about 1 m/s at mid-swing
  const ScriptedHuman human(spec);
  RenderList list;
  const int first = human.add_to(list);
  EmulatedCamera camera(human_camera(), 5);
  std::mt19937 rng(1);
  skeleton_t msg;
  const double t = 2.02;
  human.update(list, first, t);
  camera.capture(list.items());
  ASSERT_TRUE(human.fill_skeleton_msg(t, 2020000, 39, camera, Eigen::Isometry3d::Identity(), "world", rng, msg));
  EXPECT_EQ(msg.num_joints, 20);
  EXPECT_EQ(msg.joint_names[3], "head");
  EXPECT_EQ(msg.utime, 2020000);
  EXPECT_EQ(msg.seq, 39);
  EXPECT_EQ(msg.frame, "world");
  const auto late = human.joints_at(t - spec.latency), now = human.joints_at(t);
  double moved = 0;
  for (int k = 0; k < 20; ++k) {
    for (int a = 0; a < 3; ++a) ASSERT_NEAR(msg.positions[k][a], late[k][a], 1e-12);
    moved = std::max(moved, (now[k] - late[k]).norm());
  }
  EXPECT_GT(moved, 0.05) << "the hand moves in 0.1 s, so the latency is visible";
  // In the optical frame the same points, transformed.
  ASSERT_TRUE(human.fill_skeleton_msg(t, 0, 0, camera, rng, msg));
  EXPECT_EQ(msg.frame, "kinect_depth_optical");
  const Eigen::Vector3d head = camera.pose().inverse() * late[3];
  for (int a = 0; a < 3; ++a) EXPECT_NEAR(msg.positions[3][a], head[a], 1e-12);
  EXPECT_NEAR(msg.positions[3][2], kHumanDistance, 0.05);
  for (int k = 0; k < 20; ++k) EXPECT_EQ(msg.confidence[k], kJointTracked) << msg.joint_names[k];
  // Encodes.
  std::vector<std::uint8_t> wire(msg.getEncodedSize());
  EXPECT_EQ(msg.encode(wire.data(), 0, int(wire.size())), int(wire.size()));
}

TEST(Human, NoiseLevelMatches) {
  HumanSpec spec = human_spec("walk");
  spec.skeleton_noise = 0.01;
  const ScriptedHuman human(spec);
  EmulatedCamera camera(human_camera(), 5);
  std::mt19937 rng(42);
  skeleton_t msg;
  double sum = 0, sum2 = 0;
  int n = 0;
  for (int frame = 0; frame < 300; ++frame) {
    const double t = frame / 30.0;
    ASSERT_TRUE(human.fill_skeleton_msg(t, 0, frame, camera, Eigen::Isometry3d::Identity(), "world", rng, msg));
    const auto truth = human.joints_at(t - spec.latency);
    for (int k = 0; k < 20; ++k)
      for (int a = 0; a < 3; ++a) {
        const double e = msg.positions[k][a] - truth[k][a];
        sum += e;
        sum2 += e * e;
        ++n;
      }
  }
  const double mean = sum / n, sd = std::sqrt(sum2 / n - mean * mean);
  std::printf("skeleton noise: %d samples, mean %.4f mm, std %.3f mm (spec %.1f mm)\n", n, 1e3 * mean,
              1e3 * sd, 1e3 * spec.skeleton_noise);
  EXPECT_NEAR(sd / spec.skeleton_noise, 1.0, 0.05);
  EXPECT_LT(std::abs(mean), 0.001);
}

TEST(Human, ConfidenceAndTracking) {
  const ScriptedHuman human(human_spec("reach"));
  std::mt19937 rng(1);
  skeleton_t msg;
  // Camera looking away: not tracked, message untouched.
  CameraSpec away = human_camera();
  away.pose = look_at({0.0, 0.0, 1.0}, {-kHumanDistance, 0.0, 1.0});
  EmulatedCamera blind(away, 1);
  msg.num_joints = -7;
  EXPECT_FALSE(human.fill_skeleton_msg(1.0, 0, 0, blind, rng, msg));
  EXPECT_EQ(msg.num_joints, -7);
  // A camera that sees the upper body only: the feet are inferred.
  CameraSpec close = human_camera();
  close.pose = look_at({kHumanDistance - 1.3, 0.0, 1.4}, {kHumanDistance, 0.0, 1.2});
  EmulatedCamera cam(close, 1);
  RenderList list;
  const int first = human.add_to(list);
  human.update(list, first, 1.0);
  cam.capture(list.items());
  ASSERT_TRUE(human.fill_skeleton_msg(1.0, 0, 0, cam, rng, msg));
  EXPECT_EQ(msg.confidence[int(SkeletonJoint::kHead)], kJointTracked);
  EXPECT_EQ(msg.confidence[int(SkeletonJoint::kFootLeft)], kJointInferred);
  EXPECT_EQ(msg.confidence[int(SkeletonJoint::kFootRight)], kJointInferred);
  // A box between the camera and the human's legs: the knees are hidden.
  CameraSpec spec = human_camera();
  EmulatedCamera cam2(spec, 1);
  list.add(box_shape(0.05, 0.5, 0.35), translation(1.5, 0.0, 0.45), {0.5f, 0.5f, 0.5f});
  cam2.capture(list.items());
  ASSERT_TRUE(human.fill_skeleton_msg(1.0, 0, 0, cam2, rng, msg));
  EXPECT_EQ(msg.confidence[int(SkeletonJoint::kKneeLeft)], kJointInferred);
  EXPECT_EQ(msg.confidence[int(SkeletonJoint::kHead)], kJointTracked);
}

TEST(Human, AppearsInTheImages) {
  const ScriptedHuman human(human_spec("still"));
  RenderList list;
  const int first = human.add_to(list);
  EXPECT_EQ(int(list.items().size()) - first, ScriptedHuman::kNumBodyParts);
  EmulatedCamera camera(human_camera(), 1);
  human.update(list, first, 0.0);
  camera.capture(list.items());
  const auto j = human.joints_at(0.0);
  const Intrinsics& k = camera.intrinsics();
  auto check = [&](SkeletonJoint joint, double radius) {
    const Eigen::Vector3d p = camera.pose().inverse() * j[int(joint)];
    const int c = int(std::lround(k.fx * p.x() / p.z() + k.cx)), r = int(std::lround(k.fy * p.y() / p.z() + k.cy));
    ASSERT_TRUE(c >= 0 && r >= 0 && c < k.width && r < k.height);
    // The surface in front of the joint, within the tessellation's error.
    EXPECT_NEAR(camera.ideal_depth().at(c, r), p.z() - radius, 0.01) << int(joint);
  };
  check(SkeletonJoint::kHead, 0.10);
  check(SkeletonJoint::kSpine, 0.14);
  check(SkeletonJoint::kKneeLeft, 0.075);
  // Nothing else in the scene: the body covers a plausible area (about 0.45 x 1.7 m).
  std::size_t covered = 0;
  for (float z : camera.ideal_depth().z) covered += z > 0;
  const double expected_area = 0.45 * 1.7 * k.fx * k.fy / (kHumanDistance * kHumanDistance);
  EXPECT_GT(covered, 0.5 * expected_area);
  EXPECT_LT(covered, 1.5 * expected_area);
}

// ---------------------------------------------------------------------------------------------
// Determinism and allocations

TEST(Determinism, SameSeedSameImages) {
  ObstacleScene scene;
  const ScriptedHuman human(human_spec("wave"));
  const int first = human.add_to(scene.list);
  human.update(scene.list, first, 0.7);
  auto run = [&](std::uint32_t seed, DepthImageMm& depth, skeleton_t& skeleton) {
    EmulatedCamera camera(human_camera(), seed);  // sees the human and the obstacles
    camera.set_rgb_noise(2.0);
    camera.capture(scene.list.items());
    camera.capture(scene.list.items());  // second frame: the generator has moved on
    depth = camera.depth();
    std::mt19937 rng(seed);
    HumanSpec hs = human_spec("wave");
    hs.skeleton_noise = 0.01;
    ScriptedHuman noisy(hs);
    EXPECT_TRUE(noisy.fill_skeleton_msg(0.7, 0, 0, camera, Eigen::Isometry3d::Identity(), "world", rng, skeleton));
    return camera.rgb().data;
  };
  DepthImageMm d1, d2, d3;
  skeleton_t s1, s2, s3;
  const auto rgb1 = run(11, d1, s1), rgb2 = run(11, d2, s2), rgb3 = run(12, d3, s3);
  EXPECT_EQ(d1.mm, d2.mm);
  EXPECT_EQ(rgb1, rgb2);
  EXPECT_EQ(s1.positions, s2.positions);
  EXPECT_NE(d1.mm, d3.mm);
  EXPECT_NE(rgb1, rgb3);
  EXPECT_NE(s1.positions, s3.positions);
}

// The sagittal angles of (3.2)-(3.3) of the left arm in the body frame (x forward, z up): the
// upper arm's and the forearm's directions, the second relative to the first.
std::pair<double, double> left_arm_angles(const ScriptedHuman::Joints& j) {
  const Eigen::Vector3d s = j[int(SkeletonJoint::kShoulderLeft)], e = j[int(SkeletonJoint::kElbowLeft)],
                        h = j[int(SkeletonJoint::kHandLeft)];
  const double q1 = std::atan2(e.z() - s.z(), e.x() - s.x());
  return {q1, std::atan2(h.z() - e.z(), h.x() - e.x()) - q1};
}

TEST(Human, ImitateMovesTheLeftArmLikeADemonstration) {
  HumanSpec spec = human_spec("imitate");
  const ScriptedHuman human(spec);
  const auto rest = human.body_joints_at(0.0);
  const double dt = 0.01;
  double peak_q1 = 0, peak_q2 = 0, y_min = 1e9, y_max = -1e9, q1_min = 1e9, q1_max = -1e9;
  auto [q1_prev, q2_prev] = left_arm_angles(rest);
  for (double t = dt; t < 30.0; t += dt) {
    const auto j = human.body_joints_at(t);
    // Only the left arm moves; the rest of the body stands as it stood.
    for (int k = 0; k < kNumSkeletonJoints; ++k) {
      if (k == int(SkeletonJoint::kElbowLeft) || k == int(SkeletonJoint::kWristLeft) || k == int(SkeletonJoint::kHandLeft))
        continue;
      ASSERT_NEAR((j[k] - rest[k]).norm(), 0.0, 1e-12) << skeleton_joint_names()[k] << " at " << t;
    }
    const auto [q1, q2] = left_arm_angles(j);
    peak_q1 = std::max(peak_q1, std::abs(q1 - q1_prev) / dt);
    peak_q2 = std::max(peak_q2, std::abs(q2 - q2_prev) / dt);
    q1_prev = q1;
    q2_prev = q2;
    q1_min = std::min(q1_min, q1);
    q1_max = std::max(q1_max, q1);
    const double y = j[int(SkeletonJoint::kHandLeft)].y();
    y_min = std::min(y_min, y);
    y_max = std::max(y_max, y);
  }
  std::printf("imitate: peak sagittal speeds %.2f (shoulder) and %.2f rad/s (elbow), shoulder angle %.2f .. %.2f rad, "
              "hand sideways %.0f mm\n", peak_q1, peak_q2, q1_min, q1_max, 1e3 * (y_max - y_min));
  // A person demonstrating: about a radian a second at the joints, not a crawl nor a throw.
  EXPECT_GT(peak_q1, 0.8);
  EXPECT_LT(peak_q1, 2.0);
  EXPECT_GT(peak_q2, 0.8);
  EXPECT_LT(peak_q2, 2.0);
  EXPECT_GT(q1_max - q1_min, 0.8) << "the shoulder sweeps a wide range";
  EXPECT_LT(q1_max, kPi / 2) << "the upper arm stays below vertical";
  EXPECT_GT(y_max - y_min, 0.03) << "the hand also moves sideways (abduction), for the kinematic scheme";
  // No common period: neither the nominal period nor a small multiple of it repeats the pose.
  for (double shift : {spec.period, 2 * spec.period, 3 * spec.period}) {
    double differs = 0;
    for (double t = 0; t < 10; t += 0.1) {
      differs = std::max(differs, (human.body_joints_at(t + shift)[int(SkeletonJoint::kHandLeft)] -
                                   human.body_joints_at(t)[int(SkeletonJoint::kHandLeft)]).norm());
    }
    EXPECT_GT(differs, 0.05) << "the motion repeats after " << shift << " s";
  }
}

TEST(Human, TruthIsTheUndelayedNoiseFreePose) {
  HumanSpec spec = human_spec("imitate");
  spec.skeleton_noise = 0.01;
  const ScriptedHuman human(spec);
  EmulatedCamera camera(human_camera(), 5);
  std::mt19937 rng(3);
  skeleton_t seen, truth;
  const double t = 3.7;
  ASSERT_TRUE(human.fill_skeleton_msg(t, 3700000, 111, camera, rng, seen));
  human.fill_truth_msg(t, 3700000, 111, camera.pose(), depth_frame_name(camera.spec()), truth);
  EXPECT_EQ(truth.utime, seen.utime);
  EXPECT_EQ(truth.seq, seen.seq);
  EXPECT_EQ(truth.frame, seen.frame);
  EXPECT_EQ(truth.joint_names, seen.joint_names);
  ASSERT_EQ(truth.num_joints, kNumSkeletonJoints);
  const auto now = human.joints_at(t);
  double seen_error = 0;
  for (int k = 0; k < kNumSkeletonJoints; ++k) {
    const Eigen::Vector3d p = camera.pose().inverse() * now[k];
    for (int a = 0; a < 3; ++a) ASSERT_NEAR(truth.positions[k][a], p[a], 1e-12) << k;
    EXPECT_EQ(truth.confidence[k], kJointTracked);
    const Eigen::Vector3d s(seen.positions[k][0], seen.positions[k][1], seen.positions[k][2]);
    seen_error = std::max(seen_error, (s - p).norm());
  }
  // The tracker's message is late and noisy; the truth is neither.
  EXPECT_GT(seen_error, 0.02);
}

TEST(Allocations, NoneAfterTheFirstFrame) {
  ObstacleScene scene;
  scene.spec.compress = false;  // OpenCV's PNG encoder allocates; the raw path must not
  const ScriptedHuman human(human_spec("walk"));
  const int first = human.add_to(scene.list);
  EmulatedCamera camera(scene.spec, 3);
  camera.set_rgb_noise(1.0);
  depth_image_t dm;
  camera.capture(scene.list.items());
  camera.fill_depth(0, dm);
  const long before = g_allocations.load();
  for (int frame = 1; frame <= 5; ++frame) {
    human.update(scene.list, first, frame / 30.0);
    camera.capture(scene.list.items());
    camera.fill_depth(frame, dm);
  }
  const long after = g_allocations.load();
  EXPECT_EQ(after - before, 0) << "allocations in 5 frames of render + sensor model + depth message";
}

}  // namespace
}  // namespace workcell::sim

// The emulated cameras of sim_bridge (the Kinect, or any pinhole depth camera of a scene):
// tessellation of the scene shapes, a software z-buffer rasteriser (Debian's Bullet has no
// renderer), the depth sensor model, point clouds, and the LCM image messages.
//
// Transport-free: nothing here publishes. The main loop renders, then fills messages and sends them.
//
// Frames: the camera's optical frame is x right, y down, z forward (CameraSpec::pose is that frame
// in the world). Pixel (col, row) is centred at image coordinates (u, v) = (col, row), so the
// projection of a point p in the optical frame is u = fx p.x / p.z + cx, v = fy p.y / p.z + cy.
// Depth is z in the optical frame (not the distance along the ray), as the Kinect reports it.
// The emulator renders RGB and depth from the same pinhole ("registered depth"): the frames
// <name>_rgb_optical and <name>_depth_optical of the messages coincide.
#pragma once

#include "scene.hpp"
#include "tessellate.hpp"

#include <Eigen/Core>
#include <Eigen/Geometry>

#include <array>
#include <cstdint>
#include <deque>
#include <random>
#include <string>
#include <vector>

namespace workcell {
struct image_t;
struct depth_image_t;
struct point_cloud_t;
}  // namespace workcell

namespace workcell::sim {

// ---------------------------------------------------------------------------------------------
// Geometry

// The pose of an optical frame (z forward, x right, y down) at `eye` looking at `target`, with
// image "up" (-y) as close to `up` as possible. Throws std::invalid_argument if eye == target or
// the view direction is parallel to up.
Eigen::Isometry3d look_at(const Eigen::Vector3d& eye, const Eigen::Vector3d& target,
                          const Eigen::Vector3d& up = Eigen::Vector3d::UnitZ());

// One thing to draw: a mesh (not owned), where it is, and its base colour (RGB 0..1).
struct RenderItem {
  const TriangleMesh* mesh = nullptr;
  Eigen::Isometry3d pose = Eigen::Isometry3d::Identity();  // object frame in the world
  Eigen::Vector3f color{0.6f, 0.6f, 0.6f};
};

// Owns tessellated meshes (stable addresses) and the render items that point to them. The main
// loop builds it once and updates the poses of movable things every frame.
class RenderList {
 public:
  // Returns the index of the new item.
  int add(const Shape& shape, const Eigen::Isometry3d& pose, const Eigen::Vector3f& color,
          int segments = kDefaultSegments);
  int add_mesh(TriangleMesh mesh, const Eigen::Isometry3d& pose, const Eigen::Vector3f& color);
  // Adds every scene object (in order) and returns the index of the first: object k is item
  // first + k.
  int add_objects(const std::vector<SceneObject>& objects, int segments = kDefaultSegments);
  void set_pose(int index, const Eigen::Isometry3d& pose) { items_.at(index).pose = pose; }
  void set_color(int index, const Eigen::Vector3f& color) { items_.at(index).color = color; }
  const std::vector<RenderItem>& items() const { return items_; }
  std::size_t triangle_count() const;

 private:
  std::deque<TriangleMesh> meshes_;  // a deque never moves its elements when it grows at the end
  std::vector<RenderItem> items_;
};

// ---------------------------------------------------------------------------------------------
// Images

struct Intrinsics {
  int width = 0, height = 0;
  double fx = 0, fy = 0, cx = 0, cy = 0;
};

// The pinhole of a camera spec; fx, fy, cx, cy of 0 are derived: fx = fy = (width / 2) /
// tan(horizontal_fov / 2) (square pixels), cx = (width - 1) / 2, cy = (height - 1) / 2.
// Throws std::invalid_argument for a non-positive size or field of view.
Intrinsics intrinsics_of(const CameraSpec& spec);

// "KINECT" -> "kinect_rgb_optical" / "kinect_depth_optical".
std::string rgb_frame_name(const CameraSpec& spec);
std::string depth_frame_name(const CameraSpec& spec);

struct RgbImage {
  int width = 0, height = 0;
  std::vector<std::uint8_t> data;  // rgb8: 3 bytes per pixel, red first, rows of 3 * width bytes
  const std::uint8_t* at(int col, int row) const { return &data[3 * (std::size_t(row) * width + col)]; }
};

// The ideal depth the rasteriser sees: z in metres, 0 where no surface is.
struct DepthImage {
  int width = 0, height = 0;
  std::vector<float> z;
  float at(int col, int row) const { return z[std::size_t(row) * width + col]; }
};

// What the sensor reports: millimetres, 0 = no reading.
struct DepthImageMm {
  int width = 0, height = 0;
  std::vector<std::uint16_t> mm;
  std::uint16_t at(int col, int row) const { return mm[std::size_t(row) * width + col]; }
};

// ---------------------------------------------------------------------------------------------
// Rasteriser

// Software z-buffer rasteriser for one pinhole camera. Triangles are culled when seen from
// behind, clipped at the near plane (kNearPlane in front of the camera; nothing else is clipped:
// the screen bounds limit the pixels visited), depth is perspective-correct (1/z interpolated
// linearly in the image, exact for planar triangles) and sampled at pixel centres. Colours are
// flat-shaded per triangle: ambient, a fixed directional light (Lambert) and a weaker light at the
// camera give the base colour times an intensity in [kAmbient, 1], i.e. a uniform scale of R, G
// and B, so the hue and saturation of the base colour stay as they are (pink stays pink; only
// 8-bit rounding moves them).
// After the first frame at a given scene size render() allocates nothing.
class Rasteriser {
 public:
  static constexpr double kNearPlane = 0.01;  // m
  static constexpr float kAmbient = 0.3f;
  static constexpr std::uint8_t kBackground[3] = {24, 24, 28};  // RGB where nothing is

  explicit Rasteriser(const CameraSpec& spec);

  void set_pose(const Eigen::Isometry3d& camera_in_world) { pose_ = camera_in_world; }
  const Eigen::Isometry3d& pose() const { return pose_; }
  const Intrinsics& intrinsics() const { return k_; }
  // Direction towards the (directional) light, in the world; normalised here.
  void set_light_direction(const Eigen::Vector3d& towards_light);

  // Draws the items into rgb and depth (resized to the camera's size on the first call).
  void render(const std::vector<RenderItem>& items, RgbImage& rgb, DepthImage& depth);
  void render(const RenderItem* items, std::size_t count, RgbImage& rgb, DepthImage& depth);

  // Triangles that reached the pixel loop in the last render (after culling and clipping).
  std::size_t triangles_drawn() const { return drawn_; }

 private:
  struct CamVertex { float x, y, z; };
  void draw_triangle(const CamVertex& a, const CamVertex& b, const CamVertex& c,
                     const std::uint8_t color[3]);
  void raster(const double u[3], const double v[3], const double w[3], const std::uint8_t color[3]);

  Intrinsics k_;
  Eigen::Isometry3d pose_;
  Eigen::Vector3d light_world_;
  Eigen::Vector3f light_cam_ = Eigen::Vector3f::UnitZ();  // light_world_ in the optical frame
  std::vector<CamVertex> cam_;    // vertices of the current item in the optical frame
  std::vector<float> inv_z_;      // z-buffer of 1/z (0 = empty)
  std::uint8_t* rgb_ = nullptr;   // target of the current render
  std::size_t drawn_ = 0;
};

// ---------------------------------------------------------------------------------------------
// Sensor model

// Gaussian samples N(0, 1) from a std::mt19937 by the ziggurat method (Marsaglia and Tsang,
// 128 layers): one 32-bit draw per sample almost always (7 bits pick the layer, 1 the sign, 24 the
// position), exact in distribution including the tail. Written out here, rather than
// std::normal_distribution, because that is slower and implementation-defined: with this one a
// seed gives the same images with any standard library (up to the last bit of the C library's
// exp and log, which the rare slow paths call).
class NormalSampler {
 public:
  float operator()(std::mt19937& rng);
};

// A pixel lies on a depth discontinuity when a 4-neighbour has no surface or its depth differs by
// more than kEdgeJumpAbs + kEdgeJumpRel * (the nearer depth). The threshold is well above the
// step between neighbours on a plane seen at up to about 80 degrees incidence.
constexpr double kEdgeJumpAbs = 0.02;  // m
constexpr double kEdgeJumpRel = 0.03;  // per m of depth

// Per pixel of a surface (ideal z > 0): a pixel on a discontinuity reads 0 with probability
// spec.edge_dropout; a pixel whose true depth is outside [min_range, max_range] reads 0; else
// z + N(0, sigma(z)^2), sigma(z) = noise_a + noise_b z^2, rounded to millimetres (>= 1 mm).
// The random numbers come from rng in a fixed order (rows, then columns): the same seed and the
// same image give the same result. `out` is resized on the first call only.
void apply_depth_sensor_model(const CameraSpec& spec, const DepthImage& ideal, std::mt19937& rng,
                              DepthImageMm& out);

// sigma(z) of the spec's noise model, metres.
inline double depth_sigma(const CameraSpec& spec, double z) { return spec.noise_a + spec.noise_b * z * z; }

// True where apply_depth_sensor_model considers a pixel part of a discontinuity.
bool on_depth_edge(const DepthImage& ideal, int col, int row);

// Adds N(0, sigma^2) (in 8-bit levels) to every channel, clamped to 0..255.
void add_rgb_noise(RgbImage& image, double sigma_levels, std::mt19937& rng);

// ---------------------------------------------------------------------------------------------
// Point clouds

struct PointCloud {
  std::vector<Eigen::Vector3f> xyz;
  std::vector<std::array<std::uint8_t, 3>> rgb;  // empty, or one per point
};

// Back-projects every `step`-th pixel (in both directions) with a reading: p = (z (u - cx) / fx,
// z (v - cy) / fy, z) in the optical frame, then optical_to_frame * p (the identity for points
// in the optical frame; camera pose for the world). With rgb (same size as depth), each point
// gets the colour of its pixel.
void depth_to_points(const Intrinsics& k, const DepthImageMm& depth, const RgbImage* rgb,
                     const Eigen::Isometry3d& optical_to_frame, int step, PointCloud& out);

// ---------------------------------------------------------------------------------------------
// LCM messages (filling and, for tests and tools, reading back)

// KINECT_RGB: encoding "jpeg" (spec.jpeg_quality) when spec.compress, else "rgb8" (row_stride
// 3 * width). frame rgb_frame_name(spec), intrinsics of the spec.
void fill_image_msg(const CameraSpec& spec, const RgbImage& image, std::int64_t utime,
                    std::int64_t seq, image_t& msg);

// KINECT_DEPTH: encoding "png" (lossless 16-bit PNG) when spec.compress, else "mono16", raw uint16
// little-endian millimetres with row_stride 2 * width. frame depth_frame_name(spec).
void fill_depth_msg(const CameraSpec& spec, const DepthImageMm& depth, std::int64_t utime,
                    std::int64_t seq, depth_image_t& msg);

// KINECT_POINTS: float xyz, rgb when the cloud has colours.
void fill_point_cloud_msg(const PointCloud& cloud, std::int64_t utime, std::int64_t seq,
                          const std::string& frame, point_cloud_t& msg);

// Decodes "rgb8", "bgr8", "rgba8", "mono8" (grey to RGB) and "jpeg". False for anything else or
// inconsistent sizes.
bool decode_image_msg(const image_t& msg, RgbImage& out);
// Decodes "mono16" and "png"; false for another encoding or inconsistent sizes.
bool decode_depth_msg(const depth_image_t& msg, DepthImageMm& out);

// Lossless 16-bit greyscale PNG of a depth image (zlib level 0..9) and back. decode returns false
// for data that is not a 16-bit single-channel PNG.
std::vector<std::uint8_t> encode_depth_png(const DepthImageMm& depth, int level = 1);
bool decode_depth_png(const std::vector<std::uint8_t>& png, DepthImageMm& out);

// ---------------------------------------------------------------------------------------------
// One emulated camera: rasteriser, buffers, noise and frame counters together.

class EmulatedCamera {
 public:
  EmulatedCamera(const CameraSpec& spec, std::uint32_t seed);

  const CameraSpec& spec() const { return spec_; }
  const Intrinsics& intrinsics() const { return raster_.intrinsics(); }
  // For a camera that moves (e.g. on the robot); the default is spec.pose.
  void set_pose(const Eigen::Isometry3d& camera_in_world) { raster_.set_pose(camera_in_world); }
  const Eigen::Isometry3d& pose() const { return raster_.pose(); }

  // Renders, then applies the depth sensor model (and RGB noise of rgb_noise_levels, default 0).
  void capture(const std::vector<RenderItem>& items);
  void set_rgb_noise(double sigma_levels) { rgb_noise_ = sigma_levels; }

  const RgbImage& rgb() const { return rgb_; }
  const DepthImage& ideal_depth() const { return ideal_; }
  const DepthImageMm& depth() const { return depth_; }

  // Messages of the last capture, seq counting per channel from 0.
  void fill_rgb(std::int64_t utime, image_t& msg) { fill_image_msg(spec_, rgb_, utime, rgb_seq_++, msg); }
  void fill_depth(std::int64_t utime, depth_image_t& msg) {
    fill_depth_msg(spec_, depth_, utime, depth_seq_++, msg);
  }
  // Cloud of every step-th pixel in the frame `frame`, whose pose in the world is frame_in_world
  // (identity and "world"/"base_link" when the world is base_link; pose() and
  // depth_frame_name(spec) for the optical frame).
  void fill_points(std::int64_t utime, int step, const Eigen::Isometry3d& frame_in_world,
                   const std::string& frame, point_cloud_t& msg);

 private:
  CameraSpec spec_;
  Rasteriser raster_;
  std::mt19937 rng_;
  double rgb_noise_ = 0.0;
  RgbImage rgb_;
  DepthImage ideal_;
  DepthImageMm depth_;
  PointCloud cloud_;
  std::int64_t rgb_seq_ = 0, depth_seq_ = 0, points_seq_ = 0;
};

}  // namespace workcell::sim

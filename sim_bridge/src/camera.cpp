// The emulated cameras: tessellation, rasteriser, sensor model, point clouds, messages
// (camera.hpp says what each part does).
#include "camera.hpp"

#include "workcell/depth_image_t.hpp"
#include "workcell/image_t.hpp"
#include "workcell/point_cloud_t.hpp"

#include <opencv2/core.hpp>
#include <opencv2/imgcodecs.hpp>

#include <algorithm>
#include <cctype>
#include <cmath>
#include <cstring>
#include <stdexcept>

namespace workcell::sim {

namespace {

constexpr double kPi = 3.14159265358979323846;

inline float uniform01(std::mt19937& rng) {  // [0, 1), 24 bits
  return static_cast<float>(rng() >> 8) * (1.0f / 16777216.0f);
}

inline std::uint8_t clamp_u8(float value) {
  return static_cast<std::uint8_t>(std::clamp(std::lround(value), 0L, 255L));
}

}  // namespace

// ---------------------------------------------------------------------------------------------


Eigen::Isometry3d look_at(const Eigen::Vector3d& eye, const Eigen::Vector3d& target,
                          const Eigen::Vector3d& up) {
  const Eigen::Vector3d forward = target - eye;
  if (forward.norm() < 1e-12) throw std::invalid_argument("look_at: eye and target coincide");
  const Eigen::Vector3d z = forward.normalized();
  const Eigen::Vector3d x_raw = z.cross(up);  // right = forward x up
  if (x_raw.norm() < 1e-9) throw std::invalid_argument("look_at: view direction parallel to up");
  const Eigen::Vector3d x = x_raw.normalized();
  const Eigen::Vector3d y = z.cross(x);  // down
  Eigen::Isometry3d pose = Eigen::Isometry3d::Identity();
  pose.linear().col(0) = x;
  pose.linear().col(1) = y;
  pose.linear().col(2) = z;
  pose.translation() = eye;
  return pose;
}

int RenderList::add_mesh(TriangleMesh mesh, const Eigen::Isometry3d& pose,
                         const Eigen::Vector3f& color) {
  meshes_.push_back(std::move(mesh));
  items_.push_back(RenderItem{&meshes_.back(), pose, color});
  return static_cast<int>(items_.size()) - 1;
}

int RenderList::add(const Shape& shape, const Eigen::Isometry3d& pose,
                    const Eigen::Vector3f& color, int segments) {
  return add_mesh(tessellate(shape, segments), pose, color);
}

int RenderList::add_objects(const std::vector<SceneObject>& objects, int segments) {
  const int first = static_cast<int>(items_.size());
  for (const SceneObject& object : objects) add(object.shape, object.pose, object.color, segments);
  return first;
}

std::size_t RenderList::triangle_count() const {
  std::size_t n = 0;
  for (const RenderItem& item : items_) n += item.mesh ? item.mesh->triangles.size() : 0;
  return n;
}

// ---------------------------------------------------------------------------------------------

Intrinsics intrinsics_of(const CameraSpec& spec) {
  if (spec.width <= 0 || spec.height <= 0)
    throw std::invalid_argument("camera " + spec.name + ": image size must be positive");
  Intrinsics k;
  k.width = spec.width;
  k.height = spec.height;
  double f = spec.fx;
  if (f <= 0.0) {
    if (!(spec.horizontal_fov_deg > 0.0 && spec.horizontal_fov_deg < 180.0))
      throw std::invalid_argument("camera " + spec.name + ": horizontal_fov_deg must be in (0, 180)");
    f = 0.5 * spec.width / std::tan(0.5 * spec.horizontal_fov_deg * kPi / 180.0);
  }
  k.fx = f;
  k.fy = spec.fy > 0.0 ? spec.fy : f;
  k.cx = spec.cx > 0.0 ? spec.cx : 0.5 * (spec.width - 1);
  k.cy = spec.cy > 0.0 ? spec.cy : 0.5 * (spec.height - 1);
  return k;
}

namespace {
// out = lower(spec.name) + suffix, built in place: no allocation once out has the capacity.
void set_frame_name(std::string& out, const CameraSpec& spec, const char* suffix) {
  out.assign(spec.name);
  for (char& ch : out) ch = static_cast<char>(std::tolower(static_cast<unsigned char>(ch)));
  out.append(suffix);
}
}  // namespace

std::string rgb_frame_name(const CameraSpec& spec) {
  std::string s;
  set_frame_name(s, spec, "_rgb_optical");
  return s;
}
std::string depth_frame_name(const CameraSpec& spec) {
  std::string s;
  set_frame_name(s, spec, "_depth_optical");
  return s;
}

// ---------------------------------------------------------------------------------------------

Rasteriser::Rasteriser(const CameraSpec& spec) : k_(intrinsics_of(spec)), pose_(spec.pose) {
  set_light_direction(Eigen::Vector3d(0.4, 0.3, 1.0));  // from above, in front-left of the cell
}

void Rasteriser::set_light_direction(const Eigen::Vector3d& towards_light) {
  if (towards_light.norm() < 1e-12) throw std::invalid_argument("light direction is zero");
  light_world_ = towards_light.normalized();
}

void Rasteriser::render(const std::vector<RenderItem>& items, RgbImage& rgb, DepthImage& depth) {
  render(items.data(), items.size(), rgb, depth);
}

namespace {
// Intensity = kAmbient + kDiffuse * max(0, n.l) + kHeadlight * (n.v): at most 1, at least kAmbient
// for every triangle facing the camera.
constexpr float kDiffuse = 0.5f;
constexpr float kHeadlight = 1.0f - Rasteriser::kAmbient - kDiffuse;
}  // namespace

void Rasteriser::render(const RenderItem* items, std::size_t count, RgbImage& rgb,
                        DepthImage& depth) {
  const int w = k_.width, h = k_.height;
  const std::size_t n = static_cast<std::size_t>(w) * h;
  rgb.width = depth.width = w;
  rgb.height = depth.height = h;
  rgb.data.resize(3 * n);
  depth.z.resize(n);
  inv_z_.assign(n, 0.0f);
  for (std::size_t i = 0; i < n; ++i) std::memcpy(&rgb.data[3 * i], kBackground, 3);
  rgb_ = rgb.data.data();
  drawn_ = 0;

  const Eigen::Isometry3d world_to_cam = pose_.inverse();
  light_cam_ = (world_to_cam.linear() * light_world_).cast<float>();

  for (std::size_t it = 0; it < count; ++it) {
    const RenderItem& item = items[it];
    if (!item.mesh || item.mesh->triangles.empty()) continue;
    const Eigen::Isometry3d cam_from_obj = world_to_cam * item.pose;
    const Eigen::Matrix3f r = cam_from_obj.linear().cast<float>();
    const Eigen::Vector3f t = cam_from_obj.translation().cast<float>();
    const auto& verts = item.mesh->vertices;
    if (cam_.size() < verts.size()) cam_.resize(verts.size());
    for (std::size_t i = 0; i < verts.size(); ++i) {
      const Eigen::Vector3f p = r * verts[i] + t;
      cam_[i] = {p.x(), p.y(), p.z()};
    }
    const Eigen::Vector3f base = item.color.cwiseMax(0.0f).cwiseMin(1.0f) * 255.0f;
    const int nv = static_cast<int>(verts.size());
    for (const auto& tri : item.mesh->triangles) {
      if (tri[0] < 0 || tri[1] < 0 || tri[2] < 0 || tri[0] >= nv || tri[1] >= nv || tri[2] >= nv)
        continue;
      const CamVertex& a = cam_[tri[0]];
      const CamVertex& b = cam_[tri[1]];
      const CamVertex& c = cam_[tri[2]];
      // Face normal (outward for counter-clockwise winding) and back-face culling: the camera is
      // at the origin, so the triangle faces it when n . a < 0.
      const Eigen::Vector3f pa(a.x, a.y, a.z);
      const Eigen::Vector3f nrm = (Eigen::Vector3f(b.x, b.y, b.z) - pa)
                                      .cross(Eigen::Vector3f(c.x, c.y, c.z) - pa);
      const float facing = -nrm.dot(pa);
      if (!(facing > 0.0f)) continue;
      const float len = nrm.norm();
      const float cos_light = std::max(0.0f, nrm.dot(light_cam_) / len);
      const float cos_view = std::min(1.0f, facing / (len * pa.norm()));
      const float intensity = std::min(1.0f, kAmbient + kDiffuse * cos_light + kHeadlight * cos_view);
      const std::uint8_t color[3] = {clamp_u8(base.x() * intensity), clamp_u8(base.y() * intensity),
                                     clamp_u8(base.z() * intensity)};
      draw_triangle(a, b, c, color);
    }
  }

  for (std::size_t i = 0; i < n; ++i) depth.z[i] = inv_z_[i] > 0.0f ? 1.0f / inv_z_[i] : 0.0f;
  rgb_ = nullptr;
}

void Rasteriser::draw_triangle(const CamVertex& a, const CamVertex& b, const CamVertex& c,
                               const std::uint8_t color[3]) {
  const float near = static_cast<float>(kNearPlane);
  const CamVertex in[3] = {a, b, c};
  CamVertex poly[4];
  int np = 0;
  if (a.z >= near && b.z >= near && c.z >= near) {
    poly[0] = a, poly[1] = b, poly[2] = c;
    np = 3;
  } else if (a.z < near && b.z < near && c.z < near) {
    return;
  } else {
    // Sutherland-Hodgman against z = near: a triangle becomes a triangle or a quad.
    for (int i = 0; i < 3; ++i) {
      const CamVertex& p = in[i];
      const CamVertex& q = in[(i + 1) % 3];
      const bool p_in = p.z >= near, q_in = q.z >= near;
      if (p_in) poly[np++] = p;
      if (p_in != q_in) {
        const float s = (near - p.z) / (q.z - p.z);
        poly[np++] = {p.x + s * (q.x - p.x), p.y + s * (q.y - p.y), near};
      }
    }
  }
  double u[4], v[4], w[4];
  for (int i = 0; i < np; ++i) {
    w[i] = 1.0 / poly[i].z;
    u[i] = k_.fx * poly[i].x * w[i] + k_.cx;
    v[i] = k_.fy * poly[i].y * w[i] + k_.cy;
  }
  for (int i = 1; i + 1 < np; ++i) {
    const double tu[3] = {u[0], u[i], u[i + 1]}, tv[3] = {v[0], v[i], v[i + 1]},
                 tw[3] = {w[0], w[i], w[i + 1]};
    raster(tu, tv, tw, color);
  }
}

void Rasteriser::raster(const double u_in[3], const double v_in[3], const double w_in[3],
                        const std::uint8_t color[3]) {
  double u[3] = {u_in[0], u_in[1], u_in[2]}, v[3] = {v_in[0], v_in[1], v_in[2]},
         w[3] = {w_in[0], w_in[1], w_in[2]};
  double area = (u[1] - u[0]) * (v[2] - v[0]) - (u[2] - u[0]) * (v[1] - v[0]);
  if (!(std::abs(area) > 1e-12)) return;
  if (area < 0.0) {
    std::swap(u[1], u[2]);
    std::swap(v[1], v[2]);
    std::swap(w[1], w[2]);
    area = -area;
  }
  const int width = k_.width, height = k_.height;
  const double vmin = std::min({v[0], v[1], v[2]}), vmax = std::max({v[0], v[1], v[2]});
  const double umin = std::min({u[0], u[1], u[2]}), umax = std::max({u[0], u[1], u[2]});
  const int y0 = std::max(0, static_cast<int>(std::ceil(vmin)));
  const int y1 = std::min(height - 1, static_cast<int>(std::floor(vmax)));
  if (y0 > y1 || umax < 0.0 || umin > width - 1) return;

  // Edge functions E_i(x, y) = A_i x + B_i y + C_i of the edge opposite vertex i, >= 0 inside.
  // A tolerance of 1e-6 px on each edge lets the two triangles of a shared edge both cover a
  // pixel centre that lies exactly on it, so no pixel falls between them.
  double ea[3], eb[3], ec[3], eps[3];
  for (int i = 0; i < 3; ++i) {
    const int p = (i + 1) % 3, q = (i + 2) % 3;
    ea[i] = -(v[q] - v[p]);
    eb[i] = u[q] - u[p];
    ec[i] = -eb[i] * v[p] - ea[i] * u[p];
    eps[i] = 1e-6 * std::hypot(ea[i], eb[i]);
  }
  // 1/z is affine in the image: 1/z = Az x + Bz y + Cz.
  const double inv_area = 1.0 / area;
  const double az = (w[0] * ea[0] + w[1] * ea[1] + w[2] * ea[2]) * inv_area;
  const double bz = (w[0] * eb[0] + w[1] * eb[1] + w[2] * eb[2]) * inv_area;
  const double cz = (w[0] * ec[0] + w[1] * ec[1] + w[2] * ec[2]) * inv_area;

  bool any = false;
  for (int y = y0; y <= y1; ++y) {
    double lo = std::max(umin, 0.0), hi = std::min(umax, static_cast<double>(width - 1));
    bool empty = false;
    for (int i = 0; i < 3; ++i) {
      const double rest = eb[i] * y + ec[i] + eps[i];  // A x + rest >= 0
      if (ea[i] > 0.0) {
        lo = std::max(lo, -rest / ea[i]);
      } else if (ea[i] < 0.0) {
        hi = std::min(hi, -rest / ea[i]);
      } else if (rest < 0.0) {
        empty = true;
      }
    }
    if (empty || lo > hi) continue;
    const int x0 = static_cast<int>(std::ceil(lo)), x1 = static_cast<int>(std::floor(hi));
    if (x0 > x1) continue;
    any = true;
    float* zrow = inv_z_.data() + static_cast<std::size_t>(y) * width;
    std::uint8_t* crow = rgb_ + 3 * static_cast<std::size_t>(y) * width;
    double iz = az * x0 + bz * y + cz;
    for (int x = x0; x <= x1; ++x, iz += az) {
      const float fz = static_cast<float>(iz);
      if (fz > zrow[x]) {
        zrow[x] = fz;
        std::uint8_t* px = crow + 3 * x;
        px[0] = color[0];
        px[1] = color[1];
        px[2] = color[2];
      }
    }
  }
  if (any) ++drawn_;
}

// ---------------------------------------------------------------------------------------------

namespace {
// The ziggurat of the half-normal density f(x) = exp(-x^2 / 2) in 128 layers of equal area v:
// edges x[0] = v / f(r) (the base layer's width, its tail beyond r folded in), x[1] = r, and
// x[i + 1] = f^-1(f(x[i]) + v / x[i]) up to x[128] = 0. Layer i is the strip [0, x[i]] wide between
// heights f(x[i]) and f(x[i + 1]); the part left of x[i + 1] lies under the curve.
struct Ziggurat {
  static constexpr int kLayers = 128;
  static constexpr double kR = 3.442619855899;            // start of the tail
  static constexpr double kV = 9.91256303526217e-3;       // area of each layer
  double x[kLayers + 1];
  double f[kLayers + 1];
  std::uint32_t accept[kLayers];  // 2^24 x[i + 1] / x[i]: below it, no density test is needed
  double scale[kLayers];           // x[i] / 2^24
  Ziggurat() {
    auto density = [](double v) { return std::exp(-0.5 * v * v); };
    x[0] = kV / density(kR);
    x[1] = kR;
    for (int i = 1; i < kLayers; ++i) {
      const double y = density(x[i]) + kV / x[i];
      x[i + 1] = y < 1.0 ? std::sqrt(-2.0 * std::log(y)) : 0.0;
    }
    x[kLayers] = 0.0;
    for (int i = 0; i <= kLayers; ++i) f[i] = density(x[i]);
    for (int i = 0; i < kLayers; ++i) {
      accept[i] = static_cast<std::uint32_t>(std::floor(16777216.0 * x[i + 1] / x[i]));
      scale[i] = x[i] / 16777216.0;
    }
  }
};
const Ziggurat& ziggurat() {
  static const Ziggurat table;
  return table;
}
inline double uniform_open(std::mt19937& rng) {  // (0, 1)
  return (static_cast<double>(rng()) + 0.5) * (1.0 / 4294967296.0);
}
}  // namespace

float NormalSampler::operator()(std::mt19937& rng) {
  const Ziggurat& z = ziggurat();
  for (;;) {
    const std::uint32_t u = rng();
    const int layer = static_cast<int>(u & 127u);
    const bool negative = (u >> 7) & 1u;
    const std::uint32_t m = u >> 8;  // 24 bits
    double value;
    if (m < z.accept[layer]) {
      value = m * z.scale[layer];
    } else if (layer == 0) {
      // The tail beyond r (Marsaglia's method): r + a with a exponential, accepted with the
      // ratio of the normal to the exponential density.
      double a, b;
      do {
        a = -std::log(uniform_open(rng)) / Ziggurat::kR;
        b = -std::log(uniform_open(rng));
      } while (b + b < a * a);
      value = Ziggurat::kR + a;
    } else {
      // The wedge right of x[layer + 1]: accept when a uniform height is under the curve.
      value = m * z.scale[layer];
      const double height = z.f[layer] + uniform_open(rng) * (z.f[layer + 1] - z.f[layer]);
      if (height >= std::exp(-0.5 * value * value)) continue;
    }
    return static_cast<float>(negative ? -value : value);
  }
}

bool on_depth_edge(const DepthImage& ideal, int col, int row) {
  const float z = ideal.at(col, row);
  if (z <= 0.0f) return false;
  const int dc[4] = {-1, 1, 0, 0}, dr[4] = {0, 0, -1, 1};
  for (int k = 0; k < 4; ++k) {
    const int c = col + dc[k], r = row + dr[k];
    if (c < 0 || r < 0 || c >= ideal.width || r >= ideal.height) continue;
    const float zn = ideal.at(c, r);
    if (zn <= 0.0f) return true;
    const double nearer = std::min(z, zn);
    if (std::abs(static_cast<double>(z) - zn) > kEdgeJumpAbs + kEdgeJumpRel * nearer) return true;
  }
  return false;
}

void apply_depth_sensor_model(const CameraSpec& spec, const DepthImage& ideal, std::mt19937& rng,
                              DepthImageMm& out) {
  out.width = ideal.width;
  out.height = ideal.height;
  out.mm.resize(ideal.z.size());
  NormalSampler normal;
  const float p_drop = static_cast<float>(spec.edge_dropout);
  for (int row = 0; row < ideal.height; ++row) {
    for (int col = 0; col < ideal.width; ++col) {
      const std::size_t i = static_cast<std::size_t>(row) * ideal.width + col;
      const double z = ideal.z[i];
      std::uint16_t reading = 0;
      if (z > 0.0 && z >= spec.min_range && z <= spec.max_range) {
        bool dropped = false;
        if (p_drop > 0.0f && on_depth_edge(ideal, col, row)) dropped = uniform01(rng) < p_drop;
        if (!dropped) {
          const double measured = z + depth_sigma(spec, z) * normal(rng);
          reading = static_cast<std::uint16_t>(std::clamp(std::lround(measured * 1000.0), 1L, 65535L));
        }
      }
      out.mm[i] = reading;
    }
  }
}

void add_rgb_noise(RgbImage& image, double sigma_levels, std::mt19937& rng) {
  if (sigma_levels <= 0.0) return;
  NormalSampler normal;
  const float s = static_cast<float>(sigma_levels);
  for (std::uint8_t& channel : image.data) channel = clamp_u8(channel + s * normal(rng));
}

// ---------------------------------------------------------------------------------------------

void depth_to_points(const Intrinsics& k, const DepthImageMm& depth, const RgbImage* rgb,
                     const Eigen::Isometry3d& optical_to_frame, int step, PointCloud& out) {
  step = std::max(step, 1);
  out.xyz.clear();
  out.rgb.clear();
  const bool with_rgb = rgb && rgb->width == depth.width && rgb->height == depth.height &&
                        rgb->data.size() == 3 * depth.mm.size();
  const Eigen::Matrix3f r = optical_to_frame.linear().cast<float>();
  const Eigen::Vector3f t = optical_to_frame.translation().cast<float>();
  const float inv_fx = static_cast<float>(1.0 / k.fx), inv_fy = static_cast<float>(1.0 / k.fy);
  const float cx = static_cast<float>(k.cx), cy = static_cast<float>(k.cy);
  for (int row = 0; row < depth.height; row += step) {
    for (int col = 0; col < depth.width; col += step) {
      const std::uint16_t mm = depth.at(col, row);
      if (mm == 0) continue;
      const float z = mm * 0.001f;
      const Eigen::Vector3f p((col - cx) * z * inv_fx, (row - cy) * z * inv_fy, z);
      out.xyz.push_back(r * p + t);
      if (with_rgb) {
        const std::uint8_t* px = rgb->at(col, row);
        out.rgb.push_back({px[0], px[1], px[2]});
      }
    }
  }
}

// ---------------------------------------------------------------------------------------------

namespace {
template <class Msg>
void set_intrinsics(const CameraSpec& spec, Msg& msg) {
  const Intrinsics k = intrinsics_of(spec);
  msg.fx = k.fx;
  msg.fy = k.fy;
  msg.cx = k.cx;
  msg.cy = k.cy;
}
}  // namespace

void fill_image_msg(const CameraSpec& spec, const RgbImage& image, std::int64_t utime,
                    std::int64_t seq, image_t& msg) {
  msg.utime = utime;
  msg.seq = seq;
  set_frame_name(msg.frame, spec, "_rgb_optical");
  msg.width = image.width;
  msg.height = image.height;
  set_intrinsics(spec, msg);
  if (spec.compress) {
    // OpenCV encodes 3-channel images as BGR.
    cv::Mat bgr(image.height, image.width, CV_8UC3);
    const std::size_t n = static_cast<std::size_t>(image.width) * image.height;
    for (std::size_t i = 0; i < n; ++i) {
      bgr.data[3 * i + 0] = image.data[3 * i + 2];
      bgr.data[3 * i + 1] = image.data[3 * i + 1];
      bgr.data[3 * i + 2] = image.data[3 * i + 0];
    }
    const std::vector<int> params = {cv::IMWRITE_JPEG_QUALITY, std::clamp(spec.jpeg_quality, 1, 100)};
    if (!cv::imencode(".jpg", bgr, msg.data, params))
      throw std::runtime_error("fill_image_msg: JPEG encoding failed");
    msg.encoding = "jpeg";
    msg.row_stride = 0;
  } else {
    msg.encoding = "rgb8";
    msg.row_stride = 3 * image.width;
    msg.data.resize(image.data.size());
    std::memcpy(msg.data.data(), image.data.data(), image.data.size());
  }
  msg.size = static_cast<std::int32_t>(msg.data.size());
}

void fill_depth_msg(const CameraSpec& spec, const DepthImageMm& depth, std::int64_t utime,
                    std::int64_t seq, depth_image_t& msg) {
  msg.utime = utime;
  msg.seq = seq;
  set_frame_name(msg.frame, spec, "_depth_optical");
  msg.width = depth.width;
  msg.height = depth.height;
  msg.row_stride = 2 * depth.width;
  set_intrinsics(spec, msg);
  if (spec.compress) {
    msg.encoding = "png";
    msg.data = encode_depth_png(depth);
    msg.size = static_cast<std::int32_t>(msg.data.size());
    return;
  }
  msg.encoding = "mono16";
  msg.data.resize(2 * depth.mm.size());
  std::uint8_t* out = msg.data.data();
  for (std::uint16_t mm : depth.mm) {  // little-endian whatever the host
    *out++ = static_cast<std::uint8_t>(mm & 0xff);
    *out++ = static_cast<std::uint8_t>(mm >> 8);
  }
  msg.size = static_cast<std::int32_t>(msg.data.size());
}

void fill_point_cloud_msg(const PointCloud& cloud, std::int64_t utime, std::int64_t seq,
                          const std::string& frame, point_cloud_t& msg) {
  msg.utime = utime;
  msg.seq = seq;
  msg.frame = frame;
  msg.num_points = static_cast<std::int32_t>(cloud.xyz.size());
  msg.xyz.resize(cloud.xyz.size());
  for (std::size_t i = 0; i < cloud.xyz.size(); ++i)
    msg.xyz[i].assign({cloud.xyz[i].x(), cloud.xyz[i].y(), cloud.xyz[i].z()});
  const bool colours = cloud.rgb.size() == cloud.xyz.size() && !cloud.rgb.empty();
  msg.num_colors = colours ? msg.num_points : 0;
  msg.rgb.resize(colours ? cloud.rgb.size() : 0);
  for (std::size_t i = 0; i < msg.rgb.size(); ++i)
    msg.rgb[i].assign(cloud.rgb[i].begin(), cloud.rgb[i].end());
}

bool decode_image_msg(const image_t& msg, RgbImage& out) {
  if (msg.width <= 0 || msg.height <= 0 || msg.size != static_cast<std::int32_t>(msg.data.size()))
    return false;
  const int w = msg.width, h = msg.height;
  out.width = w;
  out.height = h;
  out.data.resize(3 * static_cast<std::size_t>(w) * h);
  if (msg.encoding == "jpeg") {
    const cv::Mat buf(1, msg.size, CV_8U, const_cast<std::uint8_t*>(msg.data.data()));
    const cv::Mat bgr = cv::imdecode(buf, cv::IMREAD_COLOR);
    if (bgr.empty() || bgr.cols != w || bgr.rows != h || bgr.type() != CV_8UC3) return false;
    for (int row = 0; row < h; ++row) {
      const std::uint8_t* src = bgr.ptr<std::uint8_t>(row);
      std::uint8_t* dst = &out.data[3 * static_cast<std::size_t>(row) * w];
      for (int col = 0; col < w; ++col) {
        dst[3 * col + 0] = src[3 * col + 2];
        dst[3 * col + 1] = src[3 * col + 1];
        dst[3 * col + 2] = src[3 * col + 0];
      }
    }
    return true;
  }
  int bpp = 0;
  if (msg.encoding == "rgb8" || msg.encoding == "bgr8") bpp = 3;
  else if (msg.encoding == "rgba8") bpp = 4;
  else if (msg.encoding == "mono8") bpp = 1;
  else return false;
  if (msg.row_stride < bpp * w || static_cast<std::int64_t>(msg.row_stride) * h > msg.size) return false;
  for (int row = 0; row < h; ++row) {
    const std::uint8_t* src = &msg.data[static_cast<std::size_t>(row) * msg.row_stride];
    std::uint8_t* dst = &out.data[3 * static_cast<std::size_t>(row) * w];
    for (int col = 0; col < w; ++col) {
      const std::uint8_t* p = src + bpp * col;
      if (bpp == 1) {
        dst[3 * col] = dst[3 * col + 1] = dst[3 * col + 2] = p[0];
      } else if (msg.encoding == "bgr8") {
        dst[3 * col] = p[2], dst[3 * col + 1] = p[1], dst[3 * col + 2] = p[0];
      } else {
        dst[3 * col] = p[0], dst[3 * col + 1] = p[1], dst[3 * col + 2] = p[2];
      }
    }
  }
  return true;
}

bool decode_depth_msg(const depth_image_t& msg, DepthImageMm& out) {
  if (msg.encoding == "png") {
    return msg.size == static_cast<std::int32_t>(msg.data.size()) && decode_depth_png(msg.data, out) &&
           out.width == msg.width && out.height == msg.height;
  }
  if (msg.encoding != "mono16") return false;
  if (msg.width <= 0 || msg.height <= 0 || msg.row_stride < 2 * msg.width ||
      msg.size != static_cast<std::int32_t>(msg.data.size()) ||
      static_cast<std::int64_t>(msg.row_stride) * msg.height > msg.size)
    return false;
  out.width = msg.width;
  out.height = msg.height;
  out.mm.resize(static_cast<std::size_t>(msg.width) * msg.height);
  for (int row = 0; row < msg.height; ++row) {
    const std::uint8_t* src = &msg.data[static_cast<std::size_t>(row) * msg.row_stride];
    std::uint16_t* dst = &out.mm[static_cast<std::size_t>(row) * msg.width];
    for (int col = 0; col < msg.width; ++col)
      dst[col] = static_cast<std::uint16_t>(src[2 * col] | (src[2 * col + 1] << 8));
  }
  return true;
}

std::vector<std::uint8_t> encode_depth_png(const DepthImageMm& depth, int level) {
  const cv::Mat image(depth.height, depth.width, CV_16UC1, const_cast<std::uint16_t*>(depth.mm.data()));
  std::vector<std::uint8_t> png;
  const std::vector<int> params = {cv::IMWRITE_PNG_COMPRESSION, std::clamp(level, 0, 9)};
  if (!cv::imencode(".png", image, png, params))
    throw std::runtime_error("encode_depth_png: PNG encoding failed");
  return png;
}

bool decode_depth_png(const std::vector<std::uint8_t>& png, DepthImageMm& out) {
  if (png.empty()) return false;
  const cv::Mat buf(1, static_cast<int>(png.size()), CV_8U, const_cast<std::uint8_t*>(png.data()));
  const cv::Mat image = cv::imdecode(buf, cv::IMREAD_UNCHANGED);
  if (image.empty() || image.type() != CV_16UC1) return false;
  out.width = image.cols;
  out.height = image.rows;
  out.mm.resize(static_cast<std::size_t>(image.cols) * image.rows);
  for (int row = 0; row < image.rows; ++row)
    std::memcpy(&out.mm[static_cast<std::size_t>(row) * image.cols], image.ptr<std::uint16_t>(row),
                sizeof(std::uint16_t) * image.cols);
  return true;
}

// ---------------------------------------------------------------------------------------------

EmulatedCamera::EmulatedCamera(const CameraSpec& spec, std::uint32_t seed)
    : spec_(spec), raster_(spec), rng_(seed) {}

void EmulatedCamera::capture(const std::vector<RenderItem>& items) {
  raster_.render(items, rgb_, ideal_);
  apply_depth_sensor_model(spec_, ideal_, rng_, depth_);
  if (rgb_noise_ > 0.0) add_rgb_noise(rgb_, rgb_noise_, rng_);
}

void EmulatedCamera::fill_points(std::int64_t utime, int step, const Eigen::Isometry3d& frame_in_world,
                                 const std::string& frame, point_cloud_t& msg) {
  depth_to_points(intrinsics(), depth_, &rgb_, frame_in_world.inverse() * pose(), step, cloud_);
  fill_point_cloud_msg(cloud_, utime, points_seq_++, frame, msg);
}

}  // namespace workcell::sim

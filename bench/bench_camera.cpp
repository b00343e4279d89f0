// bench_camera: the emulated Kinect (sim_bridge/src/camera.hpp) on the shipped kinect_obstacles
// scene (floor, table, a pink and a black obstacle, and the robot at its initial joints as its
// collision capsules, model/*_collision.yaml), seen by the scene's Kinect, against Bullet ray casts
// as the reference renderer of the same shapes in the same run: one
// btCollisionWorld::rayTest per pixel (Debian's Bullet 3.24 has no batched ray test in its
// libraries: rayTestBatch belongs to pybullet's client API). Besides the time per frame, the
// depth of both is compared pixel by pixel, so the reference also checks the rasteriser.
//
// Bullet's ray test against a convex shape runs a convex cast of a point: by default the
// "approximate but faster" subsimplex cast, or GJK (kF_UseGjkConvexCastRaytest). Both are timed;
// the default one is far off on part of this scene (thin boxes, capsules), GJK agrees with the
// rasteriser to the tessellation error, so GJK is the reference for the depth comparison.
// Boxes and cylinders get a 0.5 mm collision margin (as sim_bridge's physics uses) instead of
// Bullet's 4 cm default, which would exceed the 2 cm half thickness of the table top.
//
// The scripted human's cost is timed on the shipped kinect_human scene.
//
// Prints tables to stdout, progress to stderr. Options: --frames N (rasteriser frames per
// resolution, default 200), --ray-frames N (Bullet frames, default 5), --scenes DIR (default: the
// source tree's sim_bridge/scenes).
#include "camera.hpp"
#include "human.hpp"
#include "scene.hpp"

#include "workcell/core/arguments.hpp"
#include "workcell/core/kinematics.hpp"
#include "workcell/core/model.hpp"

#include "workcell/depth_image_t.hpp"
#include "workcell/image_t.hpp"
#include "workcell/point_cloud_t.hpp"
#include "workcell/skeleton_t.hpp"

#include <btBulletCollisionCommon.h>
#include <BulletCollision/NarrowPhaseCollision/btRaycastCallback.h>

#include <algorithm>
#include <chrono>
#include <cmath>
#include <cstdio>
#include <cstdlib>
#include <cstring>
#include <functional>
#include <memory>
#include <string>
#include <vector>

using namespace workcell::sim;

namespace {

using Clock = std::chrono::steady_clock;

double median(std::vector<double> v) {
  std::sort(v.begin(), v.end());
  const std::size_t n = v.size();
  return n % 2 ? v[n / 2] : 0.5 * (v[n / 2 - 1] + v[n / 2]);
}

// Median wall time of fn in milliseconds over `repeats` calls (after one untimed warm-up call).
double time_ms(int repeats, const std::function<void()>& fn) {
  fn();
  std::vector<double> t;
  t.reserve(repeats);
  for (int i = 0; i < repeats; ++i) {
    const auto t0 = Clock::now();
    fn();
    t.push_back(std::chrono::duration<double, std::milli>(Clock::now() - t0).count());
  }
  return median(t);
}

Eigen::Isometry3d at(double x, double y, double z) {
  Eigen::Isometry3d p = Eigen::Isometry3d::Identity();
  p.translation() = Eigen::Vector3d(x, y, z);
  return p;
}

// A segment a-b as a capsule (or cylinder) pose: centre at the midpoint, z along the segment.
Eigen::Isometry3d along(const Eigen::Vector3d& a, const Eigen::Vector3d& b) {
  Eigen::Isometry3d p = Eigen::Isometry3d::Identity();
  p.translation() = 0.5 * (a + b);
  p.linear() = Eigen::Quaterniond::FromTwoVectors(Eigen::Vector3d::UnitZ(), b - a).toRotationMatrix();
  return p;
}

struct Object {
  Shape shape;
  Eigen::Isometry3d pose;
  Eigen::Vector3f color;
};

// The scene's objects, and the robot's collision capsules at the scene's initial joints (a
// capsule with a == b is a sphere).
std::vector<Object> objects_of(const Scene& scene) {
  std::vector<Object> out;
  for (const SceneObject& o : scene.objects) out.push_back({o.shape, o.pose, o.color});
  if (!scene.has_robot) return out;
  const workcell::core::RobotModel model = workcell::core::load_robot_model(
      scene.robot.urdf, scene.robot.drivetrain, scene.robot.collision, scene.robot.tool_frame);
  workcell::core::RobotData data(model);
  Eigen::VectorXd q = Eigen::VectorXd::Zero(model.dof());
  for (int i = 0; i < model.dof() && i < int(scene.robot.initial_joints.size()); ++i)
    q[i] = scene.robot.initial_joints[i];
  workcell::core::forward_kinematics(model, data, q);
  const Eigen::Vector3f yellow(0.95f, 0.80f, 0.10f);
  for (const workcell::core::Capsule& c : model.collision) {
    const Eigen::Isometry3d link = scene.robot.base_pose * workcell::core::link_pose(data, c.link);
    const Eigen::Vector3d a = link * c.a, b = link * c.b;
    Shape sh;
    sh.radius = c.radius;
    if ((b - a).norm() < 1e-9) {
      sh.kind = ShapeKind::kSphere;
      out.push_back({sh, at(a.x(), a.y(), a.z()), yellow});
    } else {
      sh.kind = ShapeKind::kCapsule;
      sh.half_length = 0.5 * (b - a).norm();
      out.push_back({sh, along(a, b), yellow});
    }
  }
  return out;
}

// The same shapes as Bullet collision objects (exact analytic shapes; the floor an infinite plane).
struct BulletScene {
  btDefaultCollisionConfiguration config;
  btCollisionDispatcher dispatcher{&config};
  btDbvtBroadphase broadphase;
  btCollisionWorld world{&dispatcher, &broadphase, &config};
  std::vector<std::unique_ptr<btCollisionShape>> shapes;
  std::vector<std::unique_ptr<btCollisionObject>> objects;

  explicit BulletScene(const std::vector<Object>& scene) {
    for (const Object& o : scene) {
      std::unique_ptr<btCollisionShape> shape;
      const Shape& s = o.shape;
      switch (s.kind) {
        case ShapeKind::kBox:
          shape = std::make_unique<btBoxShape>(btVector3(s.half_extents.x(), s.half_extents.y(), s.half_extents.z()));
          break;
        case ShapeKind::kSphere:
          shape = std::make_unique<btSphereShape>(s.radius);
          break;
        case ShapeKind::kCapsule:
          shape = std::make_unique<btCapsuleShapeZ>(s.radius, 2.0 * s.half_length);
          break;
        case ShapeKind::kCylinder:
          shape = std::make_unique<btCylinderShapeZ>(btVector3(s.radius, s.radius, s.half_length));
          break;
        case ShapeKind::kPlane:
          shape = std::make_unique<btStaticPlaneShape>(btVector3(0, 0, 1), 0);
          break;
        case ShapeKind::kMesh:
          std::fprintf(stderr, "bench_camera: meshes are not in this scene\n");
          std::exit(1);
      }
      if (s.kind == ShapeKind::kBox || s.kind == ShapeKind::kCylinder) shape->setMargin(0.0005);
      auto object = std::make_unique<btCollisionObject>();
      btTransform t;
      const Eigen::Matrix3d r = o.pose.linear();
      t.setBasis(btMatrix3x3(r(0, 0), r(0, 1), r(0, 2), r(1, 0), r(1, 1), r(1, 2), r(2, 0), r(2, 1), r(2, 2)));
      t.setOrigin(btVector3(o.pose.translation().x(), o.pose.translation().y(), o.pose.translation().z()));
      object->setWorldTransform(t);
      object->setCollisionShape(shape.get());
      world.addCollisionObject(object.get());
      shapes.push_back(std::move(shape));
      objects.push_back(std::move(object));
    }
    world.updateAabbs();
  }

  // Depth image by one closest-hit ray per pixel centre, up to max_distance along the ray.
  void render(const Intrinsics& k, const Eigen::Isometry3d& cam, double max_distance, bool gjk,
              DepthImage& out) const {
    out.width = k.width;
    out.height = k.height;
    out.z.assign(std::size_t(k.width) * k.height, 0.0f);
    const Eigen::Vector3d eye = cam.translation();
    const btVector3 from(eye.x(), eye.y(), eye.z());
    for (int row = 0; row < k.height; ++row)
      for (int col = 0; col < k.width; ++col) {
        const Eigen::Vector3d dir_cam((col - k.cx) / k.fx, (row - k.cy) / k.fy, 1.0);
        const Eigen::Vector3d to = eye + cam.linear() * (dir_cam.normalized() * max_distance);
        const btVector3 bto(to.x(), to.y(), to.z());
        btCollisionWorld::ClosestRayResultCallback hit(from, bto);
        if (gjk) hit.m_flags = btTriangleRaycastCallback::kF_UseGjkConvexCastRaytest;
        world.rayTest(from, bto, hit);
        if (!hit.hasHit()) continue;
        const Eigen::Vector3d p(hit.m_hitPointWorld.x(), hit.m_hitPointWorld.y(), hit.m_hitPointWorld.z());
        out.z[std::size_t(row) * k.width + col] = static_cast<float>((cam.inverse() * p).z());
      }
  }
};

struct Agreement {
  double median_mm = 0, p99_mm = 0, within_5mm = 0, mask_mismatch = 0;
};

// Pixel by pixel, up to a depth of `limit` (farther counts as no hit: the floor quad of the
// rasteriser ends 20 m out, Bullet's plane does not).
Agreement compare(const DepthImage& a, const DepthImage& b, double limit) {
  std::vector<double> diff;
  std::size_t mismatch = 0;
  for (std::size_t i = 0; i < a.z.size(); ++i) {
    const bool ha = a.z[i] > 0 && a.z[i] <= limit, hb = b.z[i] > 0 && b.z[i] <= limit;
    if (ha != hb) ++mismatch;
    if (ha && hb) diff.push_back(1000.0 * std::abs(double(a.z[i]) - b.z[i]));
  }
  Agreement g;
  if (!diff.empty()) {
    std::sort(diff.begin(), diff.end());
    g.median_mm = diff[diff.size() / 2];
    g.p99_mm = diff[std::min(diff.size() - 1, std::size_t(0.99 * diff.size()))];
    g.within_5mm = double(std::upper_bound(diff.begin(), diff.end(), 5.0) - diff.begin()) / diff.size();
  }
  g.mask_mismatch = double(mismatch) / a.z.size();
  return g;
}

}  // namespace

int main(int argc, char** argv) {
  int frames = 200, ray_frames = 5;
  std::string scenes = WORKCELL_SCENE_DIR;
  workcell::Arguments args("bench_camera", "the emulated Kinect's rasteriser against Bullet ray casts (bench/README.md)");
  args.integer("--frames", &frames, 1, 1000000, "rasterised frames timed (default 200)");
  args.integer("--ray-frames", &ray_frames, 1, 10000, "ray-cast frames timed (default 5)");
  args.text("--scenes", &scenes, "the scene directory (default the shipped scenes)");
  if (auto code = args.parse(argc, argv)) return *code;

  const Scene obstacles = load_scene(scenes + "/kinect_obstacles.yaml");
  if (obstacles.cameras.empty()) {
    std::fprintf(stderr, "bench_camera: kinect_obstacles.yaml has no camera\n");
    return 1;
  }
  const std::vector<Object> scene = objects_of(obstacles);
  RenderList list;
  for (const Object& o : scene) list.add(o.shape, o.pose, o.color);
  const BulletScene bullet(scene);
  // Rays reach well beyond the compared depth.
  const double max_distance = 30.0, compared_depth = 10.0;

  std::printf("bench_camera: scene kinect_obstacles (%zu objects with the robot's capsules), camera %s, "
              "%zu triangles (tessellation %d segments); Bullet %d.%02d (%s precision)\n",
              scene.size(), obstacles.cameras[0].name.c_str(), list.triangle_count(), kDefaultSegments, BT_BULLET_VERSION / 100,
              BT_BULLET_VERSION % 100, sizeof(btScalar) == 8 ? "double" : "single");
  std::printf("times: median wall ms per frame, one core; rasteriser over %d frames, Bullet over %d; "
              "depth compared per pixel up to %.0f m\n\n",
              frames, ray_frames, compared_depth);
  std::printf("| resolution | rasteriser [ms] | triangles drawn | Bullet rayTest, default [ms] | ratio | "
              "Bullet rayTest, GJK [ms] | ratio | vs default: |dz| <= 5 mm | vs GJK: |dz| <= 5 mm | "
              "vs GJK: |dz| median / p99 [mm] | vs GJK: hit mask differs |\n");
  std::printf("|---|---|---|---|---|---|---|---|---|---|---|\n");

  struct Row {
    int w, h;
    double sensor_ms, cloud_ms, jpeg_ms, png_ms, raw_depth_msg_ms, raster_ms;
    std::size_t jpeg_bytes, png_bytes, cloud_points;
  };
  std::vector<Row> rows;
  for (auto [w, h] : {std::pair<int, int>{320, 240}, {640, 480}}) {
    CameraSpec spec = obstacles.cameras[0];  // its pose and field of view, at this resolution
    spec.width = w;
    spec.height = h;
    spec.fx = spec.fy = spec.cx = spec.cy = 0.0;  // derived again from the field of view
    Rasteriser raster(spec);
    RgbImage rgb;
    DepthImage ideal, reference, reference_gjk;
    std::fprintf(stderr, "%dx%d: rasteriser...\n", w, h);
    const double raster_ms = time_ms(frames, [&] { raster.render(list.items(), rgb, ideal); });
    std::fprintf(stderr, "%dx%d: Bullet ray casts (default, then GJK)...\n", w, h);
    const double ray_ms = time_ms(
        ray_frames, [&] { bullet.render(raster.intrinsics(), spec.pose, max_distance, false, reference); });
    const double gjk_ms = time_ms(
        ray_frames, [&] { bullet.render(raster.intrinsics(), spec.pose, max_distance, true, reference_gjk); });
    const Agreement d = compare(ideal, reference, compared_depth), g = compare(ideal, reference_gjk, compared_depth);
    std::printf("| %dx%d | %.3f | %zu | %.1f | %.0fx | %.1f | %.0fx | %.2f%% | %.2f%% | %.2f / %.2f | %.3f%% |\n", w,
                h, raster_ms, raster.triangles_drawn(), ray_ms, ray_ms / raster_ms, gjk_ms, gjk_ms / raster_ms,
                100 * d.within_5mm, 100 * g.within_5mm, g.median_mm, g.p99_mm, 100 * g.mask_mismatch);

    Row r{w, h, 0, 0, 0, 0, 0, raster_ms, 0, 0, 0};
    std::mt19937 rng(1);
    DepthImageMm mm;
    r.sensor_ms = time_ms(frames, [&] { apply_depth_sensor_model(spec, ideal, rng, mm); });
    PointCloud cloud;
    r.cloud_ms = time_ms(frames, [&] {
      depth_to_points(raster.intrinsics(), mm, &rgb, spec.pose, 1, cloud);
    });
    r.cloud_points = cloud.xyz.size();
    workcell::image_t img;
    r.jpeg_ms = time_ms(std::max(10, frames / 4), [&] { fill_image_msg(spec, rgb, 0, 0, img); });
    r.jpeg_bytes = img.data.size();
    std::vector<std::uint8_t> png;
    r.png_ms = time_ms(std::max(10, frames / 4), [&] { png = encode_depth_png(mm, 1); });
    r.png_bytes = png.size();
    workcell::depth_image_t dm;
    r.raw_depth_msg_ms = time_ms(frames, [&] { fill_depth_msg(spec, mm, 0, 0, dm); });
    rows.push_back(r);
  }

  std::printf("\nThe rest of a frame (median ms) and the message sizes:\n\n");
  std::printf("| resolution | sensor model | depth msg (raw) | JPEG q90 | PNG 16-bit (level 1) | cloud (all pixels) | "
              "RGB raw / JPEG [kB] | depth raw / PNG [kB] |\n");
  std::printf("|---|---|---|---|---|---|---|---|\n");
  for (const Row& r : rows) {
    const double raw_rgb = 3.0 * r.w * r.h / 1000, raw_depth = 2.0 * r.w * r.h / 1000;
    std::printf("| %dx%d | %.3f | %.3f | %.3f | %.3f | %.3f (%zu points) | %.0f / %.1f | %.0f / %.1f |\n", r.w, r.h,
                r.sensor_ms, r.raw_depth_msg_ms, r.jpeg_ms, r.png_ms, r.cloud_ms, r.cloud_points, raw_rgb,
                r.jpeg_bytes / 1000.0, raw_depth, r.png_bytes / 1000.0);
  }

  // Budget: sim_bridge must run at >= 2x real time, i.e. one simulated second in <= 500 ms wall.
  std::printf("\nKinect cost per simulated second at 30 Hz (render + sensor model + JPEG RGB + raw depth "
              "message), of the 500 ms wall that 2x real time allows:\n\n");
  std::printf("| resolution | ms per frame | ms per simulated second | share of 500 ms |\n|---|---|---|---|\n");
  for (const Row& r : rows) {
    const double frame = r.raster_ms + r.sensor_ms + r.jpeg_ms + r.raw_depth_msg_ms;
    std::printf("| %dx%d | %.2f | %.0f | %.0f%% |\n", r.w, r.h, frame, 30 * frame, 100 * 30 * frame / 500.0);
  }

  // The scripted human of kinect_human (its 16 body parts and the skeleton message).
  const Scene people = load_scene(scenes + "/kinect_human.yaml");
  if (!people.human.present || people.cameras.empty()) {
    std::fprintf(stderr, "bench_camera: kinect_human.yaml has no human or no camera\n");
    return 1;
  }
  RenderList with_human;
  for (const Object& o : objects_of(people)) with_human.add(o.shape, o.pose, o.color);
  const ScriptedHuman human(people.human);
  const int first = human.add_to(with_human);
  EmulatedCamera camera(people.cameras[0], 1);
  std::mt19937 rng(2);
  workcell::skeleton_t sk;
  double t = 0;
  const double update_ms = time_ms(frames, [&] { human.update(with_human, first, t += 1.0 / 30); });
  const double capture_ms = time_ms(frames, [&] { camera.capture(with_human.items()); });
  const bool tracked = human.fill_skeleton_msg(t, 0, 0, camera, rng, sk);
  const double skeleton_ms = time_ms(frames, [&] { human.fill_skeleton_msg(t, 0, 0, camera, rng, sk); });
  std::printf("\nkinect_human (%d body parts, %zu triangles in all, %dx%d): render + sensor model %.3f ms; "
              "pose update %.4f ms; skeleton message %.4f ms (%s)\n",
              ScriptedHuman::kNumBodyParts, with_human.triangle_count(), camera.intrinsics().width,
              camera.intrinsics().height, capture_ms, update_ms, skeleton_ms,
              tracked ? "tracked" : "NOT tracked: the figure is of an early return");
  return 0;
}

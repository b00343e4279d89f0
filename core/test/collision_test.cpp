// Collision geometry: analytic cases per primitive, brute-force references for the segment-box and
// segment-segment minimisations, contact consistency, obstacle validation, the joint-space
// gradient against finite differences, and the no-heap promise of the real-time entry points.
#include <cstdlib>  // first: defines __GLIBC__ for the allocation counter below

#include <gtest/gtest.h>

#include <algorithm>
#include <atomic>
#include <cmath>
#include <functional>
#include <iomanip>
#include <limits>
#include <random>
#include <sstream>
#include <string>
#include <vector>

#include "obstacles.hpp"
#include "workcell/core/collision.hpp"
#include "workcell/core/kinematics.hpp"

using namespace workcell::core;
using Eigen::Isometry3d;
using Eigen::Matrix3d;
using Eigen::Vector3d;

#include "allocation_counter.hpp"

using workcell::core::testing::box;
using workcell::core::testing::capsule;
using workcell::core::testing::plane;
using workcell::core::testing::sphere;

namespace {

// ---------------------------------------------------------------------------------------------
// Helpers.

const RobotModel& robot() {
  static const RobotModel model = load_default_robot_model();
  return model;
}

Matrix3d random_rotation(std::mt19937& rng) {
  std::normal_distribution<double> g(0.0, 1.0);
  return Eigen::Quaterniond(g(rng), g(rng), g(rng), g(rng)).normalized().toRotationMatrix();
}

Vector3d random_vector(std::mt19937& rng, double lo, double hi) {
  std::uniform_real_distribution<double> u(lo, hi);
  return Vector3d(u(rng), u(rng), u(rng));
}

// A single free capsule: the default robot with its capsules replaced by one on the base (link 0,
// identity pose), so the capsule's link-frame segment is its base-frame segment. Tests of pure
// geometry use it to place the robot side anywhere.
class Probe {
 public:
  Probe() : model_(robot()), data_(model_) {
    model_.collision = {Capsule{"probe", 0, Vector3d::Zero(), Vector3d::Zero(), 0.1}};
    data_.link_rotation[0].setIdentity();
    data_.link_position[0].setZero();
  }
  DistanceResult distance(const Vector3d& a, const Vector3d& b, double radius, const Obstacle& obstacle) {
    model_.collision[0].a = a;
    model_.collision[0].b = b;
    model_.collision[0].radius = radius;
    return capsule_distance(model_, data_, 0, obstacle);
  }
  // Put the probe's link somewhere else, to check the link-frame -> base-frame transform.
  void set_link_pose(const Matrix3d& R, const Vector3d& p) {
    data_.link_rotation[0] = R;
    data_.link_position[0] = p;
  }

 private:
  RobotModel model_;
  RobotData data_;
};

// Reference signed distance functions, written directly from the definitions.
double point_segment_distance(const Vector3d& x, const Vector3d& a, const Vector3d& b) {
  const Vector3d d = b - a;
  const double t = d.squaredNorm() > 0.0 ? std::clamp((x - a).dot(d) / d.squaredNorm(), 0.0, 1.0) : 0.0;
  return (x - (a + t * d)).norm();
}

double box_sdf(const Vector3d& x_world, const Obstacle& o) {
  const Vector3d x = o.pose.linear().transpose() * (x_world - o.pose.translation());
  const Vector3d q = x.cwiseAbs() - o.half_extents;
  return q.cwiseMax(0.0).norm() + std::min(q.maxCoeff(), 0.0);
}

double obstacle_sdf(const Vector3d& x, const Obstacle& o) {
  const Vector3d c = o.pose.translation();
  const Vector3d z = o.pose.linear().col(2);
  switch (o.type) {
    case ShapeType::kSphere:
      return (x - c).norm() - o.radius;
    case ShapeType::kCapsule:
      return point_segment_distance(x, c - o.half_length * z, c + o.half_length * z) - o.radius;
    case ShapeType::kBox:
      return box_sdf(x, o);
    case ShapeType::kPlane:
      return z.dot(x - c);
  }
  return 0.0;
}

// Reference minimum of a convex function on [0, 1]: dense sampling brackets the minimiser, a
// golden-section search inside the bracket refines it far below the test tolerances. Independent
// of the case analysis in collision.cpp.
double convex_minimum(const std::function<double(double)>& f, int samples = 4001) {
  int best = 0;
  double best_f = f(0.0);
  for (int i = 1; i < samples; ++i) {
    const double v = f(static_cast<double>(i) / (samples - 1));
    if (v < best_f) {
      best_f = v;
      best = i;
    }
  }
  double lo = std::max(0, best - 1) / static_cast<double>(samples - 1);
  double hi = std::min(samples - 1, best + 1) / static_cast<double>(samples - 1);
  const double g = (std::sqrt(5.0) - 1.0) / 2.0;
  double x1 = hi - g * (hi - lo), x2 = lo + g * (hi - lo);
  double f1 = f(x1), f2 = f(x2);
  while (hi - lo > 1e-14) {
    if (f1 < f2) {
      hi = x2;
      x2 = x1;
      f2 = f1;
      x1 = hi - g * (hi - lo);
      f1 = f(x1);
    } else {
      lo = x1;
      x1 = x2;
      f1 = f2;
      x2 = lo + g * (hi - lo);
      f2 = f(x2);
    }
  }
  return std::min({best_f, f1, f2, f(lo), f(hi)});
}

// Every contact must satisfy: unit normal; point_on_obstacle on the obstacle's surface;
// point_on_robot on the capsule's surface; moving the capsule along the normal does not bring it
// closer. When the shapes are apart, also point_on_robot - point_on_obstacle = distance * normal
// (so their separation is the distance) and the distance grows at unit rate along the normal.
void expect_consistent_contact(Probe& probe, const DistanceResult& r, const Vector3d& a, const Vector3d& b,
                               double radius, const Obstacle& o) {
  EXPECT_NEAR(r.normal.norm(), 1.0, 1e-12);
  EXPECT_NEAR(obstacle_sdf(r.point_on_obstacle, o), 0.0, 1e-12);
  EXPECT_NEAR(point_segment_distance(r.point_on_robot, a, b), radius, 1e-12);
  const double eps = 1e-6;
  const double moved = probe.distance(a + eps * r.normal, b + eps * r.normal, radius, o).distance;
  EXPECT_GE(moved, r.distance - 1e-12);
  if (r.distance > 0.0) {
    EXPECT_LT((r.point_on_robot - r.point_on_obstacle - r.distance * r.normal).norm(), 1e-12);
    EXPECT_NEAR((r.point_on_robot - r.point_on_obstacle).norm(), r.distance, 1e-12);
    EXPECT_NEAR(moved - r.distance, eps, 1e-9);
  }
}

std::string scientific(double x) {
  std::ostringstream s;
  s << std::scientific << std::setprecision(1) << x;
  return s.str();
}

void expect_vector_near(const Vector3d& actual, const Vector3d& expected, double tol) {
  EXPECT_LT((actual - expected).norm(), tol) << "actual   " << actual.transpose() << "\nexpected "
                                             << expected.transpose();
}

// ---------------------------------------------------------------------------------------------
// Sphere obstacles.

TEST(CollisionSphere, BesideTheAxis) {
  Probe p;
  const Vector3d a(0, 0, 0), b(1, 0, 0);
  const Obstacle o = sphere({0.5, 0.5, 0.0}, 0.2);
  const DistanceResult r = p.distance(a, b, 0.1, o);
  EXPECT_NEAR(r.distance, 0.5 - 0.1 - 0.2, 1e-15);
  expect_vector_near(r.normal, {0, -1, 0}, 1e-15);
  expect_vector_near(r.point_on_robot, {0.5, 0.1, 0}, 1e-15);
  expect_vector_near(r.point_on_obstacle, {0.5, 0.3, 0}, 1e-15);
  expect_consistent_contact(p, r, a, b, 0.1, o);
}

TEST(CollisionSphere, BeyondAnEndpointAndPenetrating) {
  Probe p;
  const Vector3d a(0, 0, 0), b(1, 0, 0);
  // Past b along the axis: the end cap is closest.
  DistanceResult r = p.distance(a, b, 0.1, sphere({1.5, 0.0, 0.0}, 0.2));
  EXPECT_NEAR(r.distance, 0.2, 1e-15);
  expect_vector_near(r.normal, {-1, 0, 0}, 1e-15);
  expect_vector_near(r.point_on_robot, {1.1, 0, 0}, 1e-15);
  // Overlapping by 0.25 m.
  const Obstacle o = sphere({0.3, 0.0, 0.05}, 0.2);
  r = p.distance(a, b, 0.1, o);
  EXPECT_NEAR(r.distance, 0.05 - 0.3, 1e-15);
  expect_vector_near(r.normal, {0, 0, -1}, 1e-15);
  expect_consistent_contact(p, r, a, b, 0.1, o);
}

TEST(CollisionSphere, CentreOnTheAxisStillHasAUnitNormal) {
  Probe p;
  const Vector3d a(0, 0, 0), b(0.5, 0.5, 0);
  const Obstacle o = sphere({0.25, 0.25, 0.0}, 0.05);
  const DistanceResult r = p.distance(a, b, 0.1, o);
  EXPECT_NEAR(r.distance, -0.15, 1e-15);
  EXPECT_NEAR(r.normal.norm(), 1.0, 1e-15);
  EXPECT_NEAR(r.normal.dot((b - a).normalized()), 0.0, 1e-15);  // perpendicular: a shortest way out
  expect_consistent_contact(p, r, a, b, 0.1, o);
  // Two concentric spheres: still a unit normal, full overlap.
  const DistanceResult s = p.distance(Vector3d(1, 2, 3), Vector3d(1, 2, 3), 0.1, sphere({1, 2, 3}, 0.05));
  EXPECT_NEAR(s.distance, -0.15, 1e-15);
  EXPECT_NEAR(s.normal.norm(), 1.0, 1e-15);
}

TEST(CollisionSphere, CapsuleInALinkFrame) {
  // The capsule is given in its link frame: world segment = R a + p.
  Probe p;
  const Matrix3d R = Eigen::AngleAxisd(M_PI / 2, Vector3d::UnitZ()).toRotationMatrix();
  p.set_link_pose(R, {1.0, 0.0, 0.5});
  // Link x axis -> world y: the segment runs from (1, 0, 0.5) to (1, 1, 0.5).
  const DistanceResult r = p.distance({0, 0, 0}, {1, 0, 0}, 0.1, sphere({1.0, 0.5, 1.0}, 0.2));
  EXPECT_NEAR(r.distance, 0.5 - 0.3, 1e-15);
  expect_vector_near(r.point_on_robot, {1.0, 0.5, 0.6}, 1e-15);
  expect_vector_near(r.normal, {0, 0, -1}, 1e-15);
}

// ---------------------------------------------------------------------------------------------
// Capsule obstacles.

TEST(CollisionCapsule, CrossedAxes) {
  Probe p;
  const Vector3d a(0, 0, 0), b(1, 0, 0);
  const Obstacle o = capsule({0.5, 0.0, 0.4}, Vector3d::UnitY(), 1.0, 0.05);
  const DistanceResult r = p.distance(a, b, 0.1, o);
  EXPECT_NEAR(r.distance, 0.4 - 0.15, 1e-15);
  expect_vector_near(r.normal, {0, 0, -1}, 1e-15);
  expect_vector_near(r.point_on_robot, {0.5, 0, 0.1}, 1e-15);
  expect_vector_near(r.point_on_obstacle, {0.5, 0, 0.35}, 1e-15);
  expect_consistent_contact(p, r, a, b, 0.1, o);
}

TEST(CollisionCapsule, IntersectingAxesUseTheCommonPerpendicular) {
  Probe p;
  const Vector3d a(0, 0, 0), b(1, 0, 0);
  const Obstacle o = capsule({0.5, 0.0, 0.0}, Vector3d::UnitY(), 1.0, 0.05);
  const DistanceResult r = p.distance(a, b, 0.1, o);
  EXPECT_NEAR(r.distance, -0.15, 1e-15);
  EXPECT_NEAR(std::abs(r.normal.z()), 1.0, 1e-15);  // perpendicular to both axes
  expect_consistent_contact(p, r, a, b, 0.1, o);
}

TEST(CollisionCapsule, ParallelOverlapTakesTheMiddleOfTheOverlap) {
  Probe p;
  const Vector3d a(0, 0, 0), b(1, 0, 0);
  // Obstacle axis from x = 0.7 to 1.7 at y = 0.3: overlap [0.7, 1.0], middle 0.85.
  const Obstacle o = capsule({1.2, 0.3, 0.0}, Vector3d::UnitX(), 0.5, 0.05);
  const DistanceResult r = p.distance(a, b, 0.1, o);
  EXPECT_NEAR(r.distance, 0.3 - 0.15, 1e-15);
  expect_vector_near(r.point_on_robot, {0.85, 0.1, 0}, 1e-15);
  expect_vector_near(r.point_on_obstacle, {0.85, 0.25, 0}, 1e-15);
  expect_vector_near(r.normal, {0, -1, 0}, 1e-15);
  // Anti-parallel direction: same answer.
  const Obstacle flipped = capsule({1.2, 0.3, 0.0}, -Vector3d::UnitX(), 0.5, 0.05);
  const DistanceResult f = p.distance(a, b, 0.1, flipped);
  EXPECT_NEAR(f.distance, r.distance, 1e-15);
  expect_vector_near(f.point_on_robot, r.point_on_robot, 1e-15);
}

TEST(CollisionCapsule, CollinearWithAGapAndDegenerate) {
  Probe p;
  const Vector3d a(0, 0, 0), b(1, 0, 0);
  // Same line, obstacle axis from x = 1.5 to 2.5: closest pair is b and the obstacle's near end.
  DistanceResult r = p.distance(a, b, 0.1, capsule({2.0, 0.0, 0.0}, Vector3d::UnitX(), 0.5, 0.05));
  EXPECT_NEAR(r.distance, 0.5 - 0.15, 1e-15);
  expect_vector_near(r.normal, {-1, 0, 0}, 1e-15);
  // Collinear and overlapping: zero axis distance, unit normal perpendicular to the axis.
  r = p.distance(a, b, 0.1, capsule({0.8, 0.0, 0.0}, Vector3d::UnitX(), 0.5, 0.05));
  EXPECT_NEAR(r.distance, -0.15, 1e-15);
  EXPECT_NEAR(r.normal.norm(), 1.0, 1e-15);
  EXPECT_NEAR(r.normal.x(), 0.0, 1e-15);
  // Zero half length: the obstacle capsule is a sphere.
  r = p.distance(a, b, 0.1, capsule({0.5, 0.5, 0.0}, Vector3d::UnitZ(), 0.0, 0.2));
  EXPECT_NEAR(r.distance, 0.2, 1e-15);
  // Robot sphere (a == b) against a capsule.
  r = p.distance({0.3, 0.0, 1.0}, {0.3, 0.0, 1.0}, 0.1, capsule({0.0, 0.0, 0.0}, Vector3d::UnitX(), 1.0, 0.05));
  EXPECT_NEAR(r.distance, 1.0 - 0.15, 1e-15);
  expect_vector_near(r.point_on_obstacle, {0.3, 0.0, 0.05}, 1e-15);
}

// ---------------------------------------------------------------------------------------------
// Box obstacles.

TEST(CollisionBox, AboveAFaceAndOffAnEdge) {
  Probe p;
  const Obstacle o = box({0, 0, 0}, Matrix3d::Identity(), {0.2, 0.3, 0.4});
  // A segment over the top face, parallel to it: 1.0 - 0.4 - r.
  DistanceResult r = p.distance({-1, 0, 1}, {1, 0, 1}, 0.1, o);
  EXPECT_NEAR(r.distance, 0.5, 1e-15);
  expect_vector_near(r.normal, {0, 0, 1}, 1e-15);
  EXPECT_NEAR(r.point_on_obstacle.z(), 0.4, 1e-15);
  expect_consistent_contact(p, r, {-1, 0, 1}, {1, 0, 1}, 0.1, o);
  // A vertical segment off the (+x, +y) edge: distance to the edge (0.2, 0.3, z).
  r = p.distance({0.5, 0.7, -2}, {0.5, 0.7, 2}, 0.1, o);
  EXPECT_NEAR(r.distance, std::hypot(0.3, 0.4) - 0.1, 1e-15);
  EXPECT_NEAR(r.point_on_obstacle.x(), 0.2, 1e-15);
  EXPECT_NEAR(r.point_on_obstacle.y(), 0.3, 1e-15);
  expect_vector_near(r.normal, {0.6, 0.8, 0}, 1e-15);
  // A sphere off a corner.
  r = p.distance({0.5, 0.7, 0.8}, {0.5, 0.7, 0.8}, 0.1, o);
  EXPECT_NEAR(r.distance, std::sqrt(0.09 + 0.16 + 0.16) - 0.1, 1e-15);
  expect_vector_near(r.point_on_obstacle, {0.2, 0.3, 0.4}, 1e-15);
}

TEST(CollisionBox, RotatedBoxCornerTowardsTheSegment) {
  Probe p;
  // A cube turned 45 degrees about z presents its vertical edge at x = 0.1 sqrt(2).
  const Matrix3d R = Eigen::AngleAxisd(M_PI / 4, Vector3d::UnitZ()).toRotationMatrix();
  const Obstacle o = box({0, 0, 0}, R, {0.1, 0.1, 0.1});
  const DistanceResult r = p.distance({0.5, 0, -1}, {0.5, 0, 1}, 0.05, o);
  EXPECT_NEAR(r.distance, 0.5 - 0.1 * std::sqrt(2.0) - 0.05, 1e-15);
  expect_vector_near(r.normal, {1, 0, 0}, 1e-15);
  expect_consistent_contact(p, r, {0.5, 0, -1}, {0.5, 0, 1}, 0.05, o);
}

TEST(CollisionBox, SegmentThroughTheBox) {
  Probe p;
  const Obstacle o = box({0, 0, 0}, Matrix3d::Identity(), {0.2, 0.3, 0.4});
  // Through the middle along x: the deepest point is the centre, 0.2 m from the x faces.
  // No translation changes that depth to first order; the normal is some direction
  // perpendicular to the axis, so that point_on_robot is on the capsule's surface.
  DistanceResult r = p.distance({-1, 0, 0}, {1, 0, 0}, 0.1, o);
  EXPECT_NEAR(r.distance, -0.2 - 0.1, 1e-15);
  EXPECT_NEAR(r.normal.x(), 0.0, 1e-15);
  EXPECT_NEAR(std::abs(r.point_on_obstacle.x()), 0.2, 1e-15);
  expect_consistent_contact(p, r, {-1, 0, 0}, {1, 0, 0}, 0.1, o);
  // Along x, 0.05 m inside the +y face: the y face is the nearest way out all along.
  r = p.distance({-1, 0.25, 0.1}, {1, 0.25, 0.1}, 0.1, o);
  EXPECT_NEAR(r.distance, -0.05 - 0.1, 1e-15);
  expect_vector_near(r.normal, {0, 1, 0}, 1e-15);
  EXPECT_NEAR(r.point_on_obstacle.y(), 0.3, 1e-15);
  EXPECT_LE(std::abs(r.point_on_robot.x()), 0.15 + 1e-15);  // where the y face is the deepest
  // Diagonally through, from outside to outside, and with only one end inside.
  r = p.distance({-1, -1, -1}, {1, 1, 1}, 0.1, o);
  EXPECT_NEAR(r.distance, -0.2 - 0.1, 1e-15);  // the centre is the deepest point on the segment
  expect_consistent_contact(p, r, {-1, -1, -1}, {1, 1, 1}, 0.1, o);
  // Diagonally across the ridge between the +x and +y faces, 0.05 m deep: the normal is the blend
  // of the two face normals, perpendicular to the axis, pointing out towards that edge.
  r = p.distance({0.15 - 0.5, 0.25 + 0.5, 0}, {0.15 + 0.5, 0.25 - 0.5, 0}, 0.1, o);
  EXPECT_NEAR(r.distance, -0.05 - 0.1, 1e-15);
  expect_vector_near(r.normal, Vector3d(1, 1, 0).normalized(), 1e-15);
  expect_consistent_contact(p, r, {0.15 - 0.5, 0.25 + 0.5, 0}, {0.15 + 0.5, 0.25 - 0.5, 0}, 0.1, o);
  r = p.distance({0, 0, 0.3}, {0, 0, 1}, 0.1, o);
  EXPECT_NEAR(r.distance, -0.1 - 0.1, 1e-15);
  expect_vector_near(r.normal, {0, 0, 1}, 1e-15);
}

TEST(CollisionBox, SphereInsideTheBox) {
  Probe p;
  const Obstacle o = box({1, 1, 1}, Matrix3d::Identity(), {0.2, 0.3, 0.4});
  const DistanceResult r = p.distance({1.1, 1.0, 1.0}, {1.1, 1.0, 1.0}, 0.05, o);
  EXPECT_NEAR(r.distance, -0.1 - 0.05, 1e-15);
  expect_vector_near(r.normal, {1, 0, 0}, 1e-15);
  expect_vector_near(r.point_on_obstacle, {1.2, 1.0, 1.0}, 1e-15);
  expect_vector_near(r.point_on_robot, {1.05, 1.0, 1.0}, 1e-15);
}

TEST(CollisionBox, TouchingHasAUnitNormal) {
  Probe p;
  const Obstacle o = box({0, 0, 0}, Matrix3d::Identity(), {0.2, 0.3, 0.4});
  // The axis lies exactly in the top face.
  const DistanceResult r = p.distance({-0.1, 0, 0.4}, {0.1, 0, 0.4}, 0.1, o);
  EXPECT_NEAR(r.distance, -0.1, 1e-15);
  expect_vector_near(r.normal, {0, 0, 1}, 1e-15);
}

// ---------------------------------------------------------------------------------------------
// Plane obstacles.

TEST(CollisionPlane, FloorAndTiltedWall) {
  Probe p;
  const Obstacle floor = plane({0, 0, 0}, Vector3d::UnitZ());
  DistanceResult r = p.distance({0, 0, 0.5}, {0.3, 0, 0.2}, 0.05, floor);
  EXPECT_NEAR(r.distance, 0.15, 1e-15);
  expect_vector_near(r.normal, {0, 0, 1}, 1e-15);
  expect_vector_near(r.point_on_obstacle, {0.3, 0, 0}, 1e-15);
  expect_vector_near(r.point_on_robot, {0.3, 0, 0.15}, 1e-15);
  // Parallel to the floor: the middle of the segment.
  r = p.distance({0, 0, 0.5}, {1, 0, 0.5}, 0.05, floor);
  EXPECT_NEAR(r.distance, 0.45, 1e-15);
  EXPECT_NEAR(r.point_on_robot.x(), 0.5, 1e-15);
  // A wall at y = 0.1 whose free side is -y; one end of the segment is behind it by 0.2 m.
  const Obstacle wall = plane({0, 0.1, 0}, -Vector3d::UnitY());
  r = p.distance({0, -0.4, 0}, {0, 0.3, 0}, 0.05, wall);
  EXPECT_NEAR(r.distance, -0.2 - 0.05, 1e-15);
  expect_vector_near(r.normal, {0, -1, 0}, 1e-15);
  expect_consistent_contact(p, r, {0, -0.4, 0}, {0, 0.3, 0}, 0.05, wall);
}

// ---------------------------------------------------------------------------------------------
// Randomised comparisons with the brute-force reference.

TEST(CollisionReference, SegmentBoxMatchesDenseSearch) {
  std::mt19937 rng(20240601);
  std::uniform_real_distribution<double> extent(0.02, 0.3);
  Probe p;
  int penetrating = 0;
  for (int trial = 0; trial < 400; ++trial) {
    const Obstacle o = box(random_vector(rng, -0.2, 0.2), random_rotation(rng),
                           Vector3d(extent(rng), extent(rng), extent(rng)));
    Vector3d a = random_vector(rng, -0.6, 0.6), b = random_vector(rng, -0.6, 0.6);
    if (trial % 10 == 0) b = a;  // some spheres
    const double radius = 0.05;
    const DistanceResult r = p.distance(a, b, radius, o);
    const double reference = convex_minimum([&](double t) { return box_sdf(a + t * (b - a), o); });
    EXPECT_NEAR(r.distance + radius, reference, 1e-12) << "trial " << trial;
    expect_consistent_contact(p, r, a, b, radius, o);
    if (reference < 0.0) ++penetrating;
  }
  // The random boxes must exercise both regimes.
  EXPECT_GT(penetrating, 40);
  EXPECT_LT(penetrating, 360);
}

TEST(CollisionReference, SegmentSegmentMatchesDenseSearch) {
  std::mt19937 rng(314159);
  std::uniform_real_distribution<double> length(0.0, 0.5);
  Probe p;
  auto check = [&](const Vector3d& a, const Vector3d& b, const Obstacle& o, const std::string& what) {
    const Vector3d c = o.pose.translation(), z = o.pose.linear().col(2);
    const Vector3d q0 = c - o.half_length * z, q1 = c + o.half_length * z;
    const DistanceResult r = p.distance(a, b, 0.05, o);
    const double reference =
        convex_minimum([&](double s) { return point_segment_distance(a + s * (b - a), q0, q1); });
    EXPECT_NEAR(r.distance + 0.05 + o.radius, reference, 1e-12) << what;
    expect_consistent_contact(p, r, a, b, 0.05, o);
  };
  for (int trial = 0; trial < 400; ++trial) {
    const Vector3d a = random_vector(rng, -0.5, 0.5), b = random_vector(rng, -0.5, 0.5);
    const Vector3d axis = random_vector(rng, -1, 1).normalized();
    check(a, b, capsule(random_vector(rng, -0.5, 0.5), axis, length(rng), 0.03), "random " + std::to_string(trial));
  }
  // Nearly and exactly parallel pairs, overlapping or not, where the closed-form stationary point
  // is ill-conditioned or undefined.
  for (const double angle : {1e-3, 1e-6, 1e-9, 1e-12, 1e-15, 0.0}) {
    for (int trial = 0; trial < 40; ++trial) {
      const Vector3d a = random_vector(rng, -0.5, 0.5);
      const Vector3d u = random_vector(rng, -1, 1).normalized();
      const Vector3d b = a + (0.2 + length(rng)) * u;
      const Vector3d w = u.unitOrthogonal();
      const Vector3d axis = Eigen::AngleAxisd(angle, w.cross(u)) * u;
      // Centred somewhere along the robot segment (or past it), offset sideways by 0 .. 0.2 m.
      const double along = std::uniform_real_distribution<double>(-0.5, 1.5)(rng);
      const Vector3d centre = a + along * (b - a) + std::uniform_real_distribution<double>(0.0, 0.2)(rng) * w;
      check(a, b, capsule(centre, axis, 0.1 + length(rng), 0.03),
            "angle " + scientific(angle) + " trial " + std::to_string(trial));
      // Crossing the robot's axis at a tiny angle, just above or below it: the closest pair is
      // interior to both segments, the hardest case for the closed-form stationary point.
      const Vector3d above = std::uniform_real_distribution<double>(-1e-3, 1e-3)(rng) * w.cross(u);
      const Vector3d on_axis = a + std::uniform_real_distribution<double>(0.2, 0.8)(rng) * (b - a);
      check(a, b, capsule(on_axis + above, axis, 0.1 + length(rng), 0.03),
            "crossing, angle " + scientific(angle) + " trial " + std::to_string(trial));
    }
  }
}

// Contacts on the real robot at random configurations, every capsule against every primitive.
TEST(CollisionReference, RobotContactsAreConsistent) {
  const RobotModel& m = robot();
  RobotData d(m);
  std::mt19937 rng(99);
  Probe p;  // replays each robot capsule's base-frame segment for the shift check
  for (int trial = 0; trial < 50; ++trial) {
    Eigen::VectorXd q(m.dof());
    for (int i = 0; i < m.dof(); ++i) {
      q[i] = std::uniform_real_distribution<double>(m.joints[i].lower, m.joints[i].upper)(rng);
    }
    forward_kinematics(m, d, q);
    const std::vector<Obstacle> obstacles = {
        sphere(random_vector(rng, -0.6, 0.6), 0.1),
        capsule(random_vector(rng, -0.6, 0.6), random_vector(rng, -1, 1).normalized(), 0.2, 0.05),
        box(random_vector(rng, -0.6, 0.6), random_rotation(rng), {0.1, 0.2, 0.15}),
        plane(Vector3d(0, 0, -0.1), Vector3d::UnitZ())};
    for (int c = 0; c < static_cast<int>(m.collision.size()); ++c) {
      const Capsule& cap = m.collision[c];
      const Vector3d a = d.link_rotation[cap.link] * cap.a + d.link_position[cap.link];
      const Vector3d b = d.link_rotation[cap.link] * cap.b + d.link_position[cap.link];
      for (const Obstacle& o : obstacles) {
        const DistanceResult r = capsule_distance(m, d, c, o);
        expect_consistent_contact(p, r, a, b, cap.radius, o);
        // The reported distance is the true one: the minimum of the obstacle's SDF along the axis.
        const double reference = convex_minimum([&](double t) { return obstacle_sdf(a + t * (b - a), o); });
        EXPECT_NEAR(r.distance, reference - cap.radius, 1e-12) << "capsule " << cap.name;
      }
    }
  }
}

// ---------------------------------------------------------------------------------------------
// minimum_distance and check_obstacle.

TEST(CollisionMinimum, IsTheSmallestPair) {
  const RobotModel& m = robot();
  RobotData d(m);
  Eigen::VectorXd q(m.dof());
  q << 0.3, 0.2, -0.4, 0.5, -0.6, 0.7;
  forward_kinematics(m, d, q);
  const std::vector<Obstacle> obstacles = {sphere({0.6, 0.3, 0.4}, 0.05), box({0.5, -0.4, 0.2}, Matrix3d::Identity(), {0.1, 0.1, 0.2}),
                                           plane({0, 0, -0.05}, Vector3d::UnitZ())};
  const MinimumDistance best = minimum_distance(m, d, obstacles);
  ASSERT_GE(best.capsule, 0);
  ASSERT_GE(best.obstacle, 0);
  double smallest = std::numeric_limits<double>::infinity();
  for (int c = 0; c < static_cast<int>(m.collision.size()); ++c) {
    for (const Obstacle& o : obstacles) smallest = std::min(smallest, capsule_distance(m, d, c, o).distance);
  }
  EXPECT_EQ(best.result.distance, smallest);
  EXPECT_EQ(capsule_distance(m, d, best.capsule, obstacles[best.obstacle]).distance, smallest);

  const MinimumDistance none = minimum_distance(m, d, {});
  EXPECT_EQ(none.capsule, -1);
  EXPECT_EQ(none.obstacle, -1);
  EXPECT_TRUE(std::isinf(none.result.distance) && none.result.distance > 0);
}

void expect_obstacle_error(const Obstacle& o, const std::string& message) {
  try {
    check_obstacle(o);
    ADD_FAILURE() << "no error for: " << message;
  } catch (const ModelError& e) {
    EXPECT_NE(std::string(e.what()).find(message), std::string::npos) << e.what();
  }
}

TEST(CollisionCheck, NamesTheBadField) {
  EXPECT_NO_THROW(check_obstacle(sphere({0, 0, 0}, 0.1)));
  EXPECT_NO_THROW(check_obstacle(capsule({0, 0, 0}, Vector3d::UnitX(), 0.0, 0.1)));
  EXPECT_NO_THROW(check_obstacle(box({0, 0, 0}, Matrix3d::Identity(), {0.1, 0.2, 0.3})));
  EXPECT_NO_THROW(check_obstacle(plane({0, 0, 0}, Vector3d::UnitY())));

  expect_obstacle_error(box({0, 0, 0}, Matrix3d::Identity(), {0.1, 0.0, 0.2}),
                        "obstacle: box half_extents must be finite and positive, got [0.1, 0, 0.2]");
  expect_obstacle_error(box({0, 0, 0}, Matrix3d::Identity(), {0.1, NAN, 0.2}), "box half_extents");
  expect_obstacle_error(sphere({0, 0, 0}, -0.1), "obstacle: sphere radius must be finite and positive, got -0.1");
  expect_obstacle_error(sphere({0, 0, 0}, INFINITY), "sphere radius");
  expect_obstacle_error(capsule({0, 0, 0}, Vector3d::UnitX(), 0.2, 0.0), "capsule radius");
  expect_obstacle_error(capsule({0, 0, 0}, Vector3d::UnitX(), -0.2, 0.1), "capsule half_length");
  expect_obstacle_error(sphere({0, NAN, 0}, 0.1), "pose translation must be finite");
  Obstacle scaled = box({0, 0, 0}, 2.0 * Matrix3d::Identity(), {0.1, 0.1, 0.1});
  expect_obstacle_error(scaled, "pose rotation");
  Obstacle mirrored = plane({0, 0, 0}, Vector3d::UnitZ());
  mirrored.pose.linear() = Vector3d(1, 1, -1).asDiagonal();
  expect_obstacle_error(mirrored, "pose rotation");
  Obstacle unknown = sphere({0, 0, 0}, 0.1);
  unknown.type = static_cast<ShapeType>(7);
  expect_obstacle_error(unknown, "obstacle: type must be");
}

// ---------------------------------------------------------------------------------------------
// The joint-space gradient.

// d(distance)/dq against central differences of capsule_distance over q, at random
// configurations, for every capsule and every primitive, including boxes placed on the capsule
// (penetration, where the deepest point may sit on a ridge between two faces).
TEST(CollisionGradient, MatchesFiniteDifferences) {
  const RobotModel& m = robot();
  RobotData d(m), d_fd(m);
  std::mt19937 rng(4242);
  const double h = 1e-6;
  int penetrating_boxes = 0;
  for (int trial = 0; trial < 60; ++trial) {
    Eigen::VectorXd q(m.dof());
    for (int i = 0; i < m.dof(); ++i) {
      q[i] = std::uniform_real_distribution<double>(m.joints[i].lower + 0.1, m.joints[i].upper - 0.1)(rng);
    }
    forward_kinematics(m, d, q);
    for (int c = 0; c < static_cast<int>(m.collision.size()); ++c) {
      const Capsule& cap = m.collision[c];
      const Vector3d mid = d.link_rotation[cap.link] * (0.5 * (cap.a + cap.b)) + d.link_position[cap.link];
      std::vector<Obstacle> obstacles = {
          sphere(random_vector(rng, -0.8, 0.8), 0.1),
          capsule(random_vector(rng, -0.8, 0.8), random_vector(rng, -1, 1).normalized(), 0.3, 0.05),
          box(random_vector(rng, -0.8, 0.8), random_rotation(rng), random_vector(rng, 0.05, 0.3)),
          box(mid + random_vector(rng, -0.05, 0.05), random_rotation(rng), random_vector(rng, 0.04, 0.2)),
          plane(random_vector(rng, -0.3, 0.3), random_vector(rng, -1, 1).normalized())};
      for (size_t k = 0; k < obstacles.size(); ++k) {
        const Obstacle& o = obstacles[k];
        Eigen::VectorXd gradient(m.dof());
        const DistanceResult r = capsule_distance_gradient(m, d, c, o, gradient);
        EXPECT_EQ(r.distance, capsule_distance(m, d, c, o).distance);
        if (k == 3 && r.distance < -cap.radius) ++penetrating_boxes;
        Eigen::VectorXd fd(m.dof());
        for (int j = 0; j < m.dof(); ++j) {
          Eigen::VectorXd qp = q, qm = q;
          qp[j] += h;
          qm[j] -= h;
          forward_kinematics(m, d_fd, qp);
          const double dp = capsule_distance(m, d_fd, c, o).distance;
          forward_kinematics(m, d_fd, qm);
          const double dm = capsule_distance(m, d_fd, c, o).distance;
          fd[j] = (dp - dm) / (2 * h);
        }
        EXPECT_LT((gradient - fd).cwiseAbs().maxCoeff(), 1e-6)
            << "trial " << trial << " capsule " << cap.name << " obstacle " << k << "\nanalytic "
            << gradient.transpose() << "\nfd       " << fd.transpose();
      }
    }
  }
  EXPECT_GT(penetrating_boxes, 20);  // the axis really went through boxes
}

// The reported normal is what the gradient is made of: for a contact with a unique closest pair
// (not on a box ridge), gradient = normal^T J_linear at point_on_robot.
TEST(CollisionGradient, IsNormalTimesPointJacobian) {
  const RobotModel& m = robot();
  RobotData d(m);
  Eigen::VectorXd q(m.dof());
  q << 0.2, 0.4, -0.3, 0.6, 0.5, -0.2;
  forward_kinematics(m, d, q);
  const Obstacle o = sphere({0.5, 0.2, 0.3}, 0.05);
  const int c = 3;  // forearm
  Eigen::VectorXd gradient(m.dof());
  const DistanceResult r = capsule_distance_gradient(m, d, c, o, gradient);
  Eigen::MatrixXd J(6, m.dof());
  point_jacobian(m, d, m.collision[c].link, r.point_on_robot, J);
  const Eigen::VectorXd expected = J.topRows(3).transpose() * r.normal;
  EXPECT_LT((gradient - expected).cwiseAbs().maxCoeff(), 1e-12);
  // Joints after the capsule's link do not move it.
  for (int j = m.collision[c].link; j < m.dof(); ++j) EXPECT_EQ(gradient[j], 0.0);

  Eigen::VectorXd wrong(m.dof() + 1);
  EXPECT_THROW(capsule_distance_gradient(m, d, c, o, wrong), ModelError);
  EXPECT_THROW(capsule_distance(m, d, static_cast<int>(m.collision.size()), o), ModelError);
}

// A slab crossed through its mid-plane: the depth there is the half thickness wherever the axis
// crosses, so it does not change to first order and neither face normal alone is the gradient.
TEST(CollisionGradient, RidgeInsideABoxBlendsTheFaces) {
  const RobotModel& m = robot();
  RobotData d(m);
  Eigen::VectorXd q = Eigen::VectorXd::Zero(m.dof());
  q[1] = 0.3;
  forward_kinematics(m, d, q);
  const int c = 1;  // upper arm, along link 2's z
  const Capsule& cap = m.collision[c];
  const Vector3d a = d.link_rotation[cap.link] * cap.a + d.link_position[cap.link];
  const Vector3d b = d.link_rotation[cap.link] * cap.b + d.link_position[cap.link];
  // A thin horizontal slab (half thickness 0.02) centred on the upper arm's axis.
  const Obstacle slab = box(0.5 * (a + b), Matrix3d::Identity(), {0.5, 0.5, 0.02});
  Eigen::VectorXd gradient(m.dof());
  const DistanceResult r = capsule_distance_gradient(m, d, c, slab, gradient);
  EXPECT_NEAR(r.distance, -0.02 - cap.radius, 1e-12);
  EXPECT_NEAR(r.normal.dot((b - a).normalized()), 0.0, 1e-12);
  EXPECT_LT(gradient.cwiseAbs().maxCoeff(), 1e-12);
}

// ---------------------------------------------------------------------------------------------
// Real-time promise: the 1 kHz entry points do not touch the heap.

TEST(CollisionRealTime, NoHeapAllocation) {
#ifndef WORKCELL_TEST_COUNTS_ALLOCATIONS
  GTEST_SKIP() << "allocation counting needs glibc and no sanitizer";
#else
  const RobotModel& m = robot();
  RobotData d(m);
  Eigen::VectorXd q(m.dof());
  q << 0.1, 0.3, -0.2, 0.4, 0.5, 0.6;
  forward_kinematics(m, d, q);
  const std::vector<Obstacle> obstacles = {sphere({0.5, 0.2, 0.3}, 0.05),
                                           capsule({0.4, -0.3, 0.5}, Vector3d::UnitY(), 0.3, 0.05),
                                           box({0.4, 0.0, 0.6}, Eigen::AngleAxisd(0.7, Vector3d(1, 2, 3).normalized()).toRotationMatrix(),
                                               {0.1, 0.2, 0.1}),
                                           plane({0, 0, 0}, Vector3d::UnitZ())};
  Eigen::VectorXd gradient(m.dof());
  double sink = 0.0;
  // The counter must see an allocation when there is one, or the zero below means nothing.
  g_allocations = 0;
  g_counting = true;
  void* probe = std::malloc(16);
  g_counting = false;
  std::free(probe);
  ASSERT_EQ(g_allocations.load(), 1);

  g_allocations = 0;
  g_counting = true;
  for (int c = 0; c < static_cast<int>(m.collision.size()); ++c) {
    for (const Obstacle& o : obstacles) {
      sink += capsule_distance(m, d, c, o).distance;
      sink += capsule_distance_gradient(m, d, c, o, gradient).distance + gradient.sum();
    }
  }
  sink += minimum_distance(m, d, obstacles).result.distance;
  g_counting = false;
  EXPECT_EQ(g_allocations.load(), 0);
  EXPECT_TRUE(std::isfinite(sink));
#endif
}

}  // namespace

// Collision geometry: signed distance between a robot capsule (Fig. 4.2) and an obstacle
// primitive, and its gradient with respect to the joint angles.
//
// Every primitive is handled the same way. A capsule is its axis segment swept by a sphere, a
// sphere obstacle is its centre swept by its radius and a capsule obstacle is its axis swept by
// its radius, so the distance between the swept shapes is the distance between their "cores"
// (the robot's axis segment; the obstacle's centre, axis, box or plane) minus both radii. Each
// primitive therefore only has to find the closest pair between the robot's axis segment and the
// obstacle core: the axis point c, the core point o and the unit normal n from the core towards
// the axis, with c - o = separation * n. The reported contact is then
//   distance          = separation - r_robot - r_obstacle
//   point_on_robot    = c - r_robot * n       (the capsule surface facing the obstacle)
//   point_on_obstacle = o + r_obstacle * n    (the obstacle surface facing the robot)
// so point_on_robot - point_on_obstacle = distance * n whenever the closest pair is unique. (The one
// exception is the deepest point of an axis inside a box lying on the ridge between two faces: see
// box_core.) The normal is always perpendicular to the axis at an interior axis point, or points
// away from the segment at an endpoint, so point_on_robot lies on the capsule's surface.
//
// Everything here runs inside the 1 kHz controller loop: only fixed-size Eigen types, no heap.
#include "workcell/core/collision.hpp"

#include <algorithm>
#include <array>
#include <cmath>
#include <limits>
#include <sstream>

#include "collision_internal.hpp"
#include "workcell/core/kinematics.hpp"

namespace workcell::core {
using detail::CoreContact;
namespace {

using Eigen::Matrix3d;
using Eigen::Vector3d;

// Below this separation (m) two points are treated as coincident: their difference is dominated
// by rounding and carries no direction, so the normal comes from the geometry instead.
constexpr double kCoincident = 1e-12;

// Two segments whose directions satisfy |d1 x d2|^2 <= kParallel * |d1|^2 |d2|^2 (an angle below
// 1e-14 rad) are parallel for our purpose: over any segment length in a robot cell the distance
// between the two lines then changes by far less than a nanometre along their overlap.
constexpr double kParallel = 1e-28;


// A unit vector perpendicular to v, chosen deterministically: the part of the base +z axis
// perpendicular to v (pushing "up" is the natural way out of a degenerate contact in a cell whose
// obstacles mostly stand on the floor), or +x when v is vertical; +z when v vanishes.
Vector3d perpendicular_to(const Vector3d& v) {
  const double length = v.norm();
  if (!(length > 0.0)) return Vector3d::UnitZ();
  const Vector3d u = v / length;
  Vector3d p = Vector3d::UnitZ() - u.z() * u;
  if (p.norm() < 1e-6) p = Vector3d::UnitX() - u.x() * u;
  return p.normalized();
}

// Parameter in [0, 1] of the point of segment p + s d closest to x (0 for a degenerate segment).
double closest_parameter(const Vector3d& p, const Vector3d& d, const Vector3d& x) {
  const double dd = d.squaredNorm();
  if (!(dd > 0.0)) return 0.0;
  return std::clamp((x - p).dot(d) / dd, 0.0, 1.0);
}

struct SegmentParameters {
  double s, t;
};

// Parameters (s, t) in [0,1]^2 minimising |(p + s d1) - (q + t d2)|^2.
//
// F(s, t) is a convex quadratic on the unit square. Its minimum is either the interior stationary
// point or lies on one of the four edges, where F restricted to the edge is a 1-D convex
// quadratic minimised exactly by point-segment projection. Rather than the usual chain of clamps
// (correct, but fragile for nearly parallel segments) all candidates are evaluated and the
// smallest taken, so the answer is exact on the boundary and every candidate is a real pair of
// points on the two segments.
SegmentParameters segment_segment_parameters(const Vector3d& p, const Vector3d& d1, const Vector3d& q,
                                             const Vector3d& d2) {
  const double a = d1.squaredNorm();
  const double e = d2.squaredNorm();
  // Degenerate segments are points: point-segment distance.
  if (!(a > 0.0) && !(e > 0.0)) return {0.0, 0.0};
  if (!(a > 0.0)) return {0.0, closest_parameter(q, d2, p)};
  if (!(e > 0.0)) return {closest_parameter(p, d1, q), 0.0};

  auto F = [&](double s, double t) { return ((p + s * d1) - (q + t * d2)).squaredNorm(); };
  const Vector3d r = p - q;
  const Vector3d n = d1.cross(d2);
  const double n2 = n.squaredNorm();  // = a e - (d1.d2)^2, here without the cancellation

  if (n2 <= kParallel * a * e) {
    // Parallel: the distance between the lines is the same all along their overlap. Take the
    // middle of the overlap (projected onto the first segment), which is stable under small
    // motions instead of jumping between the ends; without overlap the closest pair involves an
    // endpoint and the edge candidates below find it.
    const double s0 = (q - p).dot(d1) / a;
    const double s1 = (q + d2 - p).dot(d1) / a;
    const double lo = std::max(0.0, std::min(s0, s1));
    const double hi = std::min(1.0, std::max(s0, s1));
    if (lo <= hi) {
      const double s = 0.5 * (lo + hi);
      return {s, closest_parameter(q, d2, p + s * d1)};
    }
  }

  SegmentParameters best{0.0, closest_parameter(q, d2, p)};
  double best_f = F(best.s, best.t);
  auto consider = [&](double s, double t) {
    const double f = F(s, t);
    if (f < best_f) {
      best_f = f;
      best = {s, t};
    }
  };
  consider(1.0, closest_parameter(q, d2, p + d1));
  consider(closest_parameter(p, d1, q), 0.0);
  consider(closest_parameter(p, d1, q + d2), 1.0);

  if (n2 > kParallel * a * e) {
    // Stationary point of F. By Lagrange's identity the Cramer numerators (d1.d2)(d2.r) -
    // (d1.r)(d2.d2) and (d1.d1)(d2.r) - (d1.d2)(d1.r) equal n.(d2 x r) and n.(d1 x r), which are
    // evaluated without cancellation for nearly parallel segments.
    // For nearly parallel segments s is only accurate to about 1e-16 / sin(angle); projecting
    // exactly back and forth makes the pair mutually closest, which removes the error in their
    // relative sliding, the one direction F is sensitive to (measured: 2e-14 -> 4e-16 m at 1e-12
    // rad). If the stationary point lies outside the square, clamping it lands on an edge and the
    // edge candidates above are exact anyway.
    double s = std::clamp(n.dot(d2.cross(r)) / n2, 0.0, 1.0);
    double t = closest_parameter(q, d2, p + s * d1);
    s = closest_parameter(p, d1, q + t * d2);
    t = closest_parameter(q, d2, p + s * d1);
    consider(s, t);
  }
  return best;
}

// Robot axis segment (base frame) p + s d against a point x: sphere obstacle core.
CoreContact point_core(const Vector3d& p, const Vector3d& d, const Vector3d& x) {
  CoreContact c;
  c.axis_point = p + closest_parameter(p, d, x) * d;
  c.core_point = x;
  const Vector3d diff = c.axis_point - x;
  c.separation = diff.norm();
  // The axis passes through the centre: any direction perpendicular to the axis is a shortest way
  // out; for a robot sphere at the centre there is no preferred direction at all.
  c.normal = c.separation > kCoincident ? Vector3d(diff / c.separation) : perpendicular_to(d);
  c.gradient_direction = c.normal;
  return c;
}

// Robot axis segment against an obstacle capsule's axis segment q + t d2.
CoreContact segment_core(const Vector3d& p, const Vector3d& d1, const Vector3d& q, const Vector3d& d2) {
  const SegmentParameters st = segment_segment_parameters(p, d1, q, d2);
  CoreContact c;
  c.axis_point = p + st.s * d1;
  c.core_point = q + st.t * d2;
  const Vector3d diff = c.axis_point - c.core_point;
  c.separation = diff.norm();
  if (c.separation > kCoincident) {
    c.normal = diff / c.separation;
  } else {
    // The axes cross: the common perpendicular of the two axes separates them fastest; for
    // parallel (or point-like) axes any direction perpendicular to the robot's axis does.
    const Vector3d n = d1.cross(d2);
    if (n.squaredNorm() > kParallel * d1.squaredNorm() * d2.squaredNorm() && n.squaredNorm() > 0.0) {
      c.normal = n.normalized();
    } else {
      c.normal = perpendicular_to(d1.squaredNorm() > 0.0 ? d1 : d2);
    }
  }
  c.gradient_direction = c.normal;
  return c;
}

// Robot axis segment against the plane through `origin` with unit normal `up` (the free side).
CoreContact plane_core(const Vector3d& p, const Vector3d& d, const Vector3d& origin, const Vector3d& up) {
  // The height above the plane is linear along the segment, so the lower endpoint is closest. A
  // segment parallel to the plane touches it along its whole length; its middle is the stable
  // choice (and averages the two endpoint gradients at the tie).
  const double h0 = up.dot(p - origin);
  const double h1 = h0 + up.dot(d);
  const double t = std::abs(h1 - h0) <= 1e-15 ? 0.5 : (h1 < h0 ? 1.0 : 0.0);
  CoreContact c;
  c.axis_point = p + t * d;
  c.separation = up.dot(c.axis_point - origin);
  c.core_point = c.axis_point - c.separation * up;
  c.normal = up;
  c.gradient_direction = up;
  return c;
}

// Robot axis segment against an oriented box (centre, rotation R: box frame -> base, half
// extents h).
//
// In the box frame the segment is x(t) = u + t v, t in [0, 1]. The box's signed distance
// function is convex (as that of every convex set), so g(t) = sdf(x(t)) is a convex function of
// t; it is minimised exactly in two regimes:
//
// 1. Inside (g <= 0) the SDF equals phi(x) = max_i (|x_i| - h_i): along the segment the maximum of
//    six linear functions l_{i,+-}(t) = +-(u_i + t v_i) - h_i, one per face. phi <= 0 exactly
//    where x is in the box, and a convex piecewise-linear function attains its minimum over
//    [0, 1] at an endpoint or where two of its lines cross, so evaluating phi at t = 0, 1 and at
//    the (at most 15) crossings gives min phi exactly. If that minimum is <= 0, the segment meets
//    the box and the deepest point is found (penetration depth = -phi).
// 2. Otherwise the segment misses the box and g(t)^2 = D(t) = sum_i max(|x_i(t)| - h_i, 0)^2, a
//    convex, continuously differentiable piecewise quadratic whose pieces end where a coordinate
//    crosses a face plane (x_i = +-h_i, at most six parameters). On every piece each coordinate
//    is above, below or between its faces, D is one quadratic and its minimiser is a closed-form
//    vertex clamped to the piece; the smallest over the (at most seven) pieces is the minimum.
//
// Both regimes are closed-form case analysis: exact up to rounding, no iteration or tolerance.
CoreContact box_core(const Vector3d& p, const Vector3d& d, const Vector3d& center, const Matrix3d& R,
                     const Vector3d& h) {
  const Vector3d u = R.transpose() * (p - center);
  const Vector3d v = R.transpose() * d;

  // Face lines: index k = 2 i + (0 for the +x_i face, 1 for the -x_i face); l_k(t) = beta + alpha t.
  std::array<double, 6> alpha, beta;
  for (int i = 0; i < 3; ++i) {
    alpha[2 * i] = v[i];
    beta[2 * i] = u[i] - h[i];
    alpha[2 * i + 1] = -v[i];
    beta[2 * i + 1] = -u[i] - h[i];
  }
  auto phi = [&](double t, int* argmax) {
    double best = -std::numeric_limits<double>::infinity();
    for (int k = 0; k < 6; ++k) {
      const double l = beta[k] + alpha[k] * t;
      if (l > best) {
        best = l;
        if (argmax) *argmax = k;
      }
    }
    return best;
  };
  auto face_normal = [&](int k) {
    Vector3d n = Vector3d::Zero();
    n[k / 2] = (k % 2 == 0) ? 1.0 : -1.0;
    return n;
  };

  // Regime 1: min over [0, 1] of phi. Endpoints first, so they win ties with crossings. Only
  // crossings on the upper envelope count (both lines equal to phi there): below it phi is set by
  // a third line, and where that line is flat its own crossings or the endpoints are candidates.
  auto envelope_tol = [](double value) { return 1e-12 * (1.0 + std::abs(value)); };
  double t_best = 0.0;
  double phi_best = phi(0.0, nullptr);
  int pair_j = -1, pair_k = -1;  // the two face lines crossing at t_best, if it is a crossing
  if (const double f1 = phi(1.0, nullptr); f1 < phi_best) {
    phi_best = f1;
    t_best = 1.0;
  }
  for (int j = 0; j < 6; ++j) {
    for (int k = j + 1; k < 6; ++k) {
      const double slope = alpha[j] - alpha[k];
      if (slope == 0.0) continue;  // parallel lines never cross
      const double t = (beta[k] - beta[j]) / slope;
      if (!(t > 0.0 && t < 1.0)) continue;
      const double f = phi(t, nullptr);
      if (beta[j] + alpha[j] * t < f - envelope_tol(f)) continue;
      if (f < phi_best) {
        phi_best = f;
        t_best = t;
        pair_j = j;
        pair_k = k;
      }
    }
  }

  CoreContact c;
  if (phi_best <= 0.0) {
    // The segment meets the box; x(t_best) is its deepest point, depth -phi_best, and the nearest
    // face is the way out. point_on_obstacle is x projected onto that face.
    const Vector3d x = u + t_best * v;
    const double tol = envelope_tol(phi_best);
    // At an endpoint several faces may be equally deep; take the one that stays deepest into the
    // segment (largest slope at t = 0, smallest at t = 1), whose normal then points away from the
    // segment, so that x - r n is on the capsule's surface.
    auto preference = [&](int k) {
      return t_best == 0.0 ? alpha[k] : (t_best == 1.0 ? -alpha[k] : -std::abs(alpha[k]));
    };
    int face = -1;
    for (int k = 0; k < 6; ++k) {
      if (beta[k] + alpha[k] * t_best < phi_best - tol) continue;  // not among the deepest
      if (face < 0 || preference(k) > preference(face)) face = k;
    }
    Vector3d gradient_box = face_normal(face);
    Vector3d normal_box = gradient_box;
    if (pair_j >= 0) {
      // The deepest point is where the segment crosses the ridge between two equally deep faces,
      // lines with slopes a1 <= 0 <= a2. As the segment moves the crossing moves with it, so the
      // depth follows neither face alone: differentiating l_1(t*(q), q) subject to
      // l_1(t*) = l_2(t*) gives the weights w1 = a2 / (a2 - a1), w2 = -a1 / (a2 - a1) of the two
      // face normals. E.g. the gradient vanishes for a segment crossing the mid-plane of a slab,
      // whose depth there is the half thickness wherever it crosses.
      int lo = pair_j, hi = pair_k;
      if (alpha[lo] > alpha[hi]) std::swap(lo, hi);
      const double a1 = alpha[lo], a2 = alpha[hi];
      if (a1 <= 0.0 && a2 >= 0.0) {
        const double w1 = a2 / (a2 - a1);
        const double w2 = -a1 / (a2 - a1);
        face = w1 >= w2 ? lo : hi;  // the dominant face carries point_on_obstacle
        gradient_box = w1 * face_normal(lo) + w2 * face_normal(hi);
        // The blend is perpendicular to the segment (w1 a1 + w2 a2 = 0): it is the direction in
        // which translating the capsule raises the distance fastest, and x - r n lies on the
        // capsule's surface. Report it as the normal; when it vanishes, fall back to a face
        // normal made perpendicular to the segment, or any perpendicular.
        const double g = gradient_box.norm();
        if (g > 1e-9) {
          normal_box = gradient_box / g;
        } else {
          normal_box = R.transpose() * perpendicular_to(d);
          for (const int f : {face, face == lo ? hi : lo}) {
            const Vector3d n = face_normal(f);
            const Vector3d n_perp = n - (n.dot(v) / v.squaredNorm()) * v;
            if (n_perp.norm() > 1e-6) {
              normal_box = n_perp.normalized();
              break;
            }
          }
        }
      }
    }
    Vector3d o = x;
    o[face / 2] = (face % 2 == 0) ? h[face / 2] : -h[face / 2];  // projection onto that face
    c.axis_point = center + R * x;
    c.core_point = center + R * o;
    c.separation = phi_best;
    c.normal = R * normal_box;
    c.gradient_direction = R * gradient_box;
    return c;
  }

  // Regime 2: the segment misses the box; minimise D(t) piece by piece.
  std::array<double, 8> knots;
  int n_knots = 0;
  knots[n_knots++] = 0.0;
  knots[n_knots++] = 1.0;
  for (int i = 0; i < 3; ++i) {
    if (v[i] == 0.0) continue;
    for (const double face : {h[i], -h[i]}) {
      const double t = (face - u[i]) / v[i];
      if (t > 0.0 && t < 1.0) knots[n_knots++] = t;
    }
  }
  // Insertion sort: at most eight numbers (std::sort's introsort trips GCC's -Warray-bounds here).
  for (int i = 1; i < n_knots; ++i) {
    for (int j = i; j > 0 && knots[j - 1] > knots[j]; --j) std::swap(knots[j - 1], knots[j]);
  }

  auto squared_outside = [&](double t) {
    const Vector3d x = u + t * v;
    return (x.cwiseAbs() - h).cwiseMax(0.0).squaredNorm();
  };
  t_best = 0.0;
  double d_best = squared_outside(0.0);
  for (int m = 0; m + 1 < n_knots; ++m) {
    const double t0 = knots[m], t1 = knots[m + 1];
    if (!(t1 > t0)) continue;
    // Which side of its two faces each coordinate is on, throughout this piece.
    const Vector3d x_mid = u + (0.5 * (t0 + t1)) * v;
    double num = 0.0, den = 0.0;  // D'(t) = 2 (den t + num) on this piece
    for (int i = 0; i < 3; ++i) {
      const double side = x_mid[i] > h[i] ? 1.0 : (x_mid[i] < -h[i] ? -1.0 : 0.0);
      if (side == 0.0) continue;
      // (side * x_i - h_i)^2 = (side * u_i - h_i + side * v_i t)^2
      num += (side * u[i] - h[i]) * side * v[i];
      den += v[i] * v[i];
    }
    const double t = den > 0.0 ? std::clamp(-num / den, t0, t1) : t0;
    const double f = squared_outside(t);
    if (f < d_best) {
      d_best = f;
      t_best = t;
    }
  }

  const Vector3d x = u + t_best * v;
  const Vector3d o = x.cwiseMax(-h).cwiseMin(h);  // exact closest point of the box
  const Vector3d diff = x - o;
  c.axis_point = center + R * x;
  c.core_point = center + R * o;
  c.separation = diff.norm();
  if (c.separation > kCoincident) {
    c.normal = R * (diff / c.separation);
  } else {
    // Touching (to rounding): the face the point is least inside of is the way out.
    int face = 0;
    phi(t_best, &face);
    c.normal = R * face_normal(face);
  }
  c.gradient_direction = c.normal;
  return c;
}

}  // namespace

CoreContact detail::axis_contact(const Vector3d& a, const Vector3d& d, const Obstacle& obstacle, double* obstacle_radius) {
  const Vector3d center = obstacle.pose.translation();
  const Matrix3d rotation = obstacle.pose.linear();
  switch (obstacle.type) {
    case ShapeType::kSphere:
      *obstacle_radius = obstacle.radius;
      return point_core(a, d, center);
    case ShapeType::kCapsule: {
      *obstacle_radius = obstacle.radius;
      const Vector3d half = obstacle.half_length * rotation.col(2);
      return segment_core(a, d, center - half, 2.0 * half);
    }
    case ShapeType::kBox:
      *obstacle_radius = 0.0;
      return box_core(a, d, center, rotation, obstacle.half_extents);
    case ShapeType::kPlane:
      *obstacle_radius = 0.0;
      return plane_core(a, d, center, rotation.col(2));
  }
  throw ModelError("capsule_distance: obstacle type " + std::to_string(static_cast<int>(obstacle.type)) +
                   " is not sphere, capsule, box or plane");
}

namespace {

// The closest pair between capsule `capsule`'s axis and the obstacle core, at the current link
// poses in data.
CoreContact core_contact(const RobotModel& model, const RobotData& data, int capsule,
                         const Obstacle& obstacle, double* obstacle_radius) {
  if (capsule < 0 || capsule >= static_cast<int>(model.collision.size())) {
    throw ModelError("capsule_distance: capsule index " + std::to_string(capsule) + " out of range (model has " +
                     std::to_string(model.collision.size()) + " capsules)");
  }
  const Capsule& cap = model.collision[capsule];
  const Matrix3d& R = data.link_rotation[cap.link];
  const Vector3d& t = data.link_position[cap.link];
  const Vector3d a = R * cap.a + t;
  const Vector3d d = R * cap.b + t - a;  // computed the same way for a and b: exactly 0 for a sphere
  return detail::axis_contact(a, d, obstacle, obstacle_radius);
}

DistanceResult to_result(const RobotModel& model, int capsule, const CoreContact& c, double obstacle_radius) {
  const double r = model.collision[capsule].radius;
  DistanceResult out;
  out.distance = c.separation - r - obstacle_radius;
  out.normal = c.normal;
  out.point_on_robot = c.axis_point - r * c.normal;
  out.point_on_obstacle = c.core_point + obstacle_radius * c.normal;
  return out;
}

[[noreturn]] void obstacle_error(const char* what, const std::string& got) {
  throw ModelError(std::string("obstacle: ") + what + ", got " + got);
}

std::string to_text(double x) {
  std::ostringstream s;
  s << x;
  return s.str();
}

std::string to_text(const Vector3d& v) {
  std::ostringstream s;
  s << "[" << v.x() << ", " << v.y() << ", " << v.z() << "]";
  return s.str();
}

bool finite_positive(double x) { return std::isfinite(x) && x > 0.0; }

}  // namespace

void check_obstacle(const Obstacle& obstacle) {
  const Vector3d translation = obstacle.pose.translation();
  if (!translation.allFinite()) obstacle_error("pose translation must be finite", to_text(translation));
  const Matrix3d rotation = obstacle.pose.linear();
  // The box and the plane are placed by the rotation and every formula assumes it is one: a
  // scaled or sheared matrix would silently give wrong distances.
  if (!rotation.allFinite() || !(((rotation.transpose() * rotation) - Matrix3d::Identity()).norm() < 1e-6) ||
      !(rotation.determinant() > 0.0)) {
    std::ostringstream s;
    s << "[" << rotation.row(0) << "; " << rotation.row(1) << "; " << rotation.row(2) << "]";
    obstacle_error("pose rotation must be a rotation matrix (orthonormal, determinant +1)", s.str());
  }
  switch (obstacle.type) {
    case ShapeType::kSphere:
      if (!finite_positive(obstacle.radius)) {
        obstacle_error("sphere radius must be finite and positive", to_text(obstacle.radius));
      }
      return;
    case ShapeType::kCapsule:
      if (!finite_positive(obstacle.radius)) {
        obstacle_error("capsule radius must be finite and positive", to_text(obstacle.radius));
      }
      // A zero half length is a sphere, as for the robot's capsules.
      if (!std::isfinite(obstacle.half_length) || obstacle.half_length < 0.0) {
        obstacle_error("capsule half_length must be finite and non-negative", to_text(obstacle.half_length));
      }
      return;
    case ShapeType::kBox:
      if (!finite_positive(obstacle.half_extents.x()) || !finite_positive(obstacle.half_extents.y()) ||
          !finite_positive(obstacle.half_extents.z())) {
        obstacle_error("box half_extents must be finite and positive", to_text(obstacle.half_extents));
      }
      return;
    case ShapeType::kPlane:
      return;  // the pose is all there is
  }
  obstacle_error("type must be sphere (0), capsule (1), box (2) or plane (3)",
                 std::to_string(static_cast<int>(obstacle.type)));
}

DistanceResult capsule_distance(const RobotModel& model, const RobotData& data, int capsule,
                                const Obstacle& obstacle) {
  double obstacle_radius = 0.0;
  const CoreContact c = core_contact(model, data, capsule, obstacle, &obstacle_radius);
  return to_result(model, capsule, c, obstacle_radius);
}

DistanceResult capsule_distance_gradient(const RobotModel& model, const RobotData& data, int capsule,
                                         const Obstacle& obstacle, Eigen::Ref<Eigen::VectorXd> gradient) {
  const int dof = model.dof();
  if (gradient.size() != dof) {
    throw ModelError("capsule_distance_gradient: gradient must have " + std::to_string(dof) + " entries, got " +
                     std::to_string(gradient.size()));
  }
  double obstacle_radius = 0.0;
  const CoreContact c = core_contact(model, data, capsule, obstacle, &obstacle_radius);
  // The distance is a minimum over the points of both shapes, so (envelope theorem) its
  // derivative is that of the separation at the fixed closest pair: the velocity of the material
  // axis point c along the normal, n^T J_rep with J_rep the linear rows of the point Jacobian
  // (4.6). Taking the surface point c - r n instead gives the same value, since the extra
  // rotational term n.(omega x r n) vanishes. The one exception is an axis crossing a ridge
  // inside a box, where the exact derivative uses the blend of the two face normals (box_core):
  // |blend| n^T J_rep, with |blend| < 1. This is the gradient CFS linearises (7.5) the collision
  // constraint (7.1d) with. The Jacobian lives on the stack (6 x kMaxDof at most): no heap.
  Matrix6J J(6, dof);
  point_jacobian(model, data, model.collision[capsule].link, c.axis_point, J);
  gradient.noalias() = J.topRows<3>().transpose() * c.gradient_direction;
  return to_result(model, capsule, c, obstacle_radius);
}

MinimumDistance minimum_distance(const RobotModel& model, const RobotData& data,
                                 const std::vector<Obstacle>& obstacles) {
  // With no capsule or no obstacle nothing is near: distance +inf, indices -1.
  MinimumDistance best;
  best.result.distance = std::numeric_limits<double>::infinity();
  const int n_capsules = static_cast<int>(model.collision.size());
  for (int o = 0; o < static_cast<int>(obstacles.size()); ++o) {
    for (int c = 0; c < n_capsules; ++c) {
      const DistanceResult r = capsule_distance(model, data, c, obstacles[o]);
      if (r.distance < best.result.distance) {
        best.result = r;
        best.capsule = c;
        best.obstacle = o;
      }
    }
  }
  return best;
}

}  // namespace workcell::core

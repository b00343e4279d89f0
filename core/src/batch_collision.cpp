// Collision distances of many configurations at once; see batch_collision.hpp.
//
// A block of kBatchLanes configurations is evaluated in structure-of-arrays form: every quantity
// is an array over the lanes ([component][lane]) and every formula one operation on GCC vector
// types, i.e. SIMD instructions by construction (AVX2 in one clone of the kernels, SSE2 halves in
// the baseline one). The formulas are those of kinematics.cpp and collision.cpp in the same order
// of operations (sin and cos excepted: the kernel's own, within an ulp of libm's), so the lanes
// agree with the scalar path to rounding. Lane-wise code covers the common cases branch-free
// (selects instead of branches): spheres, capsules (parallel ones included), planes, and boxes the
// axis misses. Axes that touch or enter a box (box_core's depth and face analysis) and the rare
// degenerate contacts (coincident closest points) are handed lane by lane to the scalar path's
// axis_contact, so those lanes get the scalar path's answer, ties and fallbacks included.
#include "workcell/core/batch_collision.hpp"

#include <algorithm>
#include <cmath>
#include <cstring>
#if defined(__SSE2__)
#include <emmintrin.h>
#endif
#include <limits>
#include <string>

#include "collision_internal.hpp"
#include "workcell/core/kinematics.hpp"

namespace workcell::core {
namespace {

constexpr int W = kBatchLanes;
using L1 = BatchData::Lanes<1>;
using L3 = BatchData::Lanes<3>;
using L9 = BatchData::Lanes<9>;
using Joints = BatchData::Lanes<kMaxDof>;  // the block's configurations, [joint][lane]

// The thresholds of collision.cpp: closest points nearer than kCoincident go to the scalar routine
// (its geometric fallback normals); axes within kParallel are parallel, as there.
constexpr double kCoincident = 1e-12;
constexpr double kParallel = 1e-28;
// An axis closer than this to a box may touch or enter it: box_core's regime 1 decides.
constexpr double kBoxContact = 1e-9;

// One value per lane: GCC's vector extension, so that every operation is a SIMD instruction by
// construction (two SSE2 halves in the baseline clone, one AVX2 register in the other) and a
// condition is a lane mask, `m ? a : b` a blend. Only ever used inside always-inline helpers of the
// cloned kernels, never passed between functions compiled for different targets.
#pragma GCC diagnostic ignored "-Wpsabi"  // (that ABI note is about such passing)
using V = double __attribute__((vector_size(8 * W)));
using Mask = decltype(V{} < V{});

#define WORKCELL_INLINE [[gnu::always_inline]] inline
// The block kernels are built twice, for AVX2 and for the x86-64 baseline, and chosen at load time.
// Clang checks the vector calling convention of every call before it inlines, and refuses the
// AVX2 clone's calls to the shared lane helpers; with clang (the fuzz build) the baseline only.
#if defined(__clang__)
#define WORKCELL_LANE_CLONES
#else
#define WORKCELL_LANE_CLONES __attribute__((target_clones("avx2", "default")))
#endif

WORKCELL_INLINE V load(const std::array<double, W>& a) {
  V v;
  std::memcpy(&v, a.data(), sizeof v);
  return v;
}
WORKCELL_INLINE void store(std::array<double, W>& a, V v) { std::memcpy(a.data(), &v, sizeof v); }
WORKCELL_INLINE V splat(double x) { return V{} + x; }
// std::min, std::max and std::clamp, lane-wise, with their argument order.
WORKCELL_INLINE V vmin(V a, V b) { return b < a ? b : a; }
WORKCELL_INLINE V vmax(V a, V b) { return a < b ? b : a; }
WORKCELL_INLINE V clamp01(V v) { return v < 0.0 ? splat(0.0) : (1.0 < v ? splat(1.0) : v); }
WORKCELL_INLINE V vclamp(V v, V lo, V hi) { return v < lo ? lo : (hi < v ? hi : v); }
WORKCELL_INLINE V vabs(V v) { return v < 0.0 ? -v : v; }
WORKCELL_INLINE V vsqrt(V v) {
#if defined(__SSE2__)
  // sqrtpd on each half (SSE2 is the x86-64 baseline): a loop of std::sqrt would keep its errno
  // branch per lane. The arguments are sums of squares, never negative.
  for (int h = 0; h < W; h += 2) {
    __m128d x = _mm_loadu_pd(reinterpret_cast<const double*>(&v) + h);
    _mm_storeu_pd(reinterpret_cast<double*>(&v) + h, _mm_sqrt_pd(x));
  }
#else
  for (int l = 0; l < W; ++l) v[l] = std::sqrt(v[l]);
#endif
  return v;
}

WORKCELL_INLINE bool all_lanes(Mask m) {
  bool all = true;
  for (int l = 0; l < W; ++l) all = all && m[l] != 0;
  return all;
}

struct V3 {
  V x, y, z;
};
WORKCELL_INLINE V3 load(const L3& a) { return {load(a[0]), load(a[1]), load(a[2])}; }
WORKCELL_INLINE void store(L3& a, const V3& v) {
  store(a[0], v.x);
  store(a[1], v.y);
  store(a[2], v.z);
}
WORKCELL_INLINE V3 splat(const Eigen::Vector3d& v) { return {splat(v.x()), splat(v.y()), splat(v.z())}; }
WORKCELL_INLINE V3 operator+(const V3& a, const V3& b) { return {a.x + b.x, a.y + b.y, a.z + b.z}; }
WORKCELL_INLINE V3 operator-(const V3& a, const V3& b) { return {a.x - b.x, a.y - b.y, a.z - b.z}; }
WORKCELL_INLINE V3 operator*(V s, const V3& a) { return {s * a.x, s * a.y, s * a.z}; }
WORKCELL_INLINE V dot(const V3& a, const V3& b) { return a.x * b.x + a.y * b.y + a.z * b.z; }
WORKCELL_INLINE V3 cross(const V3& a, const V3& b) {
  return {a.y * b.z - a.z * b.y, a.z * b.x - a.x * b.z, a.x * b.y - a.y * b.x};
}

// Parameter in [0, 1] of the point of segment p + s d closest to x (collision.cpp's
// closest_parameter); dd = |d|^2, 0 for a degenerate segment.
WORKCELL_INLINE V closest_parameter(const V3& p, const V3& d, V dd, const V3& x) {
  const Mask positive = dd > 0.0;
  const V s = dot(x - p, d) / (positive ? dd : splat(1.0));
  return positive ? clamp01(s) : splat(0.0);
}

// sin and cos of every lane (the joint angles of the block). Cody-Waite reduction by pi/2 with
// pi/2 split in three parts (the first two of 33 significant bits, so that k times them is exact
// for |k| < 2^20), Taylor polynomials on [-pi/4, pi/4] (the first omitted terms, r^19/19! and
// r^20/20!, are below 1e-19), the quadrant by selects: within about an ulp of libm's sin and cos,
// whose per-lane calls were a fifth of the kernel's time. Lanes beyond 1e5 rad (never a joint
// angle, but not excluded) take libm's.
WORKCELL_INLINE void sincos_lanes(V x, V& sine, V& cosine) {
  if (!all_lanes(vabs(x) <= 1e5)) {
    for (int l = 0; l < W; ++l) {
      sine[l] = std::sin(x[l]);
      cosine[l] = std::cos(x[l]);
    }
    return;
  }
  constexpr double kTwoOverPi = 0.6366197723675814;
  constexpr double kPiOver2[3] = {1.5707963267341256, 6.077100506303966e-11, 2.0222662487959506e-21};
  constexpr double kRound = 0x1.8p52;  // adding and subtracting it rounds to the nearest integer
  const V k = (x * kTwoOverPi + kRound) - kRound;
  const V r = ((x - k * kPiOver2[0]) - k * kPiOver2[1]) - k * kPiOver2[2];
  const V r2 = r * r;
  // sin r = r - r^3/3! + ... + r^17/17!, cos r = 1 - r^2/2! + ... - r^18/18! (n! exact in double
  // up to 18!, so each coefficient is the correctly rounded 1/n!).
  V ps = splat(1.0 / 355687428096000.0);
  ps = ps * r2 - 1.0 / 1307674368000.0;
  ps = ps * r2 + 1.0 / 6227020800.0;
  ps = ps * r2 - 1.0 / 39916800.0;
  ps = ps * r2 + 1.0 / 362880.0;
  ps = ps * r2 - 1.0 / 5040.0;
  ps = ps * r2 + 1.0 / 120.0;
  ps = ps * r2 - 1.0 / 6.0;
  const V sin_r = r + (r * r2) * ps;
  V pc = splat(-1.0 / 6402373705728000.0);
  pc = pc * r2 + 1.0 / 20922789888000.0;
  pc = pc * r2 - 1.0 / 87178291200.0;
  pc = pc * r2 + 1.0 / 479001600.0;
  pc = pc * r2 - 1.0 / 3628800.0;
  pc = pc * r2 + 1.0 / 40320.0;
  pc = pc * r2 - 1.0 / 720.0;
  pc = pc * r2 + 1.0 / 24.0;
  pc = pc * r2 - 0.5;
  const V cos_r = 1.0 + r2 * pc;
  // x = k pi/2 + r: quadrant k mod 4 swaps and negates.
  const Mask quadrant = __builtin_convertvector(k, Mask) & 3;
  const Mask swap = (quadrant & 1) != 0, negate_sin = (quadrant & 2) != 0, negate_cos = ((quadrant + 1) & 2) != 0;
  sine = swap ? cos_r : sin_r;
  cosine = swap ? sin_r : cos_r;
  sine = negate_sin ? -sine : sine;
  cosine = negate_cos ? -cosine : cosine;
}

// Forward kinematics of the block (kinematics.cpp's forward_kinematics, lane-wise) and the
// capsules' axis segments.
WORKCELL_LANE_CLONES void block_kinematics(const RobotModel& model, BatchData& data,
                                                                        const Joints& q) {
  const int n = model.dof();
  for (int k = 0; k < 9; ++k) store(data.link_rotation[0][k], splat((k % 4 == 0) ? 1.0 : 0.0));
  for (int k = 0; k < 3; ++k) store(data.link_position[0][k], splat(0.0));
  for (int i = 0; i < n; ++i) {
    const Joint& joint = model.joints[i];
    const double ax = joint.axis.x(), ay = joint.axis.y(), az = joint.axis.z();
    const Eigen::Matrix3d& O = joint.origin_rotation;
    V c, s;
    sincos_lanes(load(q[i]), s, c);
    const V t = 1.0 - c;
    // Rodrigues, as axis_rotation(); row-major.
    const V A[9] = {t * ax * ax + c, t * ax * ay - s * az, t * ax * az + s * ay,
                    t * ax * ay + s * az, t * ay * ay + c, t * ay * az - s * ax,
                    t * ax * az - s * ay, t * ay * az + s * ax, t * az * az + c};
    V Rp[9], Pr[9], R[9];
    for (int k = 0; k < 9; ++k) Rp[k] = load(data.link_rotation[i][k]);
    for (int r = 0; r < 3; ++r) {
      for (int col = 0; col < 3; ++col) {
        Pr[3 * r + col] = O(r, 0) * A[col] + O(r, 1) * A[3 + col] + O(r, 2) * A[6 + col];
      }
    }
    for (int r = 0; r < 3; ++r) {
      for (int col = 0; col < 3; ++col) {
        R[3 * r + col] = Rp[3 * r] * Pr[col] + Rp[3 * r + 1] * Pr[3 + col] + Rp[3 * r + 2] * Pr[6 + col];
        store(data.link_rotation[i + 1][3 * r + col], R[3 * r + col]);
      }
    }
    const Eigen::Vector3d& ot = joint.origin_translation;
    for (int r = 0; r < 3; ++r) {
      const V position = load(data.link_position[i][r]) + (Rp[3 * r] * ot.x() + Rp[3 * r + 1] * ot.y() + Rp[3 * r + 2] * ot.z());
      store(data.link_position[i + 1][r], position);
      store(data.joint_origin_world[i][r], position);
      store(data.joint_axis_world[i][r], R[3 * r] * ax + R[3 * r + 1] * ay + R[3 * r + 2] * az);
    }
  }
  for (std::size_t k = 0; k < model.collision.size(); ++k) {
    const Capsule& cap = model.collision[k];
    const L9& R = data.link_rotation[cap.link];
    const L3& t = data.link_position[cap.link];
    for (int r = 0; r < 3; ++r) {
      const V R0 = load(R[3 * r]), R1 = load(R[3 * r + 1]), R2 = load(R[3 * r + 2]), tr = load(t[r]);
      // As core_contact: a = R a + t, d = (R b + t) - a, exactly 0 for a sphere.
      const V a = (R0 * cap.a.x() + R1 * cap.a.y() + R2 * cap.a.z()) + tr;
      const V b = (R0 * cap.b.x() + R1 * cap.b.y() + R2 * cap.b.z()) + tr;
      store(data.capsule_a[k][r], a);
      store(data.capsule_d[k][r], b - a);
    }
  }
}

// What a lane-wise primitive returns: the separation, the axis point c, the gradient direction n,
// and the lanes it leaves to the scalar routine.
struct LaneContact {
  V separation;
  V3 axis_point, direction;
  Mask rare;
};

// Robot axis p + s d against the point x (point_core). Rare: coincident closest points (the
// normal then comes from the scalar routine's geometry).
WORKCELL_INLINE LaneContact point_lanes(const V3& p, const V3& d, const V3& x) {
  const V3 c = p + closest_parameter(p, d, dot(d, d), x) * d;
  const V3 diff = c - x;
  const V e = vsqrt(dot(diff, diff));
  const Mask ok = e > kCoincident;
  return {e, c, (1.0 / (ok ? e : splat(1.0))) * diff, ~ok};
}

// Robot axis p + s d1 against the obstacle axis q + t d2 (segment_core with the candidates of
// segment_segment_parameters, all evaluated and the smallest taken in the same order, and its
// parallel case). Rare: coincident closest points.
WORKCELL_INLINE LaneContact segment_lanes(const V3& p, const V3& d1, const V3& q, const V3& d2) {
  const V a = dot(d1, d1), e = dot(d2, d2);
  const V3 r = p - q, n = cross(d1, d2);
  const V n2 = dot(n, n);
  const Mask parallel = n2 <= kParallel * a * e;
  auto F = [&](V s, V t) {
    const V3 f = (p + s * d1) - (q + t * d2);
    return dot(f, f);
  };
  // Edge candidates s = 0, s = 1, t = 0, t = 1, then the stationary point, in collision.cpp's order.
  V s = splat(0.0), t = closest_parameter(q, d2, e, p);
  V best = F(s, t);
  auto consider = [&](V s1, V t1, Mask candidate) {
    const V f = F(s1, t1);
    const Mask better = candidate & (f < best);
    best = better ? f : best;
    s = better ? s1 : s;
    t = better ? t1 : t;
  };
  const Mask all = splat(0.0) == 0.0;
  consider(splat(1.0), closest_parameter(q, d2, e, p + d1), all);
  consider(closest_parameter(p, d1, a, q), splat(0.0), all);
  consider(closest_parameter(p, d1, a, q + d2), splat(1.0), all);
  {  // the stationary point, projected back and forth (see segment_segment_parameters)
    V si = clamp01(dot(n, cross(d2, r)) / (n2 > 0.0 ? n2 : splat(1.0)));
    V ti = closest_parameter(q, d2, e, p + si * d1);
    si = closest_parameter(p, d1, a, q + ti * d2);
    ti = closest_parameter(q, d2, e, p + si * d1);
    consider(si, ti, ~parallel);
  }
  // Parallel axes that overlap (projected onto the first): the middle of the overlap, as the
  // scalar routine; without overlap the edge candidates above hold.
  {
    const V a_safe = a > 0.0 ? a : splat(1.0);
    const V s0 = dot(q - p, d1) / a_safe, s1 = dot((q + d2) - p, d1) / a_safe;
    const V lo = vmax(splat(0.0), vmin(s0, s1)), hi = vmin(splat(1.0), vmax(s0, s1));
    const V sm = 0.5 * (lo + hi);
    const Mask overlap = parallel & (lo <= hi);
    t = overlap ? closest_parameter(q, d2, e, p + sm * d1) : t;
    s = overlap ? sm : s;
  }
  // Degenerate segments are points: point-segment distance, as the scalar routine.
  const Mask a0 = ~(a > 0.0), e0 = ~(e > 0.0);
  const V s_point = closest_parameter(p, d1, a, q), t_point = closest_parameter(q, d2, e, p);
  s = a0 ? splat(0.0) : (e0 ? s_point : s);
  t = a0 ? (e0 ? splat(0.0) : t_point) : (e0 ? splat(0.0) : t);
  const V3 c = p + s * d1;
  const V3 diff = c - (q + t * d2);
  const V g = vsqrt(dot(diff, diff));
  const Mask ok = g > kCoincident;
  return {g, c, (1.0 / (ok ? g : splat(1.0))) * diff, ~ok};
}

// Robot axis p + s d against the plane through `origin` with unit normal `up` (plane_core).
WORKCELL_INLINE LaneContact plane_lanes(const V3& p, const V3& d, const V3& origin, const V3& up) {
  const V h0 = dot(up, p - origin);
  const V h1 = h0 + dot(up, d);
  const V t = vabs(h1 - h0) <= 1e-15 ? splat(0.5) : (h1 < h0 ? splat(1.0) : splat(0.0));
  const V3 c = p + t * d;
  return {dot(up, c - origin), c, up, splat(0.0) != 0.0};
}

// Robot axis p + s d against an oriented box (centre, rotation R, half extents h) that it misses
// (box_core's regime 2): the squared distance outside the box D(t) is minimised piece by piece
// between the parameters where a coordinate crosses a face plane. The pieces' ends are sorted by a
// sorting network (the order of the scalar insertion sort; unused ends are 1 and give empty
// pieces, skipped as there). Rare: an axis within kBoxContact of the box, which may touch or enter
// it (regime 1, the depth and face analysis, decides).
WORKCELL_INLINE LaneContact box_lanes(const V3& p, const V3& d, const Eigen::Vector3d& center, const Eigen::Matrix3d& R,
                                      const Eigen::Vector3d& half) {
  constexpr int kNetwork[19][2] = {{0, 2}, {1, 3}, {4, 6}, {5, 7}, {0, 4}, {1, 5}, {2, 6}, {3, 7}, {0, 1}, {2, 3},
                                   {4, 5}, {6, 7}, {2, 4}, {3, 5}, {1, 4}, {3, 6}, {1, 2}, {3, 4}, {5, 6}};
  const V3 pc = p - splat(center);
  V u[3], v[3], h[3];  // the segment in the box frame: R^T (p - center), R^T d
  for (int i = 0; i < 3; ++i) {
    u[i] = R(0, i) * pc.x + R(1, i) * pc.y + R(2, i) * pc.z;
    v[i] = R(0, i) * d.x + R(1, i) * d.y + R(2, i) * d.z;
    h[i] = splat(half[i]);
  }
  V knots[8];
  knots[0] = splat(0.0);
  knots[1] = splat(1.0);
  for (int i = 0; i < 3; ++i) {
    const Mask moving = v[i] != 0.0;
    const V vi = moving ? v[i] : splat(1.0);
    const V t_plus = (h[i] - u[i]) / vi, t_minus = (-h[i] - u[i]) / vi;
    knots[2 + 2 * i] = (moving & (t_plus > 0.0) & (t_plus < 1.0)) ? t_plus : splat(1.0);
    knots[3 + 2 * i] = (moving & (t_minus > 0.0) & (t_minus < 1.0)) ? t_minus : splat(1.0);
  }
  for (const auto& [i, j] : kNetwork) {
    const V lo = vmin(knots[i], knots[j]), hi = vmax(knots[i], knots[j]);
    knots[i] = lo;
    knots[j] = hi;
  }
  auto squared_outside = [&](V t) {
    V f = splat(0.0);
    for (int i = 0; i < 3; ++i) {
      const V e = vmax(vabs(u[i] + t * v[i]) - h[i], splat(0.0));
      f += e * e;
    }
    return f;
  };
  V t_best = splat(0.0), d_best = squared_outside(t_best);
  for (int m = 0; m < 7; ++m) {
    const V t0 = knots[m], t1 = knots[m + 1];
    if (all_lanes(t0 >= 1.0)) break;  // sorted: only the empty pieces [1, 1] are left
    const V mid = 0.5 * (t0 + t1);
    V num = splat(0.0), den = splat(0.0);  // D'(t) = 2 (den t + num) on this piece
    for (int i = 0; i < 3; ++i) {
      // Which side of its two faces coordinate i is on, throughout this piece.
      const V x_mid = u[i] + mid * v[i];
      const Mask above = x_mid > h[i], below = x_mid < -h[i];
      const V side = above ? splat(1.0) : (below ? splat(-1.0) : splat(0.0));
      const Mask outside = above | below;
      num += outside ? (side * u[i] - h[i]) * side * v[i] : splat(0.0);
      den += outside ? v[i] * v[i] : splat(0.0);
    }
    const Mask curved = den > 0.0;
    const V t = curved ? vclamp(-num / (curved ? den : splat(1.0)), t0, t1) : t0;
    const V f = squared_outside(t);
    const Mask better = (t1 > t0) & (f < d_best);
    d_best = better ? f : d_best;
    t_best = better ? t : t_best;
  }
  V x[3], diff[3];
  for (int i = 0; i < 3; ++i) {
    x[i] = u[i] + t_best * v[i];
    diff[i] = x[i] - vmin(vmax(x[i], -h[i]), h[i]);  // x minus the box's closest point
  }
  const V g = vsqrt(diff[0] * diff[0] + diff[1] * diff[1] + diff[2] * diff[2]);
  const Mask ok = g > kBoxContact;
  const V inv = 1.0 / (ok ? g : splat(1.0));
  V c[3], n[3];
  for (int r = 0; r < 3; ++r) {
    c[r] = center[r] + (R(r, 0) * x[0] + R(r, 1) * x[1] + R(r, 2) * x[2]);
    n[r] = (R(r, 0) * diff[0] + R(r, 1) * diff[1] + R(r, 2) * diff[2]) * inv;
  }
  return {g, {c[0], c[1], c[2]}, {n[0], n[1], n[2]}, ~ok};
}

// One pair over the block's lanes: the distance, the axis point and the gradient direction.
WORKCELL_LANE_CLONES void block_pair(const RobotModel& model, BatchData& data,
                                                                  int capsule, const Obstacle& obstacle, int pair) {
  const L3& pa = data.capsule_a[capsule];
  const L3& pd = data.capsule_d[capsule];
  const V3 p = load(pa), d = load(pd);
  const Eigen::Vector3d center = obstacle.pose.translation();
  double obstacle_radius = 0.0;
  LaneContact contact;
  switch (obstacle.type) {
    case ShapeType::kSphere:
      obstacle_radius = obstacle.radius;
      contact = point_lanes(p, d, splat(center));
      break;
    case ShapeType::kCapsule: {
      obstacle_radius = obstacle.radius;
      const Eigen::Vector3d half = obstacle.half_length * obstacle.pose.linear().col(2);
      contact = segment_lanes(p, d, splat(Eigen::Vector3d(center - half)), splat(Eigen::Vector3d(2.0 * half)));
      break;
    }
    case ShapeType::kBox:
      contact = box_lanes(p, d, center, obstacle.pose.linear(), obstacle.half_extents);
      break;
    case ShapeType::kPlane:
    default:  // (check_obstacle admits no other type)
      contact = plane_lanes(p, d, splat(center), splat(Eigen::Vector3d(obstacle.pose.linear().col(2))));
      break;
  }
  L1& sep = data.distance[pair];
  L3& c = data.axis_point[pair];
  L3& n = data.gradient_direction[pair];
  store(sep[0], contact.separation);
  store(c, contact.axis_point);
  store(n, contact.direction);
  for (int l = 0; l < W; ++l) {
    if (!contact.rare[l]) continue;
    const Eigen::Vector3d a(pa[0][l], pa[1][l], pa[2][l]), dl(pd[0][l], pd[1][l], pd[2][l]);
    const detail::CoreContact scalar = detail::axis_contact(a, dl, obstacle, &obstacle_radius);
    sep[0][l] = scalar.separation;
    for (int r = 0; r < 3; ++r) {
      c[r][l] = scalar.axis_point[r];
      n[r][l] = scalar.gradient_direction[r];
    }
  }
  const double radii = model.collision[capsule].radius + obstacle_radius;
  store(sep[0], load(sep[0]) - radii);  // as to_result: separation - r - r_obstacle
}

// d distance / dq of one pair for every lane: n^T J_linear(c) (capsule_distance_gradient), into
// out[lane * stride + j].
WORKCELL_LANE_CLONES void block_gradient(const RobotModel& model, const BatchData& data,
                                                                      int capsule, int pair, double* out,
                                                                      std::ptrdiff_t stride, int lanes) {
  const int link = model.collision[capsule].link;
  const V3 c = load(data.axis_point[pair]);
  const V3 g = load(data.gradient_direction[pair]);
  std::array<double, W> column;
  for (int j = 0; j < model.dof(); ++j) {
    if (j < link) {  // joint j moves link j+1 and everything after it
      store(column, dot(cross(load(data.joint_axis_world[j]), c - load(data.joint_origin_world[j])), g));
    } else {
      column.fill(0.0);
    }
    for (int l = 0; l < lanes; ++l) out[l * stride + j] = column[l];
  }
}

// Distances of every pair at the block's configurations into data.distance (and the contact
// geometry the gradients need).
void block_distances(const RobotModel& model, BatchData& data, const Joints& q, const std::vector<Obstacle>& obstacles,
                     const PairsRef& pairs) {
  block_kinematics(model, data, q);
  for (int k = 0; k < pairs.rows(); ++k) block_pair(model, data, pairs(k, 0), obstacles[pairs(k, 1)], k);
}

void reserve_pairs(BatchData& data, int n_pairs) {
  if (static_cast<int>(data.distance.size()) < n_pairs) {
    data.distance.resize(n_pairs);
    data.axis_point.resize(n_pairs);
    data.gradient_direction.resize(n_pairs);
  }
}

void check_rows(const RobotModel& model, const ConfigurationsRef& Q, const char* what) {
  if (Q.cols() != model.dof()) {
    throw ModelError(std::string(what) + ": expected " + std::to_string(model.dof()) + " columns, got " +
                     std::to_string(Q.cols()));
  }
  for (Eigen::Index i = 0; i < Q.rows(); ++i) {
    if (!Q.row(i).allFinite()) throw ModelError(std::string(what) + ": row " + std::to_string(i) + " is not finite");
  }
}

}  // namespace

BatchData::BatchData(const RobotModel& model)
    : capsule_a(model.collision.size()), capsule_d(model.collision.size()), scalar(model), arms(lever_arms(model)) {}

void check_pairs(const RobotModel& model, const std::vector<Obstacle>& obstacles, const PairsRef& pairs) {
  for (const Obstacle& o : obstacles) check_obstacle(o);
  const int n_capsules = static_cast<int>(model.collision.size());
  const int n_obstacles = static_cast<int>(obstacles.size());
  for (Eigen::Index k = 0; k < pairs.rows(); ++k) {
    if (pairs(k, 0) < 0 || pairs(k, 0) >= n_capsules || pairs(k, 1) < 0 || pairs(k, 1) >= n_obstacles) {
      throw ModelError("pairs: row " + std::to_string(k) + " (" + std::to_string(pairs(k, 0)) + ", " +
                       std::to_string(pairs(k, 1)) + ") is not a (capsule, obstacle) index pair (" +
                       std::to_string(n_capsules) + " capsules, " + std::to_string(n_obstacles) + " obstacles)");
    }
  }
}

void batch_pair_distances(const RobotModel& model, BatchData& data, const ConfigurationsRef& Q,
                          const std::vector<Obstacle>& obstacles, const PairsRef& pairs, double* D, double* G) {
  check_rows(model, Q, "configurations");
  check_pairs(model, obstacles, pairs);
  const int dof = model.dof();
  const int P = static_cast<int>(pairs.rows());
  const Eigen::Index m = Q.rows();
  if (P == 0 || m == 0) return;
  reserve_pairs(data, P);
  Joints q;
  for (Eigen::Index first = 0; first < m; first += W) {
    const int lanes = static_cast<int>(std::min<Eigen::Index>(W, m - first));
    for (int l = 0; l < W; ++l) {  // a short last block repeats its last configuration
      const Eigen::Index row = first + std::min(l, lanes - 1);
      for (int j = 0; j < dof; ++j) q[j][l] = Q(row, j);
    }
    block_distances(model, data, q, obstacles, pairs);
    for (int l = 0; l < lanes; ++l) {
      double* d = D + (first + l) * P;
      for (int k = 0; k < P; ++k) d[k] = data.distance[k][0][l];
    }
    if (G != nullptr) {
      for (int k = 0; k < P; ++k) {
        block_gradient(model, data, pairs(k, 0), k, G + (first * P + k) * dof, static_cast<std::ptrdiff_t>(P) * dof,
                       lanes);
      }
    }
  }
}

void batch_block_distances(const RobotModel& model, BatchData& data, const double* const* q, int n,
                           const std::vector<Obstacle>& obstacles, const PairsRef& pairs, double* D) {
  const int P = static_cast<int>(pairs.rows());
  if (n <= 0 || P == 0) return;
  reserve_pairs(data, P);
  Joints lanes;
  for (int l = 0; l < W; ++l) {  // a short block repeats its last configuration
    const double* row = q[std::min(l, n - 1)];
    for (int j = 0; j < model.dof(); ++j) lanes[j][l] = row[j];
  }
  block_distances(model, data, lanes, obstacles, pairs);
  for (int l = 0; l < std::min(n, W); ++l) {
    for (int k = 0; k < P; ++k) D[l * P + k] = data.distance[k][0][l];
  }
}

Eigen::VectorXd lever_arms(const RobotModel& model) {
  const int dof = model.dof();
  RobotData data(model);
  forward_kinematics(model, data, Eigen::VectorXd::Zero(dof));
  std::vector<double> links(dof);  // distance between the origins of links i and i + 1
  for (int i = 0; i < dof; ++i) links[i] = (data.link_position[i + 1] - data.link_position[i]).norm();
  Eigen::VectorXd arms = Eigen::VectorXd::Zero(dof);
  for (int j = 1; j <= dof; ++j) {  // joint j moves link j and everything after it
    for (const Capsule& capsule : model.collision) {
      if (capsule.link < j) continue;
      double chain = 0.0;
      for (int i = j; i < capsule.link; ++i) chain += links[i];
      const double extent = std::max(capsule.a.norm(), capsule.b.norm()) + capsule.radius;
      arms[j - 1] = std::max(arms[j - 1], chain + extent);
    }
  }
  return arms;
}

int step_samples(const Eigen::VectorXd& arms, const double* a, const double* b, int dof, double resolution_m) {
  double sweep = 0.0;  // bound on any point's travel over the step
  for (int j = 0; j < dof; ++j) sweep += arms[j] * std::abs(b[j] - a[j]);
  const double count = std::ceil(sweep / resolution_m);
  if (!(count <= 1e7)) {
    throw ModelError("resolution_m: a step of " + std::to_string(sweep) + " m robot travel would need " +
                     std::to_string(count) + " samples at resolution_m = " + std::to_string(resolution_m) +
                     " (more than 10^7)");
  }
  return std::max(1, static_cast<int>(count));
}

void step_minima(const RobotModel& model, BatchData& data, const ConfigurationsRef& knots,
                 const std::vector<Obstacle>& obstacles, const PairsRef& pairs, double resolution_m, double* D,
                 double* S, double* G, const bool* steps, double above) {
  check_rows(model, knots, "knots");
  if (knots.rows() < 1) throw ModelError("knots: need at least one row (K + 1 knots for K steps), got none");
  if (!(std::isfinite(resolution_m) && resolution_m > 0.0)) {
    throw ModelError("resolution_m: must be finite and > 0, got " + std::to_string(resolution_m));
  }
  if (std::isnan(above)) throw ModelError("above: must not be NaN (+inf: no pruning)");
  check_pairs(model, obstacles, pairs);
  const int dof = model.dof();
  const int P = static_cast<int>(pairs.rows());
  const Eigen::Index K = knots.rows() - 1;
  if (P == 0 || K == 0) return;
  reserve_pairs(data, P);
  const Eigen::VectorXd& arms = data.arms;
  const bool pruning = above < std::numeric_limits<double>::infinity();
  const std::size_t KP = static_cast<std::size_t>(K) * P;
  data.step_count.assign(K, -1);  // -1: a step the mask leaves out
  data.best_sample.assign(KP, 0);
  data.best_contact.resize(KP);
  for (Eigen::Index k = 0; k < K; ++k) {
    if (steps != nullptr && !steps[k]) {
      std::fill(D + k * P, D + (k + 1) * P, std::numeric_limits<double>::infinity());
      std::fill(S + k * P, S + (k + 1) * P, -1.0);
      std::fill(G + k * P * dof, G + (k + 1) * P * dof, 0.0);
      continue;
    }
    const double* a = knots.data() + k * knots.outerStride();
    data.step_count[k] = step_samples(arms, a, a + knots.outerStride(), dof, resolution_m);
    std::fill(D + k * P, D + (k + 1) * P, std::numeric_limits<double>::infinity());
  }
  // With `above`: the pairs of a step whose distance provably stays above it are not sampled.
  // Distance is 1-Lipschitz in the robot's displacement and no point moves farther than
  // sweep = lever_arms . |b - a| over the step, so d(s) >= max(d(0) - s sweep, d(1) - (1 - s) sweep)
  // and the minimum over the step is at least (d(0) + d(1) - sweep) / 2 (or min(d(0), d(1)) when
  // they differ by more than sweep): the knots' distances bound every step's.
  data.active.assign(KP, 1);
  if (pruning) {
    data.knot_distance.resize(static_cast<std::size_t>(K + 1) * P);
    Joints qk;
    for (Eigen::Index first = 0; first <= K; first += W) {
      const int lanes = static_cast<int>(std::min<Eigen::Index>(W, K + 1 - first));
      for (int l = 0; l < W; ++l) {
        const double* row = knots.data() + (first + std::min(l, lanes - 1)) * knots.outerStride();
        for (int j = 0; j < dof; ++j) qk[j][l] = row[j];
      }
      block_distances(model, data, qk, obstacles, pairs);
      for (int l = 0; l < lanes; ++l) {
        for (int p = 0; p < P; ++p) data.knot_distance[(first + l) * P + p] = data.distance[p][0][l];
      }
    }
    for (Eigen::Index k = 0; k < K; ++k) {
      if (data.step_count[k] < 0) continue;
      const double* a = knots.data() + k * knots.outerStride();
      const double* b = a + knots.outerStride();
      double sweep = 0.0;
      for (int j = 0; j < dof; ++j) sweep += arms[j] * std::abs(b[j] - a[j]);
      int sampled = 0;
      for (int p = 0; p < P; ++p) {
        const double d0 = data.knot_distance[k * P + p], d1 = data.knot_distance[(k + 1) * P + p];
        const double bound = std::abs(d0 - d1) <= sweep ? 0.5 * (d0 + d1 - sweep) : std::min(d0, d1);
        const std::size_t at = static_cast<std::size_t>(k) * P + p;
        if (bound > above) {
          data.active[at] = 0;
          D[at] = bound;
          S[at] = -1.0;
          std::fill(G + at * dof, G + (at + 1) * dof, 0.0);
        } else {
          ++sampled;
        }
      }
      if (sampled == 0) data.step_count[k] = -2;  // nothing to sample (-2: D, S, G already set)
    }
  }
  // The sample a + (i / count) (b - a) of step k, as check_path forms them, into lane l of q.
  Joints q;
  auto put = [&](Eigen::Index k, int i, int l) {
    const double* a = knots.data() + k * knots.outerStride();
    const double* b = a + knots.outerStride();
    const double s = static_cast<double>(i) / data.step_count[k];
    for (int j = 0; j < dof; ++j) q[j][l] = a[j] + s * (b[j] - a[j]);
  };
  auto pad = [&](int n) {  // a short block repeats its last configuration
    for (int l = n; l < W; ++l) {
      for (int j = 0; j < dof; ++j) q[j][l] = q[j][n - 1];
    }
  };

  // 1. The samples of all flagged steps, streamed through full blocks (a block may hold the end
  //    of one step and the start of the next), each lane's distances folded into its step's
  //    minima; strict <, lanes in path order: the first sample attaining the minimum.
  std::array<Eigen::Index, W> lane_step;
  std::array<int, W> lane_sample;
  int n = 0;
  auto scan = [&]() {
    pad(n);
    block_kinematics(model, data, q);
    for (int p = 0; p < P; ++p) {
      bool needed = !pruning;  // by any of the block's steps
      for (int l = 0; l < n && !needed; ++l) needed = data.active[static_cast<std::size_t>(lane_step[l]) * P + p];
      if (!needed) continue;
      block_pair(model, data, pairs(p, 0), obstacles[pairs(p, 1)], p);
      for (int l = 0; l < n; ++l) {
        const double v = data.distance[p][0][l];
        const std::size_t at = static_cast<std::size_t>(lane_step[l]) * P + p;
        if (data.active[at] && v < D[at]) {
          D[at] = v;
          data.best_sample[at] = lane_sample[l];
          auto& contact = data.best_contact[at];  // what the gradient needs: axis point, direction
          for (int r = 0; r < 3; ++r) {
            contact[r] = data.axis_point[p][r][l];
            contact[3 + r] = data.gradient_direction[p][r][l];
          }
        }
      }
    }
    n = 0;
  };
  for (Eigen::Index k = 0; k < K; ++k) {
    for (int i = 0; i <= data.step_count[k]; ++i) {  // (none for a step left out: count < 0)
      put(k, i, n);
      lane_step[n] = k;
      lane_sample[n] = i;
      if (++n == W) scan();
    }
  }
  if (n > 0) scan();

  // 2. The gradients n^T J_linear(c) at the minimising samples, from the contact kept in the scan
  //    and the joint frames of that sample: the distinct samples of each step (the pairs whose
  //    minimum falls on the same sample share them; few per step) get their FK in blocks.
  data.distinct.clear();
  data.best_distinct.assign(KP, 0);
  for (Eigen::Index k = 0; k < K; ++k) {
    if (data.step_count[k] < 0) continue;
    const int start = static_cast<int>(data.distinct.size());
    for (int p = 0; p < P; ++p) {
      const std::size_t at = static_cast<std::size_t>(k) * P + p;
      if (!data.active[at]) continue;
      const int i = data.best_sample[at];
      S[at] = static_cast<double>(i) / data.step_count[k];
      int id = start;
      while (id < static_cast<int>(data.distinct.size()) && data.distinct[id].second != i) ++id;
      if (id == static_cast<int>(data.distinct.size())) data.distinct.emplace_back(k, i);
      data.best_distinct[at] = id;
    }
  }
  const int n_distinct = static_cast<int>(data.distinct.size());
  for (int first = 0; first < n_distinct; first += W) {
    n = std::min(W, n_distinct - first);
    for (int l = 0; l < n; ++l) put(data.distinct[first + l].first, data.distinct[first + l].second, l);
    pad(n);
    block_kinematics(model, data, q);
    for (Eigen::Index k = data.distinct[first].first; k <= data.distinct[first + n - 1].first; ++k) {
      if (data.step_count[k] < 0) continue;
      for (int p = 0; p < P; ++p) {
        const std::size_t at = static_cast<std::size_t>(k) * P + p;
        const int l = data.best_distinct[at] - first;
        if (!data.active[at] || l < 0 || l >= n) continue;
        const auto& contact = data.best_contact[at];
        const int link = model.collision[pairs(p, 0)].link;
        double* g = G + at * dof;
        for (int j = 0; j < dof; ++j) {
          if (j >= link) {  // joint j moves link j+1 and everything after it
            g[j] = 0.0;
            continue;
          }
          const auto& z = data.joint_axis_world[j];
          const auto& o = data.joint_origin_world[j];
          const double vx = contact[0] - o[0][l], vy = contact[1] - o[1][l], vz = contact[2] - o[2][l];
          g[j] = (z[1][l] * vz - z[2][l] * vy) * contact[3] + (z[2][l] * vx - z[0][l] * vz) * contact[4] +
                 (z[0][l] * vy - z[1][l] * vx) * contact[5];
        }
      }
    }
  }
}

void pair_distances_at(const RobotModel& model, BatchData& data, const ConfigurationsRef& knots,
                       const std::vector<Obstacle>& obstacles, const PairsRef& pairs, const std::int64_t* steps,
                       const double* s, const std::int64_t* pair_index, int M, double* D, double* G) {
  check_rows(model, knots, "knots");
  check_pairs(model, obstacles, pairs);
  const int dof = model.dof();
  const std::int64_t K = knots.rows() - 1, P = pairs.rows();
  for (int i = 0; i < M; ++i) {
    if (steps[i] < 0 || steps[i] >= K) {
      throw ModelError("steps: entry " + std::to_string(i) + " is " + std::to_string(steps[i]) + ", not a step in [0, " +
                       std::to_string(K) + ")");
    }
    if (!(s[i] >= 0.0 && s[i] <= 1.0)) {
      throw ModelError("s: entry " + std::to_string(i) + " is " + std::to_string(s[i]) + ", not in [0, 1]");
    }
    if (pair_index[i] < 0 || pair_index[i] >= P) {
      throw ModelError("pair_index: entry " + std::to_string(i) + " is " + std::to_string(pair_index[i]) +
                       ", not a row of pairs [0, " + std::to_string(P) + ")");
    }
  }
  // Visit the entries in (step, s) order so that equal points are neighbours: one FK each.
  std::vector<int>& order = data.order;
  order.resize(M);
  for (int i = 0; i < M; ++i) order[i] = i;
  std::sort(order.begin(), order.end(), [&](int x, int y) { return steps[x] != steps[y] ? steps[x] < steps[y] : s[x] < s[y]; });
  VectorJ q(dof);
  for (int n = 0; n < M; ++n) {
    const int i = order[n];
    if (n == 0 || steps[i] != steps[order[n - 1]] || s[i] != s[order[n - 1]]) {
      const double* a = knots.data() + steps[i] * knots.outerStride();
      const double* b = a + knots.outerStride();
      for (int j = 0; j < dof; ++j) q[j] = a[j] + s[i] * (b[j] - a[j]);
      forward_kinematics(model, data.scalar, q);
    }
    const std::int64_t p = pair_index[i];
    D[i] = capsule_distance_gradient(model, data.scalar, pairs(p, 0), obstacles[pairs(p, 1)],
                                     Eigen::Map<Eigen::VectorXd>(G + static_cast<std::ptrdiff_t>(i) * dof, dof))
               .distance;
  }
}

}  // namespace workcell::core

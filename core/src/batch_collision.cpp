// Collision distances of many configurations at once; see batch_collision.hpp.
//
// A block of kBatchLanes configurations is evaluated in structure-of-arrays form: every quantity
// is an array over the lanes ([component][lane]), and each formula is one loop over the lanes,
// which the compiler turns into SIMD instructions (SSE2 in the baseline clone, AVX2 in the other).
// The formulas are those of kinematics.cpp and collision.cpp, in the same order of operations, so
// the lanes agree with the scalar path to rounding. Lane-wise code covers the common cases
// branch-free (selects instead of branches): spheres, capsules and planes. Boxes (a case analysis
// over faces and pieces, see box_core) and the rare degenerate contacts (coincident closest points,
// parallel axes) are handed lane by lane to the scalar path's axis_contact, so every lane gets the
// scalar path's answer, ties and fallbacks included.
#include "workcell/core/batch_collision.hpp"

#include <algorithm>
#include <cmath>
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

// The thresholds of collision.cpp (kCoincident, kParallel): a lane beyond them goes to the scalar
// routine, which has the geometric fallbacks.
constexpr double kCoincident = 1e-12;
constexpr double kParallel = 1e-28;

#define WORKCELL_LANES for (int l = 0; l < W; ++l)
#define WORKCELL_INLINE [[gnu::always_inline]] inline

WORKCELL_INLINE double dot3(const L3& u, int l, const Eigen::Vector3d& v) {
  return u[0][l] * v.x() + u[1][l] * v.y() + u[2][l] * v.z();
}

// Parameter in [0, 1] of the point of segment p + s d closest to x (collision.cpp's
// closest_parameter), one lane; dd = |d|^2.
WORKCELL_INLINE double closest_parameter(double px, double py, double pz, double dx, double dy, double dz, double dd,
                                         double xx, double xy, double xz) {
  const double s = ((xx - px) * dx + (xy - py) * dy + (xz - pz) * dz) / (dd > 0.0 ? dd : 1.0);
  return dd > 0.0 ? std::clamp(s, 0.0, 1.0) : 0.0;
}

// Forward kinematics of the block (kinematics.cpp's forward_kinematics, lane-wise) and the
// capsules' axis segments.
__attribute__((target_clones("avx2", "default"))) void block_kinematics(const RobotModel& model, BatchData& data,
                                                                        const Joints& q) {
  const int n = model.dof();
  for (int k = 0; k < 9; ++k) WORKCELL_LANES data.link_rotation[0][k][l] = (k % 4 == 0) ? 1.0 : 0.0;
  for (int k = 0; k < 3; ++k) WORKCELL_LANES data.link_position[0][k][l] = 0.0;
  for (int i = 0; i < n; ++i) {
    const Joint& joint = model.joints[i];
    const double ax = joint.axis.x(), ay = joint.axis.y(), az = joint.axis.z();
    const Eigen::Matrix3d& O = joint.origin_rotation;
    const L9& Rp = data.link_rotation[i];
    L9 A, Pr;
    WORKCELL_LANES {  // Rodrigues, as axis_rotation()
      const double c = std::cos(q[i][l]), s = std::sin(q[i][l]), t = 1.0 - c;
      A[0][l] = t * ax * ax + c;
      A[1][l] = t * ax * ay - s * az;
      A[2][l] = t * ax * az + s * ay;
      A[3][l] = t * ax * ay + s * az;
      A[4][l] = t * ay * ay + c;
      A[5][l] = t * ay * az - s * ax;
      A[6][l] = t * ax * az - s * ay;
      A[7][l] = t * ay * az + s * ax;
      A[8][l] = t * az * az + c;
    }
    for (int r = 0; r < 3; ++r) {
      for (int c = 0; c < 3; ++c) {
        WORKCELL_LANES Pr[3 * r + c][l] = O(r, 0) * A[c][l] + O(r, 1) * A[3 + c][l] + O(r, 2) * A[6 + c][l];
      }
    }
    L9& R = data.link_rotation[i + 1];
    for (int r = 0; r < 3; ++r) {
      for (int c = 0; c < 3; ++c) {
        WORKCELL_LANES R[3 * r + c][l] = Rp[3 * r][l] * Pr[c][l] + Rp[3 * r + 1][l] * Pr[3 + c][l] +
                                         Rp[3 * r + 2][l] * Pr[6 + c][l];
      }
    }
    const Eigen::Vector3d& ot = joint.origin_translation;
    for (int r = 0; r < 3; ++r) {
      WORKCELL_LANES {
        data.link_position[i + 1][r][l] = data.link_position[i][r][l] +
                                          (Rp[3 * r][l] * ot.x() + Rp[3 * r + 1][l] * ot.y() + Rp[3 * r + 2][l] * ot.z());
        data.joint_axis_world[i][r][l] = R[3 * r][l] * ax + R[3 * r + 1][l] * ay + R[3 * r + 2][l] * az;
        data.joint_origin_world[i][r][l] = data.link_position[i + 1][r][l];
      }
    }
  }
  for (std::size_t c = 0; c < model.collision.size(); ++c) {
    const Capsule& cap = model.collision[c];
    const L9& R = data.link_rotation[cap.link];
    const L3& t = data.link_position[cap.link];
    for (int r = 0; r < 3; ++r) {
      WORKCELL_LANES {
        // As core_contact: a = R a + t, d = (R b + t) - a, exactly 0 for a sphere.
        const double a = (R[3 * r][l] * cap.a.x() + R[3 * r + 1][l] * cap.a.y() + R[3 * r + 2][l] * cap.a.z()) + t[r][l];
        const double b = (R[3 * r][l] * cap.b.x() + R[3 * r + 1][l] * cap.b.y() + R[3 * r + 2][l] * cap.b.z()) + t[r][l];
        data.capsule_a[c][r][l] = a;
        data.capsule_d[c][r][l] = b - a;
      }
    }
  }
}

// Robot axis p + s d against the point x (point_core). Marks the lanes whose closest points
// coincide (the normal then comes from the scalar routine's geometry).
WORKCELL_INLINE void point_lanes(const L3& p, const L3& d, const Eigen::Vector3d& x, L1& sep, L3& c, L3& n,
                                 std::array<int, W>& rare) {
  WORKCELL_LANES {
    const double dd = d[0][l] * d[0][l] + d[1][l] * d[1][l] + d[2][l] * d[2][l];
    const double s =
        closest_parameter(p[0][l], p[1][l], p[2][l], d[0][l], d[1][l], d[2][l], dd, x.x(), x.y(), x.z());
    const double cx = p[0][l] + s * d[0][l], cy = p[1][l] + s * d[1][l], cz = p[2][l] + s * d[2][l];
    const double ex = cx - x.x(), ey = cy - x.y(), ez = cz - x.z();
    const double e = std::sqrt(ex * ex + ey * ey + ez * ez);
    const double inv = 1.0 / (e > kCoincident ? e : 1.0);
    sep[0][l] = e;
    c[0][l] = cx, c[1][l] = cy, c[2][l] = cz;
    n[0][l] = ex * inv, n[1][l] = ey * inv, n[2][l] = ez * inv;
    rare[l] = !(e > kCoincident);
  }
}

// Robot axis p + s d1 against the obstacle axis q + t d2 (segment_core with the candidates of
// segment_segment_parameters, all evaluated and the smallest taken in the same order). Marks the
// lanes with parallel axes or coincident closest points.
WORKCELL_INLINE void segment_lanes(const L3& p, const L3& d1, const Eigen::Vector3d& q, const Eigen::Vector3d& d2,
                                   L1& sep, L3& c, L3& n, std::array<int, W>& rare) {
  const double e = d2.squaredNorm();
  const double qx = q.x(), qy = q.y(), qz = q.z();
  const double ux = d2.x(), uy = d2.y(), uz = d2.z();
  WORKCELL_LANES {
    const double px = p[0][l], py = p[1][l], pz = p[2][l];
    const double vx = d1[0][l], vy = d1[1][l], vz = d1[2][l];
    const double a = vx * vx + vy * vy + vz * vz;
    auto F = [&](double s, double t) {
      const double fx = (px + s * vx) - (qx + t * ux), fy = (py + s * vy) - (qy + t * uy),
                   fz = (pz + s * vz) - (qz + t * uz);
      return fx * fx + fy * fy + fz * fz;
    };
    // n = d1 x d2, r = p - q
    const double nx = vy * uz - vz * uy, ny = vz * ux - vx * uz, nz = vx * uy - vy * ux;
    const double n2 = nx * nx + ny * ny + nz * nz;
    const bool generic = a > 0.0 && e > 0.0;
    const bool parallel = n2 <= kParallel * a * e;
    // Edge candidates s = 0, s = 1, t = 0, t = 1, in collision.cpp's order.
    double s = 0.0, t = closest_parameter(qx, qy, qz, ux, uy, uz, e, px, py, pz);
    double best = F(s, t);
    auto consider = [&](double s1, double t1, bool candidate = true) {
      const double f = F(s1, t1);
      const bool better = candidate && f < best;
      best = better ? f : best;
      s = better ? s1 : s;
      t = better ? t1 : t;
    };
    consider(1.0, closest_parameter(qx, qy, qz, ux, uy, uz, e, px + vx, py + vy, pz + vz));
    consider(closest_parameter(px, py, pz, vx, vy, vz, a, qx, qy, qz), 0.0);
    consider(closest_parameter(px, py, pz, vx, vy, vz, a, qx + ux, qy + uy, qz + uz), 1.0);
    {  // the stationary point, projected back and forth (see segment_segment_parameters)
      const double rx = px - qx, ry = py - qy, rz = pz - qz;
      const double wx = uy * rz - uz * ry, wy = uz * rx - ux * rz, wz = ux * ry - uy * rx;  // d2 x r
      double si = std::clamp((nx * wx + ny * wy + nz * wz) / (n2 > 0.0 ? n2 : 1.0), 0.0, 1.0);
      double ti = closest_parameter(qx, qy, qz, ux, uy, uz, e, px + si * vx, py + si * vy, pz + si * vz);
      si = closest_parameter(px, py, pz, vx, vy, vz, a, qx + ti * ux, qy + ti * uy, qz + ti * uz);
      ti = closest_parameter(qx, qy, qz, ux, uy, uz, e, px + si * vx, py + si * vy, pz + si * vz);
      consider(si, ti, !parallel);  // (for parallel axes the lane goes to the scalar routine)
    }
    // Degenerate segments are points (point-segment distance, as the scalar routine).
    const bool a0 = !(a > 0.0), e0 = !(e > 0.0);
    const double s_point = closest_parameter(px, py, pz, vx, vy, vz, a, qx, qy, qz);
    const double t_point = closest_parameter(qx, qy, qz, ux, uy, uz, e, px, py, pz);
    s = a0 ? 0.0 : (e0 ? s_point : s);
    t = a0 ? (e0 ? 0.0 : t_point) : (e0 ? 0.0 : t);
    const double cx = px + s * vx, cy = py + s * vy, cz = pz + s * vz;
    const double fx = cx - (qx + t * ux), fy = cy - (qy + t * uy), fz = cz - (qz + t * uz);
    const double g = std::sqrt(fx * fx + fy * fy + fz * fz);
    const double inv = 1.0 / (g > kCoincident ? g : 1.0);
    sep[0][l] = g;
    c[0][l] = cx, c[1][l] = cy, c[2][l] = cz;
    n[0][l] = fx * inv, n[1][l] = fy * inv, n[2][l] = fz * inv;
    rare[l] = !(g > kCoincident) || (generic && parallel);
  }
}

// Robot axis p + s d against the plane through `origin` with unit normal `up` (plane_core).
WORKCELL_INLINE void plane_lanes(const L3& p, const L3& d, const Eigen::Vector3d& origin, const Eigen::Vector3d& up,
                                 L1& sep, L3& c, L3& n) {
  WORKCELL_LANES {
    const double h0 = up.x() * (p[0][l] - origin.x()) + up.y() * (p[1][l] - origin.y()) + up.z() * (p[2][l] - origin.z());
    const double h1 = h0 + dot3(d, l, up);
    const double t = std::abs(h1 - h0) <= 1e-15 ? 0.5 : (h1 < h0 ? 1.0 : 0.0);
    const double cx = p[0][l] + t * d[0][l], cy = p[1][l] + t * d[1][l], cz = p[2][l] + t * d[2][l];
    sep[0][l] = up.x() * (cx - origin.x()) + up.y() * (cy - origin.y()) + up.z() * (cz - origin.z());
    c[0][l] = cx, c[1][l] = cy, c[2][l] = cz;
    n[0][l] = up.x(), n[1][l] = up.y(), n[2][l] = up.z();
  }
}

// One pair over the block's lanes: the distance, the axis point and the gradient direction.
__attribute__((target_clones("avx2", "default"))) void block_pair(const RobotModel& model, BatchData& data,
                                                                  int capsule, const Obstacle& obstacle, int pair) {
  const L3& p = data.capsule_a[capsule];
  const L3& d = data.capsule_d[capsule];
  L1& sep = data.distance[pair];
  L3& c = data.axis_point[pair];
  L3& n = data.gradient_direction[pair];
  std::array<int, W> rare{};
  double obstacle_radius = 0.0;
  const Eigen::Vector3d center = obstacle.pose.translation();
  switch (obstacle.type) {
    case ShapeType::kSphere:
      obstacle_radius = obstacle.radius;
      point_lanes(p, d, center, sep, c, n, rare);
      break;
    case ShapeType::kCapsule: {
      obstacle_radius = obstacle.radius;
      const Eigen::Vector3d half = obstacle.half_length * obstacle.pose.linear().col(2);
      segment_lanes(p, d, center - half, 2.0 * half, sep, c, n, rare);
      break;
    }
    case ShapeType::kPlane:
      plane_lanes(p, d, center, obstacle.pose.linear().col(2), sep, c, n);
      break;
    case ShapeType::kBox:
      rare.fill(1);
      break;
  }
  for (int l = 0; l < W; ++l) {
    if (!rare[l]) continue;
    const Eigen::Vector3d a(p[0][l], p[1][l], p[2][l]), dl(d[0][l], d[1][l], d[2][l]);
    const detail::CoreContact contact = detail::axis_contact(a, dl, obstacle, &obstacle_radius);
    sep[0][l] = contact.separation;
    for (int r = 0; r < 3; ++r) {
      c[r][l] = contact.axis_point[r];
      n[r][l] = contact.gradient_direction[r];
    }
  }
  const double radii = model.collision[capsule].radius + obstacle_radius;
  WORKCELL_LANES sep[0][l] = sep[0][l] - radii;  // as to_result: separation - r - r_obstacle
}

// d distance / dq of one pair for every lane: n^T J_linear(c) (capsule_distance_gradient), into
// out[lane * stride + j].
__attribute__((target_clones("avx2", "default"))) void block_gradient(const RobotModel& model, const BatchData& data,
                                                                      int capsule, int pair, double* out,
                                                                      std::ptrdiff_t stride, int lanes) {
  const int link = model.collision[capsule].link;
  const L3& c = data.axis_point[pair];
  const L3& g = data.gradient_direction[pair];
  std::array<double, W> column;
  for (int j = 0; j < model.dof(); ++j) {
    if (j < link) {  // joint j moves link j+1 and everything after it
      const L3& z = data.joint_axis_world[j];
      const L3& o = data.joint_origin_world[j];
      WORKCELL_LANES {
        const double vx = c[0][l] - o[0][l], vy = c[1][l] - o[1][l], vz = c[2][l] - o[2][l];
        const double jx = z[1][l] * vz - z[2][l] * vy, jy = z[2][l] * vx - z[0][l] * vz, jz = z[0][l] * vy - z[1][l] * vx;
        column[l] = jx * g[0][l] + jy * g[1][l] + jz * g[2][l];
      }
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
    data.best_distance.resize(n_pairs);
    data.best_sample.resize(n_pairs);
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
    : capsule_a(model.collision.size()), capsule_d(model.collision.size()), scalar(model) {}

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
                 double* S, double* G, const bool* steps) {
  check_rows(model, knots, "knots");
  if (knots.rows() < 1) throw ModelError("knots: need at least one row (K + 1 knots for K steps), got none");
  if (!(std::isfinite(resolution_m) && resolution_m > 0.0)) {
    throw ModelError("resolution_m: must be finite and > 0, got " + std::to_string(resolution_m));
  }
  check_pairs(model, obstacles, pairs);
  const int dof = model.dof();
  const int P = static_cast<int>(pairs.rows());
  const Eigen::Index K = knots.rows() - 1;
  if (P == 0 || K == 0) return;
  reserve_pairs(data, P);
  const Eigen::VectorXd arms = lever_arms(model);
  Joints q;
  VectorJ sample(dof);
  for (Eigen::Index k = 0; k < K; ++k) {
    if (steps != nullptr && !steps[k]) {
      std::fill(D + k * P, D + (k + 1) * P, std::numeric_limits<double>::infinity());
      std::fill(S + k * P, S + (k + 1) * P, -1.0);
      std::fill(G + k * P * dof, G + (k + 1) * P * dof, 0.0);
      continue;
    }
    const double* a = knots.data() + k * knots.outerStride();
    const double* b = knots.data() + (k + 1) * knots.outerStride();
    const int count = step_samples(arms, a, b, dof, resolution_m);
    // The samples a + (i / count) (b - a), i = 0..count, as check_path forms them.
    auto fill = [&](int i, double* out) {
      const double s = static_cast<double>(i) / count;
      for (int j = 0; j < dof; ++j) out[j] = a[j] + s * (b[j] - a[j]);
    };
    std::fill(data.best_distance.begin(), data.best_distance.begin() + P, std::numeric_limits<double>::infinity());
    std::fill(data.best_sample.begin(), data.best_sample.begin() + P, 0);
    for (int first = 0; first <= count; first += W) {
      const int lanes = std::min(W, count + 1 - first);
      for (int l = 0; l < W; ++l) {
        fill(first + std::min(l, lanes - 1), sample.data());
        for (int j = 0; j < dof; ++j) q[j][l] = sample[j];
      }
      block_distances(model, data, q, obstacles, pairs);
      for (int p = 0; p < P; ++p) {
        for (int l = 0; l < lanes; ++l) {  // strict <: the first sample attaining the minimum
          const double v = data.distance[p][0][l];
          if (v < data.best_distance[p]) {
            data.best_distance[p] = v;
            data.best_sample[p] = first + l;
          }
        }
      }
    }
    for (int p = 0; p < P; ++p) {
      D[k * P + p] = data.best_distance[p];
      S[k * P + p] = static_cast<double>(data.best_sample[p]) / count;
    }
    // Gradients at the minimising samples: the pairs whose minimum falls on the same sample share
    // one FK (few distinct samples per step: the obstacles near the robot there).
    for (int p = 0; p < P; ++p) data.best_sample[p] = -1 - data.best_sample[p];  // negative: not yet done
    for (int p = 0; p < P; ++p) {
      if (data.best_sample[p] >= 0) continue;
      const int encoded = data.best_sample[p];
      fill(-1 - encoded, sample.data());
      forward_kinematics(model, data.scalar, sample);
      for (int p2 = p; p2 < P; ++p2) {
        if (data.best_sample[p2] != encoded) continue;
        data.best_sample[p2] = -1 - encoded;
        capsule_distance_gradient(model, data.scalar, pairs(p2, 0), obstacles[pairs(p2, 1)],
                                  Eigen::Map<Eigen::VectorXd>(G + (k * P + p2) * dof, dof));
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
  std::vector<int> order(M);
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

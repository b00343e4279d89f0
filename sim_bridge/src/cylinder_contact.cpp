// See cylinder_contact.hpp.
#include "cylinder_contact.hpp"

#include <algorithm>
#include <array>
#include <cmath>
#include <limits>

namespace workcell::sim {

namespace {

constexpr double kPi = 3.14159265358979323846;
// Samples around a circle before refining: 7.5 degrees apart, so that two contacts of a rim (a
// tilted peg touching the wall at its tip and resting on the entrance face) stay apart.
constexpr int kSamples = 48;
// Golden-section steps on a minimum's bracket of two sample spacings: 0.618^30 of 15 degrees is
// 5e-8 rad, a distance error below 1e-12 m on a 13 mm circle.
constexpr int kRefineSteps = 30;

// Nearest point of segment ab to q in a plane, and the squared distance.
Eigen::Vector2d nearest_on_segment(const Eigen::Vector2d& a, const Eigen::Vector2d& b, const Eigen::Vector2d& q) {
  const Eigen::Vector2d ab = b - a;
  const double t = std::clamp((q - a).dot(ab) / ab.squaredNorm(), 0.0, 1.0);
  return a + t * ab;
}

// A circle's signed distance to the other solid as a function of its angle, minimised: calls
// `at(theta)` (which returns the distance) at the samples, refines the deepest sample and every
// other strict local minimum in reach, and emits each with `emit(theta)`. Where more than a
// quarter of the circle is in reach (a rim flat on a face), also emits the samples a quarter, a
// half and three quarters of a turn from the deepest.
template <class At, class Emit>
void circle_minima(At&& at, double reach, Emit&& emit) {
  std::array<double, kSamples> d;
  int deepest = 0, in_reach = 0;
  for (int i = 0; i < kSamples; ++i) {
    d[i] = at(2.0 * kPi * i / kSamples);
    if (d[i] < d[deepest]) deepest = i;
    if (d[i] < reach) ++in_reach;
  }
  if (in_reach == 0) return;
  const double step = 2.0 * kPi / kSamples;
  const auto refine = [&](int i) {
    const double g = 0.5 * (std::sqrt(5.0) - 1.0);
    double lo = (i - 1) * step, hi = (i + 1) * step;
    double x1 = hi - g * (hi - lo), x2 = lo + g * (hi - lo);
    double f1 = at(x1), f2 = at(x2);
    for (int k = 0; k < kRefineSteps; ++k) {
      if (f1 < f2) {
        hi = x2, x2 = x1, f2 = f1;
        x1 = hi - g * (hi - lo), f1 = at(x1);
      } else {
        lo = x1, x1 = x2, f1 = f2;
        x2 = lo + g * (hi - lo), f2 = at(x2);
      }
    }
    emit(f1 < f2 ? x1 : x2);
  };
  refine(deepest);
  for (int i = 0; i < kSamples; ++i) {
    const int prev = (i + kSamples - 1) % kSamples, next = (i + 1) % kSamples;
    const int apart = std::min((i - deepest + kSamples) % kSamples, (deepest - i + kSamples) % kSamples);
    if (i != deepest && apart > 2 && d[i] < reach && d[i] < d[prev] && d[i] <= d[next]) refine(i);
  }
  if (4 * in_reach > kSamples) {
    for (int k = 1; k < 4; ++k) {
      const int j = (deepest + k * kSamples / 4) % kSamples;
      if (d[j] < reach) emit(j * step);
    }
  }
}

// The cylinder's two rims against the other solid (its frame): each rim point p at distance d
// with the other's outward normal n is a contact at p pushing the cylinder along n.
void rim_contacts(const Cylinder& cylinder, const Eigen::Isometry3d& pose, const SignedDistance& other, double reach,
                  std::vector<CylinderContact>& out) {
  const Eigen::Vector3d u = pose.linear().col(0), v = pose.linear().col(1);
  for (int end = 0; end < 2; ++end) {
    const Eigen::Vector3d centre = pose * Eigen::Vector3d(0.0, 0.0, end == 0 ? cylinder.half_length : -cylinder.half_length);
    const auto point = [&](double theta) { return Eigen::Vector3d(centre + cylinder.radius * (std::cos(theta) * u + std::sin(theta) * v)); };
    Eigen::Vector3d normal;
    circle_minima([&](double theta) { return other.distance(point(theta), normal); }, reach, [&](double theta) {
      const Eigen::Vector3d p = point(theta);
      const double distance = other.distance(p, normal);
      out.push_back({p, normal, distance, end});
    });
  }
}

// A convex edge q of the other solid (its frame) at distance d from the cylinder, whose outward
// normal there is n: a contact at the cylinder's point q - d n pushing the cylinder along -n.
void edge_contact(const Cylinder& cylinder, const Eigen::Isometry3d& pose, const Eigen::Isometry3d& inverse,
                  const Eigen::Vector3d& q, int feature, std::vector<CylinderContact>& out) {
  Eigen::Vector3d n_local;
  const double distance = cylinder.distance(inverse * q, n_local);
  const Eigen::Vector3d n = pose.linear() * n_local;
  out.push_back({q - distance * n, -n, distance, feature});
}

}  // namespace

double HoleBlock::distance(const Eigen::Vector3d& p, Eigen::Vector3d& normal) const {
  const double rho = std::hypot(p.x(), p.y());
  const Eigen::Vector2d q(rho, p.z());
  const double r = bore_radius, R = outer_radius, D = depth, H = height, c = chamfer;
  // The section's boundary without its edge on the axis (the chamfer's segment has zero length
  // for a sharp edge), and each segment's outward normal.
  static constexpr int kSegments = 6;
  const std::array<Eigen::Vector2d, kSegments + 1> corner = {
      Eigen::Vector2d(0.0, -H), Eigen::Vector2d(R, -H), Eigen::Vector2d(R, 0.0), Eigen::Vector2d(r + c, 0.0),
      Eigen::Vector2d(r, -c),   Eigen::Vector2d(r, -D), Eigen::Vector2d(0.0, -D)};
  const double diagonal = std::sqrt(0.5);
  const std::array<Eigen::Vector2d, kSegments> outward = {Eigen::Vector2d(0, -1), Eigen::Vector2d(1, 0),
                                                          Eigen::Vector2d(0, 1),  Eigen::Vector2d(-diagonal, diagonal),
                                                          Eigen::Vector2d(-1, 0), Eigen::Vector2d(0, 1)};
  double best = std::numeric_limits<double>::infinity();
  Eigen::Vector2d nearest = q;
  int segment = 0;
  for (int k = 0; k < kSegments; ++k) {
    if ((corner[k + 1] - corner[k]).squaredNorm() == 0.0) continue;
    const Eigen::Vector2d n = nearest_on_segment(corner[k], corner[k + 1], q);
    const double d2 = (q - n).squaredNorm();
    if (d2 < best) best = d2, nearest = n, segment = k;
  }
  const bool in_chamfer = rho >= r && q.y() > -c && rho - r < q.y() + c;
  const bool inside = rho <= R && q.y() >= -H && q.y() <= 0.0 && !(rho < r && q.y() > -D) && !in_chamfer;
  const double d = std::sqrt(best);
  Eigen::Vector2d n2 = d > 1e-15 ? Eigen::Vector2d((inside ? nearest - q : q - nearest) / d) : outward[segment];
  const Eigen::Vector2d radial = rho > 1e-15 ? Eigen::Vector2d(p.x() / rho, p.y() / rho) : Eigen::Vector2d(1.0, 0.0);
  normal = Eigen::Vector3d(n2.x() * radial.x(), n2.x() * radial.y(), n2.y());
  return inside ? -d : d;
}

double Box::distance(const Eigen::Vector3d& p, Eigen::Vector3d& normal) const {
  const Eigen::Vector3d q = p.cwiseAbs() - half_extents;
  const Eigen::Vector3d sign = p.unaryExpr([](double x) { return x < 0.0 ? -1.0 : 1.0; });
  const Eigen::Vector3d outside = q.cwiseMax(0.0);
  const double out = outside.norm();
  if (out > 0.0) {
    normal = sign.cwiseProduct(outside) / out;
    return out;
  }
  int axis = 0;
  q.maxCoeff(&axis);
  normal = Eigen::Vector3d::Zero();
  normal[axis] = sign[axis];
  return q[axis];
}

double Cylinder::distance(const Eigen::Vector3d& p, Eigen::Vector3d& normal) const {
  const double rho = std::hypot(p.x(), p.y());
  const Eigen::Vector2d q(rho - radius, std::abs(p.z()) - half_length);
  const Eigen::Vector2d radial = rho > 1e-15 ? Eigen::Vector2d(p.x() / rho, p.y() / rho) : Eigen::Vector2d(1.0, 0.0);
  const double axial = p.z() < 0.0 ? -1.0 : 1.0;
  Eigen::Vector2d g;  // the gradient in (rho, |z|)
  double d;
  const Eigen::Vector2d outside = q.cwiseMax(0.0);
  if (outside.norm() > 0.0) {
    d = outside.norm();
    g = outside / d;
  } else if (q.x() > q.y()) {
    d = q.x(), g = Eigen::Vector2d(1.0, 0.0);
  } else {
    d = q.y(), g = Eigen::Vector2d(0.0, 1.0);
  }
  normal = Eigen::Vector3d(g.x() * radial.x(), g.x() * radial.y(), g.y() * axial);
  return d;
}

void cylinder_contacts(const Cylinder& cylinder, const Eigen::Isometry3d& pose, const HoleBlock& block, double reach,
                       std::vector<CylinderContact>& out) {
  rim_contacts(cylinder, pose, block, reach, out);
  // The block's convex circular edges: the hole's entrance (the bore's top, or with a chamfer
  // the chamfer's two edges) and the block's top outer edge.
  const Eigen::Isometry3d inverse = pose.inverse();
  const double c = block.chamfer;
  const std::array<Eigen::Vector2d, 3> edges = {Eigen::Vector2d(block.bore_radius, -c),
                                                Eigen::Vector2d(block.bore_radius + c, 0.0),
                                                Eigen::Vector2d(block.outer_radius, 0.0)};
  for (int e = 0; e < 3; ++e) {
    if (e == 1 && c <= 0.0) continue;  // a sharp entrance is one edge
    const double r = edges[e].x(), z = edges[e].y();
    const auto point = [&](double phi) { return Eigen::Vector3d(r * std::cos(phi), r * std::sin(phi), z); };
    Eigen::Vector3d n;
    circle_minima([&](double phi) { return cylinder.distance(inverse * point(phi), n); }, reach,
                  [&](double phi) { edge_contact(cylinder, pose, inverse, point(phi), 2 + e, out); });
  }
}

void cylinder_contacts(const Cylinder& cylinder, const Eigen::Isometry3d& pose, const Box& box, double reach,
                       std::vector<CylinderContact>& out) {
  rim_contacts(cylinder, pose, box, reach, out);
  // The box's corners (its edges against the cylinder's side are left to the rims' contacts).
  const Eigen::Isometry3d inverse = pose.inverse();
  Eigen::Vector3d n;
  for (int k = 0; k < 8; ++k) {
    const Eigen::Vector3d corner((k & 1) ? box.half_extents.x() : -box.half_extents.x(),
                                 (k & 2) ? box.half_extents.y() : -box.half_extents.y(),
                                 (k & 4) ? box.half_extents.z() : -box.half_extents.z());
    if (cylinder.distance(inverse * corner, n) < reach) edge_contact(cylinder, pose, inverse, corner, 2, out);
  }
}

}  // namespace workcell::sim

// Triangles of the scene's shapes: what the cameras draw, and the surface the physics offers
// shapes that have no exact contact with a hole block.
#include "tessellate.hpp"

#include <algorithm>
#include <cmath>
#include <stdexcept>

namespace workcell::sim {

namespace {

constexpr double kPi = 3.14159265358979323846;

// A surface of revolution about z: rings of `around` vertices at (radius, z) of the profile, from
// the top down; a ring of radius 0 is a single pole vertex. Consecutive rings are joined by quads
// (two triangles) or fans, wound counter-clockwise seen from outside.
TriangleMesh lathe(const std::vector<std::pair<double, double>>& profile, int around) {
  TriangleMesh mesh;
  std::vector<std::vector<int>> rings;
  for (const auto& [r, z] : profile) {
    std::vector<int> ring;
    if (r <= 0.0) {
      ring.assign(around, static_cast<int>(mesh.vertices.size()));
      mesh.vertices.emplace_back(0.0f, 0.0f, static_cast<float>(z));
    } else {
      for (int j = 0; j < around; ++j) {
        const double phi = 2.0 * kPi * j / around;
        ring.push_back(static_cast<int>(mesh.vertices.size()));
        mesh.vertices.emplace_back(static_cast<float>(r * std::cos(phi)),
                                   static_cast<float>(r * std::sin(phi)), static_cast<float>(z));
      }
    }
    rings.push_back(std::move(ring));
  }
  for (std::size_t i = 0; i + 1 < rings.size(); ++i) {
    for (int j = 0; j < around; ++j) {
      const int jn = (j + 1) % around;
      const int a = rings[i][j], b = rings[i][jn], c = rings[i + 1][jn], d = rings[i + 1][j];
      if (a != d && d != c) mesh.triangles.push_back({a, d, c});
      if (a != b && b != c) mesh.triangles.push_back({a, c, b});
    }
  }
  return mesh;
}

TriangleMesh box_mesh(const Eigen::Vector3d& h) {
  // Eight shared corners, corner k at (+-hx, +-hy, +-hz) with bit a of k set for + along axis a.
  TriangleMesh mesh;
  for (int k = 0; k < 8; ++k)
    mesh.vertices.emplace_back(static_cast<float>(k & 1 ? h.x() : -h.x()),
                               static_cast<float>(k & 2 ? h.y() : -h.y()),
                               static_cast<float>(k & 4 ? h.z() : -h.z()));
  for (int axis = 0; axis < 3; ++axis) {
    const int b = (axis + 1) % 3, c = (axis + 2) % 3;  // e_b x e_c = e_axis
    for (int sign : {1, -1}) {
      // The face's corners counter-clockwise about +e_axis: (-,-), (+,-), (+,+), (-,+) in (b, c).
      int q[4];
      const int uv[4][2] = {{0, 0}, {1, 0}, {1, 1}, {0, 1}};
      for (int n = 0; n < 4; ++n)
        q[n] = (sign > 0 ? 1 << axis : 0) | (uv[n][0] << b) | (uv[n][1] << c);
      if (sign > 0) {
        mesh.triangles.push_back({q[0], q[1], q[2]});
        mesh.triangles.push_back({q[0], q[2], q[3]});
      } else {  // seen from outside (-e_axis), the same corners turn the other way
        mesh.triangles.push_back({q[0], q[2], q[1]});
        mesh.triangles.push_back({q[0], q[3], q[2]});
      }
    }
  }
  return mesh;
}

}  // namespace

TriangleMesh tessellate(const Shape& shape, int segments) {
  segments = std::max(segments, 4);
  switch (shape.kind) {
    case ShapeKind::kBox:
      return box_mesh(shape.half_extents);
    case ShapeKind::kSphere: {
      const int lat = std::max(2, segments / 2);
      std::vector<std::pair<double, double>> profile;
      for (int i = 0; i <= lat; ++i) {
        const double theta = kPi * i / lat;
        profile.emplace_back(i == 0 || i == lat ? 0.0 : shape.radius * std::sin(theta),
                             shape.radius * std::cos(theta));
      }
      return lathe(profile, segments);
    }
    case ShapeKind::kCylinder: {
      const double r = shape.radius, h = shape.half_length;
      return lathe({{0.0, h}, {r, h}, {r, -h}, {0.0, -h}}, segments);
    }
    case ShapeKind::kCapsule: {
      const int quarter = std::max(2, segments / 4);
      const double r = shape.radius, h = shape.half_length;
      std::vector<std::pair<double, double>> profile;
      for (int i = 0; i <= quarter; ++i) {  // top hemisphere, pole to equator
        const double theta = 0.5 * kPi * i / quarter;
        profile.emplace_back(i == 0 ? 0.0 : r * std::sin(theta), h + r * std::cos(theta));
      }
      for (int i = 0; i <= quarter; ++i) {  // bottom hemisphere, equator to pole
        const double theta = 0.5 * kPi + 0.5 * kPi * i / quarter;
        profile.emplace_back(i == quarter ? 0.0 : r * std::sin(theta), -h + r * std::cos(theta));
      }
      return lathe(profile, segments);
    }
    case ShapeKind::kPlane: {
      TriangleMesh mesh;
      const float s = static_cast<float>(kPlaneHalfSize);
      mesh.vertices = {{-s, -s, 0.0f}, {s, -s, 0.0f}, {s, s, 0.0f}, {-s, s, 0.0f}};
      mesh.triangles = {{0, 1, 2}, {0, 2, 3}};
      return mesh;
    }
    case ShapeKind::kMesh:
      return shape.mesh;
    case ShapeKind::kHole: {  // the block's section, from the bore's bottom out and down (scene.hpp)
      const double r = shape.radius, d = shape.depth, R = shape.outer_radius, H = shape.height, c = shape.chamfer;
      if (c <= 0.0) return lathe({{0.0, -d}, {r, -d}, {r, 0.0}, {R, 0.0}, {R, -H}, {0.0, -H}}, segments);
      return lathe({{0.0, -d}, {r, -d}, {r, -c}, {r + c, 0.0}, {R, 0.0}, {R, -H}, {0.0, -H}}, segments);
    }
  }
  throw std::invalid_argument("tessellate: unknown shape kind");
}

}  // namespace workcell::sim

// Exact contacts of a cylinder (the peg, a grinding pad, the sensor's puck) with the shapes it
// meets in the thesis's tasks: a hole block (the peg in its hole) and a box (a table, a plate).
//
// Bullet meets a cylinder through GJK and EPA, one point per step, with tolerances of tenths of a
// millimetre at the 1 kHz step, and it has no hole: the old scenes built one from 36 wall boxes,
// a polygon 0.05 mm off the circle. At the thesis's H7/h7 fit (0.030 mm of diametral play) both
// errors exceed the play. Here every contact is computed from the exact shapes in double
// precision, as the other shape's signed distance at points of the cylinder's two rims and the
// cylinder's signed distance at points of the other shape's convex edges, each minimum refined
// along its circle to below a nanometre. Plain geometry: no Bullet in this part.
#pragma once

#include <Eigen/Core>
#include <Eigen/Geometry>

#include <vector>

namespace workcell::sim {

// A solid that can say how far a point is from it.
struct SignedDistance {
  virtual ~SignedDistance() = default;
  // Signed distance of `p` (the solid's frame) to the solid's surface, negative inside; `normal`
  // is its gradient: the outward unit normal at the nearest surface point.
  virtual double distance(const Eigen::Vector3d& p, Eigen::Vector3d& normal) const = 0;
};

// ShapeKind::kHole (scene.hpp): a solid of revolution about z whose section in the (rho, z)
// half-plane is the L of the block's wall and bottom, the entrance's corner cut by a 45-degree
// chamfer `chamfer` wide (0: a sharp edge); its frame at the entrance centre, z out.
struct HoleBlock final : SignedDistance {
  double bore_radius = 0.0, depth = 0.0, outer_radius = 0.0, height = 0.0, chamfer = 0.0;
  HoleBlock() = default;
  HoleBlock(double bore_radius, double depth, double outer_radius, double height, double chamfer = 0.0)
      : bore_radius(bore_radius), depth(depth), outer_radius(outer_radius), height(height), chamfer(chamfer) {}
  double distance(const Eigen::Vector3d& p, Eigen::Vector3d& normal) const override;
};

struct Box final : SignedDistance {
  Eigen::Vector3d half_extents = Eigen::Vector3d::Zero();
  Box() = default;
  explicit Box(const Eigen::Vector3d& half_extents) : half_extents(half_extents) {}
  double distance(const Eigen::Vector3d& p, Eigen::Vector3d& normal) const override;
};

// A cylinder about its frame's z axis, ends at +-half_length.
struct Cylinder final : SignedDistance {
  double radius = 0.0, half_length = 0.0;
  Cylinder() = default;
  Cylinder(double radius, double half_length) : radius(radius), half_length(half_length) {}
  double distance(const Eigen::Vector3d& p, Eigen::Vector3d& normal) const override;
};

struct CylinderContact {
  Eigen::Vector3d on_cylinder;  // the contact point on the cylinder's surface
  Eigen::Vector3d normal;       // unit; the other shape pushes the cylinder along it
  double distance;              // along the normal, negative when they overlap
  int feature;                  // 0, 1: the cylinder's rims (+z, -z end); 2+: the other shape's edges
                                // (a hole block: 2 the bore's entrance, 3 the chamfer's top, 4 the
                                // block's outer top edge; a box: 2, its corners)
};

// Contacts of `cylinder` placed at `cylinder_pose` (in the other shape's frame) with the hole
// block or the box, nearer than `reach`; all in the other shape's frame. Per rim or edge: its
// deepest point, other local minima, and where a rim lies on a face (more than a quarter of it
// in reach), three more points a quarter turn apart so that the face is supported. Appends to
// `out`; allocates only as `out` grows.
void cylinder_contacts(const Cylinder& cylinder, const Eigen::Isometry3d& cylinder_pose, const HoleBlock& block,
                       double reach, std::vector<CylinderContact>& out);
void cylinder_contacts(const Cylinder& cylinder, const Eigen::Isometry3d& cylinder_pose, const Box& box, double reach,
                       std::vector<CylinderContact>& out);

}  // namespace workcell::sim

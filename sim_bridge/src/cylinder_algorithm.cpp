// See cylinder_algorithm.hpp.
#include "cylinder_algorithm.hpp"

#include <BulletCollision/CollisionDispatch/btCollisionObjectWrapper.h>

#include <algorithm>

#include "tessellate.hpp"

namespace workcell::sim {

namespace {

Eigen::Isometry3d to_eigen(const btTransform& t) {
  Eigen::Isometry3d T = Eigen::Isometry3d::Identity();
  const btMatrix3x3& m = t.getBasis();
  for (int r = 0; r < 3; ++r)
    for (int c = 0; c < 3; ++c) T.linear()(r, c) = m[r][c];
  T.translation() = Eigen::Vector3d(t.getOrigin().x(), t.getOrigin().y(), t.getOrigin().z());
  return T;
}
btVector3 to_bullet(const Eigen::Vector3d& v) { return btVector3(btScalar(v.x()), btScalar(v.y()), btScalar(v.z())); }

// Segments around the block's surface for the shapes that meet its triangles: 1.7 mm chords on a
// 13 mm bore, finer than the collision margin of the meshes they stand in for.
constexpr int kSurfaceSegments = 48;

}  // namespace

HoleShape::HoleShape(const Shape& shape)
    : block_(shape.radius, shape.depth, shape.outer_radius, shape.height, shape.chamfer) {
  m_shapeType = CUSTOM_CONCAVE_SHAPE_TYPE;
  const TriangleMesh mesh = tessellate(shape, kSurfaceSegments);
  for (const auto& t : mesh.triangles) {
    std::array<btVector3, 3> tri;
    for (int k = 0; k < 3; ++k) {
      const Eigen::Vector3f& v = mesh.vertices[t[k]];
      tri[k] = btVector3(v.x(), v.y(), v.z());
    }
    triangles_.push_back(tri);
  }
}

void HoleShape::getAabb(const btTransform& t, btVector3& aabb_min, btVector3& aabb_max) const {
  const btScalar R = btScalar(block_.outer_radius), H = btScalar(block_.height);
  const btVector3 half(R, R, H / 2), centre(0, 0, -H / 2);
  const btMatrix3x3 abs_basis = t.getBasis().absolute();
  const btVector3 world_centre = t(centre);
  const btVector3 extent(abs_basis[0].dot(half), abs_basis[1].dot(half), abs_basis[2].dot(half));
  const btVector3 margin(getMargin(), getMargin(), getMargin());
  aabb_min = world_centre - extent - margin;
  aabb_max = world_centre + extent + margin;
}

void HoleShape::processAllTriangles(btTriangleCallback* callback, const btVector3& aabb_min, const btVector3& aabb_max) const {
  for (int i = 0; i < int(triangles_.size()); ++i) {
    btVector3 tri[3] = {triangles_[i][0], triangles_[i][1], triangles_[i][2]};
    btVector3 lo = tri[0], hi = tri[0];
    for (int k = 1; k < 3; ++k) {
      lo.setMin(tri[k]);
      hi.setMax(tri[k]);
    }
    if (lo.x() > aabb_max.x() || hi.x() < aabb_min.x() || lo.y() > aabb_max.y() || hi.y() < aabb_min.y() ||
        lo.z() > aabb_max.z() || hi.z() < aabb_min.z())
      continue;
    callback->processTriangle(tri, 0, i);
  }
}

CylinderContactAlgorithm::CylinderContactAlgorithm(const btCollisionAlgorithmConstructionInfo& ci,
                                                   const btCollisionObjectWrapper* body0,
                                                   const btCollisionObjectWrapper* body1)
    : btActivatingCollisionAlgorithm(ci, body0, body1) {}

CylinderContactAlgorithm::~CylinderContactAlgorithm() {
  for (btPersistentManifold* m : manifolds_)
    if (m) m_dispatcher->releaseManifold(m);
}

void CylinderContactAlgorithm::getAllContactManifolds(btManifoldArray& manifolds) {
  for (btPersistentManifold* m : manifolds_)
    if (m) manifolds.push_back(m);
}

void CylinderContactAlgorithm::processCollision(const btCollisionObjectWrapper* body0,
                                                const btCollisionObjectWrapper* body1, const btDispatcherInfo&,
                                                btManifoldResult* result) {
  const bool cylinder_first = body0->getCollisionShape()->getShapeType() == CYLINDER_SHAPE_PROXYTYPE;
  const btCollisionObjectWrapper* cyl_wrap = cylinder_first ? body0 : body1;
  const btCollisionObjectWrapper* other_wrap = cylinder_first ? body1 : body0;
  const auto* bt_cylinder = static_cast<const btCylinderShape*>(cyl_wrap->getCollisionShape());
  const btVector3 half = bt_cylinder->getHalfExtentsWithMargin();  // the true size: a cylinder's margin is inside it
  const Cylinder cylinder(half.x(), half.z());                      // btCylinderShapeZ: z is the axis

  const Eigen::Isometry3d other_pose = to_eigen(other_wrap->getWorldTransform());
  const Eigen::Isometry3d cylinder_pose = other_pose.inverse() * to_eigen(cyl_wrap->getWorldTransform());
  contacts_.clear();
  const btCollisionShape* other = other_wrap->getCollisionShape();
  if (other->getShapeType() == CUSTOM_CONCAVE_SHAPE_TYPE) {
    cylinder_contacts(cylinder, cylinder_pose, static_cast<const HoleShape*>(other)->block(), kReach, contacts_);
  } else {
    const btVector3 h = static_cast<const btBoxShape*>(other)->getHalfExtentsWithMargin();
    cylinder_contacts(cylinder, cylinder_pose, Box(Eigen::Vector3d(h.x(), h.y(), h.z())), kReach, contacts_);
  }

  // Last step's impulses, then fresh manifolds.
  previous_.clear();
  for (btPersistentManifold* m : manifolds_) {
    if (!m) continue;
    for (int i = 0; i < m->getNumContacts(); ++i) {
      const btManifoldPoint& p = m->getContactPoint(i);
      previous_.push_back({p.getPositionWorldOnA(), p.m_normalWorldOnB, p.m_appliedImpulse});
    }
    m->clearManifold();
  }
  for (const CylinderContact& c : contacts_) {
    const int f = std::min(c.feature, kFeatures - 1);
    if (!manifolds_[f]) manifolds_[f] = m_dispatcher->getNewManifold(body0->getCollisionObject(), body1->getCollisionObject());
    result->setPersistentManifold(manifolds_[f]);
    const Eigen::Vector3d on_cylinder = other_pose * c.on_cylinder;
    const Eigen::Vector3d push = other_pose.linear() * c.normal;        // pushes the cylinder
    const Eigen::Vector3d on_other = on_cylinder - c.distance * push;  // the other's nearest point
    // Bullet's normal points from body 1 to body 0, the point is body 1's: pointA = pointB + n depth.
    if (cylinder_first) {
      result->addContactPoint(to_bullet(push), to_bullet(on_other), btScalar(c.distance));
    } else {
      result->addContactPoint(to_bullet(-push), to_bullet(on_cylinder), btScalar(c.distance));
    }
  }
  for (btPersistentManifold* m : manifolds_) {
    if (!m) continue;
    for (int i = 0; i < m->getNumContacts(); ++i) {
      btManifoldPoint& p = m->getContactPoint(i);
      for (const Previous& q : previous_) {
        if ((q.on_a - p.getPositionWorldOnA()).length2() < btScalar(0.0005 * 0.0005) && q.normal.dot(p.m_normalWorldOnB) > btScalar(0.95)) {
          p.m_appliedImpulse = q.impulse;  // friction directions are new each step: only the normal carries over
          break;
        }
      }
    }
  }
}

btCollisionAlgorithm* CylinderContactAlgorithm::CreateFunc::CreateCollisionAlgorithm(
    btCollisionAlgorithmConstructionInfo& ci, const btCollisionObjectWrapper* body0,
    const btCollisionObjectWrapper* body1) {
  void* memory = ci.m_dispatcher1->allocateCollisionAlgorithm(sizeof(CylinderContactAlgorithm));
  return new (memory) CylinderContactAlgorithm(ci, body0, body1);
}

}  // namespace workcell::sim

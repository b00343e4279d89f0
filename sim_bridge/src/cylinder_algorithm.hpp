// Bullet's side of the exact cylinder contacts (cylinder_contact.hpp): the hole block as a Bullet
// shape, and the collision algorithm that hands a cylinder's contacts with a hole block or a box
// to the solver in place of GJK's.
#pragma once

#include <btBulletCollisionCommon.h>
#include <BulletCollision/CollisionDispatch/btActivatingCollisionAlgorithm.h>
#include <BulletCollision/CollisionDispatch/btCollisionCreateFunc.h>

#include <array>
#include <vector>

#include "cylinder_contact.hpp"
#include "scene.hpp"

namespace workcell::sim {

// A hole block (ShapeKind::kHole) for Bullet: CUSTOM_CONCAVE_SHAPE_TYPE, so that cylinders meet
// it through CylinderContactAlgorithm; every other shape meets the triangles of its surface
// (tessellate.hpp) as it would a static mesh.
class HoleShape : public btConcaveShape {
 public:
  explicit HoleShape(const Shape& shape);
  const HoleBlock& block() const { return block_; }

  void getAabb(const btTransform& t, btVector3& aabb_min, btVector3& aabb_max) const override;
  void processAllTriangles(btTriangleCallback* callback, const btVector3& aabb_min, const btVector3& aabb_max) const override;
  void calculateLocalInertia(btScalar, btVector3& inertia) const override { inertia.setZero(); }  // static only
  const char* getName() const override { return "HoleBlock"; }
  void setLocalScaling(const btVector3&) override {}
  const btVector3& getLocalScaling() const override { return scaling_; }

 private:
  HoleBlock block_;
  std::vector<std::array<btVector3, 3>> triangles_;
  btVector3 scaling_{1, 1, 1};
};

// A cylinder (btCylinderShapeZ) against a HoleShape or a btBoxShape, in either order. Each step
// the contacts are computed afresh; the previous step's impulses warm-start the points found
// again (within half a millimetre, same direction). Each rim and edge has its own manifold, as a
// manifold keeps four points.
class CylinderContactAlgorithm : public btActivatingCollisionAlgorithm {
 public:
  // Contacts are looked for this far apart: the solver holds a speculative contact's approach to
  // its gap per step, so a fast motion does not step through a wall.
  static constexpr double kReach = 0.0005;  // m

  CylinderContactAlgorithm(const btCollisionAlgorithmConstructionInfo& ci, const btCollisionObjectWrapper* body0,
                           const btCollisionObjectWrapper* body1);
  ~CylinderContactAlgorithm() override;

  void processCollision(const btCollisionObjectWrapper* body0, const btCollisionObjectWrapper* body1,
                        const btDispatcherInfo& info, btManifoldResult* result) override;
  btScalar calculateTimeOfImpact(btCollisionObject*, btCollisionObject*, const btDispatcherInfo&,
                                 btManifoldResult*) override {
    return 1;  // the world dispatches discretely: no time of impact is asked for
  }
  void getAllContactManifolds(btManifoldArray& manifolds) override;

  struct CreateFunc : public btCollisionAlgorithmCreateFunc {
    btCollisionAlgorithm* CreateCollisionAlgorithm(btCollisionAlgorithmConstructionInfo& ci,
                                                   const btCollisionObjectWrapper* body0,
                                                   const btCollisionObjectWrapper* body1) override;
  };

 private:
  static constexpr int kFeatures = 5;  // two rims, three edges (CylinderContact::feature)
  std::array<btPersistentManifold*, kFeatures> manifolds_{};
  std::vector<CylinderContact> contacts_;
  struct Previous {
    btVector3 on_a, normal;
    btScalar impulse;
  };
  std::vector<Previous> previous_;
};

}  // namespace workcell::sim

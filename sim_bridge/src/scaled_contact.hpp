// Contacts of small convex shapes, found at a larger scale.
//
// Bullet's GJK has absolute tolerances made for shapes about a metre across: it treats a closest
// distance under about a millimetre between the shapes' cores as a degenerate simplex and hands it
// to EPA, which finds nothing for shapes that do not yet overlap. A 10 mm finger pad closing on
// the 12 mm handle of a pliers therefore met it only 2-3 mm deep (dumped step by step), and the
// solver then threw the part out from between the pads. ScaledConvexAlgorithm runs the same GJK
// and EPA on both shapes scaled up by kScale about their midpoint (btUniformScalingShape) and
// scales the contact back: at that size the tolerances are micrometres.
#pragma once

#include <btBulletCollisionCommon.h>
#include <BulletCollision/CollisionDispatch/btActivatingCollisionAlgorithm.h>
#include <BulletCollision/CollisionDispatch/btCollisionCreateFunc.h>

namespace workcell::sim {

class ScaledConvexAlgorithm : public btActivatingCollisionAlgorithm {
 public:
  static constexpr btScalar kScale = 100;  // the pads' 10 mm become a metre

  ScaledConvexAlgorithm(const btCollisionAlgorithmConstructionInfo& ci, const btCollisionObjectWrapper* body0,
                        const btCollisionObjectWrapper* body1);
  ~ScaledConvexAlgorithm() override;

  void processCollision(const btCollisionObjectWrapper* body0, const btCollisionObjectWrapper* body1,
                        const btDispatcherInfo& info, btManifoldResult* result) override;
  btScalar calculateTimeOfImpact(btCollisionObject*, btCollisionObject*, const btDispatcherInfo&,
                                 btManifoldResult*) override {
    return 1;  // the world dispatches discretely: no time of impact is asked for
  }
  void getAllContactManifolds(btManifoldArray& manifolds) override {
    if (manifold_ && owns_manifold_) manifolds.push_back(manifold_);
  }

  struct CreateFunc : public btCollisionAlgorithmCreateFunc {
    btCollisionAlgorithm* CreateCollisionAlgorithm(btCollisionAlgorithmConstructionInfo& ci,
                                                   const btCollisionObjectWrapper* body0,
                                                   const btCollisionObjectWrapper* body1) override;
  };

 private:
  btPersistentManifold* manifold_;
  bool owns_manifold_ = false;
};

}  // namespace workcell::sim

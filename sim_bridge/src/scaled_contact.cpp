// See scaled_contact.hpp.
#include "scaled_contact.hpp"

#include <BulletCollision/CollisionShapes/btUniformScalingShape.h>
#include <BulletCollision/NarrowPhaseCollision/btGjkEpaPenetrationDepthSolver.h>
#include <BulletCollision/NarrowPhaseCollision/btGjkPairDetector.h>
#include <BulletCollision/NarrowPhaseCollision/btVoronoiSimplexSolver.h>

namespace workcell::sim {
namespace {

// Hands the scaled detector's contact on to the manifold in world units. A convex hull's margin
// is a shell around its vertices that Bullet's polyhedral clipping (a part on the table) does not
// count; it is taken off here too, so that a pad meets a part where its mesh is.
struct Unscaled : public btDiscreteCollisionDetectorInterface::Result {
  Unscaled(btManifoldResult* out, const btVector3& centre, btScalar shell_a, btScalar shell_b)
      : out(out), centre(centre), shell_a(shell_a), shell_b(shell_b) {}
  void setShapeIdentifiersA(int part, int index) override { out->setShapeIdentifiersA(part, index); }
  void setShapeIdentifiersB(int part, int index) override { out->setShapeIdentifiersB(part, index); }
  void addContactPoint(const btVector3& normal_on_b, const btVector3& point_on_b, btScalar depth) override {
    const btVector3 on_b = point_on_b / ScaledConvexAlgorithm::kScale + centre - normal_on_b * shell_b;
    out->addContactPoint(normal_on_b, on_b, depth / ScaledConvexAlgorithm::kScale + shell_a + shell_b);
  }
  btManifoldResult* out;
  btVector3 centre;
  btScalar shell_a, shell_b;  // m, the hull margins taken off
};

btScalar hull_shell(const btConvexShape* shape) {
  return shape->getShapeType() == CONVEX_HULL_SHAPE_PROXYTYPE ? shape->getMargin() : btScalar(0);
}

}  // namespace

ScaledConvexAlgorithm::ScaledConvexAlgorithm(const btCollisionAlgorithmConstructionInfo& ci,
                                             const btCollisionObjectWrapper* body0,
                                             const btCollisionObjectWrapper* body1)
    : btActivatingCollisionAlgorithm(ci, body0, body1), manifold_(ci.m_manifold) {}


ScaledConvexAlgorithm::~ScaledConvexAlgorithm() {
  if (owns_manifold_ && manifold_) m_dispatcher->releaseManifold(manifold_);
}

void ScaledConvexAlgorithm::processCollision(const btCollisionObjectWrapper* body0,
                                             const btCollisionObjectWrapper* body1, const btDispatcherInfo& info,
                                             btManifoldResult* result) {
  // A compound's parts may share its manifold (ci.m_manifold); otherwise the pair gets its own,
  // made when it is first needed.
  if (!manifold_) {
    manifold_ = m_dispatcher->getNewManifold(body0->getCollisionObject(), body1->getCollisionObject());
    owns_manifold_ = true;
  }
  result->setPersistentManifold(manifold_);
  // Both shapes scaled up about the midpoint of their origins, as GJK itself centres them.
  auto* a = const_cast<btConvexShape*>(static_cast<const btConvexShape*>(body0->getCollisionShape()));
  auto* b = const_cast<btConvexShape*>(static_cast<const btConvexShape*>(body1->getCollisionShape()));
  btUniformScalingShape scaled_a(a, kScale), scaled_b(b, kScale);
  btTransform ta = body0->getWorldTransform(), tb = body1->getWorldTransform();
  const btVector3 centre = (ta.getOrigin() + tb.getOrigin()) * btScalar(0.5);
  ta.setOrigin((ta.getOrigin() - centre) * kScale);
  tb.setOrigin((tb.getOrigin() - centre) * kScale);
  btGjkPairDetector::ClosestPointInput input;
  input.m_transformA = ta;
  input.m_transformB = tb;
  const btScalar reach =
      kScale * (a->getMargin() + b->getMargin() + manifold_->getContactBreakingThreshold() + result->m_closestPointDistanceThreshold);
  input.m_maximumDistanceSquared = reach * reach;
  btVoronoiSimplexSolver simplex;
  btGjkEpaPenetrationDepthSolver epa;
  btGjkPairDetector gjk(&scaled_a, &scaled_b, &simplex, &epa);
  Unscaled unscaled(result, centre, hull_shell(a), hull_shell(b));
  gjk.getClosestPoints(input, unscaled, info.m_debugDraw);
  if (owns_manifold_) result->refreshContactPoints();
}

btCollisionAlgorithm* ScaledConvexAlgorithm::CreateFunc::CreateCollisionAlgorithm(
    btCollisionAlgorithmConstructionInfo& ci, const btCollisionObjectWrapper* body0,
    const btCollisionObjectWrapper* body1) {
  void* memory = ci.m_dispatcher1->allocateCollisionAlgorithm(sizeof(ScaledConvexAlgorithm));
  return new (memory) ScaledConvexAlgorithm(ci, body0, body1);
}

}  // namespace workcell::sim

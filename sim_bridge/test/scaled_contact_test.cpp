// ScaledConvexAlgorithm: a finger pad (rounded box) against a part's convex hull, near touching.
#include "scaled_contact.hpp"

#include <BulletCollision/CollisionShapes/btMultiSphereShape.h>
#include <gtest/gtest.h>

#include <cmath>
#include <memory>

namespace workcell::sim {
namespace {

constexpr double kMargin = 0.0005;   // m, the scenes' default collision margin
constexpr double kRadius = 0.001;    // m, the pads' edge rounding
const btVector3 kPadHalf(0.004, 0.005, 0.012);

// A pad and a bar in a collision world with the scaled algorithm registered.
struct Pair {
  btDefaultCollisionConfiguration config;
  btCollisionDispatcher dispatcher{&config};
  btDbvtBroadphase broadphase;
  btCollisionWorld world{&dispatcher, &broadphase, &config};
  ScaledConvexAlgorithm::CreateFunc scaled;
  std::unique_ptr<btMultiSphereShape> pad_shape;
  btConvexHullShape bar_shape;
  btCollisionObject pad, bar;

  // pad_first: the pad is added first and becomes the pair's body 0; in the emulator the objects
  // come first, and the hull is body 0.
  explicit Pair(bool pad_first) {
    dispatcher.registerCollisionCreateFunc(MULTI_SPHERE_SHAPE_PROXYTYPE, CONVEX_HULL_SHAPE_PROXYTYPE, &scaled);
    dispatcher.registerCollisionCreateFunc(CONVEX_HULL_SHAPE_PROXYTYPE, MULTI_SPHERE_SHAPE_PROXYTYPE, &scaled);
    btVector3 centres[8];
    btScalar radii[8];
    for (int c = 0; c < 8; ++c) {
      const btVector3 core = kPadHalf - btVector3(kRadius, kRadius, kRadius);
      centres[c] = btVector3(c & 1 ? core.x() : -core.x(), c & 2 ? core.y() : -core.y(), c & 4 ? core.z() : -core.z());
      radii[c] = btScalar(kRadius);
    }
    pad_shape = std::make_unique<btMultiSphereShape>(centres, radii, 8);
    pad_shape->setMargin(btScalar(kMargin));
    pad_shape->recalcLocalAabb();
    // A pliers handle: 60 x 12 x 10 mm, in its own frame along x, across y, up z.
    for (int c = 0; c < 8; ++c) {
      bar_shape.addPoint(btVector3(c & 1 ? 0.03 : -0.03, c & 2 ? 0.006 : -0.006, c & 4 ? 0.01 : 0.0), false);
    }
    bar_shape.recalcLocalAabb();
    bar_shape.setMargin(btScalar(kMargin));
    bar_shape.initializePolyhedralFeatures();
    pad.setCollisionShape(pad_shape.get());
    bar.setCollisionShape(&bar_shape);
    world.addCollisionObject(pad_first ? &pad : &bar);
    world.addCollisionObject(pad_first ? &bar : &pad);
  }

  // The bar turned by `yaw` at (0.53, 0, 0) on the table; the pad upright beside its +y face,
  // `gap` (m) from it along the face's normal, as a closing finger meets a handle. Returns the
  // nearest distance (m) the contacts report, or NAN for none.
  double distance_at(double gap, double yaw) {
    btTransform bar_pose(btQuaternion(btVector3(0, 0, 1), btScalar(yaw)), btVector3(0.53, 0.0, 0.0));
    bar.setWorldTransform(bar_pose);
    const btVector3 normal = bar_pose.getBasis() * btVector3(0, 1, 0);
    const btVector3 on_face = bar_pose * btVector3(0.0, 0.006, 0.0);
    // The pad's support towards the face: its core box along |normal| and then the rounding.
    const btVector3 core = kPadHalf - btVector3(kRadius, kRadius, kRadius);
    const double reach = std::abs(normal.x()) * core.x() + std::abs(normal.y()) * core.y() + kRadius;
    btTransform pad_pose(btQuaternion::getIdentity(), on_face + normal * btScalar(gap + reach) + btVector3(0, 0, 0.0134));
    pad.setWorldTransform(pad_pose);
    world.performDiscreteCollisionDetection();
    double nearest = NAN;
    for (int i = 0; i < dispatcher.getNumManifolds(); ++i) {
      const btPersistentManifold* m = dispatcher.getManifoldByIndexInternal(i);
      for (int k = 0; k < m->getNumContacts(); ++k) {
        const double d = m->getContactPoint(k).getDistance();
        if (std::isnan(nearest) || d < nearest) nearest = d;
      }
    }
    return nearest;
  }
};

// A pad closing on a handle whose face is turned 7 degrees to it (a pliers' splayed handles):
// the contact is there at every gap within reach and reports that gap, the hull's margin not
// counted (a pad meets a part where its mesh is), whichever body of the pair the pad is. Bullet's
// own algorithm fails this (it counts the margin), and in the emulator it lost the contact from
// about 2 mm apart down to 2-3 mm deep.
TEST(ScaledContact, APadMeetsATurnedHandleAtItsTrueDistance) {
  for (bool pad_first : {true, false}) {
    Pair pair(pad_first);
    for (double yaw : {0.0, 0.12, -0.12, 0.3}) {
      for (double gap : {0.0002, 0.0001, 0.0, -0.0002, -0.0005, -0.001}) {
        const double d = pair.distance_at(gap, yaw);
        ASSERT_FALSE(std::isnan(d)) << "no contact at gap " << gap * 1e3 << " mm, yaw " << yaw << ", pad first "
                                    << pad_first;
        EXPECT_NEAR(d, gap, 5e-5) << "gap " << gap * 1e3 << " mm, yaw " << yaw << ", pad first " << pad_first;
      }
      EXPECT_TRUE(std::isnan(pair.distance_at(0.002, yaw))) << "2 mm apart is no contact";
    }
  }
}

}  // namespace
}  // namespace workcell::sim

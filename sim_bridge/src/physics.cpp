// Bullet side of the emulator. Bullet's multibody links live in their centre-of-mass frames with
// principal axes, while the core's links live in joint frames: every conversion between the two
// goes through LinkFrames below. Debian's Bullet is single precision; the drive train (motor side)
// is integrated in double outside Bullet.
#include "physics.hpp"

#include <btBulletDynamicsCommon.h>
#include <BulletDynamics/Featherstone/btMultiBody.h>
#include <BulletDynamics/Featherstone/btMultiBodyConstraintSolver.h>
#include <BulletDynamics/Featherstone/btMultiBodyDynamicsWorld.h>
#include <BulletDynamics/Featherstone/btMultiBodyGearConstraint.h>
#include <BulletDynamics/Featherstone/btMultiBodyJointLimitConstraint.h>
#include <BulletDynamics/Featherstone/btMultiBodyJointMotor.h>
#include <BulletDynamics/Featherstone/btMultiBodyLinkCollider.h>
#include <BulletCollision/CollisionShapes/btMultiSphereShape.h>
#include <BulletCollision/CollisionShapes/btTriangleMesh.h>

#include <Eigen/Eigenvalues>

#include <array>
#include <cmath>
#include <limits>
#include <map>
#include <stdexcept>

#include "cylinder_algorithm.hpp"
#include "scaled_contact.hpp"
#include "workcell/core/dynamics.hpp"
#include "workcell/core/inertia.hpp"
#include "workcell/core/kinematics.hpp"

namespace workcell::sim {

namespace {

btVector3 bt(const Eigen::Vector3d& v) { return btVector3(btScalar(v.x()), btScalar(v.y()), btScalar(v.z())); }
Eigen::Vector3d eig(const btVector3& v) { return Eigen::Vector3d(v.x(), v.y(), v.z()); }

btMatrix3x3 bt(const Eigen::Matrix3d& R) {
  return btMatrix3x3(btScalar(R(0, 0)), btScalar(R(0, 1)), btScalar(R(0, 2)), btScalar(R(1, 0)), btScalar(R(1, 1)),
                     btScalar(R(1, 2)), btScalar(R(2, 0)), btScalar(R(2, 1)), btScalar(R(2, 2)));
}
Eigen::Matrix3d eig(const btMatrix3x3& m) {
  Eigen::Matrix3d R;
  for (int r = 0; r < 3; ++r)
    for (int c = 0; c < 3; ++c) R(r, c) = m[r][c];
  return R;
}
btTransform bt(const Eigen::Isometry3d& T) { return btTransform(bt(Eigen::Matrix3d(T.linear())), bt(Eigen::Vector3d(T.translation()))); }
Eigen::Isometry3d eig(const btTransform& t) {
  Eigen::Isometry3d T = Eigen::Isometry3d::Identity();
  T.linear() = eig(t.getBasis());
  T.translation() = eig(t.getOrigin());
  return T;
}
btQuaternion bt_quaternion(const Eigen::Matrix3d& R) {
  const Eigen::Quaterniond q(R);
  return btQuaternion(btScalar(q.x()), btScalar(q.y()), btScalar(q.z()), btScalar(q.w()));
}

// A body's inertia in its principal frame: Bullet wants a diagonal inertia at the centre of mass.
struct Principal {
  double mass = 0.0;
  Eigen::Vector3d diagonal = Eigen::Vector3d::Zero();
  Eigen::Isometry3d com_frame = Eigen::Isometry3d::Identity();  // principal frame in the body frame
};

Principal principal(const core::Inertia& in) {
  Principal p;
  p.mass = in.mass;
  p.com_frame.translation() = in.com;
  if (in.mass <= 0.0) return p;
  Eigen::SelfAdjointEigenSolver<Eigen::Matrix3d> eig_solver(in.rotational);
  Eigen::Matrix3d V = eig_solver.eigenvectors();
  if (V.determinant() < 0) V.col(2) *= -1.0;
  p.com_frame.linear() = V;
  p.diagonal = eig_solver.eigenvalues().cwiseMax(1e-9);  // Bullet needs a positive inertia
  return p;
}

core::Inertia sum_inertias(const std::vector<core::Inertia>& parts) {
  core::Inertia total;
  for (const core::Inertia& b : parts) core::accumulate(total, b);
  return total;
}

// Centre of volume of a closed, outward-wound triangle mesh (signed tetrahedra from the origin).
// A mesh whose parts overlap counts the overlap twice: good enough for where a loose object's
// mass sits. Falls back to the vertex mean for an open or flat mesh.
Eigen::Vector3d mesh_centroid(const TriangleMesh& mesh) {
  double volume = 0.0;
  Eigen::Vector3d moment = Eigen::Vector3d::Zero();
  for (const auto& t : mesh.triangles) {
    const Eigen::Vector3d a = mesh.vertices[t[0]].cast<double>(), b = mesh.vertices[t[1]].cast<double>(),
                          c = mesh.vertices[t[2]].cast<double>();
    const double v = a.dot(b.cross(c)) / 6.0;
    volume += v;
    moment += v * (a + b + c) / 4.0;
  }
  if (volume > 1e-12) return moment / volume;
  Eigen::Vector3d mean = Eigen::Vector3d::Zero();
  for (const auto& v : mesh.vertices) mean += v.cast<double>();
  return mean / double(mesh.vertices.size());
}

// A moving mesh collides as the convex hulls of its parts (Bullet has no moving concave
// triangle meshes): one hull for a single-part file such as the cup, a compound of hulls for
// objects built of convex parts (open pliers, a toy arm). Vertices are taken relative to
// `origin` (object frame): a loose object's shape is centred on its centroid (see add_objects).
btCollisionShape* movable_mesh_shape(const TriangleMesh& mesh, const Eigen::Vector3d& origin, double margin,
                                     std::vector<std::unique_ptr<btCollisionShape>>& owned) {
  const Eigen::Vector3f centroid = origin.cast<float>();
  auto hull_of = [&](size_t first, size_t end) {
    auto* hull = new btConvexHullShape();
    for (size_t i = first; i < end; ++i) {
      const Eigen::Vector3f v = mesh.vertices[i] - centroid;
      hull->addPoint(btVector3(v.x(), v.y(), v.z()), false);
    }
    hull->recalcLocalAabb();
    hull->setMargin(btScalar(margin));
    // Faces and edges for Bullet's polyhedral clipping: a face-on contact with another polyhedron
    // (a box, a hull) gets its whole patch in one step. With GJK's one point per step a cube
    // resting on a thin part rocks, sinks and is thrown off (physics_test).
    hull->initializePolyhedralFeatures();
    return hull;
  };
  const std::vector<int>& starts = mesh.part_first_vertex;
  if (starts.size() < 2) return hull_of(0, mesh.vertices.size());  // make_shape owns and sets its margin
  auto* compound = new btCompoundShape();
  for (size_t k = 0; k < starts.size(); ++k) {
    const size_t end = k + 1 < starts.size() ? size_t(starts[k + 1]) : mesh.vertices.size();
    btConvexHullShape* part = hull_of(size_t(starts[k]), end);
    owned.emplace_back(part);
    btTransform identity;
    identity.setIdentity();
    compound->addChildShape(identity, part);
  }
  return compound;
}

// Bullet collision shape for a scene shape (owned by the caller's list).
btCollisionShape* make_shape(const Shape& s, double margin, std::vector<std::unique_ptr<btCollisionShape>>& owned,
                             std::vector<std::unique_ptr<btTriangleMesh>>& meshes, bool movable) {
  btCollisionShape* shape = nullptr;
  switch (s.kind) {
    case ShapeKind::kBox: {
      auto* box = new btBoxShape(bt(s.half_extents));
      box->initializePolyhedralFeatures();  // clipped contact patches against mesh hulls (box-box has its own)
      shape = box;
      break;
    }
    case ShapeKind::kSphere:
      shape = new btSphereShape(btScalar(s.radius));
      break;
    case ShapeKind::kCylinder:
      shape = new btCylinderShapeZ(btVector3(btScalar(s.radius), btScalar(s.radius), btScalar(s.half_length)));
      break;
    case ShapeKind::kCapsule:
      shape = new btCapsuleShapeZ(btScalar(s.radius), btScalar(2.0 * s.half_length));
      break;
    case ShapeKind::kPlane:
      shape = new btStaticPlaneShape(btVector3(0, 0, 1), 0);
      break;
    case ShapeKind::kHole:
      shape = new HoleShape(s);
      break;
    case ShapeKind::kMesh: {
      if (movable) {
        shape = movable_mesh_shape(s.mesh, Eigen::Vector3d::Zero(), margin, owned);
      } else {
        auto mesh = std::make_unique<btTriangleMesh>();
        for (const auto& t : s.mesh.triangles) {
          const auto& a = s.mesh.vertices[t[0]];
          const auto& b = s.mesh.vertices[t[1]];
          const auto& c = s.mesh.vertices[t[2]];
          mesh->addTriangle(btVector3(a.x(), a.y(), a.z()), btVector3(b.x(), b.y(), b.z()), btVector3(c.x(), c.y(), c.z()));
        }
        shape = new btBvhTriangleMeshShape(mesh.get(), true);
        meshes.push_back(std::move(mesh));
      }
      break;
    }
  }
  shape->setMargin(btScalar(margin));
  owned.emplace_back(shape);
  return shape;
}

// Sums wrenches sampled at each physics step; take() returns their mean and starts again.
struct WrenchAverage {
  Wrench sum;
  int samples = 0;
  void add(const Eigen::Vector3d& force, const Eigen::Vector3d& torque) {
    sum.force += force;
    sum.torque += torque;
    ++samples;
  }
  Wrench take() {
    Wrench mean;
    if (samples > 0) {
      mean.force = sum.force / samples;
      mean.torque = sum.torque / samples;
    }
    *this = WrenchAverage{};
    return mean;
  }
};

constexpr int kFingerCount = 2;
// The LEHF's screw drive does not back-drive: with no step running the fingers stay where they
// are, against gravity and the arm's accelerations, up to about this force.
constexpr double kFingerHoldingForce = 40.0;
constexpr double kPushDistance = 0.0005;  // m: a finger this far from its target counts as held short
constexpr double kPushDelay = 0.003;      // s held short before it pushes with the set force
constexpr double kPadEdgeRadius = 0.001;  // m, the rounding of the finger pads' edges
const Eigen::Vector3f kRobotColor(0.95f, 0.8f, 0.1f);  // FANUC yellow
const Eigen::Vector3f kToolColor(0.3f, 0.3f, 0.35f);

// A finger pad: a box with edges rounded by `radius` (the hull of eight corner spheres). As a box
// or a hull with polyhedral features it met the objects' convex parts through Bullet's polyhedral
// clipping, which found no contact until a pad was 6-8 mm inside a pliers' handle and then threw
// the part aside; the rounded box meets them through GJK, run at 100x scale (scaled_contact.hpp).
btCollisionShape* rounded_box(const Eigen::Vector3d& half_extents, double radius, double margin,
                              std::vector<std::unique_ptr<btCollisionShape>>& owned) {
  btVector3 centres[8];
  btScalar radii[8];
  for (int c = 0; c < 8; ++c) {
    const Eigen::Vector3d sign((c & 1) ? 1 : -1, (c & 2) ? 1 : -1, (c & 4) ? 1 : -1);
    centres[c] = bt(Eigen::Vector3d(sign.cwiseProduct(half_extents - Eigen::Vector3d::Constant(radius))));
    radii[c] = btScalar(radius);
  }
  auto* shape = new btMultiSphereShape(centres, radii, 8);
  shape->setMargin(btScalar(margin));
  shape->recalcLocalAabb();
  owned.emplace_back(shape);
  return shape;
}

// A finger pad presses a patch of rubber on the part, which resists twisting and tilting up to a
// torque proportional to the grip; Bullet's contact point alone resists neither, and a part held
// off its centre of mass swings about the grasp axis and slides out (a pliers' jaws, a cup's
// rim). Bullet combines the two bodies' spinning and rolling friction as a product, which would
// be zero against parts that have none: a pad's contacts take the pad's own values instead.
bool pad_patch_contact(btManifoldPoint& cp, const btCollisionObjectWrapper* a, int, int, const btCollisionObjectWrapper* b, int,
                       int) {
  const btCollisionObject* pad = a->getCollisionObject();
  if (!(pad->getCollisionFlags() & btCollisionObject::CF_CUSTOM_MATERIAL_CALLBACK)) pad = b->getCollisionObject();
  cp.m_combinedSpinningFriction = pad->getSpinningFriction();
  cp.m_combinedRollingFriction = pad->getRollingFriction();
  return true;
}

}  // namespace

struct CellPhysics::Impl {
  const Scene& scene;
  const core::RobotModel& model;

  ScaledConvexAlgorithm::CreateFunc scaled_contacts;  // before the dispatcher that points to them
  CylinderContactAlgorithm::CreateFunc cylinder_contacts;
  std::unique_ptr<btDefaultCollisionConfiguration> config;
  std::unique_ptr<btCollisionDispatcher> dispatcher;
  std::unique_ptr<btDbvtBroadphase> broadphase;
  std::unique_ptr<btMultiBodyConstraintSolver> solver;
  std::unique_ptr<btMultiBodyDynamicsWorld> world;
  std::vector<std::unique_ptr<btCollisionShape>> shapes;
  std::vector<std::unique_ptr<btTriangleMesh>> meshes;
  std::vector<std::unique_ptr<btCollisionObject>> objects;  // rigid bodies and link colliders
  std::vector<std::unique_ptr<btMotionState>> motion_states;
  std::vector<std::unique_ptr<btMultiBodyConstraint>> constraints;
  std::map<std::string, btRigidBody*> bodies_by_name;
  std::map<std::string, Eigen::Isometry3d> com_in_object_by_name;
  double last_dt = 0.001;

  // One robot in the world: its multibody (arm, the tool beyond the F/T sensor, the fingers) and
  // what its drives, sensor and operator put on it. Its links collide with the scene and the other
  // robots, never with each other (the controller keeps an arm off itself).
  struct Arm {
    Arm(Impl& c, const RobotScene& s, int i) : cell(c), spec(s), model(c.model), index(i) {}
    Impl& cell;
    const RobotScene spec;
    const core::RobotModel& model;
    const int index;  // in the scene's robots, and the bit of its links' collision group
    int n = 0;  // arm joints

    std::unique_ptr<btMultiBody> arm;
    std::vector<btMultiBodyJointMotor*> joint_friction;
    std::vector<btMultiBodyJointMotor*> finger_servo;

    // Link frames: Bullet's link index -> the core's link frame in Bullet's COM frame.
    std::vector<Eigen::Isometry3d> com_to_link;  // per Bullet link (0..n-1 arm, n tool, n+1.. fingers)
    Eigen::Isometry3d base_com_to_link = Eigen::Isometry3d::Identity();
    Eigen::Isometry3d tool_com_to_sensor = Eigen::Isometry3d::Identity();  // sensor frame in tool COM frame
    int tool_link = -1;
    bool has_gripper = false;
    double finger_force_limit = kFingerHoldingForce;
    double finger_target = 0.0, finger_speed_cmd = 0.0;
    // Per finger: steps it has been held short of its target (pushing on something), and the force
    // it pushes with while it is (0: the velocity servo moves it).
    std::array<int, kFingerCount> finger_blocked_steps{};
    std::array<double, kFingerCount> finger_push{};
    std::array<double, kFingerCount> finger_push_from{};  // where the finger was when it began to push

    // The wrist sensor's reading, averaged over the steps between reads.
    WrenchAverage sensor;
    double payload_mass = 0.0;
    Eigen::Vector3d payload_com = Eigen::Vector3d::Zero();

    // Operator wrench (world), applied every step.
    Wrench operator_wrench;
    Eigen::Vector3d operator_point = Eigen::Vector3d::Zero();

    Eigen::VectorXd tau;
    Eigen::Vector3d v0 = Eigen::Vector3d::Zero(), w0 = Eigen::Vector3d::Zero();  // the tool's velocity before a step

    // The tool body (everything beyond the sensor) in link n's frame, for its Newton-Euler balance.
    core::Inertia tool_in_link;
    std::unique_ptr<core::RobotData> data;
    Eigen::MatrixXd jacobian;

    // Render views: shapes fixed to Bullet links (index -1 = base).
    struct ShapeOnLink {
      int link;                       // Bullet link, -1 base
      Eigen::Isometry3d in_com;       // shape pose in the link's COM frame
      Shape shape;
      Eigen::Vector3f color;
    };
    std::vector<ShapeOnLink> robot_shapes;

    Eigen::Isometry3d link_world(int link) const {  // COM frame of a Bullet link (or base)
      return eig(link < 0 ? arm->getBaseWorldTransform() : arm->getLink(link).m_cachedWorldTransform);
    }
    // This arm's links form one collision group: they meet everything but each other.
    int collision_group() const { return btBroadphaseProxy::CharacterFilter << index; }
    bool owns(const btCollisionObject* body, int from_link) const {
      const auto* link = btMultiBodyLinkCollider::upcast(body);
      return link && link->m_multiBody == arm.get() && link->m_link >= from_link;
    }

    // Linear and angular velocity of the tool's centre of mass (world), from the core's kinematics.
    void tool_velocity(Eigen::Vector3d& v, Eigen::Vector3d& w) {
      Eigen::VectorXd q(n), qd(n);
      for (int i = 0; i < n; ++i) {
        q[i] = arm->getJointPos(i);
        qd[i] = arm->getJointVel(i);
      }
      core::forward_kinematics(model, *data, q);
      const Eigen::Vector3d com = data->link_rotation[n] * tool_in_link.com + data->link_position[n];
      core::point_jacobian(model, *data, n, com, jacobian);
      const Eigen::Matrix<double, 6, 1> twist = jacobian * qd;
      v = twist.head<3>();
      w = twist.tail<3>();
    }

    // Adds the contact forces of the last step on the links beyond the sensor (tool and fingers),
    // and their moment about `o`.
    void add_tool_contacts(double dt, const Eigen::Vector3d& o, Eigen::Vector3d& force, Eigen::Vector3d& torque) const {
      btDispatcher* dispatcher = cell.world->getDispatcher();
      for (int i = 0; i < dispatcher->getNumManifolds(); ++i) {
        const btPersistentManifold* mf = dispatcher->getManifoldByIndexInternal(i);
        for (int side = 0; side < 2; ++side) {
          const auto* link = btMultiBodyLinkCollider::upcast(side == 0 ? mf->getBody0() : mf->getBody1());
          if (!link || link->m_multiBody != arm.get() || link->m_link < tool_link) continue;
          // The normal points from body 1 to body 0: body 0 is pushed along it, body 1 against it.
          const double sign = side == 0 ? 1.0 : -1.0;
          for (int c = 0; c < mf->getNumContacts(); ++c) {
            const btManifoldPoint& pt = mf->getContactPoint(c);
            const Eigen::Vector3d impulse = eig(pt.m_normalWorldOnB) * pt.m_appliedImpulse +
                                            eig(pt.m_lateralFrictionDir1) * pt.m_appliedImpulseLateral1 +
                                            eig(pt.m_lateralFrictionDir2) * pt.m_appliedImpulseLateral2;
            const Eigen::Vector3d f = sign * impulse / dt;
            const Eigen::Vector3d p = eig(side == 0 ? pt.getPositionWorldOnA() : pt.getPositionWorldOnB());
            force += f;
            torque += (p - o).cross(f);
          }
        }
      }
    }

    void add_collider(int link, const std::vector<std::pair<Eigen::Isometry3d, Shape>>& parts, double friction) {
      if (parts.empty()) return;
      auto* compound = new btCompoundShape();
      cell.shapes.emplace_back(compound);
      for (const auto& [pose, s] : parts) {
        const bool pad = link > n && s.kind == ShapeKind::kBox;
        compound->addChildShape(bt(pose), pad ? rounded_box(s.half_extents, kPadEdgeRadius, cell.scene.physics.collision_margin, cell.shapes)
                                              : make_shape(s, cell.scene.physics.collision_margin, cell.shapes, cell.meshes, true));
      }
      auto col = std::make_unique<btMultiBodyLinkCollider>(arm.get(), link);
      col->setCollisionShape(compound);
      col->setFriction(btScalar(friction));
      if (link > n) {  // a finger pad: its contacts get the patch's torque limits (pad_patch_contact)
        col->setSpinningFriction(btScalar(spec.gripper.pad_spinning_friction));
        col->setRollingFriction(btScalar(spec.gripper.pad_rolling_friction));
        // Friction anchors: a sticking contact keeps its points on both bodies and the solver pulls
        // them back together, where velocity-level friction alone lets a held part creep down the
        // pads at about 5 mm/s under its weight (physics_test).
        col->setCollisionFlags(col->getCollisionFlags() | btCollisionObject::CF_CUSTOM_MATERIAL_CALLBACK |
                               btCollisionObject::CF_HAS_FRICTION_ANCHOR);
      }
      if (link >= n) cell.stiffen(col.get());
      col->setWorldTransform(arm->getBaseWorldTransform());
      // An arm's links do not collide with each other (the controller keeps them apart), only with
      // the world and the other arms.
      cell.world->addCollisionObject(col.get(), collision_group(), btBroadphaseProxy::AllFilter & ~collision_group());
      if (link < 0) arm->setBaseCollider(col.get()); else arm->getLink(link).m_collider = col.get();
      cell.objects.push_back(std::move(col));
    }

    static Shape capsule_between(const Eigen::Vector3d& a, const Eigen::Vector3d& b, double r, Eigen::Isometry3d& pose) {
      Shape s;
      const Eigen::Vector3d d = b - a;
      pose = Eigen::Isometry3d::Identity();
      pose.translation() = 0.5 * (a + b);
      if (d.norm() < 1e-9) {
        s.kind = ShapeKind::kSphere;
        s.radius = r;
        return s;
      }
      pose.linear() = Eigen::Quaterniond::FromTwoVectors(Eigen::Vector3d::UnitZ(), d.normalized()).toRotationMatrix();
      s.kind = ShapeKind::kCapsule;
      s.radius = r;
      s.half_length = 0.5 * d.norm();
      return s;
    }

    void build() {
      n = model.dof();
      const std::vector<std::string> distal_names = default_sensor_distal_links();
      auto is_distal = [&](const std::string& name) {
        return std::find(distal_names.begin(), distal_names.end(), name) != distal_names.end();
      };
      // Split link n's merged inertia at the sensor: proximal stays on the link, distal joins the tool.
      std::vector<core::Inertia> proximal, distal;
      for (const core::Frame& f : model.frames) {
        if (f.link != n) continue;
        (is_distal(f.name) ? distal : proximal).push_back(f.inertia);
      }
      const int sensor_frame = model.frame_id(spec.ft_sensor.frame);
      const int tcp_frame = model.frame_id(spec.robot.tool_frame);
      const Eigen::Isometry3d link_to_sensor = model.frames[sensor_frame].placement;
      const Eigen::Isometry3d link_to_tcp = model.frames[tcp_frame].placement;
      if (spec.payload.mass > 0.0) {
        core::Inertia p;
        p.mass = spec.payload.mass;
        p.com = link_to_tcp * spec.payload.com;
        p.rotational = link_to_tcp.linear() * spec.payload.inertia * link_to_tcp.linear().transpose();
        distal.push_back(p);
      }
      has_gripper = spec.gripper.present;
      const double finger_mass = 0.02;
      const int num_links = n + 1 + (has_gripper ? kFingerCount : 0);
      tool_link = n;

      std::vector<Principal> body(num_links);
      for (int i = 0; i < n - 1; ++i) body[i] = principal(model.links[i + 1]);
      body[n - 1] = principal(sum_inertias(proximal));
      core::Inertia tool_inertia = sum_inertias(distal);
      if (has_gripper) {  // the URDF's gripper mass includes its fingers, which get their own links
        const double scale = std::max(tool_inertia.mass - kFingerCount * finger_mass, 1e-3) / std::max(tool_inertia.mass, 1e-9);
        tool_inertia.mass *= scale;
        tool_inertia.rotational *= scale;
      }
      body[n] = principal(tool_inertia);
      if (body[n].mass <= 0.0) {  // a bare flange: a token tool so the sensor joint exists
        body[n].mass = 1e-3;
        body[n].diagonal = Eigen::Vector3d::Constant(1e-7);
      }
      tool_in_link = tool_inertia;
      data = std::make_unique<core::RobotData>(model);
      jacobian = Eigen::MatrixXd::Zero(6, n);
      // What the sensor carries: the tool body and the fingers (placed symmetrically about the tcp's
      // y axis, so their centre stays on it whatever the opening).
      payload_mass = tool_inertia.mass + (has_gripper ? kFingerCount * finger_mass : 0.0);
      Eigen::Vector3d moment = tool_inertia.mass * tool_inertia.com;
      if (has_gripper) moment += kFingerCount * finger_mass * (link_to_tcp * Eigen::Vector3d(0, 0, -0.012));
      payload_com = link_to_sensor.inverse() * Eigen::Vector3d(moment / payload_mass);

      const Principal base = principal(model.links[0]);
      arm = std::make_unique<btMultiBody>(num_links, btScalar(std::max(base.mass, 1.0)), bt(Eigen::Vector3d(base.diagonal.cwiseMax(1e-3))),
                                          true, false);
      base_com_to_link = base.com_frame.inverse();
      arm->setBaseWorldTransform(bt(Eigen::Isometry3d(spec.robot.base_pose * base.com_frame)));
      arm->setLinearDamping(0);
      arm->setAngularDamping(0);
      arm->setUseGyroTerm(true);
      arm->setMaxCoordinateVelocity(btScalar(1000));
      arm->setMaxAppliedImpulse(btScalar(1e6));
      arm->setHasSelfCollision(false);

      com_to_link.assign(num_links, Eigen::Isometry3d::Identity());
      Eigen::Isometry3d parent_com = base.com_frame;  // parent's COM frame in the parent's link frame
      for (int i = 0; i < n; ++i) {
        const core::Joint& j = model.joints[i];
        const Principal& p = body[i];
        const Eigen::Matrix3d R0 = j.origin_rotation;  // child link frame in parent link frame at q = 0
        // rotParentToThis maps parent-COM coordinates to this-COM coordinates at q = 0.
        const Eigen::Matrix3d rot = p.com_frame.linear().transpose() * R0.transpose() * parent_com.linear();
        const Eigen::Vector3d axis = p.com_frame.linear().transpose() * j.axis;
        const Eigen::Vector3d parent_to_pivot = parent_com.linear().transpose() * (j.origin_translation - parent_com.translation());
        const Eigen::Vector3d pivot_to_com = p.com_frame.linear().transpose() * p.com_frame.translation();
        arm->setupRevolute(i, btScalar(p.mass), bt(p.diagonal), i - 1, bt_quaternion(rot), bt(axis), bt(parent_to_pivot),
                           bt(pivot_to_com), true);
        com_to_link[i] = p.com_frame.inverse();
        parent_com = p.com_frame;
      }
      // The tool hangs from the last link through the sensor: a fixed joint whose reaction is the
      // F/T measurement. Its pivot is the sensor frame.
      {
        const Principal& p = body[n];
        const Eigen::Isometry3d sensor_to_com = link_to_sensor.inverse() * p.com_frame;  // tool COM in sensor frame
        const Eigen::Matrix3d rot = sensor_to_com.linear().transpose() * link_to_sensor.linear().transpose() * parent_com.linear();
        const Eigen::Vector3d parent_to_pivot = parent_com.linear().transpose() * (link_to_sensor.translation() - parent_com.translation());
        const Eigen::Vector3d pivot_to_com = sensor_to_com.linear().transpose() * sensor_to_com.translation();
        arm->setupFixed(n, btScalar(p.mass), bt(p.diagonal), n - 1, bt_quaternion(rot), bt(parent_to_pivot), bt(pivot_to_com), true);
        com_to_link[n] = p.com_frame.inverse();  // tool "link frame" = link n's frame
        tool_com_to_sensor = p.com_frame.inverse() * link_to_sensor;
      }
      // Fingers: prismatic along the tcp's y axis, one each side, at the tcp; q = half the opening.
      if (has_gripper) {
        const Principal& tool = body[n];
        const Eigen::Isometry3d tool_com_to_tcp = tool.com_frame.inverse() * link_to_tcp;
        for (int f = 0; f < kFingerCount; ++f) {
          const double side = f == 0 ? 1.0 : -1.0;
          const Eigen::Vector3d axis_tcp(0, side, 0);
          const Eigen::Vector3d half(0.004, 0.005, 0.012);  // finger pad: 8 x 10 x 24 mm
          const Eigen::Vector3d diag(finger_mass / 3 * (half.y() * half.y() + half.z() * half.z()),
                                     finger_mass / 3 * (half.x() * half.x() + half.z() * half.z()),
                                     finger_mass / 3 * (half.x() * half.x() + half.y() * half.y()));
          // Finger COM frame = tcp axes, offset outward by its half thickness so q = 0 means closed.
          const Eigen::Matrix3d rot = tool_com_to_tcp.linear().transpose();
          const Eigen::Vector3d pivot = tool_com_to_tcp * Eigen::Vector3d(0, side * 0.0, -0.012);
          const Eigen::Vector3d pivot_to_com(0, side * half.y(), 0);
          arm->setupPrismatic(n + 1 + f, btScalar(finger_mass), bt(diag), n, bt_quaternion(rot), bt(axis_tcp), bt(pivot),
                              bt(pivot_to_com), true);
          com_to_link[n + 1 + f] = Eigen::Isometry3d::Identity();
        }
      }
      arm->finalizeMultiDof();
      cell.world->addMultiBody(arm.get());

      // Collision shapes: the model's capsules for the arm. The last link's capsule is the
      // conservative envelope of the whole tool that planners keep clear; contact physics needs the
      // real outline instead: the sensor puck, the gripper body short of the finger pads, the pads.
      std::map<int, std::vector<std::pair<Eigen::Isometry3d, Shape>>> parts;
      for (const core::Capsule& c : model.collision) {
        if (c.link == n) continue;
        const int bl = c.link == 0 ? -1 : c.link - 1;  // Bullet link index
        const Eigen::Isometry3d link_in_com = bl < 0 ? base.com_frame.inverse() : com_to_link[bl];
        Eigen::Isometry3d pose;
        Shape s = capsule_between(c.a, c.b, c.radius, pose);
        parts[bl].push_back({link_in_com * pose, s});
      }
      {
        Shape puck;  // the Mini45: 45 mm diameter, 15.7 mm thick, between flange and tool
        puck.kind = ShapeKind::kCylinder;
        puck.radius = 0.0225;
        puck.half_length = 0.5 * link_to_sensor.translation().norm();
        Eigen::Isometry3d puck_pose = link_to_sensor;
        puck_pose.translation() *= 0.5;
        parts[n].push_back({com_to_link[n] * puck_pose, puck});
        if (has_gripper) {
          const double start = link_to_sensor.translation().norm(), end = link_to_tcp.translation().norm() - 0.026;
          Shape body;
          body.kind = ShapeKind::kBox;
          body.half_extents = Eigen::Vector3d(0.02, 0.03, 0.5 * (end - start));  // in the sensor frame: z out
          const Eigen::Isometry3d body_pose = link_to_sensor * Eigen::Translation3d(0, 0, 0.5 * (end - start));
          parts[n].push_back({com_to_link[n] * body_pose, body});
        }
      }
      if (spec.payload.shape) {
        parts[n].push_back({com_to_link[n] * link_to_tcp * spec.payload.shape_pose, *spec.payload.shape});
      }
      if (has_gripper) {
        Shape pad;
        pad.kind = ShapeKind::kBox;
        pad.half_extents = Eigen::Vector3d(0.004, 0.005, 0.012);
        for (int f = 0; f < kFingerCount; ++f) parts[n + 1 + f].push_back({Eigen::Isometry3d::Identity(), pad});
      }
      for (auto& [link, list] : parts) {
        add_collider(link, list, link > n ? spec.gripper.finger_friction : 0.5);
        for (const auto& [pose, s] : list) robot_shapes.push_back({link, pose, s, link >= n ? kToolColor : kRobotColor});
      }

      // Link-side Coulomb friction F_lc: a velocity motor with target 0 whose impulse is bounded by
      // F_lc dt — Bullet resolves stiction implicitly this way. Hardware stops a little beyond the limits.
      for (int i = 0; i < n; ++i) {
        auto* m = new btMultiBodyJointMotor(arm.get(), i, 0, 0);
        joint_friction.push_back(m);
        cell.constraints.emplace_back(m);
        cell.world->addMultiBodyConstraint(m);
        const double stop = 2.0 * M_PI / 180.0;
        auto* lim = new btMultiBodyJointLimitConstraint(arm.get(), i, btScalar(model.joints[i].lower - stop),
                                                        btScalar(model.joints[i].upper + stop));
        cell.constraints.emplace_back(lim);
        cell.world->addMultiBodyConstraint(lim);
      }
      if (has_gripper) {
        for (int f = 0; f < kFingerCount; ++f) {
          const int link = n + 1 + f;
          auto* servo = new btMultiBodyJointMotor(arm.get(), link, 0, 0);
          finger_servo.push_back(servo);
          cell.constraints.emplace_back(servo);
          cell.world->addMultiBodyConstraint(servo);
          auto* lim = new btMultiBodyJointLimitConstraint(arm.get(), link, 0, btScalar(spec.gripper.max_width / 2));
          cell.constraints.emplace_back(lim);
          cell.world->addMultiBodyConstraint(lim);
        }
        // The LEHF's fingers are geared together (rack and pinion): they open and close
        // symmetrically, so the pair cannot slide sideways as one along the grasp axis under a held
        // part's weight, as two free fingers each pushing with the same force did.
        const btMatrix3x3 unused = btMatrix3x3::getIdentity();
        auto* gear = new btMultiBodyGearConstraint(arm.get(), n + 1, arm.get(), n + 2, btVector3(0, 0, 0), btVector3(0, 0, 0),
                                                   unused, unused);
        gear->setGearRatio(-1);  // q1' - q2' = 0
        gear->setErp(0.2);       // and q1 - q2 is pulled back to 0
        gear->setMaxAppliedImpulse(btScalar(1.0));
        cell.constraints.emplace_back(gear);
        cell.world->addMultiBodyConstraint(gear);
      }
      if (has_gripper) {  // fingers start open, where the last shutdown left them
        for (int f = 0; f < kFingerCount; ++f) arm->setJointPos(n + 1 + f, btScalar(spec.gripper.max_width / 2));
        finger_target = spec.gripper.max_width / 2;
      }
      tau = Eigen::VectorXd::Zero(n);
      refresh_kinematics();
    }

    void refresh_kinematics() {
      btAlignedObjectArray<btQuaternion> scratch_q;
      btAlignedObjectArray<btVector3> scratch_m;
      arm->forwardKinematics(scratch_q, scratch_m);
      arm->updateCollisionObjectWorldTransforms(scratch_q, scratch_m);
    }

    // Before a world step: the gears' torques, the joints' friction, the operator and the fingers.
    void apply_drives(double dt);
    // After it: the F/T sensor's reading of the step (eq. 3.14 without bias and noise).
    void measure(double dt);
  };

  std::vector<std::unique_ptr<Arm>> arms;

  Arm& arm_at(int i) const {
    if (i < 0 || i >= static_cast<int>(arms.size()))
      throw std::out_of_range("no robot " + std::to_string(i) + " in a scene of " + std::to_string(arms.size()));
    return *arms[i];
  }

  // Demonstration device.
  btRigidBody* hdd = nullptr;
  Eigen::Isometry3d hdd_com_in_device = Eigen::Isometry3d::Identity();
  Eigen::Isometry3d hdd_target = Eigen::Isometry3d::Identity();
  double hdd_k = 800.0, hdd_k_rot = 20.0;
  WrenchAverage hdd_sensor;

  void add_hdd() {
    const DemonstrationDeviceSpec& spec = scene.hdd;
    auto* compound = new btCompoundShape();
    shapes.emplace_back(compound);
    hdd_com_in_device = Eigen::Isometry3d::Identity();
    hdd_com_in_device.translation() = spec.com;
    if (spec.tool_shape) {
      compound->addChildShape(bt(Eigen::Isometry3d(hdd_com_in_device.inverse() * spec.tool_pose)),
                              make_shape(*spec.tool_shape, scene.physics.collision_margin, shapes, meshes, true));
    }
    // A rod-like body (handle, sensor, tool) of about 0.3 m and 30 mm radius.
    const double m = spec.mass;
    const btVector3 inertia(btScalar(m * (3 * 0.03 * 0.03 + 0.3 * 0.3) / 12), btScalar(m * (3 * 0.03 * 0.03 + 0.3 * 0.3) / 12),
                            btScalar(m * 0.03 * 0.03 / 2));
    auto state = std::make_unique<btDefaultMotionState>(bt(Eigen::Isometry3d(spec.initial_pose * hdd_com_in_device)));
    btRigidBody::btRigidBodyConstructionInfo ci(btScalar(m), state.get(), compound, inertia);
    ci.m_friction = 0.5;
    auto body = std::make_unique<btRigidBody>(ci);
    body->setActivationState(DISABLE_DEACTIVATION);
    stiffen(body.get());
    world->addRigidBody(body.get());
    hdd = body.get();
    hdd_target = spec.initial_pose;
    motion_states.push_back(std::move(state));
    objects.push_back(std::move(body));
  }

  Eigen::Isometry3d hdd_device_pose() const { return eig(hdd->getWorldTransform()) * hdd_com_in_device.inverse(); }

  // The hand: a critically damped spring to the target at the device origin, plus the weight.
  void apply_hand(Wrench& hand_world) {
    const Eigen::Isometry3d T = hdd_device_pose();
    const Eigen::Vector3d origin = T.translation();
    const Eigen::Vector3d com = eig(hdd->getWorldTransform().getOrigin());
    const Eigen::Vector3d v_origin = eig(hdd->getLinearVelocity()) + eig(hdd->getAngularVelocity()).cross(origin - com);
    const double m = scene.hdd.mass;
    const double inertia = eig(hdd->getLocalInertia()).maxCoeff();
    const Eigen::AngleAxisd error(hdd_target.linear() * T.linear().transpose());
    hand_world.force = hdd_k * (hdd_target.translation() - origin) - 2.0 * std::sqrt(hdd_k * m) * v_origin - m * scene.physics.gravity;
    hand_world.torque = hdd_k_rot * error.angle() * error.axis() - 2.0 * std::sqrt(hdd_k_rot * inertia) * eig(hdd->getAngularVelocity());
    hdd->applyForce(bt(hand_world.force), bt(Eigen::Vector3d(origin - com)));
    hdd->applyTorque(bt(hand_world.torque));
  }

  Impl(const Scene& s, const core::RobotModel& m) : scene(s), model(m) {}

  void build_world() {
    config = std::make_unique<btDefaultCollisionConfiguration>();
    dispatcher = std::make_unique<btCollisionDispatcher>(config.get());
    // The finger pads (rounded boxes) against the objects' convex parts: GJK at 100x scale
    // (scaled_contact.hpp says why).
    // and against boxes (a table: at world scale a pad pressed on it lost and regained its contact,
    // and now and then met it 0.27 mm deep).
    for (const int other : {int(CONVEX_HULL_SHAPE_PROXYTYPE), int(BOX_SHAPE_PROXYTYPE)}) {
      dispatcher->registerCollisionCreateFunc(MULTI_SPHERE_SHAPE_PROXYTYPE, other, &scaled_contacts);
      dispatcher->registerCollisionCreateFunc(other, MULTI_SPHERE_SHAPE_PROXYTYPE, &scaled_contacts);
    }
    // Cylinders (the peg, a pad, the sensor's puck) against hole blocks and boxes: exact contacts
    // (cylinder_contact.hpp says why).
    for (const int other : {int(CUSTOM_CONCAVE_SHAPE_TYPE), int(BOX_SHAPE_PROXYTYPE)}) {
      dispatcher->registerCollisionCreateFunc(CYLINDER_SHAPE_PROXYTYPE, other, &cylinder_contacts);
      dispatcher->registerCollisionCreateFunc(other, CYLINDER_SHAPE_PROXYTYPE, &cylinder_contacts);
    }
    broadphase = std::make_unique<btDbvtBroadphase>();
    solver = std::make_unique<btMultiBodyConstraintSolver>();
    world = std::make_unique<btMultiBodyDynamicsWorld>(dispatcher.get(), broadphase.get(), solver.get(), config.get());
    gContactAddedCallback = pad_patch_contact;  // a process-wide hook; it only touches pads' contacts
    world->setGravity(bt(scene.physics.gravity));
    btContactSolverInfo& info = world->getSolverInfo();
    info.m_numIterations = scene.physics.solver_iterations;
    info.m_erp = info.m_erp2 = btScalar(scene.physics.contact_erp);
    info.m_globalCfm = btScalar(scene.physics.contact_cfm);
    info.m_splitImpulse = true;
  }

  void add_objects() {
    for (const SceneObject& o : scene.objects) {
      // A loose mesh's centre of mass is its centroid, not its file's origin (a cup's bottom, a
      // pliers' pivot): the body frame sits there and the object frame is offset from it.
      Eigen::Isometry3d com_in_object = Eigen::Isometry3d::Identity();
      btCollisionShape* shape = nullptr;
      if (o.movable && o.shape.kind == ShapeKind::kMesh) {
        com_in_object.translation() = mesh_centroid(o.shape.mesh);
        shape = movable_mesh_shape(o.shape.mesh, com_in_object.translation(), scene.physics.collision_margin, shapes);
        shape->setMargin(btScalar(scene.physics.collision_margin));
        shapes.emplace_back(shape);
      } else {
        shape = make_shape(o.shape, scene.physics.collision_margin, shapes, meshes, o.movable);
      }
      btVector3 inertia(0, 0, 0);
      const double mass = o.movable ? o.mass : 0.0;
      if (mass > 0.0) shape->calculateLocalInertia(btScalar(mass), inertia);
      auto state = std::make_unique<btDefaultMotionState>(bt(o.pose), bt(com_in_object.inverse()));
      btRigidBody::btRigidBodyConstructionInfo ci(btScalar(mass), state.get(), shape, inertia);
      ci.m_friction = btScalar(o.friction);
      ci.m_restitution = btScalar(o.restitution);
      auto body = std::make_unique<btRigidBody>(ci);
      body->setActivationState(DISABLE_DEACTIVATION);
      world->addRigidBody(body.get());
      bodies_by_name[o.name] = body.get();
      com_in_object_by_name[o.name] = com_in_object;
      motion_states.push_back(std::move(state));
      objects.push_back(std::move(body));
    }
  }

  // The object frame of a scene object (its body frame is at its centre of mass).
  Eigen::Isometry3d object_world(const std::string& name) const {
    return eig(bodies_by_name.at(name)->getWorldTransform()) * com_in_object_by_name.at(name).inverse();
  }

  // The tool side's contacts as a stiff spring and damper (scene.hpp, PhysicsSpec).
  void stiffen(btCollisionObject* object) const {
    const PhysicsSpec& p = scene.physics;
    if (p.contact_stiffness > 0.0 && p.contact_damping > 0.0)
      object->setContactStiffnessAndDamping(btScalar(p.contact_stiffness), btScalar(p.contact_damping));
  }

};
void CellPhysics::Impl::Arm::apply_drives(double dt) {
  arm->clearForcesAndTorques();
  for (int i = 0; i < n; ++i) {
    arm->addJointTorque(i, btScalar(tau[i]));
    joint_friction[i]->setMaxAppliedImpulse(btScalar(model.drive.link_coulomb[i] * dt));
  }
  if (operator_wrench.force.squaredNorm() > 0 || operator_wrench.torque.squaredNorm() > 0) {
    const Eigen::Vector3d com = eig(arm->getLink(tool_link).m_cachedWorldTransform.getOrigin());
    arm->addLinkForce(tool_link, bt(operator_wrench.force));
    arm->addLinkTorque(tool_link, bt(Eigen::Vector3d(operator_wrench.torque + (operator_point - com).cross(operator_wrench.force))));
  }
  if (has_gripper) {
    // The LECP6 moves at the commanded speed until it meets the target or an object, then pushes
    // with the commanded force. Near the target it slows to land without overshoot. A blocked
    // velocity servo would push with whatever its solver iterations add up to (about
    // iterations x m v / dt: 4 N for 20 N commanded), so a finger held short of its target
    // pushes with an explicit joint force instead, until it has moved on towards the target
    // (the object gave way or is gone): the contact's jitter must not switch the push off.
    for (int f = 0; f < kFingerCount; ++f) {
      const int joint = n + 1 + f;
      const double q = arm->getJointPos(joint), qd = arm->getJointVel(joint);
      const double error = finger_target - q;
      const double v = std::clamp(error / (4 * dt), -finger_speed_cmd, finger_speed_cmd);
      const double towards = std::copysign(1.0, error);
      bool pushing = finger_push[f] > 0.0;
      if (pushing && ((q - finger_push_from[f]) * towards > kPushDistance || std::abs(error) <= kPushDistance)) {
        pushing = false;  // moved on: free again
        finger_blocked_steps[f] = 0;
      }
      if (!pushing) {
        const bool held_short = std::abs(error) > kPushDistance && qd * towards < 0.2 * std::abs(v);
        finger_blocked_steps[f] = held_short ? finger_blocked_steps[f] + 1 : 0;
        pushing = finger_blocked_steps[f] * dt >= kPushDelay;
        if (pushing) finger_push_from[f] = q;
      }
      finger_push[f] = pushing ? finger_force_limit : 0.0;
      if (pushing) arm->addJointTorque(joint, btScalar(towards * finger_force_limit));
      finger_servo[f]->setVelocityTarget(btScalar(v));
      finger_servo[f]->setMaxAppliedImpulse(btScalar(pushing ? 0.0 : finger_force_limit * dt));
    }
  }
  tool_velocity(v0, w0);
}

void CellPhysics::Impl::Arm::measure(double dt) {
  // Eq. (3.14) without bias and noise: the wrench the tool exerts on the sensor, from the
  // Newton-Euler balance of everything beyond it (tool body and fingers). External forces act on
  // it — gravity, the contacts, the operator — minus what accelerates it. Contacts are read from
  // the contact points themselves: Bullet's per-link constraint forces also hold the finger
  // drives' internal forces, recorded at each link's centre of mass, which would add a false
  // moment; its joint feedback double counts when constraints are active.
  Eigen::Vector3d v1, w1;
  tool_velocity(v1, w1);
  const Eigen::Vector3d a = (v1 - v0) / dt, alpha = (w1 - w0) / dt;
  const Eigen::Matrix3d R = data->link_rotation[n];
  const Eigen::Vector3d com = R * tool_in_link.com + data->link_position[n];
  const Eigen::Matrix3d I = R * tool_in_link.rotational * R.transpose();
  const Eigen::Isometry3d sensor_pose = link_world(tool_link) * tool_com_to_sensor;
  const Eigen::Vector3d o = sensor_pose.translation();
  const Eigen::Vector3d g = cell.scene.physics.gravity;
  Eigen::Vector3d force = tool_in_link.mass * (g - a);
  Eigen::Vector3d torque = (com - o).cross(force) - (I * alpha + w1.cross(I * w1));
  for (int link = tool_link + 1; link < arm->getNumLinks(); ++link) {  // fingers
    const btMultibodyLink& l = arm->getLink(link);
    const Eigen::Vector3d fw = l.m_mass * (g - a);
    force += fw;
    torque += (eig(l.m_cachedWorldTransform.getOrigin()) - o).cross(fw);
  }
  add_tool_contacts(dt, o, force, torque);
  force += operator_wrench.force;
  torque += operator_wrench.torque + (operator_point - o).cross(operator_wrench.force);
  sensor.add(sensor_pose.linear().transpose() * force, sensor_pose.linear().transpose() * torque);
}

CellPhysics::CellPhysics(const Scene& scene, const core::RobotModel& model) : impl_(std::make_unique<Impl>(scene, model)) {
  impl_->build_world();
  impl_->add_objects();
  if (scene.hdd.present) impl_->add_hdd();
  const std::vector<RobotScene> robots = robots_of(scene);
  for (std::size_t i = 0; i < robots.size(); ++i) {
    impl_->arms.push_back(std::make_unique<Impl::Arm>(*impl_, robots[i], static_cast<int>(i)));
    impl_->arms.back()->build();
    Eigen::VectorXd q = Eigen::VectorXd::Zero(model.dof());
    const std::vector<double>& start = robots[i].robot.initial_joints;
    for (int j = 0; j < model.dof() && j < static_cast<int>(start.size()); ++j) q[j] = start[j];
    set_joint_state(q, Eigen::VectorXd::Zero(model.dof()), static_cast<int>(i));
  }
}

CellPhysics::~CellPhysics() {
  auto& w = *impl_->world;
  for (auto& c : impl_->constraints) w.removeMultiBodyConstraint(c.get());
  for (auto& a : impl_->arms) w.removeMultiBody(a->arm.get());
  for (auto& o : impl_->objects) {
    if (auto* rb = btRigidBody::upcast(o.get())) w.removeRigidBody(rb); else w.removeCollisionObject(o.get());
  }
}

int CellPhysics::dof() const { return impl_->model.dof(); }
bool CellPhysics::has_robot() const { return !impl_->arms.empty(); }
int CellPhysics::robots() const { return static_cast<int>(impl_->arms.size()); }

void CellPhysics::joint_state(Eigen::VectorXd& q, Eigen::VectorXd& qd, int robot) const {
  const Impl::Arm& a = impl_->arm_at(robot);
  q.resize(a.n);
  qd.resize(a.n);
  for (int i = 0; i < a.n; ++i) {
    q[i] = a.arm->getJointPos(i);
    qd[i] = a.arm->getJointVel(i);
  }
}

void CellPhysics::set_joint_state(const Eigen::VectorXd& q, const Eigen::VectorXd& qd, int robot) {
  Impl::Arm& a = impl_->arm_at(robot);
  for (int i = 0; i < a.n; ++i) {
    a.arm->setJointPos(i, btScalar(q[i]));
    a.arm->setJointVel(i, btScalar(qd[i]));
  }
  a.refresh_kinematics();
}

void CellPhysics::set_joint_torque(const Eigen::VectorXd& tau, int robot) { impl_->arm_at(robot).tau = tau; }

void CellPhysics::set_operator_wrench(const Wrench& w, const Eigen::Vector3d& point, int robot) {
  Impl::Arm& a = impl_->arm_at(robot);
  a.operator_wrench = w;
  a.operator_point = point;
}

void CellPhysics::command_fingers(double width, double speed, double force, int robot) {
  Impl::Arm& a = impl_->arm_at(robot);
  a.finger_target = std::clamp(width, 0.0, a.spec.gripper.max_width) / 2.0;
  a.finger_speed_cmd = std::abs(speed) / 2.0;
  a.finger_force_limit = std::max(force, 0.0);
}

double CellPhysics::finger_width(int robot) const {
  const Impl::Arm& a = impl_->arm_at(robot);
  if (!a.has_gripper) return 0.0;
  return a.arm->getJointPos(a.n + 1) + a.arm->getJointPos(a.n + 2);
}

double CellPhysics::finger_force(int robot) const {
  const Impl::Arm& a = impl_->arm_at(robot);
  if (!a.has_gripper || impl_->last_dt <= 0) return 0.0;
  double f = 0.0;
  for (int i = 0; i < kFingerCount; ++i) {
    f += a.finger_push[i] > 0 ? a.finger_push[i] : std::abs(a.finger_servo[i]->getAppliedImpulse(0)) / impl_->last_dt;
  }
  return f / kFingerCount;
}

void CellPhysics::step(double dt) {
  Impl& m = *impl_;
  m.last_dt = dt;
  for (auto& a : m.arms) a->apply_drives(dt);
  Wrench hand;
  if (m.hdd) m.apply_hand(hand);
  m.world->stepSimulation(btScalar(dt), 0, btScalar(dt));
  if (m.hdd) {
    // The sensor sits between the handle (held) and the tool side (the rest of the body): the tool
    // side exerts on it the opposite of what the hand applies, about the device origin.
    const Eigen::Matrix3d R = m.hdd_device_pose().linear();
    m.hdd_sensor.add(-(R.transpose() * hand.force), -(R.transpose() * hand.torque));
  }
  for (auto& a : m.arms) a->measure(dt);
}

Wrench CellPhysics::take_sensor_wrench(int robot) { return impl_->arm_at(robot).sensor.take(); }

bool CellPhysics::has_hdd() const { return impl_->hdd != nullptr; }

void CellPhysics::command_hdd(const Eigen::Isometry3d& target, double k, double k_rot) {
  impl_->hdd_target = target;
  impl_->hdd_k = k > 0 ? k : 800.0;
  impl_->hdd_k_rot = k_rot > 0 ? k_rot : 20.0;
}

Eigen::Isometry3d CellPhysics::hdd_pose() const { return impl_->hdd_device_pose(); }

Wrench CellPhysics::take_hdd_wrench() { return impl_->hdd_sensor.take(); }

double CellPhysics::sensor_payload_mass(int robot) const { return impl_->arm_at(robot).payload_mass; }
Eigen::Vector3d CellPhysics::sensor_payload_com(int robot) const { return impl_->arm_at(robot).payload_com; }

Eigen::Isometry3d CellPhysics::object_pose(const std::string& name) const {
  auto it = impl_->bodies_by_name.find(name);
  if (it == impl_->bodies_by_name.end()) throw std::invalid_argument("no scene object named '" + name + "'");
  return impl_->object_world(name);
}

Eigen::Isometry3d CellPhysics::sensor_pose(int robot) const {
  const Impl::Arm& a = impl_->arm_at(robot);
  return a.link_world(a.tool_link) * a.tool_com_to_sensor;
}

void CellPhysics::bodies(std::vector<BodyView>& out) const {
  out.clear();
  const Impl& m = *impl_;
  for (const auto& a : m.arms)
    for (const auto& s : a->robot_shapes) out.push_back({a->link_world(s.link) * s.in_com, &s.shape, s.color});
  if (m.hdd && m.scene.hdd.tool_shape) {
    out.push_back({m.hdd_device_pose() * m.scene.hdd.tool_pose, &*m.scene.hdd.tool_shape, kToolColor});
  }
  for (size_t i = 0; i < m.scene.objects.size(); ++i) {
    const SceneObject& o = m.scene.objects[i];
    out.push_back({m.object_world(o.name), &o.shape, o.color});
  }
}

double CellPhysics::deepest_tool_penetration(int robot) const {
  const Impl& m = *impl_;
  const Impl::Arm* only = robot >= 0 ? &m.arm_at(robot) : nullptr;
  btDispatcher* dispatcher = m.world->getDispatcher();
  double deepest = 0.0;
  for (int i = 0; i < dispatcher->getNumManifolds(); ++i) {
    const btPersistentManifold* mf = dispatcher->getManifoldByIndexInternal(i);
    bool tool = false;
    for (const btCollisionObject* body : {mf->getBody0(), mf->getBody1()}) {
      for (const auto& a : m.arms) {
        if (only && a.get() != only) continue;
        tool = tool || a->owns(body, a->tool_link);
      }
      tool = tool || (!only && m.hdd && body == m.hdd);
    }
    if (!tool) continue;
    for (int c = 0; c < mf->getNumContacts(); ++c) deepest = std::max(deepest, -double(mf->getContactPoint(c).getDistance()));
  }
  return deepest;
}

int CellPhysics::robot_contacts() const {
  int count = 0;
  btDispatcher* dispatcher = impl_->world->getDispatcher();
  for (int i = 0; i < dispatcher->getNumManifolds(); ++i) {
    const btPersistentManifold* mf = dispatcher->getManifoldByIndexInternal(i);
    if (btMultiBodyLinkCollider::upcast(mf->getBody0()) || btMultiBodyLinkCollider::upcast(mf->getBody1())) {
      count += mf->getNumContacts();
    }
  }
  return count;
}

double CellPhysics::arm_contact_depth(int a, int b) const {
  const Impl::Arm& first = impl_->arm_at(a);
  const Impl::Arm& second = impl_->arm_at(b);
  btDispatcher* dispatcher = impl_->world->getDispatcher();
  double deepest = 0.0;
  for (int i = 0; i < dispatcher->getNumManifolds(); ++i) {
    const btPersistentManifold* mf = dispatcher->getManifoldByIndexInternal(i);
    const bool pair = (first.owns(mf->getBody0(), -1) && second.owns(mf->getBody1(), -1)) ||
                      (second.owns(mf->getBody0(), -1) && first.owns(mf->getBody1(), -1));
    if (!pair) continue;
    for (int c = 0; c < mf->getNumContacts(); ++c) deepest = std::max(deepest, -double(mf->getContactPoint(c).getDistance()));
  }
  return deepest;
}

double CellPhysics::arm_energy(int robot) const {
  const Impl::Arm& a = impl_->arm_at(robot);
  double potential = 0.0;
  for (int i = 0; i < a.arm->getNumLinks(); ++i) {
    const btMultibodyLink& link = a.arm->getLink(i);
    potential -= link.m_mass * impl_->scene.physics.gravity.dot(eig(link.m_cachedWorldTransform.getOrigin()));
  }
  // Kinetic energy from the core's mass matrix (the two models are the same arm; see physics_test).
  Eigen::VectorXd q, qd;
  joint_state(q, qd, robot);
  core::RobotData data(a.model);
  Eigen::MatrixXd M(a.n, a.n);
  core::mass_matrix(a.model, data, q, M);
  return 0.5 * qd.dot(M * qd) + potential;
}

}  // namespace workcell::sim

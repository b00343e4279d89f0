// Rigid-body inertia algebra on (mass, centre of mass, inertia about it): moving a body to another
// frame and merging bodies. Used to merge fixed URDF links, by the composite-rigid-body algorithm,
// and by the emulator to split the tool off the last link.
#pragma once

#include "workcell/core/model.hpp"

namespace workcell::core {

// `x` expressed in a frame where x's frame has rotation R and origin p.
inline Inertia transformed(const Inertia& x, const Eigen::Matrix3d& R, const Eigen::Vector3d& p) {
  Inertia r;
  r.mass = x.mass;
  r.com = R * x.com + p;
  r.rotational = R * x.rotational * R.transpose();
  return r;
}

inline Inertia transformed(const Inertia& x, const Eigen::Isometry3d& T) {
  return transformed(x, T.linear(), T.translation());
}

// Adds body `b` to `into` (both in one frame), moving the inertia to the common centre of mass
// with the parallel-axis theorem.
inline void accumulate(Inertia& into, const Inertia& b) {
  const double m = into.mass + b.mass;
  if (m <= 0.0) return;
  const Eigen::Vector3d c = (into.mass * into.com + b.mass * b.com) / m;
  const Eigen::Vector3d da = into.com - c, db = b.com - c;
  into.rotational += b.rotational +
                     into.mass * (da.squaredNorm() * Eigen::Matrix3d::Identity() - da * da.transpose()) +
                     b.mass * (db.squaredNorm() * Eigen::Matrix3d::Identity() - db * db.transpose());
  into.com = c;
  into.mass = m;
}

}  // namespace workcell::core

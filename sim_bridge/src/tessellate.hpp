// Triangles of a scene shape (scene.hpp) in its object frame.
#pragma once

#include "scene.hpp"

namespace workcell::sim {

// Half size of the finite quad that stands for an (infinite) plane shape, metres.
constexpr double kPlaneHalfSize = 20.0;
constexpr int kDefaultSegments = 24;

// Triangles of a shape in its object frame, counter-clockwise seen from outside.
// Sphere: `segments` around, segments/2 from pole to pole; cylinder: `segments` around with
// capped ends at +-half_length along z; capsule: cylinder plus two hemispheres; hole: the block's
// section turned with `segments` around; plane: the local x-y plane as a square of half size
// kPlaneHalfSize facing +z; box: 12 triangles; mesh: as is.
// segments is clamped to at least 4.
TriangleMesh tessellate(const Shape& shape, int segments = kDefaultSegments);

}  // namespace workcell::sim

// The OMPL baseline of the chapter-7 planner, and CFS's fallback reference: OMPL's RRTConnect in
// joint space with the core's capsule distances as the state validity check and a swept-motion
// validator, then OMPL's PathSimplifier; the answer is the path's vertices.
//
// Validity: a state is valid when it is within the joint box and every checked (capsule,
// obstacle) pair is at least d_min apart (core::capsule_distance).
// Motions: the straight joint-space line between two states is sampled so that no point of the
// robot moves more than resolution_m between samples. The bound on that travel is
// sum_j lever_arm_j |dq_j| (per joint, the farthest a capsule point can be from its axis), the
// bound the independent dense check of the Python planner uses too. As the distance is
// 1-Lipschitz in the robot's displacement, an accepted motion keeps at least
// d_min - resolution_m / 2 everywhere, not only at its samples.
//
// Reproducibility: OMPL seeds every RNG instance from one global seed generator; setting its seed
// right before the space, planner and simplifier are created (always in the same order) gives the
// same random sequences, so the same query with the same seed returns the same path. The
// simplification is a fixed sequence of OMPL steps (no time limit inside it), so it is
// reproducible too. The B-spline smoothing of PathSimplifier::simplify is left out on purpose: it
// multiplies the vertices, and the Python side turns every vertex into a trajectory knot.
#pragma once

#include <Eigen/Core>

#include <stdexcept>
#include <string>
#include <utility>
#include <vector>

#include "workcell/core/collision.hpp"
#include "workcell/core/model.hpp"

namespace workcell::planning_ompl {

// What is planned around: the robot, the obstacles and which of their pairs count, the joint box.
struct Query {
  const core::RobotModel* model = nullptr;   // not owned; must outlive plan()
  std::vector<core::Obstacle> obstacles;     // base frame
  std::vector<std::string> obstacle_names;   // one per obstacle, for the messages
  std::vector<std::pair<int, int>> pairs;    // checked (capsule, obstacle) index pairs
  Eigen::VectorXd lower, upper;              // the joint box (rad), lower < upper per joint
  Eigen::VectorXd lever_arms;                // per joint (m, > 0): bounds the robot's travel
  double d_min = 0.0;                        // the clearance every state keeps (m, >= 0)
  double resolution_m = 0.005;               // robot travel between motion samples (m, > 0)
};

struct Options {
  double time_limit_s = 1.0;  // RRTConnect's budget (s, > 0); the simplifier has none
  unsigned seed = 1;          // OMPL's global seed, > 0 (OMPL ignores a zero seed)
  bool simplify = true;       // PathSimplifier: reduceVertices, collapseCloseVertices, shortcutPath
  double range = 0.0;         // RRTConnect's extension step (>= 0; 0: OMPL's default)
};

enum class PlanStatus {
  kSolved,   // path holds a collision-free path from start to goal
  kTimeout,  // no path within time_limit_s (RRTConnect's trees did not meet)
  kFailed,   // OMPL gave up for another reason; message says which
};
const char* to_string(PlanStatus status);

struct PlanResult {
  PlanStatus status = PlanStatus::kFailed;
  Eigen::MatrixXd path;          // vertices x dof (rad), start first, goal last; empty unless solved
  int raw_vertices = 0;          // before simplification
  int tree_states = 0;           // states in both RRTConnect trees
  double planning_s = 0.0;       // RRTConnect's time (wall clock)
  double simplify_s = 0.0;       // PathSimplifier's time (wall clock)
  long validity_checks = 0;      // states checked, motions' samples included
  double min_clearance_m = 0.0;  // smallest clearance at the returned path's vertices
  std::string message;           // why, unless solved
  bool solved() const { return status == PlanStatus::kSolved; }
};

// A start or goal outside the joint box or closer than d_min to an obstacle: the message names
// which end, and the joint or the (capsule, obstacle) pair.
class InvalidStateError : public std::invalid_argument {
 public:
  using std::invalid_argument::invalid_argument;
};

// Plans from start to goal. Throws core::ModelError naming the argument for a malformed query or
// options (sizes, non-finite values, empty box, lever arms <= 0, pair indices, names, seed 0, ...),
// InvalidStateError for an invalid start or goal; otherwise returns a status, never throws for a
// query without a path. Queries are serialised (OMPL's seed and log level are process-wide), so
// calls from several threads wait for each other.
PlanResult plan(const Query& query, const Eigen::VectorXd& start, const Eigen::VectorXd& goal,
                const Options& options = {});

}  // namespace workcell::planning_ompl

// One place for collision distances of many configurations at once: the signed distances (and
// gradients) of (capsule, obstacle) pairs evaluated for blocks of kBatchLanes configurations in
// structure-of-arrays form, SIMD across configurations, and on top of it the sampled check of a
// joint-space path's straight steps (`step_minima`: the per-step minima that the path check and
// CFS's between-knot rows use, chapter 7).
//
// Every number equals the scalar path's (collision.hpp: forward_kinematics + capsule_distance /
// capsule_distance_gradient) up to rounding (tested to 1e-12): the same formulas, evaluated lane
// by lane; the cases the lane-wise code does not cover (an axis touching or inside a box, and
// degenerate contacts such as an axis through a sphere's centre) go, lane by lane, to the scalar
// path's own routine.
//
// Model/data split as in the rest of the core: the model is read-only, BatchData is the
// workspace. No call allocates once BatchData has seen the largest number of pairs (and, for
// step_minima, of steps x pairs and minimising samples) of the calls made with it.
#pragma once

#include <array>
#include <cstdint>
#include <limits>
#include <utility>
#include <vector>

#include "workcell/core/collision.hpp"
#include "workcell/core/model.hpp"

namespace workcell::core {

// Configurations per block: four doubles fill an AVX2 register (the kernels are compiled for
// AVX2 and for the baseline, chosen at load time; no -march needed).
constexpr int kBatchLanes = 4;

// (capsule, obstacle) index pairs, one per row.
using PairsRef = Eigen::Ref<const Eigen::Matrix<int, Eigen::Dynamic, 2, Eigen::RowMajor>>;
// Configurations (or knots), one per row.
using ConfigurationsRef = Eigen::Ref<const Eigen::Matrix<double, Eigen::Dynamic, Eigen::Dynamic, Eigen::RowMajor>>;

// Workspace of the batch kernels for one model; construct once, outside any real-time loop.
struct BatchData {
  explicit BatchData(const RobotModel& model);  // model: the one every call with this data gets

  template <int N>
  using Lanes = std::array<std::array<double, kBatchLanes>, N>;  // [component][lane]

  // Forward kinematics of the current block, lane l = configuration l of the block.
  std::array<Lanes<9>, kMaxDof + 1> link_rotation;  // row-major 3x3
  std::array<Lanes<3>, kMaxDof + 1> link_position;
  std::array<Lanes<3>, kMaxDof> joint_axis_world;
  std::array<Lanes<3>, kMaxDof> joint_origin_world;
  // Capsule c's axis segment a + s d in the base frame.
  std::vector<Lanes<3>> capsule_a, capsule_d;
  // Per pair of the current call: distance, axis point and gradient direction of each lane.
  std::vector<Lanes<1>> distance;
  std::vector<Lanes<3>> axis_point, gradient_direction;
  // step_minima's scratch, per step k and pair p at k * P + p: the minimum's sample index, its
  // contact (axis point, gradient direction) and its entry in `distinct`, the distinct
  // (step, sample) pairs of the minima; per step its sample count (-1: left out by the mask).
  std::vector<int> step_count, best_sample, best_distinct;
  std::vector<char> active;           // 0: a (step, pair) `above` leaves out
  std::vector<double> knot_distance;  // (K + 1) x P: the knots' distances, for `above`
  std::vector<std::array<double, 6>> best_contact;
  std::vector<std::pair<Eigen::Index, int>> distinct;
  std::vector<int> order;  // pair_distances_at's visiting order
  RobotData scalar;                // pair_distances_at's FK workspace
  Eigen::VectorXd arms;            // lever_arms(model), for step_minima
};

// Throws ModelError naming the first pair (row) whose capsule or obstacle index is out of range,
// or the first obstacle check_obstacle() rejects.
void check_pairs(const RobotModel& model, const std::vector<Obstacle>& obstacles, const PairsRef& pairs);

// Signed distances of `pairs` at each row of Q (m x dof) into D (m x P, row-major); with G not
// null also the gradients d D / dq into G (m x P x dof, row-major). Equal to one FK and
// capsule_distance(_gradient) per row and pair. Throws ModelError for a wrong column count, a
// non-finite entry (naming the row), or bad pairs/obstacles.
void batch_pair_distances(const RobotModel& model, BatchData& data, const ConfigurationsRef& Q,
                          const std::vector<Obstacle>& obstacles, const PairsRef& pairs, double* D, double* G);

// The kernel itself for one block, without the checks, for callers that validated the obstacles
// and pairs once (a planner's query): configurations q[0..n-1] (n <= kBatchLanes, dof finite
// entries each) -> D (n x P, row-major). Real-time safe once data has seen P pairs.
void batch_block_distances(const RobotModel& model, BatchData& data, const double* const* q, int n,
                           const std::vector<Obstacle>& obstacles, const PairsRef& pairs, double* D);

// Per joint j, a bound on the distance from joint j's axis to any point of the robot's capsules
// beyond it, whatever the configuration: the chain of link-origin distances (fixed in a serial
// chain) plus the capsule's farthest end and radius. Between two configurations a and b no point
// of the robot moves farther than lever_arms . |b - a| along the joint-space line.
Eigen::VectorXd lever_arms(const RobotModel& model);

// Samples per step of a path: c = max(1, ceil(lever_arms . |b - a| / resolution_m)), so that
// consecutive samples s = i / c (i = 0..c) move no point of the robot more than resolution_m.
// Throws ModelError when c would exceed 10^7 (a resolution too fine for the step).
int step_samples(const Eigen::VectorXd& arms, const double* a, const double* b, int dof, double resolution_m);

// The sampled minima of a piecewise-linear path: for each step k (knots row k -> k + 1, K + 1
// rows, K steps) the samples q = a + s (b - a), s = i / c_k, i = 0..c_k (both ends), and per pair
// p the smallest signed distance D[k, p], its s S[k, p] (the first sample attaining it) and the
// gradient d distance / dq at that sample configuration G[k, p, :]. D and S are K x P, G is
// K x P x dof, all row-major. With `steps` not null (K flags) only the flagged steps are sampled;
// the others get D = +inf, S = -1, G = 0. With `above` finite, a (step, pair) whose distance
// provably stays above it over the whole step (by the knots' distances and the lever-arm bound
// on the travel) is not sampled: it gets D = that lower bound (> above), S = -1, G = 0; every other
// entry is exactly as without `above`. Throws ModelError naming a wrong shape, a non-finite knot,
// resolution_m not finite and > 0, a NaN above, or bad pairs/obstacles.
void step_minima(const RobotModel& model, BatchData& data, const ConfigurationsRef& knots,
                 const std::vector<Obstacle>& obstacles, const PairsRef& pairs, double resolution_m, double* D,
                 double* S, double* G, const bool* steps = nullptr,
                 double above = std::numeric_limits<double>::infinity());

// Distances at given points of the steps: for i < M, D[i] the signed distance of pair
// pairs[pair_index[i]] at the configuration a + s[i] (b - a) of step steps[i] (a, b its knots: the
// very configuration step_minima samples at that s), G[i * dof ...] its gradient. Entries sharing
// (step, s) share one FK. Throws ModelError naming a step outside [0, K), an s outside [0, 1] or
// not finite, a pair_index outside [0, P), or bad knots/pairs/obstacles.
void pair_distances_at(const RobotModel& model, BatchData& data, const ConfigurationsRef& knots,
                       const std::vector<Obstacle>& obstacles, const PairsRef& pairs, const std::int64_t* steps,
                       const double* s, const std::int64_t* pair_index, int M, double* D, double* G);

}  // namespace workcell::core

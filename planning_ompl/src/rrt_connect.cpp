// RRTConnect on the core's capsule distances; see rrt_connect.hpp.
#include "workcell/planning_ompl/rrt_connect.hpp"

#include <ompl/base/MotionValidator.h>
#include <ompl/base/PlannerData.h>
#include <ompl/base/ProblemDefinition.h>
#include <ompl/base/ScopedState.h>
#include <ompl/base/SpaceInformation.h>
#include <ompl/base/StateValidityChecker.h>
#include <ompl/base/spaces/RealVectorStateSpace.h>
#include <ompl/geometric/PathGeometric.h>
#include <ompl/geometric/PathSimplifier.h>
#include <ompl/geometric/planners/rrt/RRTConnect.h>
#include <ompl/util/Console.h>
#include <ompl/util/RandomNumbers.h>

#include <algorithm>
#include <array>
#include <chrono>
#include <cmath>
#include <limits>
#include <memory>
#include <mutex>
#include <sstream>

#include "workcell/core/batch_collision.hpp"
#include "workcell/core/kinematics.hpp"

namespace workcell::planning_ompl {
namespace {

namespace ob = ompl::base;
namespace og = ompl::geometric;
using namespace workcell::core;

// The closest checked pair at one configuration.
struct Clearance {
  double distance = std::numeric_limits<double>::infinity();
  int pair = -1;
};

class ClearanceEvaluator {
 public:
  explicit ClearanceEvaluator(const Query& query)
      : query_(query),
        data_(*query.model),
        batch_(*query.model),
        pairs_(static_cast<int>(query.pairs.size()), 2),
        distances_(static_cast<std::size_t>(kBatchLanes) * query.pairs.size()) {
    for (int k = 0; k < pairs_.rows(); ++k) pairs_.row(k) << query.pairs[k].first, query.pairs[k].second;
  }

  // Smallest distance over the pairs; with `stop_below`, returns as soon as one pair is below it.
  Clearance clearance(const double* q, double stop_below = -std::numeric_limits<double>::infinity()) {
    const int dof = query_.model->dof();
    forward_kinematics(*query_.model, data_, Eigen::Map<const Eigen::VectorXd>(q, dof));
    Clearance best;
    for (int k = 0; k < static_cast<int>(query_.pairs.size()); ++k) {
      const auto& [c, o] = query_.pairs[k];
      const double d = capsule_distance(*query_.model, data_, c, query_.obstacles[o]).distance;
      if (d < best.distance) {
        best = {d, k};
        if (d < stop_below) break;
      }
    }
    return best;
  }

  bool within_bounds(const double* q) const {
    for (int j = 0; j < query_.model->dof(); ++j) {
      if (!(q[j] >= query_.lower[j] && q[j] <= query_.upper[j])) return false;
    }
    return true;
  }

  bool valid(const double* q) {
    ++checks_;
    return within_bounds(q) && clearance(q, query_.d_min).distance >= query_.d_min;
  }

  // valid() of the configurations q[0..n-1] (n <= kBatchLanes) in order, up to the first invalid
  // one, whose index is returned (n: all valid); counted as valid() one by one would be. The
  // clearances come from the batch kernel, all n configurations in one block.
  int first_invalid(const double* const* q, int n) {
    batch_block_distances(*query_.model, batch_, q, n, query_.obstacles, pairs_, distances_.data());
    const std::size_t P = query_.pairs.size();
    for (int l = 0; l < n; ++l) {
      ++checks_;
      if (!within_bounds(q[l])) return l;
      const double* d = distances_.data() + l * P;
      for (std::size_t k = 0; k < P; ++k) {
        if (!(d[k] >= query_.d_min)) return l;
      }
    }
    return n;
  }

  long checks() const { return checks_; }

 private:
  const Query& query_;
  RobotData data_;  // the FK workspaces; RRTConnect and the simplifier run on one thread
  BatchData batch_;
  Eigen::Matrix<int, Eigen::Dynamic, 2, Eigen::RowMajor> pairs_;  // query_.pairs for the batch kernel
  std::vector<double> distances_;                                  // one block's, kBatchLanes x pairs
  long checks_ = 0;
};

const double* values(const ob::State* s) { return s->as<ob::RealVectorStateSpace::StateType>()->values; }
double* values(ob::State* s) { return s->as<ob::RealVectorStateSpace::StateType>()->values; }

class ClearanceValidityChecker : public ob::StateValidityChecker {
 public:
  ClearanceValidityChecker(const ob::SpaceInformationPtr& si, ClearanceEvaluator& evaluator)
      : ob::StateValidityChecker(si), evaluator_(evaluator) {}
  bool isValid(const ob::State* state) const override { return evaluator_.valid(values(state)); }

 private:
  ClearanceEvaluator& evaluator_;
};

// Checks the straight line s1 -> s2 at samples no farther apart than resolution_m of robot travel
// (the first state is valid by OMPL's contract; the last one is checked), kBatchLanes samples per
// call of the batch collision kernel.
class SweptMotionValidator : public ob::MotionValidator {
 public:
  SweptMotionValidator(const ob::SpaceInformationPtr& si, const Query& query, ClearanceEvaluator& evaluator)
      : ob::MotionValidator(si), query_(query), evaluator_(evaluator), scratch_(kBatchLanes * query.model->dof()) {}

  bool checkMotion(const ob::State* s1, const ob::State* s2) const override {
    std::pair<ob::State*, double> last_valid{nullptr, 0.0};
    return checkMotion(s1, s2, last_valid);
  }

  bool checkMotion(const ob::State* s1, const ob::State* s2, std::pair<ob::State*, double>& last_valid) const override {
    const double* a = values(s1);
    const double* b = values(s2);
    const int dof = query_.model->dof();
    double sweep = 0.0;
    for (int j = 0; j < dof; ++j) sweep += query_.lever_arms[j] * std::abs(b[j] - a[j]);
    const int count = std::max(1, static_cast<int>(std::ceil(sweep / query_.resolution_m)));
    // The samples i = 1..count in blocks of the batch kernel; the first invalid one ends the check.
    std::array<const double*, kBatchLanes> block;
    for (int first = 1; first <= count; first += kBatchLanes) {
      const int n = std::min(kBatchLanes, count - first + 1);
      for (int l = 0; l < n; ++l) {
        const double t = static_cast<double>(first + l) / count;
        double* q = scratch_.data() + l * dof;
        for (int j = 0; j < dof; ++j) q[j] = a[j] + t * (b[j] - a[j]);
        block[l] = q;
      }
      const int bad = evaluator_.first_invalid(block.data(), n);
      if (bad < n) {
        const int i = first + bad;
        last_valid.second = static_cast<double>(i - 1) / count;
        if (last_valid.first != nullptr) si_->getStateSpace()->interpolate(s1, s2, last_valid.second, last_valid.first);
        ++invalid_;
        return false;
      }
    }
    ++valid_;
    return true;
  }

 private:
  const Query& query_;
  ClearanceEvaluator& evaluator_;
  mutable std::vector<double> scratch_;
};

std::string describe_collision(const Query& query, const char* which, const Clearance& c) {
  const auto& [capsule, obstacle] = query.pairs[c.pair];
  std::ostringstream s;
  s << which << ": in collision: capsule '" << query.model->collision[capsule].name << "' is " << c.distance
    << " m from obstacle '" << query.obstacle_names[obstacle] << "' (d_min " << query.d_min << " m)";
  return s.str();
}

std::string describe_bounds(const Query& query, const char* which, const Eigen::VectorXd& q) {
  for (int j = 0; j < q.size(); ++j) {
    if (!(q[j] >= query.lower[j] && q[j] <= query.upper[j])) {
      std::ostringstream s;
      s << which << ": joint_" << j + 1 << " = " << q[j] << " rad is outside its bounds [" << query.lower[j] << ", "
        << query.upper[j] << "]";
      return s.str();
    }
  }
  return "";
}

// OMPL's global seed generator and log level are process-wide: one query at a time.
std::mutex ompl_mutex;

void check_query(const Query& q, const Eigen::VectorXd& start, const Eigen::VectorXd& goal) {
  if (q.model == nullptr) throw ModelError("model: none given");
  const int dof = q.model->dof();
  check_joint_vector(*q.model, start, "start");
  check_joint_vector(*q.model, goal, "goal");
  auto sized = [dof](const Eigen::VectorXd& v, const char* what) {
    if (v.size() != dof || !v.allFinite()) {
      throw ModelError(std::string(what) + ": expected " + std::to_string(dof) + " finite values");
    }
  };
  sized(q.lower, "lower");
  sized(q.upper, "upper");
  sized(q.lever_arms, "lever_arms");
  if ((q.lower.array() >= q.upper.array()).any()) throw ModelError("lower: must be below upper for every joint");
  if ((q.lever_arms.array() <= 0.0).any()) throw ModelError("lever_arms: must be > 0");
  if (!(std::isfinite(q.d_min) && q.d_min >= 0.0)) throw ModelError("d_min: must be a finite number >= 0");
  if (!(std::isfinite(q.resolution_m) && q.resolution_m > 0.0)) throw ModelError("resolution_m: must be > 0");
  for (const Obstacle& o : q.obstacles) check_obstacle(o);
  if (q.obstacle_names.size() != q.obstacles.size()) {
    throw ModelError("obstacle_names: " + std::to_string(q.obstacle_names.size()) + " names for " +
                     std::to_string(q.obstacles.size()) + " obstacles");
  }
  const int n_capsules = static_cast<int>(q.model->collision.size());
  for (const auto& [c, o] : q.pairs) {
    if (c < 0 || c >= n_capsules || o < 0 || o >= static_cast<int>(q.obstacles.size())) {
      throw ModelError("pairs: (" + std::to_string(c) + ", " + std::to_string(o) +
                       ") is not a (capsule, obstacle) index pair");
    }
  }
}

}  // namespace

const char* to_string(PlanStatus status) {
  switch (status) {
    case PlanStatus::kSolved: return "solved";
    case PlanStatus::kTimeout: return "timeout";
    case PlanStatus::kFailed: return "failed";
  }
  return "?";
}

PlanResult plan(const Query& query, const Eigen::VectorXd& start, const Eigen::VectorXd& goal, const Options& options) {
  check_query(query, start, goal);
  if (!(std::isfinite(options.time_limit_s) && options.time_limit_s > 0.0)) throw ModelError("time_limit_s: must be > 0");
  if (options.seed == 0) throw ModelError("seed: must be > 0 (OMPL ignores a zero seed)");
  if (!(std::isfinite(options.range) && options.range >= 0.0)) throw ModelError("range: must be >= 0 (0: OMPL's default)");
  ClearanceEvaluator evaluator(query);
  auto require_valid = [&](const char* which, const Eigen::VectorXd& q) {
    const std::string outside = describe_bounds(query, which, q);
    if (!outside.empty()) throw InvalidStateError(outside);
    const Clearance c = evaluator.clearance(q.data());
    if (c.pair >= 0 && c.distance < query.d_min) throw InvalidStateError(describe_collision(query, which, c));
  };
  require_valid("start", start);
  require_valid("goal", goal);

  std::lock_guard<std::mutex> lock(ompl_mutex);
  ompl::msg::setLogLevel(ompl::msg::LOG_NONE);  // statuses go back in the result instead
  ompl::RNG::setSeed(options.seed);

  const int dof = query.model->dof();
  auto space = std::make_shared<ob::RealVectorStateSpace>(dof);
  ob::RealVectorBounds bounds(dof);
  for (int j = 0; j < dof; ++j) {
    bounds.setLow(j, query.lower[j]);
    bounds.setHigh(j, query.upper[j]);
  }
  space->setBounds(bounds);
  auto si = std::make_shared<ob::SpaceInformation>(space);
  si->setStateValidityChecker(std::make_shared<ClearanceValidityChecker>(si, evaluator));
  si->setMotionValidator(std::make_shared<SweptMotionValidator>(si, query, evaluator));
  si->setup();

  ob::ScopedState<> from(space), to(space);
  for (int j = 0; j < dof; ++j) {
    from[j] = start[j];
    to[j] = goal[j];
  }
  auto problem = std::make_shared<ob::ProblemDefinition>(si);
  problem->setStartAndGoalStates(from, to);
  auto planner = std::make_shared<og::RRTConnect>(si);
  if (options.range > 0.0) planner->setRange(options.range);
  planner->setProblemDefinition(problem);
  planner->setup();

  PlanResult result;
  using Clock = std::chrono::steady_clock;
  const auto began = Clock::now();
  const ob::PlannerStatus status = planner->solve(ob::timedPlannerTerminationCondition(options.time_limit_s));
  result.planning_s = std::chrono::duration<double>(Clock::now() - began).count();
  ob::PlannerData data(si);
  planner->getPlannerData(data);
  result.tree_states = static_cast<int>(data.numVertices());

  if (status == ob::PlannerStatus::EXACT_SOLUTION) {
    auto& path = *problem->getSolutionPath()->as<og::PathGeometric>();
    result.raw_vertices = static_cast<int>(path.getStateCount());
    if (options.simplify) {
      const auto simplify_began = Clock::now();
      og::PathSimplifier simplifier(si);
      for (int round = 0; round < 5 && simplifier.reduceVertices(path); ++round) {
      }
      simplifier.collapseCloseVertices(path);
      for (int round = 0; round < 5 && simplifier.shortcutPath(path); ++round) {
      }
      result.simplify_s = std::chrono::duration<double>(Clock::now() - simplify_began).count();
    }
    result.path.resize(path.getStateCount(), dof);
    result.min_clearance_m = std::numeric_limits<double>::infinity();
    for (std::size_t i = 0; i < path.getStateCount(); ++i) {
      const double* q = values(path.getState(i));
      for (int j = 0; j < dof; ++j) result.path(i, j) = q[j];
      result.min_clearance_m = std::min(result.min_clearance_m, evaluator.clearance(q).distance);
    }
    result.status = PlanStatus::kSolved;
  } else {
    result.path.resize(0, dof);
    // RRTConnect reports an approximate solution (its tree's nearest approach) when the time runs
    // out with the trees apart: for a caller that is no path at all.
    if (status == ob::PlannerStatus::APPROXIMATE_SOLUTION || status == ob::PlannerStatus::TIMEOUT) {
      result.status = PlanStatus::kTimeout;
      std::ostringstream s;
      s << "RRTConnect found no collision-free path within the time limit of " << options.time_limit_s << " s ("
        << result.tree_states << " tree states)";
      result.message = s.str();
    } else {
      result.status = PlanStatus::kFailed;
      result.message = std::string("RRTConnect: ") + status.asString();
    }
  }
  result.validity_checks = evaluator.checks();
  return result;
}

}  // namespace workcell::planning_ompl

// What every controller layer's update() returns (the loop never sees exceptions): a small code
// and, for the status channel, a short reason. configure() functions may throw at setup.
#pragma once

namespace workcell::rt {

enum class Status {
  kOk = 0,
  kInactive,    // the layer had nothing to do this cycle (e.g. no obstacle within reach)
  kLimited,     // the output was limited (velocity, acceleration, constraint active)
  kInfeasible,  // no output satisfies the constraints: the caller must stop safely
  kBadInput,    // NaN, wrong size or out-of-range input: rejected, nothing changed
};

inline const char* to_string(Status s) {
  switch (s) {
    case Status::kOk: return "ok";
    case Status::kInactive: return "inactive";
    case Status::kLimited: return "limited";
    case Status::kInfeasible: return "infeasible";
    case Status::kBadInput: return "bad input";
  }
  return "?";
}

}  // namespace workcell::rt

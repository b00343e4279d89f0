// The ATI Mini45 wrist sensor: the physical wrench at its frame plus a mounting bias and noise,
// exactly the measurement model (3.14) F = F_E + F_P + F_B + F_N, clipped at the gauge range.
#pragma once

#include <random>

#include "faults.hpp"
#include "physics.hpp"
#include "scene.hpp"
#include "workcell/wrench_t.hpp"

namespace workcell::sim {

class ForceTorqueSensor {
 public:
  ForceTorqueSensor(const ForceSensorSpec& spec, uint32_t seed);

  // `physical` = F_E + F_P (contacts, the operator, the payload's weight and inertia) in the sensor
  // frame, as CellPhysics::take_sensor_wrench() gives it.
  // `fault`: the injected faults of this sample (faults.hpp), or none. A bias step adds to F_B, a
  // noise burst adds white noise (from its own generator: the sensor's own noise stays the same
  // sequence), a saturation puts the named axes at their range limit, with the sign of the value
  // there, and so sets their flags as a gauge beyond its range does.
  void measure(const Wrench& physical, int64_t utime, int64_t seq, wrench_t& out, const FtDisturbance* fault = nullptr);

 private:
  ForceSensorSpec spec_;
  std::mt19937 rng_, fault_rng_;
  std::normal_distribution<double> normal_{0.0, 1.0}, fault_normal_{0.0, 1.0};  // one each: a distribution caches draws of its engine
};

}  // namespace workcell::sim

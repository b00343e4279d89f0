// The ATI Mini45 wrist sensor: the physical wrench at its frame plus a mounting bias and noise,
// exactly the measurement model (3.14) F = F_E + F_P + F_B + F_N, clipped at the gauge range.
#pragma once

#include <random>

#include "physics.hpp"
#include "scene.hpp"
#include "workcell/wrench_t.hpp"

namespace workcell::sim {

class ForceTorqueSensor {
 public:
  ForceTorqueSensor(const ForceSensorSpec& spec, uint32_t seed);

  // `physical` = F_E + F_P (contacts, the operator, the payload's weight and inertia) in the sensor
  // frame, as CellPhysics::take_sensor_wrench() gives it.
  void measure(const Wrench& physical, int64_t utime, int64_t seq, wrench_t& out);

 private:
  ForceSensorSpec spec_;
  std::mt19937 rng_;
  std::normal_distribution<double> normal_{0.0, 1.0};
};

}  // namespace workcell::sim

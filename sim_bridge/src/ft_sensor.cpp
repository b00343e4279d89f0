#include "ft_sensor.hpp"

#include <algorithm>
#include <cmath>

namespace workcell::sim {

ForceTorqueSensor::ForceTorqueSensor(const ForceSensorSpec& spec, uint32_t seed) : spec_(spec), rng_(seed) {}

void ForceTorqueSensor::measure(const Wrench& physical, int64_t utime, int64_t seq, wrench_t& out) {
  out.utime = utime;
  out.seq = seq;
  out.frame = spec_.frame;
  for (int i = 0; i < 3; ++i) {
    const double f = physical.force[i] + spec_.bias_force[i] + spec_.noise_force * normal_(rng_);
    const double t = physical.torque[i] + spec_.bias_torque[i] + spec_.noise_torque * normal_(rng_);
    out.force[i] = std::clamp(f, -spec_.force_range[i], spec_.force_range[i]);
    out.torque[i] = std::clamp(t, -spec_.torque_range[i], spec_.torque_range[i]);
    out.saturated[i] = std::abs(f) >= spec_.force_range[i];
    out.saturated[3 + i] = std::abs(t) >= spec_.torque_range[i];
  }
}

}  // namespace workcell::sim

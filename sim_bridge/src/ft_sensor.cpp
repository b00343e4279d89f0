#include "ft_sensor.hpp"

#include <algorithm>
#include <cmath>

namespace workcell::sim {

ForceTorqueSensor::ForceTorqueSensor(const ForceSensorSpec& spec, uint32_t seed) : spec_(spec), rng_(seed), fault_rng_(seed ^ 0x5eed) {}

void ForceTorqueSensor::measure(const Wrench& physical, int64_t utime, int64_t seq, wrench_t& out, const FtDisturbance* fault) {
  out.utime = utime;
  out.seq = seq;
  out.frame = spec_.frame;
  for (int i = 0; i < 3; ++i) {
    double f = physical.force[i] + spec_.bias_force[i] + spec_.noise_force * normal_(rng_);
    double t = physical.torque[i] + spec_.bias_torque[i] + spec_.noise_torque * normal_(rng_);
    if (fault && fault->active) {
      f += fault->bias[i] + fault->force_sigma * fault_normal_(fault_rng_);
      t += fault->bias[3 + i] + fault->torque_sigma * fault_normal_(fault_rng_);
      if (fault->saturate[i]) f = std::copysign(std::max(std::abs(f), spec_.force_range[i]), f);
      if (fault->saturate[3 + i]) t = std::copysign(std::max(std::abs(t), spec_.torque_range[i]), t);
    }
    out.force[i] = std::clamp(f, -spec_.force_range[i], spec_.force_range[i]);
    out.torque[i] = std::clamp(t, -spec_.torque_range[i], spec_.torque_range[i]);
    out.saturated[i] = std::abs(f) >= spec_.force_range[i];
    out.saturated[3 + i] = std::abs(t) >= spec_.torque_range[i];
  }
}

}  // namespace workcell::sim

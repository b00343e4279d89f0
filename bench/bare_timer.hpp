// A bare 1 kHz loop with absolute clock_nanosleep deadlines: what this host gives any real-time
// loop. The real-time benchmarks (bench_sim, bench_rt) run it beside the processes they measure,
// in the same seconds, as their reference.
#pragma once

#include <time.h>

#include <vector>

namespace workcell::bench {

struct BareTimerResult {
  long cycles = 0;
  long late = 0;                // cycles that started more than 1 ms after their deadline
  std::vector<double> late_us;  // per cycle: wake-up time minus deadline, µs
};

// Runs for `seconds`; a cycle more than 1 ms late is counted and the loop skips ahead from it
// (as sim_bridge does) instead of catching up with a burst. Storage is reserved before the loop.
inline BareTimerResult bare_timer_loop(double seconds) {
  BareTimerResult r;
  r.cycles = static_cast<long>(seconds * 1000);
  r.late_us.reserve(static_cast<size_t>(r.cycles));
  timespec next;
  clock_gettime(CLOCK_MONOTONIC, &next);
  for (long k = 0; k < r.cycles; ++k) {
    next.tv_nsec += 1000000;
    if (next.tv_nsec >= 1000000000) {
      next.tv_nsec -= 1000000000;
      ++next.tv_sec;
    }
    clock_nanosleep(CLOCK_MONOTONIC, TIMER_ABSTIME, &next, nullptr);
    timespec now;
    clock_gettime(CLOCK_MONOTONIC, &now);
    const double late_s = (now.tv_sec - next.tv_sec) + (now.tv_nsec - next.tv_nsec) * 1e-9;
    r.late_us.push_back(late_s * 1e6);
    if (late_s > 1e-3) {
      ++r.late;
      next = now;  // skip ahead
    }
  }
  return r;
}

}  // namespace workcell::bench

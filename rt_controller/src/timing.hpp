// Timing statistics of the control loop without allocation: a histogram with 1 µs bins up to
// 20 ms, from which median and percentiles are read.
#pragma once

#include <array>
#include <cstdint>

namespace workcell::rt {

class TimingHistogram {
 public:
  static constexpr int kBins = 20000;  // 1 µs each

  void add(double microseconds) noexcept {
    const int bin = microseconds < 0 ? 0 : microseconds >= kBins - 1 ? kBins - 1 : static_cast<int>(microseconds);
    ++bins_[bin];
    ++count_;
    if (microseconds > max_) max_ = microseconds;
    window_sum_ += microseconds;
    ++window_count_;
    if (microseconds > window_max_) window_max_ = microseconds;
  }
  // The value below which a fraction p of the samples fall (bin upper edge), µs.
  double percentile(double p) const noexcept {
    if (count_ == 0) return 0.0;
    const int64_t rank = static_cast<int64_t>(p * (count_ - 1));
    int64_t seen = 0;
    for (int b = 0; b < kBins; ++b) {
      seen += bins_[b];
      if (seen > rank) return b + 1.0;
    }
    return kBins;
  }
  double max() const noexcept { return max_; }
  int64_t count() const noexcept { return count_; }
  // Mean and max since the last call to reset_window() (one status period).
  double window_mean() const noexcept { return window_count_ ? window_sum_ / window_count_ : 0.0; }
  double window_max() const noexcept { return window_max_; }
  void reset_window() noexcept { window_sum_ = 0.0, window_count_ = 0, window_max_ = 0.0; }

 private:
  std::array<int64_t, kBins> bins_{};
  int64_t count_ = 0;
  double max_ = 0.0;
  double window_sum_ = 0.0;
  int64_t window_count_ = 0;
  double window_max_ = 0.0;
};

}  // namespace workcell::rt

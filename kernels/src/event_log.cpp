#include "workcell/kernels/event_log.hpp"

namespace workcell::kernels {

namespace {
std::uint64_t big_endian_u32(const std::uint8_t* p) {
  return (std::uint64_t{p[0]} << 24) | (std::uint64_t{p[1]} << 16) | (std::uint64_t{p[2]} << 8) | p[3];
}
}  // namespace

std::int64_t event_log_steps(const std::uint8_t* data, std::int64_t size, std::int64_t start,
                             std::vector<std::int64_t>& offsets) {
  std::int64_t pos = start;
  while (pos < size && size - pos >= kEventHeaderBytes) {
    offsets.push_back(pos);
    // Channel and data lengths at bytes 20 and 24; unsigned, at most 2^33 together: no overflow.
    pos += kEventHeaderBytes + static_cast<std::int64_t>(big_endian_u32(data + pos + 20) + big_endian_u32(data + pos + 24));
  }
  return pos;
}

}  // namespace workcell::kernels

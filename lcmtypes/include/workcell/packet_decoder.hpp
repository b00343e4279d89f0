// Decoding untrusted LCM packets in C++ processes: one place for the rules every receiver
// follows. A packet that is too large for its type, truncated, of another type, or that makes the
// generated decoder throw is refused, counted per channel, and reported once on stderr; it never
// reaches the caller's state and never throws.
#pragma once

#include <lcm/lcm-cpp.hpp>

#include <cstdint>
#include <exception>
#include <iostream>
#include <map>
#include <string>

namespace workcell {

class PacketDecoder {
 public:
  explicit PacketDecoder(std::string process) : process_(std::move(process)) {}

  // max_size: the largest plausible packet of this type. Within it, every array count and string
  // length is bounded by the bytes the packet has left, in the generated decoder itself
  // (lcmtypes/bound_array_counts.py), so no count in a packet sizes anything beyond the packet.
  template <class Msg>
  bool decode(const lcm::ReceiveBuffer* rbuf, const std::string& channel, Msg& msg, size_t max_size) {
    bool ok = rbuf->data_size <= max_size;
    if (ok) {
      try {
        ok = msg.decode(rbuf->data, 0, static_cast<int>(rbuf->data_size)) == static_cast<int>(rbuf->data_size);
      } catch (const std::exception&) {
        ok = false;
      }
    }
    if (!ok) reject(channel, "an undecodable packet (" + std::to_string(rbuf->data_size) + " bytes)");
    return ok;
  }

  // Counts a refused message (decoded but invalid, e.g. non-finite values), reporting the first.
  void reject(const std::string& channel, const std::string& what) {
    if (rejected_[channel]++ == 0) {
      std::cerr << process_ << ": dropped " << what << " on " << channel << "; further ones are counted\n";
    }
  }

  // One line per channel with refused packets: "<process>: rejected N packets on CHANNEL".
  void report(std::ostream& out) const {
    for (const auto& [channel, count] : rejected_) out << process_ << ": rejected " << count << " packets on " << channel << "\n";
  }

 private:
  std::string process_;
  std::map<std::string, int64_t> rejected_;
};

}  // namespace workcell

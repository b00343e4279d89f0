#include "describer.hpp"

#include <cstring>

namespace workcell::logger {

Describer::Describer(Registry registry) {
  for (auto& [fingerprint, event] : registry.events) entries_[fingerprint].event = std::move(event);
}

Describer::Decision Describer::on_message(const std::string& channel, const uint8_t* data, size_t size) {
  Decision decision;
  if (channel == kTypesChannel) {
    ++forged_messages_;
    return decision;
  }
  if (channel == kLcmSelfTestChannel) {
    ++self_tests_;
    return decision;
  }
  decision.record = true;
  auto found = size >= 8 ? entries_.find(fingerprint_of(data)) : entries_.end();
  if (found == entries_.end()) {
    ++unknown_messages_;
    std::pair<std::string, std::string> key{channel, size >= 8 ? fingerprint_hex(fingerprint_of(data))
                                                                : "a packet of " + std::to_string(size) + " bytes"};
    auto listed = unknown_.find(key);
    if (listed != unknown_.end())
      ++listed->second;
    else if (unknown_.size() < kMaxUnknownListed)
      unknown_.emplace(std::move(key), 1);
    else
      ++unknown_unlisted_;
    return decision;
  }
  if (!found->second.written) {
    found->second.written = true;
    ++types_events_;
    decision.types_event = &found->second.event;
  }
  return decision;
}

std::string Describer::unknown_report() const {
  if (unknown_messages_ == 0) return "";
  std::string line = std::to_string(unknown_messages_) + " messages of types not in the registry were recorded as they are:";
  bool first = true;
  for (const auto& [key, count] : unknown_) {
    line += (first ? " " : ", ") + key.first + " (" + key.second + ") x" + std::to_string(count);
    first = false;
  }
  if (unknown_unlisted_ > 0) line += ", and " + std::to_string(unknown_unlisted_) + " more on other channels/fingerprints";
  return line;
}

std::string Describer::forged_report() const {
  if (forged_messages_ == 0) return "";
  return std::to_string(forged_messages_) + " messages published on " + kTypesChannel +
         " were not recorded (that channel is the logger's own: a log's types come from its registry)";
}

}  // namespace workcell::logger

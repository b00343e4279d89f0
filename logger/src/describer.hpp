// What a self-describing log holds for each received message, without LCM: the logic of the
// logger between the bus and the file (main.cpp does the socket, the queue and the file).
//
// Before the first message of a fingerprint it has not described yet, the types event of that
// fingerprint (from the registry, as it is) goes on kTypesChannel, at that message's receive time;
// then the message. A fingerprint the registry does not know (a stranger's type, garbage, a packet
// shorter than 8 bytes) is recorded as it is and counted. A message that arrives ON kTypesChannel
// is not recorded: nobody on the bus may forge a log's types. LCM's own start-up packets on
// kLcmSelfTestChannel (every udpm instance sends one to check its socket) are not recorded
// either: they are no traffic of the cell and no message type, and a log must start with its
// types event. They are counted.
#pragma once

#include <cstddef>
#include <cstdint>
#include <map>
#include <string>
#include <unordered_map>
#include <utility>
#include <vector>

#include "registry.hpp"

namespace workcell::logger {

inline constexpr char kTypesChannel[] = "WORKCELL_LOG_TYPES";
inline constexpr char kLcmSelfTestChannel[] = "LCM_SELF_TEST";

class Describer {
 public:
  // Distinct (channel, fingerprint) pairs of unknown messages kept for the report; more are counted.
  static constexpr size_t kMaxUnknownListed = 16;

  explicit Describer(Registry registry);

  // What to write for one received message, in this order.
  struct Decision {
    const std::vector<uint8_t>* types_event = nullptr;  // write first, on kTypesChannel; nullptr: none
    bool record = false;                                // then the message itself
  };
  Decision on_message(const std::string& channel, const uint8_t* data, size_t size);

  uint64_t types_events() const { return types_events_; }         // types events handed out
  uint64_t unknown_messages() const { return unknown_messages_; }  // recorded without a description
  uint64_t forged_messages() const { return forged_messages_; }    // refused on kTypesChannel
  uint64_t self_tests() const { return self_tests_; }              // LCM's self-test packets left out

  // One line naming the unknown messages' channels and fingerprints ("" when there were none).
  std::string unknown_report() const;
  // One line for the refused messages on kTypesChannel ("" when there were none).
  std::string forged_report() const;

 private:
  struct Entry {
    std::vector<uint8_t> event;
    bool written = false;
  };
  std::unordered_map<Fingerprint, Entry> entries_;
  // (channel, fingerprint text) -> messages; text is the hex fingerprint or "a packet of N bytes"
  std::map<std::pair<std::string, std::string>, uint64_t> unknown_;
  uint64_t unknown_unlisted_ = 0;  // messages of pairs beyond kMaxUnknownListed
  uint64_t types_events_ = 0, unknown_messages_ = 0, forged_messages_ = 0, self_tests_ = 0;
};

}  // namespace workcell::logger

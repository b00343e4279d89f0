// The logger's --types file (workcell.logtypes.registry_bytes): for each message type of the build,
// the types event that describes it with the types it nests, ready to be written into a log as it
// is. The logger needs no .lcm parser of its own; it only finds a type's event by the 8 bytes its
// messages start with.
//
//   "WCTYPES1", then per type: fingerprint (8 bytes), length (int32, big-endian), types event
//
// The file is untrusted input: a cut record, a length past the end, an event that is not a
// log_types_t, or a fingerprint given twice is a RegistryError naming the byte offset.
#pragma once

#include <cstddef>
#include <cstdint>
#include <stdexcept>
#include <string>
#include <unordered_map>
#include <vector>

namespace workcell::logger {

// A packed fingerprint (the first 8 bytes of an encoded message), read big-endian into one integer.
using Fingerprint = uint64_t;

inline constexpr char kRegistryMagic[] = "WCTYPES1";
inline constexpr size_t kRegistryMagicSize = 8;
// The smallest types event: log_types_t's fingerprint, its version and its count (int32 each).
inline constexpr size_t kMinTypesEvent = 16;

Fingerprint fingerprint_of(const uint8_t* bytes);  // bytes: at least 8
std::string fingerprint_hex(Fingerprint fingerprint);

// log_types_t's packed fingerprint, from this build's generated type.
Fingerprint types_event_fingerprint();

class RegistryError : public std::runtime_error {
 public:
  RegistryError(size_t offset, const std::string& what)
      : std::runtime_error(what + " at byte " + std::to_string(offset)), offset_(offset) {}
  size_t offset() const { return offset_; }

 private:
  size_t offset_;
};

struct Registry {
  // fingerprint -> the types event (log_types_t bytes) to write before its first message
  std::unordered_map<Fingerprint, std::vector<uint8_t>> events;
};

// Reads a registry file's bytes; RegistryError (with the offset) when they are not one.
Registry parse_registry(const uint8_t* data, size_t size);
inline Registry parse_registry(const std::vector<uint8_t>& data) { return parse_registry(data.data(), data.size()); }

}  // namespace workcell::logger

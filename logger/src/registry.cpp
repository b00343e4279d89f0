#include "registry.hpp"

#include <cstdio>
#include <cstring>

#include "workcell/log_types_t.hpp"

namespace workcell::logger {

namespace {

int32_t int32_at(const uint8_t* p) {
  return static_cast<int32_t>((uint32_t{p[0]} << 24) | (uint32_t{p[1]} << 16) | (uint32_t{p[2]} << 8) | uint32_t{p[3]});
}

}  // namespace

Fingerprint fingerprint_of(const uint8_t* bytes) {
  Fingerprint f = 0;
  for (int i = 0; i < 8; ++i) f = (f << 8) | bytes[i];
  return f;
}

std::string fingerprint_hex(Fingerprint fingerprint) {
  char text[17];
  std::snprintf(text, sizeof text, "%016llx", static_cast<unsigned long long>(fingerprint));
  return text;
}

// lcm-gen's encoder writes getHash() big-endian as the first 8 bytes of every message.
Fingerprint types_event_fingerprint() { return static_cast<Fingerprint>(workcell::log_types_t::getHash()); }

Registry parse_registry(const uint8_t* data, size_t size) {
  if (size < kRegistryMagicSize || std::memcmp(data, kRegistryMagic, kRegistryMagicSize) != 0)
    throw RegistryError(0, "not a workcell types registry (no WCTYPES1 at its start)");
  const Fingerprint types_fingerprint = types_event_fingerprint();
  Registry registry;
  size_t pos = kRegistryMagicSize;
  while (pos < size) {
    if (size - pos < 12) throw RegistryError(pos, "the registry ends inside a record's header");
    const Fingerprint fingerprint = fingerprint_of(data + pos);
    const int32_t length = int32_at(data + pos + 8);
    if (length < 0 || static_cast<size_t>(length) > size - pos - 12)
      throw RegistryError(pos + 8, "a record's length " + std::to_string(length) + " runs past the end of the registry (" +
                                       std::to_string(size) + " bytes)");
    const uint8_t* event = data + pos + 12;
    if (static_cast<size_t>(length) < kMinTypesEvent || fingerprint_of(event) != types_fingerprint)
      throw RegistryError(pos + 12, "the record of " + fingerprint_hex(fingerprint) + " holds no types event (log_types_t " +
                                        fingerprint_hex(types_fingerprint) + ")");
    if (!registry.events.emplace(fingerprint, std::vector<uint8_t>(event, event + length)).second)
      throw RegistryError(pos, "fingerprint " + fingerprint_hex(fingerprint) + " has a second record");
    pos += 12 + static_cast<size_t>(length);
  }
  return registry;
}

}  // namespace workcell::logger

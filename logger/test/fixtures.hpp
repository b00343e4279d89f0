// Registries and messages for the logger's tests, made with this build's generated types.
#pragma once

#include <cstdint>
#include <string>
#include <vector>

#include "registry.hpp"
#include "workcell/log_types_t.hpp"
#include "workcell/pose_t.hpp"
#include "workcell/wrench_t.hpp"

namespace workcell::logger::test {

template <typename Msg>
std::vector<uint8_t> encode(const Msg& msg) {
  std::vector<uint8_t> out(static_cast<size_t>(msg.getEncodedSize()));
  msg.encode(out.data(), 0, static_cast<int>(out.size()));
  return out;
}

template <typename Msg>
Fingerprint fingerprint() {
  return static_cast<Fingerprint>(Msg::getHash());
}

// A types event naming `name` (its source is a stand-in: the logger never reads it).
inline std::vector<uint8_t> types_event(const std::string& name, Fingerprint f) {
  workcell::log_types_t event;
  event.version = 1;
  event.count = 1;
  event.types.resize(1);
  event.types[0].name = name;
  event.types[0].fingerprint = static_cast<int64_t>(f);
  event.types[0].source = "package workcell; struct " + name.substr(name.rfind('.') + 1) + " { int64_t utime; }";
  return encode(event);
}

inline void put_record(std::vector<uint8_t>& out, Fingerprint f, const std::vector<uint8_t>& event) {
  for (int shift = 56; shift >= 0; shift -= 8) out.push_back(static_cast<uint8_t>(f >> shift));
  const auto n = static_cast<uint32_t>(event.size());
  for (int shift = 24; shift >= 0; shift -= 8) out.push_back(static_cast<uint8_t>(n >> shift));
  out.insert(out.end(), event.begin(), event.end());
}

// A registry describing pose_t and wrench_t.
inline std::vector<uint8_t> pose_wrench_registry() {
  std::vector<uint8_t> out(kRegistryMagic, kRegistryMagic + kRegistryMagicSize);
  put_record(out, fingerprint<workcell::pose_t>(), types_event("workcell.pose_t", fingerprint<workcell::pose_t>()));
  put_record(out, fingerprint<workcell::wrench_t>(), types_event("workcell.wrench_t", fingerprint<workcell::wrench_t>()));
  return out;
}

}  // namespace workcell::logger::test

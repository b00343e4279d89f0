// The cell's command key and the MAC of a command: one place for the C++ side of the rule
// (Python's is workcell.cell.command_key; docs/safety.md). LCM on a LAN has no authentication:
// anyone who can reach the multicast group can publish a CONTROLLER_COMMAND or DSA_COMMAND. With a
// key provisioned, a command is taken only when it carries HMAC-SHA256 (RFC 2104) under the key
// of its own bytes:
//   - the key is the key file's bytes exactly as stored (no newline stripped, no decoding);
//   - the MAC is HMAC-SHA256 over the packet (as LCM encodes it, fingerprint first) encoded with
//     mac_length 0 and mac empty; the packet sent carries mac_length 32 and the MAC;
//   - a receiver decodes, takes the MAC out, encodes again with mac_length 0 and compares in
//     constant time.
// A key anyone else may read is no key: the file must be a regular file of this user that
// neither group nor others may read or write (mode 0600 or 0400), of kMinKeyBytes..kMaxKeyBytes.
//
// Signing runs on the servo thread (each DSA_COMMAND), so it never allocates once the buffers
// have their size: OpenSSL 3's HMAC and EVP_MAC re-initialisation duplicate a provider context on
// the heap every message, so the HMAC here is RFC 2104 itself on OpenSSL's SHA-256 block
// function, with the key's inner and outer pad states hashed once at construction and copied (a
// plain struct) per message. A test checks it against OpenSSL's HMAC() and RFC 4231.
#pragma once

#include <cstddef>
#include <cstdint>
#include <memory>
#include <string>
#include <vector>

namespace workcell::core {

constexpr size_t kMacBytes = 32;        // SHA-256
constexpr size_t kMinKeyBytes = 32;     // a key shorter than the hash's output weakens it
constexpr size_t kMaxKeyBytes = 4096;   // a larger file is something else given by mistake

// The key in `path`; std::runtime_error "the command key PATH ...: what is wrong" when it is
// missing, not a regular file, not this user's, usable by group or others, or of the wrong size.
std::vector<uint8_t> read_command_key(const std::string& path);

class CommandMac {
 public:
  // Throws std::invalid_argument for a key shorter than kMinKeyBytes.
  explicit CommandMac(const std::vector<uint8_t>& key);
  ~CommandMac();
  CommandMac(const CommandMac&) = delete;
  CommandMac& operator=(const CommandMac&) = delete;

  // HMAC-SHA256 of data[0, size). Reentrant (the key's states are only read), no allocation.
  void compute(const uint8_t* data, size_t size, uint8_t mac[kMacBytes]) const noexcept;
  // Whether a and b (kMacBytes each) are equal, in time independent of where they differ.
  static bool equal(const uint8_t* a, const uint8_t* b) noexcept;

  // Puts the MAC into an lcm-gen message with `int32_t mac_length; byte mac[mac_length]`.
  // `scratch` holds the encoding; it and msg.mac allocate only while they grow (the first
  // message of a size), so a steady stream of one type signs without touching the heap.
  template <class Msg>
  void sign(Msg& msg, std::vector<uint8_t>& scratch) const noexcept {
    uint8_t mac[kMacBytes];
    if (!mac_of(msg, scratch, mac)) return;  // cannot encode: sent unsigned, refused there
    msg.mac.assign(mac, mac + kMacBytes);
    msg.mac_length = static_cast<int32_t>(kMacBytes);
  }

  // Whether msg carries the right MAC; msg is left as it came.
  template <class Msg>
  bool verify(Msg& msg, std::vector<uint8_t>& scratch) const {
    if (msg.mac_length != static_cast<int32_t>(kMacBytes) || msg.mac.size() != kMacBytes) return false;
    std::vector<uint8_t> carried;
    carried.swap(msg.mac);
    uint8_t mac[kMacBytes];
    const bool encoded = mac_of(msg, scratch, mac);
    msg.mac.swap(carried);
    msg.mac_length = static_cast<int32_t>(kMacBytes);
    return encoded && equal(mac, msg.mac.data());
  }

 private:
  template <class Msg>
  bool mac_of(Msg& msg, std::vector<uint8_t>& scratch, uint8_t mac[kMacBytes]) const noexcept {
    msg.mac_length = 0;
    msg.mac.clear();  // keeps its capacity
    const int size = msg.getEncodedSize();
    if (size < 0) return false;
    if (scratch.size() < static_cast<size_t>(size)) scratch.resize(size);
    if (msg.encode(scratch.data(), 0, size) != size) return false;
    compute(scratch.data(), static_cast<size_t>(size), mac);
    return true;
  }

  struct State;
  std::unique_ptr<State> state_;  // the SHA-256 states after the inner and outer pad blocks
};

}  // namespace workcell::core

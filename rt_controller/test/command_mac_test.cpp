// The command key and MAC (core/command_mac.hpp) by the rule the controller, the amplifier and
// Python's workcell.cell.command_key share: RFC 4231's HMAC-SHA256 answers, OpenSSL's own HMAC()
// on packets, a signed command verified and every tampering refused, signing a stream of
// DSA_COMMANDs without the heap, and the key file's rules.
#include <cstdlib>  // first: defines __GLIBC__ for the allocation counter below
#include <gtest/gtest.h>
#include <openssl/evp.h>
#include <openssl/hmac.h>
#include <sys/stat.h>
#include <unistd.h>

#include <cstdio>
#include <fstream>
#include <string>
#include <vector>

#include "workcell/controller_command_t.hpp"
#include "workcell/core/command_mac.hpp"
#include "workcell/dsa_command_t.hpp"
#include "allocation_counter.hpp"  // last: after every header that declares malloc & co.

namespace {

using workcell::core::CommandMac;
using workcell::core::kMacBytes;

std::vector<uint8_t> bytes(const std::string& s) { return std::vector<uint8_t>(s.begin(), s.end()); }

std::string hex(const uint8_t* p, size_t n) {
  std::string out;
  char b[3];
  for (size_t i = 0; i < n; ++i) std::snprintf(b, sizeof b, "%02x", p[i]), out += b;
  return out;
}

std::vector<uint8_t> key_of(size_t n, uint8_t first = 1) {
  std::vector<uint8_t> k(n);
  for (size_t i = 0; i < n; ++i) k[i] = static_cast<uint8_t>(first + 7 * i);
  return k;
}

// RFC 4231 test cases 6 and 7: 131-byte keys (longer than a block: hashed first). Cases 1-5 have
// keys shorter than the 32 bytes a command key must have.
TEST(CommandMac, Rfc4231) {
  const std::vector<uint8_t> key(131, 0xaa);
  const CommandMac mac(key);
  uint8_t out[kMacBytes];
  const auto m6 = bytes("Test Using Larger Than Block-Size Key - Hash Key First");
  mac.compute(m6.data(), m6.size(), out);
  EXPECT_EQ(hex(out, kMacBytes), "60e431591ee0b67f0d8a26aacbf5b77f8e0bc6213728c5140546040f0ee37f54");
  const auto m7 = bytes(
      "This is a test using a larger than block-size key and a larger than block-size data. The key needs to be "
      "hashed before being used by the HMAC algorithm.");
  mac.compute(m7.data(), m7.size(), out);
  EXPECT_EQ(hex(out, kMacBytes), "9b09ffa71b942fcb27635fbcd5b0e944bfdc63644f0713938a7f51535c3a35e2");
}

// The same answer as OpenSSL's HMAC() for keys of 32, 64 (one block) and 65 bytes and messages
// of 0 to 300 bytes (block boundaries included).
TEST(CommandMac, AgreesWithOpenSslHmac) {
  for (size_t key_size : {32u, 64u, 65u, 200u}) {
    const std::vector<uint8_t> key = key_of(key_size);
    const CommandMac mac(key);
    for (size_t n : {0u, 1u, 55u, 56u, 63u, 64u, 65u, 119u, 120u, 250u, 300u}) {
      const std::vector<uint8_t> m = key_of(n, 99);
      uint8_t ours[kMacBytes], theirs[EVP_MAX_MD_SIZE];
      unsigned length = 0;
      mac.compute(m.data(), m.size(), ours);
      HMAC(EVP_sha256(), key.data(), static_cast<int>(key.size()), m.data(), m.size(), theirs, &length);
      ASSERT_EQ(length, kMacBytes);
      EXPECT_EQ(hex(ours, kMacBytes), hex(theirs, kMacBytes)) << "key " << key_size << " message " << n;
    }
  }
  EXPECT_THROW(CommandMac(key_of(31)), std::invalid_argument);
}

workcell::controller_command_t a_command() {
  workcell::controller_command_t c{};
  c.utime = 123456789;
  c.seq = 7;
  c.session = -7759058294796448503;
  c.mode = workcell::controller_command_t::MODE_JOINT_TARGET;
  c.speed_scale = 0.5;
  c.num_joints = 6;
  c.joint_target = {0.1, 0.2, 0.3, 0.4, 0.5, 0.6};
  return c;
}

// The MAC is over the packet encoded with mac_length 0 and mac empty; a verified command comes
// back as it was, and a changed byte, another key, a missing or cut MAC are refused.
TEST(CommandMac, SignedCommandsVerifyAndTamperedOnesDoNot) {
  const CommandMac mac(key_of(32)), other(key_of(32, 2));
  std::vector<uint8_t> scratch;
  workcell::controller_command_t c = a_command();
  std::vector<uint8_t> unsigned_packet(c.getEncodedSize());
  c.encode(unsigned_packet.data(), 0, static_cast<int>(unsigned_packet.size()));
  mac.sign(c, scratch);
  ASSERT_EQ(c.mac_length, 32);
  uint8_t expected[kMacBytes];
  mac.compute(unsigned_packet.data(), unsigned_packet.size(), expected);
  EXPECT_EQ(hex(c.mac.data(), kMacBytes), hex(expected, kMacBytes));

  // Through the bus: encoded, decoded, verified.
  std::vector<uint8_t> packet(c.getEncodedSize());
  c.encode(packet.data(), 0, static_cast<int>(packet.size()));
  EXPECT_EQ(packet.size(), unsigned_packet.size() + kMacBytes);
  workcell::controller_command_t received{};
  ASSERT_EQ(received.decode(packet.data(), 0, static_cast<int>(packet.size())), static_cast<int>(packet.size()));
  EXPECT_TRUE(mac.verify(received, scratch));
  EXPECT_EQ(received.mac, c.mac);  // left as it came
  EXPECT_EQ(received.mac_length, 32);
  EXPECT_FALSE(other.verify(received, scratch));

  workcell::controller_command_t t = received;
  t.joint_target[2] += 1e-9;
  EXPECT_FALSE(mac.verify(t, scratch));
  t = received;
  t.session ^= 1;
  EXPECT_FALSE(mac.verify(t, scratch));
  t = received;
  t.mac[31] ^= 0x80;
  EXPECT_FALSE(mac.verify(t, scratch));
  t = received;
  t.mac_length = 0, t.mac.clear();
  EXPECT_FALSE(mac.verify(t, scratch));
  t = received;
  t.mac_length = 16, t.mac.resize(16);
  EXPECT_FALSE(mac.verify(t, scratch));
}

#ifdef WORKCELL_TEST_COUNTS_ALLOCATIONS
// The controller signs each DSA_COMMAND on the servo thread: after the first, no heap.
TEST(CommandMac, SigningAStreamOfDsaCommandsDoesNotAllocate) {
  const CommandMac mac(key_of(32));
  std::vector<uint8_t> scratch;
  scratch.reserve(4096);
  workcell::dsa_command_t d{};
  d.num_axes = 6;
  d.motor_torque.assign(6, 0.0);
  d.motor_current.assign(6, 0.0);
  d.brake_release.assign(6, true);
  d.motor_position_reference.assign(6, 0.0);
  d.session = 42;
  mac.sign(d, scratch);
  g_allocations = 0;
  g_counting = true;
  for (int k = 0; k < 1000; ++k) {
    d.seq = k;
    d.motor_torque[k % 6] = 0.001 * k;
    mac.sign(d, scratch);
  }
  g_counting = false;
  EXPECT_EQ(g_allocations.load(), 0);
  EXPECT_TRUE(mac.verify(d, scratch));
}
#endif

// The key file: this user's regular file, mode 0600 or 0400, 32..4096 bytes, read byte for byte.
TEST(CommandKey, OnlyAPrivateFileOfEnoughBytesIsAKey) {
  const std::string path = ::testing::TempDir() + "command_mac_test.key";
  auto write = [&](const std::string& content, mode_t mode) {
    std::remove(path.c_str());
    std::ofstream(path, std::ios::binary) << content;
    chmod(path.c_str(), mode);
  };
  auto error_of = [&]() -> std::string {
    try {
      workcell::core::read_command_key(path);
    } catch (const std::runtime_error& e) {
      return e.what();
    }
    return "";
  };
  const std::string key = std::string(32, 'k') + "\n";  // the newline is part of the key
  write(key, 0600);
  EXPECT_EQ(workcell::core::read_command_key(path), bytes(key));
  write(key, 0400);
  EXPECT_EQ(error_of(), "");
  write(key, 0640);
  EXPECT_EQ(error_of(), "the command key " + path + " has mode 0640: group or others may use it; chmod 600 " + path);
  write(key, 0602);
  EXPECT_NE(error_of().find("has mode 0602"), std::string::npos);
  write(std::string(31, 'k'), 0600);
  EXPECT_NE(error_of().find("has 31 bytes, fewer than 32"), std::string::npos) << error_of();
  write(std::string(5000, 'k'), 0600);
  EXPECT_NE(error_of().find("has 5000 bytes: not a key"), std::string::npos) << error_of();
  write(key, 0600);
  const std::string link = path + ".link";
  std::remove(link.c_str());
  ASSERT_EQ(symlink(path.c_str(), link.c_str()), 0);
  try {
    workcell::core::read_command_key(link);
    ADD_FAILURE() << "a symbolic link was read";
  } catch (const std::runtime_error& e) {
    EXPECT_NE(std::string(e.what()).find("the command key " + link), std::string::npos) << e.what();
  }
  std::remove(link.c_str());
  std::remove(path.c_str());
  EXPECT_NE(error_of().find("No such file"), std::string::npos) << error_of();
  EXPECT_NE(error_of().find(": No such file"), std::string::npos);
}

}  // namespace

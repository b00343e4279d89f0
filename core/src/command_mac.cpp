// The low-level SHA-256 interface (SHA256_Init/Update/Final) is deprecated in OpenSSL 3 in favour
// of EVP, whose contexts are heap objects duplicated per re-initialisation; its state is a plain
// struct, which is what a signer on the servo thread needs (command_mac.hpp).
#define OPENSSL_SUPPRESS_DEPRECATED
#include "workcell/core/command_mac.hpp"

#include <fcntl.h>
#include <openssl/crypto.h>
#include <openssl/sha.h>
#include <sys/stat.h>
#include <unistd.h>

#include <cerrno>
#include <cstdio>
#include <cstring>
#include <stdexcept>

namespace workcell::core {

namespace {

[[noreturn]] void key_error(const std::string& path, const std::string& what) {
  throw std::runtime_error("the command key " + path + (what[0] == ':' ? "" : " ") + what);
}

}  // namespace

std::vector<uint8_t> read_command_key(const std::string& path) {
  // O_NOFOLLOW: the file itself is checked, not where a link points; the checks run on the open
  // descriptor, so the file cannot be swapped between the check and the read.
  const int fd = ::open(path.c_str(), O_RDONLY | O_NOFOLLOW | O_NONBLOCK | O_CLOEXEC);
  if (fd < 0) key_error(path, std::string(": ") + std::strerror(errno));
  struct Closer {
    int fd;
    ~Closer() { ::close(fd); }
  } closer{fd};
  struct stat info {};
  if (::fstat(fd, &info) != 0) key_error(path, std::string(": ") + std::strerror(errno));
  if (!S_ISREG(info.st_mode)) key_error(path, "is not a regular file");
  if (info.st_uid != ::getuid())
    key_error(path, "belongs to uid " + std::to_string(info.st_uid) + ", not to this user (uid " + std::to_string(::getuid()) + ")");
  if (info.st_mode & 077) {
    char mode[8];
    std::snprintf(mode, sizeof mode, "%04o", static_cast<unsigned>(info.st_mode & 07777));
    key_error(path, std::string("has mode ") + mode + ": group or others may use it; chmod 600 " + path);
  }
  if (static_cast<size_t>(info.st_size) > kMaxKeyBytes)
    key_error(path, "has " + std::to_string(info.st_size) + " bytes: not a key (at most " + std::to_string(kMaxKeyBytes) + ")");
  std::vector<uint8_t> key(kMaxKeyBytes + 1);
  size_t got = 0;
  for (;;) {
    const ssize_t n = ::read(fd, key.data() + got, key.size() - got);
    if (n < 0 && errno == EINTR) continue;
    if (n < 0) key_error(path, std::string(": ") + std::strerror(errno));
    if (n == 0 || (got += static_cast<size_t>(n)) == key.size()) break;
  }
  if (got > kMaxKeyBytes) key_error(path, "grew beyond " + std::to_string(kMaxKeyBytes) + " bytes while read: not a key");
  key.resize(got);
  if (got < kMinKeyBytes)
    key_error(path, "has " + std::to_string(got) + " bytes, fewer than " + std::to_string(kMinKeyBytes) +
                        ": make one with head -c 32 /dev/urandom > " + path);
  return key;
}

struct CommandMac::State {
  SHA256_CTX inner, outer;
};

// RFC 2104: HMAC(K, m) = H((K' ^ opad) || H((K' ^ ipad) || m)), K' the key padded to the block
// (64 bytes), or its hash when longer than a block.
CommandMac::CommandMac(const std::vector<uint8_t>& key) : state_(std::make_unique<State>()) {
  if (key.size() < kMinKeyBytes)
    throw std::invalid_argument("command key of " + std::to_string(key.size()) + " bytes, fewer than " + std::to_string(kMinKeyBytes));
  uint8_t block[SHA256_CBLOCK] = {0};
  if (key.size() > sizeof block) {
    SHA256(key.data(), key.size(), block);
  } else {
    std::memcpy(block, key.data(), key.size());
  }
  uint8_t pad[SHA256_CBLOCK];
  for (size_t i = 0; i < sizeof pad; ++i) pad[i] = block[i] ^ 0x36;
  SHA256_Init(&state_->inner);
  SHA256_Update(&state_->inner, pad, sizeof pad);
  for (size_t i = 0; i < sizeof pad; ++i) pad[i] = block[i] ^ 0x5c;
  SHA256_Init(&state_->outer);
  SHA256_Update(&state_->outer, pad, sizeof pad);
  OPENSSL_cleanse(block, sizeof block);
  OPENSSL_cleanse(pad, sizeof pad);
}

CommandMac::~CommandMac() {
  if (state_) OPENSSL_cleanse(state_.get(), sizeof *state_);
}

void CommandMac::compute(const uint8_t* data, size_t size, uint8_t mac[kMacBytes]) const noexcept {
  SHA256_CTX ctx = state_->inner;
  uint8_t inner[SHA256_DIGEST_LENGTH];
  SHA256_Update(&ctx, data, size);
  SHA256_Final(inner, &ctx);
  ctx = state_->outer;
  SHA256_Update(&ctx, inner, sizeof inner);
  SHA256_Final(mac, &ctx);
  OPENSSL_cleanse(&ctx, sizeof ctx);
}

bool CommandMac::equal(const uint8_t* a, const uint8_t* b) noexcept { return CRYPTO_memcmp(a, b, kMacBytes) == 0; }

}  // namespace workcell::core

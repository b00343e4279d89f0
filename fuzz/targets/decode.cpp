// One message type's generated decoder, as every receiver calls it (fuzz/CMakeLists.txt builds this
// once per lcmtypes/*.lcm, with WORKCELL_FUZZ_TYPE the type and WORKCELL_FUZZ_HEADER its header).
// The input is a whole packet, fingerprint included: a crash artifact can be sent to the bus as is.
//
// What must hold for any bytes:
// - decode reads nothing outside the packet (libFuzzer hands the bytes in a heap block of exactly
//   that size, so ASan sees a read one past it) and allocates nothing larger than the packet
//   implies (every count is bounded by the bytes left: the run's -malloc_limit_mb catches more);
// - it returns -1 or the bytes it used, never more than the packet;
// - a message it accepted re-encodes to exactly that many bytes, and those bytes decode to a
//   message that encodes to the same bytes again (the decoder and encoder agree on the format).
//   The first encoding may differ from the input (a boolean byte 2 reads as true and writes as 1;
//   a string's terminator is not checked), the second may not.
#include <cstdint>
#include <cstdio>
#include <cstdlib>
#include <cstring>
#include <vector>

#include WORKCELL_FUZZ_HEADER
#include "workcell/packet_decoder.hpp"

namespace {

using Msg = workcell::WORKCELL_FUZZ_TYPE;

[[noreturn]] void fail(const char* what, long a, long b) {
  std::fprintf(stderr, "fuzz_decode_%s: %s (%ld, %ld)\n", Msg::getTypeName(), what, a, b);
  std::abort();
}

std::vector<uint8_t> encode(const Msg& msg) {
  const int size = msg.getEncodedSize();
  if (size < 8) fail("getEncodedSize below the fingerprint's 8 bytes", size, 0);
  std::vector<uint8_t> bytes(static_cast<size_t>(size));
  const int written = msg.encode(bytes.data(), 0, size);
  if (written != size) fail("encode wrote another size than getEncodedSize", written, size);
  return bytes;
}

}  // namespace

extern "C" int LLVMFuzzerTestOneInput(const uint8_t* data, size_t size) {
  if (size > (1u << 24)) return -1;  // beyond any packet the bus delivers; keep out of the corpus
  Msg msg;
  const int used = msg.decode(data, 0, static_cast<int>(size));
  if (used < -1 || used > static_cast<int>(size)) fail("decode returned outside [-1, packet size]", used, static_cast<long>(size));

  // The receivers' path: the same decoder behind the whole-packet rule.
  static workcell::PacketDecoder packets("fuzz");  // it reports the first refusal only
  lcm::ReceiveBuffer rbuf{const_cast<uint8_t*>(data), static_cast<uint32_t>(size), 0};
  Msg received;
  const bool whole = packets.decode(&rbuf, "FUZZ", received, size);
  if (whole != (used == static_cast<int>(size))) fail("PacketDecoder disagrees with decode", whole, used);
  if (used < 0) return 0;

  const std::vector<uint8_t> first = encode(msg);
  if (static_cast<int>(first.size()) != used) fail("re-encoded size differs from the bytes decoded", static_cast<long>(first.size()), used);
  Msg again;
  int used_again = again.decode(first.data(), 0, static_cast<int>(first.size()));
  if (used_again < 0) {
    // The generated bound (count <= bytes left, lcmtypes/bound_array_counts.py) assumes every
    // element takes a byte: an array of empty arrays (a trajectory of num_knots > 0 knots with
    // num_joints 0) is refused where it ends the packet, though it decoded inside a longer one.
    // Conservative, and no sender makes such a message; the same bytes with slack behind them
    // must still decode to the same message. (Its counts were bounded by the input's size.)
    std::vector<uint8_t> slack(first);
    slack.resize(first.size() + size, 0);
    used_again = again.decode(slack.data(), 0, static_cast<int>(slack.size()));
  }
  if (used_again != static_cast<int>(first.size())) fail("its own encoding does not decode whole", used_again, static_cast<long>(first.size()));
  const std::vector<uint8_t> second = encode(again);
  if (second != first) fail("encode(decode(encode(m))) differs from encode(m)", static_cast<long>(second.size()), static_cast<long>(first.size()));
  return 0;
}

// parse_registry: the logger's --types file, whole, empty, and damaged in every way the reader
// names; and a fuzz-style sweep (every cut, byte flips, garbage) that may only ever end in a
// RegistryError or a registry.
#include "registry.hpp"

#include <gtest/gtest.h>

#include <random>

#include "fixtures.hpp"

using namespace workcell::logger;
using namespace workcell::logger::test;

namespace {

size_t error_offset(const std::vector<uint8_t>& data, std::string* what = nullptr) {
  try {
    parse_registry(data);
  } catch (const RegistryError& e) {
    if (what) *what = e.what();
    return e.offset();
  }
  ADD_FAILURE() << "the registry was accepted";
  return SIZE_MAX;
}

void set_int32(std::vector<uint8_t>& data, size_t at, int32_t v) {
  for (int i = 0; i < 4; ++i) data[at + i] = static_cast<uint8_t>(static_cast<uint32_t>(v) >> (24 - 8 * i));
}

}  // namespace

TEST(Registry, ReadsEveryRecordAsItIs) {
  const auto data = pose_wrench_registry();
  const Registry r = parse_registry(data);
  ASSERT_EQ(r.events.size(), 2u);
  EXPECT_EQ(r.events.at(fingerprint<workcell::pose_t>()), types_event("workcell.pose_t", fingerprint<workcell::pose_t>()));
  EXPECT_EQ(r.events.at(fingerprint<workcell::wrench_t>()),
            types_event("workcell.wrench_t", fingerprint<workcell::wrench_t>()));
}

TEST(Registry, FingerprintIsTheMessagesFirstEightBytes) {
  workcell::pose_t pose{};
  const auto bytes = encode(pose);
  EXPECT_EQ(fingerprint_of(bytes.data()), fingerprint<workcell::pose_t>());
  EXPECT_EQ(fingerprint_hex(0x36d2cb9e2c5ab99bULL), "36d2cb9e2c5ab99b");
  // The frozen fingerprint of the types event (python/workcell/logtypes.py TYPES_FINGERPRINT).
  EXPECT_EQ(fingerprint_hex(types_event_fingerprint()), "36d2cb9e2c5ab99b");
}

TEST(Registry, MagicAloneIsAnEmptyRegistry) {
  const std::vector<uint8_t> data(kRegistryMagic, kRegistryMagic + kRegistryMagicSize);
  EXPECT_TRUE(parse_registry(data).events.empty());
}

TEST(Registry, NamesTheOffsetOfEachDamage) {
  std::string what;
  EXPECT_EQ(error_offset({}, &what), 0u);
  EXPECT_NE(what.find("WCTYPES1"), std::string::npos) << what;
  auto data = pose_wrench_registry();
  data[0] = 'X';
  EXPECT_EQ(error_offset(data), 0u);

  const auto good = pose_wrench_registry();
  const size_t second = 8 + 12 + types_event("workcell.pose_t", fingerprint<workcell::pose_t>()).size();

  data = good;
  data.resize(second + 5);  // inside the second record's header
  EXPECT_EQ(error_offset(data, &what), second);
  EXPECT_NE(what.find("header"), std::string::npos) << what;

  data = good;
  set_int32(data, second + 8, 1 << 30);  // a length past the end
  EXPECT_EQ(error_offset(data, &what), second + 8);
  EXPECT_NE(what.find("past the end"), std::string::npos) << what;

  data = good;
  set_int32(data, 8 + 8, -1);
  EXPECT_EQ(error_offset(data), 16u);

  data = good;
  data[8 + 12] ^= 0xFF;  // the first event's fingerprint: not a log_types_t
  EXPECT_EQ(error_offset(data, &what), 20u);
  EXPECT_NE(what.find("no types event"), std::string::npos) << what;

  data = good;
  data.resize(second);
  data.insert(data.end(), good.begin() + 8, good.begin() + second);  // the first record again
  EXPECT_EQ(error_offset(data, &what), second);
  EXPECT_NE(what.find("second record"), std::string::npos) << what;
}

// A malformed registry never crashes the reader: it is refused with an offset inside the file.
TEST(Registry, FuzzCutsFlipsAndGarbageOnlyEverRefuse) {
  const auto good = pose_wrench_registry();
  auto survives = [](const std::vector<uint8_t>& data) {
    try {
      const Registry r = parse_registry(data);
      for (const auto& [f, event] : r.events) EXPECT_LE(event.size(), data.size());
    } catch (const RegistryError& e) {
      EXPECT_LE(e.offset(), data.size());
    }
  };
  for (size_t n = 0; n <= good.size(); ++n) survives(std::vector<uint8_t>(good.begin(), good.begin() + n));
  std::mt19937 rng(20);
  for (int trial = 0; trial < 5000; ++trial) {
    auto data = good;
    const int flips = 1 + static_cast<int>(rng() % 4);
    for (int k = 0; k < flips; ++k) data[rng() % data.size()] = static_cast<uint8_t>(rng());
    survives(data);
    std::vector<uint8_t> garbage(rng() % 64);
    for (auto& b : garbage) b = static_cast<uint8_t>(rng());
    if (garbage.size() >= 8 && rng() % 2) std::copy(kRegistryMagic, kRegistryMagic + 8, garbage.begin());
    survives(garbage);
  }
}

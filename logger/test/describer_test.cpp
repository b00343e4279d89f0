// Describer: which events a self-describing log gets for each received message.
#include "describer.hpp"

#include <gtest/gtest.h>

#include "fixtures.hpp"

using namespace workcell::logger;
using namespace workcell::logger::test;

namespace {
Describer make() { return Describer(parse_registry(pose_wrench_registry())); }
}  // namespace

TEST(Describer, ATypesEventBeforeEachTypesFirstMessageOnly) {
  Describer d = make();
  const auto pose = encode(workcell::pose_t{});
  const auto wrench = encode(workcell::wrench_t{});

  auto first = d.on_message("TCP_POSE", pose.data(), pose.size());
  ASSERT_NE(first.types_event, nullptr);
  EXPECT_EQ(*first.types_event, types_event("workcell.pose_t", fingerprint<workcell::pose_t>()));
  EXPECT_TRUE(first.record);

  // The same type on another channel is already described.
  auto again = d.on_message("OTHER_POSE", pose.data(), pose.size());
  EXPECT_EQ(again.types_event, nullptr);
  EXPECT_TRUE(again.record);

  auto later = d.on_message("FT_WRENCH", wrench.data(), wrench.size());
  ASSERT_NE(later.types_event, nullptr);
  EXPECT_EQ(*later.types_event, types_event("workcell.wrench_t", fingerprint<workcell::wrench_t>()));
  EXPECT_EQ(d.on_message("FT_WRENCH", wrench.data(), wrench.size()).types_event, nullptr);
  EXPECT_EQ(d.types_events(), 2u);
  EXPECT_EQ(d.unknown_messages(), 0u);
  EXPECT_EQ(d.unknown_report(), "");
}

TEST(Describer, UnknownFingerprintsAreRecordedCountedAndNamed) {
  Describer d = make();
  const std::vector<uint8_t> stranger{0xde, 0xad, 0xbe, 0xef, 0, 0, 0, 1, 42};
  const std::vector<uint8_t> tiny{1, 2, 3};
  for (int i = 0; i < 3; ++i) {
    auto s = d.on_message("STRANGER", stranger.data(), stranger.size());
    EXPECT_TRUE(s.record);
    EXPECT_EQ(s.types_event, nullptr);
  }
  auto t = d.on_message("TINY", tiny.data(), tiny.size());
  EXPECT_TRUE(t.record);
  EXPECT_EQ(t.types_event, nullptr);
  auto e = d.on_message("EMPTY", nullptr, 0);
  EXPECT_TRUE(e.record);
  EXPECT_EQ(d.unknown_messages(), 5u);
  const std::string report = d.unknown_report();
  EXPECT_NE(report.find("5 messages"), std::string::npos) << report;
  EXPECT_NE(report.find("STRANGER (deadbeef00000001) x3"), std::string::npos) << report;
  EXPECT_NE(report.find("TINY (a packet of 3 bytes) x1"), std::string::npos) << report;
  EXPECT_NE(report.find("EMPTY (a packet of 0 bytes)"), std::string::npos) << report;
  EXPECT_EQ(d.types_events(), 0u);
}

TEST(Describer, LcmsSelfTestIsLeftOutAndCounted) {
  Describer d = make();
  const std::string self_test = "lcm self test";
  const auto* bytes = reinterpret_cast<const uint8_t*>(self_test.data());
  auto s = d.on_message(kLcmSelfTestChannel, bytes, self_test.size());
  EXPECT_FALSE(s.record);
  EXPECT_EQ(d.self_tests(), 1u);
  EXPECT_EQ(s.types_event, nullptr);
  EXPECT_EQ(d.unknown_messages(), 0u);
  EXPECT_EQ(d.unknown_report(), "");
}

TEST(Describer, TheReportStaysOneBoundedLine) {
  Describer d = make();
  const std::vector<uint8_t> stranger{9, 9, 9, 9, 9, 9, 9, 9};
  for (int i = 0; i < 40; ++i) d.on_message("CH" + std::to_string(i), stranger.data(), stranger.size());
  const std::string report = d.unknown_report();
  EXPECT_EQ(report.find('\n'), std::string::npos);
  EXPECT_NE(report.find("and " + std::to_string(40 - Describer::kMaxUnknownListed) + " more"), std::string::npos) << report;
  EXPECT_EQ(d.unknown_messages(), 40u);
}

TEST(Describer, MessagesOnTheTypesChannelAreNeverRecorded) {
  Describer d = make();
  // A forged types event, and a message that looks like a known type: neither is recorded, and
  // neither counts as a description (the real types event still comes before the first pose_t).
  const auto forged = types_event("workcell.pose_t", 0x1111111111111111ULL);
  const auto pose = encode(workcell::pose_t{});
  EXPECT_FALSE(d.on_message(kTypesChannel, forged.data(), forged.size()).record);
  auto f = d.on_message(kTypesChannel, pose.data(), pose.size());
  EXPECT_FALSE(f.record);
  EXPECT_EQ(f.types_event, nullptr);
  EXPECT_EQ(d.forged_messages(), 2u);
  EXPECT_NE(d.forged_report().find("2 messages published on WORKCELL_LOG_TYPES were not recorded"), std::string::npos);
  EXPECT_NE(d.on_message("TCP_POSE", pose.data(), pose.size()).types_event, nullptr);
  EXPECT_EQ(d.unknown_messages(), 0u);
}

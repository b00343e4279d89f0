// event_log_steps: the header walk of an lcm-logger file, on files built byte by byte.
#include "workcell/kernels/event_log.hpp"

#include <gtest/gtest.h>

#include <string>
#include <vector>

namespace {
using workcell::kernels::event_log_steps;
using workcell::kernels::kEventHeaderBytes;

void put_u32(std::vector<std::uint8_t>& out, std::uint32_t v) {
  for (int shift = 24; shift >= 0; shift -= 8) out.push_back(static_cast<std::uint8_t>(v >> shift));
}

// One event as lcm-logger writes it: sync, event number, utime, the two lengths, channel, data.
void put_event(std::vector<std::uint8_t>& out, const std::string& channel, std::size_t data_bytes) {
  put_u32(out, 0xEDA1DA01u);
  for (int i = 0; i < 4; ++i) put_u32(out, 0);  // event number and utime, 64-bit each
  put_u32(out, static_cast<std::uint32_t>(channel.size()));
  put_u32(out, static_cast<std::uint32_t>(data_bytes));
  out.insert(out.end(), channel.begin(), channel.end());
  out.insert(out.end(), data_bytes, 0xAB);
}

std::vector<std::int64_t> walk(const std::vector<std::uint8_t>& file, std::int64_t& end, std::int64_t start = 0) {
  std::vector<std::int64_t> offsets;
  end = event_log_steps(file.data(), static_cast<std::int64_t>(file.size()), start, offsets);
  return offsets;
}
}  // namespace

TEST(EventLogSteps, FindsEveryHeaderOfACompleteLog) {
  std::vector<std::uint8_t> file;
  put_event(file, "DSA_STATUS", 100);
  put_event(file, "FT_WRENCH", 0);
  put_event(file, "KINECT_POINTS", 5000);
  std::int64_t end = 0;
  const auto offsets = walk(file, end);
  ASSERT_EQ(offsets.size(), 3u);
  EXPECT_EQ(offsets[0], 0);
  EXPECT_EQ(offsets[1], kEventHeaderBytes + 10 + 100);
  EXPECT_EQ(offsets[2], offsets[1] + kEventHeaderBytes + 9);
  EXPECT_EQ(end, static_cast<std::int64_t>(file.size()));
}

TEST(EventLogSteps, StopsBeforeAPartialHeaderAndPastACutEvent) {
  std::vector<std::uint8_t> file;
  put_event(file, "A", 10);
  const auto whole = static_cast<std::int64_t>(file.size());
  file.resize(file.size() + 20, 0);  // 20 bytes of a 28-byte header
  std::int64_t end = 0;
  auto offsets = walk(file, end);
  EXPECT_EQ(offsets.size(), 1u);
  EXPECT_EQ(end, whole) << "the partial header is not a header";

  file.resize(static_cast<std::size_t>(whole));
  put_event(file, "B", 1000);
  file.resize(file.size() - 1);  // the last event cut short by one byte
  offsets = walk(file, end);
  ASSERT_EQ(offsets.size(), 2u);
  EXPECT_GT(end, static_cast<std::int64_t>(file.size())) << "a cut event's end lies past the file";
}

TEST(EventLogSteps, HugeLengthsOnlyMoveForwardAndAnEmptyFileHasNoEvents) {
  std::vector<std::uint8_t> file(kEventHeaderBytes, 0xFF);  // both lengths 2^32 - 1
  std::int64_t end = 0;
  const auto offsets = walk(file, end);
  EXPECT_EQ(offsets.size(), 1u);
  EXPECT_EQ(end, kEventHeaderBytes + 2 * 4294967295LL);
  std::vector<std::uint8_t> empty;
  EXPECT_TRUE(walk(empty, end).empty());
  EXPECT_EQ(end, 0);
}

TEST(EventLogSteps, StartsWhereItIsTold) {
  std::vector<std::uint8_t> file(7, 0);  // garbage before the first event (a resync)
  put_event(file, "C", 3);
  std::int64_t end = 0;
  const auto offsets = walk(file, end, 7);
  ASSERT_EQ(offsets.size(), 1u);
  EXPECT_EQ(offsets[0], 7);
  EXPECT_EQ(end, static_cast<std::int64_t>(file.size()));
}

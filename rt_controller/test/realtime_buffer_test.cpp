// RealtimeBuffer, the hand-over between the receive thread and the cycle: the reader sees nothing
// until something is published, then the latest; the writer never gets the object the reader is
// using; and under two threads every object the reader takes is whole (never half written).
#include <gtest/gtest.h>

#include <array>
#include <atomic>
#include <cstdint>
#include <thread>

#include "realtime_buffer.hpp"

namespace {

using workcell::rt::RealtimeBuffer;

TEST(RealtimeBuffer, ReaderTakesTheLatestOnceAndWriterNeverGetsItsObject) {
  RealtimeBuffer<int> buffer;
  buffer.initialise([](int& x) { x = -1; });
  EXPECT_EQ(buffer.take(), nullptr);
  EXPECT_EQ(buffer.current(), -1);
  buffer.writable() = 1;
  buffer.publish();
  buffer.writable() = 2;
  buffer.publish();  // supersedes 1 before the reader took it
  int* taken = buffer.take();
  ASSERT_NE(taken, nullptr);
  EXPECT_EQ(*taken, 2);
  EXPECT_EQ(buffer.take(), nullptr);  // nothing new
  EXPECT_EQ(&buffer.current(), taken);
  for (int k = 3; k < 10; ++k) {  // whatever the writer is handed, it is not the reader's object
    EXPECT_NE(&buffer.writable(), &buffer.current());
    buffer.writable() = k;
    buffer.publish();
    EXPECT_NE(&buffer.writable(), &buffer.current());
  }
  EXPECT_EQ(buffer.current(), 2);  // untouched by the writer
  ASSERT_NE(buffer.take(), nullptr);
  EXPECT_EQ(buffer.current(), 9);
}

// A writer fills every word of a large object with one counter and publishes; the reader checks
// that each object it takes holds one counter throughout, and that counters only grow.
TEST(RealtimeBuffer, ObjectsCrossThreadsWhole) {
  struct Block {
    std::array<int64_t, 512> words{};
  };
  RealtimeBuffer<Block> buffer;
  constexpr int64_t kCount = 200000;
  std::atomic<bool> done{false};
  std::thread writer([&] {
    for (int64_t k = 1; k <= kCount; ++k) {
      Block& b = buffer.writable();
      for (int64_t& w : b.words) w = k;
      buffer.publish();
    }
    done = true;
  });
  int64_t last = 0, taken = 0, torn = 0, backwards = 0;
  while (true) {
    const bool finished = done.load();  // read before take(): everything was published by then
    const Block* b = buffer.take();
    if (b) {
      ++taken;
      const int64_t k = b->words[0];
      for (int64_t w : b->words) torn += w != k;
      backwards += k <= last;
      last = k;
    }
    if (finished && !b) break;
  }
  writer.join();
  EXPECT_EQ(torn, 0);
  EXPECT_EQ(backwards, 0);
  EXPECT_GT(taken, 0);
  EXPECT_EQ(last, kCount);  // the latest is never lost
}

}  // namespace

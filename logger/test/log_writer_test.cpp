// LogWriter and EventQueue: the file side of the logger, on real files read back with LCM's own
// event-log reader.
#include "log_writer.hpp"

#include <gtest/gtest.h>
#include <unistd.h>

#include <chrono>
#include <cstdio>
#include <fstream>
#include <thread>

#include "fixtures.hpp"

using namespace workcell::logger;
using namespace workcell::logger::test;
using Clock = std::chrono::steady_clock;

namespace {

struct TempPath {
  std::string path;
  TempPath() {
    char name[] = "/tmp/logger_test_XXXXXX";
    const int fd = mkstemp(name);
    ::close(fd);
    ::unlink(name);  // the writer must create it
    path = name;
  }
  ~TempPath() { ::unlink(path.c_str()); }
};

struct Read {
  int64_t eventnum, timestamp;
  std::string channel;
  std::vector<uint8_t> data;
};

std::vector<Read> read_log(const std::string& path) {
  std::vector<Read> out;
  lcm_eventlog_t* log = lcm_eventlog_create(path.c_str(), "r");
  if (log == nullptr) return out;
  while (lcm_eventlog_event_t* e = lcm_eventlog_read_next_event(log)) {
    const auto* d = static_cast<const uint8_t*>(e->data);
    out.push_back({e->eventnum, e->timestamp, std::string(e->channel, e->channellen), std::vector<uint8_t>(d, d + e->datalen)});
    lcm_eventlog_free_event(e);
  }
  lcm_eventlog_destroy(log);
  return out;
}

Received msg(const std::string& channel, std::vector<uint8_t> data, int64_t utime) { return {channel, std::move(data), utime}; }

}  // namespace

TEST(LogWriter, WritesTypesEventsBeforeFirstMessagesWithConsecutiveNumbers) {
  TempPath tmp;
  Describer describer(parse_registry(pose_wrench_registry()));
  const auto pose = encode(workcell::pose_t{});
  const auto wrench = encode(workcell::wrench_t{});
  const std::vector<uint8_t> forged = types_event("workcell.fake_t", 7);
  {
    LogWriter w(tmp.path, describer);
    ASSERT_TRUE(w.write(msg("TCP_POSE", pose, 1000)));
    ASSERT_TRUE(w.write(msg(kTypesChannel, forged, 1500)));
    ASSERT_TRUE(w.write(msg("TCP_POSE", pose, 2000)));
    ASSERT_TRUE(w.write(msg("FT_WRENCH", wrench, 3000)));
    EXPECT_EQ(w.events(), 5);
    w.close();
    std::ifstream f(tmp.path, std::ios::binary | std::ios::ate);
    EXPECT_EQ(static_cast<uint64_t>(f.tellg()), w.bytes());
  }
  const auto events = read_log(tmp.path);
  ASSERT_EQ(events.size(), 5u);
  const char* channels[] = {kTypesChannel, "TCP_POSE", "TCP_POSE", kTypesChannel, "FT_WRENCH"};
  const int64_t times[] = {1000, 1000, 2000, 3000, 3000};
  for (size_t i = 0; i < events.size(); ++i) {
    EXPECT_EQ(events[i].eventnum, static_cast<int64_t>(i));
    EXPECT_EQ(events[i].channel, channels[i]);
    EXPECT_EQ(events[i].timestamp, times[i]);
  }
  EXPECT_EQ(events[0].data, types_event("workcell.pose_t", fingerprint<workcell::pose_t>()));
  EXPECT_EQ(events[3].data, types_event("workcell.wrench_t", fingerprint<workcell::wrench_t>()));
  EXPECT_EQ(events[4].data, wrench);
}

TEST(LogWriter, NeverOverwritesAFile) {
  TempPath tmp;
  { std::ofstream(tmp.path) << "precious"; }
  Describer describer(Registry{});
  try {
    LogWriter w(tmp.path, describer);
    FAIL() << "an existing file was opened";
  } catch (const LogFileError& e) {
    EXPECT_TRUE(e.exists());
    EXPECT_NE(std::string(e.what()).find("never overwrites"), std::string::npos);
  }
  std::ifstream f(tmp.path);
  std::string text;
  f >> text;
  EXPECT_EQ(text, "precious");
}

TEST(LogWriter, ANonexistentFolderIsAClearError) {
  Describer describer(Registry{});
  try {
    LogWriter w("/nonexistent-folder-of-logger-test/x.lcmlog", describer);
    FAIL();
  } catch (const LogFileError& e) {
    EXPECT_FALSE(e.exists());
    EXPECT_NE(std::string(e.what()).find("cannot create"), std::string::npos);
  }
}

TEST(EventQueue, DropsAndCountsPastItsCapAndKeepsOrder) {
  const Received one = msg("A", std::vector<uint8_t>(100), 1);
  EventQueue q(3 * EventQueue::cost(one));
  for (int i = 0; i < 5; ++i) {
    Received m = one;
    m.utime = i;
    EXPECT_EQ(q.push(std::move(m)), i < 3);
  }
  EXPECT_EQ(q.dropped(), 2u);
  std::vector<Received> out;
  ASSERT_TRUE(q.pop_all(out, Clock::now()));
  ASSERT_EQ(out.size(), 3u);
  for (int i = 0; i < 3; ++i) EXPECT_EQ(out[i].utime, i);
  EXPECT_EQ(q.held_bytes(), 0u);
  EXPECT_TRUE(q.push(msg("A", {}, 9)));  // room again
}

TEST(EventQueue, CloseHandsOutTheRestThenEnds) {
  EventQueue q(1 << 20);
  std::vector<Received> out;
  EXPECT_TRUE(q.pop_all(out, Clock::now() + std::chrono::milliseconds(1)));  // timed out, still open
  EXPECT_TRUE(out.empty());
  q.push(msg("A", {1}, 1));
  q.close();
  EXPECT_FALSE(q.push(msg("A", {2}, 2)));
  EXPECT_TRUE(q.pop_all(out, Clock::now() + std::chrono::hours(1)));
  ASSERT_EQ(out.size(), 1u);
  EXPECT_FALSE(q.pop_all(out, Clock::now() + std::chrono::hours(1)));  // closed and empty: no wait
}

TEST(EventQueue, AWaitingWriterWakesOnPush) {
  EventQueue q(1 << 20);
  std::thread producer([&] { q.push(msg("A", {1}, 1)); });
  std::vector<Received> out;
  // Waits on the condition (an hour at most): returns as soon as the message is there.
  while (out.empty()) ASSERT_TRUE(q.pop_all(out, Clock::now() + std::chrono::hours(1)));
  producer.join();
  EXPECT_EQ(out.size(), 1u);
}

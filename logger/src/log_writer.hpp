// The file side of the logger: a bounded queue between the LCM thread and the writer thread, and
// the log file, written with LCM's own event-log writer (lcm_eventlog_write_event) so that it stays
// an ordinary LCM log. No sockets here: the tests run it on files.
#pragma once

#include <chrono>
#include <condition_variable>
#include <cstddef>
#include <cstdint>
#include <deque>
#include <mutex>
#include <stdexcept>
#include <string>
#include <vector>

#include <lcm/eventlog.h>

#include "describer.hpp"

namespace workcell::logger {

// One message as it came off the bus.
struct Received {
  std::string channel;
  std::vector<uint8_t> data;
  int64_t utime = 0;  // receive time (lcm_recv_buf_t.recv_utime), us since the epoch
};

// A FIFO bounded by the bytes it holds: the LCM thread never waits for the disk. A message that
// would take it past the cap is dropped and counted (as lcm-logger's --max-unwritten-mb does).
class EventQueue {
 public:
  explicit EventQueue(size_t max_bytes) : max_bytes_(max_bytes) {}

  // false when the message was dropped (the queue is full or closed).
  bool push(Received&& message);
  // Waits until something is queued, the queue is closed, or `until`, then moves everything queued
  // to `out` (appended). false once the queue is closed and empty: the writer's end.
  bool pop_all(std::vector<Received>& out, std::chrono::steady_clock::time_point until);
  // No more pushes; pop_all hands out what is left, then returns false.
  void close();

  uint64_t dropped() const;
  size_t held_bytes() const;
  // What a message costs against the cap: its bytes and a fixed overhead for its bookkeeping.
  static size_t cost(const Received& m) { return m.data.size() + m.channel.size() + 64; }

 private:
  mutable std::mutex mutex_;
  std::condition_variable ready_;
  std::deque<Received> queue_;
  size_t max_bytes_, bytes_ = 0;
  uint64_t dropped_ = 0;
  bool closed_ = false;
};

class LogFileError : public std::runtime_error {
 public:
  LogFileError(const std::string& what, bool exists) : std::runtime_error(what), exists_(exists) {}
  bool exists() const { return exists_; }  // the file was already there (the logger never overwrites)

 private:
  bool exists_;
};

// The log being written: a new file (refused if the path exists), LCM's event-log format, event
// numbers consecutive from 0. Each received message goes through the Describer first.
class LogWriter {
 public:
  LogWriter(const std::string& path, Describer& describer);  // LogFileError
  ~LogWriter();
  LogWriter(const LogWriter&) = delete;
  LogWriter& operator=(const LogWriter&) = delete;

  // Writes what the describer decides for `m` (its types event, then it). false on a write error
  // (error() says which); nothing more is written after one.
  bool write(const Received& m);
  bool flush();  // the C library's buffer to the kernel
  void close();  // flushes and closes; idempotent

  int64_t events() const { return events_; }
  uint64_t bytes() const { return bytes_; }
  const std::string& error() const { return error_; }

 private:
  bool write_event(const char* channel, size_t channel_size, const uint8_t* data, size_t size, int64_t utime);

  std::string path_;
  Describer& describer_;
  lcm_eventlog_t* log_ = nullptr;
  int64_t events_ = 0;
  uint64_t bytes_ = 0;
  std::string error_;
};

}  // namespace workcell::logger

#include "log_writer.hpp"

#include <fcntl.h>
#include <unistd.h>

#include <cerrno>
#include <cstring>

namespace workcell::logger {

bool EventQueue::push(Received&& message) {
  const size_t c = cost(message);
  {
    std::lock_guard<std::mutex> lock(mutex_);
    if (closed_ || bytes_ + c > max_bytes_) {
      ++dropped_;
      return false;
    }
    bytes_ += c;
    queue_.push_back(std::move(message));
  }
  ready_.notify_one();
  return true;
}

bool EventQueue::pop_all(std::vector<Received>& out, std::chrono::steady_clock::time_point until) {
  std::unique_lock<std::mutex> lock(mutex_);
  ready_.wait_until(lock, until, [this] { return !queue_.empty() || closed_; });
  if (queue_.empty()) return !closed_;
  for (auto& m : queue_) out.push_back(std::move(m));
  queue_.clear();
  bytes_ = 0;
  return true;
}

void EventQueue::close() {
  {
    std::lock_guard<std::mutex> lock(mutex_);
    closed_ = true;
  }
  ready_.notify_all();
}

uint64_t EventQueue::dropped() const {
  std::lock_guard<std::mutex> lock(mutex_);
  return dropped_;
}

size_t EventQueue::held_bytes() const {
  std::lock_guard<std::mutex> lock(mutex_);
  return bytes_;
}

LogWriter::LogWriter(const std::string& path, Describer& describer) : path_(path), describer_(describer) {
  // O_EXCL: the file is new, ours, whatever another process does; then LCM's writer appends to it
  // ("a": it never truncates).
  const int fd = ::open(path.c_str(), O_WRONLY | O_CREAT | O_EXCL | O_CLOEXEC, 0644);
  if (fd < 0) {
    const int e = errno;
    if (e == EEXIST) throw LogFileError(path + " exists; the logger never overwrites a log", true);
    throw LogFileError("cannot create " + path + ": " + std::strerror(e), false);
  }
  ::close(fd);
  log_ = lcm_eventlog_create(path.c_str(), "a");
  if (log_ == nullptr) throw LogFileError("cannot open " + path + " for writing: " + std::strerror(errno), false);
}

LogWriter::~LogWriter() { close(); }

bool LogWriter::write_event(const char* channel, size_t channel_size, const uint8_t* data, size_t size, int64_t utime) {
  if (log_ == nullptr || !error_.empty()) return false;
  lcm_eventlog_event_t event{};
  event.timestamp = utime;
  event.channellen = static_cast<int32_t>(channel_size);
  event.datalen = static_cast<int32_t>(size);
  event.channel = const_cast<char*>(channel);
  event.data = const_cast<uint8_t*>(data);
  if (lcm_eventlog_write_event(log_, &event) != 0) {
    error_ = "cannot write " + path_ + ": " + std::strerror(errno);
    return false;
  }
  ++events_;
  bytes_ += 28 + channel_size + size;  // sync word, event number, time, the two lengths; channel; data
  return true;
}

bool LogWriter::write(const Received& m) {
  const Describer::Decision d = describer_.on_message(m.channel, m.data.data(), m.data.size());
  if (d.types_event != nullptr &&
      !write_event(kTypesChannel, sizeof kTypesChannel - 1, d.types_event->data(), d.types_event->size(), m.utime))
    return false;
  return !d.record || write_event(m.channel.data(), m.channel.size(), m.data.data(), m.data.size(), m.utime);
}

bool LogWriter::flush() {
  if (log_ == nullptr) return false;
  if (std::fflush(log_->f) != 0) {
    if (error_.empty()) error_ = "cannot write " + path_ + ": " + std::strerror(errno);
    return false;
  }
  return true;
}

void LogWriter::close() {
  if (log_ == nullptr) return;
  flush();
  lcm_eventlog_destroy(log_);  // fclose: a close error after a good flush is not reported by LCM
  log_ = nullptr;
}

}  // namespace workcell::logger

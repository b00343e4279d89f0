// workcell_logger: records LCM traffic into a log that carries its message types (docs/tools.md).
//
//   workcell_logger --types REGISTRY [--lcm-url URL] [--channel REGEX] [--max-unwritten-mb N]
//                   [--stop-with-parent] OUT.lcmlog
//
// The LCM thread (this one) only copies each message into a bounded queue; the writer thread
// runs the Describer (a types event before a fingerprint's first message), writes with LCM's
// event-log writer and flushes every kFlushEvery, so a killed logger loses at most that much.
// SIGINT/SIGTERM: stop receiving, write what is queued, close, one summary line on stderr, exit 0.
// A refused argument, registry or output path: one line, exit 2. LCM or the disk failing: exit 1.
#include <lcm/lcm.h>
#include <signal.h>
#include <sys/prctl.h>
#include <unistd.h>

#include <atomic>
#include <chrono>
#include <cstring>
#include <fstream>
#include <iostream>
#include <iterator>
#include <memory>
#include <optional>
#include <string>
#include <thread>
#include <vector>

#include "describer.hpp"
#include "log_writer.hpp"
#include "registry.hpp"
#include "workcell/core/arguments.hpp"
#include "workcell/lcm_url.hpp"

using namespace workcell;
using namespace workcell::logger;

namespace {

constexpr auto kFlushEvery = std::chrono::milliseconds(100);
// LCM's own per-subscription queue between its receive thread and lcm_handle (default 30
// messages: a 10 ms stall at several kHz would overflow it). The handler only copies.
constexpr int kSubscriptionQueue = 1 << 16;

std::atomic<bool> g_stop{false};
void on_signal(int) { g_stop = true; }

struct Options {
  std::string lcm_url = default_lcm_url();
  std::string channel = ".*";
  std::string types;
  std::string out;
  int max_unwritten_mb = 100;
  bool stop_with_parent = false;
};

int refuse(const std::string& what) {
  std::cerr << "workcell_logger: " << what << "\n";
  return 2;
}

// nullopt to go on, else the exit code (0 after --help, 2 for a refused argument).
std::optional<int> parse(int argc, char** argv, Options& o) {
  Arguments args("workcell_logger",
                 "Records LCM traffic into OUT.lcmlog (a new file), each message type described by a types event "
                 "on WORKCELL_LOG_TYPES before its first message. The last argument is OUT.lcmlog.");
  args.text("--lcm-url", &o.lcm_url, std::string("default $LCM_DEFAULT_URL if set, else ") + kDefaultLcmUrl);
  args.text("--channel", &o.channel, "record only channels whose whole name matches this regular expression (default .*)");
  args.text("--types", &o.types, "the types registry (workcell.logtypes.write_registry); required");
  args.integer("--max-unwritten-mb", &o.max_unwritten_mb, 1, 65536,
               "messages waiting for the disk beyond this many MB are dropped and counted (default 100)");
  args.flag("--stop-with-parent", &o.stop_with_parent,
            "stop (as on SIGTERM: the file is closed) when the process that started this one ends, e.g. a killed "
            "tools/workcell log");
  // The one positional argument, OUT; every option but the flags takes a value, so it is the word
  // that is no option's value.
  std::vector<char*> options{argv[0]};
  std::vector<std::string> positional;
  for (int i = 1; i < argc; ++i) {
    const std::string a = argv[i];
    if (a == "-h" || a == "--help") {
      args.usage(std::cout);
      return 0;
    }
    if (a == "--stop-with-parent") {
      options.push_back(argv[i]);
    } else if (a.size() > 1 && a[0] == '-') {
      options.push_back(argv[i]);
      if (i + 1 < argc) options.push_back(argv[++i]);
    } else {
      positional.push_back(a);
    }
  }
  if (auto code = args.parse(static_cast<int>(options.size()), options.data())) return code;
  if (positional.size() != 1)
    return refuse(positional.empty() ? "give the output file (OUT.lcmlog) as the last argument"
                                     : "one output file, not " + std::to_string(positional.size()) + " (" + positional[0] +
                                           ", " + positional[1] + ")");
  o.out = positional[0];
  if (o.types.empty()) return refuse("--types REGISTRY is required (workcell.logtypes.write_registry writes one)");
  if (o.channel.empty()) return refuse("--channel '': give a regular expression (.* for every channel)");
  return std::nullopt;
}

struct Receiver {
  EventQueue* queue;
};

void on_message(const lcm_recv_buf_t* rbuf, const char* channel, void* user) {
  auto* r = static_cast<Receiver*>(user);
  Received m;
  m.channel = channel;
  const auto* bytes = static_cast<const uint8_t*>(rbuf->data);
  m.data.assign(bytes, bytes + rbuf->data_size);
  m.utime = rbuf->recv_utime;
  r->queue->push(std::move(m));
}

// The writer thread: the queue into the file until the queue is closed and empty, or a write fails.
void write_loop(EventQueue& queue, LogWriter& writer, std::atomic<bool>& failed) {
  std::vector<Received> batch;
  auto next_flush = std::chrono::steady_clock::now() + kFlushEvery;
  bool dirty = false;
  for (;;) {
    batch.clear();
    const bool open = queue.pop_all(batch, next_flush);
    for (const auto& m : batch) {
      if (!writer.write(m)) {
        failed = true;
        g_stop = true;
        return;
      }
      dirty = true;
    }
    const auto now = std::chrono::steady_clock::now();
    if (now >= next_flush) {
      if (dirty && !writer.flush()) {
        failed = true;
        g_stop = true;
        return;
      }
      dirty = false;
      next_flush = now + kFlushEvery;
    }
    if (!open) return;
  }
}

}  // namespace

int main(int argc, char** argv) {
  const pid_t parent = getppid();
  Options opt;
  if (auto code = parse(argc, argv, opt)) return *code;

  std::ifstream in(opt.types, std::ios::binary);
  if (!in) return refuse("cannot read the types registry " + opt.types + ": " + std::strerror(errno));
  const std::vector<uint8_t> bytes((std::istreambuf_iterator<char>(in)), std::istreambuf_iterator<char>());
  if (in.bad()) return refuse("cannot read the types registry " + opt.types + ": " + std::strerror(errno));
  Registry registry;
  try {
    registry = parse_registry(bytes);
  } catch (const RegistryError& e) {
    return refuse(opt.types + ": " + e.what());
  }
  const size_t registry_types = registry.events.size();
  Describer describer(std::move(registry));

  lcm_t* lcm = lcm_create(opt.lcm_url.c_str());
  if (lcm == nullptr) {
    std::cerr << "workcell_logger: cannot open LCM at " << opt.lcm_url << " (try tools/workcell doctor)\n";
    return 1;
  }
  EventQueue queue(static_cast<size_t>(opt.max_unwritten_mb) << 20);
  Receiver receiver{&queue};
  lcm_subscription_t* subscription = lcm_subscribe(lcm, opt.channel.c_str(), on_message, &receiver);
  if (subscription == nullptr) {
    lcm_destroy(lcm);
    return refuse("--channel '" + opt.channel + "': LCM refuses this regular expression");
  }
  lcm_subscription_set_queue_capacity(subscription, kSubscriptionQueue);

  std::unique_ptr<LogWriter> writer;
  try {
    writer = std::make_unique<LogWriter>(opt.out, describer);
  } catch (const LogFileError& e) {
    lcm_destroy(lcm);
    return refuse(e.what());
  }

  struct sigaction action {};
  action.sa_handler = on_signal;  // no SA_RESTART: the wait in lcm_handle_timeout returns
  sigemptyset(&action.sa_mask);
  sigaction(SIGINT, &action, nullptr);
  sigaction(SIGTERM, &action, nullptr);
  // The parent may have ended before prctl took effect: then getppid() already changed.
  if (opt.stop_with_parent && (prctl(PR_SET_PDEATHSIG, SIGTERM) != 0 || getppid() != parent)) g_stop = true;

  std::atomic<bool> failed{false};
  std::thread writer_thread(write_loop, std::ref(queue), std::ref(*writer), std::ref(failed));
  bool lcm_failed = false;
  while (!g_stop) {
    if (lcm_handle_timeout(lcm, 100) < 0 && !g_stop) {
      lcm_failed = true;  // not an interrupted wait: the socket is gone
      break;
    }
  }
  lcm_unsubscribe(lcm, subscription);
  queue.close();
  writer_thread.join();
  writer->close();
  lcm_destroy(lcm);

  if (failed) std::cerr << "workcell_logger: " << writer->error() << "; stopped\n";
  if (lcm_failed) std::cerr << "workcell_logger: LCM stopped receiving on " << opt.lcm_url << "; stopped\n";
  std::cerr << "workcell_logger: " << opt.out << ": " << writer->events() << " events, " << writer->bytes() << " bytes, "
            << describer.types_events() << " of " << registry_types << " types described, "
            << describer.unknown_messages() << " unknown, " << queue.dropped() << " dropped, "
            << describer.self_tests() << " LCM self-test packets left out\n";
  if (auto line = describer.unknown_report(); !line.empty()) std::cerr << "workcell_logger: " << line << "\n";
  if (auto line = describer.forged_report(); !line.empty()) std::cerr << "workcell_logger: " << line << "\n";
  if (queue.dropped() > 0)
    std::cerr << "workcell_logger: " << queue.dropped() << " messages were dropped: more than " << opt.max_unwritten_mb
              << " MB waited for the disk\n";
  return failed || lcm_failed ? 1 : 0;
}

// Handing whole objects from one thread to another without either waiting: one writer prepares
// an object off the cycle and publishes it; one reader (the cycle) takes the latest at its own
// pace. A triple buffer: three objects, one the writer's, one the reader's, one in the slot,
// exchanged by a single atomic swap of the slot's index. Neither side ever blocks, allocates or
// frees here; objects are reused, so whatever memory an object owns is resized by the writer
// (off the cycle) and only read by the reader. Latest wins: an object published twice before the
// reader takes one is overwritten, as a newer command supersedes an older one.
#pragma once

#include <atomic>
#include <cstdint>

namespace workcell::rt {

template <class T>
class RealtimeBuffer {
 public:
  // Setup only, before either side runs: f applied to each of the three objects (to size them).
  template <class F>
  void initialise(F&& f) {
    for (T& object : objects_) f(object);
  }

  // Writer side (one thread). The object to fill; it holds whatever the writer last put in it
  // or an object the reader has given back, never one the reader is using.
  T& writable() noexcept { return objects_[write_]; }
  // Makes writable() the latest object and gives the writer a free one.
  void publish() noexcept { write_ = slot_.exchange(write_ | kFresh, std::memory_order_acq_rel) & kIndex; }

  // Reader side (one thread). The latest published object if one arrived since the last take
  // (it becomes current()), else nullptr. Wait-free.
  T* take() noexcept {
    if (!(slot_.load(std::memory_order_acquire) & kFresh)) return nullptr;
    read_ = slot_.exchange(read_, std::memory_order_acq_rel) & kIndex;
    return &objects_[read_];
  }
  // The object taken last (default-constructed before the first take).
  const T& current() const noexcept { return objects_[read_]; }
  T& current() noexcept { return objects_[read_]; }

 private:
  static constexpr uint8_t kIndex = 3, kFresh = 4;
  T objects_[3];
  uint8_t write_ = 0, read_ = 1;
  std::atomic<uint8_t> slot_{2};
};

}  // namespace workcell::rt

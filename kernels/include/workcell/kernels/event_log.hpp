// The one step of an lcm-logger file's framing that costs: from one event header to the next.
//
// An lcm-logger file is a run of events, each a 28-byte big-endian header — sync word, event
// number, time, channel length, data length — then the channel name and the data. Finding where
// the events are is a chain (each header says where the next starts), so it cannot be vectorised;
// ten minutes of the cell are 2.5 million events, 1-1.5 s as a Python loop and a few ms here.
// Only the step is here: whether a header found is valid (its sync word, lengths in range) and
// what a cut or bad one means is the reader's (python/workcell/logfile.py), which checks the
// headers this returns many at a time.
#pragma once

#include <cstdint>
#include <vector>

namespace workcell::kernels {

constexpr std::int64_t kEventHeaderBytes = 28;

// Appends to `offsets` the byte offset of every header reached from `start`, stepping over each
// event by its two lengths read as unsigned (so the walk only moves forward), while at least a
// whole header is left before `size`. Returns where the walk stopped: == size after a last event
// that ends exactly at the end, < size when fewer than a header's bytes are left there, > size
// when the last header reached says its event runs past the end (a cut event; its offset is the
// last appended). `data` holds `size` bytes; start >= 0.
std::int64_t event_log_steps(const std::uint8_t* data, std::int64_t size, std::int64_t start,
                             std::vector<std::int64_t>& offsets);

}  // namespace workcell::kernels

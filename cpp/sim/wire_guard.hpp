// lcm-gen's C++ decoders size their vectors from the counts in the message
// before checking that the bytes are there, so one forged count can make the
// simulator allocate gigabytes. These walks check every count against the
// bytes that remain, before the real decode runs.
#pragma once

#include <cstdint>

namespace fgrl {

// True when every count in an encoded fgrl.episode_reset_t (hash included)
// is non-negative and fits in the buffer.
bool episode_reset_counts_fit(const void *data, int size);

} // namespace fgrl

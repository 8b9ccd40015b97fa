// lcm-gen's C++ decoders size their vectors from the counts in the message
// before checking that the bytes are there, so one forged count can make the
// simulator allocate gigabytes, and a string length of 0 makes it throw. These
// walks check every count against the
// bytes that remain, before the real decode runs.
#pragma once

#include <cstdint>
#include <string>

namespace fgrl {

// True when every count in an encoded fgrl_msgs.episode_reset_t (hash included)
// is non-negative and fits in the buffer, and every string has a length >= 1.
bool episode_reset_counts_fit(const void *data, int size);

// The same for an encoded fgrl_msgs.velocity_command_t. lcm-gen's string
// decoder also throws std::length_error on a length of 0 (it assigns length - 1
// bytes).
bool velocity_command_counts_fit(const void *data, int size);

// The same for an encoded fgrl_msgs.sim_status_t (another simulator's, heard on
// the status channel).
bool sim_status_counts_fit(const void *data, int size);

// lcm-gen's string decoder takes length - 1 bytes and never looks at the last
// one, so a string without its terminating NUL loses its last character
// ("badbotX" of length 7 becomes "badbot") and one with a NUL inside is cut
// there by every C reader. These name the first such string field ("robots[2].
// robot: ..."), or return "" when every string is well formed. Call them after
// the *_counts_fit check.
std::string episode_reset_string_problem(const void *data, int size);
std::string velocity_command_string_problem(const void *data, int size);

// The length of the authentication trailer that py/fgrl/auth.py appends to a
// message ("FGA1", session, time, MAC: 36 bytes) when the message of
// decoded_size bytes is followed by exactly one; 0 otherwise. The simulator
// without a key reads signed messages without checking them.
int auth_trailer_size(const void *data, int size, int decoded_size);

} // namespace fgrl

// lcm-gen's C++ decoders size their vectors from the counts in the message
// before checking that the bytes are there, so one forged count can make the
// simulator allocate gigabytes, and a string length of 0 makes it throw. These
// walks check every count against the
// bytes that remain, before the real decode runs.
#pragma once

#include <cstdint>
#include <optional>
#include <string>

namespace fgrl {

// Why an encoded fgrl_msgs.episode_reset_t (hash included) cannot be decoded
// as it is, naming the field: a count that is negative or does not fit the
// bytes that remain ("malformed reset: num_obstacles 268435456 does not fit
// ..."), a string that is not well formed ("malformed string in robots[2].
// robot: ...", below); "" when the reset is fit to decode.
std::string episode_reset_problem(const void *data, int size);

// The episode id of a reset whose first bytes are its fingerprint, utime and
// episode id, however malformed the rest: a rejection can then name the
// episode the client waits on. nullopt for bytes of another type, or too few.
std::optional<int64_t> episode_reset_id(const void *data, int size,
                                        int64_t fingerprint);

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
// there by every C reader. episode_reset_problem names the first such field;
// this does the same for a command's robot, "" when it is well formed. Call it
// after velocity_command_counts_fit.
std::string velocity_command_string_problem(const void *data, int size);

// The length of the authentication trailer that py/fgrl/auth.py appends to a
// message ("FGA1", session, time, MAC: 36 bytes) when the message of
// decoded_size bytes is followed by exactly one; 0 otherwise. The simulator
// without a key reads signed messages without checking them.
int auth_trailer_size(const void *data, int size, int decoded_size);

} // namespace fgrl

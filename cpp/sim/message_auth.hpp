// The authentication trailer of docs/multi-host.md, in C++: the same bytes,
// the same MAC, the same window and replay rule as py/fgrl/transport/auth.py,
// so that a keyed simulator drops what every other keyed receiver drops. No
// LCM in here: the node hands it bytes and a channel name.
#pragma once

#include <cstdint>
#include <map>
#include <string>
#include <utility>
#include <vector>

namespace fgrl {

// Why a message was refused, as the status counts and the warnings name it.
enum class Refusal {
  kNone = 0,
  kUnauthenticated, // no trailer: the sender has no key
  kBadMac,          // a trailer whose MAC does not verify: another key, or
                    // altered bytes
  kStale,           // signed more than the window away from this clock
  kReplayed,        // not newer than the last accepted of its session
};

// "unauthenticated", "bad mac", "stale", "replayed" (the Python side's words).
const char *refusal_name(Refusal why);

// Refused messages since start, by why.
struct RefusalCounts {
  int64_t unauthenticated = 0;
  int64_t bad_mac = 0;
  int64_t stale = 0;
  int64_t replayed = 0;
};

class MessageAuth {
public:
  static constexpr int kTrailerBytes = 4 + 8 + 8 + 16;
  static constexpr int64_t kWindowUs = 5'000'000;

  explicit MessageAuth(std::string key);

  // message | "FGA1" | session | time (big-endian, [us]) | MAC[:16]; times
  // strictly increase within this process.
  std::vector<uint8_t> sign(const std::string &channel, const uint8_t *data,
                            int size, int64_t now_us);

  // kNone and *message_size (size without the trailer) for a message to
  // accept; otherwise why it must be dropped (counted in refused()).
  Refusal verify(const std::string &channel, const uint8_t *data, int size,
                 int64_t now_us, int *message_size);

  const RefusalCounts &refused() const { return refused_; }

private:
  std::vector<uint8_t> mac(const std::string &channel, const uint8_t *message,
                           int size, const uint8_t *session,
                           const uint8_t *utime) const;
  Refusal count(Refusal why);

  std::string key_;
  uint8_t session_[8];
  int64_t last_us_ = 0;
  // (session, channel) -> the newest time accepted [us]
  std::map<std::pair<std::string, std::string>, int64_t> newest_;
  RefusalCounts refused_;
};

// The key in a key file: its bytes exactly as they are, at least 16 of them.
// false and *why when the file cannot serve as one.
bool read_key_file(const std::string &path, std::string *key, std::string *why);

} // namespace fgrl

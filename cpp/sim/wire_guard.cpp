#include "wire_guard.hpp"

#include <cstddef>
#include <cstring>
#include <optional>

namespace fgrl {
namespace {

class Cursor {
public:
  Cursor(const void *data, int size)
      : p_(static_cast<const uint8_t *>(data)), left_(size) {}
  bool skip(int64_t n) {
    if (n < 0 || n > left_)
      return false;
    p_ += n;
    left_ -= n;
    return true;
  }
  int64_t left() const { return left_; }
  bool read_i64(int64_t *out) {
    if (left_ < 8)
      return false;
    uint64_t u = 0;
    for (int k = 0; k < 8; ++k)
      u = (u << 8) | p_[k];
    *out = static_cast<int64_t>(u);
    return skip(8);
  }
  bool read_i32(int32_t *out) {
    if (left_ < 4)
      return false;
    *out =
        static_cast<int32_t>((uint32_t(p_[0]) << 24) | (uint32_t(p_[1]) << 16) |
                             (uint32_t(p_[2]) << 8) | uint32_t(p_[3]));
    return skip(4);
  }
  // The string of len bytes at the cursor: "" when it ends in its one NUL.
  std::string string_problem(int32_t len) const {
    if (len == 0)
      return "its length is 0, but an LCM string's length counts its "
             "terminating NUL (an empty name is 1)";
    if (len < 1 || len > left_)
      return "its length " + std::to_string(len) + " does not fit the message";
    if (p_[len - 1] != 0)
      return "its " + std::to_string(len) +
             " bytes do not end in the terminating NUL";
    if (std::memchr(p_, 0, size_t(len - 1)) != nullptr)
      return "it holds a NUL before its end";
    return "";
  }

private:
  const uint8_t *p_;
  int64_t left_;
};

} // namespace

std::string episode_reset_problem(const void *data, int size) {
  Cursor c(data, size);
  const std::string cut = "malformed reset: the message is cut short";
  // hash, utime, episode_id, seed, four arena doubles
  int32_t obstacles = 0;
  if (!c.skip(8 + 8 + 8 + 8 + 4 * 8) || !c.read_i32(&obstacles))
    return cut;
  if (obstacles < 0 || int64_t(obstacles) * (1 + 8 + 4) > c.left())
    return "malformed reset: num_obstacles " + std::to_string(obstacles) +
           " does not fit the message's " + std::to_string(c.left()) +
           " remaining bytes";
  for (int32_t i = 0; i < obstacles; ++i) {
    int32_t vertices = 0;
    if (!c.skip(1 + 8) || !c.read_i32(&vertices))
      return cut;
    if (vertices < 0 || !c.skip(int64_t(vertices) * 16))
      return "malformed reset: obstacles[" + std::to_string(i) +
             "].num_vertices " + std::to_string(vertices) +
             " does not fit the message";
  }
  int32_t robots = 0;
  if (!c.read_i32(&robots))
    return cut;
  if (robots < 0 || int64_t(robots) * (4 + 5 * 8) > c.left())
    return "malformed reset: num_robots " + std::to_string(robots) +
           " does not fit the message's " + std::to_string(c.left()) +
           " remaining bytes";
  for (int32_t i = 0; i < robots; ++i) {
    int32_t len = 0;
    if (!c.read_i32(&len))
      return cut;
    // Refused, not cut: a name that lost its last byte would be another robot.
    if (auto why = c.string_problem(len); !why.empty())
      return "malformed string in robots[" + std::to_string(i) +
             "].robot: " + why;
    if (!c.skip(len) || !c.skip(5 * 8))
      return cut;
  }
  return "";
}

std::optional<int64_t> episode_reset_id(const void *data, int size,
                                        int64_t fingerprint) {
  Cursor c(data, size);
  int64_t hash = 0, utime = 0, id = 0;
  if (!c.read_i64(&hash) || hash != fingerprint || !c.read_i64(&utime) ||
      !c.read_i64(&id))
    return std::nullopt;
  return id;
}

bool velocity_command_counts_fit(const void *data, int size) {
  Cursor c(data, size);
  int32_t robot_len = 0;
  // hash, utime, the robot's name, answers_seq, hold_steps, v, w
  return c.skip(8 + 8) && c.read_i32(&robot_len) && robot_len >= 1 &&
         c.skip(robot_len) && c.skip(8 + 4 + 2 * 8);
}

bool sim_status_counts_fit(const void *data, int size) {
  Cursor c(data, size);
  auto strings = [&c](int32_t n) {
    for (int32_t i = 0; i < n; ++i) {
      int32_t len = 0;
      if (!c.read_i32(&len) || len < 1 || !c.skip(len))
        return false;
    }
    return true;
  };
  int32_t robots = 0, served = 0;
  // hash, utime, kind, episode_id; robots; reason and clock; num_worlds and
  // ten counters; instance; served; started_utime and four refusal counters
  return c.skip(8 + 8 + 1 + 8) && c.read_i32(&robots) && robots >= 0 &&
         strings(robots) && strings(2) && c.skip(4 + 10 * 8 + 8) &&
         c.read_i32(&served) && served >= 0 && strings(served) && c.skip(5 * 8);
}

std::string velocity_command_string_problem(const void *data, int size) {
  Cursor c(data, size);
  int32_t len = 0;
  if (!c.skip(8 + 8) || !c.read_i32(&len))
    return "the message is cut short";
  if (auto why = c.string_problem(len); !why.empty())
    return "robot: " + why;
  return "";
}

int auth_trailer_size(const void *data, int size, int decoded_size) {
  constexpr int kTrailer = 4 + 8 + 8 + 16;
  if (decoded_size < 0 || size - decoded_size != kTrailer)
    return 0;
  const auto *bytes = static_cast<const uint8_t *>(data) + decoded_size;
  return std::memcmp(bytes, "FGA1", 4) == 0 ? kTrailer : 0;
}

} // namespace fgrl

#include "wire_guard.hpp"

#include <cstddef>
#include <cstring>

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
    if (len < 1 || len > left_)
      return "its length does not fit the message";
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

bool episode_reset_counts_fit(const void *data, int size) {
  Cursor c(data, size);
  // hash, utime, episode_id, seed, four arena doubles
  if (!c.skip(8 + 8 + 8 + 8 + 4 * 8))
    return false;
  int32_t obstacles = 0;
  if (!c.read_i32(&obstacles) || obstacles < 0)
    return false;
  for (int32_t i = 0; i < obstacles; ++i) {
    int32_t vertices = 0;
    if (!c.skip(1 + 8) || !c.read_i32(&vertices) || vertices < 0)
      return false;
    if (!c.skip(int64_t(vertices) * 16))
      return false;
  }
  int32_t robots = 0;
  if (!c.read_i32(&robots) || robots < 0)
    return false;
  for (int32_t i = 0; i < robots; ++i) {
    // A string's length counts its terminating zero: 0 would make the decoder
    // assign (size_t)-1 bytes and throw.
    int32_t name_len = 0;
    if (!c.read_i32(&name_len) || name_len < 1 || !c.skip(name_len) ||
        !c.skip(5 * 8))
      return false;
  }
  return true;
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
         c.read_i32(&served) && served >= 0 && strings(served) &&
         c.skip(5 * 8);
}

std::string episode_reset_string_problem(const void *data, int size) {
  Cursor c(data, size);
  int32_t obstacles = 0;
  if (!c.skip(8 + 8 + 8 + 8 + 4 * 8) || !c.read_i32(&obstacles))
    return "the message is cut short";
  for (int32_t i = 0; i < obstacles; ++i) {
    int32_t vertices = 0;
    if (!c.skip(1 + 8) || !c.read_i32(&vertices) ||
        !c.skip(int64_t(vertices) * 16))
      return "the message is cut short";
  }
  int32_t robots = 0;
  if (!c.read_i32(&robots))
    return "the message is cut short";
  for (int32_t i = 0; i < robots; ++i) {
    int32_t len = 0;
    if (!c.read_i32(&len))
      return "the message is cut short";
    if (auto why = c.string_problem(len); !why.empty())
      return "robots[" + std::to_string(i) + "].robot: " + why;
    if (!c.skip(len) || !c.skip(5 * 8))
      return "the message is cut short";
  }
  return "";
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

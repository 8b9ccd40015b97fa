// Forged counts in a reset must be caught before lcm-gen's decoder allocates.
#include <gtest/gtest.h>

#include <cstring>
#include <vector>

#include "fgrl_msgs/episode_reset_t.hpp"
#include "fgrl_msgs/velocity_command_t.hpp"
#include "wire_guard.hpp"

namespace {

std::vector<uint8_t> encoded_reset() {
  fgrl_msgs::episode_reset_t m{};
  m.arena_max_x = m.arena_max_y = 10;
  fgrl_msgs::obstacle_t o{};
  o.kind = fgrl_msgs::obstacle_t::CIRCLE;
  o.radius = 0.5;
  o.num_vertices = 1;
  o.x = {3};
  o.y = {3};
  m.obstacles = {o, o};
  m.num_obstacles = 2;
  fgrl_msgs::robot_start_t r{};
  r.robot = "r0";
  m.robots = {r};
  m.num_robots = 1;
  std::vector<uint8_t> buf(m.getEncodedSize());
  m.encode(buf.data(), 0, static_cast<int>(buf.size()));
  return buf;
}

void put_i32(std::vector<uint8_t> &b, size_t at, int32_t v) {
  const uint32_t u = static_cast<uint32_t>(v);
  b[at] = u >> 24;
  b[at + 1] = u >> 16;
  b[at + 2] = u >> 8;
  b[at + 3] = u;
}

} // namespace

TEST(WireGuard, AcceptsAValidReset) {
  const auto b = encoded_reset();
  EXPECT_EQ(fgrl::episode_reset_problem(b.data(), static_cast<int>(b.size())),
            "");
}

TEST(WireGuard, RefusesForgedCountsAndTruncation) {
  const size_t num_obstacles_at = 8 + 8 + 8 + 8 + 32;
  for (int32_t forged : {-1, 3, 1 << 28, INT32_MAX}) {
    auto b = encoded_reset();
    put_i32(b, num_obstacles_at, forged);
    EXPECT_NE(fgrl::episode_reset_problem(b.data(), static_cast<int>(b.size())),
              "")
        << forged;
  }
  auto b = encoded_reset();
  put_i32(b, num_obstacles_at + 4 + 1 + 8,
          1 << 27); // the first obstacle's vertex count
  EXPECT_NE(fgrl::episode_reset_problem(b.data(), static_cast<int>(b.size())),
            "");
  const auto whole = encoded_reset();
  for (size_t cut = 0; cut < whole.size(); ++cut)
    EXPECT_NE(fgrl::episode_reset_problem(whole.data(), static_cast<int>(cut)),
              "")
        << cut;
}

namespace {

std::vector<uint8_t> encoded_command() {
  fgrl_msgs::velocity_command_t m{};
  m.robot = "r0";
  m.v = 0.5;
  std::vector<uint8_t> buf(m.getEncodedSize());
  m.encode(buf.data(), 0, static_cast<int>(buf.size()));
  return buf;
}

} // namespace

TEST(WireGuard, AZeroStringLengthIsRefusedNotThrown) {
  // lcm-gen's decoder assigns (length - 1) bytes: a length of 0 threw
  // std::length_error and killed the simulator (found by tests/test_fuzz.py).
  auto cmd = encoded_command();
  EXPECT_TRUE(fgrl::velocity_command_counts_fit(cmd.data(),
                                                static_cast<int>(cmd.size())));
  for (int32_t forged : {0, -1, 1 << 20}) {
    auto b = cmd;
    put_i32(b, 8 + 8, forged);
    EXPECT_FALSE(
        fgrl::velocity_command_counts_fit(b.data(), static_cast<int>(b.size())))
        << forged;
  }
  for (size_t cut = 0; cut < cmd.size(); ++cut)
    EXPECT_FALSE(
        fgrl::velocity_command_counts_fit(cmd.data(), static_cast<int>(cut)))
        << cut;
  auto reset = encoded_reset();
  const size_t name_at = reset.size() - (4 + 3 + 5 * 8); // the robot's name
  put_i32(reset, name_at, 0);
  EXPECT_NE(
      fgrl::episode_reset_problem(reset.data(), static_cast<int>(reset.size())),
      "");
}

TEST(WireGuard, FindsExactlyOneAuthenticationTrailer) {
  auto b = encoded_reset();
  const int n = static_cast<int>(b.size());
  EXPECT_EQ(fgrl::auth_trailer_size(b.data(), n, n), 0);
  const char trailer[] = "FGA1sessiontime....mac.of.16.byt";
  std::vector<uint8_t> signed_msg(b);
  signed_msg.insert(signed_msg.end(), trailer, trailer + 4);
  signed_msg.resize(b.size() + 36, 7);
  const int m = static_cast<int>(signed_msg.size());
  EXPECT_EQ(fgrl::auth_trailer_size(signed_msg.data(), m, n), 36);
  signed_msg[n] = 'X'; // not the magic
  EXPECT_EQ(fgrl::auth_trailer_size(signed_msg.data(), m, n), 0);
  signed_msg[n] = 'F';
  signed_msg.push_back(0); // one byte too many
  EXPECT_EQ(fgrl::auth_trailer_size(signed_msg.data(), m + 1, n), 0);
}

TEST(WireGuard, NamesAStringWithoutItsNulOrWithOneInside) {
  const auto reset = encoded_reset();
  const int n = static_cast<int>(reset.size());
  EXPECT_EQ(fgrl::episode_reset_problem(reset.data(), n), "");
  // The robot's name "r0": length 3 with its NUL. Its last byte forged: "r0X".
  const size_t name_at = reset.size() - (4 + 3 + 5 * 8);
  auto no_nul = reset;
  no_nul[name_at + 4 + 2] = 'X';
  EXPECT_EQ(fgrl::episode_reset_problem(no_nul.data(), n),
            "malformed string in robots[0].robot: its 3 bytes do not end in "
            "the terminating NUL");
  auto inside = reset;
  inside[name_at + 4 + 1] = 0; // "r\0" + NUL
  EXPECT_EQ(fgrl::episode_reset_problem(inside.data(), n),
            "malformed string in robots[0].robot: it holds a NUL before its "
            "end");

  const auto cmd = encoded_command();
  const int m = static_cast<int>(cmd.size());
  EXPECT_EQ(fgrl::velocity_command_string_problem(cmd.data(), m), "");
  auto bad = cmd;
  bad[8 + 8 + 4 + 2] = 'X';
  EXPECT_EQ(fgrl::velocity_command_string_problem(bad.data(), m),
            "robot: its 3 bytes do not end in the terminating NUL");
}

TEST(WireGuard, NamesTheFieldOfAnImpossibleCountAndKeepsTheEpisodeId) {
  // A rejection names the episode its client waits on (docs/simulator.md).
  auto b = encoded_reset();
  const int n = static_cast<int>(b.size());
  const int64_t hash = fgrl_msgs::episode_reset_t::getHash();
  EXPECT_EQ(fgrl::episode_reset_id(b.data(), n, hash), 0);
  put_i32(b, 8 + 8 + 8 + 8 + 32, 1 << 28);
  EXPECT_EQ(
      fgrl::episode_reset_problem(b.data(), n)
          .rfind("malformed reset: num_obstacles 268435456 does not fit", 0),
      0u)
      << fgrl::episode_reset_problem(b.data(), n);
  EXPECT_EQ(fgrl::episode_reset_id(b.data(), n, hash), 0); // still readable
  EXPECT_EQ(fgrl::episode_reset_id(b.data(), n, hash + 1), std::nullopt);
  EXPECT_EQ(fgrl::episode_reset_id(b.data(), 23, hash), std::nullopt);
  auto unnamed = encoded_reset();
  put_i32(unnamed, unnamed.size() - (4 + 3 + 5 * 8), 0); // a name of length 0
  EXPECT_EQ(
      fgrl::episode_reset_problem(unnamed.data(), n)
          .rfind("malformed string in robots[0].robot: its length is 0", 0),
      0u);
}

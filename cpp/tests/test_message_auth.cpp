#include <gtest/gtest.h>

#include <cstdio>
#include <string>
#include <vector>

#include "message_auth.hpp"

namespace fgrl {
namespace {

constexpr int64_t kNow = 1'700'000'000'000'000; // [us]
const std::string kKey = "0123456789abcdef\n";  // a key's bytes as they are
const std::string kChannel = "fgrl/agent0/CMD";

std::vector<uint8_t> message() {
  std::vector<uint8_t> m(10);
  for (int i = 0; i < 10; ++i)
    m[i] = static_cast<uint8_t>(i);
  return m;
}

// A trailer built as the docs describe it, with a MAC computed by Python's
// hmac (HMAC-SHA256(key, "FGA1" | channel | message | session | time)[:16]
// with the trailer's 8-byte id 01..08 and time kNow): what an outside
// implementation sends.
std::vector<uint8_t> outside_signed() {
  std::vector<uint8_t> m = message();
  const uint8_t trailer[] = {
      'F',  'G',  'A',  '1',  1,    2,    3,    4,    5,    6,    7,    8,
      0x00, 0x06, 0x0a, 0x24, 0x18, 0x1e, 0x40, 0x00, 0xf2, 0x86, 0xc2, 0x55,
      0x0b, 0x49, 0x78, 0x80, 0xa3, 0x2d, 0x4f, 0x4b, 0xf4, 0xc6, 0x0b, 0x8c};
  m.insert(m.end(), trailer, trailer + sizeof trailer);
  return m;
}

TEST(MessageAuth, AcceptsTheTrailerAnOutsideImplementationSigns) {
  MessageAuth auth(kKey);
  const auto signed_bytes = outside_signed();
  int size = -1;
  EXPECT_EQ(auth.verify(kChannel, signed_bytes.data(),
                        static_cast<int>(signed_bytes.size()), kNow, &size),
            Refusal::kNone);
  EXPECT_EQ(size, 10);
}

TEST(MessageAuth, ItsOwnSignatureVerifiesAndAKeylessOneDoesNot) {
  MessageAuth signer(kKey), receiver(kKey), stranger("another key, 16+ bytes");
  const auto m = message();
  const auto s = signer.sign(kChannel, m.data(), 10, kNow);
  ASSERT_EQ(s.size(), 10u + MessageAuth::kTrailerBytes);
  int size = 0;
  EXPECT_EQ(receiver.verify(kChannel, s.data(), int(s.size()), kNow, &size),
            Refusal::kNone);
  EXPECT_EQ(stranger.verify(kChannel, s.data(), int(s.size()), kNow, &size),
            Refusal::kBadMac);
  EXPECT_EQ(receiver.verify(kChannel, m.data(), 10, kNow, &size),
            Refusal::kUnauthenticated);
  EXPECT_EQ(receiver.refused().unauthenticated, 1);
  EXPECT_EQ(stranger.refused().bad_mac, 1);
}

TEST(MessageAuth, RefusesAlteredOtherChannelStaleAndReplayed) {
  MessageAuth signer(kKey), receiver(kKey);
  const auto m = message();
  auto s = signer.sign(kChannel, m.data(), 10, kNow);
  int size = 0;
  // the same bytes on another channel: a command for another robot
  EXPECT_EQ(
      receiver.verify("fgrl/agent1/CMD", s.data(), int(s.size()), kNow, &size),
      Refusal::kBadMac);
  EXPECT_EQ(receiver.verify(kChannel, s.data(), int(s.size()),
                            kNow + MessageAuth::kWindowUs + 1, &size),
            Refusal::kStale);
  EXPECT_EQ(receiver.verify(kChannel, s.data(), int(s.size()), kNow, &size),
            Refusal::kNone);
  EXPECT_EQ(receiver.verify(kChannel, s.data(), int(s.size()), kNow, &size),
            Refusal::kReplayed);
  s[3] ^= 1; // one bit of the message
  EXPECT_EQ(receiver.verify(kChannel, s.data(), int(s.size()), kNow, &size),
            Refusal::kBadMac);
  const RefusalCounts &n = receiver.refused();
  EXPECT_EQ(n.bad_mac, 2);
  EXPECT_EQ(n.stale, 1);
  EXPECT_EQ(n.replayed, 1);
}

TEST(MessageAuth, SignsWithStrictlyIncreasingTimes) {
  MessageAuth signer(kKey), receiver(kKey);
  const auto m = message();
  const auto a = signer.sign(kChannel, m.data(), 10, kNow);
  const auto b = signer.sign(kChannel, m.data(), 10, kNow); // the same clock
  int size = 0;
  EXPECT_EQ(receiver.verify(kChannel, a.data(), int(a.size()), kNow, &size),
            Refusal::kNone);
  EXPECT_EQ(receiver.verify(kChannel, b.data(), int(b.size()), kNow, &size),
            Refusal::kNone);
}

TEST(MessageAuth, AKeyFileIsItsBytesAsTheyAre) {
  const std::string path = testing::TempDir() + "/fgrl-test.key";
  std::string key, why;
  FILE *f = std::fopen(path.c_str(), "wb");
  std::fputs(" sixteen bytes..\n", f); // whitespace at both ends is key
  std::fclose(f);
  ASSERT_TRUE(read_key_file(path, &key, &why)) << why;
  EXPECT_EQ(key, " sixteen bytes..\n");
  f = std::fopen(path.c_str(), "wb");
  std::fputs("too short", f);
  std::fclose(f);
  EXPECT_FALSE(read_key_file(path, &key, &why));
  EXPECT_NE(why.find("9 bytes"), std::string::npos) << why;
  EXPECT_FALSE(read_key_file(path + ".missing", &key, &why));
  std::remove(path.c_str());
}

} // namespace
} // namespace fgrl

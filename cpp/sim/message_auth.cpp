#include "message_auth.hpp"

#include <cerrno>
#include <cstdlib>
#include <cstring>
#include <fstream>
#include <iterator>
#include <random>

#include <openssl/crypto.h>
#include <openssl/evp.h>
#include <openssl/hmac.h>

namespace fgrl {
namespace {

constexpr uint8_t kMagic[4] = {'F', 'G', 'A', '1'};
constexpr int kMacBytes = 16;

void put_be64(int64_t v, uint8_t *out) {
  const uint64_t u = static_cast<uint64_t>(v);
  for (int i = 0; i < 8; ++i)
    out[i] = static_cast<uint8_t>(u >> (56 - 8 * i));
}

int64_t get_be64(const uint8_t *in) {
  uint64_t u = 0;
  for (int i = 0; i < 8; ++i)
    u = (u << 8) | in[i];
  return static_cast<int64_t>(u);
}

} // namespace

const char *refusal_name(Refusal why) {
  switch (why) {
  case Refusal::kUnauthenticated:
    return "unauthenticated";
  case Refusal::kBadMac:
    return "bad mac";
  case Refusal::kStale:
    return "stale";
  case Refusal::kReplayed:
    return "replayed";
  default:
    return "accepted";
  }
}

MessageAuth::MessageAuth(std::string key) : key_(std::move(key)) {
  std::random_device entropy;
  for (auto &b : session_)
    b = static_cast<uint8_t>(entropy());
}

std::vector<uint8_t> MessageAuth::mac(const std::string &channel,
                                      const uint8_t *message, int size,
                                      const uint8_t *session,
                                      const uint8_t *utime) const {
  // HMAC-SHA256(key, "FGA1" | channel | message | session | time)[:16]
  std::vector<uint8_t> input;
  input.reserve(4 + channel.size() + static_cast<size_t>(size) + 16);
  input.insert(input.end(), kMagic, kMagic + 4);
  input.insert(input.end(), channel.begin(), channel.end());
  input.insert(input.end(), message, message + size);
  input.insert(input.end(), session, session + 8);
  input.insert(input.end(), utime, utime + 8);
  uint8_t digest[EVP_MAX_MD_SIZE];
  unsigned int length = 0;
  HMAC(EVP_sha256(), key_.data(), static_cast<int>(key_.size()), input.data(),
       input.size(), digest, &length);
  return std::vector<uint8_t>(digest, digest + kMacBytes);
}

std::vector<uint8_t> MessageAuth::sign(const std::string &channel,
                                       const uint8_t *data, int size,
                                       int64_t now_us) {
  last_us_ = std::max(now_us, last_us_ + 1);
  uint8_t utime[8];
  put_be64(last_us_, utime);
  std::vector<uint8_t> out(data, data + size);
  out.insert(out.end(), kMagic, kMagic + 4);
  out.insert(out.end(), session_, session_ + 8);
  out.insert(out.end(), utime, utime + 8);
  const auto m = mac(channel, data, size, session_, utime);
  out.insert(out.end(), m.begin(), m.end());
  return out;
}

Refusal MessageAuth::count(Refusal why) {
  switch (why) {
  case Refusal::kUnauthenticated:
    ++refused_.unauthenticated;
    break;
  case Refusal::kBadMac:
    ++refused_.bad_mac;
    break;
  case Refusal::kStale:
    ++refused_.stale;
    break;
  case Refusal::kReplayed:
    ++refused_.replayed;
    break;
  default:
    break;
  }
  return why;
}

Refusal MessageAuth::verify(const std::string &channel, const uint8_t *data,
                            int size, int64_t now_us, int *message_size) {
  if (size < kTrailerBytes)
    return count(Refusal::kUnauthenticated);
  const uint8_t *trailer = data + size - kTrailerBytes;
  if (std::memcmp(trailer, kMagic, 4) != 0)
    return count(Refusal::kUnauthenticated);
  const int length = size - kTrailerBytes;
  const uint8_t *session = trailer + 4, *utime = trailer + 12;
  const auto expected = mac(channel, data, length, session, utime);
  if (CRYPTO_memcmp(expected.data(), trailer + 20, kMacBytes) != 0)
    return count(Refusal::kBadMac);
  const int64_t sent = get_be64(utime);
  if (std::llabs(now_us - sent) > kWindowUs)
    return count(Refusal::kStale);
  auto id = std::make_pair(
      std::string(reinterpret_cast<const char *>(session), 8), channel);
  auto it = newest_.find(id);
  if (it != newest_.end() && sent <= it->second)
    return count(Refusal::kReplayed);
  if (newest_.size() > 4096) { // entries older than the window cannot pass
    for (auto e = newest_.begin(); e != newest_.end();)
      e = e->second < now_us - kWindowUs ? newest_.erase(e) : std::next(e);
  }
  newest_[id] = sent;
  *message_size = length;
  return Refusal::kNone;
}

bool read_key_file(const std::string &path, std::string *key,
                   std::string *why) {
  std::ifstream in(path, std::ios::binary);
  if (!in) {
    *why = "cannot read the key file " + path + ": " + std::strerror(errno);
    return false;
  }
  key->assign(std::istreambuf_iterator<char>(in),
              std::istreambuf_iterator<char>());
  if (key->size() < 16) {
    *why = "the key file " + path + " holds " + std::to_string(key->size()) +
           " bytes; a key needs at least 16";
    return false;
  }
  return true;
}

} // namespace fgrl

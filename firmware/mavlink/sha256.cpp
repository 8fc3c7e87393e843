// mavlink: SHA-256 as FIPS 180-4 §6.2 describes it, for MAVLink v2 signatures. Streaming, one
// 64-byte block buffer, no tables beyond the 64 round constants.
#include <algorithm>

#include "firmware/mavlink/mavlink.hpp"

namespace canopy::mavlink {
namespace {

constexpr std::size_t kBlockLen = 64;
constexpr std::size_t kLengthFieldLen = 8;   // message length in bits, big-endian, ends the padding
constexpr uint8_t kPadFirstByte = 0x80;

// FIPS 180-4 §4.2.2: first 32 bits of the fractional parts of the cube roots of the first 64 primes.
constexpr uint32_t kRound[64] = {
    0x428a2f98, 0x71374491, 0xb5c0fbcf, 0xe9b5dba5, 0x3956c25b, 0x59f111f1, 0x923f82a4, 0xab1c5ed5,
    0xd807aa98, 0x12835b01, 0x243185be, 0x550c7dc3, 0x72be5d74, 0x80deb1fe, 0x9bdc06a7, 0xc19bf174,
    0xe49b69c1, 0xefbe4786, 0x0fc19dc6, 0x240ca1cc, 0x2de92c6f, 0x4a7484aa, 0x5cb0a9dc, 0x76f988da,
    0x983e5152, 0xa831c66d, 0xb00327c8, 0xbf597fc7, 0xc6e00bf3, 0xd5a79147, 0x06ca6351, 0x14292967,
    0x27b70a85, 0x2e1b2138, 0x4d2c6dfc, 0x53380d13, 0x650a7354, 0x766a0abb, 0x81c2c92e, 0x92722c85,
    0xa2bfe8a1, 0xa81a664b, 0xc24b8b70, 0xc76c51a3, 0xd192e819, 0xd6990624, 0xf40e3585, 0x106aa070,
    0x19a4c116, 0x1e376c08, 0x2748774c, 0x34b0bcb5, 0x391c0cb3, 0x4ed8aa4a, 0x5b9cca4f, 0x682e6ff3,
    0x748f82ee, 0x78a5636f, 0x84c87814, 0x8cc70208, 0x90befffa, 0xa4506ceb, 0xbef9a3f7, 0xc67178f2,
};
// §5.3.3: first 32 bits of the fractional parts of the square roots of the first 8 primes.
constexpr std::array<uint32_t, 8> kInitial = {0x6a09e667, 0xbb67ae85, 0x3c6ef372, 0xa54ff53a,
                                              0x510e527f, 0x9b05688c, 0x1f83d9ab, 0x5be0cd19};

constexpr uint32_t rotr(uint32_t x, int n) { return (x >> n) | (x << (32 - n)); }

}  // namespace

Sha256::Sha256() { reset(); }

void Sha256::reset() {
  h_ = kInitial;
  buf_len_ = 0;
  total_len_ = 0;
}

void Sha256::block(const uint8_t* p) {
  uint32_t w[64];
  for (std::size_t t = 0; t < 16; ++t) {
    w[t] = (static_cast<uint32_t>(p[4 * t]) << 24) | (static_cast<uint32_t>(p[4 * t + 1]) << 16) |
           (static_cast<uint32_t>(p[4 * t + 2]) << 8) | static_cast<uint32_t>(p[4 * t + 3]);
  }
  for (std::size_t t = 16; t < 64; ++t) {
    const uint32_t s0 = rotr(w[t - 15], 7) ^ rotr(w[t - 15], 18) ^ (w[t - 15] >> 3);
    const uint32_t s1 = rotr(w[t - 2], 17) ^ rotr(w[t - 2], 19) ^ (w[t - 2] >> 10);
    w[t] = w[t - 16] + s0 + w[t - 7] + s1;
  }
  uint32_t a = h_[0], b = h_[1], c = h_[2], d = h_[3], e = h_[4], f = h_[5], g = h_[6], h = h_[7];
  for (std::size_t t = 0; t < 64; ++t) {
    const uint32_t t1 = h + (rotr(e, 6) ^ rotr(e, 11) ^ rotr(e, 25)) + ((e & f) ^ (~e & g)) + kRound[t] + w[t];
    const uint32_t t2 = (rotr(a, 2) ^ rotr(a, 13) ^ rotr(a, 22)) + ((a & b) ^ (a & c) ^ (b & c));
    h = g;
    g = f;
    f = e;
    e = d + t1;
    d = c;
    c = b;
    b = a;
    a = t1 + t2;
  }
  h_[0] += a; h_[1] += b; h_[2] += c; h_[3] += d;
  h_[4] += e; h_[5] += f; h_[6] += g; h_[7] += h;
}

void Sha256::update(std::span<const uint8_t> bytes) {
  total_len_ += bytes.size();
  std::size_t i = 0;
  while (i < bytes.size()) {
    const std::size_t n = std::min(kBlockLen - buf_len_, bytes.size() - i);
    std::copy_n(bytes.begin() + static_cast<std::ptrdiff_t>(i), n, buf_.begin() + static_cast<std::ptrdiff_t>(buf_len_));
    buf_len_ += n;
    i += n;
    if (buf_len_ == kBlockLen) {
      block(buf_.data());
      buf_len_ = 0;
    }
  }
}

std::array<uint8_t, Sha256::kDigestLen> Sha256::finish() {
  const uint64_t bits = total_len_ * 8;
  buf_[buf_len_++] = kPadFirstByte;
  if (buf_len_ > kBlockLen - kLengthFieldLen) {
    std::fill(buf_.begin() + static_cast<std::ptrdiff_t>(buf_len_), buf_.end(), uint8_t{0});
    block(buf_.data());
    buf_len_ = 0;
  }
  std::fill(buf_.begin() + static_cast<std::ptrdiff_t>(buf_len_), buf_.end() - kLengthFieldLen, uint8_t{0});
  for (std::size_t i = 0; i < kLengthFieldLen; ++i) {
    buf_[kBlockLen - 1 - i] = static_cast<uint8_t>((bits >> (8 * i)) & 0xFFu);
  }
  block(buf_.data());
  std::array<uint8_t, kDigestLen> out{};
  for (std::size_t i = 0; i < h_.size(); ++i) {
    for (std::size_t k = 0; k < 4; ++k) out[4 * i + k] = static_cast<uint8_t>((h_[i] >> (24 - 8 * k)) & 0xFFu);
  }
  return out;
}

std::array<uint8_t, kSignatureBytes> signature_of(std::span<const uint8_t, kSecretKeyLen> key,
                                                  std::span<const uint8_t> frame) {
  Sha256 sha;
  sha.update(key);
  sha.update(frame);
  const auto digest = sha.finish();
  std::array<uint8_t, kSignatureBytes> sig{};
  std::copy_n(digest.begin(), kSignatureBytes, sig.begin());
  return sig;
}

}  // namespace canopy::mavlink

// frame_link: the sender's frames through the board-side receiver, and every kind of bad
// frame refused and counted by its reason.
#include <gtest/gtest.h>

#include <algorithm>
#include <cstdint>
#include <new>
#include <vector>

#include "drivers/frame_link/frame_link.hpp"
#include "nn/model/model.hpp"

namespace canopy::frame_link {
namespace {

static_assert(kMaxWidth == nn::kPresetF405.input_w && kMaxHeight == nn::kPresetF405.input_h,
              "the frame buffers hold the f405 network's input");
static_assert(kBytesPerPixel == nn::kInputChannels);

constexpr uint64_t kMs = 1000;

std::vector<uint8_t> image(uint32_t seed, uint16_t w = kMaxWidth, uint16_t h = kMaxHeight) {
  std::vector<uint8_t> px(payload_bytes(w, h));
  uint32_t x = seed * 2654435761u + 1;
  for (uint8_t& p : px) {
    x ^= x << 13;
    x ^= x >> 17;
    x ^= x << 5;
    p = static_cast<uint8_t>(x);
  }
  return px;
}

std::vector<uint8_t> frame(uint32_t seq, uint64_t capture_us, const std::vector<uint8_t>& px,
                           uint16_t w = kMaxWidth, uint16_t h = kMaxHeight) {
  std::vector<uint8_t> out(frame_bytes(w, h));
  const auto n = encode({seq, capture_us, w, h}, px, out);
  EXPECT_TRUE(n.has_value());
  return out;
}

void put32(std::vector<uint8_t>& f, std::size_t at, uint32_t v) {
  for (int i = 0; i < 4; ++i) f[at + i] = static_cast<uint8_t>(v >> (8 * i));
}
// Rewrites the CRC so only the field under test is wrong.
void reseal(std::vector<uint8_t>& f) {
  uint32_t crc = crc32_update(kCrcInit, std::span<const uint8_t>(f.data(), offset::kCrc));
  crc = crc32_update(crc, std::span<const uint8_t>(f).subspan(kHeaderBytes)) ^ kCrcXorOut;
  put32(f, offset::kCrc, crc);
}

Receiver& fresh(Receiver& r, Config c = {}) {
  EXPECT_TRUE(r.configure(c));
  return r;
}

TEST(FrameLinkCrc, MatchesTheIeeeCheckValue) {
  const uint8_t check[] = {'1', '2', '3', '4', '5', '6', '7', '8', '9'};
  EXPECT_EQ(crc32(check), 0xCBF43926u);   // the CRC-32 catalogue's check value
}

TEST(FrameLinkSender, HeaderFieldsAreLittleEndianAtTheDocumentedOffsets) {
  const auto px = image(1);
  const auto f = frame(0x01020304u, 0x1122334455667788ull, px);
  ASSERT_EQ(f.size(), 12'320u);
  EXPECT_EQ(f[0], 'C');
  EXPECT_EQ(f[3], 'M');
  EXPECT_EQ(f[offset::kVersion], kVersion);
  EXPECT_EQ(f[offset::kFormat], kFormatBgr888);
  EXPECT_EQ(f[offset::kWidth], 64);
  EXPECT_EQ(f[offset::kWidth + 1], 0);
  EXPECT_EQ(f[offset::kSequence], 0x04);
  EXPECT_EQ(f[offset::kSequence + 3], 0x01);
  EXPECT_EQ(f[offset::kCaptureUs], 0x88);
  EXPECT_EQ(f[offset::kCaptureUs + 7], 0x11);
  EXPECT_EQ(f[offset::kPayloadBytes], 0x00);       // 12288 = 0x3000
  EXPECT_EQ(f[offset::kPayloadBytes + 1], 0x30);
  EXPECT_EQ(f[kHeaderBytes], px[0]);
  EXPECT_EQ(f.back(), px.back());
}

TEST(FrameLinkSender, RefusesAWrongSizedImageAndAShortOutput) {
  std::vector<uint8_t> out(kMaxFrameBytes);
  const auto px = image(1);
  const auto short_px = std::span<const uint8_t>(px).first(px.size() - 1);
  EXPECT_EQ(encode({1, 0, 64, 64}, short_px, out).error(), EncodeError::kBadSize);
  EXPECT_EQ(encode({1, 0, 0, 64}, {}, out).error(), EncodeError::kBadSize);
  std::vector<uint8_t> small(kMaxFrameBytes - 1);
  EXPECT_EQ(encode({1, 0, 64, 64}, px, small).error(), EncodeError::kOutputTooSmall);
}

TEST(FrameLinkReceiver, RoundTripDeliversThePixelsSequenceAndCaptureTime) {
  Receiver r;
  fresh(r);
  const auto px = image(7);
  r.feed(frame(1, 123'456, px), 130 * kMs);
  Frame f;
  ASSERT_TRUE(r.take(130 * kMs, f));
  EXPECT_EQ(f.sequence, 1u);
  EXPECT_EQ(f.capture_us, 123'456u);
  EXPECT_EQ(f.received_us, 130 * kMs);
  ASSERT_EQ(f.width, 64);
  ASSERT_EQ(f.height, 64);
  EXPECT_TRUE(std::equal(px.begin(), px.end(), f.bgr));
  EXPECT_FALSE(r.take(131 * kMs, f));   // never the same frame twice
  EXPECT_EQ(r.counters().accepted.value, 1u);
  for (std::size_t d = 0; d < kDropCount; ++d) EXPECT_EQ(r.counters().dropped[d].value, 0u) << d;
}

TEST(FrameLinkReceiver, AnySplitOfTheByteStreamGivesTheSameFrames) {
  std::vector<uint8_t> stream;
  for (uint32_t s = 1; s <= 3; ++s) {
    const auto f = frame(s, s * 100 * kMs, image(s));
    stream.insert(stream.end(), f.begin(), f.end());
  }
  for (std::size_t chunk : {std::size_t{1}, std::size_t{7}, std::size_t{31}, std::size_t{4096}}) {
    Receiver r;
    fresh(r);
    std::vector<uint32_t> seen;
    Frame f;
    for (std::size_t at = 0; at < stream.size(); at += chunk) {
      const std::size_t n = std::min(chunk, stream.size() - at);
      r.feed(std::span<const uint8_t>(stream).subspan(at, n), kMs);
      if (r.take(kMs, f)) {
        EXPECT_TRUE(std::equal(f.bgr, f.bgr + kMaxPayloadBytes, image(f.sequence).begin()));
        seen.push_back(f.sequence);
      }
    }
    EXPECT_EQ(seen, (std::vector<uint32_t>{1, 2, 3})) << "chunk " << chunk;
  }
}

TEST(FrameLinkReceiver, ResynchronisesAfterNoiseAndAFalseMagic) {
  Receiver r;
  fresh(r);
  std::vector<uint8_t> s = {0x00, 'C', 'F', 'R', 0x11, 'C', 'C', 'F', 'R', 'M', 0x7F, 0xFF};
  const auto f = frame(5, 0, image(5));
  s.insert(s.end(), f.begin(), f.end());
  r.feed(s, kMs);
  Frame out;
  ASSERT_TRUE(r.take(kMs, out));
  EXPECT_EQ(out.sequence, 5u);
  // The false magic "CFRM" + 0x7F 0xFF ... was a header with a bad version.
  EXPECT_EQ(r.counters().drops(Drop::kBadVersion), 1u);
}

TEST(FrameLinkReceiver, FindsAFrameThatStartsInsideARefusedHeader) {
  Receiver r;
  fresh(r);
  const auto f = frame(9, 0, image(9));
  // A stray magic 12 bytes before the real frame: its "header" swallows the real magic.
  std::vector<uint8_t> s = {'C', 'F', 'R', 'M', 1, 1, 0, 0, 0, 0, 0, 0};
  s.insert(s.end(), f.begin(), f.end());
  r.feed(s, kMs);
  Frame out;
  ASSERT_TRUE(r.take(kMs, out));
  EXPECT_EQ(out.sequence, 9u);
  EXPECT_EQ(r.counters().drops(Drop::kBadSize), 1u);   // width 0 in the stray header
}

TEST(FrameLinkReceiver, FlippedBitsAnywhereAreRefusedAsBadCrc) {
  const auto good = frame(1, 0, image(1));
  for (std::size_t at : {std::size_t{offset::kSequence}, std::size_t{offset::kCaptureUs + 2},
                         std::size_t{offset::kCrc}, kHeaderBytes, kHeaderBytes + 5000, good.size() - 1}) {
    Receiver r;
    fresh(r);
    auto bad = good;
    bad[at] ^= 0x10;
    r.feed(bad, kMs);
    Frame out;
    EXPECT_FALSE(r.take(kMs, out)) << at;
    EXPECT_EQ(r.counters().drops(Drop::kBadCrc), 1u) << at;
    r.feed(frame(2, 0, image(2)), kMs);   // the next good frame still comes through
    EXPECT_TRUE(r.take(kMs, out)) << at;
  }
}

TEST(FrameLinkReceiver, WrongSizeFormatAndVersionAreCountedByReason) {
  Receiver r;
  fresh(r);
  const auto small = image(3, 32, 32);
  r.feed(frame(1, 0, small, 32, 32), kMs);   // a 32x32 camera: wrong size
  auto fmt = frame(2, 0, image(2));
  fmt[offset::kFormat] = 2;
  reseal(fmt);
  r.feed(fmt, kMs);
  auto ver = frame(3, 0, image(3));
  ver[offset::kVersion] = 2;
  reseal(ver);
  r.feed(ver, kMs);
  auto len = frame(4, 0, image(4));
  put32(len, offset::kPayloadBytes, 12'287);
  reseal(len);
  r.feed(len, kMs);
  Frame out;
  EXPECT_FALSE(r.take(kMs, out));
  EXPECT_EQ(r.counters().drops(Drop::kBadSize), 2u);
  EXPECT_EQ(r.counters().drops(Drop::kBadFormat), 1u);
  EXPECT_EQ(r.counters().drops(Drop::kBadVersion), 1u);
  EXPECT_EQ(r.counters().accepted.value, 0u);
  r.feed(frame(5, 0, image(5)), kMs);
  EXPECT_TRUE(r.take(kMs, out));
}

TEST(FrameLinkReceiver, RepeatedAndOlderSequencesAreRefusedGapsAreCounted) {
  Receiver r;
  fresh(r);
  Frame out;
  r.feed(frame(10, 0, image(10)), 1 * kMs);
  ASSERT_TRUE(r.take(1 * kMs, out));
  r.feed(frame(10, 0, image(10)), 2 * kMs);   // repeated
  r.feed(frame(8, 0, image(8)), 3 * kMs);     // older
  EXPECT_FALSE(r.take(3 * kMs, out));
  EXPECT_EQ(r.counters().drops(Drop::kOutOfOrder), 2u);
  r.feed(frame(13, 0, image(13)), 4 * kMs);   // 11, 12 never arrived
  ASSERT_TRUE(r.take(4 * kMs, out));
  EXPECT_EQ(out.sequence, 13u);
  EXPECT_EQ(r.counters().missed.value, 2u);
}

TEST(FrameLinkReceiver, ACoProcessorThatStopsMidFrameIsTruncatedAndTheLinkGoesStale) {
  Config c;
  c.stale_after_us = 300 * kMs;
  c.byte_gap_us = 5 * kMs;
  Receiver r;
  fresh(r, c);
  Frame out;
  r.feed(frame(1, 0, image(1)), 10 * kMs);
  ASSERT_TRUE(r.take(10 * kMs, out));
  EXPECT_FALSE(r.stale(10 * kMs));
  const auto f = frame(2, 0, image(2));
  r.feed(std::span<const uint8_t>(f).first(5000), 100 * kMs);   // then silence
  r.poll(104 * kMs);
  EXPECT_EQ(r.counters().drops(Drop::kTruncated), 0u);          // not yet
  r.poll(106 * kMs);
  EXPECT_EQ(r.counters().drops(Drop::kTruncated), 1u);
  EXPECT_FALSE(r.stale(310 * kMs));
  EXPECT_TRUE(r.stale(311 * kMs));
  EXPECT_FALSE(r.take(311 * kMs, out));
  // It comes back (rebooted: its sequence restarts) and is accepted after the stale period.
  r.feed(frame(1, 0, image(1)), 400 * kMs);
  ASSERT_TRUE(r.take(400 * kMs, out));
  EXPECT_EQ(out.sequence, 1u);
  EXPECT_FALSE(r.stale(400 * kMs));
}

TEST(FrameLinkReceiver, TruncatedFrameFollowedByANewOneAfterAGapLosesOnlyItself) {
  Receiver r;
  fresh(r);
  const auto cut = frame(1, 0, image(1));
  r.feed(std::span<const uint8_t>(cut).first(cut.size() - 100), 1 * kMs);
  r.poll(10 * kMs);
  r.feed(frame(2, 0, image(2)), 11 * kMs);
  Frame out;
  ASSERT_TRUE(r.take(11 * kMs, out));
  EXPECT_EQ(out.sequence, 2u);
  EXPECT_EQ(r.counters().drops(Drop::kTruncated), 1u);
}

TEST(FrameLinkReceiver, HeldFrameStaysIntactWhileTheNextArrivesAndBothBusyIsAnOverrun) {
  Receiver r;
  fresh(r);
  Frame held;
  r.feed(frame(1, 0, image(1)), kMs);
  ASSERT_TRUE(r.take(kMs, held));              // the network reads frame 1 ...
  r.feed(frame(2, 0, image(2)), 2 * kMs);      // ... frame 2 fills the other buffer
  r.feed(frame(3, 0, image(3)), 3 * kMs);      // both busy: refused, frame 2 kept
  EXPECT_EQ(r.counters().drops(Drop::kOverrun), 1u);
  EXPECT_TRUE(std::equal(held.bgr, held.bgr + kMaxPayloadBytes, image(1).begin()));
  Frame next;
  ASSERT_TRUE(r.take(4 * kMs, next));          // releases frame 1, hands over frame 2
  EXPECT_EQ(next.sequence, 2u);
  EXPECT_TRUE(std::equal(next.bgr, next.bgr + kMaxPayloadBytes, image(2).begin()));
  r.feed(frame(4, 0, image(4)), 5 * kMs);      // a buffer is free again
  ASSERT_TRUE(r.take(5 * kMs, next));
  EXPECT_EQ(next.sequence, 4u);
  EXPECT_EQ(r.counters().missed.value, 1u);    // 3 was refused
}

TEST(FrameLinkReceiver, WithoutAReaderTheNewestFrameWinsAndOldOnesAreCountedUnread) {
  Receiver r;
  fresh(r);
  for (uint32_t s = 1; s <= 4; ++s) r.feed(frame(s, 0, image(s)), s * kMs);
  Frame out;
  ASSERT_TRUE(r.take(5 * kMs, out));
  EXPECT_EQ(out.sequence, 4u);
  EXPECT_EQ(r.counters().unread.value, 3u);
  EXPECT_EQ(r.counters().drops(Drop::kOverrun), 0u);
}

TEST(FrameLinkReceiver, AnUnreadFrameThatWentStaleIsDiscardedNotHandedOver) {
  Receiver r;
  fresh(r);   // stale after 500 ms
  r.feed(frame(1, 0, image(1)), 0);
  Frame out;
  EXPECT_FALSE(r.take(501 * kMs, out));
  EXPECT_EQ(r.counters().stale_discards.value, 1u);
}

TEST(FrameLinkReceiver, LostBytesDropTheFrameInProgress) {
  Receiver r;
  fresh(r);
  const auto f = frame(1, 0, image(1));
  r.feed(std::span<const uint8_t>(f).first(3000), kMs);
  r.note_lost_bytes();
  r.feed(std::span<const uint8_t>(f).subspan(3001), kMs);
  r.feed(frame(2, 0, image(2)), kMs);
  Frame out;
  ASSERT_TRUE(r.take(kMs, out));
  EXPECT_EQ(out.sequence, 2u);
  EXPECT_EQ(r.counters().drops(Drop::kLostBytes), 1u);
  EXPECT_EQ(r.counters().drops(Drop::kBadCrc), 0u);
}

TEST(FrameLinkReceiver, BadConfigurationIsRefusedAndChangesNothing) {
  Receiver r;
  fresh(r);
  Config c;
  c.width = 65;
  EXPECT_EQ(r.configure(c).error(), ConfigError::kBadSize);
  c = {};
  c.height = 0;
  EXPECT_EQ(r.configure(c).error(), ConfigError::kBadSize);
  c = {};
  c.byte_gap_us = 0;
  EXPECT_EQ(r.configure(c).error(), ConfigError::kBadTime);
  EXPECT_EQ(r.config().width, 64);
  EXPECT_STREQ(to_string(Drop::kOverrun), "overrun");
}

TEST(FrameLinkReceiver, BeforeConfigureBytesAreIgnoredEvenAZeroSizedHeader) {
  Receiver r;
  std::vector<uint8_t> zero(kHeaderBytes, 0);
  std::copy(kMagic.begin(), kMagic.end(), zero.begin());
  zero[offset::kVersion] = kVersion;
  zero[offset::kFormat] = kFormatBgr888;
  reseal(zero);
  r.feed(zero, kMs);   // width = height = payload = 0 must not be taken for a frame
  r.feed(frame(1, 0, image(1)), kMs);
  Frame out;
  EXPECT_FALSE(r.take(kMs, out));
  EXPECT_EQ(r.counters().accepted.value, 0u);
}

TEST(FrameLinkReceiver, ADefaultReceiverIsAllZeroBytesSoAStaticOneGoesToBss) {
  // A non-zero member initialiser would put the whole object (24 KB) into .data: flash for
  // its load image and a copy at boot.
  alignas(Receiver) static unsigned char storage[sizeof(Receiver)];
  std::fill(std::begin(storage), std::end(storage), 0xA5);
  Receiver* r = new (storage) Receiver();   // value-initialised: padding zeroed, then members
  EXPECT_TRUE(std::all_of(std::begin(storage), std::end(storage), [](unsigned char c) { return c == 0; }));
  r->~Receiver();
}

TEST(FrameLinkReceiver, ASmallerConfiguredFrameSizeIsReceived) {
  Config c;
  c.width = 32;
  c.height = 24;
  Receiver r;
  fresh(r, c);
  const auto px = image(2, 32, 24);
  r.feed(frame(1, 0, px, 32, 24), kMs);
  Frame out;
  ASSERT_TRUE(r.take(kMs, out));
  EXPECT_EQ(out.width, 32);
  EXPECT_EQ(out.height, 24);
  EXPECT_TRUE(std::equal(px.begin(), px.end(), out.bgr));
  r.feed(frame(2, 0, image(2)), kMs);   // a 64x64 frame is now the wrong size
  EXPECT_EQ(r.counters().drops(Drop::kBadSize), 1u);
}

}  // namespace
}  // namespace canopy::frame_link

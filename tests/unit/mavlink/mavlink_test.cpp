// MAVLink codec: CRC_EXTRA and lengths against the published generated headers, round trips of
// every message, truncation / zero-extension, resynchronisation, each drop counter, v1 receive,
// SHA-256 (FIPS 180 vectors) and signing.
#include "firmware/mavlink/mavlink.hpp"

#include <gtest/gtest.h>

#include <cstring>
#include <random>
#include <string>
#include <vector>

namespace mav = canopy::mavlink;

namespace {

using Bytes = std::vector<uint8_t>;

template <typename M>
Bytes encode(const M& m, mav::Address a = {7, 1, 1}, mav::Signer* signer = nullptr) {
  std::array<uint8_t, mav::kMaxFrameLen> out{};
  auto n = mav::encode(m, a, out, signer);
  EXPECT_TRUE(n.has_value());
  return Bytes(out.begin(), out.begin() + static_cast<std::ptrdiff_t>(*n));
}

std::vector<mav::Frame> parse(mav::Parser& p, const Bytes& bytes, bool flush = true) {
  std::vector<mav::Frame> frames;
  p.feed(bytes, [&](const mav::Frame& f) { frames.push_back(f); });
  if (flush) p.flush([&](const mav::Frame& f) { frames.push_back(f); });
  return frames;
}

// Recomputes the v2 CRC after a test edits a frame's header or payload.
void fix_crc_v2(Bytes& f, uint8_t crc_extra) {
  const std::size_t plen = f[1];
  uint16_t crc = mav::crc_accumulate(mav::kCrcInit, std::span<const uint8_t>(f).subspan(1, 9 + plen));
  crc = mav::crc_accumulate(crc, crc_extra);
  f[10 + plen] = static_cast<uint8_t>(crc & 0xFF);
  f[11 + plen] = static_cast<uint8_t>(crc >> 8);
}

mav::Heartbeat sample_heartbeat() {
  mav::Heartbeat hb{};
  hb.type = mav::kMavTypeQuadrotor;
  hb.autopilot = mav::kMavAutopilotGeneric;
  hb.base_mode = mav::kModeFlagCustomModeEnabled;
  hb.custom_mode = 0x01020304;
  hb.system_status = mav::kMavStateStandby;
  hb.mavlink_version = mav::kMavlinkVersion;
  return hb;
}

// The oracle: CRC_EXTRA, LEN and MIN_LEN as published in the common.xml-generated C headers
// (mavlink/c_library_v2, MAVLINK_MSG_ID_<NAME>_CRC / _LEN / _MIN_LEN).
struct Published {
  const char* name;
  uint32_t id;
  uint8_t crc_extra, max_len, min_len;
};
constexpr Published kPublished[] = {
    {"HEARTBEAT", 0, 50, 9, 9},
    {"SYS_STATUS", 1, 124, 43, 31},
    {"ATTITUDE", 30, 39, 28, 28},
    {"ATTITUDE_QUATERNION", 31, 246, 48, 32},
    {"LOCAL_POSITION_NED", 32, 185, 28, 28},
    {"HIGHRES_IMU", 105, 93, 63, 62},
    {"RC_CHANNELS", 65, 118, 42, 42},
    {"SERVO_OUTPUT_RAW", 36, 222, 37, 21},
    {"BATTERY_STATUS", 147, 154, 54, 36},
    {"EXTENDED_SYS_STATE", 245, 130, 2, 2},
    {"STATUSTEXT", 253, 83, 54, 51},
    {"PARAM_REQUEST_LIST", 21, 159, 2, 2},
    {"PARAM_REQUEST_READ", 20, 214, 20, 20},
    {"PARAM_SET", 23, 168, 23, 23},
    {"PARAM_VALUE", 22, 220, 25, 25},
    {"COMMAND_LONG", 76, 152, 33, 33},
    {"COMMAND_INT", 75, 158, 35, 35},
    {"COMMAND_ACK", 77, 143, 10, 3},
    {"AUTOPILOT_VERSION", 148, 178, 78, 60},
    {"MANUAL_CONTROL", 69, 243, 30, 11},
    {"SET_POSITION_TARGET_LOCAL_NED", 84, 143, 53, 53},
    {"POSITION_TARGET_LOCAL_NED", 85, 140, 51, 51},
    {"MISSION_SET_CURRENT", 41, 28, 4, 4},
    {"MISSION_REQUEST_LIST", 43, 132, 3, 2},
    {"MISSION_COUNT", 44, 221, 9, 4},
    {"MISSION_CLEAR_ALL", 45, 232, 3, 2},
    {"MISSION_REQUEST_INT", 51, 196, 5, 4},
    {"MISSION_ITEM_INT", 73, 38, 38, 37},
    {"MISSION_ACK", 47, 153, 8, 3},
    {"MISSION_CURRENT", 42, 28, 18, 2},
    {"MISSION_ITEM_REACHED", 46, 11, 2, 2},
    {"LOG_REQUEST_LIST", 117, 128, 6, 6},
    {"LOG_ENTRY", 118, 56, 14, 14},
    {"LOG_REQUEST_DATA", 119, 116, 12, 12},
    {"LOG_DATA", 120, 134, 97, 97},
    {"LOG_ERASE", 121, 237, 2, 2},
    {"LOG_REQUEST_END", 122, 203, 2, 2},
    {"MESSAGE_INTERVAL", 244, 95, 6, 6},
};

}  // namespace

TEST(MavlinkCrc, Mcrf4xxCheckValue) {
  // The catalogue check value of CRC-16/MCRF4XX: CRC of ASCII "123456789".
  const char* check = "123456789";
  EXPECT_EQ(mav::crc_accumulate(mav::kCrcInit, check), 0x6F91);
}

TEST(MavlinkMessages, CrcExtraAndLengthsMatchPublishedHeaders) {
  EXPECT_EQ(mav::known_messages().size(), std::size(kPublished));
  for (const Published& p : kPublished) {
    SCOPED_TRACE(p.name);
    const mav::MessageInfo* m = mav::find_message(p.name);
    ASSERT_NE(m, nullptr);
    EXPECT_EQ(m->id, p.id);
    EXPECT_EQ(mav::find_message(p.id), m);
    EXPECT_EQ(m->crc_extra, p.crc_extra);
    EXPECT_EQ(m->max_len, p.max_len);
    EXPECT_EQ(m->min_len, p.min_len);
  }
  EXPECT_EQ(mav::find_message(uint32_t{9999}), nullptr);
  EXPECT_EQ(mav::find_message("NO_SUCH_MESSAGE"), nullptr);
}

TEST(MavlinkMessages, WireOrderSortsBySizeAndKeepsExtensionsLast) {
  // HEARTBEAT: custom_mode (uint32) first, then the uint8 fields in XML order.
  const mav::MessageInfo& hb = mav::Traits<mav::Heartbeat>::info;
  EXPECT_EQ(hb.wire_offset[3], 0);   // custom_mode
  EXPECT_EQ(hb.wire_offset[0], 4);   // type
  EXPECT_EQ(hb.wire_offset[1], 5);   // autopilot
  EXPECT_EQ(hb.wire_offset[2], 6);   // base_mode
  EXPECT_EQ(hb.wire_offset[4], 7);   // system_status
  EXPECT_EQ(hb.wire_offset[5], 8);   // mavlink_version
  // COMMAND_ACK: the int32 extension result_param2 stays after the uint8 extension progress.
  const mav::MessageInfo& ack = mav::Traits<mav::CommandAck>::info;
  EXPECT_EQ(ack.wire_offset[0], 0);  // command
  EXPECT_EQ(ack.wire_offset[1], 2);  // result
  EXPECT_EQ(ack.wire_offset[2], 3);  // progress
  EXPECT_EQ(ack.wire_offset[3], 4);  // result_param2
}

TEST(MavlinkMessages, EveryMessageRoundTripsFieldForField) {
  std::mt19937 rng(22);
  for (const mav::MessageInfo* info : mav::known_messages()) {
    SCOPED_TRACE(info->name);
    // A struct of random bytes (non-zero last byte so nothing is truncated), field bytes compared.
    std::array<uint8_t, 256> in{}, back{};
    for (auto& b : in) b = static_cast<uint8_t>(rng() | 1u);
    std::array<uint8_t, mav::kMaxFrameLen> out{};
    auto n = mav::encode_frame(*info, in.data(), {3, 42, 200}, out);
    ASSERT_TRUE(n.has_value());
    EXPECT_EQ(*n, mav::kHeaderLenV2 + info->max_len + mav::kChecksumLen);
    mav::Parser p;
    auto frames = parse(p, Bytes(out.begin(), out.begin() + static_cast<std::ptrdiff_t>(*n)));
    ASSERT_EQ(frames.size(), 1u);
    EXPECT_EQ(frames[0].info, info);
    EXPECT_EQ(frames[0].sysid, 42);
    EXPECT_EQ(frames[0].compid, 200);
    EXPECT_EQ(frames[0].seq, 3);
    mav::unpack_payload(*info, frames[0].payload, back.data());
    for (std::size_t i = 0; i < info->field_count; ++i) {
      const mav::FieldDef& f = info->fields[i];
      const std::size_t size = std::size_t{mav::wire_size(f.type)} * f.count;
      EXPECT_EQ(std::memcmp(in.data() + f.offset, back.data() + f.offset, size), 0) << f.name;
    }
  }
}

TEST(MavlinkMessages, TypedDecodeRefusesTheWrongMessage) {
  mav::Parser p;
  auto frames = parse(p, encode(sample_heartbeat()));
  ASSERT_EQ(frames.size(), 1u);
  mav::Heartbeat hb{};
  ASSERT_TRUE(mav::decode(frames[0], hb));
  EXPECT_EQ(hb.custom_mode, 0x01020304u);
  EXPECT_EQ(hb.type, mav::kMavTypeQuadrotor);
  EXPECT_EQ(hb.mavlink_version, mav::kMavlinkVersion);
  mav::CommandLong cmd{};
  EXPECT_FALSE(mav::decode(frames[0], cmd));
}

TEST(MavlinkFraming, TrailingZerosAreTruncatedAndZeroExtendedOnReceive) {
  mav::CommandAck ack{};
  ack.command = 400;
  ack.result = mav::kResultDenied;   // extensions all zero: 3 payload bytes on the wire
  const Bytes f = encode(ack);
  EXPECT_EQ(f[1], 3);
  EXPECT_EQ(f.size(), mav::kHeaderLenV2 + 3 + mav::kChecksumLen);
  mav::Parser p;
  auto frames = parse(p, f);
  ASSERT_EQ(frames.size(), 1u);
  mav::CommandAck back;
  std::memset(&back, 0xAB, sizeof back);   // every field must be overwritten, zeros extended
  ASSERT_TRUE(mav::decode(frames[0], back));
  EXPECT_EQ(back.command, 400);
  EXPECT_EQ(back.result, mav::kResultDenied);
  EXPECT_EQ(back.progress, 0);
  EXPECT_EQ(back.result_param2, 0);
  EXPECT_EQ(back.target_system, 0);
}

TEST(MavlinkFraming, AnAllZeroPayloadKeepsOneByte) {
  const Bytes f = encode(mav::ParamRequestList{});
  EXPECT_EQ(f[1], 1);
}

TEST(MavlinkFraming, AZeroLengthPayloadIsAccepted) {
  // node-mavlink truncates an all-zero payload to nothing; that is still a valid frame.
  Bytes f = encode(mav::ParamRequestList{});
  f.erase(f.begin() + 10);
  f[1] = 0;
  fix_crc_v2(f, mav::Traits<mav::ParamRequestList>::info.crc_extra);
  mav::Parser p;
  EXPECT_EQ(parse(p, f).size(), 1u);
}

TEST(MavlinkFraming, SignedFlagIsTheOnlyIncompatFlagSet) {
  const Bytes f = encode(sample_heartbeat());
  EXPECT_EQ(f[0], mav::kStxV2);
  EXPECT_EQ(f[2], 0);
  EXPECT_EQ(f[3], 0);
}

TEST(MavlinkParser, ResynchronisesAfterGarbageWithStrayStartBytes) {
  const Bytes good = encode(sample_heartbeat());
  Bytes stream = {0x00, 0xFD, 0x13, 0xFE, 0x01, 0xFD, 0xFD, 0x55};
  stream.insert(stream.end(), good.begin(), good.end());
  stream.insert(stream.end(), {0xFE, 0xFD});
  stream.insert(stream.end(), good.begin(), good.end());
  mav::Parser p;
  auto frames = parse(p, stream);
  EXPECT_EQ(frames.size(), 2u);
  EXPECT_EQ(p.stats().frames.value, 2u);
  EXPECT_GT(p.stats().garbage_bytes.value, 0u);
}

TEST(MavlinkParser, FindsAFrameThatStartsInsideARejectedCandidate) {
  // A stray STX one byte before a real frame makes a candidate that swallows the real frame's
  // first bytes; after dropping it the parser must rescan and still deliver the real frame.
  const Bytes good = encode(sample_heartbeat());
  for (uint8_t stray : {mav::kStxV2, mav::kStxV1}) {
    for (std::size_t gap = 0; gap < 12; ++gap) {
      Bytes stream{stray};
      for (std::size_t i = 0; i < gap; ++i) stream.push_back(static_cast<uint8_t>(0x11 * (i + 1)));
      stream.insert(stream.end(), good.begin(), good.end());
      mav::Parser p;
      auto frames = parse(p, stream);
      ASSERT_EQ(frames.size(), 1u) << "stray " << int{stray} << " gap " << gap;
      EXPECT_EQ(frames[0].msgid, mav::Heartbeat::kId);
    }
  }
}

TEST(MavlinkParser, RandomGarbageNeverHidesAValidFrame) {
  // Garbage rich in STX bytes (a third of them 0xFD or 0xFE) before every frame: the parser must
  // still deliver each frame, in order, whatever partial candidate the garbage left open.
  std::mt19937 rng(2222);
  mav::Parser p;
  std::vector<uint8_t> seqs, want;
  Bytes stream;
  for (int i = 0; i < 300; ++i) {
    const std::size_t n = rng() % 40;
    for (std::size_t k = 0; k < n; ++k) {
      const auto r = static_cast<uint32_t>(rng());
      stream.push_back(r % 3 == 0 ? (r & 8 ? mav::kStxV2 : mav::kStxV1) : static_cast<uint8_t>(r >> 8));
    }
    const Bytes f = encode(sample_heartbeat(), {static_cast<uint8_t>(i), 1, 1});
    stream.insert(stream.end(), f.begin(), f.end());
    want.push_back(static_cast<uint8_t>(i));
  }
  for (const mav::Frame& f : parse(p, stream)) seqs.push_back(f.seq);
  EXPECT_EQ(seqs, want);
  EXPECT_EQ(p.stats().frames.value, 300u);
}

TEST(MavlinkParser, FramesSplitAcrossPushesAndBackToBack) {
  Bytes stream;
  for (int i = 0; i < 5; ++i) {
    const Bytes f = encode(sample_heartbeat(), {static_cast<uint8_t>(i), 1, 1});
    stream.insert(stream.end(), f.begin(), f.end());
  }
  mav::Parser p;
  std::vector<uint8_t> seqs;
  for (uint8_t b : stream) {
    if (p.push(b)) {
      seqs.push_back(p.frame().seq);
      while (p.poll()) seqs.push_back(p.frame().seq);
    }
  }
  EXPECT_EQ(seqs, (std::vector<uint8_t>{0, 1, 2, 3, 4}));
}

TEST(MavlinkParser, CountsBadCrc) {
  Bytes f = encode(sample_heartbeat());
  f[12] ^= 0x40;   // a payload byte
  mav::Parser p;
  EXPECT_TRUE(parse(p, f).empty());
  EXPECT_EQ(p.stats().drops(mav::Drop::kBadCrc), 1u);
}

TEST(MavlinkParser, CountsBadCrcWhenTheWrongCrcExtraWasUsed) {
  Bytes f = encode(sample_heartbeat());
  fix_crc_v2(f, 0);   // HEARTBEAT's CRC_EXTRA is 50
  mav::Parser p;
  EXPECT_TRUE(parse(p, f).empty());
  EXPECT_EQ(p.stats().drops(mav::Drop::kBadCrc), 1u);
}

TEST(MavlinkParser, CountsUnknownId) {
  Bytes f = encode(sample_heartbeat());
  f[7] = 0x0F;   // id 9999 = 0x00270F
  f[8] = 0x27;
  fix_crc_v2(f, 0);
  mav::Parser p;
  EXPECT_TRUE(parse(p, f).empty());
  EXPECT_EQ(p.stats().drops(mav::Drop::kUnknownId), 1u);
}

TEST(MavlinkParser, CountsBadLengthForId) {
  Bytes f = encode(sample_heartbeat());
  f.insert(f.begin() + 10 + 9, 0x01);   // a 10-byte HEARTBEAT (max 9)
  f[1] = 10;
  fix_crc_v2(f, mav::Traits<mav::Heartbeat>::info.crc_extra);
  mav::Parser p;
  EXPECT_TRUE(parse(p, f).empty());
  EXPECT_EQ(p.stats().drops(mav::Drop::kBadLength), 1u);
}

TEST(MavlinkParser, CountsTruncatedOnFlush) {
  const Bytes f = encode(sample_heartbeat());
  mav::Parser p;
  EXPECT_TRUE(parse(p, Bytes(f.begin(), f.begin() + 8)).empty());
  EXPECT_EQ(p.stats().drops(mav::Drop::kTruncated), 1u);
  // The parser starts afresh: the next whole frame is accepted.
  EXPECT_EQ(parse(p, f).size(), 1u);
}

TEST(MavlinkParser, CountsUnknownIncompatFlags) {
  Bytes f = encode(sample_heartbeat());
  f[2] = 0x02;
  fix_crc_v2(f, mav::Traits<mav::Heartbeat>::info.crc_extra);
  mav::Parser p;
  EXPECT_TRUE(parse(p, f).empty());
  EXPECT_EQ(p.stats().drops(mav::Drop::kBadFlags), 1u);
}

TEST(MavlinkParser, DropNamesAreDistinct) {
  for (std::size_t i = 0; i < static_cast<std::size_t>(mav::Drop::kCount); ++i) {
    for (std::size_t k = 0; k < i; ++k) {
      EXPECT_STRNE(mav::drop_name(static_cast<mav::Drop>(i)), mav::drop_name(static_cast<mav::Drop>(k)));
    }
  }
}

TEST(MavlinkV1, ReceivesAVersionOneFrame) {
  // v1: FE len seq sys comp id payload crc(2); the CRC covers len..payload plus CRC_EXTRA.
  std::array<uint8_t, 9> payload{};
  mav::Heartbeat hb = sample_heartbeat();
  mav::pack_payload(mav::Traits<mav::Heartbeat>::info, &hb, payload);
  Bytes f = {mav::kStxV1, 9, 5, 255, 190, 0};
  f.insert(f.end(), payload.begin(), payload.end());
  uint16_t crc = mav::crc_accumulate(mav::kCrcInit, std::span<const uint8_t>(f).subspan(1));
  crc = mav::crc_accumulate(crc, mav::Traits<mav::Heartbeat>::info.crc_extra);
  f.push_back(static_cast<uint8_t>(crc & 0xFF));
  f.push_back(static_cast<uint8_t>(crc >> 8));
  mav::Parser p;
  auto frames = parse(p, f);
  ASSERT_EQ(frames.size(), 1u);
  EXPECT_EQ(frames[0].version, 1);
  EXPECT_EQ(frames[0].sysid, 255);
  EXPECT_EQ(frames[0].compid, 190);
  EXPECT_EQ(frames[0].seq, 5);
  mav::Heartbeat back{};
  ASSERT_TRUE(mav::decode(frames[0], back));
  EXPECT_EQ(back.custom_mode, hb.custom_mode);
  EXPECT_EQ(back.system_status, hb.system_status);

  // v1 has no truncation: a short v1 payload is a bad length.
  Bytes shorter = {mav::kStxV1, 8, 5, 255, 190, 0};
  shorter.insert(shorter.end(), payload.begin(), payload.begin() + 8);
  crc = mav::crc_accumulate(mav::kCrcInit, std::span<const uint8_t>(shorter).subspan(1));
  crc = mav::crc_accumulate(crc, mav::Traits<mav::Heartbeat>::info.crc_extra);
  shorter.push_back(static_cast<uint8_t>(crc & 0xFF));
  shorter.push_back(static_cast<uint8_t>(crc >> 8));
  mav::Parser q;
  EXPECT_TRUE(parse(q, shorter).empty());
  EXPECT_EQ(q.stats().drops(mav::Drop::kBadLength), 1u);
}

// ---- SHA-256 ----------------------------------------------------------------------------------
namespace {
std::string hex(std::span<const uint8_t> b) {
  static const char* d = "0123456789abcdef";
  std::string s;
  for (uint8_t x : b) {
    s += d[x >> 4];
    s += d[x & 15];
  }
  return s;
}
std::string sha_hex(const std::string& msg) {
  mav::Sha256 s;
  s.update(std::span<const uint8_t>(reinterpret_cast<const uint8_t*>(msg.data()), msg.size()));
  return hex(s.finish());
}
}  // namespace

TEST(MavlinkSha256, Fips180Vectors) {
  // FIPS 180-2 appendix B (one block, two blocks, one million 'a') and the empty message.
  EXPECT_EQ(sha_hex("abc"), "ba7816bf8f01cfea414140de5dae2223b00361a396177a9cb410ff61f20015ad");
  EXPECT_EQ(sha_hex("abcdbcdecdefdefgefghfghighijhijkijkljklmklmnlmnomnopnopq"),
            "248d6a61d20638b8e5c026930c3e6039a33ce45964ff2167f6ecedd419db06c1");
  EXPECT_EQ(sha_hex(std::string(1000000, 'a')),
            "cdc76e5c9914fb9281a1c7e284d73e67f1809a48a497200e046d39ccc7112cd0");
  EXPECT_EQ(sha_hex(""), "e3b0c44298fc1c149afbf4c8996fb92427ae41e4649b934ca495991b7852b855");
}

TEST(MavlinkSha256, SplitUpdatesEqualOneUpdate) {
  const std::string msg(200, 'q');
  for (std::size_t cut : {1u, 55u, 56u, 63u, 64u, 65u, 130u}) {
    mav::Sha256 s;
    const auto* p = reinterpret_cast<const uint8_t*>(msg.data());
    s.update(std::span<const uint8_t>(p, cut));
    s.update(std::span<const uint8_t>(p + cut, msg.size() - cut));
    EXPECT_EQ(hex(s.finish()), sha_hex(msg)) << cut;
  }
}

// ---- signing ----------------------------------------------------------------------------------
namespace {
mav::Signer make_signer(uint64_t ts) {
  mav::Signer s;
  for (std::size_t i = 0; i < s.key.size(); ++i) s.key[i] = static_cast<uint8_t>(i * 7 + 1);
  s.link_id = 3;
  s.timestamp = ts;
  return s;
}
mav::Verifier make_verifier(const mav::Signer& s) {
  mav::Verifier v;
  v.key = s.key;
  return v;
}
}  // namespace

TEST(MavlinkSigning, AcceptsACorrectlySignedFrame) {
  mav::Signer s = make_signer(1000);
  const Bytes f = encode(sample_heartbeat(), {1, 1, 1}, &s);
  EXPECT_EQ(f[2], mav::kIncompatSigned);
  EXPECT_EQ(f.size(), mav::kHeaderLenV2 + 9 + mav::kChecksumLen + mav::kSignatureLen);
  EXPECT_EQ(s.timestamp, 1001u);   // one tick per frame sent
  mav::Verifier v = make_verifier(s);
  mav::Parser p;
  p.set_verifier(&v);
  auto frames = parse(p, f);
  ASSERT_EQ(frames.size(), 1u);
  EXPECT_TRUE(frames[0].is_signed);
  EXPECT_EQ(frames[0].link_id, 3);
  EXPECT_EQ(frames[0].timestamp, 1000u);
}

TEST(MavlinkSigning, RefusesABadSignatureOrAnotherKey) {
  mav::Signer s = make_signer(1000);
  Bytes f = encode(sample_heartbeat(), {1, 1, 1}, &s);
  f.back() ^= 0x01;   // the signature is outside the CRC: only the signature check can see this
  mav::Verifier v = make_verifier(s);
  mav::Parser p;
  p.set_verifier(&v);
  EXPECT_TRUE(parse(p, f).empty());
  EXPECT_EQ(p.stats().drops(mav::Drop::kBadSignature), 1u);

  mav::Signer other = make_signer(2000);
  other.key[0] ^= 0xFF;
  EXPECT_TRUE(parse(p, encode(sample_heartbeat(), {1, 1, 1}, &other)).empty());
  EXPECT_EQ(p.stats().drops(mav::Drop::kBadSignature), 2u);
}

TEST(MavlinkSigning, RefusesAReplayedTimestamp) {
  const uint64_t t0 = 2 * mav::kMaxTimestampLagUnits;
  mav::Signer s = make_signer(t0);
  const Bytes first = encode(sample_heartbeat(), {1, 1, 1}, &s);
  const Bytes second = encode(sample_heartbeat(), {2, 1, 1}, &s);
  mav::Verifier v = make_verifier(s);
  mav::Parser p;
  p.set_verifier(&v);
  EXPECT_EQ(parse(p, first).size(), 1u);
  EXPECT_EQ(parse(p, second).size(), 1u);
  EXPECT_TRUE(parse(p, first).empty());   // replayed
  EXPECT_EQ(p.stats().drops(mav::Drop::kReplay), 1u);
  // A new stream (another link id) more than a minute behind the newest timestamp is refused.
  mav::Signer old = make_signer(t0 - 1 - mav::kMaxTimestampLagUnits);
  old.link_id = 9;
  EXPECT_TRUE(parse(p, encode(sample_heartbeat(), {1, 1, 1}, &old)).empty());
  EXPECT_EQ(p.stats().drops(mav::Drop::kReplay), 2u);
}

TEST(MavlinkSigning, RefusesUnsignedFramesUnlessAllowed) {
  mav::Signer s = make_signer(1);
  mav::Verifier v = make_verifier(s);
  mav::Parser p;
  p.set_verifier(&v);
  EXPECT_TRUE(parse(p, encode(sample_heartbeat())).empty());
  EXPECT_EQ(p.stats().drops(mav::Drop::kUnsigned), 1u);
  v.accept_unsigned = true;
  EXPECT_EQ(parse(p, encode(sample_heartbeat())).size(), 1u);
}

TEST(MavlinkSigning, BoundsTheNumberOfStreams) {
  mav::Signer s = make_signer(100);
  mav::Verifier v = make_verifier(s);
  mav::Parser p;
  p.set_verifier(&v);
  for (std::size_t i = 0; i < mav::kMaxSigningStreams; ++i) {
    s.link_id = static_cast<uint8_t>(i);
    EXPECT_EQ(parse(p, encode(sample_heartbeat(), {1, 1, 1}, &s)).size(), 1u);
  }
  s.link_id = 200;
  EXPECT_TRUE(parse(p, encode(sample_heartbeat(), {1, 1, 1}, &s)).empty());
  EXPECT_EQ(p.stats().drops(mav::Drop::kStreamsFull), 1u);
}

TEST(MavlinkSigning, WithoutAVerifierSignedFramesPassUnchecked) {
  mav::Signer s = make_signer(1);
  Bytes f = encode(sample_heartbeat(), {1, 1, 1}, &s);
  f.back() ^= 0x01;
  mav::Parser p;
  auto frames = parse(p, f);
  ASSERT_EQ(frames.size(), 1u);
  EXPECT_TRUE(frames[0].is_signed);
}

TEST(MavlinkEncode, RefusesABufferTooSmall) {
  std::array<uint8_t, 12> small{};
  auto n = mav::encode(sample_heartbeat(), {}, small);
  ASSERT_FALSE(n.has_value());
  EXPECT_EQ(n.error(), mav::EncodeError::kBufferTooSmall);
}

// DroneCAN codec tests: golden frames derived by hand from the UAVCAN v0 specification, round
// trips (classic and CAN FD), every reassembly fault reason, and the DSDL signatures recomputed
// from the normalised definitions in github.com/dronecan/DSDL.
#include "firmware/dronecan/dronecan.hpp"

#include <gtest/gtest.h>

#include <cmath>
#include <cstring>
#include <limits>
#include <random>
#include <string>
#include <vector>

namespace dc = canopy::dronecan;
using canopy::hal::CanFrame;

namespace {

// Bit-by-bit CRC-16-CCITT, written straight from the definition (independent of the table).
uint16_t reference_crc(const std::vector<uint8_t>& bytes) {
  uint16_t crc = 0xFFFF;
  for (uint8_t b : bytes) {
    for (int i = 7; i >= 0; --i) {
      const bool bit = ((b >> i) & 1) != 0;
      const bool top = (crc & 0x8000) != 0;
      crc = static_cast<uint16_t>(crc << 1);
      if (bit != top) crc ^= 0x1021;
    }
  }
  return crc;
}

std::vector<uint8_t> le64(uint64_t v) {
  std::vector<uint8_t> out;
  for (int i = 0; i < 8; ++i) out.push_back(static_cast<uint8_t>(v >> (8 * i)));
  return out;
}

template <typename M>
std::vector<uint8_t> payload_of(const M& m, dc::Wire wire) {
  std::vector<uint8_t> buf(M::kMaxBytes);
  buf.resize(dc::encode(m, buf, wire));
  return buf;
}

template <typename M>
std::vector<CanFrame> frames_of(const M& m, dc::Wire wire, uint8_t src = 10, uint8_t tid = 0) {
  std::vector<CanFrame> frames(dc::kMaxFramesPerTransfer);
  auto n = dc::encode_message(m, dc::kPriorityHigh, src, tid, wire, 1234, frames);
  EXPECT_TRUE(n.has_value());
  frames.resize(n ? *n : 0);
  return frames;
}

std::vector<CanFrame> frames_of_payload(const std::vector<uint8_t>& p, dc::Wire wire,
                                        uint16_t dtid, uint64_t sig, uint8_t src, uint8_t tid) {
  std::vector<CanFrame> frames(dc::kMaxFramesPerTransfer);
  const dc::TransferHeader h{dc::kPriorityMedium, dtid, sig, src, tid};
  auto n = dc::encode_transfer(h, p, wire, 0, frames);
  EXPECT_TRUE(n.has_value());
  frames.resize(n ? *n : 0);
  return frames;
}

// Feeds frames; returns the completed transfer's payload (empty optional-like flag via ok).
struct Rx {
  dc::Reassembler r;
  std::vector<uint8_t> payload;
  dc::Transfer last{};
  int completed = 0;
  void feed(const std::vector<CanFrame>& frames, uint64_t t0 = 1000, uint64_t dt = 1) {
    uint64_t t = t0;
    for (const CanFrame& f : frames) {
      dc::Transfer tr;
      if (r.accept(f, t, tr) == dc::RxResult::kComplete) {
        payload.assign(tr.payload.begin(), tr.payload.end());
        last = tr;
        ++completed;
      }
      t += dt;
    }
  }
};

template <typename M>
M round_trip(const M& m, dc::Wire wire) {
  Rx rx;
  rx.feed(frames_of(m, wire));
  EXPECT_EQ(rx.completed, 1);
  EXPECT_EQ(rx.last.data_type_id, M::kDataTypeId);
  M out{};
  auto st = dc::decode_transfer(rx.last, out);
  EXPECT_TRUE(st.has_value()) << M::kName;
  return out;
}

const dc::Wire kWires[] = {dc::Wire::kClassic, dc::Wire::kFd};

}  // namespace

// ---- CRC -----------------------------------------------------------------------------------
TEST(DronecanCrc, MatchesCcittFalseCheckValue) {
  const uint8_t check[] = {'1', '2', '3', '4', '5', '6', '7', '8', '9'};
  EXPECT_EQ(dc::crc16_add(dc::kCrcInit, check), 0x29B1);
}

TEST(DronecanCrc, TableMatchesBitwiseDefinitionOnRandomData) {
  std::mt19937 rng(7);
  for (int trial = 0; trial < 50; ++trial) {
    std::vector<uint8_t> d(rng() % 200);
    for (auto& b : d) b = static_cast<uint8_t>(rng());
    EXPECT_EQ(dc::crc16_add(dc::kCrcInit, d), reference_crc(d));
  }
}

TEST(DronecanCrc, SignatureSeedIsEightLittleEndianBytes) {
  const uint64_t sig = dc::RawImu::kSignature;
  EXPECT_EQ(dc::crc16_add_signature(dc::kCrcInit, sig), reference_crc(le64(sig)));
}

// ---- float16 -------------------------------------------------------------------------------
TEST(DronecanFloat16, ConvertsKnownValues) {
  EXPECT_EQ(dc::float_to_half(1.0f), 0x3C00);
  EXPECT_EQ(dc::float_to_half(-2.0f), 0xC000);
  EXPECT_EQ(dc::float_to_half(65504.0f), 0x7BFF);
  EXPECT_EQ(dc::float_to_half(std::ldexp(1.0f, -14)), 0x0400);  // smallest normal
  EXPECT_EQ(dc::float_to_half(std::ldexp(1.0f, -24)), 0x0001);  // smallest subnormal
  EXPECT_EQ(dc::float_to_half(1.0f / 3.0f), 0x3555);
  EXPECT_EQ(dc::float_to_half(-0.0f), 0x8000);
  EXPECT_EQ(dc::float_to_half(std::numeric_limits<float>::infinity()), 0x7C00);
  EXPECT_EQ(dc::float_to_half(-std::numeric_limits<float>::infinity()), 0xFC00);
  const uint16_t nan = dc::float_to_half(std::numeric_limits<float>::quiet_NaN());
  EXPECT_EQ(nan & 0x7C00, 0x7C00);
  EXPECT_NE(nan & 0x03FF, 0);
  EXPECT_TRUE(std::isnan(dc::half_to_float(0x7E00)));
  EXPECT_EQ(dc::half_to_float(0x3C00), 1.0f);
  EXPECT_EQ(dc::half_to_float(0x0001), std::ldexp(1.0f, -24));
}

TEST(DronecanFloat16, EveryFiniteHalfRoundTripsExactly) {
  for (uint32_t h = 0; h <= 0xFFFF; ++h) {
    if ((h & 0x7C00) == 0x7C00) continue;  // inf / NaN
    const float f = dc::half_to_float(static_cast<uint16_t>(h));
    ASSERT_EQ(dc::float_to_half(f), h) << "half 0x" << std::hex << h;
  }
}

TEST(DronecanFloat16, MidpointsRoundToEven) {
  int checked = 0;
  for (uint32_t h = 0; h < 0x7BFF; ++h) {  // positive finite, h and h+1 both finite
    const float a = dc::half_to_float(static_cast<uint16_t>(h));
    const float b = dc::half_to_float(static_cast<uint16_t>(h + 1));
    const float mid = a + (b - a) / 2.0f;  // exact: halves have 11 significant bits
    const uint16_t even = (h % 2 == 0) ? static_cast<uint16_t>(h) : static_cast<uint16_t>(h + 1);
    ASSERT_EQ(dc::float_to_half(mid), even) << "between 0x" << std::hex << h;
    // Just above / below the midpoint go to the nearer neighbour.
    ASSERT_EQ(dc::float_to_half(std::nextafter(mid, b)), h + 1);
    ASSERT_EQ(dc::float_to_half(std::nextafter(mid, a)), h);
    ++checked;
  }
  EXPECT_GT(checked, 30000);
}

TEST(DronecanFloat16, OverflowIsInfinityButSaturatedFieldsClamp) {
  EXPECT_EQ(dc::float_to_half(65520.0f), 0x7C00);   // midpoint 65504..inf rounds up to inf
  EXPECT_EQ(dc::float_to_half(65519.0f), 0x7BFF);
  EXPECT_EQ(dc::float_to_half(1e9f), 0x7C00);
  EXPECT_EQ(dc::float_to_half_saturated(1e9f), 0x7BFF);
  EXPECT_EQ(dc::float_to_half_saturated(-1e9f), 0xFBFF);
  EXPECT_EQ(dc::float_to_half_saturated(std::numeric_limits<float>::infinity()), 0x7C00);
}

TEST(DronecanFloat16, TinyValuesUnderflowToSignedZero) {
  EXPECT_EQ(dc::float_to_half(std::ldexp(1.0f, -26)), 0x0000);
  EXPECT_EQ(dc::float_to_half(-std::ldexp(1.0f, -26)), 0x8000);
  EXPECT_EQ(dc::float_to_half(std::ldexp(1.0f, -25)), 0x0000);        // tie -> even (0)
  EXPECT_EQ(dc::float_to_half(std::ldexp(1.5f, -25)), 0x0001);
}

// ---- IDs and tail --------------------------------------------------------------------------
TEST(DronecanId, NodeStatusIdFollowsBitLayout) {
  // priority 16 -> bits 28..24 = 0x10; DTID 341 = 0x155 -> bits 23..8; node 10 -> 0x0A.
  EXPECT_EQ(dc::make_message_id(16, 341, 10), 0x1001550Au);
  const dc::CanId c = dc::parse_id(0x1001550A);
  EXPECT_EQ(c.priority, 16);
  EXPECT_EQ(c.data_type_id, 341);
  EXPECT_FALSE(c.service);
  EXPECT_EQ(c.source_node, 10);
}

TEST(DronecanId, MessageAndServiceIdsRoundTrip) {
  for (uint8_t prio : {uint8_t{0}, uint8_t{8}, uint8_t{31}}) {
    for (uint16_t dtid : {uint16_t{0}, uint16_t{1003}, uint16_t{20200}, uint16_t{65535}}) {
      const dc::CanId c = dc::parse_id(dc::make_message_id(prio, dtid, 127));
      EXPECT_EQ(c.priority, prio);
      EXPECT_EQ(c.data_type_id, dtid);
      EXPECT_EQ(c.source_node, 127);
      EXPECT_FALSE(c.service);
    }
  }
  const uint32_t sid = dc::make_service_id(30, 1, true, 42, 7);  // GetNodeInfo request
  EXPECT_LT(sid, 1u << 29);
  const dc::CanId s = dc::parse_id(sid);
  EXPECT_TRUE(s.service);
  EXPECT_TRUE(s.request);
  EXPECT_EQ(s.data_type_id, 1);
  EXPECT_EQ(s.destination_node, 42);
  EXPECT_EQ(s.source_node, 7);
  EXPECT_EQ(s.priority, 30);
}

TEST(DronecanTail, BitsFollowSpec) {
  EXPECT_EQ(dc::make_tail(true, true, false, 5), 0xC5);
  EXPECT_EQ(dc::make_tail(true, false, false, 31), 0x9F);
  EXPECT_EQ(dc::make_tail(false, true, true, 0), 0x60);
  EXPECT_EQ(dc::make_tail(false, false, false, 33), 0x01);  // transfer ID is 5 bits
  const dc::Tail t = dc::parse_tail(0xA3);
  EXPECT_TRUE(t.start);
  EXPECT_FALSE(t.end);
  EXPECT_TRUE(t.toggle);
  EXPECT_EQ(t.transfer_id, 3);
}

// ---- bit packing ---------------------------------------------------------------------------
TEST(DronecanBits, NodeStatusSingleFrameGolden) {
  // uptime 0x12345678 LE = 78 56 34 12; byte 4 = health(1)<<6 | mode(2)<<3 | sub_mode(3) = 0x53;
  // vendor 0xABCD LE = CD AB; tail start|end|tid 5 = 0xC5. 8 bytes, classic single frame.
  dc::NodeStatus ns;
  ns.uptime_sec = 0x12345678;
  ns.health = 1;
  ns.mode = 2;
  ns.sub_mode = 3;
  ns.vendor_specific_status_code = 0xABCD;
  auto frames = frames_of(ns, dc::Wire::kClassic, 10, 5);
  ASSERT_EQ(frames.size(), 1u);
  const uint8_t expect[] = {0x78, 0x56, 0x34, 0x12, 0x53, 0xCD, 0xAB, 0xC5};
  ASSERT_EQ(frames[0].len, 8);
  EXPECT_EQ(std::memcmp(frames[0].data.data(), expect, 8), 0);
  EXPECT_EQ(frames[0].id, (8u << 24) | (341u << 8) | 10u);
  EXPECT_FALSE(frames[0].fd);
}

TEST(DronecanBits, RawCommandInt14Golden) {
  // cmd {1, -1}: 1 -> bytes 01, 6 bits 000000; -1 (0x3FFF) -> byte FF, 6 bits 111111,
  // written MSB first: 00000001 000000|11 111111|11 1111|0000 = 01 03 FF F0 (TAO: no length).
  dc::EscRawCommand c;
  c.count = 2;
  c.cmd[0] = 1;
  c.cmd[1] = -1;
  const auto p = payload_of(c, dc::Wire::kClassic);
  EXPECT_EQ(p, (std::vector<uint8_t>{0x01, 0x03, 0xFF, 0xF0}));
  // FD: a 5-bit length prefix (2 = 00010) comes first.
  const auto pf = payload_of(c, dc::Wire::kFd);
  ASSERT_EQ(pf.size(), 5u);  // 5 + 28 = 33 bits
  EXPECT_EQ(pf[0] >> 3, 2);
}

TEST(DronecanBits, RandomWidthsRoundTrip) {
  std::mt19937_64 rng(11);
  std::vector<std::pair<uint64_t, unsigned>> fields;
  std::array<uint8_t, 300 * 8> buf{};  // 300 fields of <= 64 bits
  dc::BitWriter w(buf);
  for (int i = 0; i < 300; ++i) {
    const unsigned bits = 1 + static_cast<unsigned>(rng() % 64);
    uint64_t v = rng();
    if (bits < 64) v &= (1ULL << bits) - 1;
    fields.emplace_back(v, bits);
    w.put_uint(v, bits);
  }
  ASSERT_FALSE(w.overflow());
  dc::BitReader r(std::span<const uint8_t>(buf.data(), w.byte_count()));
  for (auto [v, bits] : fields) ASSERT_EQ(r.get_uint(bits), v) << bits;
  EXPECT_FALSE(r.underflow());
}

TEST(DronecanBits, SignedFieldsSignExtend) {
  std::array<uint8_t, 8> buf{};
  dc::BitWriter w(buf);
  w.put_int(-1, 14);
  w.put_int(-131072, 18);
  w.put_int(5, 5);
  dc::BitReader r(buf);
  EXPECT_EQ(r.get_int(14), -1);
  EXPECT_EQ(r.get_int(18), -131072);
  EXPECT_EQ(r.get_int(5), 5);
}

TEST(DronecanBits, WriterAndReaderStopAtTheirSpan) {
  std::array<uint8_t, 4> buf{};
  std::array<uint8_t, 6> guard{};
  dc::BitWriter w(std::span<uint8_t>(buf.data(), 2));
  w.put_uint(0xFFFF, 16);
  EXPECT_FALSE(w.overflow());
  w.put_uint(1, 1);
  EXPECT_TRUE(w.overflow());
  EXPECT_EQ(buf[2], 0);
  dc::BitReader r(std::span<const uint8_t>(guard.data(), 1));
  r.get_uint(8);
  EXPECT_FALSE(r.underflow());
  EXPECT_EQ(r.get_uint(3), 0u);
  EXPECT_TRUE(r.underflow());
}

// ---- transfer encoding ---------------------------------------------------------------------
TEST(DronecanTransfer, ClassicMultiFrameLayoutAndCrc) {
  dc::EscStatus st;
  st.error_count = 7;
  st.voltage = 16.8f;
  st.current = 3.5f;
  st.temperature = 300.0f;
  st.rpm = -12345;
  st.power_rating_pct = 42;
  st.esc_index = 2;
  const auto p = payload_of(st, dc::Wire::kClassic);
  ASSERT_EQ(p.size(), 14u);  // 110 bits
  const auto frames = frames_of(st, dc::Wire::kClassic, 20, 9);
  ASSERT_EQ(frames.size(), 3u);  // 2 CRC + 14 payload = 16 bytes -> 7 + 7 + 2
  std::vector<uint8_t> crc_in = le64(dc::EscStatus::kSignature);
  crc_in.insert(crc_in.end(), p.begin(), p.end());
  const uint16_t crc = reference_crc(crc_in);
  EXPECT_EQ(frames[0].data[0], crc & 0xFF);
  EXPECT_EQ(frames[0].data[1], crc >> 8);
  EXPECT_EQ(std::memcmp(&frames[0].data[2], p.data(), 5), 0);
  EXPECT_EQ(std::memcmp(&frames[1].data[0], p.data() + 5, 7), 0);
  EXPECT_EQ(std::memcmp(&frames[2].data[0], p.data() + 12, 2), 0);
  EXPECT_EQ(frames[0].len, 8);
  EXPECT_EQ(frames[1].len, 8);
  EXPECT_EQ(frames[2].len, 3);
  EXPECT_EQ(frames[0].data[7], 0x80 | 9);         // start, toggle 0
  EXPECT_EQ(frames[1].data[7], 0x20 | 9);         // toggle 1
  EXPECT_EQ(frames[2].data[2], 0x40 | 9);         // end, toggle 0
}

TEST(DronecanTransfer, FdSingleFrameIsPaddedToValidLength) {
  dc::EscRawCommand c;
  c.count = 5;  // 5 + 70 bits = 75 -> 10 bytes + tail = 11 -> 12-byte FD frame
  for (int i = 0; i < 5; ++i) c.cmd[i] = static_cast<int16_t>(1000 * i);
  const auto frames = frames_of(c, dc::Wire::kFd, 1, 3);
  ASSERT_EQ(frames.size(), 1u);
  EXPECT_TRUE(frames[0].fd);
  EXPECT_EQ(frames[0].len, 12);
  EXPECT_EQ(frames[0].data[10], 0);               // padding is zero
  EXPECT_EQ(frames[0].data[11], 0xC0 | 3);        // tail is the last byte
  EXPECT_EQ(round_trip(c, dc::Wire::kFd).cmd[4], 4000);
}

TEST(DronecanTransfer, RawImuIsSevenClassicFramesOrOneFdFrame) {
  dc::RawImu imu;
  EXPECT_EQ(payload_of(imu, dc::Wire::kClassic).size(), 47u);
  EXPECT_EQ(frames_of(imu, dc::Wire::kClassic).size(), 7u);
  const auto fd = frames_of(imu, dc::Wire::kFd);
  ASSERT_EQ(fd.size(), 1u);
  EXPECT_EQ(fd[0].len, 64);
}

TEST(DronecanTransfer, FdMultiFrameCrcCoversLastFramePadding) {
  std::vector<uint8_t> p(100);
  for (std::size_t i = 0; i < p.size(); ++i) p[i] = static_cast<uint8_t>(i * 7 + 1);
  const auto frames = frames_of_payload(p, dc::Wire::kFd, dc::RawImu::kDataTypeId,
                                        dc::RawImu::kSignature, 10, 1);
  ASSERT_EQ(frames.size(), 2u);  // 102 bytes = 63 + 39; 39 + tail = 40 -> 48, 8 padding
  EXPECT_EQ(frames[0].len, 64);
  EXPECT_EQ(frames[1].len, 48);
  std::vector<uint8_t> crc_in = le64(dc::RawImu::kSignature);
  crc_in.insert(crc_in.end(), p.begin(), p.end());
  crc_in.insert(crc_in.end(), 8, 0);
  const uint16_t crc = reference_crc(crc_in);
  EXPECT_EQ(frames[0].data[0] | (frames[0].data[1] << 8), crc);
  Rx rx;
  rx.feed(frames);
  ASSERT_EQ(rx.completed, 1);
  ASSERT_EQ(rx.payload.size(), 108u);  // payload + padding, as a receiver sees it
  EXPECT_TRUE(std::equal(p.begin(), p.end(), rx.payload.begin()));
}

TEST(DronecanTransfer, FdLengthsAreTheDlcSet) {
  std::vector<std::size_t> valid;
  for (std::size_t n = 0; n <= 70; ++n) {
    if (dc::is_valid_fd_length(n)) valid.push_back(n);
  }
  EXPECT_EQ(valid, (std::vector<std::size_t>{0, 1, 2, 3, 4, 5, 6, 7, 8, 12, 16, 20, 24, 32, 48, 64}));
  EXPECT_EQ(dc::fd_round_up(9), 12u);
  EXPECT_EQ(dc::fd_round_up(33), 48u);
  EXPECT_EQ(dc::fd_round_up(49), 64u);
  EXPECT_EQ(dc::fd_round_up(8), 8u);
}

TEST(DronecanTransfer, EncoderRefusesBadInputsByName) {
  std::vector<uint8_t> big(dc::kMaxPayload + 1);
  std::vector<CanFrame> out(dc::kMaxFramesPerTransfer + 5);
  dc::TransferHeader h{16, 1003, 0, 10, 0};
  auto r = dc::encode_transfer(h, big, dc::Wire::kClassic, 0, out);
  ASSERT_FALSE(r.has_value());
  EXPECT_EQ(r.error(), dc::EncodeError::kPayloadTooLong);
  std::vector<uint8_t> p(20);
  auto r2 = dc::encode_transfer(h, p, dc::Wire::kClassic, 0, std::span<CanFrame>(out.data(), 2));
  ASSERT_FALSE(r2.has_value());
  EXPECT_EQ(r2.error(), dc::EncodeError::kOutputTooSmall);
  h.source_node = 200;
  auto r3 = dc::encode_transfer(h, p, dc::Wire::kClassic, 0, out);
  ASSERT_FALSE(r3.has_value());
  EXPECT_EQ(r3.error(), dc::EncodeError::kBadHeader);
  EXPECT_STRNE(dc::encode_error_name(r3.error()), "?");
}

// ---- typed round trips ---------------------------------------------------------------------
TEST(DronecanMessages, RawImuRoundTripsOnBothWires) {
  dc::RawImu m;
  m.timestamp_us = 0x00ABCDEF012345ULL;
  m.integration_interval_s = 0.001f;
  m.rate_gyro_latest = {0.5f, -0.25f, 3.0f};
  m.rate_gyro_integral = {0.0005f, -0.00025f, 0.003f};
  m.accelerometer_latest = {0.125f, -0.5f, -9.8125f};
  m.accelerometer_integral = {1e-4f, -5e-4f, -9.81e-3f};
  m.covariance_len = 3;
  m.covariance = {0.01f, 0.02f, 0.03f};
  for (dc::Wire w : kWires) {
    const dc::RawImu o = round_trip(m, w);
    EXPECT_EQ(o.timestamp_us, m.timestamp_us);
    EXPECT_EQ(o.integration_interval_s, m.integration_interval_s);
    EXPECT_EQ(o.rate_gyro_latest, m.rate_gyro_latest);        // exactly representable in f16
    EXPECT_EQ(o.rate_gyro_integral, m.rate_gyro_integral);    // f32 is exact
    EXPECT_EQ(o.accelerometer_latest, m.accelerometer_latest);
    EXPECT_EQ(o.accelerometer_integral, m.accelerometer_integral);
    ASSERT_EQ(o.covariance_len, 3);
    EXPECT_NEAR(o.covariance[2], 0.03f, 1e-4f);
  }
}

TEST(DronecanMessages, MagneticFieldRoundTripsOnBothWires) {
  dc::MagneticFieldStrength2 m;
  m.sensor_id = 3;
  m.magnetic_field_ga = {0.21f, -0.05f, 0.43f};
  for (dc::Wire w : kWires) {
    const auto o = round_trip(m, w);
    EXPECT_EQ(o.sensor_id, 3);
    EXPECT_EQ(o.covariance_len, 0);
    for (int i = 0; i < 3; ++i) EXPECT_NEAR(o.magnetic_field_ga[i], m.magnetic_field_ga[i], 2e-4f);
  }
  EXPECT_EQ(frames_of(m, dc::Wire::kClassic).size(), 1u);  // 7 bytes: single classic frame
}

TEST(DronecanMessages, EscRawCommandRoundTripsAndSaturates) {
  dc::EscRawCommand m;
  m.count = 4;
  m.cmd = {0, 8191, -8192, 4000};
  for (dc::Wire w : kWires) {
    const auto o = round_trip(m, w);
    ASSERT_EQ(o.count, 4);
    for (int i = 0; i < 4; ++i) EXPECT_EQ(o.cmd[i], m.cmd[i]);
  }
  m.cmd[0] = 10000;   // beyond int14: DSDL "saturated" cast mode
  m.cmd[1] = -9000;
  const auto o = round_trip(m, dc::Wire::kClassic);
  EXPECT_EQ(o.cmd[0], 8191);
  EXPECT_EQ(o.cmd[1], -8192);
  EXPECT_EQ(frames_of(m, dc::Wire::kClassic).size(), 1u);  // 4 ESCs = 56 bits: one frame
}

TEST(DronecanMessages, EscStatusRoundTripsOnBothWires) {
  dc::EscStatus m;
  m.error_count = 0xDEADBEEF;
  m.voltage = 16.75f;
  m.current = -2.5f;
  m.temperature = 310.0f;
  m.rpm = -131072;
  m.power_rating_pct = 127;
  m.esc_index = 31;
  for (dc::Wire w : kWires) {
    const auto o = round_trip(m, w);
    EXPECT_EQ(o.error_count, m.error_count);
    EXPECT_EQ(o.voltage, m.voltage);
    EXPECT_EQ(o.current, m.current);
    EXPECT_EQ(o.temperature, m.temperature);
    EXPECT_EQ(o.rpm, m.rpm);
    EXPECT_EQ(o.power_rating_pct, 127);
    EXPECT_EQ(o.esc_index, 31);
  }
}

TEST(DronecanMessages, NodeStatusRoundTripsOnBothWires) {
  dc::NodeStatus m;
  m.uptime_sec = 86400;
  m.health = dc::NodeStatus::kHealthCritical;
  m.mode = dc::NodeStatus::kModeOffline;
  m.sub_mode = 5;
  m.vendor_specific_status_code = 0x1234;
  for (dc::Wire w : kWires) {
    const auto o = round_trip(m, w);
    EXPECT_EQ(o.uptime_sec, 86400u);
    EXPECT_EQ(o.health, 3);
    EXPECT_EQ(o.mode, 7);
    EXPECT_EQ(o.sub_mode, 5);
    EXPECT_EQ(o.vendor_specific_status_code, 0x1234);
  }
}

TEST(DronecanMessages, RangeMeasurementIsFifteenBytesAndRoundTrips) {
  dc::RangeMeasurement m;
  m.timestamp_us = 123456789;
  m.sensor_id = 1;
  m.fixed_axis_roll_pitch_yaw = {0, -6, 15};  // pitch -90 deg (pointing down): -6 * pi/12
  m.orientation_defined = true;
  m.field_of_view = 0.5f;
  m.sensor_type = dc::RangeMeasurement::kSensorLidar;
  m.reading_type = dc::RangeMeasurement::kReadingValid;
  m.range = 2.25f;
  EXPECT_EQ(payload_of(m, dc::Wire::kClassic).size(), 15u);
  for (dc::Wire w : kWires) {
    const auto o = round_trip(m, w);
    EXPECT_EQ(o.timestamp_us, m.timestamp_us);
    EXPECT_EQ(o.fixed_axis_roll_pitch_yaw, m.fixed_axis_roll_pitch_yaw);
    EXPECT_TRUE(o.orientation_defined);
    EXPECT_EQ(o.field_of_view, 0.5f);
    EXPECT_EQ(o.sensor_type, m.sensor_type);
    EXPECT_EQ(o.reading_type, m.reading_type);
    EXPECT_EQ(o.range, 2.25f);
  }
}

TEST(DronecanMessages, FlowMeasurementIsTwentyOneBytesAndRoundTrips) {
  dc::FlowMeasurement m;
  m.integration_interval = 0.02f;
  m.rate_gyro_integral = {0.001f, -0.002f};
  m.flow_integral = {0.0123f, -0.0456f};
  m.quality = 200;
  EXPECT_EQ(payload_of(m, dc::Wire::kClassic).size(), 21u);
  for (dc::Wire w : kWires) {
    const auto o = round_trip(m, w);
    EXPECT_EQ(o.integration_interval, m.integration_interval);
    EXPECT_EQ(o.rate_gyro_integral, m.rate_gyro_integral);
    EXPECT_EQ(o.flow_integral, m.flow_integral);
    EXPECT_EQ(o.quality, 200);
  }
}

TEST(DronecanMessages, RcInputCarriesSixChannelsOnBothWires) {
  dc::RcInput m;
  m.status = dc::RcInput::kStatusQualityValid;
  m.quality = 230;
  m.id = 2;
  m.count = 6;
  m.rcin = {1500, 1500, 1000, 1500, 2000, 1250};
  for (dc::Wire w : kWires) {
    const auto o = round_trip(m, w);
    EXPECT_EQ(o.status, 1);
    EXPECT_EQ(o.quality, 230);
    EXPECT_EQ(o.id, 2);
    ASSERT_EQ(o.count, 6);
    for (int i = 0; i < 6; ++i) EXPECT_EQ(o.rcin[i], m.rcin[i]);
  }
  // 28 + 72 bits = 100 -> 13 bytes classic (TAO); FD adds a 6-bit count.
  EXPECT_EQ(payload_of(m, dc::Wire::kClassic).size(), 13u);
  EXPECT_EQ(payload_of(m, dc::Wire::kFd).size(), 14u);
}

TEST(DronecanMessages, BatteryInfoRoundTripsOnBothWires) {
  dc::BatteryInfo m;
  m.temperature = 298.0f;
  m.voltage = 15.5f;
  m.current = 7.25f;
  m.average_power_10sec = 112.0f;
  m.remaining_capacity_wh = 60.0f;
  m.full_charge_capacity_wh = 74.0f;
  m.hours_to_full_charge = 0.0f;
  m.status_flags = dc::BatteryInfo::kFlagInUse | dc::BatteryInfo::kFlagBmsError;
  m.state_of_health_pct = dc::BatteryInfo::kStateOfHealthUnknown;
  m.state_of_charge_pct = 81;
  m.state_of_charge_pct_stdev = 5;
  m.battery_id = 0;
  m.model_instance_id = 0xDEADBEEF;
  m.model_name_len = 4;
  m.model_name = {'S', 'I', 'T', 'L'};
  for (dc::Wire w : kWires) {
    const auto o = round_trip(m, w);
    EXPECT_EQ(o.temperature, 298.0f);
    EXPECT_EQ(o.voltage, 15.5f);
    EXPECT_EQ(o.current, 7.25f);
    EXPECT_EQ(o.average_power_10sec, 112.0f);
    EXPECT_EQ(o.remaining_capacity_wh, 60.0f);
    EXPECT_EQ(o.full_charge_capacity_wh, 74.0f);
    EXPECT_EQ(o.status_flags, m.status_flags);
    EXPECT_EQ(o.state_of_health_pct, 127);
    EXPECT_EQ(o.state_of_charge_pct, 81);
    EXPECT_EQ(o.state_of_charge_pct_stdev, 5);
    EXPECT_EQ(o.model_instance_id, 0xDEADBEEFu);
    ASSERT_EQ(o.model_name_len, 4);
    EXPECT_EQ(o.model_name[3], 'L');
  }
  // 7 x 16 + 11 + 3 x 7 + 8 + 32 = 184 bits = 23 bytes, + 4 name bytes (TAO); FD adds a 5-bit
  // length prefix: 184 + 5 + 32 = 221 bits = 28 bytes, padded to the FD length 32 by the
  // transfer, not by the payload.
  EXPECT_EQ(payload_of(m, dc::Wire::kClassic).size(), 27u);
  EXPECT_EQ(payload_of(m, dc::Wire::kFd).size(), 28u);
  // The flags' 11 bits and the 7-bit percentages saturate.
  m.status_flags = 0xFFFF;
  m.state_of_charge_pct = 200;
  const auto o = round_trip(m, dc::Wire::kClassic);
  EXPECT_EQ(o.status_flags, 0x7FF);
  EXPECT_EQ(o.state_of_charge_pct, 127);
}

TEST(DronecanDecode, BatteryInfoRefusesShortAndOverlongNames) {
  dc::BatteryInfo m;
  auto p = payload_of(m, dc::Wire::kClassic);   // 23 bytes, no name
  ASSERT_EQ(p.size(), 23u);
  p.pop_back();
  auto st = dc::decode(p, dc::Wire::kClassic, m);
  ASSERT_FALSE(st.has_value());
  EXPECT_EQ(st.error().code, dc::DecodeErrorCode::kTooShort);
  EXPECT_STREQ(st.error().type_name, "uavcan.equipment.power.BatteryInfo");
  p = payload_of(m, dc::Wire::kClassic);
  p.resize(23 + 32, 'x');   // 32 name bytes: the array holds at most 31
  st = dc::decode(p, dc::Wire::kClassic, m);
  ASSERT_FALSE(st.has_value());
  EXPECT_EQ(st.error().code, dc::DecodeErrorCode::kTooLong);
  p.resize(23 + 31);
  EXPECT_TRUE(dc::decode(p, dc::Wire::kClassic, m).has_value());
  EXPECT_EQ(m.model_name_len, 31);
}

TEST(DronecanMessages, TimestampIsTruncatedTo56Bits) {
  dc::RawImu m;
  m.timestamp_us = 0xFF00000000000001ULL;
  EXPECT_EQ(round_trip(m, dc::Wire::kFd).timestamp_us, 1u);
}

// ---- decode errors -------------------------------------------------------------------------
TEST(DronecanDecode, RejectsWrongLengthsNamingTheType) {
  dc::NodeStatus ns;
  auto p = payload_of(ns, dc::Wire::kClassic);
  p.pop_back();
  auto st = dc::decode(p, dc::Wire::kClassic, ns);
  ASSERT_FALSE(st.has_value());
  EXPECT_EQ(st.error().code, dc::DecodeErrorCode::kTooShort);
  EXPECT_STREQ(st.error().type_name, "uavcan.protocol.NodeStatus");
  EXPECT_EQ(st.error().got_bytes, 6u);
  p.push_back(0);
  p.push_back(0);
  st = dc::decode(p, dc::Wire::kClassic, ns);
  ASSERT_FALSE(st.has_value());
  EXPECT_EQ(st.error().code, dc::DecodeErrorCode::kTooLong);

  dc::EscStatus es;
  std::vector<uint8_t> short_es(10);
  auto st2 = dc::decode(short_es, dc::Wire::kFd, es);
  ASSERT_FALSE(st2.has_value());
  EXPECT_STREQ(st2.error().type_name, "uavcan.equipment.esc.Status");
}

TEST(DronecanDecode, TailArrayWithLeftoverByteIsTooLong) {
  dc::EscRawCommand c;
  std::vector<uint8_t> eight(8, 0);  // 64 bits = 4 x 14 + 8 spare bits: not a valid TAO length
  auto st = dc::decode(eight, dc::Wire::kClassic, c);
  ASSERT_FALSE(st.has_value());
  EXPECT_EQ(st.error().code, dc::DecodeErrorCode::kTooLong);
  std::vector<uint8_t> seven(7, 0);
  EXPECT_TRUE(dc::decode(seven, dc::Wire::kClassic, c).has_value());
  EXPECT_EQ(c.count, 4);
}

TEST(DronecanDecode, FdArrayPrefixBeyondMaximumIsRejected) {
  std::array<uint8_t, 40> buf{};
  dc::BitWriter w(buf);
  w.put_uint(21, 5);  // RawCommand allows <= 20
  for (int i = 0; i < 21; ++i) w.put_int(0, 14);
  dc::EscRawCommand c;
  auto st = dc::decode(std::span<const uint8_t>(buf.data(), w.byte_count()), dc::Wire::kFd, c);
  ASSERT_FALSE(st.has_value());
  EXPECT_EQ(st.error().code, dc::DecodeErrorCode::kArrayTooLong);
  EXPECT_STREQ(st.error().type_name, "uavcan.equipment.esc.RawCommand");
}

TEST(DronecanDecode, FdPaddingMustBeZeroAndShort) {
  dc::NodeStatus ns;
  auto p = payload_of(ns, dc::Wire::kFd);
  p.resize(p.size() + 4, 0);
  EXPECT_TRUE(dc::decode(p, dc::Wire::kFd, ns).has_value());
  p.back() = 1;
  auto st = dc::decode(p, dc::Wire::kFd, ns);
  ASSERT_FALSE(st.has_value());
  EXPECT_EQ(st.error().code, dc::DecodeErrorCode::kNonZeroPadding);
  p.back() = 0;
  p.resize(p.size() + 16, 0);
  st = dc::decode(p, dc::Wire::kFd, ns);
  ASSERT_FALSE(st.has_value());
  EXPECT_EQ(st.error().code, dc::DecodeErrorCode::kTooLong);
}

// ---- reassembly ----------------------------------------------------------------------------
TEST(DronecanRx, RandomisedPayloadsRoundTripOnBothWires) {
  std::mt19937 rng(2024);
  dc::Reassembler r;
  for (int trial = 0; trial < 400; ++trial) {
    std::vector<uint8_t> p(rng() % (dc::kMaxPayload + 1));
    for (auto& b : p) b = static_cast<uint8_t>(rng());
    const dc::Wire wire = (rng() & 1) ? dc::Wire::kFd : dc::Wire::kClassic;
    const uint8_t src = static_cast<uint8_t>(1 + rng() % 127);
    const uint8_t tid = static_cast<uint8_t>(rng() % 32);
    const auto frames = frames_of_payload(p, wire, dc::FlowMeasurement::kDataTypeId,
                                          dc::FlowMeasurement::kSignature, src, tid);
    int done = 0;
    for (std::size_t i = 0; i < frames.size(); ++i) {
      dc::Transfer t;
      const auto res = r.accept(frames[i], 1000 + static_cast<uint64_t>(i), t);
      ASSERT_NE(res, dc::RxResult::kRejected) << dc::rx_error_name(r.last_error());
      if (res == dc::RxResult::kComplete) {
        ++done;
        ASSERT_GE(t.payload.size(), p.size());
        ASSERT_LE(t.payload.size(), p.size() + dc::kMaxFdPadding);
        EXPECT_TRUE(std::equal(p.begin(), p.end(), t.payload.begin()));
        EXPECT_EQ(t.source_node, src);
        EXPECT_EQ(t.transfer_id, tid);
        EXPECT_EQ(t.fd, wire == dc::Wire::kFd);
      }
    }
    ASSERT_EQ(done, 1);
  }
  EXPECT_EQ(r.stats().total_rejected(), 0u);
  EXPECT_EQ(r.busy_slots(), 0u);
}

TEST(DronecanRx, TransferIdWrapsAfter31) {
  dc::TransferIdCounter tid;
  Rx rx;
  std::vector<uint8_t> seen;
  dc::RawImu imu;
  for (int i = 0; i < 70; ++i) {
    const uint8_t t = tid.next();
    seen.push_back(t);
    rx.feed(frames_of(imu, dc::Wire::kClassic, 10, t), 1000 + 100 * static_cast<uint64_t>(i));
    EXPECT_EQ(rx.last.transfer_id, t);
  }
  EXPECT_EQ(rx.completed, 70);
  EXPECT_EQ(seen[31], 31);
  EXPECT_EQ(seen[32], 0);
  EXPECT_EQ(seen[64], 0);
  EXPECT_EQ(rx.r.stats().total_rejected(), 0u);
}

TEST(DronecanRx, InterleavedTransfersFromTwoSourcesBothComplete) {
  dc::RawImu a, b;
  a.timestamp_us = 111;
  b.timestamp_us = 222;
  const auto fa = frames_of(a, dc::Wire::kClassic, 10, 4);
  const auto fb = frames_of(b, dc::Wire::kClassic, 11, 4);
  ASSERT_EQ(fa.size(), fb.size());
  dc::Reassembler r;
  std::vector<uint64_t> stamps;
  for (std::size_t i = 0; i < fa.size(); ++i) {
    for (const CanFrame* f : {&fa[i], &fb[i]}) {
      dc::Transfer t;
      if (r.accept(*f, 10 + i, t) == dc::RxResult::kComplete) {
        dc::RawImu o;
        ASSERT_TRUE(dc::decode_transfer(t, o).has_value());
        stamps.push_back(o.timestamp_us);
        EXPECT_EQ(t.source_node, o.timestamp_us == 111 ? 10 : 11);
      }
    }
  }
  EXPECT_EQ(stamps, (std::vector<uint64_t>{111, 222}));
  EXPECT_EQ(r.stats().total_rejected(), 0u);
}

TEST(DronecanRx, EmptyFrameAndOrphanContinuationCountAsBadTail) {
  dc::Reassembler r;
  dc::Transfer t;
  CanFrame empty;
  empty.id = dc::make_message_id(16, 341, 10);
  EXPECT_EQ(r.accept(empty, 0, t), dc::RxResult::kRejected);
  EXPECT_EQ(r.last_error(), dc::RxError::kBadTail);
  const auto frames = frames_of(dc::RawImu{}, dc::Wire::kClassic);
  EXPECT_EQ(r.accept(frames[2], 0, t), dc::RxResult::kRejected);  // start never seen
  EXPECT_EQ(r.stats().count(dc::RxError::kBadTail), 2u);
}

TEST(DronecanRx, ToggleErrorIsCountedAndDropsTheTransfer) {
  auto frames = frames_of(dc::RawImu{}, dc::Wire::kClassic);
  frames[2].data[7] ^= 0x20;  // third frame repeats the previous toggle
  Rx rx;
  rx.feed(frames);
  EXPECT_EQ(rx.completed, 0);
  EXPECT_GE(rx.r.stats().count(dc::RxError::kToggleError), 1u);
  EXPECT_EQ(rx.r.busy_slots(), 0u);
  // A first frame with toggle set is also a toggle error.
  auto single = frames_of(dc::NodeStatus{}, dc::Wire::kClassic);
  single[0].data[7] |= 0x20;
  rx.feed(single);
  EXPECT_EQ(rx.completed, 0);
}

TEST(DronecanRx, CorruptedPayloadIsCrcMismatch) {
  auto frames = frames_of(dc::RawImu{}, dc::Wire::kClassic);
  frames[3].data[1] ^= 0x04;
  Rx rx;
  rx.feed(frames);
  EXPECT_EQ(rx.completed, 0);
  EXPECT_EQ(rx.r.stats().count(dc::RxError::kCrcMismatch), 1u);
  EXPECT_EQ(rx.r.last_error(), dc::RxError::kCrcMismatch);
}

TEST(DronecanRx, InvalidLengthsAreWrongLength) {
  dc::Reassembler r;
  dc::Transfer t;
  auto one = frames_of(dc::NodeStatus{}, dc::Wire::kClassic)[0];
  one.len = 9;  // classic frames carry at most 8
  EXPECT_EQ(r.accept(one, 0, t), dc::RxResult::kRejected);
  auto fd = frames_of(dc::EscStatus{}, dc::Wire::kFd)[0];
  fd.len = 13;  // not a CAN FD DLC length
  EXPECT_EQ(r.accept(fd, 0, t), dc::RxResult::kRejected);
  auto multi = frames_of(dc::RawImu{}, dc::Wire::kClassic);
  multi[1].len = 7;  // middle frame not full
  multi[1].data[6] = multi[1].data[7];
  for (const auto& f : multi) r.accept(f, 1, t);
  auto first_short = frames_of(dc::RawImu{}, dc::Wire::kClassic)[0];
  first_short.len = 5;
  first_short.data[4] = first_short.data[7];
  EXPECT_EQ(r.accept(first_short, 2, t), dc::RxResult::kRejected);
  EXPECT_EQ(r.stats().count(dc::RxError::kWrongLength), 4u);
}

TEST(DronecanRx, UnknownDataTypeAndServiceFramesAreUnknownType) {
  dc::Reassembler r;
  dc::Transfer t;
  auto f = frames_of(dc::NodeStatus{}, dc::Wire::kClassic)[0];
  f.id = dc::make_message_id(16, 999, 10);
  EXPECT_EQ(r.accept(f, 0, t), dc::RxResult::kRejected);
  f.id = dc::make_service_id(16, 1, true, 1, 10);
  EXPECT_EQ(r.accept(f, 0, t), dc::RxResult::kRejected);
  EXPECT_EQ(r.stats().count(dc::RxError::kUnknownType), 2u);
  // A reassembler configured with a narrower table treats the others as unknown.
  static const dc::TypeInfo only_imu[] = {{1003, dc::RawImu::kSignature, dc::RawImu::kName}};
  dc::Reassembler narrow(only_imu);
  EXPECT_EQ(narrow.accept(frames_of(dc::NodeStatus{}, dc::Wire::kClassic)[0], 0, t),
            dc::RxResult::kRejected);
  EXPECT_EQ(narrow.last_error(), dc::RxError::kUnknownType);
}

TEST(DronecanRx, LateFrameTimesOutAndExpireFreesSlots) {
  auto frames = frames_of(dc::RawImu{}, dc::Wire::kClassic);
  dc::Reassembler r;
  r.set_transfer_timeout_us(1000);
  dc::Transfer t;
  EXPECT_EQ(r.accept(frames[0], 0, t), dc::RxResult::kInProgress);
  EXPECT_EQ(r.accept(frames[1], 500, t), dc::RxResult::kInProgress);
  EXPECT_EQ(r.accept(frames[2], 2000, t), dc::RxResult::kRejected);
  EXPECT_EQ(r.last_error(), dc::RxError::kTimeout);
  EXPECT_EQ(r.busy_slots(), 0u);
  EXPECT_EQ(r.accept(frames[0], 3000, t), dc::RxResult::kInProgress);
  r.expire(3500);
  EXPECT_EQ(r.busy_slots(), 1u);
  r.expire(5000);
  EXPECT_EQ(r.busy_slots(), 0u);
  EXPECT_EQ(r.stats().count(dc::RxError::kTimeout), 2u);
}

TEST(DronecanRx, AllSlotsBusyIsNoFreeSlot) {
  dc::Reassembler r;
  dc::Transfer t;
  for (uint8_t src = 1; src <= dc::kReassemblySlots; ++src) {
    EXPECT_EQ(r.accept(frames_of(dc::RawImu{}, dc::Wire::kClassic, src)[0], 10, t),
              dc::RxResult::kInProgress);
  }
  EXPECT_EQ(r.busy_slots(), dc::kReassemblySlots);
  const auto extra = frames_of(dc::RawImu{}, dc::Wire::kClassic, 100);
  EXPECT_EQ(r.accept(extra[0], 11, t), dc::RxResult::kRejected);
  EXPECT_EQ(r.last_error(), dc::RxError::kNoFreeSlot);
  // Single-frame transfers need no slot and still get through.
  EXPECT_EQ(r.accept(frames_of(dc::NodeStatus{}, dc::Wire::kClassic, 100)[0], 12, t),
            dc::RxResult::kComplete);
  // Once the stalled transfers are stale, a new one reclaims a slot.
  EXPECT_EQ(r.accept(extra[0], 10 + dc::kDefaultTransferTimeoutUs + 1, t),
            dc::RxResult::kInProgress);
}

TEST(DronecanRx, ContinuationWithOtherTransferIdIsMismatch) {
  const auto a = frames_of(dc::RawImu{}, dc::Wire::kClassic, 10, 1);
  const auto b = frames_of(dc::RawImu{}, dc::Wire::kClassic, 10, 2);
  dc::Reassembler r;
  dc::Transfer t;
  r.accept(a[0], 0, t);
  EXPECT_EQ(r.accept(b[1], 1, t), dc::RxResult::kRejected);
  EXPECT_EQ(r.last_error(), dc::RxError::kTransferIdMismatch);
  int complete = 0;  // the original transfer is unharmed
  for (std::size_t i = 1; i < a.size(); ++i) complete += r.accept(a[i], 2, t) == dc::RxResult::kComplete;
  EXPECT_EQ(complete, 1);
}

TEST(DronecanRx, RestartBeforeEndCountsInterrupted) {
  const auto a = frames_of(dc::RawImu{}, dc::Wire::kClassic, 10, 1);
  const auto b = frames_of(dc::RawImu{}, dc::Wire::kClassic, 10, 2);
  Rx rx;
  rx.feed({a[0], a[1]});
  rx.feed(b);
  EXPECT_EQ(rx.completed, 1);
  EXPECT_EQ(rx.last.transfer_id, 2);
  EXPECT_EQ(rx.r.stats().count(dc::RxError::kInterrupted), 1u);
}

TEST(DronecanRx, MixedClassicAndFdFramesInOneTransferAreWrongLength) {
  std::vector<uint8_t> p(100, 0x55);
  auto frames = frames_of_payload(p, dc::Wire::kClassic, 1003, dc::RawImu::kSignature, 10, 0);
  frames[1].fd = true;
  Rx rx;
  rx.feed(frames);
  EXPECT_EQ(rx.completed, 0);
  EXPECT_EQ(rx.r.stats().count(dc::RxError::kWrongLength), 1u);
}

TEST(DronecanRx, StatsLineNamesEveryReason) {
  dc::Reassembler r;
  dc::Transfer t;
  CanFrame empty;
  r.accept(empty, 0, t);
  std::array<char, 256> buf{};
  const std::size_t n = dc::format_stats(r.stats(), buf);
  const std::string line(buf.data(), n);
  EXPECT_NE(line.find("frames 1"), std::string::npos);
  EXPECT_NE(line.find("bad_tail 1"), std::string::npos);
  for (std::size_t i = 0; i < static_cast<std::size_t>(dc::RxError::kCount); ++i) {
    EXPECT_NE(line.find(dc::rx_error_name(static_cast<dc::RxError>(i))), std::string::npos);
  }
  std::array<char, 8> tiny{};
  EXPECT_EQ(dc::format_stats(r.stats(), tiny), 7u);  // truncated, NUL-terminated
  EXPECT_EQ(tiny[7], '\0');
}

// ---- signatures ----------------------------------------------------------------------------
namespace {
// UAVCAN v0 data type signature: CRC-64-WE (poly 0x42F0E1EBA9EA3693, init and xorout all ones)
// over "full.name\n" + normalised field lines; then for each nested compound field the running
// signature is extended with the nested type's signature and the previous value.
struct Crc64 {
  uint64_t crc;
  explicit Crc64(uint64_t extend_from = 0, bool extend = false)
      : crc(extend ? extend_from ^ ~0ULL : ~0ULL) {}
  void add(const std::string& s) {
    for (unsigned char b : s) add_byte(b);
  }
  void add_le(uint64_t v) {
    for (int i = 0; i < 8; ++i) add_byte(static_cast<uint8_t>(v >> (8 * i)));
  }
  void add_byte(uint8_t b) {
    crc ^= static_cast<uint64_t>(b) << 56;
    for (int i = 0; i < 8; ++i) {
      crc = (crc & (1ULL << 63)) ? (crc << 1) ^ 0x42F0E1EBA9EA3693ULL : crc << 1;
    }
  }
  uint64_t value() const { return crc ^ ~0ULL; }
};
struct Field {
  std::string line;
  uint64_t nested = 0;
};
uint64_t signature(const std::string& name, const std::vector<Field>& fields) {
  std::string text = name;
  for (const Field& f : fields) text += "\n" + f.line;
  Crc64 c;
  c.add(text);
  Crc64 s(c.value(), true);
  for (const Field& f : fields) {
    if (f.nested == 0) continue;
    const uint64_t prev = s.value();
    s.add_le(f.nested);
    s.add_le(prev);
  }
  return s.value();
}
}  // namespace

TEST(DronecanSignatures, MatchTheDsdlDefinitions) {
  const uint64_t ts = signature("uavcan.Timestamp", {{"truncated uint56 usec"}});
  const uint64_t orient = signature("uavcan.CoarseOrientation",
                                    {{"saturated int5[3] fixed_axis_roll_pitch_yaw"},
                                     {"saturated bool orientation_defined"}});
  EXPECT_EQ(signature("uavcan.protocol.NodeStatus",
                      {{"saturated uint32 uptime_sec"}, {"saturated uint2 health"},
                       {"saturated uint3 mode"}, {"saturated uint3 sub_mode"},
                       {"saturated uint16 vendor_specific_status_code"}}),
            dc::NodeStatus::kSignature);
  EXPECT_EQ(signature("uavcan.equipment.esc.RawCommand", {{"saturated int14[<=20] cmd"}}),
            dc::EscRawCommand::kSignature);
  EXPECT_EQ(signature("uavcan.equipment.esc.Status",
                      {{"saturated uint32 error_count"}, {"saturated float16 voltage"},
                       {"saturated float16 current"}, {"saturated float16 temperature"},
                       {"saturated int18 rpm"}, {"saturated uint7 power_rating_pct"},
                       {"saturated uint5 esc_index"}}),
            dc::EscStatus::kSignature);
  EXPECT_EQ(signature("uavcan.equipment.ahrs.MagneticFieldStrength2",
                      {{"saturated uint8 sensor_id"}, {"saturated float16[3] magnetic_field_ga"},
                       {"saturated float16[<=9] magnetic_field_covariance"}}),
            dc::MagneticFieldStrength2::kSignature);
  EXPECT_EQ(signature("uavcan.equipment.ahrs.RawIMU",
                      {{"uavcan.Timestamp timestamp", ts},
                       {"saturated float32 integration_interval"},
                       {"saturated float16[3] rate_gyro_latest"},
                       {"saturated float32[3] rate_gyro_integral"},
                       {"saturated float16[3] accelerometer_latest"},
                       {"saturated float32[3] accelerometer_integral"},
                       {"saturated float16[<=36] covariance"}}),
            dc::RawImu::kSignature);
  EXPECT_EQ(signature("uavcan.equipment.range_sensor.Measurement",
                      {{"uavcan.Timestamp timestamp", ts},
                       {"saturated uint8 sensor_id"},
                       {"uavcan.CoarseOrientation beam_orientation_in_body_frame", orient},
                       {"saturated float16 field_of_view"}, {"saturated uint5 sensor_type"},
                       {"saturated uint3 reading_type"}, {"saturated float16 range"}}),
            dc::RangeMeasurement::kSignature);
  EXPECT_EQ(signature("com.hex.equipment.flow.Measurement",
                      {{"saturated float32 integration_interval"},
                       {"saturated float32[2] rate_gyro_integral"},
                       {"saturated float32[2] flow_integral"}, {"saturated uint8 quality"}}),
            dc::FlowMeasurement::kSignature);
  EXPECT_EQ(signature("dronecan.sensors.rc.RCInput",
                      {{"saturated uint16 status"}, {"saturated uint8 quality"},
                       {"saturated uint4 id"}, {"saturated uint12[<=32] rcin"}}),
            dc::RcInput::kSignature);
  EXPECT_EQ(signature("uavcan.equipment.power.BatteryInfo",
                      {{"saturated float16 temperature"}, {"saturated float16 voltage"},
                       {"saturated float16 current"}, {"saturated float16 average_power_10sec"},
                       {"saturated float16 remaining_capacity_wh"},
                       {"saturated float16 full_charge_capacity_wh"},
                       {"saturated float16 hours_to_full_charge"}, {"saturated uint11 status_flags"},
                       {"saturated uint7 state_of_health_pct"}, {"saturated uint7 state_of_charge_pct"},
                       {"saturated uint7 state_of_charge_pct_stdev"}, {"saturated uint8 battery_id"},
                       // DSDL writes uint8[<32]; the normalised form is [<=31]
                       {"saturated uint32 model_instance_id"}, {"saturated uint8[<=31] model_name"}}),
            dc::BatteryInfo::kSignature);
}

TEST(DronecanSignatures, KnownTypesTableIsConsistent) {
  for (const dc::TypeInfo& t : dc::kKnownTypes) {
    const dc::TypeInfo* f = dc::find_known_type(t.data_type_id);
    ASSERT_NE(f, nullptr);
    EXPECT_EQ(f->signature, t.signature);
    for (const dc::TypeInfo& u : dc::kKnownTypes) {
      if (&u != &t) {
        EXPECT_NE(u.data_type_id, t.data_type_id);
      }
    }
  }
  EXPECT_EQ(dc::find_known_type(4242), nullptr);
  EXPECT_STREQ(dc::find_known_type(1140)->name, "dronecan.sensors.rc.RCInput");
}

// ---- robustness against garbage ------------------------------------------------------------
namespace {
template <typename M>
void fuzz_decoder(std::mt19937& rng, int& accepted) {
  for (int trial = 0; trial < 300; ++trial) {
    std::vector<uint8_t> in(rng() % (M::kMaxBytes + 20));
    for (auto& b : in) b = static_cast<uint8_t>(rng());
    for (dc::Wire w : kWires) {
      M m{};
      const auto st = dc::decode(in, w, m);
      if (!st.has_value()) {
        ASSERT_STREQ(st.error().type_name, M::kName);
        ASSERT_EQ(st.error().got_bytes, in.size());
        continue;
      }
      ++accepted;
      // Whatever decodes must be consistent with its own encoding length.
      const std::size_t n = payload_of(m, w).size();
      if (w == dc::Wire::kClassic) {
        ASSERT_EQ(n, in.size()) << M::kName;
      } else {
        ASSERT_LE(n, in.size()) << M::kName;
        ASSERT_GE(n + dc::kMaxFdPadding, in.size()) << M::kName;
      }
    }
  }
}
}  // namespace

TEST(DronecanDecode, RandomBytesAreDecodedOrRejectedNeverMisread) {
  std::mt19937 rng(99);
  int accepted = 0;
  fuzz_decoder<dc::RawImu>(rng, accepted);
  fuzz_decoder<dc::MagneticFieldStrength2>(rng, accepted);
  fuzz_decoder<dc::EscRawCommand>(rng, accepted);
  fuzz_decoder<dc::EscStatus>(rng, accepted);
  fuzz_decoder<dc::NodeStatus>(rng, accepted);
  fuzz_decoder<dc::RangeMeasurement>(rng, accepted);
  fuzz_decoder<dc::FlowMeasurement>(rng, accepted);
  fuzz_decoder<dc::RcInput>(rng, accepted);
  EXPECT_GT(accepted, 0);  // some random lengths are valid, so both paths ran
}

TEST(DronecanRx, RandomFramesAreAccountedForAndNeverCrash) {
  std::mt19937 rng(4242);
  dc::Reassembler r;
  r.set_transfer_timeout_us(500);
  const uint16_t ids[] = {1003, 1030, 341, 999, 20200};
  const uint8_t fd_lengths[] = {0, 1, 3, 8, 12, 13, 16, 48, 64};
  int complete = 0, rejected = 0;
  const int kFrames = 20000;
  for (int i = 0; i < kFrames; ++i) {
    CanFrame f;
    f.fd = (rng() & 1) != 0;
    f.len = f.fd ? fd_lengths[rng() % 9] : static_cast<uint8_t>(rng() % 10);
    f.id = dc::make_message_id(static_cast<uint8_t>(rng() % 32), ids[rng() % 5],
                               static_cast<uint8_t>(rng() % 4));
    for (auto& b : f.data) b = static_cast<uint8_t>(rng());
    if (f.len > 0 && (rng() % 4) != 0) {  // mostly plausible tails, so reassembly gets exercised
      f.data[f.len - 1] = dc::make_tail(rng() % 3 == 0, rng() % 3 == 0, rng() & 1,
                                        static_cast<uint8_t>(rng() % 2));
    }
    dc::Transfer t;
    const auto res = r.accept(f, static_cast<uint64_t>(i) * 10, t);
    if (res == dc::RxResult::kComplete) {
      ++complete;
      ASSERT_LE(t.payload.size(), dc::kMaxPayload);
    }
    if (res == dc::RxResult::kRejected) ++rejected;
  }
  EXPECT_EQ(r.stats().frames.value, static_cast<uint32_t>(kFrames));
  EXPECT_EQ(r.stats().transfers.value, static_cast<uint32_t>(complete));
  EXPECT_GE(r.stats().total_rejected(), static_cast<uint32_t>(rejected));
  EXPECT_GT(r.stats().count(dc::RxError::kUnknownType), 0u);
  EXPECT_GT(r.stats().count(dc::RxError::kWrongLength), 0u);
  EXPECT_GT(complete, 0);
  EXPECT_LE(r.busy_slots(), dc::kReassemblySlots);
}

TEST(DronecanDecode, DecodeAnyPicksTheTypeByDataTypeId) {
  dc::EscStatus st;
  st.esc_index = 3;
  st.rpm = 4200;
  Rx rx;
  rx.feed(frames_of(st, dc::Wire::kClassic, 23));
  ASSERT_EQ(rx.completed, 1);
  dc::AnyMessage any;
  ASSERT_TRUE(dc::decode_any(rx.last, any).has_value());
  ASSERT_TRUE(std::holds_alternative<dc::EscStatus>(any));
  EXPECT_EQ(std::get<dc::EscStatus>(any).rpm, 4200);
  EXPECT_EQ(std::get<dc::EscStatus>(any).esc_index, 3);
  dc::Transfer odd = rx.last;
  odd.data_type_id = 4242;
  const auto bad = dc::decode_any(odd, any);
  ASSERT_FALSE(bad.has_value());
  EXPECT_EQ(bad.error().code, dc::DecodeErrorCode::kUnknownType);
  EXPECT_TRUE(std::holds_alternative<std::monostate>(any));
  odd.data_type_id = dc::NodeStatus::kDataTypeId;  // 14 bytes are not a NodeStatus
  const auto wrong = dc::decode_any(odd, any);
  ASSERT_FALSE(wrong.has_value());
  EXPECT_STREQ(wrong.error().type_name, "uavcan.protocol.NodeStatus");
}

TEST(DronecanTransfer, FrameCountsAtTheBoundaries) {
  // classic: <= 7 bytes single; else CRC (2) + payload in 7-byte chunks
  EXPECT_EQ(dc::frames_needed(0, dc::Wire::kClassic), 1u);
  EXPECT_EQ(dc::frames_needed(7, dc::Wire::kClassic), 1u);
  EXPECT_EQ(dc::frames_needed(8, dc::Wire::kClassic), 2u);
  EXPECT_EQ(dc::frames_needed(12, dc::Wire::kClassic), 2u);
  EXPECT_EQ(dc::frames_needed(13, dc::Wire::kClassic), 3u);
  // FD: <= 63 single; else CRC + payload in 63-byte chunks
  EXPECT_EQ(dc::frames_needed(63, dc::Wire::kFd), 1u);
  EXPECT_EQ(dc::frames_needed(64, dc::Wire::kFd), 2u);
  EXPECT_EQ(dc::frames_needed(124, dc::Wire::kFd), 2u);
  EXPECT_EQ(dc::frames_needed(125, dc::Wire::kFd), 3u);
  EXPECT_EQ(dc::frames_needed(dc::kMaxPayload, dc::Wire::kClassic), dc::kMaxFramesPerTransfer);
  // and the encoder produces exactly that many, each reassembling to the payload
  for (std::size_t len : {std::size_t{7}, std::size_t{8}, std::size_t{13}, std::size_t{63}, std::size_t{64},
                          std::size_t{124}, std::size_t{125}, dc::kMaxPayload}) {
    std::vector<uint8_t> p(len, 0xA5);
    for (dc::Wire w : kWires) {
      const auto frames = frames_of_payload(p, w, dc::RawImu::kDataTypeId, dc::RawImu::kSignature, 10, 3);
      EXPECT_EQ(frames.size(), dc::frames_needed(len, w)) << len;
      for (const CanFrame& f : frames) {
        EXPECT_TRUE(w == dc::Wire::kFd ? dc::is_valid_fd_length(f.len) : f.len <= 8) << len;
      }
      Rx rx;
      rx.feed(frames);
      ASSERT_EQ(rx.completed, 1) << len;
      EXPECT_TRUE(std::equal(p.begin(), p.end(), rx.payload.begin())) << len;
    }
  }
}

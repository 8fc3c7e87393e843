// HIL link frames and lockstep devices (the QEMU end-to-end check is tests/board/hil_test.cpp).
#include <gtest/gtest.h>

#include <array>
#include <string>

#include "drivers/hil/hil.hpp"

namespace canopy::hil {
namespace {

Sample example() {
  Sample s;
  s.t_us = 123'456'789'012ull;
  s.gyro_rad_s = {0.1f, -0.2f, 0.3f};
  s.accel_m_s2 = {0.0f, 0.5f, -9.8f};
  s.sticks.roll = 0.25f;
  s.sticks.throttle = 0.5f;
  s.sticks.mode = hal::ModeSwitch::kAltitudeHold;
  s.sticks.arm = true;
  return s;
}

bool feed(SampleParser& p, std::span<const uint8_t> bytes) {
  bool done = false;
  for (uint8_t b : bytes) done = p.push(b) || done;
  return done;
}

TEST(HilFrames, SampleRoundTripsThroughTheParserAfterLeadingNoise) {
  std::array<uint8_t, kSampleBytes> f{};
  encode(example(), f);
  SampleParser p;
  const std::array<uint8_t, 5> noise{'#', ' ', 'o', 'k', '\n'};
  EXPECT_FALSE(feed(p, noise));
  ASSERT_TRUE(feed(p, f));
  const Sample& s = p.sample();
  EXPECT_EQ(s.t_us, example().t_us);
  EXPECT_EQ(s.gyro_rad_s, example().gyro_rad_s);
  EXPECT_EQ(s.accel_m_s2[2], -9.8f);
  EXPECT_EQ(s.sticks.mode, hal::ModeSwitch::kAltitudeHold);
  EXPECT_TRUE(s.sticks.arm);
  EXPECT_EQ(s.sticks.timestamp_us, s.t_us);
}

TEST(HilFrames, CorruptedSampleIsDroppedAndCountedThenTheNextOneParses) {
  std::array<uint8_t, kSampleBytes> f{};
  encode(example(), f);
  std::array<uint8_t, kSampleBytes> bad = f;
  bad[20] ^= 0x01;
  SampleParser p;
  EXPECT_FALSE(feed(p, bad));
  EXPECT_EQ(p.bad_frames(), 1u);
  EXPECT_TRUE(feed(p, f));
}

TEST(HilFrames, OutOfRangeModeByteIsRefused) {
  Sample s = example();
  std::array<uint8_t, kSampleBytes> f{};
  encode(s, f);
  f[50] = 9;   // no such mode; fix the checksum so only the mode is wrong
  uint8_t sum = 0;
  for (std::size_t i = 0; i + 1 < f.size(); ++i) sum = static_cast<uint8_t>(sum + f[i]);
  f[kSampleBytes - 1] = static_cast<uint8_t>(~sum);
  SampleParser p;
  EXPECT_FALSE(feed(p, f));
  EXPECT_EQ(p.bad_frames(), 1u);
}

TEST(HilFrames, MotorsRoundTripAndBadChecksumIsRejected) {
  Motors m;
  m.t_us = 42;
  m.output = {0.1f, 0.2f, 0.3f, 1.0f};
  m.armed = true;
  std::array<uint8_t, kMotorsBytes> f{};
  encode(m, f);
  Motors back;
  ASSERT_TRUE(decode(f, back));
  EXPECT_EQ(back.output, m.output);
  EXPECT_TRUE(back.armed);
  f[12] ^= 0x80;
  EXPECT_FALSE(decode(f, back));
}

TEST(HilFrames, AuxRoundTripsAndOnlyTheFlaggedSensorsAreFresh) {
  Aux a;
  a.has_range = true;
  a.has_flow = true;
  a.range = {2'000'000, 1.25f, true};
  a.flow.timestamp_us = 2'000'100;
  a.flow.integration_interval_s = 0.02f;
  a.flow.flow_integral_rad = {0.01f, -0.02f};
  a.flow.gyro_integral_rad = {0.003f, 0.004f};
  a.flow.quality = 200;
  std::array<uint8_t, kAuxBytes> f{};
  encode(a, f);
  SampleParser p;
  EXPECT_FALSE(feed(p, f));   // not a Sample
  Aux back;
  ASSERT_TRUE(p.take_aux(back));
  EXPECT_FALSE(p.take_aux(back));   // once
  EXPECT_FALSE(back.has_mag);
  EXPECT_EQ(back.range.range_m, 1.25f);
  EXPECT_EQ(back.flow.flow_integral_rad, a.flow.flow_integral_rad);
  EXPECT_EQ(back.flow.quality, 200);
  Devices d;
  d.apply(back);
  hal::MagSample m;
  hal::RangeSample r;
  hal::FlowSample fl;
  EXPECT_EQ(d.mag.read(m), hal::ReadStatus::kNoData);
  ASSERT_EQ(d.range.read(r), hal::ReadStatus::kNew);
  EXPECT_EQ(r.timestamp_us, 2'000'000u);
  EXPECT_EQ(d.range.read(r), hal::ReadStatus::kNoData);
  EXPECT_EQ(d.flow.read(fl), hal::ReadStatus::kNew);
  // A flipped bit is refused and counted; a Sample right after still parses.
  f[40] ^= 0x04;
  EXPECT_FALSE(feed(p, f));
  EXPECT_FALSE(p.take_aux(back));
  EXPECT_EQ(p.bad_frames(), 1u);
  std::array<uint8_t, kSampleBytes> s{};
  encode(example(), s);
  EXPECT_TRUE(feed(p, s));
}

TEST(HilFrames, QueryIsTakenOnceAndUnknownFlagsAreRefused) {
  std::array<uint8_t, kQueryBytes> q{};
  encode_query(q);
  SampleParser p;
  EXPECT_FALSE(feed(p, q));
  EXPECT_TRUE(p.take_query());
  EXPECT_FALSE(p.take_query());
  Aux a;
  std::array<uint8_t, kAuxBytes> f{};
  encode(a, f);
  f[2] = 0x80;   // no such sensor; checksum fixed so only the flags are wrong
  uint8_t sum = 0;
  for (std::size_t i = 0; i + 1 < f.size(); ++i) sum = static_cast<uint8_t>(sum + f[i]);
  f[kAuxBytes - 1] = static_cast<uint8_t>(~sum);
  EXPECT_FALSE(feed(p, f));
  EXPECT_FALSE(p.take_aux(a));
  EXPECT_EQ(p.bad_frames(), 1u);
}

TEST(HilFrames, FrameAnnouncementAndNetworkOutputRoundTrip) {
  std::array<uint8_t, kFrameBytes> f{};
  encode_frame(12'320, f);
  SampleParser p;
  EXPECT_FALSE(feed(p, f));
  uint32_t bytes = 0;
  ASSERT_TRUE(p.take_frame(bytes));
  EXPECT_EQ(bytes, 12'320u);
  EXPECT_FALSE(p.take_frame(bytes));
  NetworkOutput n;
  n.frame_us = 987'654'321;
  n.v = {1.5f, -2.0f, 0.25f, 1.0f, 0.0f, -0.0f, 3e-8f};
  n.result = 4;
  std::array<uint8_t, kNetworkBytes> nb{};
  encode(n, nb);
  NetworkOutput back;
  ASSERT_TRUE(decode(nb, back));
  EXPECT_EQ(back.frame_us, n.frame_us);
  EXPECT_EQ(back.v, n.v);
  EXPECT_EQ(back.result, 4);
  nb[20] ^= 0x10;
  EXPECT_FALSE(decode(nb, back));
}

TEST(HilFrames, CliLineRoundTripsAndBadLengthsAreRefused) {
  std::array<uint8_t, kCliMaxBytes> f{};
  const std::size_t n = encode_cli("tasks", f);
  ASSERT_EQ(n, 3u + 5u + 1u);
  EXPECT_EQ(encode_cli("", f), 0u);
  EXPECT_EQ(encode_cli(std::string(kCliMaxChars + 1, 'x'), f), 0u);
  SampleParser p;
  EXPECT_FALSE(feed(p, std::span<const uint8_t>(f.data(), n)));
  std::string_view line;
  ASSERT_TRUE(p.take_cli(line));
  EXPECT_EQ(line, "tasks");
  EXPECT_FALSE(p.take_cli(line));
  // A longest line, then a length byte of 0 and one past the limit: refused, counted, and the
  // parser resynchronises on the Sample that follows.
  const std::string longest(kCliMaxChars, 'g');
  const std::size_t nl = encode_cli(longest, f);
  EXPECT_FALSE(feed(p, std::span<const uint8_t>(f.data(), nl)));
  ASSERT_TRUE(p.take_cli(line));
  EXPECT_EQ(line, longest);
  for (uint8_t bad : {uint8_t{0}, static_cast<uint8_t>(kCliMaxChars + 1)}) {
    const std::array<uint8_t, 3> head{kSync, kCliTag, bad};
    const uint32_t before = p.bad_frames();
    EXPECT_FALSE(feed(p, head));
    EXPECT_EQ(p.bad_frames(), before + 1);
  }
  f[4] ^= 0x01;   // a flipped bit in the line: the checksum refuses it
  EXPECT_FALSE(feed(p, std::span<const uint8_t>(f.data(), nl)));
  EXPECT_FALSE(p.take_cli(line));
  std::array<uint8_t, kSampleBytes> sf{};
  encode(example(), sf);
  EXPECT_TRUE(feed(p, sf));
}

TEST(HilFrames, TextRoundTripsAndACorruptOneIsRefused) {
  std::array<uint8_t, kTextMaxBytes> f{};
  const std::size_t n = encode_text("00 imu 1000\r\n", f);
  ASSERT_EQ(n, text_frame_bytes(f[2]));
  std::string_view t;
  ASSERT_TRUE(decode_text(std::span<const uint8_t>(f.data(), n), t));
  EXPECT_EQ(t, "00 imu 1000\r\n");
  EXPECT_EQ(encode_text(std::string(kTextMaxChars + 1, 'x'), f), 0u);
  EXPECT_EQ(text_frame_bytes(0), 0u);
  EXPECT_EQ(text_frame_bytes(kTextMaxChars + 1), 0u);
  f[5] ^= 0x40;
  EXPECT_FALSE(decode_text(std::span<const uint8_t>(f.data(), n), t));
  EXPECT_FALSE(decode_text(std::span<const uint8_t>(f.data(), n - 1), t));
}

TEST(HilCliConsole, LinesReachTheReaderAndOutputLeavesInBoundedTextFrames) {
  CliConsole c;
  ASSERT_TRUE(c.push_line("tasks"));
  std::array<char, 16> in{};
  EXPECT_EQ(std::string_view(in.data(), c.read(in)), "tasks\r");
  EXPECT_EQ(c.read(in), 0u);
  const std::string out(150, 'r');
  c.write(std::span<const char>(out.data(), out.size()));
  std::array<uint8_t, kTextMaxBytes> f{};
  std::string got;
  for (int k = 0; k < 5; ++k) {
    const std::size_t n = c.take_text(f);
    if (n == 0) break;
    std::string_view t;
    ASSERT_TRUE(decode_text(std::span<const uint8_t>(f.data(), n), t));
    EXPECT_LE(t.size(), kTextMaxChars);
    got.append(t);
  }
  EXPECT_EQ(got, out);
  EXPECT_EQ(c.take_text(f), 0u);
  // Full rings drop (counted), never overwrite what waits.
  const std::string big(CliConsole::kTxCapacity + 10, 'b');
  c.write(std::span<const char>(big.data(), big.size()));
  EXPECT_EQ(c.tx_dropped(), 10u);
  EXPECT_EQ(c.pending_output(), CliConsole::kTxCapacity);
  c.discard_output();
  EXPECT_EQ(c.take_text(f), 0u);
  c.write(std::span<const char>("set ok\r\n", 8));   // the setup lines' answers, as plain text
  std::array<char, 5> raw{};
  EXPECT_EQ(std::string_view(raw.data(), c.take_output(raw)), "set o");
  EXPECT_EQ(std::string_view(raw.data(), c.take_output(raw)), "k\r\n");
  EXPECT_EQ(c.take_output(raw), 0u);
  const std::string line(kCliMaxChars, 'l');
  EXPECT_TRUE(c.push_line(line));
  EXPECT_FALSE(c.push_line(line));   // 2 x 129 > 256
  EXPECT_EQ(c.rx_dropped(), 1u);
}

TEST(HilDevices, EachSampleIsReadOnceAndTimeOnlyMovesForward) {
  Devices d;
  Sample s = example();
  s.t_us = 1000;
  d.apply(s);
  hal::ImuSample imu;
  ASSERT_EQ(d.imu.read(imu), hal::ReadStatus::kNew);
  EXPECT_EQ(imu.timestamp_us, 1000u);
  EXPECT_EQ(d.imu.read(imu), hal::ReadStatus::kNoData);
  hal::PilotSticks sticks;
  EXPECT_EQ(d.pilot.read(sticks), hal::ReadStatus::kNew);
  EXPECT_EQ(d.pilot.read(sticks), hal::ReadStatus::kNoData);
  s.t_us = 3000;
  d.apply(s);
  ASSERT_EQ(d.imu.read(imu), hal::ReadStatus::kNew);
  EXPECT_FLOAT_EQ(imu.integration_interval_s, 0.002f);
  s.t_us = 2000;   // a late frame cannot move the clock back
  d.apply(s);
  EXPECT_EQ(d.clock.now_us(), 3000u);
}

TEST(HilDevices, DeadlineClockStartsAStepLateWhenTheWorkBeforeItRanPastItsSample) {
  Devices d;
  Sample s = example();
  s.t_us = 1000;
  d.apply(s);
  d.clock.end_step(300);   // within the 1 ms step: the next one starts on time
  s.t_us = 2000;
  d.apply(s);
  EXPECT_EQ(d.clock.now_us(), 2000u);
  EXPECT_EQ(d.clock.late_steps(), 0u);
  d.clock.end_step(1500);  // ran 0.5 ms into the next step
  s.t_us = 3000;
  d.apply(s);
  EXPECT_EQ(d.clock.now_us(), 3500u);
  EXPECT_EQ(d.clock.late_steps(), 1u);
  EXPECT_EQ(d.clock.max_lateness_us(), 500u);
  d.clock.end_step(10);
  s.t_us = 4000;
  d.apply(s);
  EXPECT_EQ(d.clock.now_us(), 4000u);
  EXPECT_EQ(d.clock.late_steps(), 1u);
}

TEST(HilDevices, EscRecordsAndForwardsTheCommand) {
  struct Sink final : hal::EscOutput {
    void write(const hal::MotorCommand& c) override { got = c; ++writes; }
    hal::MotorCommand got{};
    int writes = 0;
  } sink;
  Devices d(&sink);
  hal::MotorCommand c;
  c.output[2] = 0.7f;
  c.armed = true;
  d.esc.write(c);
  EXPECT_EQ(sink.writes, 1);
  EXPECT_EQ(sink.got.output[2], 0.7f);
  EXPECT_EQ(d.motors().output[2], 0.7f);
  EXPECT_TRUE(d.motors().armed);
}

}  // namespace
}  // namespace canopy::hil

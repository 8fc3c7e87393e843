// Motor timer outputs against fake timer/DMA registers: the programmed period, prescaler and
// DMA burst, and the DShot600 bit timings and frames recovered from the DMA buffer.
#include <gtest/gtest.h>

#include <cmath>

#include "drivers/stm32_timer/stm32_timer.hpp"
#include "tests/unit/drivers/fake_mmio.hpp"

namespace canopy::stm32 {
namespace {

using test::FakeMmio;

constexpr uint32_t kTimerHz = 168'000'000;   // TIM8 on APB2 x2
constexpr uintptr_t kTim = addr::kTim8;
constexpr uintptr_t kDma = addr::kDma2;
constexpr uint8_t kStream = 1, kChannel = 7;
constexpr uintptr_t kStreamBase = kDma + dma::kStream0 + dma::kStreamStride * kStream;

MotorTimerConfig dshot600() {
  MotorTimerConfig c;
  c.protocol = esc::Protocol::kDshot600;
  c.rate_hz = 1000;
  c.timer_base = kTim;
  c.timer_clock_hz = kTimerHz;
  c.advanced_timer = true;
  c.dma_base = kDma;
  c.dma_stream = kStream;
  c.dma_channel = kChannel;
  return c;
}

// Timing of one bit as the wire would show it, from the programmed registers.
double tick_ns(const FakeMmio& m) {
  return 1e9 * (m.peek(kTim + tim::kPsc) + 1) / static_cast<double>(kTimerHz);
}

// Rebuilds the 16-bit frame of burst slot k from the DMA buffer by thresholding high times.
uint16_t frame_from_buffer(const MotorTimer& out, std::size_t k, std::size_t channels, double tns) {
  uint16_t frame = 0;
  for (std::size_t b = 0; b < esc::kDshotFrameBits; ++b) {
    const double high_ns = out.dma_buffer()[b * channels + k] * tns;
    frame = static_cast<uint16_t>((frame << 1) | (high_ns > 937.5 ? 1 : 0));
  }
  return frame;
}

TEST(MotorTimerDshot, BitPeriodAndHighTimesMatchDshot600) {
  FakeMmio m;
  MotorTimer out(m);
  ASSERT_TRUE(out.init(dshot600()));
  const double tns = tick_ns(m);
  const double bit_ns = (m.peek(kTim + tim::kArr) + 1) * tns;
  EXPECT_NEAR(bit_ns, 1666.7, 1666.7 * 0.02);   // 600 kbit/s within 2 %
  hal::MotorCommand cmd;
  cmd.armed = true;
  cmd.count = 4;
  cmd.output = {0.5f, 0.5f, 0.5f, 0.5f};
  out.write(cmd);
  // Every bit slot is either a "1" (1250 ns) or a "0" (625 ns); the trailing slot holds 0.
  for (std::size_t b = 0; b < esc::kDshotFrameBits; ++b) {
    const double high = out.dma_buffer()[b * 4] * tns;
    const bool is_one = std::fabs(high - 1250.0) < 30.0;
    const bool is_zero = std::fabs(high - 625.0) < 30.0;
    EXPECT_TRUE(is_one || is_zero) << "bit " << b << " high " << high << " ns";
  }
  EXPECT_EQ(out.dma_buffer()[esc::kDshotFrameBits * 4], 0u);
}

TEST(MotorTimerDshot, FramesDecodeToTheCommandedThrottlePerMotor) {
  FakeMmio m;
  MotorTimer out(m);
  ASSERT_TRUE(out.init(dshot600()));
  hal::MotorCommand cmd;
  cmd.armed = true;
  cmd.count = 4;
  cmd.output = {0.0f, 1.0f, 0.25f, 0.75f};
  out.write(cmd);
  const esc::OutputRange r = esc::default_range(esc::Protocol::kDshot600);
  const double tns = tick_ns(m);
  for (std::size_t k = 0; k < 4; ++k) {
    const auto d = esc::dshot_decode(frame_from_buffer(out, k, 4, tns));
    ASSERT_TRUE(d) << "motor " << k << " checksum";
    EXPECT_EQ(d->value, esc::dshot_value(cmd.output[k], true, r)) << "motor " << k;
    EXPECT_FALSE(d->telemetry);
  }
}

TEST(MotorTimerDshot, DisarmedSendsMotorStopOnEveryChannel) {
  FakeMmio m;
  MotorTimer out(m);
  ASSERT_TRUE(out.init(dshot600()));
  hal::MotorCommand cmd;
  cmd.armed = false;
  cmd.output = {1.0f, 1.0f, 1.0f, 1.0f};
  out.write(cmd);
  for (std::size_t k = 0; k < 4; ++k) {
    const auto d = esc::dshot_decode(frame_from_buffer(out, k, 4, tick_ns(m)));
    ASSERT_TRUE(d);
    EXPECT_EQ(d->value, 0u);
  }
}

TEST(MotorTimerDshot, DmaBurstTargetsDmarWithOneTransferPerChannelPerBit) {
  FakeMmio m;
  MotorTimer out(m);
  ASSERT_TRUE(out.init(dshot600()));
  EXPECT_EQ(m.peek(kStreamBase + dma::kSxPar), kTim + tim::kDmar);
  EXPECT_EQ(m.peek(kStreamBase + dma::kSxNdtr), esc::kDshotBufferLength * 4);
  EXPECT_EQ(m.peek(kStreamBase + dma::kSxM0ar),
            static_cast<uint32_t>(reinterpret_cast<uintptr_t>(out.dma_buffer().data())));
  const uint32_t cr = m.peek(kStreamBase + dma::kSxCr);
  EXPECT_EQ(cr >> dma::kCrChselShift, kChannel);
  EXPECT_NE(cr & dma::kCrEn, 0u);
  EXPECT_NE(cr & dma::kCrDirMemToPeriph, 0u);
  EXPECT_NE(cr & dma::kCrMinc, 0u);
  // DCR: base = CCR1 (offset 0x34 / 4 = 13), length 4 transfers (DBL = 3).
  EXPECT_EQ(m.peek(kTim + tim::kDcr), 13u | (3u << 8));
  EXPECT_NE(m.peek(kTim + tim::kDier) & tim::kDierUde, 0u);
  EXPECT_NE(m.peek(kTim + tim::kBdtr) & tim::kBdtrMoe, 0u);   // TIM8 outputs enabled
  EXPECT_EQ(m.peek(kDma + dma::kLifcr), dma::kStreamFlags << 6);   // stream 1 flags cleared
}

TEST(MotorTimerDshot, BusyDmaStreamSkipsTheFrameInsteadOfCorruptingIt) {
  FakeMmio m;
  // A stream that never reports disabled (EN stuck at 1).
  class StuckStream final : public test::RegisterModel {
   public:
    bool read(uintptr_t a, uint32_t& v) override {
      if (a != kStreamBase + dma::kSxCr || !stuck) return false;
      v = dma::kCrEn;
      return true;
    }
    bool write(uintptr_t, uint32_t) override { return false; }
    bool stuck = false;
  } stream;
  m.models.push_back(&stream);
  MotorTimer out(m);
  ASSERT_TRUE(out.init(dshot600()));
  stream.stuck = true;
  const int ndtr_writes = m.count_writes(kStreamBase + dma::kSxNdtr);
  out.write(hal::MotorCommand{});
  EXPECT_EQ(out.dma_busy_skips(), 1u);
  EXPECT_EQ(m.count_writes(kStreamBase + dma::kSxNdtr), ndtr_writes);
}

TEST(MotorTimerPulse, PwmPeriodAndPulseWidthsInMicroseconds) {
  FakeMmio m;
  MotorTimer out(m);
  MotorTimerConfig c = dshot600();
  c.protocol = esc::Protocol::kPwm;
  c.rate_hz = 400;
  ASSERT_TRUE(out.init(c));
  const double tns = tick_ns(m);
  EXPECT_NEAR((m.peek(kTim + tim::kArr) + 1) * tns, 2.5e6, 2.5e6 * 1e-3);   // 400 Hz
  hal::MotorCommand cmd;
  cmd.armed = true;
  cmd.output = {0.0f, 1.0f, 0.5f, 0.5f};
  out.write(cmd);
  EXPECT_NEAR(m.peek(kTim + tim::kCcr1) * tns, 1.0e6, 1e3);
  EXPECT_NEAR(m.peek(kTim + tim::kCcr1 + 4) * tns, 2.0e6, 1e3);
  EXPECT_NEAR(m.peek(kTim + tim::kCcr1 + 8) * tns, 1.5e6, 1e3);
  // PWM mode 1 with preload on channel 1 (CCMR1 low byte: OC1M = 110, OC1PE).
  EXPECT_EQ(m.peek(kTim + tim::kCcmr1) & 0xFFu, (6u << 4) | (1u << 3));
  EXPECT_EQ(m.peek(kTim + tim::kCcer) & 0x1111u, 0x1111u);
}

TEST(MotorTimerPulse, OneShot125PulsesBetween125And250Microseconds) {
  FakeMmio m;
  MotorTimer out(m);
  MotorTimerConfig c = dshot600();
  c.protocol = esc::Protocol::kOneShot125;
  c.rate_hz = 2000;
  ASSERT_TRUE(out.init(c));
  const double tns = tick_ns(m);
  hal::MotorCommand cmd;
  cmd.armed = true;
  cmd.output = {0.0f, 1.0f, 0.0f, 0.0f};
  out.write(cmd);
  EXPECT_NEAR(m.peek(kTim + tim::kCcr1) * tns, 125e3, 100);
  EXPECT_NEAR(m.peek(kTim + tim::kCcr1 + 4) * tns, 250e3, 100);
  cmd.armed = false;
  out.write(cmd);
  EXPECT_LT(m.peek(kTim + tim::kCcr1 + 4) * tns, 125e3 + 100);   // disarmed: no throttle pulse
}

TEST(MotorTimerConfigCheck, DuplicateChannelOrMissingDmaIsRefused) {
  FakeMmio m;
  MotorTimer out(m);
  MotorTimerConfig c = dshot600();
  c.channels = {1, 2, 2, 4};
  EXPECT_EQ(out.init(c).error(), MotorError::kBadConfig);
  c = dshot600();
  c.dma_base = 0;
  EXPECT_EQ(out.init(c).error(), MotorError::kBadConfig);
  EXPECT_FALSE(out.started());
  EXPECT_TRUE(m.log.empty());
}

TEST(MotorTimerConfigCheck, UnreachableTimingNamesTheEscError) {
  FakeMmio m;
  MotorTimer out(m);
  MotorTimerConfig c = dshot600();
  c.timer_clock_hz = 1'000'000;   // 1 MHz cannot make 600 kbit/s bits
  EXPECT_EQ(out.init(c).error(), MotorError::kTiming);
  EXPECT_EQ(out.timing_error(), esc::Error::kTimerClockTooLow);
}

}  // namespace
}  // namespace canopy::stm32

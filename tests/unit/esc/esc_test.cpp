#include "firmware/esc/esc.hpp"

#include <gtest/gtest.h>

#include <array>
#include <cmath>

namespace {
using namespace canopy::esc;

// Worked examples. DShot frame layout and checksum: "DSHOT - the missing handbook"
// (brushlesswhoop.com) and the unit tests of a public Pico DShot library: throttle 1046 without
// telemetry -> command word 0x82C, checksum 0b0110, frame 0x82C6 = 0b1000001011000110;
// value 1 with telemetry -> frame 0x0033.
TEST(DshotFrame, MatchesPublishedWorkedExamples) {
  static_assert(dshot_checksum(1046 << 1) == 0x6);
  EXPECT_EQ(dshot_frame(1046, false), 0x82C6);
  EXPECT_EQ(dshot_frame(1046, true), (0x82D << 4) | dshot_checksum(0x82D));
  EXPECT_EQ(dshot_frame(1, true), 0x0033);
  EXPECT_EQ(dshot_command_frame(DshotCommand::kBeep1), 0x0033);
  EXPECT_EQ(dshot_frame(0, false), 0x0000);  // motor stop: all zero bits, checksum 0
  EXPECT_EQ(dshot_frame(2047, true), 0xFFFF);
}

TEST(DshotFrame, LayoutIsValueTelemetryChecksum) {
  for (uint16_t v = 0; v <= kDshotMaxThrottle; ++v) {
    for (bool telem : {false, true}) {
      const uint16_t f = dshot_frame(v, telem);
      EXPECT_EQ(f >> 5, v);
      EXPECT_EQ(((f >> 4) & 1) != 0, telem);
      const uint16_t w = static_cast<uint16_t>(f >> 4);
      EXPECT_EQ(f & 0xF, ((w >> 8) ^ (w >> 4) ^ w) & 0xF);
      auto d = dshot_decode(f);
      ASSERT_TRUE(d);
      EXPECT_EQ(d->value, v);
      EXPECT_EQ(d->telemetry, telem);
    }
  }
}

TEST(DshotFrame, EverySingleBitErrorIsDetected) {
  for (uint16_t v : std::array<uint16_t, 6>{0, 47, 48, 1046, 1500, 2047}) {
    const uint16_t f = dshot_frame(v, false);
    for (int bit = 0; bit < 16; ++bit) {
      auto d = dshot_decode(static_cast<uint16_t>(f ^ (1u << bit)));
      ASSERT_FALSE(d) << "value " << v << " bit " << bit;
      EXPECT_EQ(d.error(), Error::kBadChecksum);
    }
  }
}

TEST(DshotFrame, ValueAboveElevenBitsRejected) {
  EXPECT_EQ(dshot_frame_checked(2048, false).error(), Error::kValueOutOfRange);
  EXPECT_EQ(*dshot_frame_checked(1046, false), 0x82C6);
}

TEST(DshotTiming, BitPeriodsAndHighTimesFor84MHzTimer) {
  // 84 MHz / 600 kbit/s = 140 ticks per bit; "1" high 3/4 = 105, "0" high 3/8 = 52.5 -> 53.
  auto t600 = plan_dshot({Protocol::kDshot600, 84'000'000, 0xFFFF, 0});
  ASSERT_TRUE(t600);
  EXPECT_EQ(t600->prescaler, 1u);
  EXPECT_EQ(t600->bit_ticks, 140u);
  EXPECT_EQ(t600->one_high_ticks, 105u);
  EXPECT_EQ(t600->zero_high_ticks, 53u);
  EXPECT_EQ(t600->actual_bitrate, 600'000u);
  EXPECT_NEAR(t600->frame_ns, 26'667, 1);  // 16 x 1.667 us
  auto t150 = plan_dshot({Protocol::kDshot150, 84'000'000, 0xFFFF, 0});
  ASSERT_TRUE(t150);
  EXPECT_EQ(t150->bit_ticks, 560u);
  EXPECT_EQ(t150->one_high_ticks, 420u);
  EXPECT_EQ(t150->zero_high_ticks, 210u);
  EXPECT_NEAR(t150->frame_ns, 106'667, 1);
  auto t300 = plan_dshot({Protocol::kDshot300, 72'000'000, 0xFFFF, 0});
  ASSERT_TRUE(t300);
  EXPECT_EQ(t300->bit_ticks, 240u);
  EXPECT_EQ(t300->one_high_ticks, 180u);
  EXPECT_EQ(t300->zero_high_ticks, 90u);
}

TEST(DshotTiming, DutyCyclesNearSpecForAnyReasonableClock) {
  for (uint32_t clk : {48'000'000u, 72'000'000u, 84'000'000u, 96'000'000u, 100'000'000u, 168'000'000u, 216'000'000u}) {
    for (Protocol p : {Protocol::kDshot150, Protocol::kDshot300, Protocol::kDshot600}) {
      auto t = plan_dshot({p, clk, 0xFFFF, 0});
      ASSERT_TRUE(t) << clk << " " << to_string(p);
      const double one = double(t->one_high_ticks) / t->bit_ticks;
      const double zero = double(t->zero_high_ticks) / t->bit_ticks;
      EXPECT_NEAR(one, 0.75, 0.02) << clk;
      EXPECT_NEAR(zero, 0.375, 0.02) << clk;
      EXPECT_NEAR(double(t->actual_bitrate), double(dshot_bitrate(p)), dshot_bitrate(p) * 0.02);
    }
  }
}

TEST(DshotTiming, UnusableClocksAndRatesRejected) {
  EXPECT_EQ(plan_dshot({Protocol::kDshot600, 4'000'000, 0xFFFF, 0}).error(), Error::kTimerClockTooLow);
  // 5.7 MHz / 600 k = 9.5 ticks -> 10 -> 570 kbit/s, 5 % off.
  EXPECT_EQ(plan_dshot({Protocol::kDshot600, 5'700'000, 0xFFFF, 0}).error(), Error::kBitrateInexact);
  EXPECT_EQ(plan_dshot({Protocol::kPwm, 84'000'000, 0xFFFF, 0}).error(), Error::kNotThisProtocol);
  // DShot150 frame (106.7 us) + 2-bit gap fits an 8 kHz loop (125 us) but not 9 kHz (111 us).
  EXPECT_TRUE(plan_dshot({Protocol::kDshot150, 84'000'000, 0xFFFF, 8000}));
  EXPECT_EQ(plan_dshot({Protocol::kDshot150, 84'000'000, 0xFFFF, 9000}).error(),
            Error::kRateTooHighForPulse);
  // A tiny counter forces a prescaler; bit period still exact.
  auto t = plan_dshot({Protocol::kDshot150, 84'000'000, 0xFF, 0});
  ASSERT_TRUE(t);
  EXPECT_EQ(t->prescaler, 3u);
  EXPECT_EQ(t->bit_ticks, 187u);  // 28 MHz / 150 k = 186.7
}

TEST(DshotEncode, BitsMsbFirstThenTrailingZero) {
  auto t = plan_dshot({Protocol::kDshot600, 84'000'000, 0xFFFF, 0});
  ASSERT_TRUE(t);
  std::array<uint16_t, kDshotBufferLength> buf{};
  dshot_encode<uint16_t>(0x82C6, *t, buf);  // 1000 0010 1100 0110
  const char* bits = "1000001011000110";
  for (std::size_t i = 0; i < 16; ++i) {
    EXPECT_EQ(buf[i], bits[i] == '1' ? t->one_high_ticks : t->zero_high_ticks) << i;
  }
  EXPECT_EQ(buf[16], 0u);
  std::array<uint32_t, kDshotBufferLength> wide{};
  dshot_encode<uint32_t>(0xFFFF, *t, wide);
  for (std::size_t i = 0; i < 16; ++i) EXPECT_EQ(wide[i], 105u);
}

TEST(PulseTiming, PwmCompareAt1MHzTimer) {
  auto t = plan_pulse({Protocol::kPwm, 400, 1'000'000, 0xFFFF, 0});
  ASSERT_TRUE(t);
  EXPECT_EQ(t->prescaler, 1u);
  EXPECT_EQ(t->tick_hz, 1'000'000u);
  EXPECT_EQ(t->period_ticks, 2500u);
  EXPECT_EQ(t->min_pulse_ticks, 1000u);
  EXPECT_EQ(t->max_pulse_ticks, 2000u);
  EXPECT_EQ(pulse_ticks(*t, 1'500'000), 1500u);
}

TEST(PulseTiming, PwmCompareAt84MHzTimer) {
  // 32-bit counter: no prescaler, 84 ticks per us.
  auto t32 = plan_pulse({Protocol::kPwm, 50, 84'000'000, 0xFFFFFFFF, 0});
  ASSERT_TRUE(t32);
  EXPECT_EQ(t32->prescaler, 1u);
  EXPECT_EQ(t32->period_ticks, 1'680'000u);
  EXPECT_EQ(pulse_ticks(*t32, 1'500'000), 126'000u);
  // 16-bit counter at 50 Hz: 20 ms needs <= 65536 ticks -> smallest exact divider is 28 (3 MHz).
  auto t16 = plan_pulse({Protocol::kPwm, 50, 84'000'000, 0xFFFF, 0});
  ASSERT_TRUE(t16);
  EXPECT_EQ(t16->prescaler, 28u);
  EXPECT_EQ(t16->tick_hz, 3'000'000u);
  EXPECT_EQ(t16->period_ticks, 60'000u);
  EXPECT_EQ(pulse_ticks(*t16, 1'500'000), 4500u);
  // Asking for the classic 1 MHz tick.
  auto t1 = plan_pulse({Protocol::kPwm, 50, 84'000'000, 0xFFFF, 1'000'000});
  ASSERT_TRUE(t1);
  EXPECT_EQ(t1->prescaler, 84u);
  EXPECT_EQ(t1->period_ticks, 20'000u);
  EXPECT_EQ(pulse_ticks(*t1, 1'000'000), 1000u);
}

TEST(PulseTiming, OneShot125Pulses) {
  auto t = plan_pulse({Protocol::kOneShot125, 2000, 84'000'000, 0xFFFF, 0});
  ASSERT_TRUE(t);
  EXPECT_EQ(t->prescaler, 1u);
  EXPECT_EQ(t->period_ticks, 42'000u);
  EXPECT_EQ(t->min_pulse_ticks, 10'500u);   // 125 us
  EXPECT_EQ(t->max_pulse_ticks, 21'000u);   // 250 us
  auto coarse = plan_pulse({Protocol::kOneShot125, 1000, 1'000'000, 0xFFFF, 0});
  ASSERT_TRUE(coarse);  // 125 steps: just enough
  EXPECT_EQ(coarse->max_pulse_ticks - coarse->min_pulse_ticks, 125u);
}

TEST(PulseTiming, InvalidConfigurationsRejected) {
  // PWM at 500 Hz: a 2000 us pulse would fill the whole 2000 us period.
  EXPECT_EQ(plan_pulse({Protocol::kPwm, 500, 1'000'000, 0xFFFF, 0}).error(), Error::kRateOutOfRange);
  EXPECT_TRUE(plan_pulse({Protocol::kPwm, 490, 1'000'000, 0xFFFF, 0}));
  EXPECT_EQ(plan_pulse({Protocol::kPwm, 20, 1'000'000, 0xFFFF, 0}).error(), Error::kRateOutOfRange);
  // OneShot125 at 4 kHz: period 250 us equals the longest pulse.
  EXPECT_EQ(plan_pulse({Protocol::kOneShot125, 4000, 84'000'000, 0xFFFF, 0}).error(),
            Error::kRateTooHighForPulse);
  EXPECT_EQ(plan_pulse({Protocol::kOneShot125, 1000, 500'000, 0xFFFF, 0}).error(),
            Error::kTimerClockTooLow);
  EXPECT_EQ(plan_pulse({Protocol::kPwm, 50, 84'000'000, 0xFFFF, 5'000'000}).error(), Error::kBadTickRate);
  EXPECT_EQ(plan_pulse({Protocol::kPwm, 50, 84'000'000, 0xFFFF, 84'000'000}).error(),
            Error::kTimerClockTooHigh);  // 1.68 M ticks do not fit 16 bits unprescaled
  EXPECT_EQ(plan_pulse({Protocol::kDshot300, 50, 84'000'000, 0xFFFF, 0}).error(), Error::kNotThisProtocol);
  EXPECT_EQ(plan_pulse({Protocol::kPwm, 50, 0, 0xFFFF, 0}).error(), Error::kTimerClockTooLow);
  EXPECT_STRNE(to_string(Error::kRateTooHighForPulse), "");
}

TEST(OutputMapping, NormalisedToDshotValue) {
  const OutputRange r = default_range(Protocol::kDshot600);
  ASSERT_TRUE(validate_range(Protocol::kDshot600, r));
  EXPECT_EQ(dshot_value(0.7f, false, r), kDshotDisarmed);
  EXPECT_EQ(dshot_value(0.0f, true, r), kDshotMinThrottle);
  EXPECT_EQ(dshot_value(1.0f, true, r), kDshotMaxThrottle);
  EXPECT_EQ(dshot_value(0.5f, true, r), 48 + 1000);  // 48 + round(0.5 * 1999)
  EXPECT_EQ(dshot_value(-0.3f, true, r), kDshotMinThrottle);
  EXPECT_EQ(dshot_value(1.7f, true, r), kDshotMaxThrottle);
  EXPECT_EQ(dshot_value(std::nanf(""), true, r), kDshotMinThrottle);  // idle, never full power
  // Monotonic over the range.
  uint16_t prev = 0;
  for (int i = 0; i <= 1000; ++i) {
    const uint16_t v = dshot_value(static_cast<float>(i) / 1000.0f, true, r);
    EXPECT_GE(v, prev);
    prev = v;
  }
}

TEST(OutputMapping, NormalisedToPulseWidth) {
  const OutputRange pwm = default_range(Protocol::kPwm);
  EXPECT_EQ(pulse_ns(0.0f, false, pwm), 1'000'000u);
  EXPECT_EQ(pulse_ns(0.5f, true, pwm), 1'500'000u);
  EXPECT_EQ(pulse_ns(1.0f, true, pwm), 2'000'000u);
  const OutputRange os = default_range(Protocol::kOneShot125);
  EXPECT_EQ(pulse_ns(0.5f, true, os), 187'500u);
  auto t = plan_pulse({Protocol::kPwm, 400, 1'000'000, 0xFFFF, 0});
  ASSERT_TRUE(t);
  EXPECT_EQ(pulse_ticks(*t, pulse_ns(0.25f, true, pwm)), 1250u);
}

TEST(OutputMapping, RangeValidationRefusesOutOfProtocolLimits) {
  EXPECT_TRUE(validate_range(Protocol::kDshot300, {0, 100, 2000}));  // idle offset
  EXPECT_EQ(validate_range(Protocol::kDshot300, {0, 30, 2047}).error(), Error::kBadRange);
  EXPECT_EQ(validate_range(Protocol::kDshot300, {5, 48, 2047}).error(), Error::kBadRange);
  EXPECT_EQ(validate_range(Protocol::kDshot300, {0, 48, 2048}).error(), Error::kBadRange);
  EXPECT_TRUE(validate_range(Protocol::kPwm, {1'000'000, 1'050'000, 2'000'000}));
  EXPECT_EQ(validate_range(Protocol::kPwm, {900'000, 1'000'000, 2'000'000}).error(), Error::kBadRange);
  EXPECT_EQ(validate_range(Protocol::kPwm, {1'000'000, 1'000'000, 2'100'000}).error(), Error::kBadRange);
  EXPECT_EQ(validate_range(Protocol::kOneShot125, {125'000, 250'000, 250'000}).error(), Error::kBadRange);
}

TEST(OutputMapping, IdleShareRaisesArmedMinimum) {
  auto d = range_with_idle(Protocol::kDshot300, 0.055f);
  ASSERT_TRUE(d);
  EXPECT_EQ(d->disarmed, kDshotDisarmed);
  EXPECT_EQ(d->min, 48u + 110u);  // 0.055 * 1999 = 109.9
  EXPECT_EQ(d->max, kDshotMaxThrottle);
  EXPECT_EQ(dshot_value(0.0f, true, *d), 158);
  EXPECT_EQ(dshot_value(0.0f, false, *d), 0);
  auto p = range_with_idle(Protocol::kPwm, 0.05f);
  ASSERT_TRUE(p);
  EXPECT_EQ(p->disarmed, 1'000'000u);  // disarmed stays at the bottom of the range
  EXPECT_EQ(p->min, 1'050'000u);
  EXPECT_EQ(range_with_idle(Protocol::kPwm, 0.6f).error(), Error::kBadRange);
  EXPECT_EQ(range_with_idle(Protocol::kPwm, -0.1f).error(), Error::kBadRange);
  EXPECT_EQ(range_with_idle(Protocol::kPwm, std::nanf("")).error(), Error::kBadRange);
}

}  // namespace

// TFLite / gemmlowp fixed-point arithmetic against hand-worked cases (DESIGN §7).
#include <gtest/gtest.h>

#include <array>
#include <cmath>
#include <cstdint>
#include <random>

#include "nn/engine/engine.hpp"
#include "nn/engine/fixed_point.hpp"
#include "nn/engine/optimised/requant_cortexm4.hpp"

using namespace canopy::nn;

TEST(NnFixedPoint, QuantizeMultiplierOfPowersOfTwo) {
  QuantizedMultiplier q = quantize_multiplier(0.5);  // frexp: 0.5 * 2^0
  EXPECT_EQ(q.multiplier, 1 << 30);
  EXPECT_EQ(q.shift, 0);
  q = quantize_multiplier(1.0);  // 0.5 * 2^1
  EXPECT_EQ(q.multiplier, 1 << 30);
  EXPECT_EQ(q.shift, 1);
  q = quantize_multiplier(0.75 / 8.0);  // 0.75 * 2^-3
  EXPECT_EQ(q.multiplier, 1610612736);
  EXPECT_EQ(q.shift, -3);
}

TEST(NnFixedPoint, QuantizeMultiplierRoundsTiesAwayFromZero) {
  // q * 2^31 = 2^30 + 0.5 exactly -> 2^30 + 1.
  const QuantizedMultiplier q = quantize_multiplier(0.5 + std::ldexp(1.0, -32));
  EXPECT_EQ(q.multiplier, (1 << 30) + 1);
  EXPECT_EQ(q.shift, 0);
}

TEST(NnFixedPoint, QuantizeMultiplierThatRoundsToTwoPow31IsHalved) {
  // frexp mantissa 1 - 2^-33: q * 2^31 = 2^31 - 0.25 rounds to 2^31 -> 2^30, shift + 1.
  const QuantizedMultiplier q = quantize_multiplier((1.0 - std::ldexp(1.0, -33)) / 8.0);
  EXPECT_EQ(q.multiplier, 1 << 30);
  EXPECT_EQ(q.shift, -2);
}

TEST(NnFixedPoint, QuantizeMultiplierFlushesTinyValuesToZero) {
  const QuantizedMultiplier q = quantize_multiplier(std::ldexp(1.0, -40));  // shift -39
  EXPECT_EQ(q.multiplier, 0);
  EXPECT_EQ(q.shift, 0);
  EXPECT_EQ(quantize_multiplier(0.0).multiplier, 0);
}

TEST(NnFixedPoint, SrdhmSaturatesOnlyForIntMinSquared) {
  EXPECT_EQ(srdhm(INT32_MIN, INT32_MIN), INT32_MAX);
  EXPECT_EQ(srdhm(INT32_MIN, INT32_MAX), -2147483647);  // -2^31 + 1.5 -> floor(+0.5 nudge)
  EXPECT_EQ(srdhm(INT32_MAX, INT32_MAX), 2147483646);
}

TEST(NnFixedPoint, SrdhmRoundsHalvesUpForBothSigns) {
  EXPECT_EQ(srdhm(1 << 30, 1 << 30), 1 << 29);  // 0.5 * 0.5
  EXPECT_EQ(srdhm(1, 1 << 30), 1);               // +0.5 -> 1
  EXPECT_EQ(srdhm(-1, 1 << 30), 0);              // -0.5 -> 0 (gemmlowp nudge + truncate)
  EXPECT_EQ(srdhm(-3, 1 << 30), -1);             // -1.5 -> -1
  EXPECT_EQ(srdhm(3, 1 << 30), 2);               // +1.5 -> 2
  EXPECT_EQ(srdhm(-5, 858993459), -2);           // -5 * 0.4 = -2.0000000002 -> -2
}

TEST(NnFixedPoint, RoundingDivideByPotRoundsHalvesAwayFromZero) {
  EXPECT_EQ(rounding_divide_by_pot(5, 1), 3);    // 2.5
  EXPECT_EQ(rounding_divide_by_pot(-5, 1), -3);  // -2.5
  EXPECT_EQ(rounding_divide_by_pot(6, 2), 2);    // 1.5
  EXPECT_EQ(rounding_divide_by_pot(-6, 2), -2);  // -1.5
  EXPECT_EQ(rounding_divide_by_pot(-7, 2), -2);  // -1.75
  EXPECT_EQ(rounding_divide_by_pot(-9, 2), -2);  // -2.25
  EXPECT_EQ(rounding_divide_by_pot(42, 0), 42);
  EXPECT_EQ(rounding_divide_by_pot(-42, 0), -42);
}

TEST(NnFixedPoint, RoundingDivideByPotAtTheInt32Limits) {
  EXPECT_EQ(rounding_divide_by_pot(INT32_MIN, 31), -1);
  EXPECT_EQ(rounding_divide_by_pot(INT32_MAX, 31), 1);
  EXPECT_EQ(rounding_divide_by_pot(INT32_MIN, 1), -1073741824);
  EXPECT_EQ(rounding_divide_by_pot(INT32_MIN + 1, 1), -1073741824);  // -1073741823.5 -> away
}

TEST(NnFixedPoint, MultiplyByQuantizedMultiplierRoundsTwice) {
  // 101 * 0.5 = 50.5 -> 51 (SRDHM), then / 2 = 25.5 -> 26; single rounding would give 25.
  EXPECT_EQ(multiply_by_quantized_multiplier(101, 1 << 30, -1), 26);
  EXPECT_EQ(multiply_by_quantized_multiplier(-101, 1 << 30, -1), -25);  // -50.5->-50, -25
  EXPECT_EQ(multiply_by_quantized_multiplier(100, 1 << 30, 0), 50);
  EXPECT_EQ(multiply_by_quantized_multiplier(3, 1 << 30, 2), 6);  // left shift first
}

TEST(NnFixedPoint, MultiplyByQuantizedMultiplierMatchesRealScaling) {
  // Effective scale 0.0123: the result is within one unit of the real product.
  const QuantizedMultiplier q = quantize_multiplier(0.0123);
  for (int32_t x : {-1000000, -12345, -1, 0, 1, 999, 1234567}) {
    const double want = x * 0.0123;
    EXPECT_LE(std::fabs(multiply_by_quantized_multiplier(x, q.multiplier, q.shift) - want), 1.0);
  }
}

TEST(NnFixedPoint, QuantizeValueRoundsAwayAndClamps) {
  EXPECT_EQ(quantize_value(2.5f, 1.0f, 0), 3);
  EXPECT_EQ(quantize_value(-2.5f, 1.0f, 0), -3);
  EXPECT_EQ(quantize_value(1.0f, 0.5f, -100), -98);
  EXPECT_EQ(quantize_value(1e6f, 1.0f, 0), 127);
  EXPECT_EQ(quantize_value(-1e6f, 1.0f, 0), -128);
  EXPECT_EQ(quantize_value(std::nanf(""), 1.0f, 0), -128);
}

// The Cortex-M4 kernels' 32-bit requantisation equals fx::requantize on every shift the
// engine accepts, on ties (accumulators that land exactly on .5 after SRDHM and after RDPOT),
// extremes and random values.
TEST(NnFixedPoint, CortexM4RequantisationEqualsTheReference) {
  std::mt19937 rng(7);
  std::uniform_int_distribution<int32_t> any(INT32_MIN, INT32_MAX);
  std::uniform_int_distribution<int32_t> mult(1 << 30, INT32_MAX);
  const std::array<int32_t, 2> zps = {-128, 17};
  int checked = 0;
  for (int32_t shift = -31; shift <= 30; ++shift) {
    for (int32_t zp : zps) {
      const opt::Requant q{nullptr, nullptr, nullptr, zp, zp > -128 ? zp : -128, 127};
      const auto check = [&](int32_t acc, int32_t m) {
        const int8_t want = fx::requantize(acc, m, shift, q.output_zp, q.act_min, q.act_max);
        ASSERT_EQ(opt::requant_m4(acc, m, shift, q), want)
            << "acc " << acc << " multiplier " << m << " shift " << shift << " zp " << zp;
        ++checked;
      };
      for (int32_t acc : {0, 1, -1, 2, -2, 3, -3, INT32_MAX, INT32_MIN, INT32_MIN + 1, 1 << 20, -(1 << 20)}) {
        for (int32_t m : {0, 1 << 30, INT32_MAX, 1518500250}) check(acc, m);
      }
      // Ties: with M = 2^30 (0.5), SRDHM(x) = x / 2 rounded up; x = k * 2^(e+1) + 2^e lands on
      // .5 after the right shift by e.
      const int e = shift < 0 ? -shift : 0;
      for (int k = -3; k <= 3; ++k) {
        const int64_t x = (int64_t{k} << (e + 1)) + (int64_t{1} << e);
        if (x >= INT32_MIN && x <= INT32_MAX) check(static_cast<int32_t>(x), 1 << 30);
      }
      for (int i = 0; i < 500; ++i) check(any(rng), mult(rng));
    }
  }
  EXPECT_GT(checked, 60000);
}

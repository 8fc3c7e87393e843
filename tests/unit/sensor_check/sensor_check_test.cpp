// SensorCheck: a sensor with noise is never called frozen; a repeated reading is, after its
// time, and only a changed reading clears it.
#include "firmware/stages/sensor_check/sensor_check.hpp"

#include <gtest/gtest.h>

#include <cmath>
#include <random>

namespace {
using canopy::stages::SensorCheck;

constexpr uint64_t kGyroPeriodUs = 1000;
constexpr uint64_t kRangePeriodUs = 20'000;

// Quantised like a 16-bit MEMS gyro at 2000 deg/s (1 LSB = 1.06e-3 rad/s), noise ~1 LSB: the
// coarsest a real one repeats itself, per axis, about one sample in three.
float quantise(double v, double lsb) { return static_cast<float>(std::round(v / lsb) * lsb); }

TEST(SensorCheck, ANoisyGyroAtRestIsNeverFrozenForLong) {
  SensorCheck c;
  std::mt19937 rng(7);
  std::normal_distribution<double> n(0.0, 1.0e-3);
  uint64_t worst = 0;
  for (uint64_t i = 0; i < 60'000; ++i) {
    c.gyro({quantise(n(rng), 1.06e-3), quantise(n(rng), 1.06e-3), quantise(n(rng), 1.06e-3)}, i * kGyroPeriodUs);
    worst = std::max(worst, c.gyro_frozen_us());
  }
  EXPECT_LT(worst, 10'000u) << "a noisy gyro repeated all three axes for " << worst << " us";
}

TEST(SensorCheck, AStuckGyroIsFrozenAfterItsTimeAndMovingAgainClearsIt) {
  SensorCheck c;
  const std::array<float, 3> stuck{0.0123f, -0.4f, 0.002f};
  for (uint64_t i = 0; i <= 50; ++i) c.gyro(stuck, i * kGyroPeriodUs);
  EXPECT_EQ(c.gyro_frozen_us(), 50'000u);
  c.gyro(stuck, 51 * kGyroPeriodUs);
  EXPECT_EQ(c.gyro_frozen_us(), 51'000u);
  c.gyro({0.0123f, -0.4f, 0.0021f}, 52 * kGyroPeriodUs);   // one axis moves
  EXPECT_EQ(c.gyro_frozen_us(), 0u);
  // The same sample resent with its own time stamp (no time passes) is not frozen time.
  SensorCheck d;
  for (int i = 0; i < 100; ++i) d.gyro(stuck, 5000);
  EXPECT_EQ(d.gyro_frozen_us(), 0u);
}

TEST(SensorCheck, ANoisyRangefinderInFlightIsAlwaysLive) {
  SensorCheck c;
  std::mt19937 rng(3);
  std::normal_distribution<double> n(0.0, 0.005);
  for (uint64_t i = 1; i < 5000; ++i) {
    const uint64_t t = i * kRangePeriodUs;
    canopy::hal::RangeSample r;
    r.valid = true;
    r.range_m = quantise(2.0 + n(rng), 0.002);   // f16 at 2 m: 2 mm steps
    ASSERT_TRUE(c.range(r, t, true)) << "frozen at " << t;
    EXPECT_EQ(c.range_live_us(), t);
  }
}

TEST(SensorCheck, AFrozenRangeReadingInFlightIsRefusedAndStaysSoOnTheGround) {
  SensorCheck c;
  canopy::hal::RangeSample r;
  r.valid = true;
  r.range_m = 1.85f;
  const uint64_t t0 = 10'000'000;
  uint64_t t = t0;
  for (; t < t0 + SensorCheck::kRangeStuckUs; t += kRangePeriodUs) EXPECT_TRUE(c.range(r, t, true));
  EXPECT_FALSE(c.range(r, t, true)) << "0.5 s of one reading in flight";
  EXPECT_TRUE(c.range_frozen());
  EXPECT_EQ(c.range_live_us(), t0) << "the timeout counts from when it stopped moving";
  EXPECT_FALSE(c.range(r, t + kRangePeriodUs, false)) << "landed: the frozen height is still not the truth";
  r.range_m = 0.06f;
  EXPECT_TRUE(c.range(r, t + 2 * kRangePeriodUs, false));
  EXPECT_FALSE(c.range_frozen());
}

TEST(SensorCheck, RepeatedReadingsOnTheGroundOrOutOfRangeAreLive) {
  SensorCheck c;
  canopy::hal::RangeSample r;
  r.valid = true;
  r.range_m = 0.06f;
  for (uint64_t i = 1; i < 200; ++i) EXPECT_TRUE(c.range(r, i * kRangePeriodUs, false)) << "landed";
  r.valid = false;   // too far: the sensor says so with one fixed value
  r.range_m = 12.0f;
  for (uint64_t i = 200; i < 400; ++i) EXPECT_TRUE(c.range(r, i * kRangePeriodUs, true)) << "out of range";
}

}  // namespace

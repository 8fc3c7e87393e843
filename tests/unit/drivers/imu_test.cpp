// IMU driver against SPI device models of the MPU6000 and ICM-42688-P.
#include <gtest/gtest.h>

#include <cmath>
#include <string>

#include "drivers/imu/imu.hpp"
#include "tests/unit/drivers/imu_chip_model.hpp"

namespace canopy::imu {
namespace {

using test::ImuChipModel;

class FixedClock final : public hal::Clock {
 public:
  uint64_t now_us() const override { return t; }
  uint64_t t = 1000;
};

inline constexpr uint32_t kRegHz = 1'000'000, kDataHz = 20'000'000;
constexpr float kG = 9.80665f;
constexpr float kDeg = 3.14159265f / 180.0f;

TEST(SpiImu, Mpu6000IsIdentifiedResetAndConfigured) {
  ImuChipModel chip(Chip::kMpu6000);
  FixedClock clk;
  SpiImu imu(chip, clk, {});
  const auto r = imu.init(kRegHz, kDataHz);
  ASSERT_TRUE(r);
  EXPECT_EQ(*r, Chip::kMpu6000);
  EXPECT_EQ(chip.resets, 1);
  EXPECT_EQ(chip.reg(reg::kMpuGyroConfig), 0x18);    // +-2000 deg/s
  EXPECT_EQ(chip.reg(reg::kMpuAccelConfig), 0x18);   // +-16 g
  EXPECT_EQ(chip.reg(reg::kMpuPwrMgmt1), 0x03);      // PLL with gyro Z, awake
  EXPECT_EQ(chip.reg(reg::kMpuIntEnable), 0x01);
  EXPECT_EQ(chip.clock_hz, kDataHz);                 // fast clock only after configuration
}

TEST(SpiImu, Icm42688pIsIdentifiedAndConfigured) {
  ImuChipModel chip(Chip::kIcm42688p);
  FixedClock clk;
  SpiImu imu(chip, clk, {});
  const auto r = imu.init(kRegHz, kDataHz);
  ASSERT_TRUE(r);
  EXPECT_EQ(*r, Chip::kIcm42688p);
  EXPECT_EQ(chip.reg(reg::kIcmPwrMgmt0), 0x0F);
  EXPECT_EQ(chip.reg(reg::kIcmGyroConfig0), 0x06);
  EXPECT_EQ(chip.reg(reg::kIcmAccelConfig0), 0x06);
}

TEST(SpiImu, AbsentChipGivesNamedErrorAndReadsFault) {
  ImuChipModel chip(Chip::kNone);   // MISO pulled low: WHO_AM_I reads 0x00
  FixedClock clk;
  SpiImu imu(chip, clk, {});
  const auto r = imu.init(kRegHz, kDataHz);
  ASSERT_FALSE(r);
  EXPECT_EQ(r.error(), Error::kNoDevice);
  EXPECT_EQ(imu.last_who_am_i(), 0x00);
  EXPECT_NE(std::string(to_string(r.error())).find("WHO_AM_I"), std::string::npos);
  hal::ImuSample s;
  EXPECT_EQ(imu.read(s), hal::ReadStatus::kFault);
}

TEST(SpiImu, DeadBusIsABusErrorNotNoDevice) {
  ImuChipModel chip(Chip::kMpu6000);
  chip.bus_dead = true;
  FixedClock clk;
  SpiImu imu(chip, clk, {});
  const auto r = imu.init(kRegHz, kDataHz);
  ASSERT_FALSE(r);
  EXPECT_EQ(r.error(), Error::kBusError);
}

TEST(SpiImu, RegisterThatDoesNotReadBackIsAConfigMismatch) {
  ImuChipModel chip(Chip::kMpu6000);
  chip.make_register_read_only(reg::kMpuGyroConfig);
  FixedClock clk;
  SpiImu imu(chip, clk, {});
  const auto r = imu.init(kRegHz, kDataHz);
  ASSERT_FALSE(r);
  EXPECT_EQ(r.error(), Error::kConfigMismatch);
}

TEST(SpiImu, Mpu6000SampleIsScaledToSiInBodyFrd) {
  ImuChipModel chip(Chip::kMpu6000);
  FixedClock clk;
  SpiImu imu(chip, clk, {});
  ASSERT_TRUE(imu.init(kRegHz, kDataHz));
  // Level at rest: chip Z (up) reads +1 g = 2048 LSB; roll rate +100 deg/s = 1640 LSB,
  // pitch rate (chip Y, left) +50 deg/s = 820 LSB.
  chip.set_sample({0, 0, 2048}, {1640, 820, 0}, 0);
  hal::ImuSample s;
  ASSERT_EQ(imu.read(s), hal::ReadStatus::kNew);
  EXPECT_NEAR(s.accel_m_s2[2], -kG, 1e-4f);         // FRD: level reads (0, 0, -g)
  EXPECT_NEAR(s.accel_m_s2[0], 0.0f, 1e-6f);
  EXPECT_NEAR(s.gyro_rad_s[0], 100.0f * kDeg, 1e-4f);
  EXPECT_NEAR(s.gyro_rad_s[1], -50.0f * kDeg, 1e-4f);   // left axis -> right axis flips sign
  EXPECT_NEAR(imu.last_temperature_c(), 36.53f, 1e-3f);
  EXPECT_EQ(s.timestamp_us, clk.t);
}

TEST(SpiImu, NoNewSampleIsNoDataNotAStaleRepeat) {
  ImuChipModel chip(Chip::kIcm42688p);
  FixedClock clk;
  SpiImu imu(chip, clk, {});
  ASSERT_TRUE(imu.init(kRegHz, kDataHz));
  chip.set_sample({100, 200, 2048}, {0, 0, -164}, 0);
  hal::ImuSample s;
  ASSERT_EQ(imu.read(s), hal::ReadStatus::kNew);
  EXPECT_NEAR(s.gyro_rad_s[2], 10.0f * kDeg, 1e-4f);   // chip Z up -> body Z down
  EXPECT_NEAR(s.accel_m_s2[0], 100.0f / 2048.0f * kG, 1e-4f);
  EXPECT_NEAR(s.accel_m_s2[1], -200.0f / 2048.0f * kG, 1e-4f);
  EXPECT_EQ(imu.read(s), hal::ReadStatus::kNoData);
}

TEST(SpiImu, BoardOrientationRotatesIntoTheVehicleFrame) {
  ImuChipModel chip(Chip::kMpu6000);
  FixedClock clk;
  // CW180 about Z (MatekF405): body x = -chip x, body y = -chip y.
  SpiImu imu(chip, clk, Orientation{{0, 1, 2}, {-1, -1, 1}});
  ASSERT_TRUE(imu.init(kRegHz, kDataHz));
  chip.set_sample({2048, 0, 2048}, {1640, 0, 0}, 0);
  hal::ImuSample s;
  ASSERT_EQ(imu.read(s), hal::ReadStatus::kNew);
  EXPECT_NEAR(s.accel_m_s2[0], -kG, 1e-4f);
  EXPECT_NEAR(s.gyro_rad_s[0], -100.0f * kDeg, 1e-4f);
  EXPECT_NEAR(s.accel_m_s2[2], -kG, 1e-4f);
}

TEST(SpiImu, BusFailureDuringReadIsAFaultAndCounted) {
  ImuChipModel chip(Chip::kMpu6000);
  FixedClock clk;
  SpiImu imu(chip, clk, {});
  ASSERT_TRUE(imu.init(kRegHz, kDataHz));
  chip.set_sample({0, 0, 2048}, {0, 0, 0}, 0);
  chip.bus_dead = true;
  hal::ImuSample s;
  EXPECT_EQ(imu.read(s), hal::ReadStatus::kFault);
  EXPECT_EQ(imu.bus_errors(), 1u);
}

TEST(SpiImu, IntegrationIntervalFollowsTheClock) {
  ImuChipModel chip(Chip::kMpu6000);
  FixedClock clk;
  SpiImu imu(chip, clk, {});
  ASSERT_TRUE(imu.init(kRegHz, kDataHz));
  hal::ImuSample s;
  chip.set_sample({0, 0, 2048}, {0, 0, 0}, 0);
  ASSERT_EQ(imu.read(s), hal::ReadStatus::kNew);
  EXPECT_EQ(s.integration_interval_s, 0.0f);
  clk.t += 1000;
  chip.set_sample({0, 0, 2048}, {0, 0, 0}, 0);
  ASSERT_EQ(imu.read(s), hal::ReadStatus::kNew);
  EXPECT_NEAR(s.integration_interval_s, 1e-3f, 1e-7f);
}

}  // namespace
}  // namespace canopy::imu

namespace canopy::imu {
namespace {

// A clock that moves 10 us every time it is read (the driver's busy wait reads it).
class TickingClock final : public hal::Clock {
 public:
  uint64_t now_us() const override { return t += 10; }
  mutable uint64_t t = 0;
};

TEST(SpiImu, Mpu6000InitWaitsTheDatasheetResetTime) {
  ImuChipModel chip(Chip::kMpu6000);
  TickingClock clk;
  SpiImu imu(chip, clk, {});
  ASSERT_TRUE(imu.init(kRegHz, kDataHz));
  EXPECT_GE(clk.t, 100'000u);   // >= 100 ms between reset and configuration
  EXPECT_LT(clk.t, 200'000u);
}

TEST(SpiImu, Icm42688pInitWaitsOneMillisecondAfterSoftReset) {
  ImuChipModel chip(Chip::kIcm42688p);
  TickingClock clk;
  SpiImu imu(chip, clk, {});
  ASSERT_TRUE(imu.init(kRegHz, kDataHz));
  EXPECT_GE(clk.t, 1'000u);
  EXPECT_LT(clk.t, 50'000u);
}

}  // namespace
}  // namespace canopy::imu

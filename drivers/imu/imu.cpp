#include "drivers/imu/imu.hpp"

namespace canopy::imu {
namespace {
constexpr int kWhoAmIAttempts = 3;
constexpr float kPi = 3.14159265358979f;
constexpr float kDegToRad = kPi / 180.0f;
constexpr float kGyroScale = kDegToRad / kGyroLsbPerDegS;       // rad/s per LSB
constexpr float kAccelScale = kStandardGravity / kAccelLsbPerG;  // m/s^2 per LSB
// Temperature: MPU6000 T = raw/340 + 36.53 C; ICM-42688-P T = raw/132.48 + 25 C.
constexpr float kMpuTempLsbPerC = 340.0f, kMpuTempOffsetC = 36.53f;
constexpr float kIcmTempLsbPerC = 132.48f, kIcmTempOffsetC = 25.0f;

// MPU6000 configuration values.
constexpr uint8_t kMpuReset = 0x80, kMpuClockPllZ = 0x03, kMpuI2cIfDis = 0x10,
                  kMpuDlpf188Hz = 0x01, kMpuGyro2000 = 0x18, kMpuAccel16g = 0x18,
                  kMpuDataReadyEnable = 0x01, kMpuSampleDiv1k = 0x00;
// ICM-42688-P configuration values: FS_SEL 0 (max range) in bits 7:5, ODR 1 kHz = 0b0110.
constexpr uint8_t kIcmSoftReset = 0x01, kIcmGyroAccelLowNoise = 0x0F, kIcmFsMaxOdr1k = 0x06;
constexpr uint8_t kDataReadyBitMpu = 0x01, kDataReadyBitIcm = 0x08;
// Start-up times after a device reset (datasheets): MPU6000 100 ms, ICM-42688-P 1 ms.
constexpr uint64_t kMpuResetUs = 100'000, kIcmResetUs = 1'000;
// Bound on clock reads while waiting: a clock that does not advance (a stopped or simulated
// clock) ends the wait instead of hanging; ~0.3 s of polling on a 168 MHz F405.
constexpr uint32_t kMaxWaitPolls = 2'000'000;

int16_t be16(const uint8_t* p) {
  return static_cast<int16_t>(static_cast<uint16_t>((p[0] << 8) | p[1]));
}
}  // namespace

const char* to_string(Chip c) {
  switch (c) {
    case Chip::kNone: return "none";
    case Chip::kMpu6000: return "MPU6000";
    case Chip::kIcm42688p: return "ICM-42688-P";
  }
  return "unknown";
}

const char* to_string(Error e) {
  switch (e) {
    case Error::kNoDevice:
      return "no IMU answered: WHO_AM_I matched neither MPU6000 (0x68) nor ICM-42688-P (0x47)";
    case Error::kBusError: return "IMU SPI transfer timed out";
    case Error::kConfigMismatch: return "IMU configuration register did not read back";
  }
  return "unknown";
}

void SpiImu::wait_us(uint64_t us) {
  const uint64_t start = clock_.now_us();
  for (uint32_t i = 0; i < kMaxWaitPolls && clock_.now_us() - start < us; ++i) {
  }
}

bool SpiImu::write_checked(uint8_t r, uint8_t value) {
  if (!spi::write_register(dev_, r, value)) return false;
  uint8_t back = 0;
  if (!spi::read_registers(dev_, r, std::span<uint8_t>(&back, 1))) return false;
  return back == value;
}

Expected<Chip, Error> SpiImu::init(uint32_t reg_clock_hz, uint32_t data_clock_hz) {
  chip_ = Chip::kNone;
  dev_.set_clock_hz(reg_clock_hz);
  bool any_transfer = false;
  for (int i = 0; i < kWhoAmIAttempts; ++i) {
    uint8_t id = 0;
    if (!spi::read_registers(dev_, reg::kWhoAmI, std::span<uint8_t>(&id, 1))) continue;
    any_transfer = true;
    who_am_i_ = id;
    Expected<Chip, Error> r = unexpected(Error::kNoDevice);
    if (id == reg::kMpu6000Id) {
      r = configure_mpu6000();
    } else if (id == reg::kIcm42688pId) {
      r = configure_icm42688p();
    } else {
      continue;
    }
    if (r) {
      chip_ = *r;
      dev_.set_clock_hz(data_clock_hz);
    }
    return r;
  }
  return unexpected(any_transfer ? Error::kNoDevice : Error::kBusError);
}

Expected<Chip, Error> SpiImu::configure_mpu6000() {
  if (!spi::write_register(dev_, reg::kMpuPwrMgmt1, kMpuReset)) return unexpected(Error::kBusError);
  wait_us(kMpuResetUs);   // configuration below is also verified by read-back
  const struct { uint8_t reg, value; } steps[] = {
      {reg::kMpuPwrMgmt1, kMpuClockPllZ},   {reg::kMpuUserCtrl, kMpuI2cIfDis},
      {reg::kMpuSmplrtDiv, kMpuSampleDiv1k}, {reg::kMpuConfig, kMpuDlpf188Hz},
      {reg::kMpuGyroConfig, kMpuGyro2000},  {reg::kMpuAccelConfig, kMpuAccel16g},
      {reg::kMpuIntEnable, kMpuDataReadyEnable}};
  for (const auto& s : steps) {
    if (!write_checked(s.reg, s.value)) return unexpected(Error::kConfigMismatch);
  }
  return Chip::kMpu6000;
}

Expected<Chip, Error> SpiImu::configure_icm42688p() {
  if (!spi::write_register(dev_, reg::kIcmBankSel, 0)) return unexpected(Error::kBusError);
  if (!spi::write_register(dev_, reg::kIcmDeviceConfig, kIcmSoftReset)) {
    return unexpected(Error::kBusError);
  }
  wait_us(kIcmResetUs);
  const struct { uint8_t reg, value; } steps[] = {{reg::kIcmBankSel, 0},
                                                  {reg::kIcmGyroConfig0, kIcmFsMaxOdr1k},
                                                  {reg::kIcmAccelConfig0, kIcmFsMaxOdr1k},
                                                  {reg::kIcmPwrMgmt0, kIcmGyroAccelLowNoise}};
  for (const auto& s : steps) {
    if (!write_checked(s.reg, s.value)) return unexpected(Error::kConfigMismatch);
  }
  return Chip::kIcm42688p;
}

hal::ReadStatus SpiImu::read(hal::ImuSample& out) {
  if (chip_ == Chip::kNone) return hal::ReadStatus::kFault;
  const bool mpu = chip_ == Chip::kMpu6000;
  uint8_t status = 0;
  if (!spi::read_registers(dev_, mpu ? reg::kMpuIntStatus : reg::kIcmIntStatus,
                           std::span<uint8_t>(&status, 1))) {
    bus_errors_.bump();
    return hal::ReadStatus::kFault;
  }
  if (!(status & (mpu ? kDataReadyBitMpu : kDataReadyBitIcm))) return hal::ReadStatus::kNoData;

  constexpr std::size_t kBurst = 14;
  std::array<uint8_t, kBurst> b{};
  if (!spi::read_registers(dev_, mpu ? reg::kMpuAccelXoutH : reg::kIcmTempData1, b)) {
    bus_errors_.bump();
    return hal::ReadStatus::kFault;
  }
  // MPU6000 burst: accel[6] temp[2] gyro[6]; ICM-42688-P: temp[2] accel[6] gyro[6].
  const uint8_t* acc = mpu ? &b[0] : &b[2];
  const uint8_t* temp = mpu ? &b[6] : &b[0];
  const uint8_t* gyr = &b[8];
  temperature_c_ = mpu ? static_cast<float>(be16(temp)) / kMpuTempLsbPerC + kMpuTempOffsetC
                       : static_cast<float>(be16(temp)) / kIcmTempLsbPerC + kIcmTempOffsetC;

  // Chip axes are X forward, Y left, Z up (FLU); the body frame is FRD.
  std::array<float, 3> g_frd{}, a_frd{};
  const float flu_to_frd[3] = {1.0f, -1.0f, -1.0f};
  for (std::size_t i = 0; i < 3; ++i) {
    g_frd[i] = flu_to_frd[i] * static_cast<float>(be16(gyr + 2 * i)) * kGyroScale;
    // Specific force: the chip reads +1 g on Z (up) at rest, so FRD Z reads -g as hal wants.
    a_frd[i] = flu_to_frd[i] * static_cast<float>(be16(acc + 2 * i)) * kAccelScale;
  }
  const uint64_t now = clock_.now_us();
  out.timestamp_us = now;
  for (std::size_t i = 0; i < 3; ++i) {
    const float s = static_cast<float>(orientation_.sign[i]);
    out.gyro_rad_s[i] = s * g_frd[orientation_.axis[i]];
    out.accel_m_s2[i] = s * a_frd[orientation_.axis[i]];
  }
  out.integration_interval_s =
      last_sample_us_ == 0 ? 0.0f : static_cast<float>(now - last_sample_us_) * 1e-6f;
  last_sample_us_ = now;
  return hal::ReadStatus::kNew;
}

}  // namespace canopy::imu

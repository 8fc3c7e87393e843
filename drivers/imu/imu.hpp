// imu: SPI gyro/accelerometer driver (InvenSense MPU6000 and TDK ICM-42688-P) as hal::Imu.
// Owns the chip's configuration: probe by WHO_AM_I, reset, +-2000 deg/s, +-16 g, 1 kHz output,
// data-ready polled; converts to SI in the body frame FRD through the board's orientation.
// Never allocates or blocks beyond the SPI driver's bounded waits. Not for interrupts.
#pragma once

#include <array>
#include <cstdint>

#include "drivers/spi/spi.hpp"
#include "firmware/base/base.hpp"
#include "firmware/hal/hal.hpp"

namespace canopy::imu {

enum class Chip : uint8_t { kNone, kMpu6000, kIcm42688p };
const char* to_string(Chip c);

enum class Error : uint8_t {
  kNoDevice,        // WHO_AM_I matched no supported chip (absent, unpowered, wrong CS)
  kBusError,        // SPI transfer timed out
  kConfigMismatch,  // a configuration register did not read back what was written
};
const char* to_string(Error e);

// Signed axis permutation from the chip frame (converted to FRD) to the vehicle body:
// body[i] = sign[i] * chip_frd[axis[i]].
struct Orientation {
  std::array<uint8_t, 3> axis{0, 1, 2};
  std::array<int8_t, 3> sign{1, 1, 1};
};

// Register facts used by the driver and by the test's chip models.
namespace reg {
inline constexpr uint8_t kWhoAmI = 0x75;   // same address on both chips
inline constexpr uint8_t kMpu6000Id = 0x68;
inline constexpr uint8_t kIcm42688pId = 0x47;
// MPU6000
inline constexpr uint8_t kMpuSmplrtDiv = 0x19, kMpuConfig = 0x1A, kMpuGyroConfig = 0x1B,
                         kMpuAccelConfig = 0x1C, kMpuIntEnable = 0x38, kMpuIntStatus = 0x3A,
                         kMpuAccelXoutH = 0x3B, kMpuUserCtrl = 0x6A, kMpuPwrMgmt1 = 0x6B;
// ICM-42688-P (bank 0)
inline constexpr uint8_t kIcmDeviceConfig = 0x11, kIcmTempData1 = 0x1D, kIcmIntStatus = 0x2D,
                         kIcmPwrMgmt0 = 0x4E, kIcmGyroConfig0 = 0x4F, kIcmAccelConfig0 = 0x50,
                         kIcmBankSel = 0x76;
}  // namespace reg

// Full-scale settings (both chips): +-2000 deg/s -> 16.4 LSB/(deg/s), +-16 g -> 2048 LSB/g.
inline constexpr float kGyroLsbPerDegS = 16.4f;
inline constexpr float kAccelLsbPerG = 2048.0f;
inline constexpr float kStandardGravity = 9.80665f;

class SpiImu final : public hal::Imu {
 public:
  SpiImu(spi::Device& dev, const hal::Clock& clock, Orientation orientation)
      : dev_(dev), clock_(clock), orientation_(orientation) {}

  // Identifies the chip (retries WHO_AM_I a bounded number of times), resets and configures
  // it, and checks the configuration reads back. Until this succeeds read() reports kFault.
  // reg_clock_hz: SPI clock for configuration (MPU6000: <= 1 MHz); data_clock_hz for reads.
  Expected<Chip, Error> init(uint32_t reg_clock_hz, uint32_t data_clock_hz);
  Chip chip() const { return chip_; }
  uint8_t last_who_am_i() const { return who_am_i_; }

  // kNew with a scaled sample, kNoData when the chip has no new sample, kFault when the chip
  // is absent/unconfigured or the bus failed.
  hal::ReadStatus read(hal::ImuSample& out) override;
  float last_temperature_c() const { return temperature_c_; }

  uint32_t bus_errors() const { return bus_errors_.value; }

 private:
  Expected<Chip, Error> configure_mpu6000();
  Expected<Chip, Error> configure_icm42688p();
  bool write_checked(uint8_t reg, uint8_t value);
  void wait_us(uint64_t us);   // bounded busy wait on the clock (init only)

  spi::Device& dev_;
  const hal::Clock& clock_;
  Orientation orientation_;
  Chip chip_ = Chip::kNone;
  uint8_t who_am_i_ = 0;
  uint64_t last_sample_us_ = 0;
  float temperature_c_ = 0.0f;
  SaturatingCounter bus_errors_;
};

}  // namespace canopy::imu

// SPI device models of the MPU6000 and ICM-42688-P: a 128-register file answering the
// "bit 7 = read" protocol with auto-increment, self-clearing reset bits, a data-ready flag
// and sample registers the test sets in chip units.
#pragma once

#include <array>
#include <cstdint>
#include <span>

#include "drivers/imu/imu.hpp"
#include "drivers/spi/spi.hpp"

namespace canopy::test {

class ImuChipModel final : public spi::Device {
 public:
  explicit ImuChipModel(imu::Chip chip) : chip_(chip) {
    regs_[imu::reg::kWhoAmI] = chip == imu::Chip::kMpu6000 ? imu::reg::kMpu6000Id
                               : chip == imu::Chip::kIcm42688p ? imu::reg::kIcm42688pId
                                                               : 0x00;
  }

  bool transfer(std::span<const uint8_t> tx, std::span<uint8_t> rx) override {
    ++transfers;
    if (bus_dead) return false;
    if (tx.empty()) return true;
    const bool is_read = (tx[0] & spi::kReadFlag) != 0;
    uint8_t reg = static_cast<uint8_t>(tx[0] & 0x7F);
    rx[0] = 0;
    for (std::size_t i = 1; i < tx.size(); ++i, reg = static_cast<uint8_t>((reg + 1) & 0x7F)) {
      if (is_read) {
        rx[i] = chip_ == imu::Chip::kNone ? 0 : regs_[reg];
        if (reg == status_reg()) regs_[reg] = static_cast<uint8_t>(regs_[reg] & ~ready_bit());
      } else {
        write_reg(reg, tx[i]);
        rx[i] = 0;
      }
    }
    return true;
  }
  uint32_t set_clock_hz(uint32_t hz) override {
    clock_hz = hz;
    return hz;
  }

  // Raw chip-frame sample (LSB), marks data ready.
  void set_sample(std::array<int16_t, 3> accel, std::array<int16_t, 3> gyro, int16_t temp) {
    const uint8_t base = chip_ == imu::Chip::kMpu6000 ? imu::reg::kMpuAccelXoutH
                                                      : imu::reg::kIcmTempData1;
    std::array<int16_t, 7> words{};
    if (chip_ == imu::Chip::kMpu6000) {
      words = {accel[0], accel[1], accel[2], temp, gyro[0], gyro[1], gyro[2]};
    } else {
      words = {temp, accel[0], accel[1], accel[2], gyro[0], gyro[1], gyro[2]};
    }
    for (std::size_t i = 0; i < words.size(); ++i) {
      const uint16_t w = static_cast<uint16_t>(words[i]);
      regs_[base + 2 * i] = static_cast<uint8_t>(w >> 8);
      regs_[base + 2 * i + 1] = static_cast<uint8_t>(w & 0xFF);
    }
    regs_[status_reg()] = static_cast<uint8_t>(regs_[status_reg()] | ready_bit());
  }
  uint8_t reg(uint8_t r) const { return regs_[r]; }
  void make_register_read_only(uint8_t r) { read_only_ = r; }

  bool bus_dead = false;
  uint32_t clock_hz = 0;
  int transfers = 0;
  int resets = 0;

 private:
  uint8_t status_reg() const {
    return chip_ == imu::Chip::kMpu6000 ? imu::reg::kMpuIntStatus : imu::reg::kIcmIntStatus;
  }
  uint8_t ready_bit() const { return chip_ == imu::Chip::kMpu6000 ? 0x01 : 0x08; }
  void write_reg(uint8_t r, uint8_t v) {
    if (r == imu::reg::kWhoAmI || r == read_only_) return;
    if (chip_ == imu::Chip::kMpu6000 && r == imu::reg::kMpuPwrMgmt1 && (v & 0x80)) {
      ++resets;
      regs_[r] = 0x40;   // reset value: sleep
      return;
    }
    if (chip_ == imu::Chip::kIcm42688p && r == imu::reg::kIcmDeviceConfig && (v & 0x01)) {
      ++resets;
      return;
    }
    regs_[r] = v;
  }

  imu::Chip chip_;
  std::array<uint8_t, 128> regs_{};
  uint8_t read_only_ = 0xFF;
};

}  // namespace canopy::test

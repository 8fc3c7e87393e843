// spi: the SPI-device interface sensor drivers are written against (one chip select, full
// duplex). Implemented by drivers/stm32_spi on MCUs and by device models in host tests.
// Interface only: owns nothing, never allocates. Not for interrupts.
#pragma once

#include <cstddef>
#include <cstdint>
#include <span>

namespace canopy::spi {

class Device {
 public:
  virtual ~Device() = default;
  // One transaction with chip select asserted throughout: sends tx, receives rx.size() bytes
  // (rx.size() == tx.size()). Returns false when the bus timed out (nothing valid in rx).
  virtual bool transfer(std::span<const uint8_t> tx, std::span<uint8_t> rx) = 0;
  // Clock for the following transfers (drivers may use a slow clock for configuration
  // registers and a fast one for data). Returns the rate actually set (<= hz).
  virtual uint32_t set_clock_hz(uint32_t hz) = 0;
};

// Register helpers for the common "bit 7 = read" register protocol (InvenSense, Bosch).
inline constexpr uint8_t kReadFlag = 0x80;
inline constexpr std::size_t kMaxBurst = 32;

// Reads out.size() (<= kMaxBurst) consecutive registers starting at reg.
bool read_registers(Device& dev, uint8_t reg, std::span<uint8_t> out);
bool write_register(Device& dev, uint8_t reg, uint8_t value);

}  // namespace canopy::spi

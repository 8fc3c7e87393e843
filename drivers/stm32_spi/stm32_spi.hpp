// stm32_spi: an STM32 SPI peripheral as spi::Device (master, mode 3, 8-bit, software chip
// select on a GPIO). Polled byte by byte; each byte waits at most kPollsPerByte register
// polls, so a missing or stuck peripheral gives a failed transfer, never a hang.
// Not for interrupts; one device per instance (share the bus by sharing the instance).
#pragma once

#include <cstdint>
#include <span>

#include "drivers/spi/spi.hpp"
#include "drivers/stm32/stm32.hpp"
#include "firmware/base/base.hpp"

namespace canopy::stm32 {

namespace spi_reg {
inline constexpr uintptr_t kCr1 = 0x00, kCr2 = 0x04, kSr = 0x08, kDr = 0x0C;
inline constexpr uint32_t kCr1Cpha = 1u << 0, kCr1Cpol = 1u << 1, kCr1Mstr = 1u << 2,
                          kCr1BrShift = 3, kCr1BrMask = 0x7u << 3, kCr1Spe = 1u << 6,
                          kCr1Ssi = 1u << 8, kCr1Ssm = 1u << 9;
inline constexpr uint32_t kSrRxne = 1u << 0, kSrTxe = 1u << 1, kSrBsy = 1u << 7;
}  // namespace spi_reg

class SpiMaster final : public spi::Device {
 public:
  static constexpr uint32_t kPollsPerByte = 10'000;

  SpiMaster(Mmio& mmio, uintptr_t base, Pin chip_select)
      : mmio_(mmio), base_(base), cs_(chip_select) {}

  // pclk_hz: the SPI's bus clock. Configures pins' chip select high and the peripheral off
  // the bus until the first transfer; starts at the slowest clock.
  void init(uint32_t pclk_hz);
  bool transfer(std::span<const uint8_t> tx, std::span<uint8_t> rx) override;
  uint32_t set_clock_hz(uint32_t hz) override;

  uint32_t timeouts() const { return timeouts_.value; }

 private:
  Mmio& mmio_;
  uintptr_t base_;
  Pin cs_;
  uint32_t pclk_hz_ = 0;
  SaturatingCounter timeouts_;
};

}  // namespace canopy::stm32

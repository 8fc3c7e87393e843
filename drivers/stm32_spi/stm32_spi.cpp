#include "drivers/stm32_spi/stm32_spi.hpp"

namespace canopy::stm32 {
namespace {
constexpr uint32_t kMaxBaudCode = 7;   // f_pclk / 256
}

void SpiMaster::init(uint32_t pclk_hz) {
  pclk_hz_ = pclk_hz;
  configure_pin(mmio_, cs_, PinMode::kOutput);
  write_pin(mmio_, cs_, true);
  // Mode 3 (CPOL=1, CPHA=1), master, software NSS held high, slowest clock.
  mmio_.write32(base_ + spi_reg::kCr1, spi_reg::kCr1Cpha | spi_reg::kCr1Cpol | spi_reg::kCr1Mstr |
                                           (kMaxBaudCode << spi_reg::kCr1BrShift) |
                                           spi_reg::kCr1Ssm | spi_reg::kCr1Ssi | spi_reg::kCr1Spe);
}

uint32_t SpiMaster::set_clock_hz(uint32_t hz) {
  // Baud-rate code n divides pclk by 2^(n+1); choose the fastest not above hz.
  uint32_t code = 0;
  while (code < kMaxBaudCode && (pclk_hz_ >> (code + 1)) > hz) ++code;
  mmio_.modify32(base_ + spi_reg::kCr1, spi_reg::kCr1BrMask, code << spi_reg::kCr1BrShift);
  return pclk_hz_ >> (code + 1);
}

bool SpiMaster::transfer(std::span<const uint8_t> tx, std::span<uint8_t> rx) {
  CANOPY_ASSERT(tx.size() == rx.size());
  write_pin(mmio_, cs_, false);
  bool ok = true;
  for (std::size_t i = 0; i < tx.size() && ok; ++i) {
    ok = mmio_.wait_for(base_ + spi_reg::kSr, spi_reg::kSrTxe, spi_reg::kSrTxe, kPollsPerByte);
    if (!ok) break;
    mmio_.write32(base_ + spi_reg::kDr, tx[i]);
    ok = mmio_.wait_for(base_ + spi_reg::kSr, spi_reg::kSrRxne, spi_reg::kSrRxne, kPollsPerByte);
    if (!ok) break;
    rx[i] = static_cast<uint8_t>(mmio_.read32(base_ + spi_reg::kDr) & 0xFFu);
  }
  if (ok) {
    ok = mmio_.wait_for(base_ + spi_reg::kSr, spi_reg::kSrBsy, 0, kPollsPerByte);
  }
  write_pin(mmio_, cs_, true);
  if (!ok) timeouts_.bump();
  return ok;
}

}  // namespace canopy::stm32

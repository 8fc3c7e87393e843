// stm32_usart: an STM32 USART as the hal::Console (the CLI's serial port). Owns the USART's
// registers and a fixed receive ring filled by on_irq(); never allocates. write() blocks for at
// most kTxPollsPerByte polls per byte and counts what it had to drop; read() never blocks.
// on_irq() is the only member safe to call from the USART interrupt.
#pragma once

#include <array>
#include <cstddef>
#include <cstdint>
#include <span>

#include "drivers/stm32/stm32.hpp"
#include "firmware/base/base.hpp"
#include "firmware/hal/hal.hpp"

namespace canopy::stm32 {

namespace usart {
inline constexpr uintptr_t kSr = 0x00, kDr = 0x04, kBrr = 0x08, kCr1 = 0x0C, kCr2 = 0x10,
                           kCr3 = 0x14;
inline constexpr uint32_t kSrOre = 1u << 3, kSrRxne = 1u << 5, kSrTc = 1u << 6,
                          kSrTxe = 1u << 7;
inline constexpr uint32_t kCr1Re = 1u << 2, kCr1Te = 1u << 3, kCr1Rxneie = 1u << 5,
                          kCr1Ue = 1u << 13;
}  // namespace usart

enum class UsartError : uint8_t { kBadBaud };

class UsartConsole final : public hal::Console {
 public:
  static constexpr std::size_t kRxCapacity = 256;
  static constexpr uint32_t kTxPollsPerByte = 20'000;   // > 1 byte time at 9600 baud, 168 MHz

  UsartConsole(Mmio& mmio, uintptr_t base) : mmio_(mmio), base_(base) {}

  // 8N1, oversampling by 16, receive interrupt enabled. pclk_hz: the USART's bus clock.
  // Fails when baud is 0 or the divider does not fit BRR (names the problem, programs nothing).
  Status<UsartError> init(uint32_t pclk_hz, uint32_t baud);
  uint32_t brr() const { return brr_; }

  // Moves every received byte into the ring (also usable by polling from the main loop).
  void on_irq();

  std::size_t read(std::span<char> out) override;
  void write(std::span<const char> text) override;
  void write(const char* text);

  uint32_t rx_overruns() const { return rx_overruns_.value; }   // ring full or hardware ORE
  uint32_t tx_dropped() const { return tx_dropped_.value; }

 private:
  Mmio& mmio_;
  uintptr_t base_;
  uint32_t brr_ = 0;
  std::array<char, kRxCapacity> rx_{};
  volatile uint32_t head_ = 0;   // written by on_irq()
  volatile uint32_t tail_ = 0;   // written by read()
  SaturatingCounter rx_overruns_;
  SaturatingCounter tx_dropped_;
};

}  // namespace canopy::stm32

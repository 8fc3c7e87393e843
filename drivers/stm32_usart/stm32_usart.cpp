#include "drivers/stm32_usart/stm32_usart.hpp"

namespace canopy::stm32 {
namespace {
constexpr uint32_t kBrrMax = 0xFFFF;
constexpr uint32_t kBrrMin = 16;          // mantissa >= 1
constexpr uint32_t kMaxRxPerIrq = 64;     // bound on one drain; the FIFO-less USART holds 1
}  // namespace

Status<UsartError> UsartConsole::init(uint32_t pclk_hz, uint32_t baud) {
  if (baud == 0) return unexpected(UsartError::kBadBaud);
  // Oversampling 16: BRR = USARTDIV * 16 = pclk / baud (mantissa:fraction), rounded.
  const uint32_t brr = (pclk_hz + baud / 2) / baud;
  if (brr < kBrrMin || brr > kBrrMax) return unexpected(UsartError::kBadBaud);
  brr_ = brr;
  mmio_.write32(base_ + usart::kCr1, 0);
  mmio_.write32(base_ + usart::kCr2, 0);
  mmio_.write32(base_ + usart::kCr3, 0);
  mmio_.write32(base_ + usart::kBrr, brr_);
  mmio_.write32(base_ + usart::kCr1, usart::kCr1Ue | usart::kCr1Te | usart::kCr1Re | usart::kCr1Rxneie);
  return {};
}

void UsartConsole::on_irq() {
  for (uint32_t i = 0; i < kMaxRxPerIrq; ++i) {
    const uint32_t sr = mmio_.read32(base_ + usart::kSr);
    if (sr & usart::kSrOre) rx_overruns_.bump();   // cleared by the SR-then-DR read below
    if (!(sr & (usart::kSrRxne | usart::kSrOre))) return;
    const char c = static_cast<char>(mmio_.read32(base_ + usart::kDr) & 0xFFu);
    if (!(sr & usart::kSrRxne)) continue;
    const uint32_t head = head_;
    const uint32_t next = (head + 1) % kRxCapacity;
    if (next == tail_) {
      rx_overruns_.bump();
      continue;
    }
    rx_[head] = c;
    head_ = next;
  }
}

std::size_t UsartConsole::read(std::span<char> out) {
  std::size_t n = 0;
  uint32_t tail = tail_;
  while (n < out.size() && tail != head_) {
    out[n++] = rx_[tail];
    tail = (tail + 1) % kRxCapacity;
  }
  tail_ = tail;
  return n;
}

void UsartConsole::write(std::span<const char> text) {
  for (std::size_t i = 0; i < text.size(); ++i) {
    if (!mmio_.wait_for(base_ + usart::kSr, usart::kSrTxe, usart::kSrTxe, kTxPollsPerByte)) {
      // The transmitter is stuck (clock off, model missing): drop the rest, count it.
      for (std::size_t j = i; j < text.size(); ++j) tx_dropped_.bump();
      return;
    }
    mmio_.write32(base_ + usart::kDr, static_cast<uint8_t>(text[i]));
  }
}

void UsartConsole::write(const char* text) {
  std::size_t n = 0;
  constexpr std::size_t kMaxLine = 4096;
  while (n < kMaxLine && text[n] != '\0') ++n;
  write(std::span<const char>(text, n));
}

}  // namespace canopy::stm32

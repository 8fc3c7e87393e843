#include "drivers/stm32_frame_uart/stm32_frame_uart.hpp"

namespace canopy::stm32 {

const char* to_string(FrameUartError e) {
  switch (e) {
    case FrameUartError::kBadBaud: return "baud rate not reachable within 2 % from this bus clock";
    case FrameUartError::kBadFrameConfig: return "frame size or timeouts refused by the receiver";
  }
  return "?";
}

Status<FrameUartError> FrameUart::init(uint32_t pclk_hz, uint32_t baud,
                                       const frame_link::Config& frames) {
  if (baud == 0) return unexpected(FrameUartError::kBadBaud);
  // Oversampling 16: BRR = USARTDIV * 16 = pclk / baud (mantissa:fraction), rounded.
  const uint32_t brr = (pclk_hz + baud / 2) / baud;
  if (brr < frame_uart::kBrrMin || brr > frame_uart::kBrrMax) return unexpected(FrameUartError::kBadBaud);
  const uint64_t actual = pclk_hz / brr;
  const uint64_t diff = actual > baud ? actual - baud : baud - actual;
  if (diff * 1'000'000u > uint64_t{frame_uart::kMaxBaudErrorPpm} * baud) {
    return unexpected(FrameUartError::kBadBaud);
  }
  if (!receiver_.configure(frames)) return unexpected(FrameUartError::kBadFrameConfig);
  brr_ = brr;
  mmio_.write32(base_ + usart::kCr1, 0);
  mmio_.write32(base_ + usart::kCr2, 0);
  mmio_.write32(base_ + usart::kCr3, 0);
  mmio_.write32(base_ + usart::kBrr, brr_);
  mmio_.write32(base_ + usart::kCr1, usart::kCr1Ue | usart::kCr1Re | usart::kCr1Rxneie);
  return {};
}

void FrameUart::push(uint8_t byte) {
  const uint32_t head = head_.load(std::memory_order_relaxed);
  if (head - tail_.load(std::memory_order_acquire) >= kRingEntries) {
    ring_overflows_.bump();
    pending_loss_ = true;
    return;
  }
  ring_[head & (kRingEntries - 1)] = static_cast<uint16_t>(byte | (pending_loss_ ? kLossBefore : 0u));
  pending_loss_ = false;
  head_.store(head + 1, std::memory_order_release);
}

void FrameUart::on_irq() {
  // One byte per interrupt: the USART holds one, and a byte that arrives meanwhile keeps RXNE
  // set, so the interrupt is taken again at once.
  constexpr uint32_t kAnyRx = usart::kSrRxne | usart::kSrOre | frame_uart::kSrFe | frame_uart::kSrNf;
  const uint32_t sr = mmio_.read32(base_ + usart::kSr);
  if (!(sr & kAnyRx)) return;
  // Reading SR then DR clears ORE, FE and NF (RM0090 30.6.1).
  const uint8_t byte = static_cast<uint8_t>(mmio_.read32(base_ + usart::kDr) & 0xFFu);
  if (sr & (frame_uart::kSrFe | frame_uart::kSrNf)) {
    line_errors_.bump();
    pending_loss_ = true;
  } else if (sr & usart::kSrRxne) {
    push(byte);
  }
  // ORE: the byte in DR is good, the one after it was lost.
  if (sr & usart::kSrOre) {
    hw_overruns_.bump();
    pending_loss_ = true;
  }
}

void FrameUart::poll() {
  const uint64_t now = clock_.now_us();
  uint32_t tail = tail_.load(std::memory_order_relaxed);
  const uint32_t head = head_.load(std::memory_order_acquire);
  std::array<uint8_t, kFeedChunk> chunk{};
  std::size_t n = 0;
  // head - tail <= kRingEntries: the loop is bounded by the ring.
  while (tail != head) {
    const uint16_t entry = ring_[tail & (kRingEntries - 1)];
    ++tail;
    if (entry & kLossBefore) {
      receiver_.feed(std::span<const uint8_t>(chunk.data(), n), now);
      n = 0;
      receiver_.note_lost_bytes();
    }
    chunk[n++] = static_cast<uint8_t>(entry & 0xFFu);
    if (n == chunk.size()) {
      receiver_.feed(chunk, now);
      n = 0;
    }
  }
  receiver_.feed(std::span<const uint8_t>(chunk.data(), n), now);
  tail_.store(tail, std::memory_order_release);
  receiver_.poll(now);
}

hal::ReadStatus FrameUart::grab(hal::CameraFrame& out) {
  poll();
  const uint64_t now = clock_.now_us();
  frame_link::Frame f;
  if (receiver_.take(now, f)) {
    out.bgr = f.bgr;
    out.width = f.width;
    out.height = f.height;
    out.timestamp_us = f.capture_us;
    return hal::ReadStatus::kNew;
  }
  return receiver_.stale(now) ? hal::ReadStatus::kFault : hal::ReadStatus::kNoData;
}

}  // namespace canopy::stm32

// stm32_frame_uart: the camera co-processor link on an STM32 USART (MatekF405: USART3, RX PC11,
// 2 Mbaud 8N1) as a hal::Camera. Owns the USART's receive registers, a fixed ring the receive
// interrupt fills and the frame_link::Receiver the main loop feeds from it. Never allocates;
// on_irq() takes one byte, poll() moves at most kRingEntries. on_irq() is the
// only member safe to call from the USART interrupt; everything else runs in the main loop.
// Bytes the hardware (ORE), the line (FE/NF) or a full ring lost are marked in the ring, so the
// receiver drops exactly the frame they fell into (frame_link::Drop::kLostBytes).
#pragma once

#include <array>
#include <atomic>
#include <cstddef>
#include <cstdint>

#include "drivers/frame_link/frame_link.hpp"
#include "drivers/stm32/stm32.hpp"
#include "drivers/stm32_usart/stm32_usart.hpp"
#include "firmware/base/base.hpp"
#include "firmware/hal/hal.hpp"

namespace canopy::stm32 {

namespace frame_uart {
inline constexpr uint32_t kSrFe = 1u << 1, kSrNf = 1u << 2;   // framing error, noise
inline constexpr uint32_t kBrrMin = 16;                       // OVER16: mantissa >= 1
inline constexpr uint32_t kBrrMax = 0xFFFF;
inline constexpr uint32_t kMaxBaudErrorPpm = 20'000;          // 2 %: well inside 8N1 tolerance
}  // namespace frame_uart

enum class FrameUartError : uint8_t {
  kBadBaud,          // 0, divider outside BRR, or the nearest divider is > 2 % off
  kBadFrameConfig,   // frame_link::Receiver::configure() refused the configuration
};
const char* to_string(FrameUartError e);

class FrameUart final : public hal::Camera {
 public:
  // 5 ms of bytes at 2 Mbaud (200 bytes/ms): poll() must run at least every 5 ms.
  static constexpr std::size_t kRingEntries = 1024;
  static constexpr std::size_t kFeedChunk = 64;   // bytes handed to the receiver per call

  FrameUart(Mmio& mmio, uintptr_t base, const hal::Clock& clock)
      : mmio_(mmio), base_(base), clock_(clock) {}

  // Receiver only (the co-processor needs no reply): 8N1, oversampling 16, RXNE interrupt.
  // pclk_hz: the USART's bus clock. On error names the fault and programs nothing. The board
  // enables the clock, the RX pin's alternate function and the NVIC line.
  Status<FrameUartError> init(uint32_t pclk_hz, uint32_t baud, const frame_link::Config& frames = {});
  uint32_t brr() const { return brr_; }

  // USART interrupt: moves the received byte into the ring and notes lost ones.
  void on_irq();
  // Main loop: feeds the ring's bytes to the receiver and lets it time out a stopped frame.
  void poll();

  // Polls, then: kNew with the newest complete frame (valid until the next grab()), kNoData
  // when none arrived since the last grab, kFault when the link is stale (no frame accepted
  // for stale_after_us: the co-processor stopped or every frame is refused).
  hal::ReadStatus grab(hal::CameraFrame& out) override;

  const frame_link::Receiver& receiver() const { return receiver_; }
  // Bytes that came by another transport (an emulator's frame channel in HIL) into the same
  // receiver, at the link clock's time. Not for interrupts.
  void feed(std::span<const uint8_t> bytes) { receiver_.feed(bytes, clock_.now_us()); }
  uint32_t hw_overruns() const { return hw_overruns_.value; }       // ORE: a byte was lost
  uint32_t line_errors() const { return line_errors_.value; }       // FE/NF: byte discarded
  uint32_t ring_overflows() const { return ring_overflows_.value; } // poll() fell behind

 private:
  static constexpr uint16_t kLossBefore = 1u << 8;   // ring entry flag: bytes lost before it
  static_assert((kRingEntries & (kRingEntries - 1)) == 0, "ring index masks need a power of two");
  void push(uint8_t byte);

  Mmio& mmio_;
  uintptr_t base_;
  const hal::Clock& clock_;
  uint32_t brr_ = 0;
  std::array<uint16_t, kRingEntries> ring_{};
  std::atomic<uint32_t> head_{0};   // free-running; written by on_irq()
  std::atomic<uint32_t> tail_{0};   // free-running; written by poll()
  bool pending_loss_ = false;       // on_irq() only
  SaturatingCounter hw_overruns_, line_errors_, ring_overflows_;
  frame_link::Receiver receiver_;
};

}  // namespace canopy::stm32

// How fast QEMU's netduinoplus2 USART3 carries camera-link frames into the emulated F405
// (built and driven by bench/frame_link/qemu_link_rate.py). Polls stm32::FrameUart (no
// interrupt: QEMU's USART model is flow-controlled and never overruns) until kFrames frames
// are accepted, then prints the receiver's counters on USART1.
#include <cstdint>

#include "drivers/frame_link/frame_link.hpp"
#include "drivers/stm32_frame_uart/stm32_frame_uart.hpp"

namespace canopy { [[noreturn]] void assert_failed(const char*, int, const char*) { while (true) {} } }
namespace {
namespace fl = canopy::frame_link;
#ifndef FRAMES
#define FRAMES 4
#endif
constexpr uint32_t kFrames = FRAMES;   // frames to accept before reporting
constexpr uint32_t kLoopsPerPoll = 64;
constexpr uintptr_t kUsart1 = 0x40011000;
volatile uint32_t& reg(uintptr_t a) { return *reinterpret_cast<volatile uint32_t*>(a); }
void putc_(char c) { while (!(reg(kUsart1) & (1u << 7))) {} reg(kUsart1 + 4) = static_cast<uint8_t>(c); }
void puts_(const char* s) { while (*s) putc_(*s++); }
void hex(uint32_t v) { const char* d = "0123456789abcdef"; for (int i = 7; i >= 0; --i) putc_(d[(v >> (4 * i)) & 15]); }

// Time is a loop count here: the bench measures throughput, so the timeouts are set far away.
class LoopClock final : public canopy::hal::Clock {
 public:
  uint64_t now_us() const override { return t; }
  uint64_t t = 1;
};
canopy::stm32::DirectMmio g_mmio;
LoopClock g_clock;
canopy::stm32::FrameUart g_uart(g_mmio, canopy::stm32::addr::kUsart3, g_clock);
}  // namespace

extern "C" int canopy_board_main() {
  reg(0x40023844) |= (1u << 4);                   // RCC APB2ENR USART1EN
  reg(kUsart1 + 0x0C) = (1u << 13) | (1u << 3);   // UE | TE
  fl::Config c;
  c.stale_after_us = UINT64_MAX / 2;
  c.byte_gap_us = UINT64_MAX / 2;
  if (!g_uart.init(42'000'000, 2'000'000, c)) puts_("FRAMERX init failed\n");
  puts_("FRAMERX ready\n");
  const fl::Counters& k = g_uart.receiver().counters();
  uint32_t loops = 0;
  while (k.accepted.value < kFrames) {
    g_uart.on_irq();
    if (++loops % kLoopsPerPoll == 0) {
      g_clock.t += 1;
      g_uart.poll();
    }
  }
  uint32_t dropped = 0;
  for (const auto& d : k.dropped) dropped += d.value;
  puts_("FRAMERX accepted "); hex(k.accepted.value); puts_(" dropped "); hex(dropped);
  puts_(" missed "); hex(k.missed.value); puts_("\n");
  while (true) {}
}

// Cortex-M4 (QEMU netduinoplus2 = STM32F405) cost of the camera link, built by
// bench/frame_link/m4_qemu.sh. Prints SysTick ticks for a 4,000,000-instruction calibration
// loop, for kFrames 64x64 frames fed to frame_link::Receiver in 64-byte chunks, and for the
// same frames through stm32::FrameUart one byte per on_irq() (a register model hands over one
// byte per call) with poll() every 200 bytes (1 ms at 2 Mbaud). Under `-icount shift=0` QEMU
// runs one instruction per virtual ns, so ticks / (calibration ticks / 4e6) = instructions.
#include <cstdint>

#include "drivers/frame_link/frame_link.hpp"
#include "drivers/stm32_frame_uart/stm32_frame_uart.hpp"

namespace canopy { [[noreturn]] void assert_failed(const char*, int, const char*) { while (true) {} } }
namespace {
namespace fl = canopy::frame_link;
constexpr uint32_t kFrames = 8;
constexpr std::size_t kChunk = 64;
constexpr std::size_t kBytesPerPoll = 200;
constexpr uintptr_t kUsart1 = 0x40011000;
constexpr uintptr_t kSysTick = 0xE000E010;
volatile uint32_t& reg(uintptr_t a) { return *reinterpret_cast<volatile uint32_t*>(a); }
void putc_(char c) { while (!(reg(kUsart1) & (1u << 7))) {} reg(kUsart1 + 4) = static_cast<uint8_t>(c); }
void puts_(const char* s) { while (*s) putc_(*s++); }
void hex(uint32_t v) { const char* d = "0123456789abcdef"; for (int i = 7; i >= 0; --i) putc_(d[(v >> (4 * i)) & 15]); }
__attribute__((noinline)) void spin(uint32_t n) {  // subs + bne: 2 instructions per iteration
  __asm volatile("1: subs %0, %0, #1\n bne 1b" : "+r"(n) :: "cc");
}
uint32_t elapsed() { return 0x00FFFFFFu - reg(kSysTick + 8); }
void restart() { reg(kSysTick + 8) = 0; }

// The USART receive registers as the driver sees them: one byte ready per arm().
class WireMmio final : public canopy::stm32::Mmio {
 public:
  uint32_t read32(uintptr_t a) override {
    if (a == canopy::stm32::addr::kUsart3 + canopy::stm32::usart::kSr) return ready ? canopy::stm32::usart::kSrRxne : 0u;
    if (a == canopy::stm32::addr::kUsart3 + canopy::stm32::usart::kDr) { ready = false; return byte; }
    return 0;
  }
  void write32(uintptr_t, uint32_t) override {}
  void arm(uint8_t b) { byte = b; ready = true; }
  uint8_t byte = 0;
  bool ready = false;
};
class StepClock final : public canopy::hal::Clock {
 public:
  uint64_t now_us() const override { return t; }
  uint64_t t = 1'000'000;
};

uint8_t g_pixels[fl::kMaxPayloadBytes];
uint8_t g_frame[fl::kMaxFrameBytes];
fl::Receiver g_receiver;
WireMmio g_mmio;
StepClock g_clock;
canopy::stm32::FrameUart g_uart(g_mmio, canopy::stm32::addr::kUsart3, g_clock);

void make_frame(uint32_t seq) {
  for (std::size_t i = 0; i < sizeof g_pixels; ++i) g_pixels[i] = static_cast<uint8_t>(i * 31 + seq * 7);
  (void)fl::encode({seq, g_clock.t}, g_pixels, g_frame);
}
}  // namespace

extern "C" int canopy_board_main() {
  reg(0x40023844) |= (1u << 4);                   // RCC APB2ENR USART1EN
  reg(kUsart1 + 0x0C) = (1u << 13) | (1u << 3);   // UE | TE
  (void)g_receiver.configure({});
  (void)g_uart.init(42'000'000, 2'000'000);
  reg(kSysTick + 4) = 0x00FFFFFF;
  reg(kSysTick) = 5;   // CPU clock, no interrupt
  restart();
  spin(2000000);
  const uint32_t cal = elapsed();
  uint32_t feed = 0, isr = 0, poll = 0;
  canopy::hal::CameraFrame cf;
  fl::Frame f;
  for (uint32_t k = 1; k <= kFrames; ++k) {
    make_frame(k);
    g_clock.t += 100'000;
    restart();
    for (std::size_t at = 0; at < sizeof g_frame; at += kChunk) {
      const std::size_t n = sizeof g_frame - at < kChunk ? sizeof g_frame - at : kChunk;
      g_receiver.feed(std::span<const uint8_t>(g_frame + at, n), g_clock.t);
    }
    feed += elapsed();
    (void)g_receiver.take(g_clock.t, f);
    for (std::size_t at = 0; at < sizeof g_frame; at += kBytesPerPoll) {
      const std::size_t n = sizeof g_frame - at < kBytesPerPoll ? sizeof g_frame - at : kBytesPerPoll;
      restart();
      for (std::size_t i = at; i < at + n; ++i) {
        g_mmio.arm(g_frame[i]);
        g_uart.on_irq();
      }
      isr += elapsed();
      restart();
      g_uart.poll();
      poll += elapsed();
    }
    (void)g_uart.grab(cf);
  }
  puts_("FRAMEM4 spin4M "); hex(cal); puts_(" feed "); hex(feed); puts_(" isr "); hex(isr); puts_(" poll "); hex(poll);
  puts_(" accepted "); hex(g_receiver.counters().accepted.value);
  puts_(" uart_accepted "); hex(g_uart.receiver().counters().accepted.value); puts_("\n");
  while (true) {}
}

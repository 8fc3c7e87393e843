// Cortex-M4 (QEMU netduinoplus2 = STM32F405) run of the logger rig (ulog_rig.hpp without the
// heap: static ring), built by bench/ulog/m4_qemu.sh. Prints SysTick ticks for a
// 4,000,000-instruction calibration loop, for N synthetic-flight steps alone and for N steps
// with Logger::tick + drain every 20 ticks; under `-icount shift=0` QEMU runs one instruction
// per virtual ns, so ticks / (calibration ticks / 4e6) = instructions.
#include <cstdint>
#include <cstring>

#include "firmware/ulog/ulog.hpp"
#include "sitl/log/synth_topics.hpp"

namespace canopy { [[noreturn]] void assert_failed(const char*, int, const char*) { while (true) {} } }
namespace {
constexpr uint32_t kTicks = 1000;
constexpr uint64_t kDrainEvery = 20;
volatile uint32_t& reg(uintptr_t a) { return *reinterpret_cast<volatile uint32_t*>(a); }
constexpr uintptr_t kUsart1 = 0x40011000;
constexpr uintptr_t kSysTick = 0xE000E010;
void putc_(char c) { while (!(reg(kUsart1) & (1u << 7))) {} reg(kUsart1 + 4) = static_cast<uint8_t>(c); }
void puts_(const char* s) { while (*s) putc_(*s++); }
void hex(uint32_t v) { const char* d = "0123456789abcdef"; for (int i = 7; i >= 0; --i) putc_(d[(v >> (4 * i)) & 15]); }
__attribute__((noinline)) void spin(uint32_t n) {  // subs + bne: 2 instructions per iteration
  __asm volatile("1: subs %0, %0, #1\n bne 1b" : "+r"(n) :: "cc");
}
class CountingSink final : public canopy::ulog::Sink {
 public:
  canopy::Status<canopy::ulog::Error> write(std::span<const uint8_t> b) override { bytes += b.size(); return {}; }
  uint32_t bytes = 0;
};
alignas(8) uint8_t g_ring[16384];
canopy::sitl::log::SynthFlight g_flight;
canopy::ulog::Logger g_logger;
CountingSink g_sink;
uint32_t elapsed() { return 0x00FFFFFFu - reg(kSysTick + 8); }
void restart() { reg(kSysTick + 8) = 0; }
}  // namespace

extern "C" int canopy_board_main() {
  reg(0x40023844) |= (1u << 4);                   // RCC APB2ENR USART1EN
  reg(kUsart1 + 0x0C) = (1u << 13) | (1u << 3);   // UE | TE
  (void)g_logger.init(g_ring);
  for (const auto& t : canopy::sitl::log::topics(g_flight)) (void)g_logger.add_from_profile(*t.desc, t.latest);
  (void)g_logger.start(1'000'000, g_sink);
  reg(kSysTick + 4) = 0x00FFFFFF;
  reg(kSysTick) = 5;   // CPU clock, no interrupt
  restart();
  spin(2000000);
  const uint32_t cal = elapsed();
  restart();
  for (uint32_t k = 0; k < kTicks; ++k) g_flight.step(k, 1'000'000 + uint64_t{k} * 1000);
  const uint32_t step = elapsed();
  restart();
  for (uint32_t k = kTicks; k < 2 * kTicks; ++k) {
    const uint64_t now = 1'000'000 + uint64_t{k} * 1000;
    g_flight.step(k, now);
    g_logger.tick(now);
    if (k % kDrainEvery == kDrainEvery - 1) g_logger.drain(now);
  }
  const uint32_t log = elapsed();
  puts_("ULOGM4 spin4M "); hex(cal); puts_(" step "); hex(step); puts_(" steplog "); hex(log);
  puts_(" dropped "); hex(g_logger.stats().dropped_messages); puts_(" bytes "); hex(g_sink.bytes); puts_("\n");
  while (true) {}
}

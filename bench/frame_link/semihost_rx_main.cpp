// How fast ARM semihosting (SYS_READ of a host file) carries camera-link frames into the
// emulated F405 under QEMU -icount (built and driven by bench/frame_link/qemu_semihost_rate.py).
// Reads the file FRAME_FILE in kChunk-byte SYS_READ calls straight into frame_link::Receiver
// (the same parser and CRC-32 as the USART3 link), takes every accepted frame, and prints on
// USART1 the counters and the board time (SysTick, microseconds of virtual time) it took.
// Emulator only: on silicon a semihosting bkpt without a debugger attached faults.
#include <array>
#include <cstdint>

#include "drivers/frame_link/frame_link.hpp"
#include "drivers/stm32/stm32.hpp"

namespace canopy { [[noreturn]] void assert_failed(const char*, int, const char*) { while (true) {} } }
namespace {
namespace fl = canopy::frame_link;
#ifndef FRAME_FILE
#error "FRAME_FILE (the host path of the frames) must be defined"
#endif
constexpr uint32_t kCoreHz = 168'000'000;       // QEMU netduinoplus2's fixed SysTick clock
constexpr std::size_t kChunk = 4096;            // bytes per SYS_READ
constexpr int kSysOpen = 0x01;
constexpr int kSysRead = 0x06;
constexpr int kModeReadBinary = 1;              // fopen "rb"
constexpr uintptr_t kUsart1 = 0x40011000;
volatile uint32_t& reg(uintptr_t a) { return *reinterpret_cast<volatile uint32_t*>(a); }
void putc_(char c) { while (!(reg(kUsart1) & (1u << 7))) {} reg(kUsart1 + 4) = static_cast<uint8_t>(c); }
void puts_(const char* s) { while (*s) putc_(*s++); }
void hex(uint32_t v) { const char* d = "0123456789abcdef"; for (int i = 7; i >= 0; --i) putc_(d[(v >> (4 * i)) & 15]); }

// One semihosting call: operation in r0, parameter block in r1, result in r0.
int semihost(int op, const void* block) {
  register int r0 __asm("r0") = op;
  register const void* r1 __asm("r1") = block;
  __asm volatile("bkpt 0xAB" : "+r"(r0) : "r"(r1) : "memory");
  return r0;
}

canopy::stm32::DirectMmio g_mmio;
canopy::stm32::SysTickClock g_clock(g_mmio, kCoreHz);
fl::Receiver g_rx;
std::array<uint8_t, kChunk> g_buf{};
}  // namespace

extern "C" void SysTick_Handler() { g_clock.on_tick(); }

extern "C" int canopy_board_main() {
  reg(0x40023844) |= (1u << 4);                   // RCC APB2ENR USART1EN
  reg(kUsart1 + 0x0C) = (1u << 13) | (1u << 3);   // UE | TE
  g_clock.start();
  fl::Config c;
  c.stale_after_us = UINT64_MAX / 2;
  if (!g_rx.configure(c)) puts_("SEMIRX configure failed\n");
  static const char kPath[] = FRAME_FILE;
  const uint32_t open_block[3] = {reinterpret_cast<uint32_t>(kPath), kModeReadBinary, sizeof(kPath) - 1};
  const int fd = semihost(kSysOpen, open_block);
  if (fd < 0) {
    puts_("SEMIRX open failed\n");
    while (true) {}
  }
  const uint64_t t0 = g_clock.now_us();
  uint32_t bytes = 0, taken = 0;
  for (;;) {
    const uint32_t read_block[3] = {static_cast<uint32_t>(fd), reinterpret_cast<uint32_t>(g_buf.data()), kChunk};
    const int not_read = semihost(kSysRead, read_block);
    const std::size_t n = not_read < 0 ? 0 : kChunk - static_cast<std::size_t>(not_read);
    if (n == 0) break;   // end of file (or an error)
    bytes += static_cast<uint32_t>(n);
    g_rx.feed(std::span<const uint8_t>(g_buf.data(), n), g_clock.now_us());
    fl::Frame f;
    while (g_rx.take(g_clock.now_us(), f)) ++taken;
  }
  const uint64_t dt = g_clock.now_us() - t0;
  const fl::Counters& k = g_rx.counters();
  uint32_t dropped = 0;
  for (const auto& d : k.dropped) dropped += d.value;
  puts_("SEMIRX accepted "); hex(k.accepted.value); puts_(" taken "); hex(taken); puts_(" dropped "); hex(dropped);
  puts_(" bytes "); hex(bytes); puts_(" board_us "); hex(static_cast<uint32_t>(dt)); puts_("\n");
  while (true) {}
}

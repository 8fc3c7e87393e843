// MatekF405 composition root: clocks, time base, console, banner. Drivers and the flight core
// are wired here; the portable core never sees a register.
#include <cstdint>

#include "boards/matekf405/board.hpp"
#include "drivers/stm32/stm32.hpp"
#include "drivers/stm32_usart/stm32_usart.hpp"
#include "firmware/base/base.hpp"

namespace {
using namespace canopy;
using boards::matekf405::kBoard;

stm32::DirectMmio g_mmio;
stm32::UsartConsole* g_console = nullptr;
stm32::SysTickClock* g_clock = nullptr;
}  // namespace

extern "C" void SysTick_Handler() {
  if (g_clock != nullptr) g_clock->on_tick();
}
extern "C" void USART1_IRQHandler() {
  if (g_console != nullptr) g_console->on_irq();
}

namespace canopy {
[[noreturn]] void assert_failed(const char* file, int line, const char* expr) {
  (void)file;
  (void)line;
  (void)expr;
  stm32::system_reset(g_mmio);
}
}  // namespace canopy

extern "C" int canopy_board_main() {
  const stm32::ClockResult clocks = stm32::configure_clocks(g_mmio, kBoard.clocks);
  static stm32::SysTickClock clock(g_mmio, clocks.hclk_hz);
  g_clock = &clock;
  clock.start();

  stm32::configure_pin(g_mmio, kBoard.console.tx, stm32::PinMode::kAlternate, kBoard.console.af);
  stm32::configure_pin(g_mmio, kBoard.console.rx, stm32::PinMode::kAlternate, kBoard.console.af);
  stm32::enable_clock(g_mmio, kBoard.console.clock);
  static stm32::UsartConsole console(g_mmio, kBoard.console.base);
  (void)console.init(clocks.pclk2_hz, kBoard.console.baud);
  g_console = &console;
  console.write("\r\nCanopy flight stack on MatekF405 (STM32F405)\r\n");
  if (clocks.source != stm32::ClockSource::kHsePll) {
    console.write("clock: ");
    console.write(stm32::to_string(clocks.fault));
    console.write("; falling back to HSI 16 MHz\r\n");
  }
  for (;;) {
    __asm volatile("wfi");
  }
}

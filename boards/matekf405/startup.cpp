// STM32F405 startup: vector table, reset handler (FPU on, .data copy, .bss zero (CCM: ccm.hpp),
// C++ constructors, main) and the default fault handler. No heap exists on this board:
// operator new/delete and the few newlib hooks the C++ runtime references are stubs that fail.
#include <cstddef>
#include <cstdint>

#include "boards/matekf405/stack.hpp"

extern "C" {
extern uint32_t _sidata, _sdata, _edata, _sbss, _ebss, _sstack, _estack;
extern uint32_t _stack_size;   // a linker symbol: its address is the value
extern void (*__init_array_start[])();
extern void (*__init_array_end[])();
int canopy_board_main();

[[noreturn]] void Reset_Handler();
void Default_Handler();
void NMI_Handler() __attribute__((weak, alias("Default_Handler")));
void HardFault_Handler() __attribute__((weak, alias("Default_Handler")));
void MemManage_Handler() __attribute__((weak, alias("Default_Handler")));
void BusFault_Handler() __attribute__((weak, alias("Default_Handler")));
void UsageFault_Handler() __attribute__((weak, alias("Default_Handler")));
void SVC_Handler() __attribute__((weak, alias("Default_Handler")));
void DebugMon_Handler() __attribute__((weak, alias("Default_Handler")));
void PendSV_Handler() __attribute__((weak, alias("Default_Handler")));
void SysTick_Handler() __attribute__((weak, alias("Default_Handler")));
void CAN1_TX_IRQHandler() __attribute__((weak, alias("Default_Handler")));
void CAN1_RX0_IRQHandler() __attribute__((weak, alias("Default_Handler")));
void USART1_IRQHandler() __attribute__((weak, alias("Default_Handler")));
void USART3_IRQHandler() __attribute__((weak, alias("Default_Handler")));
void DMA2_Stream1_IRQHandler() __attribute__((weak, alias("Default_Handler")));
}

namespace {
using Handler = void (*)();
constexpr std::size_t kSystemVectors = 16;
constexpr std::size_t kIrqVectors = 82;   // STM32F405/407 (RM0090 table 61)
constexpr std::size_t kCan1TxIrq = 19, kCan1Rx0Irq = 20, kUsart1Irq = 37, kUsart3Irq = 39,
                      kDma2Stream1Irq = 57;

struct VectorTable {
  const void* initial_sp;
  Handler handlers[kSystemVectors - 1 + kIrqVectors];
};

constexpr VectorTable make_vectors() {
  VectorTable t{&_estack, {}};
  for (auto& h : t.handlers) h = Default_Handler;
  t.handlers[0] = Reset_Handler;
  t.handlers[1] = NMI_Handler;
  t.handlers[2] = HardFault_Handler;
  t.handlers[3] = MemManage_Handler;
  t.handlers[4] = BusFault_Handler;
  t.handlers[5] = UsageFault_Handler;
  for (std::size_t i = 6; i <= 9; ++i) t.handlers[i] = nullptr;   // reserved
  t.handlers[10] = SVC_Handler;
  t.handlers[11] = DebugMon_Handler;
  t.handlers[12] = nullptr;
  t.handlers[13] = PendSV_Handler;
  t.handlers[14] = SysTick_Handler;
  t.handlers[kSystemVectors - 1 + kCan1TxIrq] = CAN1_TX_IRQHandler;
  t.handlers[kSystemVectors - 1 + kCan1Rx0Irq] = CAN1_RX0_IRQHandler;
  t.handlers[kSystemVectors - 1 + kUsart1Irq] = USART1_IRQHandler;
  t.handlers[kSystemVectors - 1 + kUsart3Irq] = USART3_IRQHandler;
  t.handlers[kSystemVectors - 1 + kDma2Stream1Irq] = DMA2_Stream1_IRQHandler;
  return t;
}
}  // namespace

__attribute__((section(".isr_vector"), used)) constinit const VectorTable g_vectors = make_vectors();

namespace {
constexpr uint32_t kStackPaint = 0x57AC57ACu;
constexpr std::ptrdiff_t kPaintGuardWords = 16;
}  // namespace

std::size_t canopy::boards::matekf405::stack_used_bytes() {
  const uint32_t* p = &_sstack;
  while (p < &_estack && *p == kStackPaint) ++p;
  return static_cast<std::size_t>(reinterpret_cast<uintptr_t>(&_estack) - reinterpret_cast<uintptr_t>(p));
}
std::size_t canopy::boards::matekf405::stack_reserved_bytes() {
  return static_cast<std::size_t>(reinterpret_cast<uintptr_t>(&_stack_size));
}

extern "C" {

void Reset_Handler() {
  // FPU first: CPACR CP10/CP11 full access (the C++ below may use VFP registers).
  constexpr uintptr_t kCpacr = 0xE000ED88;
  *reinterpret_cast<volatile uint32_t*>(kCpacr) |= (0xFu << 20);
  __asm volatile("dsb\n isb" ::: "memory");

  // Plain word loops, bounded by the linker symbols (no library calls before .data exists).
  const uint32_t* src = &_sidata;
  for (uint32_t* dst = &_sdata; dst < &_edata;) *dst++ = *src++;
  for (uint32_t* dst = &_sbss; dst < &_ebss;) *dst++ = 0;
  // Paint the stack below this frame (stack.hpp); kPaintGuardWords spare the live frame.
  uint32_t* sp = nullptr;
  __asm volatile("mov %0, sp" : "=r"(sp));
  for (uint32_t* dst = &_sstack; dst < sp - kPaintGuardWords;) *dst++ = kStackPaint;
  for (auto** ctor = __init_array_start; ctor < __init_array_end; ++ctor) (**ctor)();

  canopy_board_main();
  for (;;) {
  }
}

void Default_Handler() {
  for (;;) {
  }
}

// ---- C/C++ runtime hooks for a heap-less image ---------------------------------------------
void __cxa_pure_virtual() { Default_Handler(); }
// newlib-nano's printf of floating-point values takes a few hundred bytes from malloc on
// first use (dtoa's big-number buffers, then reused). They come from this fixed pool; nothing
// else allocates, and the pool never grows: a request past its end fails.
constexpr std::size_t kNewlibPoolBytes = 4096;
alignas(8) unsigned char g_newlib_pool[kNewlibPoolBytes];
std::size_t g_newlib_pool_used = 0;
void* _sbrk(ptrdiff_t increment) {
  if (increment < 0 || static_cast<std::size_t>(increment) > kNewlibPoolBytes - g_newlib_pool_used) {
    return reinterpret_cast<void*>(-1);
  }
  void* p = g_newlib_pool + g_newlib_pool_used;
  g_newlib_pool_used += static_cast<std::size_t>(increment);
  return p;
}
int _write(int, const char*, int) { return -1; }
int _read(int, char*, int) { return -1; }
int _close(int) { return -1; }
int _lseek(int, int, int) { return -1; }
int _fstat(int, void*) { return -1; }
int _isatty(int) { return 0; }
int _getpid() { return 1; }
int _kill(int, int) { return -1; }
// abort() (e.g. a failed library assert) ends here: reset through SCB AIRCR.SYSRESETREQ.
[[noreturn]] void _exit(int) {
  constexpr uintptr_t kAircr = 0xE000ED0C;
  constexpr uint32_t kVectKey = 0x05FAu << 16, kSysResetReq = 1u << 2;
  *reinterpret_cast<volatile uint32_t*>(kAircr) = kVectKey | kSysResetReq;
  for (;;) {
  }
}
}

// Deleting destructors of classes with virtual destructors reference operator delete even
// though nothing is ever deleted on this board.
void operator delete(void*) noexcept {}
void operator delete(void*, std::size_t) noexcept {}

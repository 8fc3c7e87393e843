// stm32: what every STM32F4 driver shares: register access through a small layer (Mmio) so
// host tests can put register-level fakes in place of silicon, the F405 address map, the
// clock tree (HSE+PLL with a timed-out, reported fallback to HSI), GPIO, SysTick time base,
// IWDG watchdog and the status LED. Never allocates; every wait is bounded by a poll count.
// Only SysTickClock::on_tick() is meant to be called from an interrupt.
#pragma once

#include <cstddef>
#include <cstdint>

#include "firmware/hal/hal.hpp"

namespace canopy::stm32 {

// ---- register access -----------------------------------------------------------------------
// Every register read/write of the STM32 drivers goes through this interface. On the MCU it
// is DirectMmio (volatile loads/stores); host tests implement it with device models.
class Mmio {
 public:
  virtual ~Mmio() = default;
  virtual uint32_t read32(uintptr_t addr) = 0;
  virtual void write32(uintptr_t addr, uint32_t value) = 0;

  void modify32(uintptr_t addr, uint32_t clear_mask, uint32_t set_mask) {
    write32(addr, (read32(addr) & ~clear_mask) | set_mask);
  }
  // Polls until (reg & mask) == expected, at most max_polls reads. False on timeout.
  bool wait_for(uintptr_t addr, uint32_t mask, uint32_t expected, uint32_t max_polls) {
    for (uint32_t i = 0; i < max_polls; ++i) {
      if ((read32(addr) & mask) == expected) return true;
    }
    return false;
  }
};

// Real hardware: plain volatile accesses. Only meaningful on the MCU.
class DirectMmio final : public Mmio {
 public:
  uint32_t read32(uintptr_t addr) override { return *reinterpret_cast<volatile uint32_t*>(addr); }
  void write32(uintptr_t addr, uint32_t value) override {
    *reinterpret_cast<volatile uint32_t*>(addr) = value;
  }
};

// ---- STM32F405 address map (RM0090 section 2.3) --------------------------------------------
namespace addr {
inline constexpr uintptr_t kTim2 = 0x40000000;
inline constexpr uintptr_t kTim3 = 0x40000400;
inline constexpr uintptr_t kTim4 = 0x40000800;
inline constexpr uintptr_t kTim5 = 0x40000C00;
inline constexpr uintptr_t kIwdg = 0x40003000;
inline constexpr uintptr_t kSpi2 = 0x40003800;
inline constexpr uintptr_t kSpi3 = 0x40003C00;
inline constexpr uintptr_t kUsart2 = 0x40004400;
inline constexpr uintptr_t kUsart3 = 0x40004800;
inline constexpr uintptr_t kCan1 = 0x40006400;
inline constexpr uintptr_t kTim1 = 0x40010000;
inline constexpr uintptr_t kTim8 = 0x40010400;
inline constexpr uintptr_t kUsart1 = 0x40011000;
inline constexpr uintptr_t kUsart6 = 0x40011400;
inline constexpr uintptr_t kSpi1 = 0x40013000;
inline constexpr uintptr_t kGpioA = 0x40020000;
inline constexpr uintptr_t kGpioStride = 0x400;
inline constexpr uintptr_t kRcc = 0x40023800;
inline constexpr uintptr_t kFlashIf = 0x40023C00;
inline constexpr uintptr_t kDma1 = 0x40026000;
inline constexpr uintptr_t kDma2 = 0x40026400;
inline constexpr uintptr_t kSysTick = 0xE000E010;
inline constexpr uintptr_t kScbCpacr = 0xE000ED88;
inline constexpr uintptr_t kScbAircr = 0xE000ED0C;
inline constexpr uintptr_t kNvicIser = 0xE000E100;
inline constexpr uintptr_t kNvicIpr = 0xE000E400;
}  // namespace addr

// ---- RCC register offsets and bits used by the drivers --------------------------------------
namespace rcc {
inline constexpr uintptr_t kCr = 0x00, kPllcfgr = 0x04, kCfgr = 0x08, kAhb1enr = 0x30,
                           kApb1enr = 0x40, kApb2enr = 0x44, kCsr = 0x74;
inline constexpr uint32_t kCrHsion = 1u << 0, kCrHsirdy = 1u << 1, kCrHseon = 1u << 16,
                          kCrHserdy = 1u << 17, kCrPllon = 1u << 24, kCrPllrdy = 1u << 25;
inline constexpr uint32_t kPllcfgrSrcHse = 1u << 22;
inline constexpr uint32_t kCfgrSwMask = 0x3u, kCfgrSwsMask = 0xCu, kCfgrSwHsi = 0x0u,
                          kCfgrSwPll = 0x2u, kCfgrSwsPll = 0x8u;
// Peripheral clock enables (bit numbers in the register named in the comment).
enum class Bus : uint8_t { kAhb1, kApb1, kApb2 };
struct Enable {
  Bus bus;
  uint8_t bit;
};
inline constexpr Enable kGpioA{Bus::kAhb1, 0};   // GPIOB = bit 1, ... (kGpioA.bit + port)
inline constexpr Enable kDma1{Bus::kAhb1, 21};
inline constexpr Enable kDma2{Bus::kAhb1, 22};
inline constexpr Enable kTim2{Bus::kApb1, 0};
inline constexpr Enable kTim3{Bus::kApb1, 1};
inline constexpr Enable kTim4{Bus::kApb1, 2};
inline constexpr Enable kTim5{Bus::kApb1, 3};
inline constexpr Enable kSpi2{Bus::kApb1, 14};
inline constexpr Enable kSpi3{Bus::kApb1, 15};
inline constexpr Enable kUsart2{Bus::kApb1, 17};
inline constexpr Enable kUsart3{Bus::kApb1, 18};
inline constexpr Enable kCan1{Bus::kApb1, 25};
inline constexpr Enable kTim1{Bus::kApb2, 0};
inline constexpr Enable kTim8{Bus::kApb2, 1};
inline constexpr Enable kUsart1{Bus::kApb2, 4};
inline constexpr Enable kUsart6{Bus::kApb2, 5};
inline constexpr Enable kSpi1{Bus::kApb2, 12};
}  // namespace rcc

void enable_clock(Mmio& mmio, rcc::Enable e);

// ---- clock tree ----------------------------------------------------------------------------
// PLL from HSE: f_vco = hse / pllm * plln, sysclk = f_vco / pllp, f_usb = f_vco / pllq.
struct ClockConfig {
  uint32_t hse_hz = 8'000'000;
  uint32_t pllm = 8;
  uint32_t plln = 336;
  uint32_t pllp = 2;
  uint32_t pllq = 7;
  uint32_t ahb_div = 1;       // 1 (only undivided AHB is supported here)
  uint32_t apb1_div = 4;      // 1, 2, 4, 8 or 16
  uint32_t apb2_div = 2;
  uint32_t flash_wait_states = 5;   // RM0090 table 10: 5 WS at 150..168 MHz, 2.7..3.6 V
  uint32_t startup_polls = 200'000; // HSE / PLL ready timeout, in register polls
};

enum class ClockSource : uint8_t { kHsePll, kHsi };
enum class ClockFault : uint8_t { kNone, kHseTimeout, kPllTimeout, kSwitchTimeout, kBadConfig };
const char* to_string(ClockFault f);

struct ClockResult {
  ClockSource source = ClockSource::kHsi;
  ClockFault fault = ClockFault::kNone;   // why the PLL was not used (kNone when it was)
  uint32_t sysclk_hz = 0;
  uint32_t hclk_hz = 0;
  uint32_t pclk1_hz = 0;
  uint32_t pclk2_hz = 0;
  // Timers on APBx run at 2 x pclk when the APB prescaler is not 1 (RM0090 6.2).
  uint32_t tim_apb1_hz = 0;
  uint32_t tim_apb2_hz = 0;
};

inline constexpr uint32_t kHsiHz = 16'000'000;

// Validates cfg, starts HSE, the PLL and switches SYSCLK to it. Any step that times out
// leaves (or puts) the chip on HSI 16 MHz with undivided buses and says which step failed.
ClockResult configure_clocks(Mmio& mmio, const ClockConfig& cfg);

// ---- GPIO ----------------------------------------------------------------------------------
enum class Port : uint8_t { kA, kB, kC, kD, kE };
struct Pin {
  Port port;
  uint8_t number;   // 0..15
};
enum class PinMode : uint8_t { kInput = 0, kOutput = 1, kAlternate = 2, kAnalog = 3 };
uintptr_t gpio_base(Port p);
// Enables the port clock and sets mode, push-pull, very high speed, alternate function.
void configure_pin(Mmio& mmio, Pin pin, PinMode mode, uint8_t alternate_function = 0);
void write_pin(Mmio& mmio, Pin pin, bool high);

// ---- SysTick time base ---------------------------------------------------------------------
inline constexpr uint32_t kTickHz = 1000;

// Microsecond clock from the SysTick down-counter plus a millisecond count kept by on_tick().
class SysTickClock final : public hal::Clock {
 public:
  SysTickClock(Mmio& mmio, uint32_t core_hz);
  // Programs SysTick for kTickHz interrupts from the core clock.
  void start();
  // Called from SysTick_Handler.
  void on_tick() { ms_ = ms_ + 1; }
  uint64_t now_us() const override;
  uint64_t ticks() const { return ms_; }
  uint32_t reload() const { return reload_; }

 private:
  Mmio& mmio_;
  uint32_t core_hz_;
  uint32_t reload_;
  volatile uint64_t ms_ = 0;
};

// ---- IWDG watchdog -------------------------------------------------------------------------
// The independent watchdog runs from the ~32 kHz LSI; once started it cannot be stopped.
class Watchdog {
 public:
  explicit Watchdog(Mmio& mmio) : mmio_(mmio) {}
  // timeout_ms in 1..4000. Returns false (and starts nothing) outside that range.
  bool start(uint32_t timeout_ms);
  void kick();
  uint32_t reload_value() const { return reload_; }
  uint32_t prescaler_code() const { return prescaler_code_; }

 private:
  Mmio& mmio_;
  uint32_t reload_ = 0;
  uint32_t prescaler_code_ = 0;
};

// Reset cause read from RCC_CSR (and cleared), for the boot banner.
enum class ResetCause : uint8_t { kPowerOn, kPin, kSoftware, kIndependentWatchdog,
                                  kWindowWatchdog, kLowPower, kUnknown };
ResetCause read_and_clear_reset_cause(Mmio& mmio);
const char* to_string(ResetCause c);

// ---- status LED ----------------------------------------------------------------------------
// Blink patterns the pilot reads from across the field.
enum class LedPattern : uint8_t { kBooting, kDisarmed, kArmed, kFault };

class StatusLed {
 public:
  StatusLed(Mmio& mmio, Pin pin, bool active_low) : mmio_(mmio), pin_(pin), active_low_(active_low) {}
  void init();
  void set_pattern(LedPattern p) { pattern_ = p; }
  // Drives the pin for the pattern at time now_us; returns the level it set (true = lit).
  bool update(uint64_t now_us);

 private:
  Mmio& mmio_;
  Pin pin_;
  bool active_low_;
  LedPattern pattern_ = LedPattern::kBooting;
};

// ---- core ----------------------------------------------------------------------------------
void enable_fpu(Mmio& mmio);   // CP10/CP11 full access (call before any float instruction)
void enable_irq(Mmio& mmio, uint32_t irq_number, uint8_t priority);
[[noreturn]] void system_reset(Mmio& mmio);

}  // namespace canopy::stm32

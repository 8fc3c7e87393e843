#include "drivers/stm32/stm32.hpp"

#include "firmware/base/base.hpp"

namespace canopy::stm32 {
namespace {

constexpr uintptr_t kFlashAcr = addr::kFlashIf + 0x00;
constexpr uint32_t kFlashAcrPrften = 1u << 8, kFlashAcrIcen = 1u << 9, kFlashAcrDcen = 1u << 10,
                   kFlashAcrLatencyMask = 0x7u;

// RM0090 6.3.2: PLLM 2..63, PLLN 50..432, PLLP in {2,4,6,8}, PLLQ 2..15,
// VCO input 1..2 MHz, VCO output 100..432 MHz, SYSCLK <= 168 MHz, APB1 <= 42, APB2 <= 84 MHz.
constexpr uint32_t kVcoInMinHz = 1'000'000, kVcoInMaxHz = 2'000'000;
constexpr uint32_t kVcoOutMinHz = 100'000'000, kVcoOutMaxHz = 432'000'000;
constexpr uint32_t kSysclkMaxHz = 168'000'000, kPclk1MaxHz = 42'000'000, kPclk2MaxHz = 84'000'000;
constexpr uint32_t kMaxWaitStates = 7;

// APB prescaler field code (RM0090 6.3.3 PPRE): 1 -> 0b000, 2 -> 0b100, 4 -> 0b101 ...
bool apb_code(uint32_t div, uint32_t& code) {
  switch (div) {
    case 1: code = 0; return true;
    case 2: code = 4; return true;
    case 4: code = 5; return true;
    case 8: code = 6; return true;
    case 16: code = 7; return true;
    default: return false;
  }
}

bool valid(const ClockConfig& c, uint32_t& sysclk) {
  if (c.pllm < 2 || c.pllm > 63 || c.plln < 50 || c.plln > 432) return false;
  if (c.pllp != 2 && c.pllp != 4 && c.pllp != 6 && c.pllp != 8) return false;
  if (c.pllq < 2 || c.pllq > 15 || c.ahb_div != 1) return false;
  if (c.flash_wait_states > kMaxWaitStates) return false;
  const uint32_t vco_in = c.hse_hz / c.pllm;
  if (vco_in < kVcoInMinHz || vco_in > kVcoInMaxHz) return false;
  const uint64_t vco_out = uint64_t{vco_in} * c.plln;
  if (vco_out < kVcoOutMinHz || vco_out > kVcoOutMaxHz) return false;
  sysclk = static_cast<uint32_t>(vco_out / c.pllp);
  if (sysclk > kSysclkMaxHz) return false;
  uint32_t code = 0;
  if (!apb_code(c.apb1_div, code) || !apb_code(c.apb2_div, code)) return false;
  return sysclk / c.apb1_div <= kPclk1MaxHz && sysclk / c.apb2_div <= kPclk2MaxHz;
}

ClockResult hsi_result(ClockFault fault) {
  ClockResult r;
  r.source = ClockSource::kHsi;
  r.fault = fault;
  r.sysclk_hz = r.hclk_hz = r.pclk1_hz = r.pclk2_hz = kHsiHz;
  r.tim_apb1_hz = r.tim_apb2_hz = kHsiHz;
  return r;
}

// Back to HSI with undivided buses; HSE and PLL off so a half-started oscillator draws nothing.
ClockResult fall_back_to_hsi(Mmio& m, ClockFault fault) {
  m.modify32(addr::kRcc + rcc::kCr, 0, rcc::kCrHsion);
  m.modify32(addr::kRcc + rcc::kCfgr, rcc::kCfgrSwMask | (0x7u << 10) | (0x7u << 13) | (0xFu << 4),
             rcc::kCfgrSwHsi);
  m.modify32(addr::kRcc + rcc::kCr, rcc::kCrPllon | rcc::kCrHseon, 0);
  return hsi_result(fault);
}

}  // namespace

const char* to_string(ClockFault f) {
  switch (f) {
    case ClockFault::kNone: return "none";
    case ClockFault::kHseTimeout: return "HSE did not start (HSERDY never set)";
    case ClockFault::kPllTimeout: return "PLL did not lock (PLLRDY never set)";
    case ClockFault::kSwitchTimeout: return "SYSCLK switch to PLL not acknowledged (SWS)";
    case ClockFault::kBadConfig: return "clock configuration out of range";
  }
  return "unknown";
}

void enable_clock(Mmio& mmio, rcc::Enable e) {
  uintptr_t reg = addr::kRcc + rcc::kAhb1enr;
  if (e.bus == rcc::Bus::kApb1) reg = addr::kRcc + rcc::kApb1enr;
  if (e.bus == rcc::Bus::kApb2) reg = addr::kRcc + rcc::kApb2enr;
  mmio.modify32(reg, 0, 1u << e.bit);
}

ClockResult configure_clocks(Mmio& m, const ClockConfig& c) {
  uint32_t sysclk = 0;
  if (!valid(c, sysclk)) return hsi_result(ClockFault::kBadConfig);

  m.modify32(addr::kRcc + rcc::kCr, 0, rcc::kCrHseon);
  if (!m.wait_for(addr::kRcc + rcc::kCr, rcc::kCrHserdy, rcc::kCrHserdy, c.startup_polls)) {
    return fall_back_to_hsi(m, ClockFault::kHseTimeout);
  }
  // PLLP field: (pllp / 2) - 1.
  const uint32_t pllcfgr = c.pllm | (c.plln << 6) | (((c.pllp / 2) - 1) << 16) |
                           rcc::kPllcfgrSrcHse | (c.pllq << 24);
  m.write32(addr::kRcc + rcc::kPllcfgr, pllcfgr);
  m.modify32(addr::kRcc + rcc::kCr, 0, rcc::kCrPllon);
  if (!m.wait_for(addr::kRcc + rcc::kCr, rcc::kCrPllrdy, rcc::kCrPllrdy, c.startup_polls)) {
    return fall_back_to_hsi(m, ClockFault::kPllTimeout);
  }
  // Flash wait states before the clock goes up (RM0090 3.5.1).
  m.modify32(kFlashAcr, kFlashAcrLatencyMask,
             c.flash_wait_states | kFlashAcrPrften | kFlashAcrIcen | kFlashAcrDcen);
  uint32_t ppre1 = 0, ppre2 = 0;
  apb_code(c.apb1_div, ppre1);
  apb_code(c.apb2_div, ppre2);
  m.modify32(addr::kRcc + rcc::kCfgr, (0xFu << 4) | (0x7u << 10) | (0x7u << 13),
             (ppre1 << 10) | (ppre2 << 13));
  m.modify32(addr::kRcc + rcc::kCfgr, rcc::kCfgrSwMask, rcc::kCfgrSwPll);
  if (!m.wait_for(addr::kRcc + rcc::kCfgr, rcc::kCfgrSwsMask, rcc::kCfgrSwsPll, c.startup_polls)) {
    return fall_back_to_hsi(m, ClockFault::kSwitchTimeout);
  }
  ClockResult r;
  r.source = ClockSource::kHsePll;
  r.sysclk_hz = r.hclk_hz = sysclk;
  r.pclk1_hz = sysclk / c.apb1_div;
  r.pclk2_hz = sysclk / c.apb2_div;
  r.tim_apb1_hz = c.apb1_div == 1 ? r.pclk1_hz : 2 * r.pclk1_hz;
  r.tim_apb2_hz = c.apb2_div == 1 ? r.pclk2_hz : 2 * r.pclk2_hz;
  return r;
}

// ---- GPIO ----------------------------------------------------------------------------------
namespace {
constexpr uintptr_t kModer = 0x00, kOtyper = 0x04, kOspeedr = 0x08, kBsrr = 0x18, kAfrl = 0x20;
constexpr uint32_t kSpeedVeryHigh = 3;
}  // namespace

uintptr_t gpio_base(Port p) { return addr::kGpioA + addr::kGpioStride * static_cast<uintptr_t>(p); }

void configure_pin(Mmio& m, Pin pin, PinMode mode, uint8_t af) {
  CANOPY_ASSERT(pin.number < 16 && af < 16);
  enable_clock(m, rcc::Enable{rcc::Bus::kAhb1, static_cast<uint8_t>(static_cast<uint8_t>(pin.port))});
  const uintptr_t base = gpio_base(pin.port);
  const uint32_t n = pin.number;
  if (mode == PinMode::kAlternate) {
    const uintptr_t afr = base + kAfrl + (n >= 8 ? 4 : 0);
    const uint32_t shift = (n % 8) * 4;
    m.modify32(afr, 0xFu << shift, uint32_t{af} << shift);
  }
  m.modify32(base + kOtyper, 1u << n, 0);
  m.modify32(base + kOspeedr, 0x3u << (2 * n), kSpeedVeryHigh << (2 * n));
  m.modify32(base + kModer, 0x3u << (2 * n), static_cast<uint32_t>(mode) << (2 * n));
}

void write_pin(Mmio& m, Pin pin, bool high) {
  // BSRR: low half sets, high half resets; atomic, no read-modify-write.
  m.write32(gpio_base(pin.port) + kBsrr, high ? (1u << pin.number) : (1u << (pin.number + 16)));
}

// ---- SysTick -------------------------------------------------------------------------------
namespace {
constexpr uintptr_t kStCsr = addr::kSysTick + 0x0, kStRvr = addr::kSysTick + 0x4,
                    kStCvr = addr::kSysTick + 0x8;
constexpr uint32_t kStEnable = 1u << 0, kStTickint = 1u << 1, kStClkCore = 1u << 2;
constexpr uint32_t kUsPerTick = 1'000'000 / kTickHz;
}  // namespace

SysTickClock::SysTickClock(Mmio& mmio, uint32_t core_hz)
    : mmio_(mmio), core_hz_(core_hz), reload_(core_hz / kTickHz - 1) {}

void SysTickClock::start() {
  mmio_.write32(kStRvr, reload_);
  mmio_.write32(kStCvr, 0);
  mmio_.write32(kStCsr, kStEnable | kStTickint | kStClkCore);
}

uint64_t SysTickClock::now_us() const {
  // Read the count, the down-counter, and the count again: if a tick landed in between,
  // use the second pair (bounded: at most one retry is ever needed at 1 kHz).
  // The fraction of the tick is 32-bit arithmetic (one UDIV on the M4, no 64-bit division
  // call): elapsed * kUsPerTick <= reload_ * kUsPerTick < core_hz_, which fits 32 bits.
  for (int attempt = 0; attempt < 2; ++attempt) {
    const uint64_t ms = ms_;
    const uint32_t val = mmio_.read32(kStCvr);
    if (ms == ms_) {
      const uint32_t elapsed = reload_ - (val > reload_ ? reload_ : val);
      return ms * kUsPerTick + elapsed * kUsPerTick / (reload_ + 1);
    }
  }
  return ms_ * kUsPerTick;
}

// ---- IWDG ----------------------------------------------------------------------------------
namespace {
constexpr uintptr_t kIwdgKr = addr::kIwdg + 0x0, kIwdgPr = addr::kIwdg + 0x4,
                    kIwdgRlr = addr::kIwdg + 0x8;
constexpr uint32_t kKeyStart = 0xCCCC, kKeyUnlock = 0x5555, kKeyReload = 0xAAAA;
constexpr uint32_t kLsiHz = 32'000;
constexpr uint32_t kMaxReload = 0xFFF;
constexpr uint32_t kMaxTimeoutMs = 4000;
}  // namespace

bool Watchdog::start(uint32_t timeout_ms) {
  if (timeout_ms == 0 || timeout_ms > kMaxTimeoutMs) return false;
  // Smallest prescaler 4 << code (code 0..6) whose reload fits 12 bits.
  for (uint32_t code = 0; code <= 6; ++code) {
    const uint32_t div = 4u << code;
    const uint32_t reload = static_cast<uint32_t>(uint64_t{timeout_ms} * kLsiHz / (1000u * div));
    if (reload <= kMaxReload) {
      prescaler_code_ = code;
      reload_ = reload == 0 ? 1 : reload;
      mmio_.write32(kIwdgKr, kKeyStart);
      mmio_.write32(kIwdgKr, kKeyUnlock);
      mmio_.write32(kIwdgPr, prescaler_code_);
      mmio_.write32(kIwdgRlr, reload_);
      mmio_.write32(kIwdgKr, kKeyReload);
      return true;
    }
  }
  return false;
}

void Watchdog::kick() { mmio_.write32(kIwdgKr, kKeyReload); }

ResetCause read_and_clear_reset_cause(Mmio& m) {
  const uint32_t csr = m.read32(addr::kRcc + rcc::kCsr);
  constexpr uint32_t kRmvf = 1u << 24;
  m.modify32(addr::kRcc + rcc::kCsr, 0, kRmvf);
  // Checked most specific first: a watchdog reset also sets PINRSTF.
  struct Flag { uint32_t bit; ResetCause cause; };
  constexpr Flag kFlags[] = {{31, ResetCause::kLowPower}, {30, ResetCause::kWindowWatchdog},
                             {29, ResetCause::kIndependentWatchdog}, {28, ResetCause::kSoftware},
                             {27, ResetCause::kPowerOn}, {26, ResetCause::kPin}};
  for (const Flag& f : kFlags) {
    if (csr & (1u << f.bit)) return f.cause;
  }
  return ResetCause::kUnknown;
}

const char* to_string(ResetCause c) {
  switch (c) {
    case ResetCause::kPowerOn: return "power-on";
    case ResetCause::kPin: return "reset pin";
    case ResetCause::kSoftware: return "software";
    case ResetCause::kIndependentWatchdog: return "watchdog (IWDG)";
    case ResetCause::kWindowWatchdog: return "window watchdog";
    case ResetCause::kLowPower: return "low-power";
    case ResetCause::kUnknown: return "unknown";
  }
  return "unknown";
}

// ---- status LED ----------------------------------------------------------------------------
void StatusLed::init() {
  configure_pin(mmio_, pin_, PinMode::kOutput);
  write_pin(mmio_, pin_, active_low_);
}

bool StatusLed::update(uint64_t now_us) {
  // Periods and duty (in ms): booting fast 10 Hz, disarmed slow 1 Hz, armed solid, fault
  // double flash every second.
  const uint32_t ms = static_cast<uint32_t>((now_us / 1000) % 1000);
  bool lit = false;
  switch (pattern_) {
    case LedPattern::kBooting: lit = (ms % 100) < 50; break;
    case LedPattern::kDisarmed: lit = ms < 500; break;
    case LedPattern::kArmed: lit = true; break;
    case LedPattern::kFault: lit = ms < 100 || (ms >= 200 && ms < 300); break;
  }
  write_pin(mmio_, pin_, lit != active_low_);
  return lit;
}

// ---- core ----------------------------------------------------------------------------------
void enable_fpu(Mmio& m) { m.modify32(addr::kScbCpacr, 0, 0xFu << 20); }

void enable_irq(Mmio& m, uint32_t irq, uint8_t priority) {
  // Priority in the top 4 bits of the byte (STM32F4 implements 4 priority bits).
  const uintptr_t ipr = addr::kNvicIpr + (irq / 4) * 4;
  const uint32_t shift = (irq % 4) * 8;
  m.modify32(ipr, 0xFFu << shift, uint32_t{static_cast<uint8_t>(priority << 4)} << shift);
  m.write32(addr::kNvicIser + (irq / 32) * 4, 1u << (irq % 32));
}

void system_reset(Mmio& m) {
  constexpr uint32_t kVectKey = 0x05FAu << 16, kSysResetReq = 1u << 2;
  m.write32(addr::kScbAircr, kVectKey | kSysResetReq);
  for (;;) {
  }
}

}  // namespace canopy::stm32

// Clock tree, GPIO, SysTick, IWDG, status LED and reset cause against register fakes.
#include <gtest/gtest.h>

#include "drivers/stm32/stm32.hpp"
#include "tests/unit/drivers/fake_mmio.hpp"

namespace canopy::stm32 {
namespace {

using test::FakeMmio;
using test::RegisterModel;

// RCC that behaves like silicon: HSERDY follows HSEON, PLLRDY follows PLLON, SWS follows SW.
class WorkingRcc final : public RegisterModel {
 public:
  bool hse_works = true;
  bool pll_locks = true;
  uint32_t cr = rcc::kCrHsion | rcc::kCrHsirdy;
  uint32_t cfgr = 0;
  uint32_t pllcfgr = 0x24003010;   // reset value
  bool read(uintptr_t a, uint32_t& v) override {
    if (a == addr::kRcc + rcc::kCr) {
      v = cr;
      if (hse_works && (cr & rcc::kCrHseon)) v |= rcc::kCrHserdy;
      if (pll_locks && (cr & rcc::kCrPllon)) v |= rcc::kCrPllrdy;
      return true;
    }
    if (a == addr::kRcc + rcc::kCfgr) {
      v = (cfgr & ~rcc::kCfgrSwsMask) | ((cfgr & rcc::kCfgrSwMask) << 2);
      return true;
    }
    if (a == addr::kRcc + rcc::kPllcfgr) {
      v = pllcfgr;
      return true;
    }
    return false;
  }
  bool write(uintptr_t a, uint32_t v) override {
    if (a == addr::kRcc + rcc::kCr) { cr = v & ~(rcc::kCrHserdy | rcc::kCrPllrdy); return true; }
    if (a == addr::kRcc + rcc::kCfgr) { cfgr = v; return true; }
    if (a == addr::kRcc + rcc::kPllcfgr) { pllcfgr = v; return true; }
    return false;
  }
};

ClockConfig fast_timeout() {
  ClockConfig c;
  c.startup_polls = 50;
  return c;
}

TEST(Stm32Clocks, HsePllReaches168MHzWithDocumentedBusClocks) {
  FakeMmio m;
  WorkingRcc rcc_model;
  m.models.push_back(&rcc_model);
  const ClockResult r = configure_clocks(m, fast_timeout());
  EXPECT_EQ(r.source, ClockSource::kHsePll);
  EXPECT_EQ(r.fault, ClockFault::kNone);
  EXPECT_EQ(r.sysclk_hz, 168'000'000u);
  EXPECT_EQ(r.pclk1_hz, 42'000'000u);
  EXPECT_EQ(r.pclk2_hz, 84'000'000u);
  EXPECT_EQ(r.tim_apb1_hz, 84'000'000u);
  EXPECT_EQ(r.tim_apb2_hz, 168'000'000u);
  // PLLM=8, PLLN=336, PLLP=2 (field 0), PLLQ=7, source HSE.
  EXPECT_EQ(rcc_model.pllcfgr, 8u | (336u << 6) | (0u << 16) | (1u << 22) | (7u << 24));
  EXPECT_EQ(rcc_model.cfgr & rcc::kCfgrSwMask, rcc::kCfgrSwPll);
  EXPECT_EQ((rcc_model.cfgr >> 10) & 0x7u, 5u);   // APB1 / 4
  EXPECT_EQ((rcc_model.cfgr >> 13) & 0x7u, 4u);   // APB2 / 2
  EXPECT_EQ(m.peek(addr::kFlashIf) & 0x7u, 5u);   // 5 wait states before the switch
}

TEST(Stm32Clocks, FlashWaitStatesAreSetBeforeSysclkSwitch) {
  FakeMmio m;
  WorkingRcc rcc_model;
  m.models.push_back(&rcc_model);
  configure_clocks(m, fast_timeout());
  int acr = -1, sw = -1;
  for (std::size_t i = 0; i < m.log.size(); ++i) {
    if (m.log[i].first == addr::kFlashIf && acr < 0) acr = static_cast<int>(i);
    if (m.log[i].first == addr::kRcc + rcc::kCfgr && (m.log[i].second & rcc::kCfgrSwMask) == rcc::kCfgrSwPll) {
      sw = static_cast<int>(i);
    }
  }
  ASSERT_GE(acr, 0);
  ASSERT_GE(sw, 0);
  EXPECT_LT(acr, sw);
}

TEST(Stm32Clocks, MissingHseFallsBackToHsiAndSaysWhy) {
  FakeMmio m;   // plain registers: HSERDY never sets, as in QEMU's netduinoplus2
  const ClockResult r = configure_clocks(m, fast_timeout());
  EXPECT_EQ(r.source, ClockSource::kHsi);
  EXPECT_EQ(r.fault, ClockFault::kHseTimeout);
  EXPECT_EQ(r.sysclk_hz, kHsiHz);
  EXPECT_EQ(r.pclk1_hz, kHsiHz);
  EXPECT_STREQ(to_string(r.fault), "HSE did not start (HSERDY never set)");
  EXPECT_EQ(m.peek(addr::kRcc + rcc::kCr) & rcc::kCrHseon, 0u);   // oscillator switched off again
  EXPECT_LE(m.reads, 200u);                                        // the wait was bounded
}

TEST(Stm32Clocks, PllThatNeverLocksFallsBackToHsi) {
  FakeMmio m;
  WorkingRcc rcc_model;
  rcc_model.pll_locks = false;
  m.models.push_back(&rcc_model);
  const ClockResult r = configure_clocks(m, fast_timeout());
  EXPECT_EQ(r.source, ClockSource::kHsi);
  EXPECT_EQ(r.fault, ClockFault::kPllTimeout);
  EXPECT_EQ(rcc_model.cfgr & rcc::kCfgrSwMask, rcc::kCfgrSwHsi);
  EXPECT_EQ(rcc_model.cr & (rcc::kCrPllon | rcc::kCrHseon), 0u);
}

TEST(Stm32Clocks, OutOfRangePllIsRefusedWithoutTouchingRcc) {
  FakeMmio m;
  ClockConfig c = fast_timeout();
  c.plln = 400;   // 400 MHz VCO / 2 = 200 MHz > 168 MHz
  const ClockResult r = configure_clocks(m, c);
  EXPECT_EQ(r.fault, ClockFault::kBadConfig);
  EXPECT_TRUE(m.log.empty());
}

TEST(Stm32Gpio, AlternateFunctionPinSetsModeAndAfrHigh) {
  FakeMmio m;
  configure_pin(m, Pin{Port::kA, 10}, PinMode::kAlternate, 7);
  const uintptr_t a = gpio_base(Port::kA);
  EXPECT_EQ((m.peek(a + 0x00) >> 20) & 0x3u, 2u);    // MODER10 = AF
  EXPECT_EQ((m.peek(a + 0x24) >> 8) & 0xFu, 7u);     // AFRH, pin 10 -> AF7
  EXPECT_EQ(m.peek(addr::kRcc + rcc::kAhb1enr) & 1u, 1u);   // GPIOA clock on
}

TEST(Stm32Gpio, WritePinUsesAtomicSetResetRegister) {
  FakeMmio m;
  write_pin(m, Pin{Port::kC, 2}, false);
  EXPECT_EQ(m.peek(gpio_base(Port::kC) + 0x18), 1u << 18);
  write_pin(m, Pin{Port::kC, 2}, true);
  EXPECT_EQ(m.peek(gpio_base(Port::kC) + 0x18), 1u << 2);
}

TEST(Stm32SysTick, ReloadGivesOneMillisecondAndNowInterpolates) {
  FakeMmio m;
  SysTickClock clk(m, 168'000'000);
  clk.start();
  EXPECT_EQ(m.peek(addr::kSysTick + 4), 167'999u);
  EXPECT_EQ(m.peek(addr::kSysTick + 0) & 0x7u, 0x7u);
  for (int i = 0; i < 5; ++i) clk.on_tick();
  m.poke(addr::kSysTick + 8, 167'999 - 84'000);   // half-way through the 6th millisecond
  EXPECT_EQ(clk.now_us(), 5'500u);
}

TEST(Stm32SysTick, TimeNeverGoesBackwardsAcrossTicks) {
  FakeMmio m;
  SysTickClock clk(m, 16'000'000);
  clk.start();
  uint64_t last = 0;
  for (int ms = 0; ms < 20; ++ms) {
    for (int64_t val = clk.reload(); val > 0; val -= 4000) {
      m.poke(addr::kSysTick + 8, static_cast<uint32_t>(val));
      const uint64_t now = clk.now_us();
      EXPECT_GE(now, last);
      last = now;
    }
    clk.on_tick();
  }
}

// now_us() takes the fraction of the tick in 32-bit arithmetic: it must equal the exact 64-bit
// interpolation for every counter value, at the board's clock and the HSI fallback.
TEST(Stm32SysTick, FractionEqualsExactInterpolationForEveryCounterValue) {
  for (const uint32_t hz : {168'000'000u, 16'000'000u}) {
    FakeMmio m;
    SysTickClock clk(m, hz);
    clk.start();
    for (int i = 0; i < 7; ++i) clk.on_tick();
    const uint64_t ticks_per_ms = uint64_t{clk.reload()} + 1;
    for (uint32_t val = 0; val <= clk.reload(); ++val) {
      m.poke(addr::kSysTick + 8, val);
      const uint64_t elapsed = clk.reload() - val;
      ASSERT_EQ(clk.now_us(), 7'000u + elapsed * 1000u / ticks_per_ms) << hz << " Hz, VAL " << val;
    }
  }
}

// Past 2^32 microseconds (71.6 minutes of flight) the time keeps counting in 64 bits and never
// goes backwards across a tick; a counter value above the reload (not possible on silicon)
// reads as the tick's start.
TEST(Stm32SysTick, TimeKeepsCountingPast32BitMicrosecondsAndStaysMonotonic) {
  FakeMmio m;
  SysTickClock clk(m, 168'000'000);
  clk.start();
  const uint64_t start_ms = (uint64_t{1} << 32) / 1000u - 2;   // 2^32 us falls in this run
  for (uint64_t i = 0; i < start_ms; ++i) clk.on_tick();
  ASSERT_EQ(clk.ticks(), start_ms);
  uint64_t last = 0;
  for (int ms = 0; ms < 6; ++ms) {
    for (int64_t val = clk.reload(); val >= 0; val -= 997) {
      m.poke(addr::kSysTick + 8, static_cast<uint32_t>(val));
      const uint64_t now = clk.now_us();
      ASSERT_GE(now, last);
      ASSERT_GE(now, (start_ms + static_cast<uint64_t>(ms)) * 1000u);
      ASSERT_LT(now, (start_ms + static_cast<uint64_t>(ms) + 1) * 1000u);
      last = now;
    }
    clk.on_tick();
  }
  m.poke(addr::kSysTick + 8, clk.reload() + 5);
  EXPECT_EQ(clk.now_us(), clk.ticks() * 1000u);
}

TEST(Stm32Watchdog, FiveHundredMsPicksSmallestPrescalerAndUnlocksFirst) {
  FakeMmio m;
  Watchdog w(m);
  ASSERT_TRUE(w.start(500));
  EXPECT_EQ(w.prescaler_code(), 0u);    // /4: 500 ms * 32 kHz / 4 = 4000 <= 4095
  EXPECT_EQ(w.reload_value(), 4000u);
  const int start = m.find_write(addr::kIwdg, 0xCCCC);
  const int unlock = m.find_write(addr::kIwdg, 0x5555);
  const int pr = m.find_write(addr::kIwdg + 4, 0);
  const int rlr = m.find_write(addr::kIwdg + 8, 4000);
  ASSERT_GE(start, 0);
  EXPECT_LT(unlock, pr);
  EXPECT_LT(unlock, rlr);
  w.kick();
  EXPECT_EQ(m.log.back(), std::make_pair(addr::kIwdg, uint32_t{0xAAAA}));
}

TEST(Stm32Watchdog, LongTimeoutUsesLargerPrescalerAndOutOfRangeIsRefused) {
  FakeMmio m;
  Watchdog w(m);
  ASSERT_TRUE(w.start(2000));
  EXPECT_EQ(w.prescaler_code(), 2u);    // /16: 2000 ms * 32 kHz / 16 = 4000 (/8 would need 8000)
  EXPECT_EQ(w.reload_value(), 4000u);
  FakeMmio m2;
  Watchdog w2(m2);
  EXPECT_FALSE(w2.start(0));
  EXPECT_FALSE(w2.start(60'000));
  EXPECT_TRUE(m2.log.empty());
}

TEST(Stm32ResetCause, WatchdogFlagWinsOverPinFlagAndFlagsAreCleared) {
  FakeMmio m;
  m.poke(addr::kRcc + rcc::kCsr, (1u << 29) | (1u << 26));
  EXPECT_EQ(read_and_clear_reset_cause(m), ResetCause::kIndependentWatchdog);
  EXPECT_NE(m.peek(addr::kRcc + rcc::kCsr) & (1u << 24), 0u);
}

TEST(Stm32StatusLed, PatternsDriveTheActiveLowPin) {
  FakeMmio m;
  const Pin pin{Port::kB, 9};
  StatusLed led(m, pin, true);
  led.init();
  led.set_pattern(LedPattern::kArmed);
  EXPECT_TRUE(led.update(123'456));
  EXPECT_EQ(m.peek(gpio_base(Port::kB) + 0x18), 1u << (9 + 16));   // lit = pin low
  led.set_pattern(LedPattern::kDisarmed);
  EXPECT_TRUE(led.update(100'000));
  EXPECT_FALSE(led.update(700'000));
  EXPECT_EQ(m.peek(gpio_base(Port::kB) + 0x18), 1u << 9);
}

}  // namespace
}  // namespace canopy::stm32

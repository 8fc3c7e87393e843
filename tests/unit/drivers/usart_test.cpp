// USART console against a register model of the STM32 USART (1-byte receive register).
#include <gtest/gtest.h>

#include <string>

#include "drivers/stm32_usart/stm32_usart.hpp"
#include "tests/unit/drivers/fake_mmio.hpp"

namespace canopy::stm32 {
namespace {

using test::FakeMmio;

constexpr uintptr_t kBase = addr::kUsart1;

class UsartModel final : public test::RegisterModel {
 public:
  bool tx_ready = true;
  std::string sent;
  std::string pending_rx;
  bool overrun = false;
  bool read(uintptr_t a, uint32_t& v) override {
    if (a == kBase + usart::kSr) {
      v = (tx_ready ? usart::kSrTxe | usart::kSrTc : 0u) |
          (pending_rx.empty() ? 0u : usart::kSrRxne) | (overrun ? usart::kSrOre : 0u);
      return true;
    }
    if (a == kBase + usart::kDr) {
      overrun = false;
      if (pending_rx.empty()) { v = 0; return true; }
      v = static_cast<uint8_t>(pending_rx.front());
      pending_rx.erase(0, 1);
      return true;
    }
    return false;
  }
  bool write(uintptr_t a, uint32_t v) override {
    if (a == kBase + usart::kDr) {
      sent.push_back(static_cast<char>(v & 0xFF));
      return true;
    }
    return false;
  }
};

TEST(Stm32Usart, BaudDividerFor115200At84MHzAndEnableBits) {
  FakeMmio m;
  UsartConsole u(m, kBase);
  ASSERT_TRUE(u.init(84'000'000, 115'200));
  EXPECT_EQ(m.peek(kBase + usart::kBrr), 729u);   // 84e6 / 115200 = 729.17 -> 45.5625 * 16
  const uint32_t cr1 = m.peek(kBase + usart::kCr1);
  EXPECT_NE(cr1 & usart::kCr1Ue, 0u);
  EXPECT_NE(cr1 & usart::kCr1Te, 0u);
  EXPECT_NE(cr1 & usart::kCr1Re, 0u);
  EXPECT_NE(cr1 & usart::kCr1Rxneie, 0u);
}

TEST(Stm32Usart, ImpossibleBaudIsRefusedAndNothingProgrammed) {
  FakeMmio m;
  UsartConsole u(m, kBase);
  EXPECT_FALSE(u.init(84'000'000, 0));
  EXPECT_FALSE(u.init(84'000'000, 10'000'000));   // divider below 1
  EXPECT_FALSE(u.init(84'000'000, 300));          // divider does not fit 16 bits
  EXPECT_TRUE(m.log.empty());
}

TEST(Stm32Usart, WriteSendsEveryByteInOrder) {
  FakeMmio m;
  UsartModel model;
  m.models.push_back(&model);
  UsartConsole u(m, kBase);
  ASSERT_TRUE(u.init(84'000'000, 115'200));
  u.write("version\r\n");
  EXPECT_EQ(model.sent, "version\r\n");
  EXPECT_EQ(u.tx_dropped(), 0u);
}

TEST(Stm32Usart, StuckTransmitterDropsAndCountsInsteadOfHanging) {
  FakeMmio m;
  UsartModel model;
  model.tx_ready = false;
  m.models.push_back(&model);
  UsartConsole u(m, kBase);
  ASSERT_TRUE(u.init(84'000'000, 115'200));
  u.write("abc");
  EXPECT_TRUE(model.sent.empty());
  EXPECT_EQ(u.tx_dropped(), 3u);
}

TEST(Stm32Usart, InterruptDrainsReceiverIntoRingReadInOrder) {
  FakeMmio m;
  UsartModel model;
  m.models.push_back(&model);
  UsartConsole u(m, kBase);
  ASSERT_TRUE(u.init(84'000'000, 115'200));
  model.pending_rx = "tasks\r";
  u.on_irq();
  char buf[4];
  EXPECT_EQ(u.read(buf), 4u);
  EXPECT_EQ(std::string(buf, 4), "task");
  EXPECT_EQ(u.read(buf), 2u);
  EXPECT_EQ(std::string(buf, 2), "s\r");
  EXPECT_EQ(u.read(buf), 0u);
}

TEST(Stm32Usart, FullRingCountsOverrunsAndKeepsOldestBytes) {
  FakeMmio m;
  UsartModel model;
  m.models.push_back(&model);
  UsartConsole u(m, kBase);
  ASSERT_TRUE(u.init(84'000'000, 115'200));
  for (std::size_t i = 0; i < UsartConsole::kRxCapacity + 10; ++i) {
    model.pending_rx.push_back(static_cast<char>('a' + i % 26));
    u.on_irq();
  }
  EXPECT_EQ(u.rx_overruns(), 11u);   // capacity - 1 bytes fit
  char c = 0;
  ASSERT_EQ(u.read(std::span<char>(&c, 1)), 1u);
  EXPECT_EQ(c, 'a');
}

TEST(Stm32Usart, HardwareOverrunIsCounted) {
  FakeMmio m;
  UsartModel model;
  m.models.push_back(&model);
  UsartConsole u(m, kBase);
  ASSERT_TRUE(u.init(84'000'000, 115'200));
  model.overrun = true;
  model.pending_rx = "x";
  u.on_irq();
  EXPECT_EQ(u.rx_overruns(), 1u);
  char c = 0;
  EXPECT_EQ(u.read(std::span<char>(&c, 1)), 1u);
  EXPECT_EQ(c, 'x');
}

}  // namespace
}  // namespace canopy::stm32

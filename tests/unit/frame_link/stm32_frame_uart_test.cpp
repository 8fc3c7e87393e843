// The camera link on USART3 against a register model of the STM32 USART receiver: a 1-byte
// data register, RXNE, and ORE / FE / NF with the SR-then-DR clearing sequence.
#include <gtest/gtest.h>

#include <cstdint>
#include <deque>
#include <vector>

#include "drivers/stm32_frame_uart/stm32_frame_uart.hpp"
#include "tests/unit/drivers/fake_mmio.hpp"

namespace canopy::stm32 {
namespace {

using frame_link::Drop;
using test::FakeMmio;

constexpr uintptr_t kBase = addr::kUsart3;
constexpr uint32_t kApb1Hz = 42'000'000;
constexpr uint32_t kBaud = 2'000'000;
constexpr uint64_t kByteUs = 5;   // 10 bits at 2 Mbaud

class UsartRxModel final : public test::RegisterModel {
 public:
  // A byte finishes on the wire: it lands in DR unless DR still holds an unread one (ORE:
  // the new byte is lost, DR keeps the old).
  void arrive(uint8_t b, bool framing_error = false) {
    if (rxne) {
      ore = true;
      return;
    }
    dr = b;
    rxne = true;
    fe = framing_error;
  }
  bool read(uintptr_t a, uint32_t& v) override {
    if (a == kBase + usart::kSr) {
      v = (rxne ? usart::kSrRxne : 0u) | (ore ? usart::kSrOre : 0u) | (fe ? frame_uart::kSrFe : 0u);
      sr_read = true;
      return true;
    }
    if (a == kBase + usart::kDr) {
      v = dr;
      rxne = false;
      if (sr_read) ore = fe = false;
      sr_read = false;
      return true;
    }
    return false;
  }
  bool write(uintptr_t, uint32_t) override { return false; }

  uint8_t dr = 0;
  bool rxne = false, ore = false, fe = false, sr_read = false;
};

class StepClock final : public hal::Clock {
 public:
  uint64_t now_us() const override { return t; }
  uint64_t t = 1'000'000;
};

struct Rig {
  Rig() {
    m.models.push_back(&usart);
    EXPECT_TRUE(link.init(kApb1Hz, kBaud));
  }
  // The co-processor sends bytes; the interrupt runs after each (or after every
  // irq_every bytes, modelling a late interrupt); the main loop polls every 1 ms of bytes.
  void send(const std::vector<uint8_t>& bytes, std::size_t irq_every = 1) {
    for (std::size_t i = 0; i < bytes.size(); ++i) {
      usart.arrive(bytes[i]);
      clock.t += kByteUs;
      if ((i + 1) % irq_every == 0) link.on_irq();
      if (clock.t % 1000 < kByteUs) link.poll();
    }
    link.on_irq();
    link.poll();
  }
  FakeMmio m;
  UsartRxModel usart;
  StepClock clock;
  FrameUart link{m, kBase, clock};
};

std::vector<uint8_t> pixels(uint32_t seed) {
  std::vector<uint8_t> px(frame_link::kMaxPayloadBytes);
  for (std::size_t i = 0; i < px.size(); ++i) px[i] = static_cast<uint8_t>(i * 31 + seed * 7 + (i >> 6));
  return px;
}
std::vector<uint8_t> frame(uint32_t seq, uint64_t capture_us) {
  std::vector<uint8_t> out(frame_link::kMaxFrameBytes);
  EXPECT_TRUE(frame_link::encode({seq, capture_us}, pixels(seq), out).has_value());
  return out;
}

TEST(Stm32FrameUart, TwoMegabaudFromApb1IsAnExactDividerReceiveOnly) {
  FakeMmio m;
  StepClock c;
  FrameUart link(m, kBase, c);
  ASSERT_TRUE(link.init(kApb1Hz, kBaud));
  EXPECT_EQ(m.peek(kBase + usart::kBrr), 21u);   // 42 MHz / 2 Mbaud: mantissa 1, fraction 5
  const uint32_t cr1 = m.peek(kBase + usart::kCr1);
  EXPECT_NE(cr1 & usart::kCr1Ue, 0u);
  EXPECT_NE(cr1 & usart::kCr1Re, 0u);
  EXPECT_NE(cr1 & usart::kCr1Rxneie, 0u);
  EXPECT_EQ(cr1 & usart::kCr1Te, 0u);
}

TEST(Stm32FrameUart, UnreachableBaudOrBadFrameConfigIsRefusedAndNothingProgrammed) {
  FakeMmio m;
  StepClock c;
  FrameUart link(m, kBase, c);
  EXPECT_EQ(link.init(kApb1Hz, 0).error(), FrameUartError::kBadBaud);
  EXPECT_EQ(link.init(kApb1Hz, 3'000'000).error(), FrameUartError::kBadBaud);   // BRR 14 < 16
  EXPECT_EQ(link.init(kApb1Hz, 2'550'000).error(), FrameUartError::kBadBaud);   // 2.9 % off
  frame_link::Config bad;
  bad.width = 0;
  EXPECT_EQ(link.init(kApb1Hz, kBaud, bad).error(), FrameUartError::kBadFrameConfig);
  EXPECT_TRUE(m.log.empty());
}

TEST(Stm32FrameUart, FrameSentOverTheWireIsGrabbedWithItsCaptureTime) {
  Rig r;
  hal::CameraFrame f;
  EXPECT_EQ(r.link.grab(f), hal::ReadStatus::kFault);   // nothing ever received: stale
  r.send(frame(1, 999'000));
  ASSERT_EQ(r.link.grab(f), hal::ReadStatus::kNew);
  EXPECT_EQ(f.timestamp_us, 999'000u);
  EXPECT_EQ(f.width, 64);
  EXPECT_EQ(f.height, 64);
  const auto px = pixels(1);
  EXPECT_TRUE(std::equal(px.begin(), px.end(), f.bgr));
  EXPECT_EQ(r.link.grab(f), hal::ReadStatus::kNoData);   // nothing new, link fresh
  EXPECT_EQ(r.link.hw_overruns(), 0u);
  EXPECT_EQ(r.link.ring_overflows(), 0u);
  EXPECT_EQ(r.link.receiver().counters().accepted.value, 1u);
}

TEST(Stm32FrameUart, LateInterruptOverrunsTheDataRegisterAndDropsOnlyThatFrame) {
  Rig r;
  auto f1 = frame(1, 0);
  std::vector<uint8_t> wire(f1.begin(), f1.begin() + 4000);
  r.send(wire);
  r.usart.arrive(f1[4000]);
  r.usart.arrive(f1[4001]);   // DR not read in time: this byte is lost (ORE)
  r.link.on_irq();
  r.send(std::vector<uint8_t>(f1.begin() + 4002, f1.end()));
  r.send(frame(2, 0));
  hal::CameraFrame f;
  ASSERT_EQ(r.link.grab(f), hal::ReadStatus::kNew);
  EXPECT_TRUE(std::equal(f.bgr, f.bgr + frame_link::kMaxPayloadBytes, pixels(2).begin()));
  EXPECT_EQ(r.link.hw_overruns(), 1u);
  EXPECT_EQ(r.link.receiver().counters().drops(Drop::kLostBytes), 1u);
  EXPECT_EQ(r.link.receiver().counters().drops(Drop::kBadCrc), 0u);
  EXPECT_EQ(r.link.receiver().counters().accepted.value, 1u);
}

TEST(Stm32FrameUart, MainLoopThatFallsBehindOverflowsTheRingAndCountsIt) {
  Rig r;
  const auto f1 = frame(1, 0);
  for (std::size_t i = 0; i < 3000; ++i) {   // 15 ms of bytes, interrupt on time, no poll()
    r.usart.arrive(f1[i]);
    r.link.on_irq();
  }
  EXPECT_EQ(r.link.ring_overflows(), 3000u - FrameUart::kRingEntries);
  r.send(std::vector<uint8_t>(f1.begin() + 3000, f1.end()));
  r.send(frame(2, 0));
  hal::CameraFrame f;
  ASSERT_EQ(r.link.grab(f), hal::ReadStatus::kNew);
  EXPECT_TRUE(std::equal(f.bgr, f.bgr + frame_link::kMaxPayloadBytes, pixels(2).begin()));
  EXPECT_EQ(r.link.receiver().counters().drops(Drop::kLostBytes), 1u);
}

TEST(Stm32FrameUart, FramingErrorDiscardsTheByteAndItsFrame) {
  Rig r;
  const auto f1 = frame(1, 0);
  r.send(std::vector<uint8_t>(f1.begin(), f1.begin() + 100));
  r.usart.arrive(f1[100], /*framing_error=*/true);
  r.link.on_irq();
  r.send(std::vector<uint8_t>(f1.begin() + 101, f1.end()));
  hal::CameraFrame f;
  EXPECT_EQ(r.link.grab(f), hal::ReadStatus::kFault);   // nothing accepted yet: stale
  EXPECT_EQ(r.link.line_errors(), 1u);
  EXPECT_EQ(r.link.receiver().counters().drops(Drop::kLostBytes), 1u);
}

TEST(Stm32FrameUart, CoProcessorThatStopsTruncatesItsFrameThenTheCameraFaults) {
  Rig r;
  r.send(frame(1, 0));
  hal::CameraFrame f;
  ASSERT_EQ(r.link.grab(f), hal::ReadStatus::kNew);
  const auto f2 = frame(2, 0);
  r.send(std::vector<uint8_t>(f2.begin(), f2.begin() + 6000));   // and then nothing
  r.clock.t += 10'000;
  EXPECT_EQ(r.link.grab(f), hal::ReadStatus::kNoData);   // still within stale_after_us
  EXPECT_EQ(r.link.receiver().counters().drops(Drop::kTruncated), 1u);
  r.clock.t += frame_link::Config{}.stale_after_us;
  EXPECT_EQ(r.link.grab(f), hal::ReadStatus::kFault);
}

}  // namespace
}  // namespace canopy::stm32

// bxCAN driver against a fake controller: init handshake, three TX mailboxes, one RX FIFO.
#include <gtest/gtest.h>

#include <deque>

#include "drivers/bxcan/bxcan.hpp"
#include "tests/unit/drivers/fake_mmio.hpp"

namespace canopy::bxcan {
namespace {

using test::FakeMmio;
constexpr uintptr_t kBase = stm32::addr::kCan1;

struct RxFrame {
  uint32_t rir, rdtr, rdlr, rdhr;
};

class FakeBxCan final : public test::RegisterModel {
 public:
  bool present = true;
  bool bus_recessive = true;
  uint32_t mcr = reg::kMcrSleep;
  uint32_t tsr_busy = 0;   // mailboxes (bits 0..2) the test marks as pending
  std::deque<RxFrame> fifo;
  bool overrun = false;
  struct Tx { uint32_t tir, tdtr, tdlr, tdhr; };
  std::array<Tx, 3> mb{};
  int requests = 0;

  bool read(uintptr_t a, uint32_t& v) override {
    if (a < kBase || a >= kBase + 0x400) return false;
    const uintptr_t o = a - kBase;
    if (!present) { v = 0; return true; }
    switch (o) {
      case reg::kMcr: v = mcr; return true;
      case reg::kMsr:
        v = (mcr & reg::kMcrInrq) || !bus_recessive ? reg::kMsrInak : 0u;
        if (mcr & reg::kMcrSleep) v |= reg::kMsrSlak;
        return true;
      case reg::kTsr: {
        v = 0;
        for (uint32_t m = 0; m < 3; ++m) {
          if (!(tsr_busy & (1u << m))) v |= reg::kTsrTme0 << m;
        }
        return true;
      }
      case reg::kRf0r:
        v = static_cast<uint32_t>(fifo.size() > 3 ? 3 : fifo.size()) | (overrun ? reg::kRf0rFovr : 0u);
        return true;
      case reg::kRxFifo0 + 0x0: v = fifo.empty() ? 0 : fifo.front().rir; return true;
      case reg::kRxFifo0 + 0x4: v = fifo.empty() ? 0 : fifo.front().rdtr; return true;
      case reg::kRxFifo0 + 0x8: v = fifo.empty() ? 0 : fifo.front().rdlr; return true;
      case reg::kRxFifo0 + 0xC: v = fifo.empty() ? 0 : fifo.front().rdhr; return true;
      default: return false;
    }
  }
  bool write(uintptr_t a, uint32_t v) override {
    if (a < kBase || a >= kBase + 0x400) return false;
    const uintptr_t o = a - kBase;
    if (!present) return true;
    if (o == reg::kMcr) { mcr = v; return true; }
    if (o == reg::kRf0r) {
      if (v & reg::kRf0rRfom && !fifo.empty()) fifo.pop_front();
      if (v & reg::kRf0rFovr) overrun = false;
      return true;
    }
    if (o >= reg::kTxMailbox && o < reg::kTxMailbox + 3 * reg::kTxStride) {
      const uint32_t m = static_cast<uint32_t>((o - reg::kTxMailbox) / reg::kTxStride);
      switch ((o - reg::kTxMailbox) % reg::kTxStride) {
        case 0x0:
          mb[m].tir = v;
          if (v & reg::kTirTxrq) { ++requests; tsr_busy |= 1u << m; }
          break;
        case 0x4: mb[m].tdtr = v; break;
        case 0x8: mb[m].tdlr = v; break;
        case 0xC: mb[m].tdhr = v; break;
      }
      return true;
    }
    return false;   // filters, BTR: plain registers
  }
};

TEST(BxCanTiming, OneMegabitFrom42MHzHasSamplePointNear87Percent) {
  const auto t = compute_timing(42'000'000, 1'000'000);
  ASSERT_TRUE(t);
  const uint32_t tq = 1 + t->bs1_tq + t->bs2_tq;
  EXPECT_EQ(42'000'000u / (t->prescaler * tq), 1'000'000u);
  EXPECT_EQ(42'000'000u % (t->prescaler * tq), 0u);
  const double sp = static_cast<double>(1 + t->bs1_tq) / tq;
  EXPECT_GT(sp, 0.80);
  EXPECT_LT(sp, 0.90);
}

TEST(BxCanTiming, UnreachableBitrateIsRefused) {
  EXPECT_FALSE(compute_timing(42'000'000, 0));
  EXPECT_EQ(compute_timing(42'000'000, 999'983).error(), Error::kBadBitrate);
}

TEST(BxCan, InitProgramsBitTimingAndAcceptAllFilterThenLeavesInitMode) {
  FakeMmio m;
  FakeBxCan can;
  m.models.push_back(&can);
  BxCan bus(m, kBase);
  ASSERT_TRUE(bus.init(42'000'000, 1'000'000));
  EXPECT_TRUE(bus.ready());
  const auto t = *compute_timing(42'000'000, 1'000'000);
  const uint32_t btr = m.peek(kBase + reg::kBtr);
  EXPECT_EQ((btr & 0x3FF) + 1, t.prescaler);
  EXPECT_EQ(((btr >> 16) & 0xF) + 1, t.bs1_tq);
  EXPECT_EQ(((btr >> 20) & 0x7) + 1, t.bs2_tq);
  EXPECT_EQ(m.peek(kBase + reg::kFa1r) & 1u, 1u);        // filter 0 active
  EXPECT_EQ(m.peek(kBase + reg::kFilterBank0 + 4), 0u);  // mask 0: accept everything
  EXPECT_EQ(can.mcr & (reg::kMcrInrq | reg::kMcrSleep), 0u);
}

TEST(BxCan, MissingControllerTimesOutWithNamedError) {
  FakeMmio m;
  FakeBxCan can;
  can.present = false;   // unimplemented in QEMU: reads 0, INAK never sets
  m.models.push_back(&can);
  BxCan bus(m, kBase);
  const auto s = bus.init(42'000'000, 1'000'000);
  ASSERT_FALSE(s);
  EXPECT_EQ(s.error(), Error::kInitTimeout);
  EXPECT_FALSE(bus.ready());
  hal::CanFrame f;
  EXPECT_EQ(bus.send(f), hal::CanStatus::kFault);
  EXPECT_EQ(bus.receive(f), hal::CanStatus::kFault);
}

TEST(BxCan, DominantBusKeepsItInInitAndSaysSo) {
  FakeMmio m;
  FakeBxCan can;
  can.bus_recessive = false;
  m.models.push_back(&can);
  BxCan bus(m, kBase);
  EXPECT_EQ(bus.init(42'000'000, 1'000'000).error(), Error::kNormalTimeout);
}

TEST(BxCan, SendFillsAFreeMailboxWithExtendedIdAndData) {
  FakeMmio m;
  FakeBxCan can;
  m.models.push_back(&can);
  BxCan bus(m, kBase);
  ASSERT_TRUE(bus.init(42'000'000, 1'000'000));
  can.tsr_busy = 0b001;   // mailbox 0 pending -> mailbox 1 is used
  hal::CanFrame f;
  f.id = 0x1401'5501;     // a DroneCAN-style 29-bit id
  f.len = 6;
  f.data = {1, 2, 3, 4, 5, 6};
  ASSERT_EQ(bus.send(f), hal::CanStatus::kOk);
  EXPECT_EQ(can.mb[1].tir, (0x1401'5501u << 3) | reg::kTirIde | reg::kTirTxrq);
  EXPECT_EQ(can.mb[1].tdtr, 6u);
  EXPECT_EQ(can.mb[1].tdlr, 0x04030201u);
  EXPECT_EQ(can.mb[1].tdhr, 0x00000605u);
}

TEST(BxCan, AllMailboxesPendingIsBusyAndBadFramesAreRefused) {
  FakeMmio m;
  FakeBxCan can;
  m.models.push_back(&can);
  BxCan bus(m, kBase);
  ASSERT_TRUE(bus.init(42'000'000, 1'000'000));
  hal::CanFrame f;
  f.id = 0x100;
  f.len = 8;
  for (int i = 0; i < 3; ++i) ASSERT_EQ(bus.send(f), hal::CanStatus::kOk);
  EXPECT_EQ(bus.send(f), hal::CanStatus::kBusy);
  EXPECT_EQ(can.requests, 3);
  hal::CanFrame fd = f;
  fd.fd = true;
  fd.len = 64;
  EXPECT_EQ(bus.send(fd), hal::CanStatus::kBadFrame);   // bxCAN is classic CAN only
  hal::CanFrame too_long = f;
  too_long.len = 9;
  EXPECT_EQ(bus.send(too_long), hal::CanStatus::kBadFrame);
}

TEST(BxCan, ReceiveReadsFifoReleasesSlotAndSkipsStandardIds) {
  FakeMmio m;
  FakeBxCan can;
  m.models.push_back(&can);
  BxCan bus(m, kBase);
  ASSERT_TRUE(bus.init(42'000'000, 1'000'000));
  can.fifo.push_back({0x123u << 21, 2, 0xBEEF, 0});                       // standard id
  can.fifo.push_back({(0x0A0B0C0Du << 3) | reg::kTirIde, 5, 0x44332211u, 0x55u});
  hal::CanFrame f;
  ASSERT_EQ(bus.receive(f), hal::CanStatus::kOk);
  EXPECT_EQ(f.id, 0x0A0B0C0Du);
  EXPECT_EQ(f.len, 5);
  EXPECT_EQ(f.data[0], 0x11);
  EXPECT_EQ(f.data[4], 0x55);
  EXPECT_FALSE(f.fd);
  EXPECT_EQ(bus.rx_standard_dropped(), 1u);
  EXPECT_TRUE(can.fifo.empty());
  EXPECT_EQ(bus.receive(f), hal::CanStatus::kNoData);
}

TEST(BxCan, FifoOverrunIsCountedAndCleared) {
  FakeMmio m;
  FakeBxCan can;
  m.models.push_back(&can);
  BxCan bus(m, kBase);
  ASSERT_TRUE(bus.init(42'000'000, 1'000'000));
  can.overrun = true;
  hal::CanFrame f;
  EXPECT_EQ(bus.receive(f), hal::CanStatus::kNoData);
  EXPECT_EQ(bus.rx_overruns(), 1u);
  EXPECT_FALSE(can.overrun);
}

}  // namespace
}  // namespace canopy::bxcan

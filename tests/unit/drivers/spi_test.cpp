// STM32 SPI master against a model of the SPI peripheral with a register-file chip behind it
// (chip select seen through the GPIO set/reset register).
#include <gtest/gtest.h>

#include <array>
#include <vector>

#include "drivers/imu/imu.hpp"
#include "drivers/stm32_spi/stm32_spi.hpp"
#include "tests/unit/drivers/fake_mmio.hpp"

namespace canopy::stm32 {
namespace {

using test::FakeMmio;

constexpr uintptr_t kBase = addr::kSpi1;
constexpr Pin kCs{Port::kC, 2};

class SpiBusModel final : public test::RegisterModel {
 public:
  bool alive = true;
  bool selected = false;
  std::vector<uint8_t> frame;         // bytes clocked in since CS went low
  std::vector<std::vector<uint8_t>> frames;
  std::array<uint8_t, 128> regs{};
  uint8_t rx = 0;
  bool rx_full = false;

  bool read(uintptr_t a, uint32_t& v) override {
    if (a == kBase + spi_reg::kSr) {
      v = alive ? (spi_reg::kSrTxe | (rx_full ? spi_reg::kSrRxne : 0u)) : 0u;
      return true;
    }
    if (a == kBase + spi_reg::kDr) {
      v = rx;
      rx_full = false;
      return true;
    }
    return false;
  }
  bool write(uintptr_t a, uint32_t v) override {
    if (a == gpio_base(kCs.port) + 0x18) {
      if (v & (1u << (kCs.number + 16))) { selected = true; frame.clear(); }
      if (v & (1u << kCs.number)) {
        if (selected) frames.push_back(frame);
        selected = false;
      }
      return false;   // let the register file record it too
    }
    if (a == kBase + spi_reg::kDr) {
      if (!alive) return true;
      const uint8_t b = static_cast<uint8_t>(v);
      const std::size_t i = frame.size();
      frame.push_back(b);
      rx = 0;
      if (selected && i > 0) {
        const uint8_t reg = static_cast<uint8_t>((frame[0] & 0x7F) + i - 1);
        if (frame[0] & 0x80) rx = regs[reg & 0x7F];
        else regs[reg & 0x7F] = b;
      }
      rx_full = true;
      return true;
    }
    return false;
  }
};

TEST(Stm32Spi, InitSelectsMode3MasterAndSlowestClockWithCsHigh) {
  FakeMmio m;
  SpiMaster spi(m, kBase, kCs);
  spi.init(84'000'000);
  const uint32_t cr1 = m.peek(kBase + spi_reg::kCr1);
  EXPECT_EQ(cr1 & (spi_reg::kCr1Cpol | spi_reg::kCr1Cpha), spi_reg::kCr1Cpol | spi_reg::kCr1Cpha);
  EXPECT_NE(cr1 & spi_reg::kCr1Mstr, 0u);
  EXPECT_NE(cr1 & spi_reg::kCr1Spe, 0u);
  EXPECT_EQ((cr1 & spi_reg::kCr1BrMask) >> spi_reg::kCr1BrShift, 7u);
  EXPECT_EQ(m.peek(gpio_base(Port::kC) + 0x18), 1u << 2);   // CS released
}

TEST(Stm32Spi, ClockIsTheFastestDividerNotAboveTheRequest) {
  FakeMmio m;
  SpiMaster spi(m, kBase, kCs);
  spi.init(84'000'000);
  EXPECT_EQ(spi.set_clock_hz(1'000'000), 656'250u);    // 84 MHz / 128
  EXPECT_EQ(spi.set_clock_hz(20'000'000), 10'500'000u);  // 84 MHz / 8
  EXPECT_EQ(spi.set_clock_hz(100'000'000), 42'000'000u); // / 2 is the fastest
}

TEST(Stm32Spi, RegisterReadAndWriteTravelWithChipSelectAsserted) {
  FakeMmio m;
  SpiBusModel bus;
  bus.regs[imu::reg::kWhoAmI] = imu::reg::kMpu6000Id;
  m.models.push_back(&bus);
  SpiMaster spi(m, kBase, kCs);
  spi.init(84'000'000);
  uint8_t id = 0;
  ASSERT_TRUE(spi::read_registers(spi, imu::reg::kWhoAmI, std::span<uint8_t>(&id, 1)));
  EXPECT_EQ(id, imu::reg::kMpu6000Id);
  ASSERT_TRUE(spi::write_register(spi, 0x1B, 0x18));
  EXPECT_EQ(bus.regs[0x1B], 0x18);
  ASSERT_EQ(bus.frames.size(), 2u);
  EXPECT_EQ(bus.frames[0], (std::vector<uint8_t>{0xF5, 0x00}));
  EXPECT_EQ(bus.frames[1], (std::vector<uint8_t>{0x1B, 0x18}));
  EXPECT_FALSE(bus.selected);
}

TEST(Stm32Spi, DeadPeripheralTimesOutReleasesCsAndCounts) {
  FakeMmio m;
  SpiBusModel bus;
  bus.alive = false;
  m.models.push_back(&bus);
  SpiMaster spi(m, kBase, kCs);
  spi.init(84'000'000);
  std::array<uint8_t, 2> tx{0xF5, 0}, rx{};
  EXPECT_FALSE(spi.transfer(tx, rx));
  EXPECT_EQ(spi.timeouts(), 1u);
  EXPECT_EQ(m.peek(gpio_base(Port::kC) + 0x18), 1u << 2);
  EXPECT_LE(m.reads, SpiMaster::kPollsPerByte + 10);
}

TEST(Stm32Spi, ImuDriverFindsTheChipThroughRealRegisters) {
  FakeMmio m;
  SpiBusModel bus;
  bus.regs[imu::reg::kWhoAmI] = imu::reg::kIcm42688pId;
  m.models.push_back(&bus);
  SpiMaster spi(m, kBase, kCs);
  spi.init(84'000'000);
  struct : hal::Clock { uint64_t now_us() const override { return 0; } } clk;
  imu::SpiImu sensor(spi, clk, {});
  const auto r = sensor.init(1'000'000, 20'000'000);
  ASSERT_TRUE(r);
  EXPECT_EQ(*r, imu::Chip::kIcm42688p);
  EXPECT_EQ(bus.regs[imu::reg::kIcmPwrMgmt0], 0x0F);
}

}  // namespace
}  // namespace canopy::stm32

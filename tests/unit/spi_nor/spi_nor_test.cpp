// drivers/spi_nor against a chip model of the W25Q128FV / M25P16 (nor_chip_model.hpp), and a
// whole ULog flight log written through FlashLogSink.
#include <gtest/gtest.h>

#include <algorithm>
#include <cstring>
#include <vector>

#include "drivers/spi_nor/spi_nor.hpp"
#include "firmware/ulog/ulog.hpp"
#include "sitl/log/synth_topics.hpp"
#include "tests/unit/spi_nor/nor_chip_model.hpp"

namespace {

using namespace canopy;
using spi_nor::Error;
const spi_nor::ChipInfo& kW25q = spi_nor::kChips[0];
const spi_nor::ChipInfo& kM25p = spi_nor::kChips[1];

TEST(SpiNor, ProbeIdentifiesTheW25Q128AndTheM25P16) {
  test::NorChipModel w(kW25q), m(kM25p);
  spi_nor::SpiNor fw(w), fm(m);
  ASSERT_TRUE(fw.probe());
  EXPECT_STREQ(fw.chip()->name, "W25Q128FV");
  EXPECT_EQ(fw.capacity(), 16u << 20);
  EXPECT_EQ(fw.jedec_id(), 0xEF4018u);
  EXPECT_EQ(w.clock_hz, spi_nor::kSpiClockHz);
  ASSERT_TRUE(fm.probe());
  EXPECT_STREQ(fm.chip()->name, "M25P16");
}

TEST(SpiNor, UnknownChipAndDeadBusAreNamed) {
  const spi_nor::ChipInfo other{"X", 0xC2, 0x2018, 1u << 20, 4096, spi_nor::cmd::kSectorErase4k};
  test::NorChipModel x(other);
  spi_nor::SpiNor f(x);
  EXPECT_EQ(f.probe().error(), Error::kUnknownChip);
  EXPECT_EQ(f.jedec_id(), 0xC22018u);
  uint8_t b[4];
  EXPECT_EQ(f.read(0, b).error(), Error::kNotProbed);
  x.bus_dead = true;
  EXPECT_EQ(f.probe().error(), Error::kBus);
}

TEST(SpiNor, ProgramClearsBitsOnlyAfterWriteEnableAndReadsBack) {
  test::NorChipModel chip(kW25q);
  spi_nor::SpiNor f(chip);
  ASSERT_TRUE(f.probe());
  std::vector<uint8_t> data(spi_nor::kPageBytes);
  for (std::size_t i = 0; i < data.size(); ++i) data[i] = static_cast<uint8_t>(i * 7);
  ASSERT_TRUE(f.program(0x1000, data));
  EXPECT_EQ(chip.refused_without_wel, 0);
  EXPECT_EQ(chip.ignored_while_busy, 0);   // it waited for BUSY to clear
  std::vector<uint8_t> back(600);
  ASSERT_TRUE(f.read(0x1000 - 100, back));   // reads across page boundaries
  EXPECT_TRUE(std::all_of(back.begin(), back.begin() + 100, [](uint8_t v) { return v == 0xFF; }));
  EXPECT_TRUE(std::equal(data.begin(), data.end(), back.begin() + 100));
  EXPECT_EQ(back[356], 0xFF);
  EXPECT_EQ(f.read(f.capacity() - 2, back).error(), Error::kOutOfRange);
}

TEST(SpiNor, EraseUsesEachChipsSmallestUnit) {
  test::NorChipModel w(kW25q), m(kM25p);
  spi_nor::SpiNor fw(w), fm(m);
  ASSERT_TRUE(fw.probe());
  ASSERT_TRUE(fm.probe());
  std::fill(w.mem.begin(), w.mem.begin() + 0x20000, uint8_t{0});
  std::fill(m.mem.begin(), m.mem.begin() + 0x20000, uint8_t{0});
  ASSERT_TRUE(fw.erase(0x1234));
  ASSERT_TRUE(fm.erase(0x1234));
  EXPECT_EQ(w.mem[0x0FFF], 0);
  EXPECT_EQ(w.mem[0x1000], 0xFF);
  EXPECT_EQ(w.mem[0x1FFF], 0xFF);
  EXPECT_EQ(w.mem[0x2000], 0);      // 4 KiB sector
  EXPECT_EQ(m.mem[0x0000], 0xFF);
  EXPECT_EQ(m.mem[0xFFFF], 0xFF);   // 64 KiB sector
  EXPECT_EQ(m.mem[0x10000], 0);
  EXPECT_EQ(m.unknown_commands, 0);
  ASSERT_TRUE(fw.erase_chip());
  EXPECT_EQ(w.mem[0x2000], 0xFF);
}

TEST(SpiNor, AChipThatStaysBusyTimesOutAfterABoundedNumberOfPolls) {
  test::NorChipModel chip(kW25q);
  spi_nor::SpiNor f(chip);
  ASSERT_TRUE(f.probe());
  chip.stuck_busy = true;
  const uint8_t b[4] = {1, 2, 3, 4};
  EXPECT_EQ(f.program(0, b).error(), Error::kTimeout);
  EXPECT_EQ(chip.status_reads, static_cast<int>(spi_nor::kPollsPageProgram));
}

// A whole flight log through FlashLogSink: the flash holds exactly the bytes a memory sink
// got, and find_end() places a second log after it.
class TeeSink final : public ulog::Sink {
 public:
  explicit TeeSink(ulog::Sink& inner) : inner_(inner) {}
  Status<ulog::Error> write(std::span<const uint8_t> b) override {
    const auto r = inner_.write(b);
    if (r) bytes.insert(bytes.end(), b.begin(), b.end());
    return r;
  }
  Status<ulog::Error> flush() override { return inner_.flush(); }
  std::vector<uint8_t> bytes;

 private:
  ulog::Sink& inner_;
};

struct FlightOnFlash {
  sitl::log::SynthFlight flight;
  std::vector<uint8_t> ring = std::vector<uint8_t>(16384);
  ulog::Logger logger;
  void fly(ulog::Sink& sink, uint64_t ticks) {
    ASSERT_TRUE(logger.init(ring));
    for (const auto& t : sitl::log::topics(flight)) ASSERT_TRUE(logger.add_from_profile(*t.desc, t.latest));
    ASSERT_TRUE(logger.start(1'000'000, sink));
    run(ticks);
  }
  void run(uint64_t ticks) {
    for (uint64_t k = 0; k < ticks; ++k) {
      const uint64_t now = 1'000'000 + k * 1000;
      flight.step(k, now);
      logger.tick(now);
      if (k % 20 == 19) logger.drain(now);   // flush() every 100 ms programs partial pages
    }
    logger.finish(1'000'000 + ticks * 1000);
  }
};

TEST(FlashLogSink, TheFlashHoldsTheLogByteForByteAndASecondLogFollows) {
  test::NorChipModel chip(kM25p);
  spi_nor::SpiNor flash(chip);
  ASSERT_TRUE(flash.probe());
  spi_nor::FlashLogSink sink(flash);
  ASSERT_TRUE(sink.open(0));
  TeeSink tee(sink);
  FlightOnFlash a;
  a.fly(tee, 2000);
  EXPECT_EQ(a.logger.stats().stop_reason, ulog::Error::kNone);
  ASSERT_EQ(sink.position(), tee.bytes.size());
  EXPECT_TRUE(std::equal(tee.bytes.begin(), tee.bytes.end(), chip.mem.begin()));
  EXPECT_EQ(chip.programmed_over_zero, 0);   // partial pages were continued, never reprogrammed
  EXPECT_EQ(chip.refused_without_wel, 0);
  EXPECT_EQ(chip.ignored_while_busy, 0);

  const auto end = spi_nor::find_end(flash);
  ASSERT_TRUE(end);
  EXPECT_EQ(*end % spi_nor::kPageBytes, 0u);
  EXPECT_GE(*end, tee.bytes.size());
  EXPECT_LT(*end, tee.bytes.size() + spi_nor::kPageBytes);
  spi_nor::FlashLogSink second(flash);
  ASSERT_TRUE(second.open(*end));
  FlightOnFlash b;
  b.fly(second, 100);
  EXPECT_EQ(0, std::memcmp(&chip.mem[*end], ulog::kFileMagic.data(), ulog::kFileMagic.size()));
  EXPECT_TRUE(std::equal(tee.bytes.begin(), tee.bytes.end(), chip.mem.begin()));   // first log intact
}

TEST(FlashLogSink, AFullFlashStopsLoggingWhileTheFlightGoesOn) {
  test::NorChipModel chip(kM25p);
  spi_nor::SpiNor flash(chip);
  ASSERT_TRUE(flash.probe());
  spi_nor::FlashLogSink sink(flash);
  ASSERT_TRUE(sink.open(flash.capacity() - 8192));
  FlightOnFlash f;
  f.fly(sink, 2000);
  EXPECT_EQ(f.logger.state(), ulog::State::kStopped);
  EXPECT_EQ(f.logger.stats().stop_reason, ulog::Error::kSinkFull);
  EXPECT_EQ(sink.last_flash_error(), Error::kOutOfRange);
  EXPECT_EQ(sink.open(flash.capacity() + 256).error(), ulog::Error::kSinkFull);
}

TEST(FlashLogSink, AChipStuckBusyMidFlightStopsLoggingWithAnIoError) {
  test::NorChipModel chip(kM25p);
  spi_nor::SpiNor flash(chip);
  ASSERT_TRUE(flash.probe());
  spi_nor::FlashLogSink sink(flash);
  ASSERT_TRUE(sink.open(0));
  FlightOnFlash f;
  ASSERT_TRUE(f.logger.init(f.ring));
  for (const auto& t : sitl::log::topics(f.flight)) ASSERT_TRUE(f.logger.add_from_profile(*t.desc, t.latest));
  ASSERT_TRUE(f.logger.start(1'000'000, sink));
  chip.stuck_busy = true;   // mid-flight: the next page program never completes
  for (uint64_t k = 0; k < 500; ++k) {
    const uint64_t now = 1'000'000 + k * 1000;
    f.flight.step(k, now);
    f.logger.tick(now);
    if (k % 20 == 19) f.logger.drain(now);
  }
  EXPECT_EQ(f.logger.state(), ulog::State::kStopped);
  EXPECT_EQ(f.logger.stats().stop_reason, ulog::Error::kSinkIo);
  EXPECT_EQ(f.logger.stats().sink_errors, 1u);
  EXPECT_EQ(sink.last_flash_error(), Error::kTimeout);
}

}  // namespace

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

// A whole flight log through LogStore, driven as the MatekF405 image's writer slot drives it
// (boards/matekf405/flight_log.cpp): the logger's definitions written synchronously, then
// every tick drain(room()) and one poll(). A TeeSink keeps what the logger wrote.
class TeeSink final : public ulog::Sink {
 public:
  explicit TeeSink(spi_nor::LogStore& inner) : inner_(inner) {}
  Status<ulog::Error> write(std::span<const uint8_t> b) override {
    const auto r = inner_.write(b);
    if (r) bytes.insert(bytes.end(), b.begin(), b.end());
    return r;
  }
  Status<ulog::Error> flush() override { return inner_.flush(); }
  std::vector<uint8_t> bytes;

 private:
  spi_nor::LogStore& inner_;
};

struct FlightOnFlash {
  sitl::log::SynthFlight flight;
  std::vector<uint8_t> ring = std::vector<uint8_t>(8192);
  ulog::Logger logger;
  uint64_t k = 0;
  uint64_t now() const { return 1'000'000 + k * 1000; }
  void start(spi_nor::LogStore& store, TeeSink& tee) {
    ASSERT_TRUE(logger.init(ring));
    for (const auto& t : sitl::log::topics(flight)) ASSERT_TRUE(logger.add_from_profile(*t.desc, t.latest));
    ASSERT_TRUE(store.begin());
    ASSERT_TRUE(logger.start(now(), tee));
    store.set_streaming(true);
  }
  // One 1 kHz tick: the rate loop logs; the writer slot (here every tick) drains and polls.
  void tick(spi_nor::LogStore& store) {
    flight.step(k, now());
    logger.tick(now());
    logger.drain(now(), store.room());
    (void)store.poll(now());
    ++k;
  }
  void fly(spi_nor::LogStore& store, TeeSink& tee, uint64_t ticks) {
    start(store, tee);
    for (uint64_t i = 0; i < ticks; ++i) tick(store);
  }
  void finish(spi_nor::LogStore& store) {
    store.set_streaming(false);
    logger.finish(now());
    ASSERT_TRUE(store.close());
  }
};

std::vector<uint8_t> read_log(spi_nor::LogStore& store, const spi_nor::LogInfo& log) {
  std::vector<uint8_t> out(log.bytes);
  EXPECT_TRUE(store.read(log.address + spi_nor::kPageBytes, out));
  return out;
}

TEST(LogStore, TwoLogsByteForByteListedWithHeadersAndErasedAhead) {
  test::NorChipModel chip(kW25q);
  spi_nor::SpiNor flash(chip);
  ASSERT_TRUE(flash.probe());
  spi_nor::LogStore store(flash);
  ASSERT_TRUE(store.mount());
  EXPECT_EQ(store.log_total(), 0u);
  std::fill(chip.mem.begin() + 0x3000, chip.mem.begin() + 0x8000, uint8_t{0});   // stale data ahead
  TeeSink tee(store);
  FlightOnFlash a;
  a.fly(store, tee, 3000);
  EXPECT_EQ(a.logger.stats().stop_reason, ulog::Error::kNone);
  EXPECT_EQ(a.logger.stats().dropped_messages, 0u);
  EXPECT_TRUE(store.is_open());
  EXPECT_GT(store.erases(), 0u);   // the stale units were erased ahead of the write pointer
  a.finish(store);
  EXPECT_EQ(chip.programmed_over_zero, 0);
  EXPECT_EQ(chip.refused_without_wel, 0);
  EXPECT_EQ(chip.ignored_while_busy, 0);   // poll() never commanded a busy chip

  TeeSink tee2(store);
  FlightOnFlash b;
  b.fly(store, tee2, 200);
  b.finish(store);

  spi_nor::LogStore again(flash);   // a reboot
  ASSERT_TRUE(again.mount());
  ASSERT_EQ(again.logs().size(), 2u);
  const spi_nor::LogInfo l0 = again.logs()[0], l1 = again.logs()[1];
  EXPECT_EQ(l0.index, 0u);
  EXPECT_EQ(l1.index, 1u);
  EXPECT_EQ(l0.address, 0u);
  EXPECT_EQ(l1.address % spi_nor::kPageBytes, 0u);
  EXPECT_FALSE(l0.recovered);
  EXPECT_EQ(read_log(again, l0), tee.bytes);
  EXPECT_EQ(read_log(again, l1), tee2.bytes);
  EXPECT_EQ(again.end(), *spi_nor::find_end(flash));
}

TEST(LogStore, APowerCutMidPageLeavesTheLogReadableUpToItsLastCompletePage) {
  test::NorChipModel chip(kW25q);
  spi_nor::SpiNor flash(chip);
  ASSERT_TRUE(flash.probe());
  spi_nor::LogStore store(flash);
  ASSERT_TRUE(store.mount());
  TeeSink tee(store);
  FlightOnFlash a;
  a.start(store, tee);
  chip.cut_after_programs = chip.programs + 60;   // the 60th page from here is cut after 100 bytes
  chip.cut_bytes = 100;
  for (int i = 0; i < 3000 && !chip.bus_dead; ++i) a.tick(store);
  ASSERT_TRUE(chip.bus_dead);

  chip.power_cycle();   // power back: a new boot
  spi_nor::SpiNor flash2(chip);
  ASSERT_TRUE(flash2.probe());
  spi_nor::LogStore boot(flash2);
  ASSERT_TRUE(boot.mount());
  ASSERT_EQ(boot.logs().size(), 1u);
  const spi_nor::LogInfo log = boot.logs()[0];
  EXPECT_TRUE(log.recovered);
  EXPECT_EQ(log.bytes % spi_nor::kPageBytes, 0u);
  const std::vector<uint8_t> got = read_log(boot, log);
  ASSERT_LE(got.size(), tee.bytes.size());
  // Everything up to the last complete page: a prefix of what the logger wrote, at most the
  // staged pages and the torn one short of it.
  EXPECT_TRUE(std::equal(got.begin(), got.end(), tee.bytes.begin()));
  EXPECT_LE(tee.bytes.size() - got.size(), (spi_nor::kStagePages + 1) * spi_nor::kPageBytes);
  EXPECT_GE(got.size(), 59 * spi_nor::kPageBytes);
  // A ULog reader's view: the file header, then whole messages up to the cut.
  EXPECT_EQ(0, std::memcmp(got.data(), ulog::kFileMagic.data(), ulog::kFileMagic.size()));
  // The next log starts after the torn page, and a third boot lists both unchanged.
  TeeSink tee2(boot);
  FlightOnFlash b;
  b.fly(boot, tee2, 100);
  b.finish(boot);
  EXPECT_EQ(chip.programmed_over_zero, 0);
  spi_nor::LogStore third(flash2);
  ASSERT_TRUE(third.mount());
  ASSERT_EQ(third.logs().size(), 2u);
  EXPECT_TRUE(third.logs()[0].recovered);
  EXPECT_EQ(third.logs()[0].bytes, log.bytes);
  EXPECT_EQ(read_log(third, third.logs()[1]), tee2.bytes);
}

TEST(LogStore, AFullChipStopsLoggingWhileTheFlightGoesOn) {
  test::NorChipModel chip(kM25p);
  spi_nor::SpiNor flash(chip);
  ASSERT_TRUE(flash.probe());
  // Fill all but the last 16 KiB with one closed log (a mount then lists it).
  spi_nor::LogStore store(flash);
  ASSERT_TRUE(store.mount());
  ASSERT_TRUE(store.begin());
  std::vector<uint8_t> filler(flash.capacity() - 16384 - 2 * spi_nor::kPageBytes, 0x42);
  ASSERT_TRUE(store.write(filler));
  ASSERT_TRUE(store.close());
  TeeSink tee(store);
  FlightOnFlash f;
  f.fly(store, tee, 3000);
  EXPECT_EQ(f.logger.state(), ulog::State::kStopped);
  EXPECT_EQ(f.logger.stats().stop_reason, ulog::Error::kSinkFull);
  EXPECT_EQ(store.last_error(), Error::kOutOfRange);
  // The chip stays readable: the boot after lists both logs, the second cut where it filled up.
  spi_nor::LogStore boot(flash);
  ASSERT_TRUE(boot.mount());
  ASSERT_EQ(boot.logs().size(), 2u);
  EXPECT_EQ(boot.logs()[0].bytes, filler.size());
  EXPECT_TRUE(boot.logs()[1].recovered);
  const std::vector<uint8_t> got = read_log(boot, boot.logs()[1]);
  EXPECT_TRUE(std::equal(got.begin(), got.end(), tee.bytes.begin()));
  EXPECT_GT(got.size(), 8192u);
  EXPECT_EQ(boot.begin().error(), Error::kOutOfRange);   // no room for another log's header
}

TEST(LogStore, AChipStuckBusyMidFlightStopsLoggingWithAnIoErrorWithinItsTimeout) {
  test::NorChipModel chip(kW25q);
  spi_nor::SpiNor flash(chip);
  ASSERT_TRUE(flash.probe());
  spi_nor::LogStore store(flash);
  ASSERT_TRUE(store.mount());
  TeeSink tee(store);
  FlightOnFlash f;
  f.fly(store, tee, 100);
  chip.stuck_busy = true;   // the next program or erase never completes
  const int reads_before = chip.status_reads;
  int ticks = 0;
  for (; ticks < 3000 && f.logger.state() == ulog::State::kRunning; ++ticks) f.tick(store);
  EXPECT_EQ(f.logger.stats().stop_reason, ulog::Error::kSinkIo);
  EXPECT_EQ(store.last_error(), Error::kTimeout);
  EXPECT_LE(static_cast<uint64_t>(ticks), spi_nor::kSectorEraseTimeoutUs / 1000 + 10);
  EXPECT_LE(chip.status_reads - reads_before, ticks + 1);   // one status read a slot, no spinning
}

TEST(LogStore, ForeignDataIsNamedAndEraseAllClearsIt) {
  test::NorChipModel chip(kW25q);
  spi_nor::SpiNor flash(chip);
  ASSERT_TRUE(flash.probe());
  std::fill(chip.mem.begin(), chip.mem.begin() + 10000, uint8_t{0x11});   // another firmware's blackbox
  spi_nor::LogStore store(flash);
  EXPECT_EQ(store.mount().error(), Error::kForeignData);
  EXPECT_FALSE(store.begin());
  ASSERT_TRUE(store.erase_all(nullptr));
  EXPECT_EQ(chip.mem[9999], 0xFF);
  EXPECT_EQ(store.log_total(), 0u);
  ASSERT_TRUE(store.begin());
  EXPECT_EQ(store.logs()[0].index, 0u);
}

}  // namespace

// The MatekF405 image's flight log on its flash path, on the host: boards/matekf405/flight_log.cpp
// (the image's own code) over spi_nor::LogStore over the W25Q128 chip model, fed by a
// FlightCore on the host board's fakes (tests/unit/flight/rig.hpp). The `log` verbs as the
// console sees them: list names the backend and the logs, stream sends a log that matches the
// chip byte for byte and parses as ULog to its last byte, erase clears the chip.
#include <gtest/gtest.h>

#include <regex>
#include <string>
#include <vector>

#include "boards/matekf405/flight_log.hpp"
#include "drivers/spi_nor/spi_nor.hpp"
#include "firmware/ulog/ulog.hpp"
#include "tests/unit/flight/rig.hpp"
#include "tests/unit/spi_nor/nor_chip_model.hpp"

namespace {

using namespace canopy;
using boards::matekf405::FlightLog;

struct Streamed {
  std::vector<uint8_t> bytes;
  std::size_t declared = 0;
  uint32_t crc = 0;
  bool ended = false;
};

Streamed parse_stream(const std::string& text) {
  Streamed s;
  std::smatch m;
  if (std::regex_search(text, m, std::regex("ULOGSTREAM ([0-9a-f]+) ([0-9a-f]{8})"))) {
    s.declared = std::stoul(m[1], nullptr, 16);
    s.crc = static_cast<uint32_t>(std::stoul(m[2], nullptr, 16));
  }
  const std::regex line("ULOGHEX ([0-9a-f]+)");
  for (auto it = std::sregex_iterator(text.begin(), text.end(), line); it != std::sregex_iterator(); ++it) {
    const std::string hex = (*it)[1];
    for (std::size_t i = 0; i + 1 < hex.size(); i += 2) s.bytes.push_back(static_cast<uint8_t>(std::stoul(hex.substr(i, 2), nullptr, 16)));
  }
  s.ended = text.find("ULOGEND") != std::string::npos;
  return s;
}

// ULog's framing from the header on: every message of a known kind. Returns where the last
// whole message ends (b.size() for a complete file), 0 when the bytes are not ULog.
std::size_t ulog_whole_messages(const std::vector<uint8_t>& b, int* data_messages) {
  if (b.size() < ulog::kFileHeaderBytes || !std::equal(ulog::kFileMagic.begin(), ulog::kFileMagic.end(), b.begin()))
    return 0;
  std::size_t at = ulog::kFileHeaderBytes;
  *data_messages = 0;
  while (at + ulog::kMsgHeaderBytes <= b.size()) {
    const std::size_t n = b[at] | (b[at + 1] << 8);
    const char type = static_cast<char>(b[at + 2]);
    if (std::string("BFIPADLSO").find(type) == std::string::npos) return 0;
    if (at + ulog::kMsgHeaderBytes + n > b.size()) break;   // cut short
    if (type == 'D') ++*data_messages;
    at += ulog::kMsgHeaderBytes + n;
  }
  return at;
}
bool ulog_frames_to_the_end(const std::vector<uint8_t>& b, int* data_messages) {
  return ulog_whole_messages(b, data_messages) == b.size();
}

struct F405Log {
  test::NorChipModel chip{spi_nor::kChips[0]};
  spi_nor::SpiNor nor{chip};
  spi_nor::LogStore store{nor};
  flight::test::Rig rig;
  std::vector<uint8_t> memory = std::vector<uint8_t>(FlightLog::kMemoryBytes);
  std::unique_ptr<FlightLog> log;

  void boot() {
    chip.now = [this] { return rig.clock.now_us(); };   // the datasheet's typical busy times
    ASSERT_TRUE(nor.probe());
    ASSERT_TRUE(store.mount());
    log = std::make_unique<FlightLog>(*rig.core, nullptr, &store, nullptr);
    ASSERT_TRUE(rig.core->add_task(log->task()));
    ASSERT_TRUE(rig.init());
    ASSERT_TRUE(log->start(rig.clock.now_us(), memory));
  }
  void run_ms(uint32_t ms) {
    for (uint32_t i = 0; i < ms; ++i) {
      rig.step();
      log->tick(rig.clock.now_us());
    }
  }
};

TEST(F405FlightLog, ListStreamAndEraseOnTheFlashChip) {
  F405Log f;
  f.boot();
  EXPECT_EQ(f.log->task().rate_hz, FlightLog::kFlashDrainHz);
  f.run_ms(2000);
  const std::string list = f.rig.cli("log list");
  EXPECT_NE(list.find("log backend: W25Q128FV SPI NOR flash (JEDEC ef4018, 16384 KiB), 1 logs"), std::string::npos) << list;
  EXPECT_NE(list.find("log 0: "), std::string::npos) << list;
  EXPECT_NE(list.find("logging, "), std::string::npos) << list;
  EXPECT_EQ(f.log->logger().stats().dropped_messages, 0u) << "dropouts " << f.log->logger().stats().dropouts << " peak " << f.log->logger().stats().ring_peak << " bytes " << f.log->logger().stats().bytes_written << " programs " << f.chip.programs << " erases " << f.chip.erases << " status " << f.chip.status_reads << " msgs " << f.log->logger().stats().messages;
  EXPECT_GT(f.log->logger().stats().bytes_written, 40'000u);   // 2 s at the default profile

  const Streamed s = parse_stream(f.rig.cli("log stream"));
  ASSERT_TRUE(s.ended);
  ASSERT_EQ(s.bytes.size(), s.declared);
  EXPECT_EQ(s.crc, boards::matekf405::crc32(s.bytes));
  const std::vector<uint8_t> on_chip(f.chip.mem.begin() + spi_nor::kPageBytes,
                                     f.chip.mem.begin() + spi_nor::kPageBytes + static_cast<long>(s.bytes.size()));
  EXPECT_EQ(s.bytes, on_chip);
  int data = 0;
  EXPECT_TRUE(ulog_frames_to_the_end(s.bytes, &data));
  EXPECT_GT(data, 1000);
  EXPECT_EQ(f.chip.programmed_over_zero, 0);
  EXPECT_EQ(f.chip.ignored_while_busy, 0);

  // Streaming closed log 0 and started log 1; `log stream 0` sends the same bytes again.
  f.run_ms(300);
  const std::string after = f.rig.cli("log list");
  EXPECT_NE(after.find("2 logs"), std::string::npos) << after;
  EXPECT_NE(after.find("closed"), std::string::npos) << after;
  EXPECT_NE(after.find("log 1: "), std::string::npos) << after;
  EXPECT_EQ(parse_stream(f.rig.cli("log stream 0")).bytes, s.bytes);
  EXPECT_NE(f.rig.cli("log stream 7").find("no log 7"), std::string::npos);
  EXPECT_NE(f.rig.cli("log stream x1").find("not a log number"), std::string::npos);

  // A reboot lists the same logs.
  spi_nor::LogStore again(f.nor);
  ASSERT_TRUE(again.mount());
  EXPECT_EQ(again.log_total(), 3u);   // 0, 1 (closed by the second stream) and 2, open
  EXPECT_TRUE(again.logs()[2].recovered);   // (the store still has it open: to a reboot, a cut log)

  EXPECT_NE(f.rig.cli("log erase").find("log erased, a new log started"), std::string::npos);
  const std::string erased = f.rig.cli("log list");
  EXPECT_NE(erased.find("1 logs"), std::string::npos) << erased;
  EXPECT_EQ(f.store.logs()[0].index, 0u);
}

// At the datasheet's maximum times (page program 3 ms, 4 KiB erase 400 ms) the chip cannot keep
// up: the ring overflows, whole messages are dropped and counted, logging goes on, the rate
// loop never waits (its tick count is the clock's).
TEST(F405FlightLog, ASlowChipDropsWholeMessagesAndNeverStallsTheLoop) {
  F405Log f;
  f.chip.program_us = 3'000;
  f.chip.erase_us = 400'000;
  f.boot();
  f.run_ms(3000);
  const ulog::Stats& st = f.log->logger().stats();
  EXPECT_GT(st.dropped_messages, 0u);
  EXPECT_GT(st.dropouts, 0u);
  EXPECT_EQ(f.log->logger().state(), ulog::State::kRunning);
  EXPECT_EQ(f.chip.ignored_while_busy, 0);
  EXPECT_NE(f.rig.cli("log list").find("dropped"), std::string::npos);
  const Streamed s = parse_stream(f.rig.cli("log stream"));
  int data = 0;
  EXPECT_TRUE(ulog_frames_to_the_end(s.bytes, &data));   // drops are whole messages
}

// A power cut mid-flight, part way through a page program: the next boot lists the log as
// recovered, and `log stream 0` sends it as ULog whole up to its last complete page.
TEST(F405FlightLog, APowerCutMidPageIsRecoveredAtTheNextBoot) {
  F405Log a;
  a.boot();
  a.run_ms(500);
  a.chip.cut_after_programs = a.chip.programs + 40;
  a.chip.cut_bytes = 77;
  for (int i = 0; i < 2000 && !a.chip.bus_dead; ++i) a.run_ms(1);
  ASSERT_TRUE(a.chip.bus_dead);
  const std::vector<uint8_t> before_cut(a.chip.mem.begin(), a.chip.mem.begin() + 0x40000);

  F405Log b;   // a new boot on the same chip
  std::copy(before_cut.begin(), before_cut.end(), b.chip.mem.begin());
  b.boot();
  const std::string list = b.rig.cli("log list");
  EXPECT_NE(list.find("log 0: "), std::string::npos) << list;
  EXPECT_NE(list.find("recovered after a power cut"), std::string::npos) << list;
  EXPECT_NE(list.find("log 1: "), std::string::npos) << list;   // this boot's log
  b.run_ms(100);
  const Streamed s = parse_stream(b.rig.cli("log stream 0"));
  ASSERT_TRUE(s.ended);
  ASSERT_EQ(s.bytes.size(), s.declared);
  EXPECT_EQ(s.bytes.size() % spi_nor::kPageBytes, 0u);
  EXPECT_GT(s.bytes.size(), 20'000u);   // the definitions and ~0.5 s of flight
  int data = 0;
  const std::size_t whole = ulog_whole_messages(s.bytes, &data);
  EXPECT_GT(whole, 0u);
  EXPECT_LT(s.bytes.size() - whole, ulog::kMaxMessageBytes);   // only the last message is cut
  EXPECT_GT(data, 500);
  EXPECT_TRUE(std::equal(s.bytes.begin(), s.bytes.end(), before_cut.begin() + spi_nor::kPageBytes));
}

TEST(F405FlightLog, ArmedRefusesEraseAndStream) {
  F405Log f;
  f.boot();
  f.rig.settle_and_arm(vehicle::Mode::kAltitudeHold);
  f.run_ms(100);
  ASSERT_TRUE(f.rig.core->telemetry().vehicle.armed());
  EXPECT_NE(f.rig.cli("log erase").find("refused while armed"), std::string::npos);
  EXPECT_NE(f.rig.cli("log stream").find("refused while armed"), std::string::npos);
  EXPECT_TRUE(f.store.is_open());
}

}  // namespace

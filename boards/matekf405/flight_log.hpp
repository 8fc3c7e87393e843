// flight_log (MatekF405): the flight core's ULog log in the image. Owns the logger fed from the
// core's topics (ulog::HubSources, default profile) with the vehicle's state changes as logged
// strings (flight::StatusTexts), its storage backend and the CLI verbs
//   log list          the backend, then each log: bytes, state, stop reason, dropouts
//   log erase         erase every log and start a new one (refused while armed)
//   log stream [N]    log N's raw .ulg bytes (default: the newest; on flash the log being
//                     written is closed first and a new one started after), framed for a host
//                     tool: "ULOGSTREAM <bytes, hex> <crc32, hex>" then "ULOGHEX <up to 32
//                     bytes as hex>" lines, then "ULOGEND"; CRC-32 is IEEE 802.3 (zlib's crc32)
// Backends: the board's SPI NOR flash chip (spi_nor::LogStore, mounted by the board: logs
// kept across boots), or, when no chip answered (QEMU's netduinoplus2 models none), one log in
// RAM (kRamStoreBytes) that lives until the next boot.
// Contract: construct with the backend, add task() to the core before FlightCore::init() (the
// writer: a `log` slot, low priority: on flash at kFlashDrainHz, one page program or erase
// started per run at most, never a wait for the chip); start() once after init(); tick() after
// each run_once() (the main loop's context, like the scheduler's tasks). Full storage or a
// failing chip stops logging with a named reason; flying goes on.
// No heap, bounded loops, fixed buffers.
#pragma once

#include <cstddef>
#include <cstdint>
#include <span>

#include "drivers/spi_nor/spi_nor.hpp"
#include "firmware/flight/flight.hpp"
#include "firmware/ulog/ulog.hpp"

namespace canopy::boards::matekf405 {

// A ulog::Sink into caller storage: takes a write whole or refuses it (kSinkFull).
class RamLogSink final : public ulog::Sink {
 public:
  explicit RamLogSink(std::span<uint8_t> storage) : buf_(storage) {}
  Status<ulog::Error> write(std::span<const uint8_t> bytes) override;
  std::span<const uint8_t> bytes() const { return buf_.first(used_); }
  void clear() { used_ = 0; }

 private:
  std::span<uint8_t> buf_;
  std::size_t used_ = 0;
};

// CRC-32 (IEEE 802.3, reflected, as zlib's crc32()) of `bytes`, continuing from `crc`.
uint32_t crc32(std::span<const uint8_t> bytes, uint32_t crc = 0);

class FlightLog {
 public:
  // The logger's memory (in CCM, ccm.hpp): on flash all of it is the ring (~0.2 s at the
  // default profile: it rides out a 4 KiB erase, 45 ms typical); in RAM a ring, then the store.
  static constexpr std::size_t kMemoryBytes = 8192;
  static constexpr std::size_t kRamRingBytes = 2048;
  static constexpr std::size_t kRamStoreBytes = kMemoryBytes - kRamRingBytes;
  static constexpr uint32_t kRamDrainHz = 50;         // the writer's slot rate, RAM backend
  static constexpr uint32_t kFlashDrainHz = 1000;     // flash: a page (0.7 ms typical) per run
  static constexpr uint32_t kDrainBudgetUs = 500;     // one run: a copy, or a page's SPI transfer
  static constexpr std::size_t kStreamLineBytes = 32;

  // `flash`: a mounted store, or null for the RAM backend (`no_flash` says why, for `log list`).
  // `kick` (may be null) is called once per streamed line and per erased unit: streaming and
  // erasing take seconds, longer than the watchdog's timeout.
  FlightLog(flight::FlightCore& core, void (*kick)(), spi_nor::LogStore* flash, const char* no_flash)
      : core_(core), kick_(kick), flash_(flash), no_flash_(no_flash), ram_({}) {}
  // Configures the logger with `memory` (kMemoryBytes, 8-byte aligned), starts the first log
  // and registers the `log` command.
  Status<ulog::Error> start(uint64_t now_us, std::span<uint8_t> memory);
  void tick(uint64_t now_us);
  // The writer's scheduler slot ("log"): ring -> backend, off the gyro chain.
  scheduler::TaskDef task();
  const ulog::Logger& logger() const { return logger_; }
  bool on_flash() const { return flash_ != nullptr; }

 private:
  static void command(void* ctx, console::Args args, console::Output& out);
  Status<ulog::Error> restart(uint64_t now_us);
  void stop(uint64_t now_us);
  void list(console::Output& out);
  void stream(console::Output& out, std::span<const uint8_t> bytes);
  void stream_flash(console::Output& out, const spi_nor::LogInfo& log);
  static void on_status_text(void* ctx, bool warning, const char* text);
  void drain(const scheduler::TaskTick& tick);

  flight::FlightCore& core_;
  void (*kick_)();
  spi_nor::LogStore* flash_;
  const char* no_flash_;
  ulog::Logger logger_;
  ulog::HubSources<topics::Hub, 64> sources_;
  RamLogSink ram_;
  bool started_ = false;
  flight::StatusTexts status_texts_;
  uint64_t text_time_us_ = 0;
};

}  // namespace canopy::boards::matekf405

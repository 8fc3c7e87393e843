// flight_log (MatekF405): the flight core's ULog log in the image. Owns a RAM log store (one
// flight's bytes in memory the board hands it: QEMU's netduinoplus2 models no flash chip, and
// the W25Q128 sink of drivers/spi_nor is not wired on this board yet), the logger fed from the
// core's topics (ulog::HubSources, default profile) with the vehicle's state changes as logged
// strings (flight::StatusTexts), and the CLI verbs
//   log list     the log in RAM: bytes, state, stop reason, dropouts
//   log erase    forget it and start a new log
//   log stream   the raw .ulg bytes, framed for a host tool:
//                "ULOGSTREAM <bytes, hex> <crc32, hex>" then "ULOGHEX <up to 32 bytes as hex>"
//                lines, then "ULOGEND"; CRC-32 is IEEE 802.3 (zlib's crc32) over the bytes
// Contract: add task() to the core before FlightCore::init() (the writer: a `log` slot at
// kDrainHz, low priority, idle until started); start() once after init(); tick() after each
// run_once() (the main loop's context, like the scheduler's tasks). A full store stops logging ("log storage full"); flying goes on.
// No heap, bounded loops, fixed buffers.
#pragma once

#include <cstddef>
#include <cstdint>
#include <span>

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
  static constexpr std::size_t kRingBytes = 4096;     // ~0.1 s at the default profile
  static constexpr std::size_t kStoreBytes = 8192;    // the RAM log store
  // Where the ring and the store live: not in the image's linked SRAM, which the network arena
  // and the camera link fill (128 KB). QEMU's STM32F405 model maps 192 KB of SRAM from
  // 0x20000000 (the chip's 128 KB SRAM plus its 64 KB CCM, as one block); the emulator's extra
  // 64 KB above the chip's SRAM hold them there. On hardware that address does not exist: the
  // log needs the W25Q128 sink (not wired yet), so the board refuses to start it by name.
  static constexpr uintptr_t kEmulatorMemoryBase = 0x20020000;
  static constexpr std::size_t kMemoryBytes = kRingBytes + kStoreBytes;
  static constexpr uint32_t kDrainHz = 50;            // the writer's slot rate
  static constexpr uint32_t kDrainBudgetUs = 500;     // one slot's copy to the store
  static constexpr std::size_t kStreamLineBytes = 32;

  // `kick` (may be null) is called once per streamed line: streaming takes seconds at 115200
  // baud, longer than the watchdog's timeout.
  FlightLog(flight::FlightCore& core, void (*kick)()) : core_(core), kick_(kick), sink_({}) {}
  // Configures the logger with `memory` (kMemoryBytes, 8-byte aligned: the ring, then the
  // store), starts the first log and registers the `log` command.
  Status<ulog::Error> start(uint64_t now_us, std::span<uint8_t> memory);
  void tick(uint64_t now_us);
  // The writer's scheduler slot ("log"): ring -> store, off the gyro chain.
  scheduler::TaskDef task();
  const ulog::Logger& logger() const { return logger_; }

 private:
  static void command(void* ctx, console::Args args, console::Output& out);
  Status<ulog::Error> restart(uint64_t now_us);
  void stream(console::Output& out);
  static void on_status_text(void* ctx, bool warning, const char* text);
  void drain(const scheduler::TaskTick& tick);

  flight::FlightCore& core_;
  void (*kick_)();
  ulog::Logger logger_;
  ulog::HubSources<topics::Hub, 64> sources_;
  RamLogSink sink_;
  bool started_ = false;
  flight::StatusTexts status_texts_;
  uint64_t text_time_us_ = 0;
};

}  // namespace canopy::boards::matekf405

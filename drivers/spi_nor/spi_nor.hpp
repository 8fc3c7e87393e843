// spi_nor: a JEDEC SPI NOR flash chip over spi::Device (read, page program, sector/chip erase,
// busy polling), and FlashLogSink, a ulog::Sink that appends flight logs to the chip.
// Modelled chip: the Winbond W25Q128FV (16 MiB) that MatekF405-CTR/AIO boards carry on SPI3
// (pins in boards/matekf405/board.hpp); the 2 MiB Micron M25P16 of older F4 boards is
// accepted too (same commands, 64 KiB erase only).
// SpiNor's blocking calls wait a bounded number of status polls, so a dead or stuck chip gives
// an error, never a hang; start_program()/start_erase()/busy() let a caller (LogStore) do the
// same work without waiting. LogStore keeps flight logs on the chip (layout below) and is the
// ulog::Sink of the MatekF405 image. No heap (fixed page buffers), no exceptions; not for
// interrupts.
#pragma once

#include <array>
#include <cstddef>
#include <cstdint>
#include <span>

#include "drivers/spi/spi.hpp"
#include "firmware/base/base.hpp"
#include "firmware/ulog/ulog.hpp"

namespace canopy::spi_nor {

// Commands common to W25Qxx and M25Pxx.
namespace cmd {
inline constexpr uint8_t kWriteEnable = 0x06;
inline constexpr uint8_t kReadStatus = 0x05;
inline constexpr uint8_t kRead = 0x03;
inline constexpr uint8_t kPageProgram = 0x02;
inline constexpr uint8_t kSectorErase4k = 0x20;   // W25Q only
inline constexpr uint8_t kBlockErase64k = 0xD8;
inline constexpr uint8_t kChipErase = 0xC7;
inline constexpr uint8_t kJedecId = 0x9F;
}  // namespace cmd
inline constexpr uint8_t kStatusBusy = 1u << 0;
inline constexpr uint8_t kStatusWriteEnabled = 1u << 1;
inline constexpr std::size_t kPageBytes = 256;
inline constexpr std::size_t kAddressBytes = 3;
inline constexpr std::size_t kCommandBytes = 1 + kAddressBytes;
inline constexpr uint8_t kErased = 0xFF;
inline constexpr uint32_t kSpiClockHz = 21'000'000;   // APB2 84 MHz / 4 (W25Q reads at 50 MHz with 0x03)

// Status polls allowed per operation, from the datasheets' maximum times at one poll per
// ~1 µs (5 bytes at 21 MHz plus loop): page program 3 ms, 4 KiB erase 400 ms, 64 KiB erase
// 2 s, chip erase 200 s (W25Q128FV).
inline constexpr uint32_t kPollsPageProgram = 3'000 * 2;
inline constexpr uint32_t kPollsSectorErase = 400'000 * 2;
inline constexpr uint32_t kPollsBlockErase = 2'000'000 * 2;
inline constexpr uint32_t kPollsChipErase = 200'000'000u * 2;

struct ChipInfo {
  const char* name;
  uint8_t manufacturer;
  uint16_t device;          // memory type << 8 | capacity code
  uint32_t capacity_bytes;
  uint32_t erase_bytes;     // smallest erase unit
  uint8_t erase_command;
};
inline constexpr ChipInfo kChips[] = {
    {"W25Q128FV", 0xEF, 0x4018, 16u << 20, 4096, cmd::kSectorErase4k},
    {"M25P16", 0x20, 0x2015, 2u << 20, 65536, cmd::kBlockErase64k},
};

enum class Error : uint8_t { kNone, kBus, kUnknownChip, kTimeout, kOutOfRange, kNotProbed, kForeignData };
const char* to_string(Error e);

class SpiNor {
 public:
  explicit SpiNor(spi::Device& dev) : dev_(dev) {}
  // Reads the JEDEC ID and picks the chip from kChips; kUnknownChip names an unsupported one
  // (jedec_id() keeps what was read).
  Status<Error> probe();
  const ChipInfo* chip() const { return chip_; }
  uint32_t jedec_id() const { return jedec_id_; }
  uint32_t capacity() const { return chip_ != nullptr ? chip_->capacity_bytes : 0; }

  Status<Error> read(uint32_t addr, std::span<uint8_t> out);
  // Programs data (1..kPageBytes bytes, not crossing a page boundary) and waits for it.
  // NOR programming only clears bits: the target bytes must be erased.
  Status<Error> program(uint32_t addr, std::span<const uint8_t> data);
  // Erases the erase unit containing addr / the whole chip, and waits for it.
  Status<Error> erase(uint32_t addr);
  Status<Error> erase_chip();
  // The same without waiting for the chip: the caller checks busy() first (a busy chip
  // ignores commands) and polls it afterwards.
  Status<Error> start_program(uint32_t addr, std::span<const uint8_t> data);
  Status<Error> start_erase(uint32_t addr);
  Expected<bool, Error> busy();   // one status read
  Status<Error> wait_ready(uint32_t max_polls);   // at most max_polls status reads

 private:
  Status<Error> command(uint8_t op, uint32_t addr, bool with_address);
  Status<Error> write_enable();

  spi::Device& dev_;
  const ChipInfo* chip_ = nullptr;
  uint32_t jedec_id_ = 0;
  uint8_t tx_[kCommandBytes + kPageBytes]{};
  uint8_t rx_[kCommandBytes + kPageBytes]{};
};

// The address of the first byte after the written area (flash is written from address 0 up,
// so the written area is a prefix): a binary search for the first erased page (every byte of
// a probed page read). A page boundary.
Expected<uint32_t, Error> find_end(SpiNor& flash);

// ---- LogStore: flight logs on the chip -----------------------------------------------------
// Layout: logs back to back from address 0, each starting on a page boundary with a header
// page (LogHeader; its length and page count stay erased, 0xFFFFFFFF, while the log is open
// and are programmed when it closes), then the log's bytes in whole pages. The written area
// is a prefix of the chip; everything after it is erased.
// Writing: write() stages bytes; poll() (one call per writer slot, never waits) either erases
// the next erase unit ahead of the write pointer or programs one staged page. Only whole pages
// are programmed while a log is open, so a power cut loses at most the staged bytes and the
// page being programmed. An interrupted log (header still open) is closed by the next mount():
// its length is the pages it has on the chip less the last one, which the cut may have left
// half programmed ("recovered"); the next log starts after that page.
// Limits: a data page of 256 bytes all 0xFF would read as the end of the written area (ULog
// never writes one: every message starts with a size below 0xFFFF); kMaxLogs are listed.
inline constexpr std::array<uint8_t, 8> kLogMagic = {'C', 'N', 'P', 'Y', 'L', 'O', 'G', '1'};
inline constexpr uint32_t kOpenWord = 0xFFFFFFFFu;
struct LogHeader {
  uint8_t magic[8];
  uint32_t index;         // 0, 1, 2... across the chip's logs since its last `erase_all`
  uint32_t bytes;         // the log's length; kOpenWord while open
  uint32_t pages;         // data pages it occupies (a recovered log: one more than its bytes)
  uint32_t recovered;     // 0: closed by mount() after a power cut; kOpenWord: closed normally
};
inline constexpr std::size_t kMaxLogs = 32;
inline constexpr std::size_t kStagePages = 2;             // write() room between two polls
// Slack on the datasheet maxima before poll() calls the chip stuck (kTimeout).
inline constexpr uint64_t kProgramTimeoutUs = 2 * 3'000;             // page program: 3 ms max
inline constexpr uint64_t kSectorEraseTimeoutUs = 2 * 400'000;       // 4 KiB erase: 400 ms max
inline constexpr uint64_t kBlockEraseTimeoutUs = 2 * 2'000'000;      // 64 KiB erase: 2 s max

struct LogInfo {
  uint32_t index = 0;
  uint32_t address = 0;   // of the header page; the bytes follow at address + kPageBytes
  uint32_t bytes = 0;
  bool open = false;      // the log being written now
  bool recovered = false;
};

class LogStore final : public ulog::Sink {
 public:
  explicit LogStore(SpiNor& flash) : flash_(flash) {}
  // Reads the chip's logs (bounded: one header read per log), closes an interrupted one and
  // finds where the next starts. Blocking (seconds at most on a full chip: `kick` is called
  // between steps); before logging. kForeignData: the chip holds something else than logs.
  Status<Error> mount(void (*kick)() = nullptr);
  // Starts a new log at end() (after a successful mount()): erases its first erase unit when needed and programs its
  // header. Writes stay synchronous (every staged page programmed at once) until
  // set_streaming(true): the logger writes its definitions this way at start().
  Status<Error> begin();
  void set_streaming(bool on) { streaming_ = on; }
  Status<ulog::Error> write(std::span<const uint8_t> bytes) override;   // all or nothing
  // What write() takes now without waiting for the chip (streaming mode).
  std::size_t room() const { return kStagePages * kPageBytes - fill_; }
  // One step of chip work (streaming): nothing while the chip is busy; else erase the unit
  // ahead of the write pointer when it is not erased yet, else program one staged page.
  // A chip busy past kProgramTimeoutUs / kEraseTimeoutUs, or a bus error, closes the store:
  // the next write() fails (kSinkIo) so the logger stops with a reason.
  Status<Error> poll(uint64_t now_us);
  // Programs what is staged (the last page partly) and the header's length. Blocking, bounded.
  Status<Error> close();
  // Erases every erase unit logs used (blocking: tens of ms per 4 KiB; `kick` between units),
  // then mounts the empty chip.
  Status<Error> erase_all(void (*kick)());
  Status<Error> read(uint32_t addr, std::span<uint8_t> out) { return flash_.read(addr, out); }

  std::span<const LogInfo> logs() const { return {logs_, log_count_}; }
  uint32_t log_total() const { return log_total_; }     // may exceed kMaxLogs
  uint32_t end() const { return end_; }                 // where the next log's header goes
  bool is_open() const { return open_; }
  uint32_t open_bytes() const { return open_ ? written_ + static_cast<uint32_t>(fill_) : 0; }
  uint32_t erases() const { return erases_; }           // erase units erased ahead (wear)
  Error last_error() const { return error_; }
  const SpiNor& flash() const { return flash_; }

 private:
  enum class Op : uint8_t { kNone, kProgram, kErase };
  Status<Error> program_page_now();
  Status<Error> settle();   // waits (bounded) for what poll() started
  Status<Error> ensure_erased_now(uint32_t addr);
  Status<Error> fail(Error e);
  uint32_t data_addr() const { return header_addr_ + static_cast<uint32_t>(kPageBytes) + written_; }

  SpiNor& flash_;
  LogInfo logs_[kMaxLogs]{};
  std::size_t log_count_ = 0;
  uint32_t log_total_ = 0;
  uint32_t end_ = 0;
  uint32_t erased_to_ = 0;    // [data_addr(), erased_to_) is known erased
  uint32_t header_addr_ = 0;  // the open log's header
  uint32_t written_ = 0;      // bytes of the open log programmed
  uint32_t next_index_ = 0;
  uint8_t stage_[kStagePages * kPageBytes]{};
  std::size_t fill_ = 0;
  bool mounted_ = false;
  bool open_ = false;
  bool streaming_ = false;
  Op busy_op_ = Op::kNone;
  uint64_t busy_since_us_ = 0;
  uint32_t erases_ = 0;
  Error error_ = Error::kNone;
};

}  // namespace canopy::spi_nor

// spi_nor: a JEDEC SPI NOR flash chip over spi::Device (read, page program, sector/chip erase,
// busy polling), and FlashLogSink, a ulog::Sink that appends flight logs to the chip.
// Modelled chip: the Winbond W25Q128FV (16 MiB) that MatekF405-CTR/AIO boards carry on SPI3
// (SCK PB3, MISO PB4, MOSI PB5, CS PC0: Betaflight's MATEKF405 target); the 2 MiB Micron
// M25P16 of older F4 boards is accepted too (same commands, 64 KiB erase only).
// Every wait is a bounded number of status polls, so a dead or stuck chip gives an error, never
// a hang. Erasing takes up to seconds (chip erase: minutes), so erase before flight, never
// from the logger. No heap (fixed page buffers), no exceptions; not for interrupts.
#pragma once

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

enum class Error : uint8_t { kNone, kBus, kUnknownChip, kTimeout, kOutOfRange, kNotProbed };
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

 private:
  Status<Error> command(uint8_t op, uint32_t addr, bool with_address);
  Status<Error> wait_ready(uint32_t max_polls);
  Status<Error> write_enable();

  spi::Device& dev_;
  const ChipInfo* chip_ = nullptr;
  uint32_t jedec_id_ = 0;
  uint8_t tx_[kCommandBytes + kPageBytes]{};
  uint8_t rx_[kCommandBytes + kPageBytes]{};
};

// The address of the first byte after the written area (flash is written from address 0 up,
// so the written area is a prefix): a binary search for the first erased page, checking each
// probed page's first kProbeBytes bytes. Rounds up to a page boundary.
inline constexpr std::size_t kProbeBytes = 16;
Expected<uint32_t, Error> find_end(SpiNor& flash);

// Appends bytes to the flash from a page-aligned start address (find_end() after a previous
// log): buffers one page, programs full pages, programs the partial page on flush() (NOR lets
// the rest of that page be programmed later). The end of the chip is Error::kSinkFull; a
// bus error or timeout is kSinkIo.
class FlashLogSink final : public ulog::Sink {
 public:
  explicit FlashLogSink(SpiNor& flash) : flash_(flash) {}
  Status<ulog::Error> open(uint32_t start_addr);
  Status<ulog::Error> write(std::span<const uint8_t> bytes) override;
  Status<ulog::Error> flush() override;
  uint32_t position() const { return page_addr_ + static_cast<uint32_t>(fill_); }   // next byte's address
  Error last_flash_error() const { return last_error_; }

 private:
  Status<ulog::Error> program_buffered();
  SpiNor& flash_;
  uint8_t page_[kPageBytes]{};
  uint32_t page_addr_ = 0;    // address of page_[0]
  std::size_t fill_ = 0;      // bytes in page_
  std::size_t flushed_ = 0;   // bytes of page_ already programmed by flush()
  bool open_ = false;
  Error last_error_ = Error::kNone;
};

}  // namespace canopy::spi_nor

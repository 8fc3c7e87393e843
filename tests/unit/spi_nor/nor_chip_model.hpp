// A SPI NOR chip as an spi::Device, modelled on the W25Q128FV / M25P16 datasheets: JEDEC ID,
// status register (BUSY for a set number of status reads after program/erase, WEL cleared by
// each program/erase), write-enable latch required, page program that only clears bits and
// wraps inside its 256-byte page, 4 KiB (W25Q only) / 64 KiB / chip erase, commands other
// than status ignored while busy. Faults: a dead bus, a chip that never leaves BUSY, a power
// cut part way through a page program.
#pragma once

#include <algorithm>
#include <cstdint>
#include <functional>
#include <span>
#include <vector>

#include "drivers/spi/spi.hpp"
#include "drivers/spi_nor/spi_nor.hpp"

namespace canopy::test {

class NorChipModel final : public spi::Device {
 public:
  NorChipModel(const spi_nor::ChipInfo& chip, uint32_t busy_polls = 3)
      : mem(chip.capacity_bytes, spi_nor::kErased), chip_(chip), busy_polls_(busy_polls) {}

  bool transfer(std::span<const uint8_t> tx, std::span<uint8_t> rx) override {
    ++transfers;
    if (bus_dead) return false;
    if (tx.empty()) return true;
    std::fill(rx.begin(), rx.end(), uint8_t{0});
    const uint8_t op = tx[0];
    if (op == spi_nor::cmd::kReadStatus) {
      ++status_reads;
      ++polled_us_;   // a status read takes ~1 us: a blocking wait passes time even on a stopped clock
      const bool busy = stuck_busy || busy_left_ > 0 || (now && chip_now() < busy_until_us_);
      if (busy_left_ > 0) --busy_left_;
      for (std::size_t i = 1; i < rx.size(); ++i)
        rx[i] = static_cast<uint8_t>((busy ? spi_nor::kStatusBusy : 0) | (wel_ ? spi_nor::kStatusWriteEnabled : 0));
      return true;
    }
    if (stuck_busy || busy_left_ > 0 || (now && chip_now() < busy_until_us_)) {
      ++ignored_while_busy;
      return true;
    }
    const uint32_t addr = tx.size() >= 4 ? (uint32_t{tx[1]} << 16) | (uint32_t{tx[2]} << 8) | tx[3] : 0;
    switch (op) {
      case spi_nor::cmd::kJedecId:
        if (rx.size() >= 4) {
          rx[1] = chip_.manufacturer;
          rx[2] = static_cast<uint8_t>(chip_.device >> 8);
          rx[3] = static_cast<uint8_t>(chip_.device);
        }
        break;
      case spi_nor::cmd::kWriteEnable: wel_ = true; break;
      case spi_nor::cmd::kRead:
        for (std::size_t i = 4; i < tx.size(); ++i) rx[i] = mem[(addr + i - 4) % mem.size()];
        break;
      case spi_nor::cmd::kPageProgram: {
        if (!wel_) { ++refused_without_wel; break; }
        const uint32_t base = addr & ~uint32_t{0xFF};
        std::size_t last = tx.size();
        if (cut_after_programs >= 0 && programs == cut_after_programs) {   // power cut mid-page
          last = std::min(last, std::size_t{4} + cut_bytes);
          bus_dead = true;
        }
        for (std::size_t i = 4; i < last; ++i) {
          uint8_t& cell = mem[(base + ((addr + i - 4) & 0xFF)) % mem.size()];
          if ((cell & tx[i]) != tx[i]) ++programmed_over_zero;   // would need an erase first
          cell &= tx[i];
        }
        ++programs;
        finish_write(program_us);
        break;
      }
      case spi_nor::cmd::kSectorErase4k:
      case spi_nor::cmd::kBlockErase64k: {
        const uint32_t unit = op == spi_nor::cmd::kSectorErase4k ? 4096u : 65536u;
        if (op == spi_nor::cmd::kSectorErase4k && chip_.erase_command != op) { ++unknown_commands; break; }
        if (!wel_) { ++refused_without_wel; break; }
        const uint32_t base = (addr % chip_.capacity_bytes) & ~(unit - 1);
        std::fill(mem.begin() + base, mem.begin() + base + unit, spi_nor::kErased);
        ++erases;
        finish_write(erase_us);
        break;
      }
      case spi_nor::cmd::kChipErase:
        if (!wel_) { ++refused_without_wel; break; }
        std::fill(mem.begin(), mem.end(), spi_nor::kErased);
        ++erases;
        finish_write();
        break;
      default: ++unknown_commands; break;
    }
    return true;
  }
  uint32_t set_clock_hz(uint32_t hz) override { return clock_hz = hz; }
  // Power off and on: the memory stays, the chip is idle, the latch clear, the bus alive.
  void power_cycle() {
    bus_dead = false;
    cut_after_programs = -1;
    busy_left_ = 0;
    busy_until_us_ = 0;
    wel_ = false;
  }

  std::vector<uint8_t> mem;
  bool bus_dead = false;
  bool stuck_busy = false;
  // Set: BUSY lasts program_us / erase_us of this clock (the datasheet's times) instead of
  // busy_polls status reads.
  std::function<uint64_t()> now;
  uint32_t program_us = 700, erase_us = 45'000;   // W25Q128FV typical: page program, 4 KiB erase
  int cut_after_programs = -1;   // >= 0: that program (0-based) stores cut_bytes, then the bus dies
  std::size_t cut_bytes = 0;
  uint32_t clock_hz = 0;
  int transfers = 0, status_reads = 0, programs = 0, erases = 0;
  int refused_without_wel = 0, ignored_while_busy = 0, programmed_over_zero = 0, unknown_commands = 0;

 private:
  void finish_write(uint32_t busy_us = 0) {
    wel_ = false;
    if (now) {
      busy_until_us_ = chip_now() + busy_us;
    } else {
      busy_left_ = busy_polls_;
    }
  }
  const spi_nor::ChipInfo& chip_;
  uint32_t busy_polls_;
  uint32_t busy_left_ = 0;
  uint64_t busy_until_us_ = 0;
  uint64_t polled_us_ = 0;
  uint64_t chip_now() const { return now() + polled_us_; }
  bool wel_ = false;
};

}  // namespace canopy::test

// stm32_flash: one STM32F4 flash sector as hal::Storage for the parameter image. Owns the
// sector and a RAM shadow of its first kShadowBytes: read() and write() work on the shadow
// (write never blocks); flush() erases the sector and programs the shadow back, then
// verifies. The board calls flush() from a task when dirty() and disarmed: a sector erase
// stalls the CPU for up to ~0.5 s on a single-bank F405. Never allocates. Not for interrupts.
#pragma once

#include <array>
#include <cstddef>
#include <cstdint>
#include <span>

#include "drivers/stm32/stm32.hpp"
#include "firmware/base/base.hpp"
#include "firmware/hal/hal.hpp"

namespace canopy::stm32 {

namespace flash_reg {
inline constexpr uintptr_t kKeyr = 0x04, kSr = 0x0C, kCr = 0x10;
inline constexpr uint32_t kKey1 = 0x45670123, kKey2 = 0xCDEF89AB;
inline constexpr uint32_t kSrEop = 1u << 0, kSrOperr = 1u << 1, kSrWrperr = 1u << 4,
                          kSrPgaerr = 1u << 5, kSrPgperr = 1u << 6, kSrPgserr = 1u << 7,
                          kSrBsy = 1u << 16;
inline constexpr uint32_t kSrErrors = kSrOperr | kSrWrperr | kSrPgaerr | kSrPgperr | kSrPgserr;
inline constexpr uint32_t kCrPg = 1u << 0, kCrSer = 1u << 1, kCrSnbShift = 3,
                          kCrPsizeX32 = 2u << 8, kCrStrt = 1u << 16, kCrLock = 1u << 31;
}  // namespace flash_reg

enum class FlashError : uint8_t {
  kLocked,         // the unlock key sequence did not clear LOCK
  kEraseTimeout,   // BSY stayed set
  kEraseFailed,    // an error flag after erase (write protection, sequence)
  kProgramFailed,  // an error flag or timeout while programming
  kVerifyFailed,   // flash does not read back what was programmed
};
const char* to_string(FlashError e);

class FlashStorage final : public hal::Storage {
 public:
  static constexpr std::size_t kShadowBytes = 4096;
  static constexpr uint32_t kErasePolls = 50'000'000;   // >> 0.5 s worth of BSY polls
  static constexpr uint32_t kProgramPolls = 10'000;     // per word (16 us typical)

  // sector_address / sector_size / sector_number: from the board definition and linker script.
  FlashStorage(Mmio& mmio, uintptr_t sector_address, std::size_t sector_size, uint8_t sector)
      : mmio_(mmio), address_(sector_address), sector_size_(sector_size), sector_(sector) {}

  // Loads the shadow from flash (an erased sector reads as 0xFF: params sees "no image").
  void init();

  std::size_t size() const override { return kShadowBytes; }
  bool read(std::size_t offset, std::span<std::byte> out) override;
  bool write(std::size_t offset, std::span<const std::byte> data) override;

  bool dirty() const { return dirty_; }
  // Erase + program + verify. Leaves dirty() set on failure so a later flush retries.
  Status<FlashError> flush();
  uint32_t flushes() const { return flushes_.value; }
  uint32_t flush_failures() const { return flush_failures_.value; }

 private:
  bool wait_not_busy(uint32_t polls);
  Status<FlashError> erase();
  Status<FlashError> program();

  Mmio& mmio_;
  uintptr_t address_;
  std::size_t sector_size_;
  uint8_t sector_;
  alignas(4) std::array<std::byte, kShadowBytes> shadow_{};
  bool dirty_ = false;
  SaturatingCounter flushes_;
  SaturatingCounter flush_failures_;
};

}  // namespace canopy::stm32

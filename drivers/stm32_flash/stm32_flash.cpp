#include "drivers/stm32_flash/stm32_flash.hpp"

namespace canopy::stm32 {
namespace {
constexpr uintptr_t kFlashIf = addr::kFlashIf;
constexpr std::size_t kWord = 4;

uint32_t word_at(const std::array<std::byte, FlashStorage::kShadowBytes>& s, std::size_t i) {
  return uint32_t{static_cast<uint8_t>(s[i])} | (uint32_t{static_cast<uint8_t>(s[i + 1])} << 8) |
         (uint32_t{static_cast<uint8_t>(s[i + 2])} << 16) |
         (uint32_t{static_cast<uint8_t>(s[i + 3])} << 24);
}
}  // namespace

const char* to_string(FlashError e) {
  switch (e) {
    case FlashError::kLocked: return "flash: unlock sequence refused (LOCK still set)";
    case FlashError::kEraseTimeout: return "flash: sector erase timed out (BSY stuck)";
    case FlashError::kEraseFailed: return "flash: sector erase reported an error";
    case FlashError::kProgramFailed: return "flash: programming reported an error";
    case FlashError::kVerifyFailed: return "flash: read-back differs from what was programmed";
  }
  return "unknown";
}

void FlashStorage::init() {
  CANOPY_ASSERT(sector_size_ >= kShadowBytes);
  for (std::size_t i = 0; i < kShadowBytes; i += kWord) {
    const uint32_t w = mmio_.read32(address_ + i);
    for (std::size_t b = 0; b < kWord; ++b) shadow_[i + b] = static_cast<std::byte>(w >> (8 * b));
  }
  dirty_ = false;
}

bool FlashStorage::read(std::size_t offset, std::span<std::byte> out) {
  if (offset > kShadowBytes || out.size() > kShadowBytes - offset) return false;
  for (std::size_t i = 0; i < out.size(); ++i) out[i] = shadow_[offset + i];
  return true;
}

bool FlashStorage::write(std::size_t offset, std::span<const std::byte> data) {
  if (offset > kShadowBytes || data.size() > kShadowBytes - offset) return false;
  for (std::size_t i = 0; i < data.size(); ++i) {
    if (shadow_[offset + i] != data[i]) {
      shadow_[offset + i] = data[i];
      dirty_ = true;
    }
  }
  return true;
}

bool FlashStorage::wait_not_busy(uint32_t polls) {
  return mmio_.wait_for(kFlashIf + flash_reg::kSr, flash_reg::kSrBsy, 0, polls);
}

Status<FlashError> FlashStorage::erase() {
  mmio_.write32(kFlashIf + flash_reg::kSr, flash_reg::kSrErrors | flash_reg::kSrEop);  // rc_w1
  mmio_.write32(kFlashIf + flash_reg::kCr, flash_reg::kCrSer | flash_reg::kCrPsizeX32 |
                                               (uint32_t{sector_} << flash_reg::kCrSnbShift));
  mmio_.modify32(kFlashIf + flash_reg::kCr, 0, flash_reg::kCrStrt);
  if (!wait_not_busy(kErasePolls)) return unexpected(FlashError::kEraseTimeout);
  const uint32_t sr = mmio_.read32(kFlashIf + flash_reg::kSr);
  mmio_.write32(kFlashIf + flash_reg::kCr, 0);
  if (sr & flash_reg::kSrErrors) return unexpected(FlashError::kEraseFailed);
  return {};
}

Status<FlashError> FlashStorage::program() {
  mmio_.write32(kFlashIf + flash_reg::kCr, flash_reg::kCrPg | flash_reg::kCrPsizeX32);
  for (std::size_t i = 0; i < kShadowBytes; i += kWord) {
    const uint32_t w = word_at(shadow_, i);
    if (w == 0xFFFF'FFFFu) continue;   // erased already
    mmio_.write32(address_ + i, w);
    if (!wait_not_busy(kProgramPolls) ||
        (mmio_.read32(kFlashIf + flash_reg::kSr) & flash_reg::kSrErrors)) {
      mmio_.write32(kFlashIf + flash_reg::kCr, 0);
      return unexpected(FlashError::kProgramFailed);
    }
  }
  mmio_.write32(kFlashIf + flash_reg::kCr, 0);
  for (std::size_t i = 0; i < kShadowBytes; i += kWord) {
    if (mmio_.read32(address_ + i) != word_at(shadow_, i)) return unexpected(FlashError::kVerifyFailed);
  }
  return {};
}

Status<FlashError> FlashStorage::flush() {
  if (!dirty_) return {};
  flushes_.bump();
  // Unlock (the key sequence is only accepted while LOCK is set).
  if (mmio_.read32(kFlashIf + flash_reg::kCr) & flash_reg::kCrLock) {
    mmio_.write32(kFlashIf + flash_reg::kKeyr, flash_reg::kKey1);
    mmio_.write32(kFlashIf + flash_reg::kKeyr, flash_reg::kKey2);
    if (mmio_.read32(kFlashIf + flash_reg::kCr) & flash_reg::kCrLock) {
      flush_failures_.bump();
      return unexpected(FlashError::kLocked);
    }
  }
  if (!wait_not_busy(kErasePolls)) {
    flush_failures_.bump();
    return unexpected(FlashError::kEraseTimeout);
  }
  Status<FlashError> s = erase();
  if (s) s = program();
  mmio_.write32(kFlashIf + flash_reg::kCr, flash_reg::kCrLock);
  if (!s) {
    flush_failures_.bump();
    return s;
  }
  dirty_ = false;
  return {};
}

}  // namespace canopy::stm32

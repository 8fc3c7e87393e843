// Flash-sector storage against a model of the STM32F4 flash interface and one sector.
#include <gtest/gtest.h>

#include <array>
#include <vector>

#include "drivers/stm32_flash/stm32_flash.hpp"
#include "tests/unit/drivers/fake_mmio.hpp"

namespace canopy::stm32 {
namespace {

using test::FakeMmio;
constexpr uintptr_t kSector = 0x08004000;
constexpr std::size_t kSectorSize = 16 * 1024;
constexpr uint8_t kSectorNumber = 1;
constexpr uintptr_t kIf = addr::kFlashIf;

// Flash memory that only clears bits when programmed, erases to 0xFF, and a controller with
// LOCK/KEYR, SER/SNB/STRT and PG semantics.
class FlashModel final : public test::RegisterModel {
 public:
  std::vector<uint32_t> words = std::vector<uint32_t>(kSectorSize / 4, 0xFFFF'FFFFu);
  uint32_t cr = flash_reg::kCrLock;
  int key_state = 0;
  int erases = 0;
  uint32_t erased_sector = 99;
  bool write_protected = false;
  bool refuse_keys = false;
  uint32_t sr_errors = 0;

  bool read(uintptr_t a, uint32_t& v) override {
    if (a >= kSector && a < kSector + kSectorSize) { v = words[(a - kSector) / 4]; return true; }
    if (a == kIf + flash_reg::kCr) { v = cr; return true; }
    if (a == kIf + flash_reg::kSr) { v = sr_errors; return true; }
    return false;
  }
  bool write(uintptr_t a, uint32_t v) override {
    if (a >= kSector && a < kSector + kSectorSize) {
      if ((cr & flash_reg::kCrPg) && !(cr & flash_reg::kCrLock)) words[(a - kSector) / 4] &= v;
      else sr_errors |= flash_reg::kSrPgserr;
      return true;
    }
    if (a == kIf + flash_reg::kKeyr) {
      if (refuse_keys) return true;
      if (key_state == 0 && v == flash_reg::kKey1) key_state = 1;
      else if (key_state == 1 && v == flash_reg::kKey2) { cr &= ~flash_reg::kCrLock; key_state = 0; }
      else key_state = 0;
      return true;
    }
    if (a == kIf + flash_reg::kCr) {
      if (cr & flash_reg::kCrLock) return true;   // locked: writes ignored
      cr = v;
      if ((v & flash_reg::kCrStrt) && (v & flash_reg::kCrSer)) {
        if (write_protected) { sr_errors |= flash_reg::kSrWrperr; return true; }
        ++erases;
        erased_sector = (v >> flash_reg::kCrSnbShift) & 0xF;
        if (erased_sector == kSectorNumber) std::fill(words.begin(), words.end(), 0xFFFF'FFFFu);
      }
      return true;
    }
    if (a == kIf + flash_reg::kSr) { sr_errors &= ~v; return true; }
    return false;
  }
};

std::array<std::byte, 8> bytes(uint8_t first) {
  std::array<std::byte, 8> b{};
  for (std::size_t i = 0; i < b.size(); ++i) b[i] = static_cast<std::byte>(first + i);
  return b;
}

TEST(FlashStorage, ErasedSectorReadsAsFFAfterInit) {
  FakeMmio m;
  FlashModel flash;
  m.models.push_back(&flash);
  FlashStorage s(m, kSector, kSectorSize, kSectorNumber);
  s.init();
  std::array<std::byte, 16> out{};
  ASSERT_TRUE(s.read(0, out));
  for (std::byte b : out) EXPECT_EQ(b, std::byte{0xFF});
  EXPECT_FALSE(s.dirty());
}

TEST(FlashStorage, WritesAreVisibleAtOnceAndPersistAfterFlush) {
  FakeMmio m;
  FlashModel flash;
  m.models.push_back(&flash);
  FlashStorage s(m, kSector, kSectorSize, kSectorNumber);
  s.init();
  ASSERT_TRUE(s.write(16, bytes(1)));
  ASSERT_TRUE(s.write(0, bytes(100)));   // header last, as params::save does
  std::array<std::byte, 8> back{};
  ASSERT_TRUE(s.read(16, back));
  EXPECT_EQ(back, bytes(1));
  EXPECT_TRUE(s.dirty());
  EXPECT_EQ(flash.erases, 0);            // nothing touches flash before flush()
  ASSERT_TRUE(s.flush());
  EXPECT_EQ(flash.erases, 1);
  EXPECT_EQ(flash.erased_sector, kSectorNumber);
  EXPECT_FALSE(s.dirty());
  EXPECT_NE(flash.cr & flash_reg::kCrLock, 0u);   // locked again
  // A fresh driver (after reset) loads the same bytes from flash.
  FlashStorage again(m, kSector, kSectorSize, kSectorNumber);
  again.init();
  ASSERT_TRUE(again.read(0, back));
  EXPECT_EQ(back, bytes(100));
  ASSERT_TRUE(again.read(16, back));
  EXPECT_EQ(back, bytes(1));
}

TEST(FlashStorage, RewritingProgrammedBytesErasesFirst) {
  FakeMmio m;
  FlashModel flash;
  m.models.push_back(&flash);
  FlashStorage s(m, kSector, kSectorSize, kSectorNumber);
  s.init();
  ASSERT_TRUE(s.write(0, bytes(0xF0)));
  ASSERT_TRUE(s.flush());
  ASSERT_TRUE(s.write(0, bytes(0x0F)));   // needs 0 -> 1 transitions: only an erase gives that
  ASSERT_TRUE(s.flush());
  FlashStorage again(m, kSector, kSectorSize, kSectorNumber);
  again.init();
  std::array<std::byte, 8> back{};
  ASSERT_TRUE(again.read(0, back));
  EXPECT_EQ(back, bytes(0x0F));
  EXPECT_EQ(flash.erases, 2);
}

TEST(FlashStorage, UnchangedDataDoesNotWearTheFlash) {
  FakeMmio m;
  FlashModel flash;
  m.models.push_back(&flash);
  FlashStorage s(m, kSector, kSectorSize, kSectorNumber);
  s.init();
  ASSERT_TRUE(s.write(0, bytes(7)));
  ASSERT_TRUE(s.flush());
  ASSERT_TRUE(s.write(0, bytes(7)));
  EXPECT_FALSE(s.dirty());
  ASSERT_TRUE(s.flush());
  EXPECT_EQ(flash.erases, 1);
}

TEST(FlashStorage, OutOfRangeAccessIsRefused) {
  FakeMmio m;
  FlashModel flash;
  m.models.push_back(&flash);
  FlashStorage s(m, kSector, kSectorSize, kSectorNumber);
  s.init();
  std::array<std::byte, 8> b{};
  EXPECT_FALSE(s.read(FlashStorage::kShadowBytes - 4, b));
  EXPECT_FALSE(s.write(FlashStorage::kShadowBytes, b));
  EXPECT_FALSE(s.write(SIZE_MAX - 2, b));
  EXPECT_FALSE(s.dirty());
}

TEST(FlashStorage, WriteProtectedSectorReportsEraseFailureAndStaysDirty) {
  FakeMmio m;
  FlashModel flash;
  flash.write_protected = true;
  m.models.push_back(&flash);
  FlashStorage s(m, kSector, kSectorSize, kSectorNumber);
  s.init();
  ASSERT_TRUE(s.write(0, bytes(1)));
  const auto r = s.flush();
  ASSERT_FALSE(r);
  EXPECT_EQ(r.error(), FlashError::kEraseFailed);
  EXPECT_TRUE(s.dirty());
  EXPECT_EQ(s.flush_failures(), 1u);
}

TEST(FlashStorage, RefusedUnlockIsReported) {
  FakeMmio m;
  FlashModel flash;
  flash.refuse_keys = true;
  m.models.push_back(&flash);
  FlashStorage s(m, kSector, kSectorSize, kSectorNumber);
  s.init();
  ASSERT_TRUE(s.write(0, bytes(1)));
  EXPECT_EQ(s.flush().error(), FlashError::kLocked);
}

TEST(FlashStorage, FlashThatIgnoresProgrammingFailsVerification) {
  // Like QEMU's netduinoplus2: the flash interface is unimplemented (reads 0, ignores writes)
  // and the sector is ROM (reads erased, ignores programming).
  class QemuLikeFlash final : public test::RegisterModel {
   public:
    bool read(uintptr_t a, uint32_t& v) override {
      if (a >= kSector && a < kSector + kSectorSize) { v = 0xFFFF'FFFFu; return true; }
      if (a >= kIf && a < kIf + 0x400) { v = 0; return true; }
      return false;
    }
    bool write(uintptr_t a, uint32_t) override {
      return (a >= kSector && a < kSector + kSectorSize) || (a >= kIf && a < kIf + 0x400);
    }
  } qemu;
  FakeMmio m;
  m.models.push_back(&qemu);
  FlashStorage s(m, kSector, kSectorSize, kSectorNumber);
  s.init();
  ASSERT_TRUE(s.write(0, bytes(1)));
  EXPECT_EQ(s.flush().error(), FlashError::kVerifyFailed);
  EXPECT_TRUE(s.dirty());
}

}  // namespace
}  // namespace canopy::stm32

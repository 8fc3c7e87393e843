// bxcan: the STM32 bxCAN controller (classic CAN 2.0B, 29-bit ids: DroneCAN) as hal::CanBus.
// Owns CAN1's registers: init/bit timing, an accept-all filter into FIFO0, three TX mailboxes.
// send()/receive() never block; init() waits at most kInitPolls polls per mode change.
// Not for interrupts (poll receive() from the scheduler; FIFO0 holds 3 frames).
#pragma once

#include <cstdint>

#include "drivers/stm32/stm32.hpp"
#include "firmware/base/base.hpp"
#include "firmware/hal/hal.hpp"

namespace canopy::bxcan {

namespace reg {
inline constexpr uintptr_t kMcr = 0x000, kMsr = 0x004, kTsr = 0x008, kRf0r = 0x00C,
                           kIer = 0x014, kEsr = 0x018, kBtr = 0x01C;
inline constexpr uintptr_t kTxMailbox = 0x180, kTxStride = 0x10;   // TIR TDTR TDLR TDHR
inline constexpr uintptr_t kRxFifo0 = 0x1B0;                       // RIR RDTR RDLR RDHR
inline constexpr uintptr_t kFmr = 0x200, kFm1r = 0x204, kFs1r = 0x20C, kFfa1r = 0x214,
                           kFa1r = 0x21C, kFilterBank0 = 0x240;
inline constexpr uint32_t kMcrInrq = 1u << 0, kMcrSleep = 1u << 1, kMcrTxfp = 1u << 2,
                          kMcrAbom = 1u << 6;
inline constexpr uint32_t kMsrInak = 1u << 0, kMsrSlak = 1u << 1;
inline constexpr uint32_t kTsrTme0 = 1u << 26;   // TME1 = bit 27, TME2 = bit 28
inline constexpr uint32_t kRf0rFmpMask = 0x3u, kRf0rFovr = 1u << 4, kRf0rRfom = 1u << 5;
inline constexpr uint32_t kTirTxrq = 1u << 0, kTirRtr = 1u << 1, kTirIde = 1u << 2,
                          kTirExidShift = 3;
inline constexpr uint32_t kEsrBoff = 1u << 2;
inline constexpr uint32_t kFmrFinit = 1u << 0;
}  // namespace reg

enum class Error : uint8_t {
  kBadBitrate,        // no prescaler gives this bit rate with the time-quanta layout used
  kInitTimeout,       // INAK not acknowledged (no clock, or the controller is not there)
  kNormalTimeout,     // did not leave init mode (bus held dominant, RX pin wrong)
};
const char* to_string(Error e);

struct BitTiming {
  uint32_t prescaler;   // 1..1024
  uint32_t bs1_tq;      // 1..16
  uint32_t bs2_tq;      // 1..8
  uint32_t sjw_tq;      // 1..4
};
// Timing with ~87.5 % sample point for pclk/bitrate; unexpected(kBadBitrate) if none fits.
Expected<BitTiming, Error> compute_timing(uint32_t pclk_hz, uint32_t bitrate);

class BxCan final : public hal::CanBus {
 public:
  static constexpr uint32_t kInitPolls = 100'000;

  BxCan(stm32::Mmio& mmio, uintptr_t base) : mmio_(mmio), base_(base) {}

  Status<Error> init(uint32_t pclk_hz, uint32_t bitrate);
  bool ready() const { return ready_; }

  // Extended-id classic frames only: len > 8 or fd -> kBadFrame. kBusy when all three
  // mailboxes are pending; kFault before init() succeeded or in bus-off.
  hal::CanStatus send(const hal::CanFrame& frame) override;
  hal::CanStatus receive(hal::CanFrame& out) override;
  bool fd_enabled() const override { return false; }

  uint32_t rx_overruns() const { return rx_overruns_.value; }
  uint32_t rx_standard_dropped() const { return rx_standard_dropped_.value; }

 private:
  stm32::Mmio& mmio_;
  uintptr_t base_;
  bool ready_ = false;
  SaturatingCounter rx_overruns_;
  SaturatingCounter rx_standard_dropped_;
};

}  // namespace canopy::bxcan

#include "drivers/bxcan/bxcan.hpp"

namespace canopy::bxcan {
namespace {
constexpr uint32_t kMaxPrescaler = 1024, kMaxBs1 = 16, kMaxBs2 = 8, kSjw = 1;
constexpr uint32_t kMinTq = 8, kMaxTq = 25;   // 1 (sync) + bs1 + bs2
constexpr uint32_t kSamplePointPermille = 875;
constexpr uint32_t kMailboxes = 3;
constexpr uint32_t kExtIdMask = 0x1FFF'FFFF;
}  // namespace

const char* to_string(Error e) {
  switch (e) {
    case Error::kBadBitrate: return "CAN bit rate not reachable from the APB1 clock";
    case Error::kInitTimeout: return "bxCAN did not acknowledge init mode (INAK never set)";
    case Error::kNormalTimeout: return "bxCAN did not leave init mode (bus not recessive?)";
  }
  return "unknown";
}

Expected<BitTiming, Error> compute_timing(uint32_t pclk_hz, uint32_t bitrate) {
  if (bitrate == 0) return unexpected(Error::kBadBitrate);
  // Most time quanta per bit first (finer sample-point placement), exact division only.
  for (uint32_t tq = kMaxTq; tq >= kMinTq; --tq) {
    const uint64_t denom = uint64_t{bitrate} * tq;
    if (pclk_hz % denom != 0) continue;
    const uint64_t prescaler = pclk_hz / denom;
    if (prescaler < 1 || prescaler > kMaxPrescaler) continue;
    // Sample point after sync + bs1 quanta.
    uint32_t bs1 = (tq * kSamplePointPermille + 500) / 1000 - 1;
    if (bs1 > kMaxBs1) bs1 = kMaxBs1;
    const uint32_t bs2 = tq - 1 - bs1;
    if (bs2 < 1 || bs2 > kMaxBs2) continue;
    return BitTiming{static_cast<uint32_t>(prescaler), bs1, bs2, kSjw};
  }
  return unexpected(Error::kBadBitrate);
}

Status<Error> BxCan::init(uint32_t pclk_hz, uint32_t bitrate) {
  ready_ = false;
  const auto timing = compute_timing(pclk_hz, bitrate);
  if (!timing) return unexpected(timing.error());
  // Leave sleep, request init mode.
  mmio_.modify32(base_ + reg::kMcr, reg::kMcrSleep, reg::kMcrInrq);
  if (!mmio_.wait_for(base_ + reg::kMsr, reg::kMsrInak | reg::kMsrSlak, reg::kMsrInak, kInitPolls)) {
    return unexpected(Error::kInitTimeout);
  }
  // Automatic bus-off recovery, transmit in request order (FIFO priority off: by id, as CAN).
  mmio_.modify32(base_ + reg::kMcr, reg::kMcrTxfp, reg::kMcrAbom);
  const BitTiming& t = *timing;
  mmio_.write32(base_ + reg::kBtr, (t.prescaler - 1) | ((t.bs1_tq - 1) << 16) |
                                       ((t.bs2_tq - 1) << 20) | ((t.sjw_tq - 1) << 24));
  // Filter bank 0: 32-bit mask mode, mask 0 (accept all), FIFO0, active.
  mmio_.modify32(base_ + reg::kFmr, 0, reg::kFmrFinit);
  mmio_.modify32(base_ + reg::kFm1r, 1u, 0);
  mmio_.modify32(base_ + reg::kFs1r, 0, 1u);
  mmio_.modify32(base_ + reg::kFfa1r, 1u, 0);
  mmio_.write32(base_ + reg::kFilterBank0, 0);
  mmio_.write32(base_ + reg::kFilterBank0 + 4, 0);
  mmio_.modify32(base_ + reg::kFa1r, 0, 1u);
  mmio_.modify32(base_ + reg::kFmr, reg::kFmrFinit, 0);
  // Normal mode: the controller waits for 11 recessive bits before acknowledging.
  mmio_.modify32(base_ + reg::kMcr, reg::kMcrInrq, 0);
  if (!mmio_.wait_for(base_ + reg::kMsr, reg::kMsrInak, 0, kInitPolls)) {
    return unexpected(Error::kNormalTimeout);
  }
  ready_ = true;
  return {};
}

hal::CanStatus BxCan::send(const hal::CanFrame& f) {
  if (f.fd || f.len > hal::kCanClassicMaxData || f.id > kExtIdMask) {
    return hal::CanStatus::kBadFrame;
  }
  if (!ready_ || (mmio_.read32(base_ + reg::kEsr) & reg::kEsrBoff)) return hal::CanStatus::kFault;
  const uint32_t tsr = mmio_.read32(base_ + reg::kTsr);
  for (uint32_t m = 0; m < kMailboxes; ++m) {
    if (!(tsr & (reg::kTsrTme0 << m))) continue;
    const uintptr_t mb = base_ + reg::kTxMailbox + m * reg::kTxStride;
    uint32_t lo = 0, hi = 0;
    for (uint32_t i = 0; i < 4; ++i) {
      if (i < f.len) lo |= uint32_t{f.data[i]} << (8 * i);
      if (i + 4 < f.len) hi |= uint32_t{f.data[i + 4]} << (8 * i);
    }
    mmio_.write32(mb + 0x4, f.len);
    mmio_.write32(mb + 0x8, lo);
    mmio_.write32(mb + 0xC, hi);
    // Id + IDE last with TXRQ: the mailbox is handed to the controller by this write.
    mmio_.write32(mb + 0x0, (f.id << reg::kTirExidShift) | reg::kTirIde | reg::kTirTxrq);
    return hal::CanStatus::kOk;
  }
  return hal::CanStatus::kBusy;
}

hal::CanStatus BxCan::receive(hal::CanFrame& out) {
  if (!ready_) return hal::CanStatus::kFault;
  // Bounded: at most the FIFO depth of standard-id frames skipped per call.
  for (uint32_t attempt = 0; attempt < kMailboxes; ++attempt) {
    const uint32_t rf0r = mmio_.read32(base_ + reg::kRf0r);
    if (rf0r & reg::kRf0rFovr) {
      rx_overruns_.bump();
      mmio_.write32(base_ + reg::kRf0r, reg::kRf0rFovr);   // rc_w1
    }
    if ((rf0r & reg::kRf0rFmpMask) == 0) return hal::CanStatus::kNoData;
    const uintptr_t fifo = base_ + reg::kRxFifo0;
    const uint32_t rir = mmio_.read32(fifo + 0x0);
    const uint32_t rdtr = mmio_.read32(fifo + 0x4);
    const uint32_t lo = mmio_.read32(fifo + 0x8);
    const uint32_t hi = mmio_.read32(fifo + 0xC);
    mmio_.write32(base_ + reg::kRf0r, reg::kRf0rRfom);   // release the FIFO slot
    if (!(rir & reg::kTirIde) || (rir & reg::kTirRtr)) {
      rx_standard_dropped_.bump();   // DroneCAN uses only 29-bit data frames
      continue;
    }
    out = hal::CanFrame{};
    out.id = (rir >> reg::kTirExidShift) & kExtIdMask;
    const uint32_t dlc = rdtr & 0xFu;
    out.len = static_cast<uint8_t>(dlc > hal::kCanClassicMaxData ? hal::kCanClassicMaxData : dlc);
    for (uint32_t i = 0; i < 4; ++i) {
      out.data[i] = static_cast<uint8_t>(lo >> (8 * i));
      out.data[i + 4] = static_cast<uint8_t>(hi >> (8 * i));
    }
    out.fd = false;
    return hal::CanStatus::kOk;
  }
  return hal::CanStatus::kNoData;
}

}  // namespace canopy::bxcan

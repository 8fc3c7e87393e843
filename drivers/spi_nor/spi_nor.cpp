// spi_nor: see spi_nor.hpp.
#include "drivers/spi_nor/spi_nor.hpp"

#include <cstring>

namespace canopy::spi_nor {
namespace {

constexpr std::size_t kJedecBytes = 3;
constexpr std::size_t kStatusBytes = 1;
constexpr uint32_t kPageMask = kPageBytes - 1;
constexpr int kMaxSearchSteps = 32;   // binary search over at most 2^32 / kPageBytes pages

void put_address(uint8_t* p, uint32_t addr) {
  p[0] = static_cast<uint8_t>(addr >> 16);
  p[1] = static_cast<uint8_t>(addr >> 8);
  p[2] = static_cast<uint8_t>(addr);
}

ulog::Error sink_error(Error e) { return e == Error::kOutOfRange ? ulog::Error::kSinkFull : ulog::Error::kSinkIo; }

}  // namespace

const char* to_string(Error e) {
  switch (e) {
    case Error::kNone: return "none";
    case Error::kBus: return "SPI transfer failed";
    case Error::kUnknownChip: return "unknown flash chip (JEDEC ID)";
    case Error::kTimeout: return "flash stayed busy past its datasheet maximum";
    case Error::kOutOfRange: return "address past the end of the flash";
    case Error::kNotProbed: return "flash not probed";
  }
  return "unknown";
}

Status<Error> SpiNor::probe() {
  chip_ = nullptr;
  dev_.set_clock_hz(kSpiClockHz);
  tx_[0] = cmd::kJedecId;
  std::memset(tx_ + 1, 0, kJedecBytes);
  if (!dev_.transfer({tx_, 1 + kJedecBytes}, {rx_, 1 + kJedecBytes})) return unexpected(Error::kBus);
  jedec_id_ = (uint32_t{rx_[1]} << 16) | (uint32_t{rx_[2]} << 8) | rx_[3];
  for (const ChipInfo& c : kChips)
    if (rx_[1] == c.manufacturer && ((uint32_t{rx_[2]} << 8) | rx_[3]) == c.device) chip_ = &c;
  if (chip_ == nullptr) return unexpected(Error::kUnknownChip);
  return {};
}

Status<Error> SpiNor::command(uint8_t op, uint32_t addr, bool with_address) {
  tx_[0] = op;
  if (with_address) put_address(tx_ + 1, addr);
  const std::size_t n = with_address ? kCommandBytes : 1;
  if (!dev_.transfer({tx_, n}, {rx_, n})) return unexpected(Error::kBus);
  return {};
}

Status<Error> SpiNor::wait_ready(uint32_t max_polls) {
  for (uint32_t i = 0; i < max_polls; ++i) {
    tx_[0] = cmd::kReadStatus;
    tx_[1] = 0;
    if (!dev_.transfer({tx_, 1 + kStatusBytes}, {rx_, 1 + kStatusBytes})) return unexpected(Error::kBus);
    if ((rx_[1] & kStatusBusy) == 0) return {};
  }
  return unexpected(Error::kTimeout);
}

Status<Error> SpiNor::write_enable() {
  if (const auto r = wait_ready(kPollsPageProgram); !r) return r;
  return command(cmd::kWriteEnable, 0, false);
}

Status<Error> SpiNor::read(uint32_t addr, std::span<uint8_t> out) {
  if (chip_ == nullptr) return unexpected(Error::kNotProbed);
  if (addr > capacity() || out.size() > capacity() - addr) return unexpected(Error::kOutOfRange);
  if (const auto r = wait_ready(kPollsPageProgram); !r) return r;
  std::size_t done = 0;
  while (done < out.size()) {   // bounded: each pass reads up to kPageBytes
    const std::size_t n = out.size() - done < kPageBytes ? out.size() - done : kPageBytes;
    tx_[0] = cmd::kRead;
    put_address(tx_ + 1, addr + static_cast<uint32_t>(done));
    std::memset(tx_ + kCommandBytes, 0, n);
    if (!dev_.transfer({tx_, kCommandBytes + n}, {rx_, kCommandBytes + n})) return unexpected(Error::kBus);
    std::memcpy(out.data() + done, rx_ + kCommandBytes, n);
    done += n;
  }
  return {};
}

Status<Error> SpiNor::program(uint32_t addr, std::span<const uint8_t> data) {
  if (chip_ == nullptr) return unexpected(Error::kNotProbed);
  CANOPY_ASSERT(!data.empty() && data.size() <= kPageBytes && (addr & kPageMask) + data.size() <= kPageBytes);
  if (addr > capacity() || data.size() > capacity() - addr) return unexpected(Error::kOutOfRange);
  if (const auto r = write_enable(); !r) return r;
  tx_[0] = cmd::kPageProgram;
  put_address(tx_ + 1, addr);
  std::memcpy(tx_ + kCommandBytes, data.data(), data.size());
  if (!dev_.transfer({tx_, kCommandBytes + data.size()}, {rx_, kCommandBytes + data.size()}))
    return unexpected(Error::kBus);
  return wait_ready(kPollsPageProgram);
}

Status<Error> SpiNor::erase(uint32_t addr) {
  if (chip_ == nullptr) return unexpected(Error::kNotProbed);
  if (addr >= capacity()) return unexpected(Error::kOutOfRange);
  if (const auto r = write_enable(); !r) return r;
  if (const auto r = command(chip_->erase_command, addr & ~(chip_->erase_bytes - 1), true); !r) return r;
  return wait_ready(chip_->erase_command == cmd::kSectorErase4k ? kPollsSectorErase : kPollsBlockErase);
}

Status<Error> SpiNor::erase_chip() {
  if (chip_ == nullptr) return unexpected(Error::kNotProbed);
  if (const auto r = write_enable(); !r) return r;
  if (const auto r = command(cmd::kChipErase, 0, false); !r) return r;
  return wait_ready(kPollsChipErase);
}

Expected<uint32_t, Error> find_end(SpiNor& flash) {
  if (flash.chip() == nullptr) return unexpected(Error::kNotProbed);
  // Invariant: pages [0, lo) are written, pages [hi, count) erased.
  uint32_t lo = 0, hi = static_cast<uint32_t>(flash.capacity() / kPageBytes);
  uint8_t probe[kProbeBytes];
  for (int step = 0; step < kMaxSearchSteps && lo < hi; ++step) {
    const uint32_t mid = lo + (hi - lo) / 2;
    if (const auto r = flash.read(mid * kPageBytes, probe); !r) return unexpected(r.error());
    bool erased = true;
    for (const uint8_t b : probe) erased = erased && b == kErased;
    if (erased) hi = mid;
    else lo = mid + 1;
  }
  return lo * static_cast<uint32_t>(kPageBytes);
}

Status<ulog::Error> FlashLogSink::open(uint32_t start_addr) {
  open_ = false;
  if (flash_.chip() == nullptr) {
    last_error_ = Error::kNotProbed;
    return unexpected(ulog::Error::kSinkClosed);
  }
  if ((start_addr & kPageMask) != 0 || start_addr >= flash_.capacity()) {
    last_error_ = Error::kOutOfRange;
    return unexpected(ulog::Error::kSinkFull);
  }
  page_addr_ = start_addr;
  fill_ = flushed_ = 0;
  std::memset(page_, kErased, sizeof page_);
  open_ = true;
  return {};
}

Status<ulog::Error> FlashLogSink::program_buffered() {
  if (fill_ == flushed_) return {};
  const auto r = flash_.program(page_addr_ + static_cast<uint32_t>(flushed_),
                                {page_ + flushed_, fill_ - flushed_});
  if (!r) {
    last_error_ = r.error();
    open_ = false;
    return unexpected(sink_error(r.error()));
  }
  flushed_ = fill_;
  return {};
}

Status<ulog::Error> FlashLogSink::write(std::span<const uint8_t> bytes) {
  if (!open_) return unexpected(ulog::Error::kSinkClosed);
  if (page_addr_ + fill_ + bytes.size() > flash_.capacity()) {   // all or nothing
    last_error_ = Error::kOutOfRange;
    open_ = false;
    return unexpected(ulog::Error::kSinkFull);
  }
  std::size_t done = 0;
  while (done < bytes.size()) {   // bounded: each pass fills the page or ends the input
    const std::size_t n = bytes.size() - done < kPageBytes - fill_ ? bytes.size() - done : kPageBytes - fill_;
    std::memcpy(page_ + fill_, bytes.data() + done, n);
    fill_ += n;
    done += n;
    if (fill_ == kPageBytes) {
      if (const auto r = program_buffered(); !r) return r;
      page_addr_ += kPageBytes;
      fill_ = flushed_ = 0;
      std::memset(page_, kErased, sizeof page_);
    }
  }
  return {};
}

Status<ulog::Error> FlashLogSink::flush() {
  if (!open_) return unexpected(ulog::Error::kSinkClosed);
  return program_buffered();
}

}  // namespace canopy::spi_nor

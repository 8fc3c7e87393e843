// spi_nor: see spi_nor.hpp.
#include "drivers/spi_nor/spi_nor.hpp"

#include <algorithm>
#include <cstddef>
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


}  // namespace

const char* to_string(Error e) {
  switch (e) {
    case Error::kNone: return "none";
    case Error::kBus: return "SPI transfer failed";
    case Error::kUnknownChip: return "unknown flash chip (JEDEC ID)";
    case Error::kTimeout: return "flash stayed busy past its datasheet maximum";
    case Error::kOutOfRange: return "address past the end of the flash";
    case Error::kNotProbed: return "flash not probed";
    case Error::kForeignData: return "the flash holds data that is not a Canopy log (erase it)";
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
  if (chip_ == nullptr) return unexpected(Error::kNotProbed);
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

Status<Error> SpiNor::start_program(uint32_t addr, std::span<const uint8_t> data) {
  if (chip_ == nullptr) return unexpected(Error::kNotProbed);
  CANOPY_ASSERT(!data.empty() && data.size() <= kPageBytes && (addr & kPageMask) + data.size() <= kPageBytes);
  if (addr > capacity() || data.size() > capacity() - addr) return unexpected(Error::kOutOfRange);
  if (const auto r = command(cmd::kWriteEnable, 0, false); !r) return r;
  tx_[0] = cmd::kPageProgram;
  put_address(tx_ + 1, addr);
  std::memcpy(tx_ + kCommandBytes, data.data(), data.size());
  if (!dev_.transfer({tx_, kCommandBytes + data.size()}, {rx_, kCommandBytes + data.size()}))
    return unexpected(Error::kBus);
  return {};
}

Status<Error> SpiNor::start_erase(uint32_t addr) {
  if (chip_ == nullptr) return unexpected(Error::kNotProbed);
  if (addr >= capacity()) return unexpected(Error::kOutOfRange);
  if (const auto r = command(cmd::kWriteEnable, 0, false); !r) return r;
  return command(chip_->erase_command, addr & ~(chip_->erase_bytes - 1), true);
}

Expected<bool, Error> SpiNor::busy() {
  if (chip_ == nullptr) return unexpected(Error::kNotProbed);
  tx_[0] = cmd::kReadStatus;
  tx_[1] = 0;
  if (!dev_.transfer({tx_, 1 + kStatusBytes}, {rx_, 1 + kStatusBytes})) return unexpected(Error::kBus);
  return (rx_[1] & kStatusBusy) != 0;
}

namespace {
bool page_erased(SpiNor& flash, uint32_t addr, uint8_t (&page)[kPageBytes], Error& err) {
  if (const auto r = flash.read(addr, page); !r) {
    err = r.error();
    return false;
  }
  for (const uint8_t b : page)
    if (b != kErased) return false;
  return true;
}
uint32_t align_up(uint32_t v, uint32_t unit) { return (v + unit - 1) & ~(unit - 1); }
constexpr uint32_t kPage = static_cast<uint32_t>(kPageBytes);
}  // namespace

Expected<uint32_t, Error> find_end(SpiNor& flash) {
  if (flash.chip() == nullptr) return unexpected(Error::kNotProbed);
  // Invariant: pages [0, lo) are written, pages [hi, count) erased.
  uint32_t lo = 0, hi = flash.capacity() / kPage;
  uint8_t page[kPageBytes];
  for (int step = 0; step < kMaxSearchSteps && lo < hi; ++step) {
    const uint32_t mid = lo + (hi - lo) / 2;
    Error err = Error::kNone;
    const bool erased = page_erased(flash, mid * kPage, page, err);
    if (err != Error::kNone) return unexpected(err);
    if (erased) hi = mid;
    else lo = mid + 1;
  }
  return lo * kPage;
}

// ---- LogStore ---------------------------------------------------------------------------

Status<Error> LogStore::fail(Error e) {
  error_ = e;
  open_ = false;
  busy_op_ = Op::kNone;
  return unexpected(e);
}

Status<Error> LogStore::settle() {
  if (busy_op_ == Op::kNone) return {};
  const bool sector = flash_.chip()->erase_command == cmd::kSectorErase4k;
  const uint32_t polls = busy_op_ == Op::kProgram ? kPollsPageProgram : sector ? kPollsSectorErase : kPollsBlockErase;
  busy_op_ = Op::kNone;
  if (const auto r = flash_.wait_ready(polls); !r) return fail(r.error());
  return {};
}

Status<Error> LogStore::mount(void (*kick)()) {
  open_ = false;
  streaming_ = false;
  busy_op_ = Op::kNone;
  mounted_ = false;
  log_count_ = 0;
  log_total_ = 0;
  next_index_ = 0;
  fill_ = 0;
  error_ = Error::kNone;
  if (flash_.chip() == nullptr) return fail(Error::kNotProbed);
  const auto end = find_end(flash_);
  if (!end) return fail(end.error());
  uint32_t addr = 0;
  LogHeader h{};
  // Bounded: every log takes at least its header page.
  for (uint32_t n = 0; addr < *end && n < flash_.capacity() / kPage; ++n) {
    if (kick != nullptr) kick();
    if (const auto r = flash_.read(addr, {reinterpret_cast<uint8_t*>(&h), sizeof h}); !r) return fail(r.error());
    if (std::memcmp(h.magic, kLogMagic.data(), kLogMagic.size()) != 0) return fail(Error::kForeignData);
    LogInfo info;
    info.index = h.index;
    info.address = addr;
    if (h.bytes == kOpenWord) {   // interrupted: only the last log can be (mount closes it)
      const uint32_t pages = (*end - addr) / kPage - 1;
      h.pages = pages;
      h.bytes = pages > 0 ? (pages - 1) * kPage : 0;
      h.recovered = 0;
      const uint32_t word = offsetof(LogHeader, bytes);
      const auto* tail = reinterpret_cast<const uint8_t*>(&h) + word;
      if (const auto r = flash_.program(addr + word, {tail, sizeof h - word}); !r) return fail(r.error());
    }
    info.bytes = h.bytes;
    info.recovered = h.recovered == 0;
    if (h.pages > (*end - addr) / kPage) return fail(Error::kForeignData);   // a header that lies
    if (log_count_ < kMaxLogs) logs_[log_count_++] = info;
    ++log_total_;
    next_index_ = h.index + 1;
    addr += kPage * (1 + h.pages);
  }
  end_ = addr;
  erased_to_ = align_up(end_, flash_.chip()->erase_bytes);   // the rest of end's unit is erased
  mounted_ = true;
  return {};
}

Status<Error> LogStore::ensure_erased_now(uint32_t addr) {
  while (addr >= erased_to_) {   // bounded: one unit per pass, addr < capacity
    if (const auto r = flash_.erase(erased_to_); !r) return fail(r.error());
    erased_to_ += flash_.chip()->erase_bytes;
    ++erases_;
  }
  return {};
}

Status<Error> LogStore::begin() {
  if (!mounted_) return unexpected(error_ != Error::kNone ? error_ : Error::kNotProbed);
  if (open_) return {};
  if (end_ + 2 * kPage > flash_.capacity()) return fail(Error::kOutOfRange);
  if (const auto r = ensure_erased_now(end_); !r) return r;
  LogHeader h;
  std::memset(&h, kErased, sizeof h);
  std::memcpy(h.magic, kLogMagic.data(), kLogMagic.size());
  h.index = next_index_;
  if (const auto r = flash_.program(end_, {reinterpret_cast<const uint8_t*>(&h), sizeof h}); !r) return fail(r.error());
  header_addr_ = end_;
  written_ = 0;
  fill_ = 0;
  streaming_ = false;
  busy_op_ = Op::kNone;
  error_ = Error::kNone;
  open_ = true;
  LogInfo info;
  info.index = next_index_++;
  info.address = header_addr_;
  info.open = true;
  if (log_count_ < kMaxLogs) logs_[log_count_++] = info;
  ++log_total_;
  return {};
}

Status<Error> LogStore::program_page_now() {
  if (const auto r = ensure_erased_now(data_addr()); !r) return r;
  if (const auto r = flash_.program(data_addr(), {stage_, kPageBytes}); !r) return fail(r.error());
  written_ += kPage;
  fill_ -= kPageBytes;
  std::memmove(stage_, stage_ + kPageBytes, fill_);
  return {};
}

Status<ulog::Error> LogStore::write(std::span<const uint8_t> bytes) {
  if (!open_) return unexpected(error_ == Error::kOutOfRange ? ulog::Error::kSinkFull
                                : error_ == Error::kNone     ? ulog::Error::kSinkClosed
                                                             : ulog::Error::kSinkIo);
  if (bytes.size() > flash_.capacity() - data_addr() - fill_) {   // all or nothing
    (void)fail(Error::kOutOfRange);
    return unexpected(ulog::Error::kSinkFull);
  }
  std::size_t done = 0;
  while (done < bytes.size()) {   // bounded: each pass fills the stage or ends the input
    const std::size_t n = std::min(bytes.size() - done, room());
    if (n == 0) {
      if (streaming_) return unexpected(ulog::Error::kSinkIo);   // the caller ignored room()
      if (const auto r = settle(); !r) return unexpected(ulog::Error::kSinkIo);
      if (const auto r = program_page_now(); !r) return unexpected(ulog::Error::kSinkIo);
      continue;
    }
    std::memcpy(stage_ + fill_, bytes.data() + done, n);
    fill_ += n;
    done += n;
  }
  return {};
}

Status<Error> LogStore::poll(uint64_t now_us) {
  if (!open_) return {};
  const ChipInfo& chip = *flash_.chip();
  if (busy_op_ != Op::kNone) {
    const auto b = flash_.busy();
    if (!b) return fail(b.error());
    if (*b) {
      const uint64_t limit = busy_op_ == Op::kProgram                     ? kProgramTimeoutUs
                             : chip.erase_command == cmd::kSectorErase4k ? kSectorEraseTimeoutUs
                                                                         : kBlockEraseTimeoutUs;
      if (now_us - busy_since_us_ > limit) return fail(Error::kTimeout);
      return {};
    }
    busy_op_ = Op::kNone;
  }
  const bool page_ready = fill_ >= kPageBytes;
  const bool page_erased = data_addr() + kPage <= erased_to_;
  if (page_ready && page_erased) {
    if (const auto r = flash_.start_program(data_addr(), {stage_, kPageBytes}); !r) return fail(r.error());
    written_ += kPage;
    fill_ -= kPageBytes;
    std::memmove(stage_, stage_ + kPageBytes, fill_);
    busy_op_ = Op::kProgram;
  } else if (erased_to_ < flash_.capacity() && erased_to_ - data_addr() < chip.erase_bytes) {
    // Erase ahead: the next unit while the write pointer is in the last erased one.
    if (const auto r = flash_.start_erase(erased_to_); !r) return fail(r.error());
    erased_to_ += chip.erase_bytes;
    ++erases_;
    busy_op_ = Op::kErase;
  } else {
    return {};
  }
  busy_since_us_ = now_us;
  return {};
}

Status<Error> LogStore::close() {
  if (!open_) return {};
  streaming_ = false;
  if (const auto r = settle(); !r) return r;
  while (fill_ >= kPageBytes) {   // bounded: kStagePages passes
    if (const auto r = program_page_now(); !r) return r;
  }
  const uint32_t bytes = written_ + static_cast<uint32_t>(fill_);
  if (fill_ > 0) {
    if (const auto r = ensure_erased_now(data_addr()); !r) return r;
    if (const auto r = flash_.program(data_addr(), {stage_, fill_}); !r) return fail(r.error());
  }
  LogHeader h;
  std::memset(&h, kErased, sizeof h);
  h.bytes = bytes;
  h.pages = align_up(bytes, kPage) / kPage;
  const uint32_t word = offsetof(LogHeader, bytes);
  const auto* tail = reinterpret_cast<const uint8_t*>(&h) + word;
  if (const auto r = flash_.program(header_addr_ + word, {tail, sizeof h - word}); !r) return fail(r.error());
  open_ = false;
  fill_ = 0;
  end_ = header_addr_ + kPage * (1 + h.pages);
  for (std::size_t i = 0; i < log_count_; ++i) {
    if (!logs_[i].open) continue;
    logs_[i].open = false;
    logs_[i].bytes = bytes;
  }
  return {};
}

Status<Error> LogStore::erase_all(void (*kick)()) {
  (void)close();
  if (flash_.chip() == nullptr) return fail(Error::kNotProbed);
  const auto written = find_end(flash_);   // after foreign data mount() stopped early
  if (!written) return fail(written.error());
  const uint32_t limit = std::max(end_, *written);
  const uint32_t unit = flash_.chip()->erase_bytes;
  for (uint32_t a = 0; a < limit; a += unit) {   // bounded by the chip's size
    if (kick != nullptr) kick();
    if (const auto r = flash_.erase(a); !r) return fail(r.error());
  }
  return mount(kick);
}

}  // namespace canopy::spi_nor

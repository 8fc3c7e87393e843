// flight_log (MatekF405): see flight_log.hpp.
#include "boards/matekf405/flight_log.hpp"

#include <algorithm>
#include <charconv>
#include <cstring>

namespace canopy::boards::matekf405 {
namespace {
constexpr uint32_t kCrcPolynomial = 0xEDB88320u;   // IEEE 802.3, reflected
constexpr int kBitsPerByte = 8;
constexpr char kHexDigits[] = "0123456789abcdef";
constexpr uint8_t kNibbleBits = 4;
constexpr uint8_t kNibbleMask = 0x0F;

// One "ULOGHEX <hex>" line of at most FlightLog::kStreamLineBytes bytes.
void print_hex_line(console::Output& out, std::span<const uint8_t> bytes) {
  char line[sizeof("ULOGHEX ") + 2 * FlightLog::kStreamLineBytes + 1];
  std::size_t pos = 0;
  for (const char c : std::string_view("ULOGHEX ")) line[pos++] = c;
  for (const uint8_t b : bytes.first(std::min(bytes.size(), FlightLog::kStreamLineBytes))) {
    line[pos++] = kHexDigits[b >> kNibbleBits];
    line[pos++] = kHexDigits[b & kNibbleMask];
  }
  line[pos] = '\0';
  out.println("%s", line);
}

const char* state_name(ulog::State s) {
  switch (s) {
    case ulog::State::kIdle: return "idle";
    case ulog::State::kRunning: return "logging";
    case ulog::State::kStopped: return "stopped";
  }
  return "?";
}
}  // namespace

Status<ulog::Error> RamLogSink::write(std::span<const uint8_t> bytes) {
  if (bytes.size() > buf_.size() - used_) return unexpected(ulog::Error::kSinkFull);
  std::memcpy(buf_.data() + used_, bytes.data(), bytes.size());
  used_ += bytes.size();
  return {};
}

uint32_t crc32(std::span<const uint8_t> bytes, uint32_t crc) {
  crc = ~crc;
  for (const uint8_t b : bytes) {
    crc ^= b;
    for (int i = 0; i < kBitsPerByte; ++i) crc = (crc >> 1) ^ ((crc & 1u) != 0 ? kCrcPolynomial : 0u);
  }
  return ~crc;
}

Status<ulog::Error> FlightLog::start(uint64_t now_us, std::span<uint8_t> memory) {
  if (memory.size() < kMemoryBytes) return unexpected(ulog::Error::kBadRing);
  const std::size_t ring = flash_ != nullptr ? kMemoryBytes : kRamRingBytes;
  if (flash_ == nullptr) ram_ = RamLogSink(memory.subspan(kRamRingBytes, kRamStoreBytes));
  if (const auto r = logger_.init(memory.first(ring)); !r) return r;
  started_ = true;   // the writer's slot may drain from now on
  if (const auto r = sources_.add(logger_); !r) return r;
  logger_.set_params(&core_.params());
  (void)logger_.add_info({"sys_name", "Canopy"});
  (void)logger_.add_info({"ver_hw", "MATEKF405"});
  if (const auto r = core_.add_command("log", "flight log: log list | log erase | log stream [N]", command, this); !r)
    return unexpected(ulog::Error::kNotIdle);
  return restart(now_us);
}

Status<ulog::Error> FlightLog::restart(uint64_t now_us) {
  logger_.rearm();
  if (flash_ == nullptr) {
    ram_.clear();
    return logger_.start(now_us, ram_);
  }
  if (const auto r = flash_->begin(); !r)
    return unexpected(r.error() == spi_nor::Error::kOutOfRange ? ulog::Error::kSinkFull : ulog::Error::kSinkIo);
  const auto r = logger_.start(now_us, *flash_);   // the definitions, programmed synchronously
  flash_->set_streaming(true);
  return r;
}

// Ends the log being written: what the ring holds goes to the backend; on flash the log closes.
void FlightLog::stop(uint64_t now_us) {
  if (flash_ != nullptr) flash_->set_streaming(false);
  logger_.finish(now_us);
  if (flash_ != nullptr) (void)flash_->close();
}

void FlightLog::on_status_text(void* ctx, bool warning, const char* text) {
  auto* self = static_cast<FlightLog*>(ctx);
  self->logger_.text(warning ? ulog::LogLevel::kWarning : ulog::LogLevel::kNotice, self->text_time_us_, text);
}

void FlightLog::tick(uint64_t now_us) {
  sources_.refresh(core_.topics());
  text_time_us_ = now_us;
  status_texts_.update(core_.topics(), on_status_text, this);
  logger_.tick(now_us);
}

scheduler::TaskDef FlightLog::task() {
  return scheduler::periodic_task("log", flash_ != nullptr ? kFlashDrainHz : kRamDrainHz, flight::kPrioBoardLow,
                                  kDrainBudgetUs, &scheduler::member<FlightLog, &FlightLog::drain>, this);
}

void FlightLog::drain(const scheduler::TaskTick& tick) {
  if (!started_) return;
  if (flash_ == nullptr) {
    logger_.drain(tick.now_us);
    return;
  }
  // Never more than the store takes without waiting; then one step of chip work. A chip
  // error closes the store and the logger's next write stops it with the reason.
  logger_.drain(tick.now_us, flash_->room());
  (void)flash_->poll(tick.now_us);
}

void FlightLog::stream(console::Output& out, std::span<const uint8_t> bytes) {
  out.println("ULOGSTREAM %lx %08lx", static_cast<unsigned long>(bytes.size()),
              static_cast<unsigned long>(crc32(bytes)));
  for (std::size_t at = 0; at < bytes.size(); at += kStreamLineBytes) {
    print_hex_line(out, bytes.subspan(at));
    if (kick_ != nullptr) kick_();
  }
  out.println("ULOGEND");
}

// From the chip in kStreamLineBytes pieces: one pass for the CRC the frame header carries,
// one for the lines. A read error ends the stream with ULOGFAIL and the reason.
void FlightLog::stream_flash(console::Output& out, const spi_nor::LogInfo& log) {
  const uint32_t base = log.address + static_cast<uint32_t>(spi_nor::kPageBytes);
  uint8_t chunk[kStreamLineBytes];
  uint32_t crc = 0;
  for (uint32_t at = 0; at < log.bytes; at += kStreamLineBytes) {
    const std::size_t n = log.bytes - at < kStreamLineBytes ? log.bytes - at : kStreamLineBytes;
    if (const auto r = flash_->read(base + at, {chunk, n}); !r) {
      out.println("ULOGFAIL %s", spi_nor::to_string(r.error()));
      return;
    }
    crc = crc32({chunk, n}, crc);
    if (kick_ != nullptr && at % spi_nor::kPageBytes == 0) kick_();
  }
  out.println("ULOGSTREAM %lx %08lx", static_cast<unsigned long>(log.bytes), static_cast<unsigned long>(crc));
  for (uint32_t at = 0; at < log.bytes; at += kStreamLineBytes) {
    const std::size_t n = log.bytes - at < kStreamLineBytes ? log.bytes - at : kStreamLineBytes;
    if (const auto r = flash_->read(base + at, {chunk, n}); !r) {
      out.println("ULOGFAIL %s", spi_nor::to_string(r.error()));
      return;
    }
    print_hex_line(out, {chunk, n});
    if (kick_ != nullptr) kick_();
  }
  out.println("ULOGEND");
}

void FlightLog::list(console::Output& out) {
  const ulog::Stats& st = logger_.stats();
  const char* const reason = st.stop_reason != ulog::Error::kNone ? ulog::to_string(st.stop_reason) : "";
  const char* const sep = st.stop_reason != ulog::Error::kNone ? ": " : "";
  if (flash_ == nullptr) {
    out.println("log backend: RAM, one log until the next boot (%s)", no_flash_ != nullptr ? no_flash_ : "no flash chip");
    out.println("log 0: %lu of %lu bytes in RAM, %s%s%s, %lu messages, %lu dropped (%lu dropouts)",
                static_cast<unsigned long>(ram_.bytes().size()), static_cast<unsigned long>(kRamStoreBytes),
                state_name(logger_.state()), sep, reason, static_cast<unsigned long>(st.messages),
                static_cast<unsigned long>(st.dropped_messages), static_cast<unsigned long>(st.dropouts));
    return;
  }
  const spi_nor::SpiNor& chip = flash_->flash();
  out.println("log backend: %s SPI NOR flash (JEDEC %06lx, %lu KiB), %lu logs, %lu of %lu bytes used%s%s",
              chip.chip()->name, static_cast<unsigned long>(chip.jedec_id()),
              static_cast<unsigned long>(chip.capacity() / 1024), static_cast<unsigned long>(flash_->log_total()),
              static_cast<unsigned long>(flash_->end() + (flash_->is_open() ? flash_->open_bytes() : 0)),
              static_cast<unsigned long>(chip.capacity()),
              flash_->last_error() != spi_nor::Error::kNone ? "; chip error: " : "",
              flash_->last_error() != spi_nor::Error::kNone ? spi_nor::to_string(flash_->last_error()) : "");
  for (const spi_nor::LogInfo& l : flash_->logs()) {
    if (l.open && flash_->is_open()) {
      out.println("log %lu: %lu bytes at 0x%06lx, %s%s%s, %lu messages, %lu dropped (%lu dropouts)",
                  static_cast<unsigned long>(l.index), static_cast<unsigned long>(flash_->open_bytes()),
                  static_cast<unsigned long>(l.address), state_name(logger_.state()), sep, reason,
                  static_cast<unsigned long>(st.messages), static_cast<unsigned long>(st.dropped_messages),
                  static_cast<unsigned long>(st.dropouts));
    } else {
      out.println("log %lu: %lu bytes at 0x%06lx, %s", static_cast<unsigned long>(l.index),
                  static_cast<unsigned long>(l.bytes), static_cast<unsigned long>(l.address),
                  l.recovered ? "recovered after a power cut (up to its last complete page)" : "closed");
    }
  }
  if (flash_->log_total() > flash_->logs().size())
    out.println("(the first %lu logs listed)", static_cast<unsigned long>(flash_->logs().size()));
}

void FlightLog::command(void* ctx, console::Args args, console::Output& out) {
  auto* self = static_cast<FlightLog*>(ctx);
  const std::string_view verb = args.empty() ? std::string_view("list") : args[0];
  const bool stream_n = verb == "stream" && args.size() == 2;
  if (args.size() > 1 && !stream_n) {
    out.error("log takes one verb: list, erase or stream [N]");
    return;
  }
  const uint64_t now = self->core_.telemetry().time_us;
  const bool armed = self->core_.telemetry().vehicle.armed();
  if (verb == "list") {
    self->list(out);
  } else if (verb == "erase") {
    if (armed) {
      out.error("log erase: refused while armed");
      return;
    }
    self->stop(now);
    if (self->flash_ != nullptr) {
      if (const auto e = self->flash_->erase_all(self->kick_); !e) {
        out.error("log erase: %s", spi_nor::to_string(e.error()));
        return;
      }
    }
    const auto r = self->restart(now);
    if (r) {
      out.println("log erased, a new log started");
    } else {
      out.error("log erase: the new log did not start: %s", ulog::to_string(r.error()));
    }
  } else if (verb == "stream") {
    if (self->flash_ == nullptr) {
      if (stream_n && args[1] != "0") {
        out.error("log stream: RAM holds log 0 only");
        return;
      }
      self->logger_.drain(UINT64_MAX - 1);   // what the ring holds goes to the store first (no flush due)
      self->stream(out, self->ram_.bytes());
      return;
    }
    if (armed) {
      out.error("log stream: refused while armed (it closes the log being written)");
      return;
    }
    uint32_t want = 0;
    if (stream_n) {
      const char* const first = args[1].data();
      const auto [end, ec] = std::from_chars(first, first + args[1].size(), want);
      if (ec != std::errc() || end != first + args[1].size()) {
        out.error("log stream: '%.*s' is not a log number", static_cast<int>(args[1].size()), args[1].data());
        return;
      }
    }
    // The log to send (default: the newest), found before the open one is closed for it.
    const spi_nor::LogInfo* log = nullptr;
    for (const spi_nor::LogInfo& l : self->flash_->logs()) {
      if (!stream_n || l.index == want) log = &l;
    }
    if (log == nullptr) {
      out.error("log stream: no log %lu on the flash (see log list)", static_cast<unsigned long>(want));
      return;
    }
    const bool was_open = self->flash_->is_open();
    self->stop(now);   // the open log's length is final (it is in place in logs())
    self->stream_flash(out, *log);
    if (was_open) {
      if (const auto r = self->restart(now); !r) out.error("log: the new log did not start: %s", ulog::to_string(r.error()));
    }
  } else {
    out.error("log: unknown verb '%.*s' (list, erase, stream)", static_cast<int>(verb.size()), verb.data());
  }
}

}  // namespace canopy::boards::matekf405

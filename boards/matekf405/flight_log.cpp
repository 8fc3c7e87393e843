// flight_log (MatekF405): see flight_log.hpp.
#include "boards/matekf405/flight_log.hpp"

#include <cstring>

namespace canopy::boards::matekf405 {
namespace {
constexpr uint32_t kCrcPolynomial = 0xEDB88320u;   // IEEE 802.3, reflected
constexpr int kBitsPerByte = 8;
constexpr char kHexDigits[] = "0123456789abcdef";
constexpr uint8_t kNibbleBits = 4;
constexpr uint8_t kNibbleMask = 0x0F;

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
  sink_ = RamLogSink(memory.subspan(kRingBytes, kStoreBytes));
  if (const auto r = logger_.init(memory.first(kRingBytes)); !r) return r;
  started_ = true;   // the writer's slot may drain from now on
  if (const auto r = sources_.add(logger_); !r) return r;
  logger_.set_params(&core_.params());
  (void)logger_.add_info({"sys_name", "Canopy"});
  (void)logger_.add_info({"ver_hw", "MATEKF405"});
  if (const auto r = core_.add_command("log", "flight log in RAM: log list | log erase | log stream", command, this);
      !r)
    return unexpected(ulog::Error::kNotIdle);
  return restart(now_us);
}

Status<ulog::Error> FlightLog::restart(uint64_t now_us) {
  logger_.rearm();
  sink_.clear();
  return logger_.start(now_us, sink_);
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
  return scheduler::periodic_task("log", kDrainHz, flight::kPrioBoardLow, kDrainBudgetUs,
                                  &scheduler::member<FlightLog, &FlightLog::drain>, this);
}

void FlightLog::drain(const scheduler::TaskTick& tick) {
  if (started_) logger_.drain(tick.now_us);
}

void FlightLog::stream(console::Output& out) {
  logger_.drain(UINT64_MAX - 1);   // what the ring holds goes to the store first (no flush due)
  const std::span<const uint8_t> bytes = sink_.bytes();
  out.println("ULOGSTREAM %lx %08lx", static_cast<unsigned long>(bytes.size()),
              static_cast<unsigned long>(crc32(bytes)));
  char line[sizeof("ULOGHEX ") + 2 * kStreamLineBytes + 1];
  for (std::size_t at = 0; at < bytes.size(); at += kStreamLineBytes) {
    const std::size_t n = bytes.size() - at < kStreamLineBytes ? bytes.size() - at : kStreamLineBytes;
    std::size_t pos = 0;
    for (const char c : std::string_view("ULOGHEX ")) line[pos++] = c;
    for (std::size_t i = 0; i < n; ++i) {
      line[pos++] = kHexDigits[bytes[at + i] >> kNibbleBits];
      line[pos++] = kHexDigits[bytes[at + i] & kNibbleMask];
    }
    line[pos] = '\0';
    out.println("%s", line);
    if (kick_ != nullptr) kick_();
  }
  out.println("ULOGEND");
}

void FlightLog::command(void* ctx, console::Args args, console::Output& out) {
  auto* self = static_cast<FlightLog*>(ctx);
  const std::string_view verb = args.empty() ? std::string_view("list") : args[0];
  if (args.size() > 1) {
    out.error("log takes one verb: list, erase or stream");
    return;
  }
  const ulog::Stats& st = self->logger_.stats();
  if (verb == "list") {
    out.println("log 0: %lu of %lu bytes in RAM, %s%s%s, %lu messages, %lu dropped (%lu dropouts)",
                static_cast<unsigned long>(self->sink_.bytes().size()), static_cast<unsigned long>(kStoreBytes),
                state_name(self->logger_.state()), st.stop_reason != ulog::Error::kNone ? ": " : "",
                st.stop_reason != ulog::Error::kNone ? ulog::to_string(st.stop_reason) : "",
                static_cast<unsigned long>(st.messages), static_cast<unsigned long>(st.dropped_messages),
                static_cast<unsigned long>(st.dropouts));
  } else if (verb == "erase") {
    if (self->core_.telemetry().vehicle.armed()) {
      out.error("log erase: refused while armed");
      return;
    }
    self->logger_.finish(self->core_.telemetry().time_us);
    const auto r = self->restart(self->core_.telemetry().time_us);
    if (r) {
      out.println("log erased, a new log started");
    } else {
      out.error("log erase: the new log did not start: %s", ulog::to_string(r.error()));
    }
  } else if (verb == "stream") {
    self->stream(out);
  } else {
    out.error("log: unknown verb '%.*s' (list, erase, stream)", static_cast<int>(verb.size()), verb.data());
  }
}

}  // namespace canopy::boards::matekf405

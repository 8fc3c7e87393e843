// flight_log: see flight_log.hpp.
#include "boards/sitl/flight_log.hpp"

#include <cstdio>
#include <cstring>

#include "canopy_version.hpp"

namespace canopy::boards::sitl {
namespace {

const char* state_name(ulog::State s) {
  switch (s) {
    case ulog::State::kIdle: return "idle";
    case ulog::State::kRunning: return "running";
    case ulog::State::kStopped: return "stopped";
  }
  return "?";
}
}  // namespace

static uint8_t g_ring[FlightLog::kRingBytes];

bool FlightLog::open(const std::string& path, flight::FlightCore& core, std::string& error, const char* program,
                     const char* hardware) {
  core_ = &core;
  program_ = program;
  path_ = path;
  if (const auto r = logger_.init(g_ring); !r) {
    error = std::string("--ulog: ") + ulog::to_string(r.error());
    return false;
  }
  if (const auto r = sources_.add(logger_); !r) {
    error = std::string("--ulog: a topic does not fit the log: ") + ulog::to_string(r.error());
    return false;
  }
  logger_.set_params(&core.params());
  (void)logger_.add_info({"sys_name", "Canopy"});
  (void)logger_.add_info({"ver_hw", hardware});
  (void)logger_.add_info({"ver_sw", CANOPY_VERSION});
  if (const auto r = sink_.open(path.c_str()); !r) {
    error = "--ulog " + path + ": cannot create: " + std::strerror(sink_.errno_value());
    return false;
  }
  if (const auto r = logger_.start(0, sink_); !r) {
    error = "--ulog " + path + ": cannot write the log's definitions: " + ulog::to_string(r.error()) +
            (sink_.errno_value() != 0 ? std::string(" (") + std::strerror(sink_.errno_value()) + ")" : "");
    return false;
  }
  open_ = true;
  return true;
}

void FlightLog::tick(uint64_t now_us) {
  if (!open_) return;
  sources_.refresh(core_->topics());
  text_time_us_ = now_us;
  status_texts_.update(core_->topics(), on_status_text, this);
  logger_.tick(now_us);
}

// A logged string per vehicle state change (flight::StatusTexts), from the producer context.
void FlightLog::on_status_text(void* ctx, bool warning, const char* text) {
  auto* self = static_cast<FlightLog*>(ctx);
  self->logger_.text(warning ? ulog::LogLevel::kWarning : ulog::LogLevel::kNotice, self->text_time_us_, text);
}

scheduler::TaskDef FlightLog::task() {
  return scheduler::periodic_task("log", kDrainHz, flight::kPrioBoardLow, kDrainBudgetUs,
                                  &scheduler::member<FlightLog, &FlightLog::drain>, this);
}

void FlightLog::drain(const scheduler::TaskTick& tick) {
  if (!open_) return;
  logger_.drain(tick.now_us);
  report_stop();
}

void FlightLog::finish(uint64_t now_us) {
  if (!open_) return;
  logger_.finish(now_us);
  sink_.close();
  report_stop();
  const ulog::Stats& st = logger_.stats();
  std::fprintf(stderr, "%s: ulog %s: %llu bytes, %u messages, %u dropped (%u dropouts)%s%s\n", program_, path_.c_str(),
               static_cast<unsigned long long>(st.bytes_written), st.messages, st.dropped_messages, st.dropouts,
               st.stop_reason != ulog::Error::kNone ? ", stopped: " : "",
               st.stop_reason != ulog::Error::kNone ? ulog::to_string(st.stop_reason) : "");
}

void FlightLog::report_stop() {
  if (stop_reported_ || logger_.state() != ulog::State::kStopped ||
      logger_.stats().stop_reason == ulog::Error::kNone)
    return;
  stop_reported_ = true;
  std::fprintf(stderr, "%s: ulog %s: logging stopped: %s (%s); the vehicle flies on\n", program_, path_.c_str(),
               ulog::to_string(logger_.stats().stop_reason),
               sink_.errno_value() != 0 ? std::strerror(sink_.errno_value()) : "sink error");
}

void FlightLog::fill_summary(RunSummary& s) const {
  if (!open_) return;
  const ulog::Stats& st = logger_.stats();
  s.ulog = true;
  s.ulog_file = path_;
  s.ulog_state = state_name(logger_.state());
  s.ulog_stop_reason = st.stop_reason == ulog::Error::kNone ? "" : ulog::to_string(st.stop_reason);
  s.ulog_bytes = st.bytes_written;
  s.ulog_messages = st.messages;
  s.ulog_dropped = st.dropped_messages;
  s.ulog_dropouts = st.dropouts;
  s.ulog_sink_errors = st.sink_errors;
  s.ulog_param_changes = st.param_changes;
  s.ulog_ring_peak = st.ring_peak;
  for (std::size_t i = 0; i < logger_.source_count(); ++i) {
    const ulog::Source& src = logger_.source(i);
    RunSummary::UlogTopic t;
    t.name = src.desc->name;
    t.rate_hz = src.rate_hz;
    for (uint16_t f = 0; f < src.desc->field_count; ++f) t.fields.emplace_back(src.desc->fields[f].name);
    s.ulog_topics.push_back(std::move(t));
  }
}

}  // namespace canopy::boards::sitl

// canopy-ulog-synth: flies the synthetic 1 kHz flight of synth_topics.hpp for a given time and
// logs it with firmware/ulog at the default profile into a .ulg file, the way canopy-fw will:
// the rate loop calls Logger::tick(), a 50 Hz low-priority slot calls Logger::drain().
// Prints "started" once the definitions are written, and a JSON summary at the end.
// Exit: 0 when every tick ran (also when logging stopped: the summary says why), 1 when the
// log could not be started, 2 on a bad command line.
#include <cerrno>
#include <chrono>
#include <cstdio>
#include <cstdlib>
#include <cstring>
#include <string>
#include <thread>
#include <vector>

#include "drivers/ulog_file/ulog_file.hpp"
#include "firmware/params/params.hpp"
#include "firmware/ulog/ulog.hpp"
#include "sitl/log/synth_topics.hpp"

namespace {

using canopy::sitl::log::SynthFlight;
namespace ulog = canopy::ulog;
namespace params = canopy::params;

constexpr uint64_t kProgressTicks = 100;   // --realtime prints the board time every 100 ms

constexpr const char* kUsage =
    "usage: canopy-ulog-synth --out FILE [--seconds S] [--ring BYTES] [--drain-hz N] [--realtime]\n"
    "                         [--fail-after BYTES] [--expect FILE]\n"
    "  logs a synthetic 1 kHz flight (attitude, rates, setpoints, motors, position, truth,\n"
    "  status, battery, network output) at the default ULog profile into FILE;\n"
    "  --realtime paces the ticks to the wall clock and prints 't_us T' every 100 ms;\n"
    "  --expect writes what a reader should find (topics, fields, rates, parameters) as JSON\n";

// A sink that accepts `budget` bytes, then fails as a full disk would.
class FailAfterSink final : public ulog::Sink {
 public:
  FailAfterSink(ulog::Sink& inner, uint64_t budget) : inner_(inner), budget_(budget) {}
  canopy::Status<ulog::Error> write(std::span<const uint8_t> b) override {
    if (b.size() > budget_) return canopy::unexpected(ulog::Error::kSinkFull);
    budget_ -= b.size();
    return inner_.write(b);
  }
  canopy::Status<ulog::Error> flush() override { return inner_.flush(); }

 private:
  ulog::Sink& inner_;
  uint64_t budget_;
};

bool parse_u64(const char* s, uint64_t& out) {
  if (s == nullptr || *s == '\0' || *s == '-') return false;
  char* end = nullptr;
  errno = 0;
  const unsigned long long v = std::strtoull(s, &end, 10);
  if (errno != 0 || *end != '\0') return false;
  out = v;
  return true;
}

// What a reader of the log should find, from the struct tables, the profile and the parameter
// store (not from the writer's bytes): {"seconds": S, "topics": {name: {"rate_hz": R, "fields":
// [...]}}, "params": {name: value}}. Rates are the profile's, capped at the native rate.
bool write_expectation(const std::string& path, const SynthFlight& flight, const params::ParamStore& store,
                       uint64_t seconds) {
  std::FILE* f = std::fopen(path.c_str(), "w");
  if (f == nullptr) return false;
  std::fprintf(f, "{\"seconds\": %llu, \"topics\": {", static_cast<unsigned long long>(seconds));
  bool first = true;
  for (const auto& t : canopy::sitl::log::topics(flight)) {
    const uint16_t profile = *ulog::profile_rate(ulog::kDefaultProfile, t.desc->name);
    const uint32_t rate = profile == ulog::kEveryNewSample || profile > t.native_hz ? t.native_hz : profile;
    std::fprintf(f, "%s\n  \"%s\": {\"rate_hz\": %u, \"fields\": [", first ? "" : ",", t.desc->name, rate);
    for (uint16_t i = 0; i < t.desc->field_count; ++i)
      std::fprintf(f, "%s\"%s\"", i == 0 ? "" : ", ", t.desc->fields[i].name);
    std::fprintf(f, "]}");
    first = false;
  }
  std::fprintf(f, "},\n \"params\": {");
  for (std::size_t i = 0; i < store.size(); ++i) {
    const params::ParamDef& d = store.def(i);
    const params::Handle h{static_cast<uint16_t>(i)};
    if (d.type == params::Type::kFloat)
      std::fprintf(f, "%s\"%s\": %.9g", i == 0 ? "" : ", ", d.name, static_cast<double>(store.get_float(h)));
    else
      std::fprintf(f, "%s\"%s\": %d", i == 0 ? "" : ", ", d.name, store.get_int(h));
  }
  std::fprintf(f, "}}\n");
  return std::fclose(f) == 0;
}

int usage_error(const std::string& msg) {
  std::fprintf(stderr, "canopy-ulog-synth: error: %s\n%s", msg.c_str(), kUsage);
  return 2;
}

}  // namespace

int main(int argc, char** argv) {
  std::string out, expect;
  uint64_t seconds = 10, ring_bytes = 65536, drain_hz = 50, fail_after = 0;
  bool realtime = false;
  for (int i = 1; i < argc; ++i) {
    const std::string a = argv[i];
    if (a == "--help" || a == "-h") {
      std::fputs(kUsage, stdout);
      return 0;
    }
    if (a == "--realtime") {
      realtime = true;
      continue;
    }
    if (i + 1 >= argc) return usage_error(a + " needs a value");
    const char* v = argv[++i];
    uint64_t* num = a == "--seconds" ? &seconds : a == "--ring" ? &ring_bytes : a == "--drain-hz" ? &drain_hz
                    : a == "--fail-after" ? &fail_after : nullptr;
    if (a == "--out") {
      out = v;
    } else if (a == "--expect") {
      expect = v;
    } else if (num == nullptr) {
      return usage_error("unknown flag " + a);
    } else if (!parse_u64(v, *num)) {
      return usage_error(a + " wants a non-negative integer, got '" + v + "'");
    }
  }
  if (out.empty()) return usage_error("--out FILE is required");
  if (seconds == 0 || seconds > 3600) return usage_error("--seconds must be 1..3600");
  if (drain_hz == 0 || drain_hz > canopy::sitl::log::kTickHz) return usage_error("--drain-hz must be 1..1000");

  params::ParamStore store;
  if (!store.add_group(canopy::sitl::log::kSynthParams)) return usage_error("internal: parameter table rejected");
  std::vector<uint8_t> ring(ring_bytes);
  ulog::Logger logger;
  if (const auto r = logger.init(ring); !r)
    return usage_error("--ring " + std::to_string(ring_bytes) + ": " + ulog::to_string(r.error()) + " (minimum " +
                       std::to_string(ulog::kMinRingBytes) + ")");
  SynthFlight flight;
  for (const auto& t : canopy::sitl::log::topics(flight)) {
    if (const auto r = logger.add_from_profile(*t.desc, t.latest); !r) {
      std::fprintf(stderr, "canopy-ulog-synth: error: %s: %s\n", t.desc->name, ulog::to_string(r.error()));
      return 1;
    }
  }
  logger.set_params(&store);
  (void)logger.add_info({"sys_name", "Canopy"});
  (void)logger.add_info({"ver_hw", "SITL_SYNTH"});

  if (!expect.empty() && !write_expectation(expect, flight, store, seconds)) {
    std::fprintf(stderr, "canopy-ulog-synth: error: cannot write %s: %s\n", expect.c_str(), std::strerror(errno));
    return 1;
  }
  canopy::ulog_file::FileSink file;
  if (const auto r = file.open(out.c_str()); !r) {
    std::fprintf(stderr, "canopy-ulog-synth: error: cannot write %s: %s\n", out.c_str(), std::strerror(file.errno_value()));
    return 1;
  }
  FailAfterSink failing(file, fail_after);
  ulog::Sink& sink = fail_after > 0 ? static_cast<ulog::Sink&>(failing) : file;
  const uint64_t start_us = 1'000'000;   // board clock at boot + 1 s
  if (const auto r = logger.start(start_us, sink); !r) {
    std::fprintf(stderr, "canopy-ulog-synth: error: cannot start the log %s: %s (%s)\n", out.c_str(),
                 ulog::to_string(r.error()), std::strerror(file.errno_value()));
    return 1;
  }
  std::printf("started\n");
  std::fflush(stdout);

  const uint64_t ticks = seconds * canopy::sitl::log::kTickHz;
  const uint64_t tick_us = 1'000'000 / canopy::sitl::log::kTickHz;
  const uint64_t drain_every = canopy::sitl::log::kTickHz / drain_hz;
  const auto wall0 = std::chrono::steady_clock::now();
  uint64_t ran = 0;
  for (uint64_t k = 0; k < ticks; ++k) {
    const uint64_t now = start_us + k * tick_us;
    if (realtime) std::this_thread::sleep_until(wall0 + std::chrono::microseconds(k * tick_us));
    flight.step(k, now);
    if (k == 500) logger.text(ulog::LogLevel::kInfo, now, "mode: ALTITUDE");
    if (k == ticks * 4 / 10) logger.text(ulog::LogLevel::kInfo, now, "mode: POSITION");
    if (k == ticks / 2) (void)store.set_float("rate_roll_p", 0.18f);
    if (k == ticks * 7 / 10) logger.text(ulog::LogLevel::kWarning, now, "failsafe: battery low, landing");
    logger.tick(now);
    if (k % drain_every == drain_every - 1) logger.drain(now);
    if (realtime && k % kProgressTicks == 0) {   // how far the producer got, for the kill -9 test
      std::printf("t_us %llu\n", static_cast<unsigned long long>(now));
      std::fflush(stdout);
    }
    ++ran;
  }
  logger.finish(start_us + ticks * tick_us);
  file.close();
  const ulog::Stats& s = logger.stats();
  std::printf("{\"ticks\": %llu, \"messages\": %u, \"dropped_messages\": %u, \"dropouts\": %u, \"bytes\": %llu, "
              "\"ring_peak\": %u, \"param_changes\": %u, \"sink_errors\": %u, \"stop_reason\": \"%s\", \"errno\": \"%s\"}\n",
              static_cast<unsigned long long>(ran), s.messages, s.dropped_messages, s.dropouts,
              static_cast<unsigned long long>(s.bytes_written), s.ring_peak, s.param_changes, s.sink_errors,
              ulog::to_string(s.stop_reason), file.errno_value() != 0 ? std::strerror(file.errno_value()) : "");
  return 0;
}

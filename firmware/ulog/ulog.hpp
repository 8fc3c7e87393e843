// ulog: flight logs in PX4's ULog format (readable by Flight Review, PlotJuggler, pyulog,
// Foxglove). Owns the wire format (FORMAT text from a canopy::StructDesc, every message kind
// the logger writes), a single-producer/single-consumer byte ring, and the Logger that samples
// topics at a profile's rates into the ring and drains the ring to a Sink.
// Never allocates (caller-supplied ring storage, fixed member buffers), never throws, never
// blocks the producer: when the ring is full a message is dropped whole, counted, and a
// DROPOUT message records how long; when the sink fails logging stops with a counted reason.
// Contexts: tick()/text() from one producer context (the rate loop); start()/drain()/finish()
// from one consumer context (a low-priority slot). Neither is for interrupts.
//
// File layout written: 16-byte header, FLAG_BITS, INFO (sys_name...), FORMAT per source,
// PARAMETER per ParamStore entry, ADD_LOGGED_MSG per source; then DATA, LOGGING, PARAMETER
// (changes), SYNC and DROPOUT messages. Little-endian, data packed (padding fields named
// _paddingN where the C struct has holes; trailing padding is not logged).
#pragma once

#include <array>
#include <atomic>
#include <bit>
#include <cstddef>
#include <cstdint>
#include <cstring>
#include <span>
#include <string_view>

#include "firmware/base/base.hpp"
#include "firmware/params/params.hpp"

namespace canopy::ulog {

static_assert(std::endian::native == std::endian::little, "ULog is little-endian; data is memcpy'd");

// ---- wire format -------------------------------------------------------------------------
inline constexpr std::array<uint8_t, 7> kFileMagic = {0x55, 0x4C, 0x6F, 0x67, 0x01, 0x12, 0x35};
inline constexpr uint8_t kFileVersion = 1;
inline constexpr std::size_t kFileHeaderBytes = 16;   // magic, version, uint64 start timestamp
inline constexpr std::size_t kMsgHeaderBytes = 3;     // uint16 msg_size, uint8 msg_type
inline constexpr std::size_t kFlagBitsBytes = 40;     // compat[8], incompat[8], appended_offsets[3]
inline constexpr std::array<uint8_t, 8> kSyncMagic = {0x2F, 0x73, 0x13, 0x20, 0x25, 0x0C, 0xBB, 0x12};

enum class MsgType : uint8_t {
  kFlagBits = 'B', kFormat = 'F', kInfo = 'I', kParameter = 'P', kAddLogged = 'A',
  kData = 'D', kLogging = 'L', kSync = 'S', kDropout = 'O',
};
// ULog log levels are ASCII digits, syslog order.
enum class LogLevel : uint8_t {
  kEmergency = '0', kAlert = '1', kCritical = '2', kError = '3',
  kWarning = '4', kNotice = '5', kInfo = '6', kDebug = '7',
};

// ---- limits ------------------------------------------------------------------------------
inline constexpr std::size_t kMaxSources = 24;
inline constexpr std::size_t kMaxMessageBytes = 1024;   // largest message built (FORMAT text)
inline constexpr std::size_t kMaxDataBytes = 512;       // largest logged struct (packed)
inline constexpr std::size_t kMaxTextBytes = 128;       // LOGGING message text
inline constexpr std::size_t kMaxInfos = 8;
inline constexpr std::size_t kMaxNameBytes = 64;        // struct/field names
inline constexpr std::size_t kMinRingBytes = 2 * kMaxMessageBytes;
inline constexpr uint64_t kSyncPeriodUs = 1'000'000;    // a SYNC message every second
inline constexpr uint64_t kFlushPeriodUs = 100'000;     // Sink::flush() at most this far apart
inline constexpr uint32_t kUsPerMs = 1000;
inline constexpr uint32_t kUsPerS = 1'000'000;
inline constexpr uint16_t kMaxDropoutMs = UINT16_MAX;   // the DROPOUT field's range

enum class Error : uint8_t {
  kNone,
  kBadStruct,        // StructDesc: no leading uint64 timestamp, bad name, overlapping fields
  kTooLarge,         // FORMAT text or packed data does not fit kMaxMessageBytes/kMaxDataBytes
  kTooManySources,
  kNotInProfile,     // add_from_profile: the struct's name has no profile row
  kBadRing,          // ring storage not a power of two or smaller than kMinRingBytes
  kNotIdle,          // configuration after start()
  kSinkFull,         // sink: no space left (disk full, file size limit, flash full)
  kSinkIo,           // sink: any other write failure
  kSinkClosed,       // sink: not open
};
const char* to_string(Error e);

// C type name as ULog spells it ("uint8_t", "float", ...) and its size in bytes.
const char* type_name(FieldType t);
std::size_t type_size(FieldType t);

// Checks a StructDesc: first field `uint64_t timestamp` at offset 0, names [a-zA-Z0-9_],
// fields in ascending, non-overlapping offsets inside `size`, packed size <= kMaxDataBytes.
Status<Error> validate(const StructDesc& desc);
// Bytes of one packed sample: up to the end of the last field (holes included as padding).
std::size_t logged_size(const StructDesc& desc);
// The FORMAT message body "name:uint64_t timestamp;float[4] q;uint8_t[4] _padding0;..."
// into `out` (no NUL). Returns its length. Validates first.
Expected<std::size_t, Error> format_text(const StructDesc& desc, std::span<char> out);

// ---- sink --------------------------------------------------------------------------------
// Where bytes go (file, SPI NOR flash, console). write() takes all of `bytes` or fails; it may
// block the consumer (never the producer). flush() makes written bytes durable.
class Sink {
 public:
  virtual ~Sink() = default;
  virtual Status<Error> write(std::span<const uint8_t> bytes) = 0;
  virtual Status<Error> flush() { return {}; }
};

// ---- ring --------------------------------------------------------------------------------
// Single producer, single consumer; whole messages or nothing. Capacity a power of two.
class Ring {
 public:
  Status<Error> init(std::span<uint8_t> storage);
  // Producer: appends a then b, or nothing when they do not both fit.
  bool push(std::span<const uint8_t> a, std::span<const uint8_t> b = {});
  // Consumer: the readable bytes up to the end of storage (call twice to get across the wrap).
  std::span<const uint8_t> peek() const;
  void pop(std::size_t n);
  void clear() { tail_.store(head_.load(std::memory_order_acquire), std::memory_order_release); }   // consumer
  std::size_t used() const { return head_.load(std::memory_order_acquire) - tail_.load(std::memory_order_acquire); }
  std::size_t capacity() const { return capacity_; }

 private:
  uint8_t* buf_ = nullptr;
  uint32_t capacity_ = 0;
  std::atomic<uint32_t> head_{0};   // free-running byte counters; index = counter & (capacity-1)
  std::atomic<uint32_t> tail_{0};
};

// ---- profile -----------------------------------------------------------------------------
// Which struct (by StructDesc name) is logged at which rate. rate_hz 0: every new sample.
struct ProfileEntry {
  const char* topic;
  uint16_t rate_hz;
};
inline constexpr uint16_t kEveryNewSample = 0;
inline constexpr ProfileEntry kDefaultProfile[] = {
    // the flight core's topics (firmware/topics, topics::Hub)
    {"vehicle_attitude", 250},                // attitude estimate
    {"vehicle_attitude_setpoint", 250},
    {"vehicle_angular_velocity", 250},        // body rates (filtered gyro)
    {"sensor_combined", 250},                 // calibrated gyro/accel
    {"vehicle_rates_setpoint", 250},
    {"vehicle_torque_setpoint", 250},
    {"actuator_motors", 250},
    {"vehicle_local_position", 50},
    {"outer_loop_setpoint", 50},
    {"guidance_setpoint", 50},
    {"range_height", 50},
    {"vehicle_status", 10},
    {"failsafe_flags", 10},
    {"manual_control_setpoint", 10},
    {"hover_thrust_estimate", 10},
    {"control_allocator_status", 10},
    {"sensors_status_imu", 10},
    {"network_output", kEveryNewSample},      // one row per inference
    // published outside the Hub: the simulator's truth (SITL), a battery monitor
    {"vehicle_local_position_groundtruth", 50},
    {"battery_status", 10},
};
// The profile's rate for `topic`, or kNotInProfile.
Expected<uint16_t, Error> profile_rate(std::span<const ProfileEntry> profile, std::string_view topic);

// ---- logger ------------------------------------------------------------------------------
// A logged struct: its description, where its latest value lives (read by tick(), so it must
// be written in the producer's context or be otherwise stable while tick() runs) and a rate.
// A sample is new when its timestamp (the struct's first field) is non-zero and greater than
// the last logged one; rate_hz caps how often a new sample is logged.
struct Source {
  const StructDesc* desc = nullptr;
  const void* latest = nullptr;
  uint16_t rate_hz = 0;
};
struct Info {            // an INFO message with a string value ("sys_name" = "Canopy")
  const char* key = nullptr;
  const char* value = nullptr;
};
enum class State : uint8_t { kIdle, kRunning, kStopped };

struct Stats {
  uint32_t messages = 0;           // messages put in the ring (data, text, parameters, ...)
  uint32_t dropped_messages = 0;   // whole messages not logged because the ring was full
  uint32_t dropouts = 0;           // episodes of dropping (one DROPOUT message each)
  uint32_t sink_errors = 0;        // failed sink writes/flushes (the first one stops logging)
  uint64_t bytes_written = 0;      // bytes the sink accepted, header included
  uint32_t ring_peak = 0;          // highest ring fill seen, bytes
  uint32_t param_changes = 0;      // PARAMETER messages logged after the start
  uint32_t truncated_texts = 0;    // text() messages cut to kMaxTextBytes
  Error stop_reason = Error::kNone;
};

class Logger {
 public:
  // --- configuration (before start) ---
  Status<Error> init(std::span<uint8_t> ring_storage);
  Status<Error> add_source(const Source& source);
  // add_source with the rate the profile gives the struct's name.
  Status<Error> add_from_profile(const StructDesc& desc, const void* latest,
                                 std::span<const ProfileEntry> profile = kDefaultProfile);
  // Every parameter is logged at start(); a change (store.generation() moving) is logged as a
  // PARAMETER message from tick(). The store must outlive the logger.
  void set_params(const params::ParamStore* store) { params_ = store; }
  Status<Error> add_info(const Info& info);   // value at most kMaxTextBytes, else kTooLarge

  // --- consumer ---
  // Writes the header and the definitions straight to `sink` (which must outlive the logging),
  // then lets tick() log. Fails (and stays stopped) when the sink refuses the definitions.
  Status<Error> start(uint64_t now_us, Sink& sink);
  // Moves ring bytes to the sink (at most max_bytes), and flushes every kFlushPeriodUs.
  // A sink error stops logging: stats().stop_reason says why. Cost: one memcpy-free write per
  // contiguous run, at most two.
  void drain(uint64_t now_us, std::size_t max_bytes = SIZE_MAX);
  // Drains what is left, flushes and stops (stop_reason stays kNone unless the sink fails).
  void finish(uint64_t now_us);
  // After finish() or a sink failure: back to idle with the same sources, parameters and infos
  // (stats, sample tracks and the ring cleared), so start() can begin a new log. Only while the
  // producer is not ticking (one loop running both, or the producer stopped).
  void rearm();

  // --- producer ---
  // Samples every source that is due, logs parameter changes and a periodic SYNC. Bounded:
  // one pass over the sources (and over the parameters when they changed). No-op unless running.
  void tick(uint64_t now_us);
  // A LOGGING message (mode change, failsafe, ...): cut to kMaxTextBytes (and counted). Like tick(),
  // a no-op unless running (nothing is kept from before start()).
  void text(LogLevel level, uint64_t now_us, std::string_view message);

  State state() const { return static_cast<State>(state_.load(std::memory_order_acquire)); }
  const Stats& stats() const { return stats_; }
  std::size_t source_count() const { return source_count_; }
  const Source& source(std::size_t i) const { return sources_[i]; }

 private:
  struct Track {
    uint64_t last_ts = 0;
    uint64_t next_due = 0;
    uint32_t period_us = 0;
    bool logged_once = false;
  };
  bool push(std::span<const uint8_t> a, std::span<const uint8_t> b, uint64_t now_us);
  Status<Error> write_message(MsgType type, std::size_t body_len);   // msg_ body to sink
  Status<Error> write_parameter(std::size_t index);                  // into msg_, to sink
  std::size_t build_parameter(std::size_t index, uint8_t* out) const;
  void stop(Error reason);

  Ring ring_;
  Source sources_[kMaxSources]{};
  Track tracks_[kMaxSources]{};
  std::size_t source_count_ = 0;
  Info infos_[kMaxInfos]{};
  std::size_t info_count_ = 0;
  const params::ParamStore* params_ = nullptr;
  uint32_t param_generation_ = 0;
  bool params_retry_ = false;
  uint32_t param_bits_[params::kMaxParams]{};   // last logged value of each parameter
  Sink* sink_ = nullptr;
  std::atomic<uint8_t> state_{static_cast<uint8_t>(State::kIdle)};
  Stats stats_{};
  bool in_dropout_ = false;
  uint64_t dropout_start_us_ = 0;
  uint64_t next_sync_us_ = 0;
  uint64_t next_flush_us_ = 0;
  uint8_t msg_[kMaxMessageBytes]{};   // consumer staging (definitions)
  uint8_t data_[kMaxMessageBytes]{};  // producer staging (one message)
};

// ---- topic registry sources ---------------------------------------------------------------
// Logs the topics of a registry (topics::BasicHub or anything with kCount, kDescs[i] and
// raw(i) returning {desc, generation(), read(span)}): add() makes every topic the profile names
// a Source backed by a copy here; refresh(), called right before Logger::tick() in the same
// context, copies each topic that has news. Bounded: one pass over the logged topics.
template <typename Hub, std::size_t kMaxTopicBytes = 128>
class HubSources {
 public:
  Status<Error> add(Logger& logger, std::span<const ProfileEntry> profile = kDefaultProfile) {
    for (std::size_t i = 0; i < Hub::kCount; ++i) {
      const StructDesc& desc = *Hub::kDescs[i];
      if (!profile_rate(profile, desc.name)) continue;   // not in the profile: not logged
      if (desc.size > kMaxTopicBytes || count_ >= kMaxSources) return unexpected(Error::kTooLarge);
      if (const auto r = logger.add_from_profile(desc, copies_[count_], profile); !r) return r;
      hub_index_[count_++] = i;
    }
    return {};
  }
  void refresh(const Hub& hub) {
    for (std::size_t s = 0; s < count_; ++s) {
      const auto raw = hub.raw(hub_index_[s]);
      if (raw.generation() == generation_[s]) continue;   // nothing new: the last copy stays
      alignas(8) std::byte tmp[kMaxTopicBytes];
      const uint32_t g = raw.read(std::span<std::byte>(tmp, kMaxTopicBytes));
      if (g == 0) continue;   // torn by an interrupt's publish: next time
      std::memcpy(copies_[s], tmp, raw.desc->size);
      generation_[s] = g;
    }
  }
  std::size_t count() const { return count_; }

 private:
  std::size_t count_ = 0;
  std::size_t hub_index_[kMaxSources]{};
  uint32_t generation_[kMaxSources]{};
  alignas(8) std::byte copies_[kMaxSources][kMaxTopicBytes]{};
};

}  // namespace canopy::ulog

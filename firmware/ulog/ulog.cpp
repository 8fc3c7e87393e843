// ulog: see ulog.hpp.
#include "firmware/ulog/ulog.hpp"

#include <cstring>

namespace canopy::ulog {
namespace {

constexpr std::size_t kTimestampBytes = sizeof(uint64_t);
constexpr std::size_t kMsgIdBytes = sizeof(uint16_t);
constexpr std::size_t kMaxKeyBytes = UINT8_MAX;   // INFO/PARAMETER key_len is a uint8

void put_u16(uint8_t* p, uint16_t v) { std::memcpy(p, &v, sizeof v); }
void put_u64(uint8_t* p, uint64_t v) { std::memcpy(p, &v, sizeof v); }

void put_header(uint8_t* p, MsgType type, std::size_t body_len) {
  put_u16(p, static_cast<uint16_t>(body_len));
  p[2] = static_cast<uint8_t>(type);
}

bool name_ok(const char* s) {
  if (s == nullptr || s[0] == '\0') return false;
  for (std::size_t i = 0; i < kMaxNameBytes; ++i) {
    const char c = s[i];
    if (c == '\0') return true;
    const bool ok = (c >= 'a' && c <= 'z') || (c >= 'A' && c <= 'Z') || (c >= '0' && c <= '9') || c == '_';
    if (!ok) return false;
  }
  return false;   // longer than kMaxNameBytes
}

// Appends text to out at *pos; false when it does not fit.
bool append(std::span<char> out, std::size_t* pos, std::string_view s) {
  if (s.size() > out.size() - *pos) return false;
  std::memcpy(out.data() + *pos, s.data(), s.size());
  *pos += s.size();
  return true;
}
bool append_uint(std::span<char> out, std::size_t* pos, uint32_t v) {
  char digits[10];
  std::size_t n = 0;
  do {
    digits[n++] = static_cast<char>('0' + v % 10u);
    v /= 10u;
  } while (v != 0u && n < sizeof digits);
  if (n > out.size() - *pos) return false;
  for (std::size_t i = 0; i < n; ++i) out[*pos + i] = digits[n - 1 - i];
  *pos += n;
  return true;
}

std::size_t bounded_strlen(const char* s, std::size_t max) {
  std::size_t n = 0;
  while (n < max && s[n] != '\0') ++n;
  return n;
}

}  // namespace

const char* to_string(Error e) {
  switch (e) {
    case Error::kNone: return "none";
    case Error::kBadStruct: return "bad struct description";
    case Error::kTooLarge: return "message too large";
    case Error::kTooManySources: return "too many sources";
    case Error::kNotInProfile: return "topic not in the logging profile";
    case Error::kBadRing: return "ring storage not a power of two or too small";
    case Error::kNotIdle: return "logger already started";
    case Error::kSinkFull: return "log storage full";
    case Error::kSinkIo: return "log write failed";
    case Error::kSinkClosed: return "log sink not open";
  }
  return "unknown";
}

const char* type_name(FieldType t) {
  switch (t) {
    case FieldType::kUint8: return "uint8_t";
    case FieldType::kInt8: return "int8_t";
    case FieldType::kUint16: return "uint16_t";
    case FieldType::kInt16: return "int16_t";
    case FieldType::kUint32: return "uint32_t";
    case FieldType::kInt32: return "int32_t";
    case FieldType::kUint64: return "uint64_t";
    case FieldType::kInt64: return "int64_t";
    case FieldType::kFloat: return "float";
    case FieldType::kDouble: return "double";
    case FieldType::kBool: return "bool";
    case FieldType::kChar: return "char";
  }
  return "?";
}

std::size_t type_size(FieldType t) {
  switch (t) {
    case FieldType::kUint8: case FieldType::kInt8: case FieldType::kBool: case FieldType::kChar: return 1;
    case FieldType::kUint16: case FieldType::kInt16: return 2;
    case FieldType::kUint32: case FieldType::kInt32: case FieldType::kFloat: return 4;
    case FieldType::kUint64: case FieldType::kInt64: case FieldType::kDouble: return 8;
  }
  return 0;
}

Status<Error> validate(const StructDesc& d) {
  if (!name_ok(d.name) || d.fields == nullptr || d.field_count == 0) return unexpected(Error::kBadStruct);
  const FieldDesc& first = d.fields[0];
  if (first.name == nullptr || std::string_view(first.name) != "timestamp" || first.type != FieldType::kUint64 ||
      first.array_len != 1 || first.offset != 0)
    return unexpected(Error::kBadStruct);
  std::size_t end = 0;
  for (std::size_t i = 0; i < d.field_count; ++i) {
    const FieldDesc& f = d.fields[i];
    if (!name_ok(f.name) || f.array_len == 0 || f.offset < end || type_size(f.type) == 0) return unexpected(Error::kBadStruct);
    end = f.offset + type_size(f.type) * f.array_len;
    if (end > d.size) return unexpected(Error::kBadStruct);
  }
  if (end > kMaxDataBytes) return unexpected(Error::kTooLarge);
  return {};
}

std::size_t logged_size(const StructDesc& d) {
  const FieldDesc& last = d.fields[d.field_count - 1];
  return last.offset + type_size(last.type) * last.array_len;
}

Expected<std::size_t, Error> format_text(const StructDesc& d, std::span<char> out) {
  if (const auto v = validate(d); !v) return unexpected(v.error());
  std::size_t pos = 0;
  bool ok = append(out, &pos, d.name) && append(out, &pos, ":");
  std::size_t cursor = 0;
  uint32_t padding = 0;
  for (std::size_t i = 0; ok && i < d.field_count; ++i) {
    const FieldDesc& f = d.fields[i];
    if (f.offset > cursor) {   // a hole in the C struct: logged as bytes nobody reads
      ok = append(out, &pos, "uint8_t[") && append_uint(out, &pos, static_cast<uint32_t>(f.offset - cursor)) &&
           append(out, &pos, "] _padding") && append_uint(out, &pos, padding++) && append(out, &pos, ";");
    }
    ok = ok && append(out, &pos, type_name(f.type));
    if (ok && f.array_len > 1)
      ok = append(out, &pos, "[") && append_uint(out, &pos, f.array_len) && append(out, &pos, "]");
    ok = ok && append(out, &pos, " ") && append(out, &pos, f.name) && append(out, &pos, ";");
    cursor = f.offset + type_size(f.type) * f.array_len;
  }
  if (!ok) return unexpected(Error::kTooLarge);
  return pos;
}

Expected<uint16_t, Error> profile_rate(std::span<const ProfileEntry> profile, std::string_view topic) {
  for (const ProfileEntry& e : profile)
    if (topic == e.topic) return e.rate_hz;
  return unexpected(Error::kNotInProfile);
}

// ---- ring --------------------------------------------------------------------------------
Status<Error> Ring::init(std::span<uint8_t> storage) {
  if (storage.size() < kMinRingBytes || !std::has_single_bit(storage.size()) || storage.size() > (1u << 30))
    return unexpected(Error::kBadRing);
  buf_ = storage.data();
  capacity_ = static_cast<uint32_t>(storage.size());
  head_.store(0, std::memory_order_relaxed);
  tail_.store(0, std::memory_order_relaxed);
  return {};
}

bool Ring::push(std::span<const uint8_t> a, std::span<const uint8_t> b) {
  const uint32_t head = head_.load(std::memory_order_relaxed);
  const uint32_t tail = tail_.load(std::memory_order_acquire);
  const std::size_t total = a.size() + b.size();
  if (total > capacity_ - (head - tail)) return false;
  const uint32_t mask = capacity_ - 1;
  uint32_t at = head;
  for (const std::span<const uint8_t> part : {a, b}) {
    if (part.empty()) continue;   // memcpy from an empty span's nullptr is undefined
    const uint32_t idx = at & mask;
    const std::size_t first = part.size() < capacity_ - idx ? part.size() : capacity_ - idx;
    std::memcpy(buf_ + idx, part.data(), first);
    std::memcpy(buf_, part.data() + first, part.size() - first);
    at += static_cast<uint32_t>(part.size());
  }
  head_.store(at, std::memory_order_release);
  return true;
}

std::span<const uint8_t> Ring::peek() const {
  const uint32_t tail = tail_.load(std::memory_order_relaxed);
  const uint32_t head = head_.load(std::memory_order_acquire);
  const uint32_t idx = tail & (capacity_ - 1);
  const uint32_t avail = head - tail;
  const uint32_t run = avail < capacity_ - idx ? avail : capacity_ - idx;
  return {buf_ + idx, run};
}

void Ring::pop(std::size_t n) {
  tail_.store(tail_.load(std::memory_order_relaxed) + static_cast<uint32_t>(n), std::memory_order_release);
}

// ---- logger: configuration ----------------------------------------------------------------
Status<Error> Logger::init(std::span<uint8_t> ring_storage) {
  if (state() != State::kIdle) return unexpected(Error::kNotIdle);
  return ring_.init(ring_storage);
}

Status<Error> Logger::add_source(const Source& s) {
  if (state() != State::kIdle) return unexpected(Error::kNotIdle);
  if (s.desc == nullptr || s.latest == nullptr) return unexpected(Error::kBadStruct);
  if (const auto v = validate(*s.desc); !v) return unexpected(v.error());
  // The FORMAT text must fit one message; msg_ is free until start().
  if (const auto f = format_text(*s.desc, {reinterpret_cast<char*>(msg_), kMaxMessageBytes - kMsgHeaderBytes}); !f)
    return unexpected(f.error());
  if (source_count_ >= kMaxSources) return unexpected(Error::kTooManySources);
  sources_[source_count_] = s;
  tracks_[source_count_] = Track{};
  tracks_[source_count_].period_us = s.rate_hz == kEveryNewSample ? 0u : kUsPerS / s.rate_hz;
  ++source_count_;
  return {};
}

Status<Error> Logger::add_from_profile(const StructDesc& desc, const void* latest,
                                       std::span<const ProfileEntry> profile) {
  const auto rate = profile_rate(profile, desc.name != nullptr ? desc.name : "");
  if (!rate) return unexpected(rate.error());
  return add_source(Source{&desc, latest, *rate});
}

Status<Error> Logger::add_info(const Info& info) {
  if (state() != State::kIdle) return unexpected(Error::kNotIdle);
  if (!name_ok(info.key) || info.value == nullptr) return unexpected(Error::kBadStruct);
  if (bounded_strlen(info.value, kMaxTextBytes + 1) > kMaxTextBytes) return unexpected(Error::kTooLarge);
  if (info_count_ >= kMaxInfos) return unexpected(Error::kTooManySources);
  infos_[info_count_++] = info;
  return {};
}

// ---- logger: consumer ----------------------------------------------------------------------
void Logger::stop(Error reason) {
  if (reason != Error::kNone) stats_.sink_errors++;
  if (stats_.stop_reason == Error::kNone) stats_.stop_reason = reason;
  state_.store(static_cast<uint8_t>(State::kStopped), std::memory_order_release);
}

Status<Error> Logger::write_message(MsgType type, std::size_t body_len) {
  put_header(msg_, type, body_len);
  const auto w = sink_->write({msg_, kMsgHeaderBytes + body_len});
  if (w) stats_.bytes_written += kMsgHeaderBytes + body_len;
  return w;
}

std::size_t Logger::build_parameter(std::size_t index, uint8_t* out) const {
  // PARAMETER: uint8 key_len, char key["<type> <name>"], value (int32_t or float, 4 bytes).
  const params::ParamDef& def = params_->def(index);
  const bool is_float = def.type == params::Type::kFloat;
  const char* type = is_float ? "float " : "int32_t ";
  const std::size_t tn = std::strlen(type);
  const std::size_t nn = bounded_strlen(def.name, params::kMaxNameLength);
  const std::size_t key_len = tn + nn;
  out[0] = static_cast<uint8_t>(key_len);
  std::memcpy(out + 1, type, tn);
  std::memcpy(out + 1 + tn, def.name, nn);
  const params::Handle h{static_cast<uint16_t>(index)};
  uint32_t bits = 0;
  if (is_float) {
    const float f = params_->get_float(h);
    std::memcpy(&bits, &f, sizeof bits);
  } else {
    const int32_t i = params_->get_int(h);
    std::memcpy(&bits, &i, sizeof bits);
  }
  std::memcpy(out + 1 + key_len, &bits, sizeof bits);
  return 1 + key_len + sizeof bits;
}

Status<Error> Logger::start(uint64_t now_us, Sink& sink) {
  if (state() != State::kIdle) return unexpected(Error::kNotIdle);
  if (ring_.capacity() == 0) return unexpected(Error::kBadRing);
  sink_ = &sink;
  // Header: magic, version, start timestamp.
  uint8_t header[kFileHeaderBytes];
  std::memcpy(header, kFileMagic.data(), kFileMagic.size());
  header[kFileMagic.size()] = kFileVersion;
  put_u64(header + kFileMagic.size() + 1, now_us);
  Status<Error> w = sink.write(header);
  if (w) stats_.bytes_written += sizeof header;
  // FLAG_BITS: no compat/incompat flags, no appended data.
  if (w) {
    std::memset(msg_ + kMsgHeaderBytes, 0, kFlagBitsBytes);
    w = write_message(MsgType::kFlagBits, kFlagBitsBytes);
  }
  // INFO: uint8 key_len, key "char[N] name", value.
  for (std::size_t i = 0; w && i < info_count_; ++i) {
    char key[kMaxKeyBytes + 1];
    std::size_t klen = 0;
    const std::size_t vlen = bounded_strlen(infos_[i].value, kMaxTextBytes);
    const bool ok = append(key, &klen, "char[") && append_uint(key, &klen, static_cast<uint32_t>(vlen)) &&
                    append(key, &klen, "] ") && append(key, &klen, infos_[i].key) && klen <= kMaxKeyBytes;
    if (!ok) {
      w = unexpected(Error::kTooLarge);
      break;
    }
    uint8_t* body = msg_ + kMsgHeaderBytes;
    body[0] = static_cast<uint8_t>(klen);
    std::memcpy(body + 1, key, klen);
    std::memcpy(body + 1 + klen, infos_[i].value, vlen);
    w = write_message(MsgType::kInfo, 1 + klen + vlen);
  }
  // FORMAT per source (sizes were checked by add_source).
  for (std::size_t i = 0; w && i < source_count_; ++i) {
    const auto n = format_text(*sources_[i].desc,
                               {reinterpret_cast<char*>(msg_ + kMsgHeaderBytes), kMaxMessageBytes - kMsgHeaderBytes});
    w = n ? write_message(MsgType::kFormat, *n) : Status<Error>(unexpected(n.error()));
  }
  // PARAMETER per parameter, remembered so tick() logs only changes.
  if (params_ != nullptr) {
    const std::size_t count = params_->size() < params::kMaxParams ? params_->size() : params::kMaxParams;
    for (std::size_t i = 0; w && i < count; ++i) {
      const std::size_t n = build_parameter(i, msg_ + kMsgHeaderBytes);
      std::memcpy(&param_bits_[i], msg_ + kMsgHeaderBytes + n - sizeof(uint32_t), sizeof(uint32_t));
      w = write_message(MsgType::kParameter, n);
    }
    param_generation_ = params_->generation();
  }
  // ADD_LOGGED_MSG: uint8 multi_id, uint16 msg_id (= source index), name.
  for (std::size_t i = 0; w && i < source_count_; ++i) {
    uint8_t* body = msg_ + kMsgHeaderBytes;
    body[0] = 0;
    put_u16(body + 1, static_cast<uint16_t>(i));
    const std::size_t nn = std::strlen(sources_[i].desc->name);
    std::memcpy(body + 3, sources_[i].desc->name, nn);
    w = write_message(MsgType::kAddLogged, 3 + nn);
  }
  if (!w) {
    stop(w.error());
    return w;
  }
  next_sync_us_ = now_us + kSyncPeriodUs;
  next_flush_us_ = now_us + kFlushPeriodUs;
  state_.store(static_cast<uint8_t>(State::kRunning), std::memory_order_release);
  return {};
}

void Logger::drain(uint64_t now_us, std::size_t max_bytes) {
  if (state() != State::kRunning) return;
  for (int run = 0; run < 2 && max_bytes > 0; ++run) {   // at most two runs: before and after the wrap
    std::span<const uint8_t> bytes = ring_.peek();
    if (bytes.empty()) break;
    if (bytes.size() > max_bytes) bytes = bytes.first(max_bytes);
    if (const auto w = sink_->write(bytes); !w) {
      stop(w.error());
      return;
    }
    stats_.bytes_written += bytes.size();
    ring_.pop(bytes.size());
    max_bytes -= bytes.size();
  }
  if (now_us >= next_flush_us_) {
    next_flush_us_ = now_us + kFlushPeriodUs;
    if (const auto f = sink_->flush(); !f) stop(f.error());
  }
}

void Logger::finish(uint64_t now_us) {
  if (state() != State::kRunning) return;
  drain(now_us);
  drain(now_us);   // a full ring needs two passes when the producer refilled it meanwhile
  if (state() != State::kRunning) return;
  if (const auto f = sink_->flush(); !f) {
    stop(f.error());
    return;
  }
  stop(Error::kNone);
}

void Logger::rearm() {
  if (state() == State::kRunning) return;
  ring_.clear();
  for (std::size_t i = 0; i < source_count_; ++i) {
    const uint32_t period = tracks_[i].period_us;
    tracks_[i] = Track{};
    tracks_[i].period_us = period;
  }
  stats_ = Stats{};
  in_dropout_ = false;
  params_retry_ = false;
  sink_ = nullptr;
  state_.store(static_cast<uint8_t>(State::kIdle), std::memory_order_release);
}

// ---- logger: producer ----------------------------------------------------------------------
bool Logger::push(std::span<const uint8_t> a, std::span<const uint8_t> b, uint64_t now_us) {
  if (in_dropout_) {
    // DROPOUT: uint16 duration in ms, written before the first message after the gap.
    const uint64_t ms = (now_us - dropout_start_us_) / kUsPerMs;
    uint8_t o[kMsgHeaderBytes + sizeof(uint16_t)];
    put_header(o, MsgType::kDropout, sizeof(uint16_t));
    put_u16(o + kMsgHeaderBytes, ms > kMaxDropoutMs ? kMaxDropoutMs : static_cast<uint16_t>(ms));
    if (ring_.push(o)) {
      in_dropout_ = false;
      stats_.messages++;
    }
  }
  if (in_dropout_ || !ring_.push(a, b)) {
    stats_.dropped_messages++;
    if (!in_dropout_) {
      in_dropout_ = true;
      dropout_start_us_ = now_us;
      stats_.dropouts++;
    }
    return false;
  }
  stats_.messages++;
  const std::size_t used = ring_.used();
  if (used > stats_.ring_peak) stats_.ring_peak = static_cast<uint32_t>(used);
  return true;
}

void Logger::tick(uint64_t now_us) {
  if (state() != State::kRunning) return;
  for (std::size_t i = 0; i < source_count_; ++i) {
    const Source& s = sources_[i];
    Track& t = tracks_[i];
    uint64_t ts = 0;
    std::memcpy(&ts, s.latest, kTimestampBytes);
    if (ts == 0) continue;                             // never published yet
    if (t.logged_once && ts <= t.last_ts) continue;   // no news (or a clock that went back)
    if (t.logged_once && ts < t.next_due) continue;   // news, but not due at this rate
    const std::size_t n = logged_size(*s.desc);
    put_header(data_, MsgType::kData, kMsgIdBytes + n);
    put_u16(data_ + kMsgHeaderBytes, static_cast<uint16_t>(i));
    push({data_, kMsgHeaderBytes + kMsgIdBytes}, {static_cast<const uint8_t*>(s.latest), n}, now_us);
    // Keep the average rate: the next slot follows the last one unless the source lagged.
    t.next_due = (t.logged_once && ts - t.next_due < t.period_us) ? t.next_due + t.period_us : ts + t.period_us;
    t.last_ts = ts;
    t.logged_once = true;
  }
  if (params_ != nullptr && (params_retry_ || params_->generation() != param_generation_)) {
    param_generation_ = params_->generation();
    params_retry_ = false;
    const std::size_t count = params_->size() < params::kMaxParams ? params_->size() : params::kMaxParams;
    for (std::size_t i = 0; i < count; ++i) {
      const std::size_t n = build_parameter(i, data_ + kMsgHeaderBytes);
      uint32_t bits = 0;
      std::memcpy(&bits, data_ + kMsgHeaderBytes + n - sizeof bits, sizeof bits);
      if (bits == param_bits_[i]) continue;
      put_header(data_, MsgType::kParameter, n);
      if (push({data_, kMsgHeaderBytes + n}, {}, now_us)) {
        param_bits_[i] = bits;
        stats_.param_changes++;
      } else {
        params_retry_ = true;   // the ring was full: scan again on the next tick
      }
    }
  }
  if (now_us >= next_sync_us_) {
    uint8_t sync[kMsgHeaderBytes + kSyncMagic.size()];
    put_header(sync, MsgType::kSync, kSyncMagic.size());
    std::memcpy(sync + kMsgHeaderBytes, kSyncMagic.data(), kSyncMagic.size());
    if (push(sync, {}, now_us)) next_sync_us_ = now_us + kSyncPeriodUs;
  }
}

void Logger::text(LogLevel level, uint64_t now_us, std::string_view message) {
  if (state() != State::kRunning) return;
  // LOGGING: uint8 log_level, uint64 timestamp, message.
  const std::size_t n = message.size() < kMaxTextBytes ? message.size() : kMaxTextBytes;
  if (n < message.size()) stats_.truncated_texts++;
  uint8_t head[kMsgHeaderBytes + 1 + kTimestampBytes];
  put_header(head, MsgType::kLogging, 1 + kTimestampBytes + n);
  head[kMsgHeaderBytes] = static_cast<uint8_t>(level);
  put_u64(head + kMsgHeaderBytes + 1, now_us);
  push(head, {reinterpret_cast<const uint8_t*>(message.data()), n}, now_us);
}

}  // namespace canopy::ulog

#include "drivers/hil/hil.hpp"

#include <cstring>

namespace canopy::hil {
namespace {
constexpr uint8_t kModeCount = 5;
constexpr uint8_t kAuxMag = 1u << 0;
constexpr uint8_t kAuxRange = 1u << 1;
constexpr uint8_t kAuxFlow = 1u << 2;
constexpr uint8_t kAuxAll = kAuxMag | kAuxRange | kAuxFlow;

uint8_t checksum(std::span<const uint8_t> bytes) {
  uint8_t sum = 0;
  for (uint8_t b : bytes) sum = static_cast<uint8_t>(sum + b);
  return static_cast<uint8_t>(~sum);
}
void put_u64(uint8_t* p, uint64_t v) {
  for (int i = 0; i < 8; ++i) p[i] = static_cast<uint8_t>(v >> (8 * i));
}
uint64_t get_u64(const uint8_t* p) {
  uint64_t v = 0;
  for (int i = 0; i < 8; ++i) v |= uint64_t{p[i]} << (8 * i);
  return v;
}
void put_f32(uint8_t* p, float f) {
  uint32_t u = 0;
  std::memcpy(&u, &f, 4);
  for (int i = 0; i < 4; ++i) p[i] = static_cast<uint8_t>(u >> (8 * i));
}
float get_f32(const uint8_t* p) {
  uint32_t u = 0;
  for (int i = 0; i < 4; ++i) u |= uint32_t{p[i]} << (8 * i);
  float f = 0.0f;
  std::memcpy(&f, &u, 4);
  return f;
}
}  // namespace

void encode(const Sample& s, std::span<uint8_t, kSampleBytes> out) {
  uint8_t* p = out.data();
  p[0] = kSync;
  p[1] = kSampleTag;
  put_u64(p + 2, s.t_us);
  for (int i = 0; i < 3; ++i) put_f32(p + 10 + 4 * i, s.gyro_rad_s[i]);
  for (int i = 0; i < 3; ++i) put_f32(p + 22 + 4 * i, s.accel_m_s2[i]);
  put_f32(p + 34, s.sticks.roll);
  put_f32(p + 38, s.sticks.pitch);
  put_f32(p + 42, s.sticks.yaw);
  put_f32(p + 46, s.sticks.throttle);
  p[50] = static_cast<uint8_t>(s.sticks.mode);
  p[51] = s.sticks.arm ? 1 : 0;
  p[52] = checksum(out.first(kSampleBytes - 1));
}

void encode(const Motors& m, std::span<uint8_t, kMotorsBytes> out) {
  uint8_t* p = out.data();
  p[0] = kSync;
  p[1] = kMotorsTag;
  put_u64(p + 2, m.t_us);
  for (std::size_t i = 0; i < kHilMotors; ++i) put_f32(p + 10 + 4 * i, m.output[i]);
  p[26] = m.armed ? 1 : 0;
  p[27] = checksum(out.first(kMotorsBytes - 1));
}

bool decode(std::span<const uint8_t, kMotorsBytes> in, Motors& out) {
  const uint8_t* p = in.data();
  if (p[0] != kSync || p[1] != kMotorsTag || p[27] != checksum(in.first(kMotorsBytes - 1))) {
    return false;
  }
  out.t_us = get_u64(p + 2);
  for (std::size_t i = 0; i < kHilMotors; ++i) out.output[i] = get_f32(p + 10 + 4 * i);
  out.armed = p[26] != 0;
  return true;
}

void encode(const Aux& a, std::span<uint8_t, kAuxBytes> out) {
  uint8_t* p = out.data();
  p[0] = kSync;
  p[1] = kAuxTag;
  p[2] = static_cast<uint8_t>((a.has_mag ? kAuxMag : 0) | (a.has_range ? kAuxRange : 0) |
                              (a.has_flow ? kAuxFlow : 0));
  put_u64(p + 3, a.mag.timestamp_us);
  for (int i = 0; i < 3; ++i) put_f32(p + 11 + 4 * i, a.mag.field_gauss[i]);
  put_u64(p + 23, a.range.timestamp_us);
  put_f32(p + 31, a.range.range_m);
  p[35] = a.range.valid ? 1 : 0;
  put_u64(p + 36, a.flow.timestamp_us);
  put_f32(p + 44, a.flow.integration_interval_s);
  for (int i = 0; i < 2; ++i) put_f32(p + 48 + 4 * i, a.flow.flow_integral_rad[i]);
  for (int i = 0; i < 2; ++i) put_f32(p + 56 + 4 * i, a.flow.gyro_integral_rad[i]);
  p[64] = a.flow.quality;
  p[65] = checksum(out.first(kAuxBytes - 1));
}

void encode_query(std::span<uint8_t, kQueryBytes> out) {
  out[0] = kSync;
  out[1] = kQueryTag;
  out[2] = checksum(out.first(kQueryBytes - 1));
}

void encode_frame(uint32_t bytes, std::span<uint8_t, kFrameBytes> out) {
  out[0] = kSync;
  out[1] = kFrameTag;
  for (int i = 0; i < 4; ++i) out[2 + i] = static_cast<uint8_t>(bytes >> (8 * i));
  out[6] = checksum(out.first(kFrameBytes - 1));
}

void encode(const NetworkOutput& n, std::span<uint8_t, kNetworkBytes> out) {
  uint8_t* p = out.data();
  p[0] = kSync;
  p[1] = kNetworkTag;
  put_u64(p + 2, n.frame_us);
  for (std::size_t i = 0; i < kNetworkOutputs; ++i) put_f32(p + 10 + 4 * i, n.v[i]);
  p[38] = n.result;
  p[39] = checksum(out.first(kNetworkBytes - 1));
}

bool decode(std::span<const uint8_t, kNetworkBytes> in, NetworkOutput& out) {
  const uint8_t* p = in.data();
  if (p[0] != kSync || p[1] != kNetworkTag || p[39] != checksum(in.first(kNetworkBytes - 1))) return false;
  out.frame_us = get_u64(p + 2);
  for (std::size_t i = 0; i < kNetworkOutputs; ++i) out.v[i] = get_f32(p + 10 + 4 * i);
  out.result = p[38];
  return true;
}

std::size_t cli_frame_bytes(uint8_t len) { return len >= 1 && len <= kCliMaxChars ? 3u + len + 1u : 0; }
std::size_t text_frame_bytes(uint8_t len) { return len >= 1 && len <= kTextMaxChars ? 3u + len + 1u : 0; }

namespace {
std::size_t encode_chars(uint8_t tag, std::string_view text, std::span<uint8_t> out) {
  uint8_t* p = out.data();
  p[0] = kSync;
  p[1] = tag;
  p[2] = static_cast<uint8_t>(text.size());
  for (std::size_t i = 0; i < text.size(); ++i) p[3 + i] = static_cast<uint8_t>(text[i]);
  const std::size_t n = 3 + text.size();
  p[n] = checksum(out.first(n));
  return n + 1;
}
}  // namespace

std::size_t encode_cli(std::string_view line, std::span<uint8_t, kCliMaxBytes> out) {
  if (line.empty() || line.size() > kCliMaxChars) return 0;
  return encode_chars(kCliTag, line, out);
}

std::size_t encode_text(std::string_view text, std::span<uint8_t, kTextMaxBytes> out) {
  if (text.empty() || text.size() > kTextMaxChars) return 0;
  return encode_chars(kTextTag, text, out);
}

bool decode_text(std::span<const uint8_t> in, std::string_view& text) {
  if (in.size() < 4 || in[0] != kSync || in[1] != kTextTag || text_frame_bytes(in[2]) != in.size()) return false;
  if (in[in.size() - 1] != checksum(in.first(in.size() - 1))) return false;
  text = std::string_view(reinterpret_cast<const char*>(in.data() + 3), in[2]);
  return true;
}

std::size_t SampleParser::expected() const {
  switch (buf_[1]) {
    case kSampleTag: return kSampleBytes;
    case kAuxTag: return kAuxBytes;
    case kQueryTag: return kQueryBytes;
    case kFrameTag: return kFrameBytes;
    case kCliTag: return n_ < 3 ? 3 : cli_frame_bytes(buf_[2]);
    default: return 0;
  }
}

bool SampleParser::push(uint8_t b) {
  if (n_ == 0 && b != kSync) return false;
  buf_[n_++] = b;
  if ((n_ == 2 || (n_ == 3 && buf_[1] == kCliTag)) && expected() == 0) {   // unknown tag, bad length
    ++bad_;
    n_ = (b == kSync) ? 1 : 0;
    return false;
  }
  if (n_ < 2 || n_ < expected()) return false;
  const std::size_t len = n_;
  n_ = 0;
  const uint8_t* p = buf_.data();
  if (p[len - 1] != checksum(std::span<const uint8_t>(buf_).first(len - 1))) {
    ++bad_;
    return false;
  }
  if (p[1] == kQueryTag) {
    query_ready_ = true;
    return false;
  }
  if (p[1] == kCliTag) {
    cli_len_ = p[2];
    for (std::size_t i = 0; i < cli_len_; ++i) cli_[i] = static_cast<char>(p[3 + i]);
    cli_ready_ = true;
    return false;
  }
  if (p[1] == kFrameTag) {
    frame_bytes_ = uint32_t{p[2]} | uint32_t{p[3]} << 8 | uint32_t{p[4]} << 16 | uint32_t{p[5]} << 24;
    frame_ready_ = true;
    return false;
  }
  if (p[1] == kAuxTag) {
    if ((p[2] & ~kAuxAll) != 0) {
      ++bad_;
      return false;
    }
    aux_.has_mag = (p[2] & kAuxMag) != 0;
    aux_.has_range = (p[2] & kAuxRange) != 0;
    aux_.has_flow = (p[2] & kAuxFlow) != 0;
    aux_.mag.timestamp_us = get_u64(p + 3);
    for (int i = 0; i < 3; ++i) aux_.mag.field_gauss[i] = get_f32(p + 11 + 4 * i);
    aux_.range.timestamp_us = get_u64(p + 23);
    aux_.range.range_m = get_f32(p + 31);
    aux_.range.valid = p[35] != 0;
    aux_.flow.timestamp_us = get_u64(p + 36);
    aux_.flow.integration_interval_s = get_f32(p + 44);
    for (int i = 0; i < 2; ++i) aux_.flow.flow_integral_rad[i] = get_f32(p + 48 + 4 * i);
    for (int i = 0; i < 2; ++i) aux_.flow.gyro_integral_rad[i] = get_f32(p + 56 + 4 * i);
    aux_.flow.quality = p[64];
    aux_ready_ = true;
    return false;
  }
  if (p[50] >= kModeCount) {
    ++bad_;
    return false;
  }
  sample_.t_us = get_u64(p + 2);
  for (int i = 0; i < 3; ++i) sample_.gyro_rad_s[i] = get_f32(p + 10 + 4 * i);
  for (int i = 0; i < 3; ++i) sample_.accel_m_s2[i] = get_f32(p + 22 + 4 * i);
  sample_.sticks.roll = get_f32(p + 34);
  sample_.sticks.pitch = get_f32(p + 38);
  sample_.sticks.yaw = get_f32(p + 42);
  sample_.sticks.throttle = get_f32(p + 46);
  sample_.sticks.mode = static_cast<hal::ModeSwitch>(p[50]);
  sample_.sticks.arm = p[51] != 0;
  sample_.sticks.timestamp_us = sample_.t_us;
  return true;
}

bool SampleParser::take_aux(Aux& out) {
  if (!aux_ready_) return false;
  aux_ready_ = false;
  out = aux_;
  return true;
}

bool SampleParser::take_frame(uint32_t& bytes) {
  if (!frame_ready_) return false;
  frame_ready_ = false;
  bytes = frame_bytes_;
  return true;
}

bool SampleParser::take_cli(std::string_view& line) {
  if (!cli_ready_) return false;
  cli_ready_ = false;
  line = std::string_view(cli_.data(), cli_len_);
  return true;
}

bool CliConsole::push_line(std::string_view line) {
  if (line.size() + 1 > kRxCapacity - (rx_head_ - rx_tail_)) {
    ++rx_dropped_;
    return false;
  }
  for (char c : line) rx_[rx_head_++ % kRxCapacity] = c;
  rx_[rx_head_++ % kRxCapacity] = '\r';
  return true;
}

std::size_t CliConsole::read(std::span<char> out) {
  std::size_t n = 0;
  while (n < out.size() && rx_tail_ != rx_head_) out[n++] = rx_[rx_tail_++ % kRxCapacity];
  return n;
}

void CliConsole::write(std::span<const char> text) {
  for (char c : text) {
    if (tx_head_ - tx_tail_ == kTxCapacity) {
      ++tx_dropped_;
      continue;
    }
    tx_[tx_head_++ % kTxCapacity] = c;
  }
}

std::size_t CliConsole::take_output(std::span<char> out) {
  std::size_t n = 0;
  while (n < out.size() && tx_tail_ != tx_head_) out[n++] = tx_[tx_tail_++ % kTxCapacity];
  return n;
}

std::size_t CliConsole::take_text(std::span<uint8_t, kTextMaxBytes> out) {
  char chunk[kTextMaxChars];
  const std::size_t n = take_output(chunk);
  return n == 0 ? 0 : encode_text(std::string_view(chunk, n), out);
}

bool SampleParser::take_query() {
  const bool q = query_ready_;
  query_ready_ = false;
  return q;
}

hal::ReadStatus Devices::Imu::read(hal::ImuSample& out) {
  if (!fresh) return hal::ReadStatus::kNoData;
  fresh = false;
  out = sample;
  return hal::ReadStatus::kNew;
}

namespace {
template <typename T>
hal::ReadStatus take(const T& sample, bool& fresh, T& out) {
  if (!fresh) return hal::ReadStatus::kNoData;
  fresh = false;
  out = sample;
  return hal::ReadStatus::kNew;
}
}  // namespace
hal::ReadStatus Devices::Mag::read(hal::MagSample& out) { return take(sample, fresh, out); }
hal::ReadStatus Devices::Range::read(hal::RangeSample& out) { return take(sample, fresh, out); }
hal::ReadStatus Devices::Flow::read(hal::FlowSample& out) { return take(sample, fresh, out); }

hal::ReadStatus Devices::Pilot::read(hal::PilotSticks& out) {
  if (!fresh) return hal::ReadStatus::kNoData;
  fresh = false;
  out = sticks;
  return hal::ReadStatus::kNew;
}

void Devices::Esc::write(const hal::MotorCommand& cmd) {
  last = cmd;
  if (forward_ != nullptr) forward_->write(cmd);
}

void Devices::Clock::set(uint64_t t) {
  if (busy_until_ > t) {
    ++late_steps_;
    if (busy_until_ - t > max_late_us_) max_late_us_ = busy_until_ - t;
    t = busy_until_;
  }
  if (t > t_) t_ = t;
}

void Devices::apply(const Sample& s) {
  clock.set(s.t_us);
  imu.sample.timestamp_us = s.t_us;
  imu.sample.gyro_rad_s = s.gyro_rad_s;
  imu.sample.accel_m_s2 = s.accel_m_s2;
  imu.sample.integration_interval_s =
      imu.last_t_ == 0 ? 0.0f : static_cast<float>(s.t_us - imu.last_t_) * 1e-6f;
  imu.last_t_ = s.t_us;
  imu.fresh = true;
  pilot.sticks = s.sticks;
  pilot.fresh = true;
}

void Devices::apply(const Aux& a) {
  if (a.has_mag) {
    mag.sample = a.mag;
    mag.fresh = true;
  }
  if (a.has_range) {
    range.sample = a.range;
    range.fresh = true;
  }
  if (a.has_flow) {
    flow.sample = a.flow;
    flow.fresh = true;
  }
}

Motors Devices::motors() const {
  Motors m;
  m.t_us = clock.now_us();
  for (std::size_t i = 0; i < kHilMotors; ++i) m.output[i] = esc.last.output[i];
  m.armed = esc.last.armed;
  return m;
}

}  // namespace canopy::hil

#include "drivers/hil/hil.hpp"

#include <cstring>

namespace canopy::hil {
namespace {
constexpr uint8_t kModeCount = 5;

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

bool SampleParser::push(uint8_t b) {
  if (n_ == 0 && b != kSync) return false;
  buf_[n_++] = b;
  if (n_ == 2 && b != kSampleTag) {
    ++bad_;
    n_ = (b == kSync) ? 1 : 0;
    return false;
  }
  if (n_ < kSampleBytes) return false;
  n_ = 0;
  const uint8_t* p = buf_.data();
  if (p[52] != checksum(std::span<const uint8_t>(buf_).first(kSampleBytes - 1)) || p[50] >= kModeCount) {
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

hal::ReadStatus Devices::Imu::read(hal::ImuSample& out) {
  if (!fresh) return hal::ReadStatus::kNoData;
  fresh = false;
  out = sample;
  return hal::ReadStatus::kNew;
}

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

Motors Devices::motors() const {
  Motors m;
  m.t_us = clock.now_us();
  for (std::size_t i = 0; i < kHilMotors; ++i) m.output[i] = esc.last.output[i];
  m.armed = esc.last.armed;
  return m;
}

}  // namespace canopy::hil

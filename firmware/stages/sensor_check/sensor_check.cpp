#include "firmware/stages/sensor_check/sensor_check.hpp"

#include <cstring>

namespace canopy::stages {
namespace {
uint32_t bits_of(float f) {
  uint32_t b = 0;
  std::memcpy(&b, &f, sizeof b);
  return b;
}
}  // namespace

void SensorCheck::gyro(const std::array<float, 3>& rad_s, uint64_t t_us) {
  const std::array<uint32_t, 3> b{bits_of(rad_s[0]), bits_of(rad_s[1]), bits_of(rad_s[2])};
  if (!have_gyro_ || b != gyro_bits_ || t_us < gyro_same_since_us_) {
    have_gyro_ = true;
    gyro_bits_ = b;
    gyro_same_since_us_ = t_us;
    gyro_frozen_us_ = 0;
    return;
  }
  gyro_frozen_us_ = t_us - gyro_same_since_us_;
}

bool SensorCheck::range(const hal::RangeSample& r, uint64_t t_us, bool flying) {
  const uint32_t b = bits_of(r.range_m);
  // Out-of-range readings (too close, too far) are constant by nature: live, never frozen.
  const bool same = r.valid && have_range_ && b == range_bits_ && t_us >= range_same_since_us_;
  if (!same) {
    range_same_since_us_ = t_us;
    range_bits_ = b;
    have_range_ = r.valid;
  }
  // Once frozen it stays so until the reading changes (landed too: the frozen height must not
  // come back as the truth on the ground).
  range_frozen_ = same && (range_frozen_ || (flying && t_us - range_same_since_us_ >= kRangeStuckUs));
  if (range_frozen_) return false;
  range_live_us_ = t_us;
  return true;
}

}  // namespace canopy::stages

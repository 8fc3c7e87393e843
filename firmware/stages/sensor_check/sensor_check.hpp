// sensor_check: plausibility of the gyro and rangefinder samples. A sensor with noise never
// repeats itself bit for bit for long; one that does is stuck (its driver resends the last
// value). It measures how long each has been frozen, in sample time, and says which
// rangefinder samples are live; the vehicle's failsafe table decides (gyro_stuck_ms,
// range_timeout_ms). Runs beside the IMU and position tasks.
//   in:  each accepted raw gyro sample (hal::ImuSample) and rangefinder sample, flying
//   out: gyro_frozen_us(), the range sample's verdict and the time of the latest live one
// No I/O, no heap, not for interrupts; cost: a few compares per sample.
#pragma once

#include <array>
#include <cstdint>

#include "firmware/hal/hal.hpp"

namespace canopy::stages {

class SensorCheck {
 public:
  // A valid rangefinder reading bit-identical this long in flight is frozen. Noise of a few
  // mm at a few mm resolution changes every sample; on the ground a real sensor may repeat
  // (coarse resolution, still vehicle), so only flight counts.
  static constexpr uint64_t kRangeStuckUs = 500'000;

  // One raw gyro sample (before calibration) at its timestamp.
  void gyro(const std::array<float, 3>& rad_s, uint64_t t_us);
  // How long the gyro has repeated one reading on all three axes (0: it moved last sample).
  uint64_t gyro_frozen_us() const { return gyro_frozen_us_; }

  // One rangefinder sample; returns false when it is a frozen reading (not to be fused).
  bool range(const hal::RangeSample& r, uint64_t t_us, bool flying);
  // Time of the latest live rangefinder sample (UINT64_MAX: none yet); while frozen, the first
  // sample of the frozen run (so the timeout counts from when the reading stopped moving).
  uint64_t range_live_us() const { return range_frozen_ ? range_same_since_us_ : range_live_us_; }
  bool range_frozen() const { return range_frozen_; }

 private:
  std::array<uint32_t, 3> gyro_bits_{};
  bool have_gyro_ = false;
  uint64_t gyro_same_since_us_ = 0;
  uint64_t gyro_frozen_us_ = 0;

  uint32_t range_bits_ = 0;
  bool have_range_ = false;
  uint64_t range_same_since_us_ = 0;
  uint64_t range_live_us_ = UINT64_MAX;
  bool range_frozen_ = false;
};

}  // namespace canopy::stages

// imu_filter: the IMU stage. Checks each hal::Imu sample (finite, time step), calibrates the
// gyro bias at rest while disarmed and removes it.
//   in:  the sample the task read from hal::Imu, vehicle_status (armed: no calibration)
//   out: sensor_combined (every accepted sample), sensors_status_imu (health, calibration)
// No I/O, no heap, not for interrupts; cost: a few dozen flops per sample.
#pragma once

#include <array>
#include <cstdint>

#include "firmware/hal/hal.hpp"
#include "firmware/params/params.hpp"
#include "firmware/topics/topics.hpp"

namespace canopy::stages {

// Gyro calibration at rest: averages `samples` readings; restarts when the vehicle moves
// (a reading further than max_deviation from the running mean) or its settings change.
class GyroCalibrator {
 public:
  static constexpr float kDefaultMaxDeviationRadS = 0.05f;
  void set_config(uint32_t samples, float max_deviation_rad_s = kDefaultMaxDeviationRadS);
  void reset();
  // Feeds one reading; returns true once calibration is complete.
  bool update(const std::array<float, 3>& gyro);
  bool done() const { return done_; }
  const std::array<float, 3>& bias() const { return bias_; }
  uint32_t restarts() const { return restarts_; }

 private:
  uint32_t target_ = 1000;
  float max_dev_ = kDefaultMaxDeviationRadS;
  uint32_t n_ = 0;
  std::array<double, 3> sum_{};
  std::array<float, 3> bias_{};
  uint32_t restarts_ = 0;
  bool done_ = false;
};

// What one read of the IMU gave.
enum class ImuEvent : uint8_t {
  kNone,       // no new sample
  kFault,      // the driver reported a fault (unhealthy until the next good sample)
  kRejected,   // a non-finite value: dropped
  kNew,        // accepted: sensor_combined filled
};

struct ImuFilterParams {
  int32_t gyro_cal_ms = 1000;
};
inline constexpr auto kImuFilterParams = params::table<ImuFilterParams>({
    params::field(&ImuFilterParams::gyro_cal_ms, "gyro_cal_ms", 1000, 100, 10000, "ms",
                  "gyro calibration time at rest"),
});
static_assert(params::check_table(kImuFilterParams));

class ImuFilter {
 public:
  // The calibration lasts gyro_cal_ms of samples at loop_rate_hz. Takes effect only while
  // calibration has not finished (a finished one is kept).
  void configure(const ImuFilterParams& p, uint32_t loop_rate_hz);

  // One read: its status and sample, the board time, whether the vehicle is armed.
  // On kNew, out holds the calibrated sample (gyro_integral_dt 0 for the first one); out is
  // written only then, every field, so it may be the topic's own copy
  // (topics::Topic::publish_in_place_if).
  ImuEvent update(hal::ReadStatus status, const hal::ImuSample& sample, uint64_t now_us,
                  bool armed, topics::SensorCombined& out);

  // sensors_status_imu at now_us, every field written (out may be the topic's own copy).
  void status(uint64_t now_us, topics::SensorsStatusImu& out) const;
  void restart_calibration() { cal_.reset(); }
  const GyroCalibrator& calibrator() const { return cal_; }

 private:
  GyroCalibrator cal_;
  bool healthy_ = false;
  bool have_time_ = false;
  uint64_t prev_ts_ = 0;
  uint64_t last_us_ = UINT64_MAX;
};

}  // namespace canopy::stages

#include "firmware/stages/imu_filter/imu_filter.hpp"

#include <cmath>

#include "firmware/base/base.hpp"
#include "firmware/control/control.hpp"

namespace canopy::stages {

void GyroCalibrator::set_config(uint32_t samples, float max_deviation_rad_s) {
  CANOPY_ASSERT(samples > 0);
  // The same settings again (any other parameter changed) keep a calibration under way.
  if (samples == target_ && max_deviation_rad_s == max_dev_) return;
  target_ = samples;
  max_dev_ = max_deviation_rad_s;
  reset();
}

void GyroCalibrator::reset() {
  n_ = 0;
  sum_ = {};
  done_ = false;
}

bool GyroCalibrator::update(const std::array<float, 3>& g) {
  if (done_) return true;
  if (!std::isfinite(g[0]) || !std::isfinite(g[1]) || !std::isfinite(g[2])) return false;
  constexpr uint32_t kSettleSamples = 16;  // the mean needs a few samples before it judges
  if (n_ >= kSettleSamples) {
    for (std::size_t i = 0; i < 3; ++i) {
      const double mean = sum_[i] / n_;
      if (std::fabs(static_cast<double>(g[i]) - mean) > static_cast<double>(max_dev_)) {
        ++restarts_;
        n_ = 0;
        sum_ = {};
        break;
      }
    }
  }
  for (std::size_t i = 0; i < 3; ++i) sum_[i] += static_cast<double>(g[i]);
  ++n_;
  if (n_ >= target_) {
    for (std::size_t i = 0; i < 3; ++i) bias_[i] = static_cast<float>(sum_[i] / n_);
    done_ = true;
  }
  return done_;
}

void ImuFilter::configure(const ImuFilterParams& p, uint32_t loop_rate_hz) {
  const auto samples =
      static_cast<uint32_t>(static_cast<uint64_t>(p.gyro_cal_ms) * loop_rate_hz / 1000u);
  if (!cal_.done()) cal_.set_config(samples > 0 ? samples : 1);
}

ImuEvent ImuFilter::update(hal::ReadStatus status, const hal::ImuSample& sample, uint64_t now_us,
                           bool armed, topics::SensorCombined& out) {
  if (status == hal::ReadStatus::kFault) {
    healthy_ = false;
    return ImuEvent::kFault;
  }
  if (status != hal::ReadStatus::kNew) return ImuEvent::kNone;
  const auto finite3 = [](const std::array<float, 3>& v) {
    return std::isfinite(v[0]) && std::isfinite(v[1]) && std::isfinite(v[2]);
  };
  if (!finite3(sample.gyro_rad_s) || !finite3(sample.accel_m_s2)) return ImuEvent::kRejected;
  healthy_ = true;
  last_us_ = now_us;
  const uint64_t ts = sample.timestamp_us != 0 ? sample.timestamp_us : now_us;
  uint32_t dt = 0;
  if (have_time_ && ts > prev_ts_) {
    const uint64_t d = ts - prev_ts_;
    dt = static_cast<uint32_t>(d > control::kMaxDtUs ? control::kMaxDtUs : d);
  }
  prev_ts_ = ts;
  have_time_ = true;

  if (!armed && !cal_.done()) cal_.update(sample.gyro_rad_s);
  const std::array<float, 3>& b = cal_.bias();
  out.timestamp = ts;
  for (std::size_t i = 0; i < 3; ++i) {
    out.gyro_rad[i] = sample.gyro_rad_s[i] - b[i];
    out.accelerometer_m_s2[i] = sample.accel_m_s2[i];
  }
  out.gyro_integral_dt = dt;
  return ImuEvent::kNew;
}

void ImuFilter::status(uint64_t now_us, topics::SensorsStatusImu& out) const {
  out.timestamp = now_us;
  out.last_sample_us = last_us_;
  out.healthy = healthy_;
  out.calibrated = cal_.done();
}

}  // namespace canopy::stages

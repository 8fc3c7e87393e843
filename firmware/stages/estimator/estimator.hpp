// estimator: the estimation stage. The Mahony attitude filter (with the flow-derived horizontal
// acceleration removed from the accelerometer), the range + flow position filter, the restart
// of both when the vehicle is put down at a new tilt while disarmed, and the raw rangefinder
// height the IMU-loss descent uses.
//   in:  sensor_combined (gyro loop), the mag / range / flow samples the position task read
//        (published by it as sensor_mag / distance_sensor / sensor_optical_flow), armed, flying
//   out: vehicle_attitude, vehicle_angular_velocity, vehicle_local_position, range_height
// No I/O, no heap, not for interrupts.
#pragma once

#include <cstdint>

#include "firmware/base/base.hpp"
#include "firmware/estimation/estimation.hpp"
#include "firmware/hal/hal.hpp"
#include "firmware/math/math.hpp"
#include "firmware/params/params.hpp"
#include "firmware/topics/topics.hpp"

namespace canopy::stages {

struct EstimatorParams {
  float ahrs_kp = 0.25f;
  float ahrs_ki = 0.02f;
  bool ahrs_acc_comp = true;
};
inline constexpr auto kEstimatorParams = params::table<EstimatorParams>({
    params::field(&EstimatorParams::ahrs_kp, "ahrs_kp", 0.25f, 0.0f, 10.0f, "1/s",
                  "Mahony accel/mag gain"),
    params::field(&EstimatorParams::ahrs_ki, "ahrs_ki", 0.02f, 0.0f, 1.0f, "1/s^2",
                  "Mahony gyro-bias gain"),
    params::field(&EstimatorParams::ahrs_acc_comp, "ahrs_acc_comp", true,
                  "remove flow-derived horizontal acceleration from the AHRS accel"),
});
static_assert(params::check_table(kEstimatorParams));

class Estimator {
 public:
  // Disarmed, the accelerometer disagreeing with the estimate by more than this for this many
  // samples (the vehicle was picked up and put down): both filters restart from the accel.
  static constexpr float kReinitTiltErrorCos = 0.9848f;   // cos(10 deg)
  static constexpr uint32_t kReinitSamples = 100;
  static constexpr float kRestAccelMinG = 0.9f, kRestAccelMaxG = 1.1f;
  // Horizontal acceleration (from the flow-aided velocity) removed from the accelerometer.
  static constexpr float kAccCompFilter = 0.15f;          // low-pass weight per slow update
  static constexpr float kAccCompMaxMs2 = 6.0f;
  static constexpr float kRangeClimbFilter = 0.3f;        // low-pass weight of a new range rate

  void configure(const EstimatorParams& p);

  // Gyro loop: one accepted sample. Returns true when it was integrated (false for the first
  // sample, which has no time step).
  bool update_imu(const topics::SensorCombined& s, bool armed);
  // Position task (slow sensors, in this order, then update_slow).
  void update_mag(const hal::MagSample& m);
  bool update_range(const hal::RangeSample& r, uint64_t now_us);   // false: rejected
  bool update_flow(const hal::FlowSample& f);                      // false: rejected
  void update_slow(float dt_s, bool flying);

  void attitude(uint64_t now_us, topics::VehicleAttitude& out) const;
  void angular_velocity(uint64_t now_us, topics::VehicleAngularVelocity& out) const;
  void local_position(uint64_t now_us, topics::VehicleLocalPosition& out) const;
  // Only meaningful once range_valid() (a valid return was seen).
  topics::RangeHeight range_height() const;
  bool range_valid() const { return have_range_; }

  // Diagnostics (CLI).
  const estimation::AttitudeEstimator<float>& ahrs() const { return ahrs_; }
  const estimation::PositionEstimator& position() const { return pos_; }
  uint32_t restarts() const { return restarts_.value; }

 private:
  void check_rest_attitude();

  estimation::AttitudeEstimator<float> ahrs_;
  estimation::PositionEstimator pos_;
  bool acc_comp_enabled_ = true;
  math::Vec3<float> accel_ = math::Vec3<float>::Zero();
  math::Vec3<float> acc_comp_ned_ = math::Vec3<float>::Zero();   // horizontal only (z = 0)
  math::Vec3<float> prev_vel_ned_ = math::Vec3<float>::Zero();
  bool have_prev_vel_ = false;
  uint32_t tilt_disagree_ = 0;
  SaturatingCounter restarts_;
  float range_height_m_ = 0.0f;
  float range_climb_m_s_ = 0.0f;
  uint64_t range_last_us_ = 0;
  bool have_range_ = false;
};

}  // namespace canopy::stages

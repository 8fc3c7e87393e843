// rate: the rate stage. The rate PID (D on measurement, anti-windup while the mixer saturates
// or on the ground) and, when the IMU is lost, the open-loop descent: equal motors at a
// collective from the learned hover, held to a descent rate on the raw rangefinder if fresh.
//   in:  sensor_combined (gyro, time step), vehicle_rates_setpoint, vehicle_status,
//        control_allocator_status (saturated), hover_thrust_estimate, range_height
//   out: vehicle_torque_setpoint (mix / equal motors / stop)
// No I/O, no heap, not for interrupts; cost: one PID step per gyro sample.
#pragma once

#include <cstdint>

#include "firmware/control/control.hpp"
#include "firmware/math/math.hpp"
#include "firmware/params/params.hpp"
#include "firmware/topics/topics.hpp"

namespace canopy::stages {

struct RateParams {
  float roll_p = 0.15f, roll_i = 0.2f, roll_d = 0.003f;
  float pitch_p = 0.15f, pitch_i = 0.2f, pitch_d = 0.003f;
  float yaw_p = 0.6f, yaw_i = 0.3f;
  float i_limit = 0.3f;
  float gyro_lpf_hz = 80.0f;
  float dterm_lpf_hz = 40.0f;
  float fs_descend = 0.85f;
};
inline constexpr auto kRateParams = params::table<RateParams>({
    params::field(&RateParams::roll_p, "rate_roll_p", 0.15f, 0.0f, 2.0f, "",
                  "roll rate P (torque per rad/s)"),
    params::field(&RateParams::roll_i, "rate_roll_i", 0.2f, 0.0f, 5.0f, "", "roll rate I"),
    params::field(&RateParams::roll_d, "rate_roll_d", 0.003f, 0.0f, 0.1f, "",
                  "roll rate D (on measurement)"),
    params::field(&RateParams::pitch_p, "rate_pitch_p", 0.15f, 0.0f, 2.0f, "", "pitch rate P"),
    params::field(&RateParams::pitch_i, "rate_pitch_i", 0.2f, 0.0f, 5.0f, "", "pitch rate I"),
    params::field(&RateParams::pitch_d, "rate_pitch_d", 0.003f, 0.0f, 0.1f, "", "pitch rate D"),
    // Yaw: reaction torque is small (k_Q / k_T ~ 0.013 m on the default airframe), so the yaw
    // rate loop needs more gain than PX4's 0.2 to settle a 90 deg turn within 2 s.
    params::field(&RateParams::yaw_p, "rate_yaw_p", 0.6f, 0.0f, 2.0f, "", "yaw rate P"),
    params::field(&RateParams::yaw_i, "rate_yaw_i", 0.3f, 0.0f, 5.0f, "", "yaw rate I"),
    params::field(&RateParams::i_limit, "rate_i_limit", 0.3f, 0.0f, 1.0f, "",
                  "rate integrator clamp (torque)"),
    params::field(&RateParams::gyro_lpf_hz, "gyro_lpf_hz", 80.0f, 0.0f, 400.0f, "Hz",
                  "gyro low-pass (0 off)"),
    params::field(&RateParams::dterm_lpf_hz, "dterm_lpf_hz", 40.0f, 0.0f, 400.0f, "Hz",
                  "D-term low-pass (0 off)"),
    params::field(&RateParams::fs_descend, "fs_descend", 0.85f, 0.3f, 1.0f, "",
                  "IMU-loss descent collective / hover"),
});
static_assert(params::check_table(kRateParams));

// One tick's inputs, read from the topics by the wiring.
struct RateInput {
  uint64_t now_us = 0;
  uint32_t arm_count = 0;            // hold_capture: a new arming restarts the PID
  bool armed = false;
  bool flying = false;               // vehicle::ArmState::kFlying
  bool imu_lost = false;             // vehicle::FailsafeAction::kLevelDescend
  bool imu_new = false;              // a sample with a time step arrived this tick
  math::Vec3<float> gyro = math::Vec3<float>::Zero();
  uint32_t dt_us = 0;
  math::Vec3<float> rate_sp = math::Vec3<float>::Zero();
  float collective = 0.0f;
  bool mixer_saturated = false;
  float hover_learned = 0.0f;        // 0: not learned yet
  bool range_fresh = false;
  float range_height_m = 0.0f;
  float range_climb_m_s = 0.0f;
};

class RateStage {
 public:
  // IMU-loss descent: P loop on the range rate around the hover collective.
  static constexpr float kFsClimbGain = 0.08f;             // collective per m/s of rate error
  // Without attitude feedback the vehicle slowly tilts and drifts sideways, so the IMU-loss
  // descent is quicker than a normal landing: 0.5 m/s per m of height, within [1, 3] m/s.
  static constexpr float kFsDescentPerM = 0.5f;
  static constexpr float kFsDescentMin = 1.0f;             // m/s
  static constexpr float kFsDescentMax = 3.0f;             // m/s
  static constexpr float kFsMinFraction = 0.6f, kFsMaxFraction = 1.1f;   // of the hover base
  // The filters follow the rate gyro samples really arrive at (PX4's vehicle_angular_velocity
  // does the same): measured over each window of samples, retuned when it is off the loop
  // rate by more than the tolerance. Under 60 % frame loss a CAN IMU gives ~400 Hz, and
  // filters tuned for 1 kHz would low-pass at 0.4 x their cutoff: the roll loop oscillates.
  static constexpr uint32_t kRateWindowSamples = 250;
  static constexpr float kRateTolerance = 0.2f;

  // The PID runs at loop_rate_hz; hover_thr (the position stage's) is the IMU-loss descent's
  // base before a hover is learned. Refuses a filter cutoff at or above Nyquist (the previous
  // controller configuration stays).
  Status<control::ConfigError> configure(const RateParams& p, uint32_t loop_rate_hz,
                                         float hover_thr);

  // Returns true when out holds a new torque setpoint, every field written (false: nothing new
  // this tick, out untouched; so out may be the topic's own copy, publish_in_place_if).
  bool update(const RateInput& in, topics::VehicleTorqueSetpoint& out);
  float filter_rate_hz() const { return filter_rate_hz_; }

 private:
  control::RateController<float> ctl_;
  float hover_thr_ = 0.5f;
  float fs_descend_ = 0.0f;
  bool open_loop_descent_ = false;
  uint32_t arm_count_ = 0;
  float loop_rate_hz_ = 1000.0f;
  float filter_rate_hz_ = 1000.0f;   // the rate the filters are tuned for
  uint32_t window_samples_ = 0;
  uint64_t window_us_ = 0;
  void track_sample_rate(uint32_t dt_us);
};

}  // namespace canopy::stages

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
#include "firmware/topics/topics.hpp"

namespace canopy::stages {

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

  // Refuses a filter cutoff at or above Nyquist (the previous configuration stays).
  Status<control::ConfigError> configure(const control::RateControllerConfig& c) {
    return ctl_.configure(c);
  }
  // The IMU-loss descent: collective that hovers before one is learned, and the descent's
  // fraction of it.
  void set_descent(float hover_thr, float fs_descend) {
    hover_thr_ = hover_thr;
    fs_descend_ = fs_descend;
  }

  // Returns true when out holds a new torque setpoint (false: nothing new this tick).
  bool update(const RateInput& in, topics::VehicleTorqueSetpoint& out);

 private:
  control::RateController<float> ctl_;
  float hover_thr_ = 0.5f;
  float fs_descend_ = 0.0f;
  bool open_loop_descent_ = false;
  uint32_t arm_count_ = 0;
};

}  // namespace canopy::stages

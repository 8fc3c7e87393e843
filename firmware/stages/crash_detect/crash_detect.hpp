// crash_detect: says when an armed vehicle has crashed, so the motors stop instead of spinning
// upside down or against the ground. Three signatures, each named:
//   flip       tilt (body down vs world down) beyond kFlipTiltDeg for kFlipHoldUs;
//   free fall  |specific force| below kFreeFallAccel for kFreeFallHoldUs while the collective
//              asks for real thrust (at least kFreeFallMinCollective): the rotors give none
//              (a throttle cut by the pilot is not a crash);
//   impact     |specific force| above kImpactAccel after moving faster than kImpactSpeed
//              (within kImpactSpeedWindowUs), then the vehicle still (gyro below kStillRate,
//              |specific force| within kStillAccelTol of g) for kStillHoldUs, all within
//              kImpactSettleUs of the spike.
// Each is seen within 0.3 s of its start; the wiring (firmware/flight) disarms at once with
// vehicle::DisarmReason::kCrash* (status, summary). Runs at the attitude rate (500 Hz) from
// the IMU's specific force and rates, the attitude and the local velocity.
//   in:  sensor_combined, vehicle_attitude, vehicle_local_position, vehicle_status (armed),
//        vehicle_rates_setpoint (collective)
//   out: the crash it saw (the caller disarms)
// No I/O, no heap, no clock (time comes in), O(1), not for interrupts.
#pragma once

#include <cstdint>

#include "firmware/math/math.hpp"

namespace canopy::stages {

enum class Crash : uint8_t { kNone, kFlip, kFreeFall, kImpact };
const char* to_string(Crash c);

struct CrashInput {
  uint64_t now_us = 0;
  bool armed = false;                  // only an armed vehicle crashes (state resets otherwise)
  bool in_air = false;                 // flying (the state machine's kFlying)
  float tilt_deg = 0.0f;               // 0 level, 180 upside down
  math::Vec3<float> accel_m_s2 = math::Vec3<float>::Zero();   // specific force, body
  math::Vec3<float> gyro_rad_s = math::Vec3<float>::Zero();
  float speed_m_s = 0.0f;              // |velocity| of the estimate (0 when unknown)
  float collective = 0.0f;             // 0..1 asked of the mixer
};

class CrashDetector {
 public:
  static constexpr float kFlipTiltDeg = 100.0f;      // past horizontal: normal flight stays < 60
  static constexpr uint64_t kFlipHoldUs = 150'000;
  static constexpr float kFreeFallAccel = 2.0f;      // m/s^2 (a falling airframe reads ~0)
  static constexpr uint64_t kFreeFallHoldUs = 300'000;
  static constexpr float kFreeFallMinCollective = 0.3f;
  static constexpr float kImpactAccel = 40.0f;       // m/s^2, ~4 g
  static constexpr float kImpactSpeed = 3.0f;        // m/s: a landing in gusts stays below 2.5
  static constexpr uint64_t kImpactSpeedWindowUs = 500'000;
  static constexpr float kStillRate = 0.5f;          // rad/s
  static constexpr float kStillAccelTol = 2.0f;      // m/s^2 around g
  static constexpr uint64_t kStillHoldUs = 100'000;
  static constexpr uint64_t kImpactSettleUs = 1'000'000;

  // One tick; returns the crash seen this tick (kNone otherwise). A crash is reported once,
  // then not again until the vehicle is disarmed and armed.
  Crash update(const CrashInput& in);
  Crash last() const { return last_; }
  void reset();

 private:
  static constexpr uint64_t kNever = UINT64_MAX;
  uint64_t flip_since_us_ = kNever;
  uint64_t fall_since_us_ = kNever;
  uint64_t fast_at_us_ = kNever;       // last time faster than kImpactSpeed
  uint64_t impact_at_us_ = kNever;
  uint64_t still_since_us_ = kNever;
  bool reported_ = false;
  Crash last_ = Crash::kNone;
};

}  // namespace canopy::stages

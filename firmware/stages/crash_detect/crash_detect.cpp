#include "firmware/stages/crash_detect/crash_detect.hpp"

#include <cmath>

namespace canopy::stages {

namespace {
constexpr float kGravity = 9.80665f;

bool held(uint64_t since_us, uint64_t now_us, uint64_t hold_us) {
  return since_us != UINT64_MAX && now_us - since_us >= hold_us;
}
}  // namespace

const char* to_string(Crash c) {
  switch (c) {
    case Crash::kNone: return "none";
    case Crash::kFlip: return "flip";
    case Crash::kFreeFall: return "free_fall";
    case Crash::kImpact: return "impact";
  }
  return "?";
}

void CrashDetector::reset() {
  flip_since_us_ = fall_since_us_ = fast_at_us_ = impact_at_us_ = still_since_us_ = kNever;
  reported_ = false;
}

Crash CrashDetector::update(const CrashInput& in) {
  if (!in.armed) {
    reset();
    return Crash::kNone;
  }
  if (reported_) return Crash::kNone;
  const uint64_t now = in.now_us;
  const float f = in.accel_m_s2.norm();
  const bool finite = std::isfinite(f) && std::isfinite(in.tilt_deg) && std::isfinite(in.speed_m_s) &&
                      math::is_finite(in.gyro_rad_s);
  if (!finite) return Crash::kNone;   // a bad sample neither starts nor ends a signature

  // Flip: in the air or not (an airframe that tips over on takeoff is as lost).
  if (in.tilt_deg > kFlipTiltDeg) {
    if (flip_since_us_ == kNever) flip_since_us_ = now;
  } else {
    flip_since_us_ = kNever;
  }
  // Free fall: only in the air, only while thrust is asked for.
  if (in.in_air && f < kFreeFallAccel && in.collective >= kFreeFallMinCollective) {
    if (fall_since_us_ == kNever) fall_since_us_ = now;
  } else {
    fall_since_us_ = kNever;
  }
  // Impact: fast, then a spike, then still.
  if (in.speed_m_s > kImpactSpeed) fast_at_us_ = now;
  const bool was_fast = fast_at_us_ != kNever && now - fast_at_us_ <= kImpactSpeedWindowUs;
  if (f > kImpactAccel && was_fast) {
    impact_at_us_ = now;
    still_since_us_ = kNever;
  }
  if (impact_at_us_ != kNever) {
    if (now - impact_at_us_ > kImpactSettleUs) {
      impact_at_us_ = kNever;   // it flew on: not a crash
      still_since_us_ = kNever;
    } else if (in.gyro_rad_s.norm() < kStillRate && std::fabs(f - kGravity) < kStillAccelTol) {
      if (still_since_us_ == kNever) still_since_us_ = now;
    } else {
      still_since_us_ = kNever;
    }
  }

  Crash c = Crash::kNone;
  if (held(flip_since_us_, now, kFlipHoldUs)) {
    c = Crash::kFlip;
  } else if (held(fall_since_us_, now, kFreeFallHoldUs)) {
    c = Crash::kFreeFall;
  } else if (held(still_since_us_, now, kStillHoldUs)) {
    c = Crash::kImpact;
  }
  if (c != Crash::kNone) {
    reported_ = true;
    last_ = c;
  }
  return c;
}

}  // namespace canopy::stages

#include "firmware/stages/rate/rate.hpp"

namespace canopy::stages {

bool RateStage::update(const RateInput& in, topics::VehicleTorqueSetpoint& out) {
  if (in.arm_count != arm_count_) {
    arm_count_ = in.arm_count;   // just armed: start from rest
    ctl_.reset();
  }
  out = topics::VehicleTorqueSetpoint{};
  out.timestamp = in.now_us;
  if (!in.armed) {
    out.kind = static_cast<uint8_t>(topics::TorqueKind::kStop);
    return true;
  }
  if (in.imu_lost) {
    // Safety-critical: no attitude feedback. Equal motors (no torque) at the descent
    // collective, the vehicle sinks until the land detector disarms it.
    open_loop_descent_ = true;
    const float base = in.hover_learned > 0.0f ? in.hover_learned : hover_thr_;
    float u = base * fs_descend_;
    if (in.range_fresh) {
      // The rangefinder still works: hold a descent rate on its rate of change (faster when
      // high: less time flying without attitude feedback).
      const float descent =
          math::constrain(kFsDescentPerM * in.range_height_m, kFsDescentMin, kFsDescentMax);
      u = math::constrain(base + kFsClimbGain * (-descent - in.range_climb_m_s),
                          kFsMinFraction * base, kFsMaxFraction * base);
    }
    out.kind = static_cast<uint8_t>(topics::TorqueKind::kEqualMotors);
    out.thrust = math::constrain(u, 0.0f, 1.0f);
    return true;
  }
  if (open_loop_descent_) {
    open_loop_descent_ = false;
    ctl_.reset();
  }
  if (!in.imu_new) return false;
  ctl_.set_saturated(in.mixer_saturated);
  ctl_.set_landed(!in.flying);
  const math::Vec3<float>& torque = ctl_.update(in.rate_sp, in.gyro, in.dt_us);
  out.kind = static_cast<uint8_t>(topics::TorqueKind::kMix);
  for (int i = 0; i < 3; ++i) out.xyz[i] = torque[i];
  out.thrust = in.collective;
  return true;
}

}  // namespace canopy::stages

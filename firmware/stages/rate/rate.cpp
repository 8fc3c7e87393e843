#include "firmware/stages/rate/rate.hpp"

namespace canopy::stages {

Status<control::ConfigError> RateStage::configure(const RateParams& p, uint32_t loop_rate_hz,
                                                  float hover_thr) {
  hover_thr_ = hover_thr;
  fs_descend_ = p.fs_descend;
  control::RateControllerConfig rc;
  const float kp[3] = {p.roll_p, p.pitch_p, p.yaw_p};
  const float ki[3] = {p.roll_i, p.pitch_i, p.yaw_i};
  const float kd[3] = {p.roll_d, p.pitch_d, 0.0f};   // no D on yaw
  for (std::size_t i = 0; i < 3; ++i) {
    rc.kp[i] = kp[i];
    rc.ki[i] = ki[i];
    rc.kd[i] = kd[i];
    rc.integrator_limit[i] = p.i_limit;
  }
  rc.sample_rate_hz = static_cast<float>(loop_rate_hz);
  rc.gyro_lpf_hz = p.gyro_lpf_hz;
  rc.dterm_lpf_hz = p.dterm_lpf_hz;
  const auto st = ctl_.configure(rc);
  if (st) {
    loop_rate_hz_ = rc.sample_rate_hz;
    filter_rate_hz_ = rc.sample_rate_hz;
    window_samples_ = 0;
    window_us_ = 0;
  }
  return st;
}

void RateStage::track_sample_rate(uint32_t dt_us) {
  window_us_ += dt_us;
  if (++window_samples_ < kRateWindowSamples) return;
  const float measured = static_cast<float>(window_samples_) * 1e6f / static_cast<float>(window_us_);
  window_samples_ = 0;
  window_us_ = 0;
  const bool off = measured < loop_rate_hz_ * (1.0f - kRateTolerance) ||
                   measured > loop_rate_hz_ * (1.0f + kRateTolerance);
  const float want = off ? measured : loop_rate_hz_;
  // Retuned only when the rate moved past the tolerance again (no retuning on every window).
  const bool moved = want == loop_rate_hz_ ? filter_rate_hz_ != loop_rate_hz_
                                           : filter_rate_hz_ == loop_rate_hz_ ||
                                                 want < filter_rate_hz_ * (1.0f - kRateTolerance) ||
                                                 want > filter_rate_hz_ * (1.0f + kRateTolerance);
  if (moved && ctl_.set_sample_rate(want)) filter_rate_hz_ = want;
}

bool RateStage::update(const RateInput& in, topics::VehicleTorqueSetpoint& out) {
  if (in.arm_count != arm_count_) {
    arm_count_ = in.arm_count;   // just armed: start from rest
    ctl_.reset();
  }
  // out is written only when there is a setpoint (it may be the topic's own copy).
  const auto begin = [&](topics::TorqueKind kind) {
    out = topics::VehicleTorqueSetpoint{};
    out.timestamp = in.now_us;
    out.kind = static_cast<uint8_t>(kind);
  };
  if (!in.armed) {
    begin(topics::TorqueKind::kStop);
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
    begin(topics::TorqueKind::kEqualMotors);
    out.thrust = math::constrain(u, 0.0f, 1.0f);
    return true;
  }
  if (open_loop_descent_) {
    open_loop_descent_ = false;
    ctl_.reset();
  }
  if (!in.imu_new) return false;
  track_sample_rate(in.dt_us);
  ctl_.set_saturated(in.mixer_saturated);
  ctl_.set_landed(!in.flying);
  const math::Vec3<float>& torque = ctl_.update(in.rate_sp, in.gyro, in.dt_us);
  begin(topics::TorqueKind::kMix);
  for (int i = 0; i < 3; ++i) out.xyz[i] = torque[i];
  out.thrust = in.collective;
  return true;
}

}  // namespace canopy::stages

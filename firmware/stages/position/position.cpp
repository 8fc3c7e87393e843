#include "firmware/stages/position/position.hpp"

#include <cmath>

#include "firmware/stages/mode_manager/mode_manager.hpp"

namespace canopy::stages {

Status<control::ConfigError> PositionStage::configure(const PositionParams& p) {
  lim_ = p;
  control::AltitudeControllerConfig alt;
  alt.kp_pos = p.alt_p;
  alt.kp_vel = p.alt_vel_p;
  alt.ki_vel = p.alt_vel_i;
  alt.climb_rate_max = p.climb_max;
  alt.descent_rate_max = p.climb_max > p.land_speed ? p.climb_max : p.land_speed;
  alt.hover_thrust = p.hover_thr;
  alt.thrust_max = kThrustMax;
  const auto alt_st = alt_.configure(alt);

  control::PositionControllerConfig pc;
  pc.kp_xy = p.pos_p;
  pc.kp_z = alt.kp_pos;
  pc.speed_max_xy = p.vel_max;
  pc.speed_max_up = p.climb_max;
  pc.speed_max_down = alt.descent_rate_max;
  const auto pos_st = pos_.configure(pc);
  control::VelocityControllerConfig vc;
  vc.kp_xy = p.vel_p;
  vc.ki_xy = p.vel_i;
  vc.kp_z = alt.kp_vel;
  vc.ki_z = alt.ki_vel;
  vc.hover_thrust = p.hover_thr;
  vc.thrust_max = kThrustMax;
  vc.tilt_max_rad = p.tilt_max_auto_deg * kDegToRad;
  const auto vel_st = pos_.configure_velocity(vc);
  hover_thrust::Config hc = hover_.config();
  hc.initial = p.hover_thr;   // within the estimator's bounds by the parameter's range
  (void)hover_.set_config(hc);
  if (!alt_st) return alt_st;
  if (!pos_st) return pos_st;
  return vel_st;
}

void PositionStage::apply_capture(const PositionInput& in) {
  if (!in.capture_new) return;
  const topics::HoldCapture& hc = in.capture;
  if (hc.arm_count != arms_seen_) {
    arms_seen_ = hc.arm_count;   // just armed: start from rest, hover from hover_thr again
    alt_.reset();
    pos_.reset();
    hover_.reset();
    (void)alt_.set_hover_thrust(hover_.hover_thrust());
    (void)pos_.set_hover_thrust(hover_.hover_thrust());
    airborne_ = false;
    have_vz_ = false;
  }
  height_sp_ = hc.height;
  pos_sp_ = math::Vec3<float>(hc.x, hc.y, hc.z);
  valid_ = false;
  reset_count_ = in.capture_generation;
}

topics::OuterLoopSetpoint PositionStage::update(const PositionInput& in) {
  apply_capture(in);
  yaw_overridden_ = false;
  hover_updated_ = false;
  step(in);
  topics::OuterLoopSetpoint o{};
  o.timestamp = in.now_us;
  store(att_sp_, o.q_d);
  o.thrust = collective_;
  o.yaw_rate_ff = yaw_rate_ff_;
  o.yaw_override = yaw_override_;
  o.reset_count = reset_count_;
  o.valid = valid_;
  o.yaw_overridden = yaw_overridden_;
  return o;
}

void PositionStage::step(const PositionInput& in) {
  const vehicle::Outputs& v = in.vehicle;
  const LocalPosition& pe = in.position;
  const math::Quat<float>& q = in.q;
  const uint32_t dt_us = in.dt_us;
  const float dt = static_cast<float>(dt_us) * 1e-6f;
  learn_hover(in);
  const bool landed = v.state != vehicle::ArmState::kFlying;
  alt_.set_landed(landed);
  yaw_rate_ff_ = 0.0f;   // only autonomous() turns with a feed-forward
  pos_.set_landed(landed);
  // On the ground with the pilot (or the mission) asking to climb: the takeoff ramp.
  // A ground station's target above the vehicle asks to climb as the stick does.
  const bool target_above = vehicle::flies_trajectory(v.mode) && in.guidance != nullptr &&
                            in.guidance->position_ned_m.z() < pe.position_ned_m.z() - kTakeoffTargetAboveM;
  const bool ramp = landed && v.action == vehicle::FailsafeAction::kNone &&
                    (in.sticks.throttle > 0.5f + 0.5f * lim_.thr_deadband || target_above);
  alt_.set_takeoff_ramp(ramp);
  pos_.set_takeoff_ramp(ramp);
  if (!v.armed() || v.action == vehicle::FailsafeAction::kLevelDescend) {
    valid_ = false;
    return;
  }
  const hal::PilotSticks& p = in.sticks;
  const bool pilot = v.action == vehicle::FailsafeAction::kNone;
  const float climb_rate = -pe.velocity_ned_m_s.z();

  if (v.action == vehicle::FailsafeAction::kLand) {
    // Without the rangefinder (range_loss) the height estimate goes on by dead reckoning (the
    // accelerometer with the bias learned while it was valid): the descent holds the landing
    // speed on that vertical speed, as PX4 lands on the height estimate it still has.
    if (!pe.z_valid && !v.failsafe(vehicle::Failsafe::kRangeLoss)) {
      valid_ = false;
      return;
    }
    // Controlled descent at the landing speed.
    height_sp_ = pe.height_agl_m;
    collective_ = alt_.update(height_sp_, pe.height_agl_m, climb_rate, cos_tilt_of(q), dt_us,
                              -lim_.land_speed);
    valid_ = true;
    if (!pe.z_valid) dead_reckoned_touchdown(in.now_us, climb_rate);
    return;
  }
  dr_descending_ = dr_touchdown_ = false;
  dr_still_since_us_ = 0;
  if (!pilot) return;

  const float climb_cmd = apply_deadband((p.throttle - 0.5f) * 2.0f, lim_.thr_deadband) * lim_.climb_max;
  if (v.mode == vehicle::Mode::kAltitudeHold && pe.z_valid) {
    height_sp_ = math::constrain(height_sp_ + climb_cmd * dt, pe.height_agl_m - kHeightSetpointLeadMaxM,
                                 pe.height_agl_m + kHeightSetpointLeadMaxM);
    if (height_sp_ < 0.0f) height_sp_ = 0.0f;
    collective_ = alt_.update(height_sp_, pe.height_agl_m, climb_rate, cos_tilt_of(q), dt_us, climb_cmd);
    valid_ = true;
    return;
  }
  if (v.mode == vehicle::Mode::kAutonomous && pe.xy_valid) {
    CANOPY_ASSERT(in.guidance != nullptr);   // wants_guidance() held
    autonomous(in, *in.guidance);
    return;
  }
  if (vehicle::flies_trajectory(v.mode) && pe.xy_valid) {
    if (in.guidance != nullptr) {
      autonomous(in, *in.guidance);
    } else {   // no target yet: hold where the mode began (the capture)
      autonomy::Setpoint here;
      here.position_ned_m = pos_sp_;
      here.yaw_rad = in.yaw_sp;
      autonomous(in, here);
    }
    return;
  }
  const bool hold = v.mode == vehicle::Mode::kPositionHold;
  if (hold && pe.xy_valid) {
    // Sticks: forward = -pitch (stick forward is nose down), right = roll; in the heading frame.
    const float fwd = -apply_deadband(p.pitch, lim_.thr_deadband) * lim_.vel_max;
    const float right = apply_deadband(p.roll, lim_.thr_deadband) * lim_.vel_max;
    const float yaw = yaw_of(q);
    const float cy = std::cos(yaw), sy = std::sin(yaw);
    const math::Vec3<float> vel_ff(cy * fwd - sy * right, sy * fwd + cy * right, -climb_cmd);
    const math::Vec3<float>& pos = pe.position_ned_m;
    for (int i = 0; i < 2; ++i) {
      // Moving: the target follows the vehicle; released: it stays where the vehicle was.
      if (vel_ff[i] != 0.0f) pos_sp_[i] = pos[i];
    }
    pos_sp_.z() = math::constrain(pos_sp_.z() + vel_ff.z() * dt, pos.z() - kHeightSetpointLeadMaxM,
                                  pos.z() + kHeightSetpointLeadMaxM);
    const control::AttitudeSetpoint sp =
        pos_.update(pos_sp_, pos, pe.velocity_ned_m_s, in.yaw_sp, dt_us, vel_ff);
    att_sp_ = sp.q;
    collective_ = sp.thrust;
    valid_ = true;
    if (climb_cmd < 0.0f && pe.z_valid && pe.height_agl_m < vehicle::kDefaultLandAltitudeMax &&
        std::fabs(climb_rate) < vehicle::kDefaultLandClimbRateMax) {
      // Ground contact on the way down: the least collective (the attitude stays the loop's,
      // into the wind), so the horizontal thrust a heavy airframe holds against wind cannot
      // keep the collective above what the land detector calls down.
      collective_ = pos_.velocity_controller().config().thrust_min;
    }
    return;
  }
  valid_ = false;
}

void PositionStage::dead_reckoned_touchdown(uint64_t now_us, float climb_rate) {
  if (climb_rate < -kTouchdownDescendingFraction * lim_.land_speed) dr_descending_ = true;
  if (dr_descending_ && std::fabs(climb_rate) < kTouchdownStillMS) {
    if (dr_still_since_us_ == 0) dr_still_since_us_ = now_us;
    if (now_us - dr_still_since_us_ >= kTouchdownUs) dr_touchdown_ = true;
  } else {
    dr_still_since_us_ = 0;
  }
  if (dr_touchdown_) collective_ = pos_.velocity_controller().config().thrust_min;
}

// Lift-off detection and the hover-thrust estimator; a new estimate becomes the loops'
// feed-forward (their integrators rescaled so the collective does not jump).
void PositionStage::learn_hover(const PositionInput& in) {
  const vehicle::Outputs& v = in.vehicle;
  const LocalPosition& pe = in.position;
  const float dt = static_cast<float>(in.dt_us) * 1e-6f;
  if (v.state != vehicle::ArmState::kFlying || !pe.z_valid) {
    airborne_ = false;
    have_vz_ = false;
    return;
  }
  const float climb = -pe.velocity_ned_m_s.z();
  if (!airborne_ && (pe.height_agl_m > kLiftoffHeightM || climb > kLiftoffClimbMS)) airborne_ = true;
  const float collective_up = in.collective * cos_tilt_of(in.q);
  if (!have_vz_ || !(dt > 0.0f)) {
    have_vz_ = true;
    prev_vz_ = pe.velocity_ned_m_s.z();
    accel_up_lp_ = 0.0f;
    collective_up_lp_ = collective_up;
    return;
  }
  const float accel_up = -(pe.velocity_ned_m_s.z() - prev_vz_) / dt;
  prev_vz_ = pe.velocity_ned_m_s.z();
  const float alpha = dt / (kHoverInputTauS + dt);
  accel_up_lp_ += alpha * (accel_up - accel_up_lp_);
  collective_up_lp_ += alpha * (collective_up - collective_up_lp_);
  // Off the ground and out of its reaction (touchdown, ground effect) only.
  if (!airborne_ || pe.height_agl_m < kLiftoffHeightM || v.action != vehicle::FailsafeAction::kNone) return;
  hover_thrust::Input hi;
  hi.dt_s = dt;
  hi.collective = collective_up_lp_;
  hi.accel_up_m_s2 = accel_up_lp_;
  hi.in_air = true;
  if (!hover_.update(hi)) return;
  hover_updated_ = true;
  (void)alt_.set_hover_thrust(hover_.hover_thrust());
  (void)pos_.set_hover_thrust(hover_.hover_thrust());
}

// Autonomous mode: the guidance setpoint (network waypoint, or hold with a reason) through the
// position controller. The yaw target is led like a stick yaw (kYawSetpointLeadMaxRad) and
// handed to the mode manager, which integrates on from it.
void PositionStage::autonomous(const PositionInput& in, const autonomy::Setpoint& sp) {
  const LocalPosition& pe = in.position;
  const float yaw = yaw_of(in.q);
  const float lead = math::constrain(math::wrap_pi(sp.yaw_rad - yaw), -kYawSetpointLeadMaxRad,
                                     kYawSetpointLeadMaxRad);
  yaw_override_ = math::wrap_pi(yaw + lead);
  yaw_overridden_ = true;
  yaw_rate_ff_ = sp.yaw_rate_rad_s;
  pos_sp_ = sp.position_ned_m;
  const control::AttitudeSetpoint a = pos_.update(pos_sp_, pe.position_ned_m, pe.velocity_ned_m_s,
                                                  yaw_override_, in.dt_us, sp.velocity_ned_m_s);
  att_sp_ = a.q;
  collective_ = a.thrust;
  valid_ = true;
}

}  // namespace canopy::stages

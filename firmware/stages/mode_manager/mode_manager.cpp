#include "firmware/stages/mode_manager/mode_manager.hpp"

#include <cmath>

namespace canopy::stages {

float shape_rate(float stick, float max_rate, float expo) {
  if (!std::isfinite(stick)) return 0.0f;
  const float x = math::constrain(stick, -1.0f, 1.0f);
  return max_rate * (expo * x * x * x + (1.0f - expo) * x);
}

float apply_deadband(float stick, float deadband) {
  if (!std::isfinite(stick)) return 0.0f;
  const float x = math::constrain(stick, -1.0f, 1.0f);
  if (std::fabs(x) <= deadband) return 0.0f;
  const float s = x > 0.0f ? 1.0f : -1.0f;
  return s * (std::fabs(x) - deadband) / (1.0f - deadband);
}

void ModeManager::capture(const ModeInput& in, bool armed_edge, bool mode_edge, ModeOutput& out) {
  topics::HoldCapture& c = last_capture_;
  c.timestamp = in.now_us;
  if (armed_edge) {
    ++c.arm_count;
    c.home_x = in.position.position_ned_m.x();   // the geofence's centre
    c.home_y = in.position.position_ned_m.y();
  }
  if (mode_edge) ++c.mode_count;
  c.x = in.position.position_ned_m.x();
  c.y = in.position.position_ned_m.y();
  c.z = in.position.position_ned_m.z();
  c.height = in.position.height_agl_m;
  ++captures_;
  out.captured = true;
  out.capture = c;
}

void ModeManager::update(const ModeInput& in, ModeOutput& out) {
  const vehicle::Outputs& v = in.vehicle;
  const math::Quat<float>& q = in.q;
  out.captured = false;
  // The yaw target autonomy set since the last tick (it integrates on from there).
  if (in.outer_new && in.outer.yaw_overridden) yaw_sp_ = in.outer.yaw_override;

  const float yaw = yaw_of(q);
  const bool armed_edge = v.armed() && !was_armed_;
  was_armed_ = v.armed();
  const bool mode_edge = v.mode != last_mode_;
  last_mode_ = v.mode;
  // Just armed, or a mode change: every loop starts from the current state.
  if (armed_edge || mode_edge) {
    yaw_sp_ = yaw;
    capture(in, armed_edge, mode_edge, out);
  }
  // The outer setpoint counts only if computed after the latest capture.
  const bool outer_valid = in.outer.valid && in.outer.reset_count == captures_;

  topics::VehicleAttitudeSetpoint& a = out.attitude;
  a = topics::VehicleAttitudeSetpoint{};
  a.timestamp = in.now_us;
  out.rates = topics::VehicleRatesSetpoint{};
  out.rates.timestamp = in.now_us;
  const auto finish = [&](bool rates_direct) {
    store(att_sp_, a.q_d);
    a.yaw_body = yaw_sp_;
    a.thrust = collective_;
    a.rates_direct = rates_direct;
    out.rates.thrust = collective_;
  };
  if (!v.armed()) {
    collective_ = 0.0f;
    yaw_sp_ = yaw;
    finish(true);
    return;
  }

  const hal::PilotSticks& p = in.sticks;
  const bool failsafe_land = v.action == vehicle::FailsafeAction::kLand;
  const bool pilot = v.action == vehicle::FailsafeAction::kNone;
  const float yaw_rate =
      pilot ? shape_rate(p.yaw, cfg_.rate_max_yaw_dps, cfg_.rate_expo) * kDegToRad : 0.0f;

  if (pilot && v.mode == vehicle::Mode::kRate) {
    out.rates.roll = shape_rate(p.roll, cfg_.rate_max_rp_dps, cfg_.rate_expo) * kDegToRad;
    out.rates.pitch = shape_rate(p.pitch, cfg_.rate_max_rp_dps, cfg_.rate_expo) * kDegToRad;
    out.rates.yaw = yaw_rate;
    collective_ = math::constrain(p.throttle, 0.0f, 1.0f);
    yaw_sp_ = yaw;
    att_sp_ = q;
    finish(true);
    return;
  }

  // Angle-based modes: yaw setpoint integrates the stick, kept close to the actual yaw.
  yaw_sp_ = math::wrap_pi(yaw_sp_ + yaw_rate * in.dt_s);
  const float lead = math::wrap_pi(yaw_sp_ - yaw);
  if (std::fabs(lead) > kYawSetpointLeadMaxRad) {
    yaw_sp_ = math::wrap_pi(yaw + (lead > 0.0f ? kYawSetpointLeadMaxRad : -kYawSetpointLeadMaxRad));
  }
  const bool outer_attitude =
      pilot && (v.mode == vehicle::Mode::kPositionHold || v.mode == vehicle::Mode::kAutonomous ||
                vehicle::flies_trajectory(v.mode));
  if (outer_attitude && outer_valid) {
    att_sp_ = quat_of(in.outer.q_d);
  } else {
    const float roll_sp =
        pilot ? math::constrain(p.roll, -1.0f, 1.0f) * cfg_.angle_max_deg * kDegToRad : 0.0f;
    const float pitch_sp =
        pilot ? math::constrain(p.pitch, -1.0f, 1.0f) * cfg_.angle_max_deg * kDegToRad : 0.0f;
    att_sp_ = math::quat_from_euler(roll_sp, pitch_sp, yaw_sp_);
  }
  const float outer_yaw_rate = outer_attitude && outer_valid ? in.outer.yaw_rate_ff : 0.0f;
  a.yaw_sp_move_rate = yaw_rate + outer_yaw_rate;

  if (pilot && v.mode == vehicle::Mode::kAngle) {
    collective_ = math::constrain(p.throttle, 0.0f, 1.0f);
  } else if (outer_valid) {
    collective_ = in.outer.thrust;
  } else if (failsafe_land) {
    collective_ = land_collective_hover_ * land_collective_fraction_;
  } else {
    collective_ = math::constrain(p.throttle, 0.0f, 1.0f);
  }
  finish(false);
}

}  // namespace canopy::stages

// mode_manager: the mode and setpoint manager. Per attitude tick, from the vehicle state
// machine's outputs, it turns the pilot's sticks (expo, deadband), the outer loop's setpoint
// or the failsafe into the attitude target and collective, integrates the yaw target, and on
// arming or a mode change captures the state the outer loops restart from.
//   in:  vehicle_status (the state machine's outputs of this tick), vehicle_attitude,
//        vehicle_local_position, manual_control_setpoint, outer_loop_setpoint
//   out: vehicle_attitude_setpoint (or, in rate mode / disarmed, rates directly:
//        vehicle_rates_setpoint), hold_capture on arming / mode change
// No I/O, no heap, not for interrupts.
#pragma once

#include <cstdint>

#include "firmware/hal/hal.hpp"
#include "firmware/math/math.hpp"
#include "firmware/params/params.hpp"
#include "firmware/stages/convert/convert.hpp"
#include "firmware/topics/topics.hpp"
#include "firmware/vehicle/vehicle.hpp"

namespace canopy::stages {

// Stick -1..1 -> rate with expo: max * (expo * x^3 + (1 - expo) * x).
float shape_rate(float stick, float max_rate, float expo);
// Stick with a centre deadband, rescaled so the output still spans -1..1.
float apply_deadband(float stick, float deadband);

struct ModeManagerParams {
  float rate_max_rp_dps = 360.0f;
  float rate_max_yaw_dps = 200.0f;
  float rate_expo = 0.3f;
  float angle_max_deg = 30.0f;
};
inline constexpr auto kModeManagerParams = params::table<ModeManagerParams>({
    params::field(&ModeManagerParams::rate_max_rp_dps, "rate_max_rp", 360.0f, 30.0f, 1800.0f,
                  "deg/s", "roll/pitch rate at full stick (rate mode)"),
    params::field(&ModeManagerParams::rate_max_yaw_dps, "rate_max_yaw", 200.0f, 30.0f, 1800.0f,
                  "deg/s", "yaw rate at full stick"),
    params::field(&ModeManagerParams::rate_expo, "rate_expo", 0.3f, 0.0f, 1.0f, "",
                  "stick expo (0 linear, 1 cubic)"),
    params::field(&ModeManagerParams::angle_max_deg, "angle_max", 30.0f, 5.0f, 70.0f, "deg",
                  "tilt at full stick (angle mode)"),
});
static_assert(params::check_table(kModeManagerParams));

struct ModeInput {
  uint64_t now_us = 0;
  float dt_s = 0.0f;                    // since the previous tick
  vehicle::Outputs vehicle{};           // this tick's state-machine outputs
  math::Quat<float> q = math::Quat<float>::Identity();
  LocalPosition position{};
  hal::PilotSticks sticks{};
  topics::OuterLoopSetpoint outer{};
  bool outer_new = false;               // outer was published since the previous tick
};

struct ModeOutput {
  topics::VehicleAttitudeSetpoint attitude{};   // rates_direct: skip the attitude loop
  topics::VehicleRatesSetpoint rates{};         // valid when attitude.rates_direct
  bool captured = false;                        // capture holds a new hold_capture
  topics::HoldCapture capture{};
};

class ModeManager {
 public:
  static constexpr float kYawSetpointLeadMaxRad = 0.5f;   // yaw target kept this close to yaw

  // hover_thr (the position stage's) x fs_descend (the rate stage's): the collective of a
  // failsafe landing without an outer loop.
  void configure(const ModeManagerParams& p, float hover_thr, float fs_descend) {
    cfg_ = p;
    land_collective_hover_ = hover_thr;
    land_collective_fraction_ = fs_descend;
  }
  // Rewrites every field of out (capture only when captured), so out may be kept across ticks.
  void update(const ModeInput& in, ModeOutput& out);
  // The collective of the last tick (the land detector's input).
  float collective() const { return collective_; }

 private:
  void capture(const ModeInput& in, bool armed_edge, bool mode_edge, ModeOutput& out);

  ModeManagerParams cfg_{};
  float land_collective_hover_ = 0.55f;
  float land_collective_fraction_ = 0.85f;
  float yaw_sp_ = 0.0f;
  float collective_ = 0.0f;
  math::Quat<float> att_sp_ = math::Quat<float>::Identity();
  bool was_armed_ = false;
  vehicle::Mode last_mode_ = vehicle::Mode::kAngle;
  uint32_t captures_ = 0;
  topics::HoldCapture last_capture_{};
};

}  // namespace canopy::stages

// position: the altitude / position stage (the outer loop, 100 Hz). Altitude hold on the
// throttle stick, position hold on the sticks in the heading frame, the failsafe's controlled
// descent, autonomous mode's guidance setpoint through the position controller, and the
// hover thrust learned in flight (firmware/hover_thrust, reset on arming, from the vertical
// acceleration, the derivative of vehicle_local_position's vz, against the vertical collective)
// as the feed-forward of the altitude and velocity loops. Takeoff: the vertical integrator
// ramps the collective (ki x the climb error, no limit below thrust_max) until lift-off is seen
// (height or climb rate), and only then does the estimator learn. Restarts from the mode
// manager's hold_capture.
//   in:  vehicle_status, vehicle_local_position, vehicle_attitude, manual_control_setpoint,
//        vehicle_attitude_setpoint (yaw target), vehicle_rates_setpoint (collective),
//        hold_capture, guidance_setpoint (autonomous mode: wants_guidance()),
//        trajectory_setpoint (offboard / mission / takeoff: wants_trajectory())
//   out: outer_loop_setpoint, hover_thrust_estimate
// No I/O, no heap, not for interrupts.
#pragma once

#include <cstdint>

#include "firmware/autonomy/autonomy.hpp"
#include "firmware/control/control.hpp"
#include "firmware/hal/hal.hpp"
#include "firmware/hover_thrust/hover_thrust.hpp"
#include "firmware/math/math.hpp"
#include "firmware/params/params.hpp"
#include "firmware/stages/convert/convert.hpp"
#include "firmware/topics/topics.hpp"
#include "firmware/vehicle/vehicle.hpp"

namespace canopy::stages {

struct PositionParams {
  float climb_max = 1.0f;
  float vel_max = 2.0f;
  float thr_deadband = 0.1f;
  float hover_thr = 0.55f;
  float land_speed = 0.5f;
  float alt_p = 1.0f, alt_vel_p = 4.0f, alt_vel_i = 2.0f;
  float pos_p = 0.95f, vel_p = 1.8f, vel_i = 0.4f;
  float tilt_max_auto_deg = 35.0f;
};
inline constexpr auto kPositionParams = params::table<PositionParams>({
    params::field(&PositionParams::climb_max, "climb_max", 1.0f, 0.1f, 5.0f, "m/s",
                  "climb rate at full stick (alt hold)"),
    params::field(&PositionParams::vel_max, "vel_max", 2.0f, 0.1f, 10.0f, "m/s",
                  "speed at full stick (pos hold)"),
    params::field(&PositionParams::thr_deadband, "thr_deadband", 0.1f, 0.0f, 0.4f, "",
                  "alt hold throttle centre deadband"),
    params::field(&PositionParams::hover_thr, "hover_thr", 0.55f, 0.1f, 0.9f, "",
                  "collective that hovers (start value)"),
    params::field(&PositionParams::land_speed, "land_speed", 0.5f, 0.1f, 3.0f, "m/s",
                  "failsafe landing descent rate"),
    params::field(&PositionParams::alt_p, "alt_p", 1.0f, 0.0f, 10.0f, "1/s",
                  "altitude P (m/s per m)"),
    params::field(&PositionParams::alt_vel_p, "alt_vel_p", 4.0f, 0.0f, 20.0f, "1/s", "climb-rate P"),
    params::field(&PositionParams::alt_vel_i, "alt_vel_i", 2.0f, 0.0f, 20.0f, "1/s^2",
                  "climb-rate I"),
    params::field(&PositionParams::pos_p, "pos_p", 0.95f, 0.0f, 10.0f, "1/s",
                  "position P (m/s per m)"),
    params::field(&PositionParams::vel_p, "vel_p", 1.8f, 0.0f, 20.0f, "1/s", "velocity P"),
    params::field(&PositionParams::vel_i, "vel_i", 0.4f, 0.0f, 20.0f, "1/s^2", "velocity I"),
    params::field(&PositionParams::tilt_max_auto_deg, "tilt_max_auto", 35.0f, 5.0f, 60.0f, "deg",
                  "tilt limit of pos hold"),
});
static_assert(params::check_table(kPositionParams));

struct PositionInput {
  uint64_t now_us = 0;
  uint32_t dt_us = 0;                    // since the previous run, clamped
  vehicle::Outputs vehicle{};
  LocalPosition position{};
  math::Quat<float> q = math::Quat<float>::Identity();
  hal::PilotSticks sticks{};
  float yaw_sp = 0.0f;                   // the mode manager's yaw target
  float collective = 0.0f;               // the collective flown (hover learning)
  bool capture_new = false;              // capture was published since the previous run
  topics::HoldCapture capture{};
  uint32_t capture_generation = 0;       // hold_capture messages so far
  const autonomy::Setpoint* guidance = nullptr;   // set exactly when wants_guidance()
};

class PositionStage {
 public:
  static constexpr float kHeightSetpointLeadMaxM = 1.0f;   // hold targets kept this close
  static constexpr float kYawSetpointLeadMaxRad = 0.5f;    // autonomy's yaw, led like a stick
  // Collective limit of the outer loops: all of it (the mixer's airmode keeps attitude
  // authority by shifting the collective down), so thrust/weight 1.17 still climbs and holds.
  static constexpr float kThrustMax = 1.0f;
  static constexpr float kLiftoffHeightM = 0.3f;     // above ground: off the ground
  static constexpr float kLiftoffClimbMS = 0.3f;     // or climbing at least this fast
  static constexpr float kHoverInputTauS = 0.05f;    // low-pass of accel and collective alike
  // A land failsafe without height (range_loss) sees touchdown on the dead-reckoned vertical
  // speed: the descent reached this fraction of land_speed, then stayed within kTouchdownStillMS
  // of zero for kTouchdownUs (the ground stopped it); the collective then drops to the least,
  // so the land detector disarms.
  static constexpr float kTouchdownDescendingFraction = 0.5f;
  static constexpr float kTouchdownStillMS = 0.2f;
  static constexpr uint64_t kTouchdownUs = 300'000;

  // Configures the altitude, position and velocity controllers; the first refusal is returned
  // (that controller keeps its previous configuration).
  Status<control::ConfigError> configure(const PositionParams& p);

  // This run flies the guidance's setpoint: the wiring must then pass it in PositionInput.
  static bool wants_guidance(const PositionInput& in) {
    return in.vehicle.armed() && in.vehicle.action == vehicle::FailsafeAction::kNone &&
           in.vehicle.mode == vehicle::Mode::kAutonomous && in.position.xy_valid;
  }

  // This run flies a ground station's target (offboard, mission, takeoff): the wiring passes
  // topics::TrajectorySetpoint as `guidance` once one was published (none: hold where the mode
  // began).
  static bool wants_trajectory(const PositionInput& in) {
    return in.vehicle.armed() && in.vehicle.action == vehicle::FailsafeAction::kNone &&
           vehicle::flies_trajectory(in.vehicle.mode) && in.position.xy_valid;
  }
  static constexpr float kTakeoffTargetAboveM = 0.2f;   // a target this far above: the takeoff ramp

  // One run. Returns the outer setpoint; hover() holds the hover estimate after it.
  topics::OuterLoopSetpoint update(const PositionInput& in);
  // True when the last update() changed the hover estimate.
  bool hover_updated() const { return hover_updated_; }
  topics::HoverThrustEstimate hover(uint64_t now_us) const {
    return topics::HoverThrustEstimate{now_us, hover_.hover_thrust(), hover_.valid()};
  }
  const hover_thrust::Status& hover_status() const { return hover_.status(); }
  bool airborne() const { return airborne_; }

 private:
  void apply_capture(const PositionInput& in);
  void step(const PositionInput& in);
  void learn_hover(const PositionInput& in);
  void autonomous(const PositionInput& in, const autonomy::Setpoint& sp);
  void dead_reckoned_touchdown(uint64_t now_us, float climb_rate);

  control::AltitudeController alt_;
  control::PositionController pos_;
  PositionParams lim_{};
  float height_sp_ = 0.0f;
  math::Vec3<float> pos_sp_ = math::Vec3<float>::Zero();
  uint32_t arms_seen_ = 0;
  // The setpoint for the mode manager.
  float collective_ = 0.0f;
  math::Quat<float> att_sp_ = math::Quat<float>::Identity();
  float yaw_rate_ff_ = 0.0f;
  bool valid_ = false;
  uint32_t reset_count_ = 0;
  float yaw_override_ = 0.0f;
  bool yaw_overridden_ = false;
  hover_thrust::Estimator hover_;
  bool hover_updated_ = false;
  bool airborne_ = false;          // lift-off seen since the last landing
  bool have_vz_ = false;
  float prev_vz_ = 0.0f;           // NED m/s, previous run
  float accel_up_lp_ = 0.0f;       // m/s^2, up +
  float collective_up_lp_ = 0.0f;  // vertical collective flown, same low-pass
  bool dr_descending_ = false;     // dead-reckoned land: the landing speed was reached
  uint64_t dr_still_since_us_ = 0; // ... and the descent has stopped since (0: moving)
  bool dr_touchdown_ = false;
};

}  // namespace canopy::stages

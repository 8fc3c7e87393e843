// position: the altitude / position stage (the outer loop, 100 Hz). Altitude hold on the
// throttle stick, position hold on the sticks in the heading frame, the failsafe's controlled
// descent, autonomous mode's guidance setpoint through the position controller, and the
// hover collective learned in steady flight. Restarts from the mode manager's hold_capture.
//   in:  vehicle_status, vehicle_local_position, vehicle_attitude, manual_control_setpoint,
//        vehicle_attitude_setpoint (yaw target), vehicle_rates_setpoint (collective),
//        hold_capture, guidance_setpoint (autonomous mode: wants_guidance())
//   out: outer_loop_setpoint, hover_thrust_estimate
// No I/O, no heap, not for interrupts.
#pragma once

#include <cstdint>

#include "firmware/autonomy/autonomy.hpp"
#include "firmware/control/control.hpp"
#include "firmware/hal/hal.hpp"
#include "firmware/math/math.hpp"
#include "firmware/stages/convert/convert.hpp"
#include "firmware/topics/topics.hpp"
#include "firmware/vehicle/vehicle.hpp"

namespace canopy::stages {

struct PositionLimits {
  float thr_deadband = 0.1f;    // stick centre deadband (alt/pos hold)
  float climb_max = 1.0f;       // m/s at full stick
  float vel_max = 2.0f;         // m/s at full stick
  float land_speed = 0.5f;      // m/s, failsafe descent
};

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
  static constexpr float kHoverLearnRate = 0.01f;          // per 100 Hz update (tau ~1 s)
  static constexpr float kHoverLearnMaxClimb = 0.2f;       // m/s: only learn near a steady hover

  Status<control::ConfigError> configure_altitude(const control::AltitudeControllerConfig& c) {
    return alt_.configure(c);
  }
  Status<control::ConfigError> configure_position(const control::PositionControllerConfig& c) {
    return pos_.configure(c);
  }
  Status<control::ConfigError> configure_velocity(const control::VelocityControllerConfig& c) {
    return pos_.configure_velocity(c);
  }
  void set_limits(const PositionLimits& l) { lim_ = l; }

  // This run flies the guidance's setpoint: the wiring must then pass it in PositionInput.
  static bool wants_guidance(const PositionInput& in) {
    return in.vehicle.armed() && in.vehicle.action == vehicle::FailsafeAction::kNone &&
           in.vehicle.mode == vehicle::Mode::kAutonomous && in.position.xy_valid;
  }

  // One run. Returns the outer setpoint; hover() holds the hover estimate after it.
  topics::OuterLoopSetpoint update(const PositionInput& in);
  // True when the last update() changed the hover estimate.
  bool hover_updated() const { return hover_updated_; }
  topics::HoverThrustEstimate hover(uint64_t now_us) const {
    return topics::HoverThrustEstimate{now_us, hover_learned_, hover_learned_ > 0.0f};
  }

 private:
  void apply_capture(const PositionInput& in);
  void step(const PositionInput& in);
  void autonomous(const PositionInput& in, const autonomy::Setpoint& sp);

  control::AltitudeController alt_;
  control::PositionController pos_;
  PositionLimits lim_{};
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
  float hover_learned_ = 0.0f;   // 0: not learned yet
  bool hover_updated_ = false;
};

}  // namespace canopy::stages

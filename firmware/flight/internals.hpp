// flight internals (private to firmware/flight): the stages FlightCore owns, the topics they
// meet on, and the parameter plumbing. Not a public header.
#pragma once

#include <array>
#include <cstdint>

#include "firmware/autonomy/autonomy.hpp"
#include "firmware/control/control.hpp"
#include "firmware/estimation/estimation.hpp"
#include "firmware/flight/flight.hpp"
#include "firmware/math/math.hpp"
#include "firmware/stages/convert/convert.hpp"
#include "firmware/stages/estimator/estimator.hpp"
#include "firmware/stages/attitude/attitude.hpp"
#include "firmware/stages/imu_filter/imu_filter.hpp"
#include "firmware/stages/mode_manager/mode_manager.hpp"
#include "firmware/stages/network/network.hpp"
#include "firmware/stages/position/position.hpp"
#include "firmware/stages/mixer/mixer.hpp"
#include "firmware/stages/rate/rate.hpp"
#include "firmware/topics/topics.hpp"

namespace canopy::flight {

using math::Quat;
using math::Vec3;

// Controller gains and filter cutoffs: declared here, beside the wiring that applies them
// (the control/estimation algorithms never read parameters themselves).
inline constexpr params::ParamDef kControlParams[] = {
    params::float_param("rate_roll_p", 0.15f, 0.0f, 2.0f, "", "roll rate P (torque per rad/s)"),
    params::float_param("rate_roll_i", 0.2f, 0.0f, 5.0f, "", "roll rate I"),
    params::float_param("rate_roll_d", 0.003f, 0.0f, 0.1f, "", "roll rate D (on measurement)"),
    params::float_param("rate_pitch_p", 0.15f, 0.0f, 2.0f, "", "pitch rate P"),
    params::float_param("rate_pitch_i", 0.2f, 0.0f, 5.0f, "", "pitch rate I"),
    params::float_param("rate_pitch_d", 0.003f, 0.0f, 0.1f, "", "pitch rate D"),
    // Yaw: reaction torque is small (k_Q / k_T ~ 0.013 m on the default airframe), so the yaw
    // rate loop needs more gain than PX4's 0.2 to settle a 90 deg turn within 2 s.
    params::float_param("rate_yaw_p", 0.6f, 0.0f, 2.0f, "", "yaw rate P"),
    params::float_param("rate_yaw_i", 0.3f, 0.0f, 5.0f, "", "yaw rate I"),
    params::float_param("rate_i_limit", 0.3f, 0.0f, 1.0f, "", "rate integrator clamp (torque)"),
    params::float_param("gyro_lpf_hz", 80.0f, 0.0f, 400.0f, "Hz", "gyro low-pass (0 off)"),
    params::float_param("dterm_lpf_hz", 40.0f, 0.0f, 400.0f, "Hz", "D-term low-pass (0 off)"),
    params::float_param("att_p_rp", 6.5f, 0.0f, 20.0f, "1/s", "attitude P roll/pitch"),
    params::float_param("att_p_yaw", 2.8f, 0.0f, 20.0f, "1/s", "attitude P yaw"),
    params::float_param("att_rate_max", 220.0f, 30.0f, 1000.0f, "deg/s", "attitude loop rate limit"),
    params::bool_param("airmode", true, "mixer keeps authority at zero throttle"),
    params::float_param("ahrs_kp", 0.25f, 0.0f, 10.0f, "1/s", "Mahony accel/mag gain"),
    params::float_param("ahrs_ki", 0.02f, 0.0f, 1.0f, "1/s^2", "Mahony gyro-bias gain"),
    params::bool_param("ahrs_acc_comp", true,
                       "remove flow-derived horizontal acceleration from the AHRS accel"),
    params::float_param("alt_p", 1.0f, 0.0f, 10.0f, "1/s", "altitude P (m/s per m)"),
    params::float_param("alt_vel_p", 4.0f, 0.0f, 20.0f, "1/s", "climb-rate P"),
    params::float_param("alt_vel_i", 2.0f, 0.0f, 20.0f, "1/s^2", "climb-rate I"),
    params::float_param("pos_p", 0.95f, 0.0f, 10.0f, "1/s", "position P (m/s per m)"),
    params::float_param("vel_p", 1.8f, 0.0f, 20.0f, "1/s", "velocity P"),
    params::float_param("vel_i", 0.4f, 0.0f, 20.0f, "1/s^2", "velocity I"),
    params::float_param("tilt_max_auto", 35.0f, 5.0f, 60.0f, "deg", "tilt limit of pos hold"),
};
static_assert(params::check_group(kControlParams) == params::DefError::kNone);

// Autonomous mode: the guidance limits (firmware/autonomy) as parameters.
// Index order matches autonomy::WaypointFrame / autonomy::YawSource.
inline constexpr const char* kWaypointFrameNames[] = {"world", "heading"};
inline constexpr const char* kYawSourceNames[] = {"quat", "bearing"};
inline constexpr params::ParamDef kAutonomyParams[] = {
    params::float_param("auto_speed", autonomy::kDefaultSpeedMaxMS, 0.1f, 5.0f, "m/s",
                        "autonomous speed limit"),
    // The network's step is an offset per label period (20 fps): velocity = pace x step / period.
    params::float_param("auto_pace", 1.0f, 0.25f, 5.0f, "x",
                        "autonomous pace: network step scale (1: the labels' own speed)"),
    params::float_param("auto_yaw_rate", autonomy::kDefaultYawRateMaxDegS, 5.0f,
                        autonomy::kMaxYawRateLimitDegS,
                        "deg/s", "autonomous turn-rate limit (the network's turn)"),
    params::float_param("auto_h_min", autonomy::kDefaultHeightMinM, 0.3f, 10.0f, "m",
                        "autonomous height band: floor (AGL)"),
    params::float_param("auto_h_max", autonomy::kDefaultHeightMaxM, 0.5f, 20.0f, "m",
                        "autonomous height band: ceiling (AGL, under the canopy)"),
    params::float_param("auto_wp_max", autonomy::kDefaultWaypointMaxM, 0.1f, 20.0f, "m",
                        "network waypoint offset above this is rejected"),
    params::int_param("auto_max_age_ms", static_cast<int32_t>(autonomy::kDefaultMaxAgeUs / 1000u), 50,
                      2000, "ms", "network output older than this -> hold"),
    // How the network's outputs are read (defaults: the shipped forest model's labels).
    params::enum_param("auto_wp_frame", 1, kWaypointFrameNames,
                       "waypoint axes: world (NED) or heading (forward/right/down at capture)"),
    params::enum_param("auto_yaw_src", 1, kYawSourceNames,
                       "yaw target: quat (network quaternion) or bearing (along the step)"),
    params::float_param("auto_fence", 0.0f, 0.0f, autonomy::kMaxFenceRadiusM, "m",
                        "autonomous geofence: radius around home (arming point), own estimate; 0 off"),
};
static_assert(params::check_group(kAutonomyParams) == params::DefError::kNone);

inline constexpr uint32_t kAttitudeRateHz = 500;
inline constexpr uint32_t kPositionRateHz = 100;
inline constexpr uint32_t kRxRateHz = 100;
inline constexpr uint32_t kTelemetryRateHz = 50;
inline constexpr uint32_t kCliRateHz = 50;
inline constexpr uint32_t kNetworkRateHz = kNetworkSlotHz;
using stages::kDegToRad;
using stages::kRadToDeg;
// A rangefinder return younger than this still drives the IMU-loss descent and land detector.
inline constexpr uint64_t kRangeFreshUs = 250'000;

// Handles into the parameter store, resolved once at init.
struct ParamHandles {
  params::Handle rate_max_rp, rate_max_yaw, rate_expo, angle_max, climb_max, vel_max,
      thr_deadband, hover_thr, motor_idle, land_speed, fs_descend, imu_timeout_ms, rc_timeout_ms,
      arm_max_tilt, arm_thr_max, auto_disarm_ms, gyro_cal_ms, loop_rate;
  params::Handle rate_p[3], rate_i[3], rate_d[3], rate_i_limit, gyro_lpf_hz, dterm_lpf_hz,
      att_p_rp, att_p_yaw, att_rate_max, airmode, ahrs_kp, ahrs_ki, ahrs_acc_comp, alt_p, alt_vel_p,
      alt_vel_i,
      pos_p, vel_p, vel_i, tilt_max_auto;
  params::Handle auto_speed, auto_yaw_rate, auto_pace, auto_h_min, auto_h_max, auto_wp_max,
      auto_max_age_ms;
  params::Handle auto_wp_frame, auto_yaw_src, auto_fence;
};

// The latest message of a topic, or `fallback` while none has been published.
template <typename T>
T latest(const topics::Hub& hub, const T& fallback = T{}) {
  T m = fallback;
  hub.get<T>().read(m);
  return m;
}

// The pilot's sticks as the hal gave them (defaults before the first message).
inline hal::PilotSticks sticks_of(const topics::Hub& hub) {
  hal::PilotSticks p{};
  topics::ManualControlSetpoint m{};
  if (hub.get<topics::ManualControlSetpoint>().read(m) == 0) return p;
  p.timestamp_us = m.timestamp_sample;
  p.roll = m.roll;
  p.pitch = m.pitch;
  p.yaw = m.yaw;
  p.throttle = m.throttle;
  p.mode = static_cast<hal::ModeSwitch>(m.mode_slot);
  p.arm = m.arm;
  return p;
}
// Board time the pilot's last message arrived (vehicle::kNever before the first).
inline uint64_t rc_last_us(const topics::Hub& hub) {
  topics::ManualControlSetpoint m{};
  return hub.get<topics::ManualControlSetpoint>().read(m) == 0 ? vehicle::kNever : m.timestamp;
}

// The vehicle state machine's outputs as vehicle_status carries them.
inline vehicle::Outputs outputs_of(const topics::Hub& hub) {
  vehicle::Outputs o{};
  topics::VehicleStatus st{};
  if (hub.get<topics::VehicleStatus>().read(st) == 0) return o;
  o.state = static_cast<vehicle::ArmState>(st.arming_state);
  o.mode = static_cast<vehicle::Mode>(st.nav_state);
  o.action = static_cast<vehicle::FailsafeAction>(st.failsafe_action);
  o.failsafes = st.failsafe_flags;
  return o;
}

inline topics::SensorsStatusImu imu_status(const topics::Hub& hub) {
  topics::SensorsStatusImu st{};
  st.last_sample_us = vehicle::kNever;
  hub.get<topics::SensorsStatusImu>().read(st);
  return st;
}

// Swallows CLI output when a board has no console.
class NullConsole final : public hal::Console {
 public:
  std::size_t read(std::span<char>) override { return 0; }
  void write(std::span<const char>) override {}
};

struct Internals {
  Internals(FlightCore& c, hal::Console* console, const console::Cli::Config& cli_config)
      : core(c), cli(console != nullptr ? *console : null_console, cli_config) {}

  FlightCore& core;
  NullConsole null_console;
  console::Cli cli;
  ParamHandles h{};
  uint32_t param_generation = UINT32_MAX;
  bool params_valid = true;
  bool resolved = false;

  topics::Hub hub;

  // Stages, in data-path order (each header states its topics in and out).
  stages::ImuFilter imu_filter;
  stages::Estimator estimator;
  stages::ModeManager mode;
  stages::AttitudeStage attitude;
  stages::RateStage rate;
  stages::MixerStage mixer;
  stages::PositionStage position;
  stages::NetworkStage network;

  // Subscriptions that need news, not just the latest message.
  topics::Subscription<topics::SensorCombined> sensor_sub{hub.get<topics::SensorCombined>()};
  topics::Subscription<topics::VehicleTorqueSetpoint> torque_sub{hub.get<topics::VehicleTorqueSetpoint>()};
  topics::Subscription<topics::OuterLoopSetpoint> outer_sub{hub.get<topics::OuterLoopSetpoint>()};
  topics::Subscription<topics::HoldCapture> capture_sub_position{hub.get<topics::HoldCapture>()};
  topics::Subscription<topics::HoldCapture> capture_sub_network{hub.get<topics::HoldCapture>()};

  // Cached parameter values (re-read when the store's generation moves).
  float rate_max_rp = 0, rate_max_yaw = 0, rate_expo = 0, angle_max = 0, climb_max = 0,
        vel_max = 0, thr_deadband = 0, hover_thr = 0.5f, motor_idle = 0, land_speed = 0,
        fs_descend = 0;

  // Timing of the slower tasks.
  uint64_t last_att_us = 0;
  uint64_t last_pos_us = 0;
};

}  // namespace canopy::flight

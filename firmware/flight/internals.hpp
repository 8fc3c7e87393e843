// flight internals (private to firmware/flight): the stages FlightCore owns, the topics they
// meet on, and the parameter plumbing. Not a public header.
#pragma once

#include <array>
#include <cstdint>

#include "firmware/battery/battery.hpp"
#include "firmware/flight/flight.hpp"
#include "firmware/math/math.hpp"
#include "firmware/stages/attitude/attitude.hpp"
#include "firmware/stages/convert/convert.hpp"
#include "firmware/stages/crash_detect/crash_detect.hpp"
#include "firmware/stages/estimator/estimator.hpp"
#include "firmware/stages/imu_filter/imu_filter.hpp"
#include "firmware/stages/mixer/mixer.hpp"
#include "firmware/stages/mode_manager/mode_manager.hpp"
#include "firmware/stages/network/network.hpp"
#include "firmware/stages/position/position.hpp"
#include "firmware/stages/rate/rate.hpp"
#include "firmware/stages/sensor_check/sensor_check.hpp"
#include "firmware/topics/topics.hpp"

namespace canopy::flight {

using math::Quat;
using math::Vec3;

inline constexpr uint32_t kAttitudeRateHz = 500;
inline constexpr uint32_t kPositionRateHz = 100;
inline constexpr uint32_t kRxRateHz = 100;
inline constexpr uint32_t kTelemetryRateHz = 50;
inline constexpr uint32_t kCliRateHz = 50;
inline constexpr uint32_t kNetworkRateHz = kNetworkSlotHz;
using stages::kRadToDeg;
// A rangefinder return younger than this still drives the IMU-loss descent and land detector.
inline constexpr uint64_t kRangeFreshUs = 250'000;

// The latest message of a topic, or `fallback` while none has been published.
template <typename T>
T latest(const topics::Hub& hub, const T& fallback = T{}) {
  T m;
  if (hub.get<T>().read(m) == 0) m = fallback;
  return m;
}

// vehicle_status of the state machine's outputs, and back.
inline topics::VehicleStatus status_of(const vehicle::Outputs& o, uint64_t now_us) {
  topics::VehicleStatus st{};
  st.timestamp = now_us;
  st.arming_state = static_cast<uint8_t>(o.state);
  st.nav_state = static_cast<uint8_t>(o.mode);
  st.failsafe_action = static_cast<uint8_t>(o.action);
  st.failsafe_flags = o.failsafes;
  st.failsafe = o.failsafes != 0 && o.action != vehicle::FailsafeAction::kNone;   // not a commanded land
  return st;
}
inline vehicle::Outputs outputs_of(const topics::VehicleStatus& st) {
  vehicle::Outputs o{};
  o.state = static_cast<vehicle::ArmState>(st.arming_state);
  o.mode = static_cast<vehicle::Mode>(st.nav_state);
  o.action = static_cast<vehicle::FailsafeAction>(st.failsafe_action);
  o.failsafes = st.failsafe_flags;
  return o;
}
inline vehicle::Outputs outputs_of(const topics::Hub& hub) {
  return outputs_of(latest(hub, status_of(vehicle::Outputs{}, 0)));
}

// The pilot's sticks as the hal gave them (hal defaults before the first message).
inline topics::ManualControlSetpoint no_sticks() {
  const hal::PilotSticks p{};
  topics::ManualControlSetpoint m{};
  m.timestamp = vehicle::kNever;   // never received
  m.roll = p.roll;
  m.pitch = p.pitch;
  m.yaw = p.yaw;
  m.throttle = p.throttle;
  m.arm = p.arm;
  m.mode_slot = static_cast<uint8_t>(p.mode);
  return m;
}
inline hal::PilotSticks sticks_of(const topics::ManualControlSetpoint& m) {
  hal::PilotSticks p{};
  p.timestamp_us = m.timestamp_sample;
  p.roll = m.roll;
  p.pitch = m.pitch;
  p.yaw = m.yaw;
  p.throttle = m.throttle;
  p.mode = static_cast<hal::ModeSwitch>(m.mode_slot);
  p.arm = m.arm;
  return p;
}
inline topics::SensorsStatusImu no_imu_status() {
  topics::SensorsStatusImu st{};
  st.last_sample_us = vehicle::kNever;
  return st;
}

inline const topics::VehicleStatus kNoStatus = status_of(vehicle::Outputs{}, 0);

// Swallows CLI output when a board has no console.
class NullConsole final : public hal::Console {
 public:
  std::size_t read(std::span<char>) override { return 0; }
  void write(std::span<const char>) override {}
};

struct Internals {
  Internals(FlightCore& c, hal::Console* console, const console::Cli::Config& cli_config)
      : core(c), cli(console != nullptr ? *console : null_console, cli_config) {
    // What a task reads of these before their first message (topics::Topic::seed).
    hub.get<topics::VehicleStatus>().seed(kNoStatus);
    hub.get<topics::ManualControlSetpoint>().seed(no_sticks());
    hub.get<topics::SensorsStatusImu>().seed(no_imu_status());
  }

  FlightCore& core;
  NullConsole null_console;
  console::Cli cli;
  uint32_t param_generation = UINT32_MAX;
  bool params_valid = true;

  topics::Hub hub;

  // Stages, in data-path order (each header states its topics in and out).
  stages::ImuFilter imu_filter;
  stages::Estimator estimator;
  stages::ModeManager mode;
  stages::ModeOutput mode_out;   // the mode manager's output, kept (not zeroed per tick)
  stages::AttitudeStage attitude;
  stages::RateStage rate;
  stages::MixerStage mixer;
  stages::PositionStage position;
  stages::NetworkStage network;
  stages::CrashDetector crash;
  stages::SensorCheck sensor_check;
  uint64_t flow_last_us = vehicle::kNever;   // the latest optical-flow sample (board time)
  battery::Monitor battery;
  bool battery_connected = false;   // as last published

  // Each task's subscriptions (a copy refreshed only on news; see topics::SubscriptionData).
  template <typename T>
  using Data = topics::SubscriptionData<T>;
  struct ImuIn {
    explicit ImuIn(const topics::Hub& h) : status(h.get<topics::VehicleStatus>()) {}
    Data<topics::VehicleStatus> status;
  } imu_in{hub};
  struct RateIn {
    explicit RateIn(const topics::Hub& h)
        : sensor(h.get<topics::SensorCombined>()), status(h.get<topics::VehicleStatus>()),
          rates(h.get<topics::VehicleRatesSetpoint>()), hover(h.get<topics::HoverThrustEstimate>()),
          range(h.get<topics::RangeHeight>()), capture(h.get<topics::HoldCapture>()),
          allocator(h.get<topics::ControlAllocatorStatus>()) {}
    topics::Subscription<topics::SensorCombined> sensor;
    Data<topics::VehicleStatus> status;
    Data<topics::VehicleRatesSetpoint> rates;
    Data<topics::HoverThrustEstimate> hover;
    Data<topics::RangeHeight> range;
    Data<topics::HoldCapture> capture;
    Data<topics::ControlAllocatorStatus> allocator;
  } rate_in{hub};
  struct MotorsIn {
    explicit MotorsIn(const topics::Hub& h)
        : torque(h.get<topics::VehicleTorqueSetpoint>()), status(h.get<topics::VehicleStatus>()) {}
    topics::Subscription<topics::VehicleTorqueSetpoint> torque;
    Data<topics::VehicleStatus> status;
  } motors_in{hub};
  struct AttitudeIn {
    explicit AttitudeIn(const topics::Hub& h)
        : attitude(h.get<topics::VehicleAttitude>()), position(h.get<topics::VehicleLocalPosition>()),
          sticks(h.get<topics::ManualControlSetpoint>()),
          imu(h.get<topics::SensorsStatusImu>()), range(h.get<topics::RangeHeight>()),
          outer(h.get<topics::OuterLoopSetpoint>()), sensor(h.get<topics::SensorCombined>()) {}
    Data<topics::VehicleAttitude> attitude;
    Data<topics::VehicleLocalPosition> position;
    Data<topics::ManualControlSetpoint> sticks;
    Data<topics::SensorsStatusImu> imu;
    Data<topics::RangeHeight> range;
    Data<topics::OuterLoopSetpoint> outer;
    Data<topics::SensorCombined> sensor;   // crash detection
  } attitude_in{hub};
  struct PositionIn {
    explicit PositionIn(const topics::Hub& h)
        : status(h.get<topics::VehicleStatus>()), position(h.get<topics::VehicleLocalPosition>()),
          attitude(h.get<topics::VehicleAttitude>()),
          sticks(h.get<topics::ManualControlSetpoint>()),
          attitude_sp(h.get<topics::VehicleAttitudeSetpoint>()), rates(h.get<topics::VehicleRatesSetpoint>()),
          capture(h.get<topics::HoldCapture>()), trajectory(h.get<topics::TrajectorySetpoint>()) {}
    Data<topics::VehicleStatus> status;
    Data<topics::VehicleLocalPosition> position;
    Data<topics::VehicleAttitude> attitude;
    Data<topics::ManualControlSetpoint> sticks;
    Data<topics::VehicleAttitudeSetpoint> attitude_sp;
    Data<topics::VehicleRatesSetpoint> rates;
    topics::Subscription<topics::HoldCapture> capture;
    Data<topics::TrajectorySetpoint> trajectory;   // a ground station's target (firmware/gcs)
  } position_in{hub};
  struct NetworkIn {
    explicit NetworkIn(const topics::Hub& h)
        : status(h.get<topics::VehicleStatus>()), position(h.get<topics::VehicleLocalPosition>()),
          attitude(h.get<topics::VehicleAttitude>()), capture(h.get<topics::HoldCapture>()) {}
    Data<topics::VehicleStatus> status;
    Data<topics::VehicleLocalPosition> position;
    Data<topics::VehicleAttitude> attitude;
    topics::Subscription<topics::HoldCapture> capture;   // the network stage's own
  } network_in{hub};

  // What was last published of the topics sent only on change.
  bool saturated_published = false;
  bool status_published = false;
  vehicle::Outputs last_status{};
  bool last_params_valid = true;

  // Timing of the slower tasks.
  uint64_t last_att_us = 0;
  uint64_t last_pos_us = 0;
  // trajectory_setpoint's generation at the last hold_capture (arming, mode change): only a
  // target published after it is flown, never one left from an earlier mode or flight.
  uint32_t trajectory_generation_at_capture = 0;
};

}  // namespace canopy::flight

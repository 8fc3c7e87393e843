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
  uint32_t param_generation = UINT32_MAX;
  bool params_valid = true;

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

  // Timing of the slower tasks.
  uint64_t last_att_us = 0;
  uint64_t last_pos_us = 0;
};

}  // namespace canopy::flight

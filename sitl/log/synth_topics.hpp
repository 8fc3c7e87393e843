// sitl/log synthetic topics: plain structs shaped like the flight core's topics (each with its
// canopy::StructDesc), and a deterministic 1 kHz "flight" that fills them. Used by
// canopy-ulog-synth, the ulog tests and the logger benchmark until the core publishes real
// topics. Host only; header-only.
#pragma once

#include <array>
#include <cmath>
#include <cstddef>
#include <cstdint>
#include <span>

#include "firmware/base/base.hpp"
#include "firmware/params/params.hpp"

namespace canopy::sitl::log {

#define CANOPY_SYNTH_FIELD(T, f, type, n) \
  ::canopy::FieldDesc { #f, ::canopy::FieldType::type, n, static_cast<uint16_t>(offsetof(T, f)) }

struct VehicleAttitude { uint64_t timestamp; float q[4]; };
struct AttitudeSetpoint { uint64_t timestamp; float q_d[4]; float thrust; };
struct AngularVelocity { uint64_t timestamp; float xyz[3]; };
struct RateSetpoint { uint64_t timestamp; float roll; float pitch; float yaw; float thrust; };
struct ActuatorMotors { uint64_t timestamp; float control[4]; };
struct LocalPosition { uint64_t timestamp; float x; float y; float z; float vx; float vy; float vz; float heading; };
// A hole after the three bytes (offset 11): logged as _padding0.
struct VehicleStatus { uint64_t timestamp; uint8_t nav_state; uint8_t arming_state; bool failsafe; uint32_t failsafe_flags; };
struct BatteryStatus { uint64_t timestamp; float voltage_v; float current_a; float remaining; };
struct NetworkOutput { uint64_t timestamp; float position[3]; float q[4]; uint32_t inference_us; };

inline constexpr FieldDesc kAttFields[] = {CANOPY_SYNTH_FIELD(VehicleAttitude, timestamp, kUint64, 1),
                                           CANOPY_SYNTH_FIELD(VehicleAttitude, q, kFloat, 4)};
inline constexpr FieldDesc kAttSpFields[] = {CANOPY_SYNTH_FIELD(AttitudeSetpoint, timestamp, kUint64, 1),
                                             CANOPY_SYNTH_FIELD(AttitudeSetpoint, q_d, kFloat, 4),
                                             CANOPY_SYNTH_FIELD(AttitudeSetpoint, thrust, kFloat, 1)};
inline constexpr FieldDesc kRateFields[] = {CANOPY_SYNTH_FIELD(AngularVelocity, timestamp, kUint64, 1),
                                            CANOPY_SYNTH_FIELD(AngularVelocity, xyz, kFloat, 3)};
inline constexpr FieldDesc kRateSpFields[] = {
    CANOPY_SYNTH_FIELD(RateSetpoint, timestamp, kUint64, 1), CANOPY_SYNTH_FIELD(RateSetpoint, roll, kFloat, 1),
    CANOPY_SYNTH_FIELD(RateSetpoint, pitch, kFloat, 1), CANOPY_SYNTH_FIELD(RateSetpoint, yaw, kFloat, 1),
    CANOPY_SYNTH_FIELD(RateSetpoint, thrust, kFloat, 1)};
inline constexpr FieldDesc kMotorFields[] = {CANOPY_SYNTH_FIELD(ActuatorMotors, timestamp, kUint64, 1),
                                             CANOPY_SYNTH_FIELD(ActuatorMotors, control, kFloat, 4)};
inline constexpr FieldDesc kPosFields[] = {
    CANOPY_SYNTH_FIELD(LocalPosition, timestamp, kUint64, 1), CANOPY_SYNTH_FIELD(LocalPosition, x, kFloat, 1),
    CANOPY_SYNTH_FIELD(LocalPosition, y, kFloat, 1), CANOPY_SYNTH_FIELD(LocalPosition, z, kFloat, 1),
    CANOPY_SYNTH_FIELD(LocalPosition, vx, kFloat, 1), CANOPY_SYNTH_FIELD(LocalPosition, vy, kFloat, 1),
    CANOPY_SYNTH_FIELD(LocalPosition, vz, kFloat, 1), CANOPY_SYNTH_FIELD(LocalPosition, heading, kFloat, 1)};
inline constexpr FieldDesc kStatusFields[] = {
    CANOPY_SYNTH_FIELD(VehicleStatus, timestamp, kUint64, 1), CANOPY_SYNTH_FIELD(VehicleStatus, nav_state, kUint8, 1),
    CANOPY_SYNTH_FIELD(VehicleStatus, arming_state, kUint8, 1), CANOPY_SYNTH_FIELD(VehicleStatus, failsafe, kBool, 1),
    CANOPY_SYNTH_FIELD(VehicleStatus, failsafe_flags, kUint32, 1)};
inline constexpr FieldDesc kBatteryFields[] = {
    CANOPY_SYNTH_FIELD(BatteryStatus, timestamp, kUint64, 1), CANOPY_SYNTH_FIELD(BatteryStatus, voltage_v, kFloat, 1),
    CANOPY_SYNTH_FIELD(BatteryStatus, current_a, kFloat, 1), CANOPY_SYNTH_FIELD(BatteryStatus, remaining, kFloat, 1)};
inline constexpr FieldDesc kNetFields[] = {
    CANOPY_SYNTH_FIELD(NetworkOutput, timestamp, kUint64, 1), CANOPY_SYNTH_FIELD(NetworkOutput, position, kFloat, 3),
    CANOPY_SYNTH_FIELD(NetworkOutput, q, kFloat, 4), CANOPY_SYNTH_FIELD(NetworkOutput, inference_us, kUint32, 1)};
#undef CANOPY_SYNTH_FIELD

template <typename T, std::size_t N>
constexpr StructDesc describe(const char* name, const FieldDesc (&fields)[N]) {
  return StructDesc{name, fields, static_cast<uint16_t>(N), static_cast<uint16_t>(sizeof(T))};
}

inline constexpr StructDesc kAttDesc = describe<VehicleAttitude>("vehicle_attitude", kAttFields);
inline constexpr StructDesc kAttSpDesc = describe<AttitudeSetpoint>("vehicle_attitude_setpoint", kAttSpFields);
inline constexpr StructDesc kRateDesc = describe<AngularVelocity>("vehicle_angular_velocity", kRateFields);
inline constexpr StructDesc kRateSpDesc = describe<RateSetpoint>("vehicle_rates_setpoint", kRateSpFields);
inline constexpr StructDesc kMotorDesc = describe<ActuatorMotors>("actuator_motors", kMotorFields);
inline constexpr StructDesc kPosDesc = describe<LocalPosition>("vehicle_local_position", kPosFields);
inline constexpr StructDesc kTruthDesc = describe<LocalPosition>("vehicle_local_position_groundtruth", kPosFields);
inline constexpr StructDesc kStatusDesc = describe<VehicleStatus>("vehicle_status", kStatusFields);
inline constexpr StructDesc kBatteryDesc = describe<BatteryStatus>("battery_status", kBatteryFields);
inline constexpr StructDesc kNetDesc = describe<NetworkOutput>("network_output", kNetFields);

// The synthetic flight's parameters (logged at start; rate_roll_p is changed mid-flight).
inline constexpr params::ParamDef kSynthParams[] = {
    params::float_param("rate_roll_p", 0.15f, 0.0f, 1.0f, "", "roll rate P gain"),
    params::float_param("att_roll_p", 6.5f, 0.0f, 20.0f, "1/s", "roll attitude P gain"),
    params::int_param("loop_rate", 1000, 100, 8000, "Hz", "gyro loop rate"),
    params::bool_param("auto_fence", false, "keep inside the geofence"),
};

// Native publish rates of the synthetic flight (the logger's profile then thins them).
inline constexpr uint32_t kTickHz = 1000;
inline constexpr uint32_t kPositionDivider = 10;   // 100 Hz
inline constexpr uint32_t kStatusDivider = 20;     // 50 Hz
inline constexpr uint32_t kNetworkDivider = 50;    // 20 Hz: one inference each

// Every topic of the synthetic flight; step(k) publishes what is due at tick k.
struct SynthFlight {
  VehicleAttitude att{};
  AttitudeSetpoint att_sp{};
  AngularVelocity rates{};
  RateSetpoint rate_sp{};
  ActuatorMotors motors{};
  LocalPosition pos{};
  LocalPosition truth{};
  VehicleStatus status{};
  BatteryStatus battery{};
  NetworkOutput net{};

  void step(uint64_t tick, uint64_t now_us) {
    const float t = static_cast<float>(now_us) * 1e-6f;
    const float roll_sp = 0.2f * std::sin(0.5f * t);
    const float roll = 0.2f * std::sin(0.5f * t - 0.15f);
    att = {now_us, {std::cos(roll / 2), std::sin(roll / 2), 0.0f, 0.0f}};
    att_sp = {now_us, {std::cos(roll_sp / 2), std::sin(roll_sp / 2), 0.0f, 0.0f}, 0.5f};
    rates = {now_us, {0.1f * std::cos(0.5f * t - 0.15f), 0.0f, 0.0f}};
    rate_sp = {now_us, 0.1f * std::cos(0.5f * t), 0.0f, 0.0f, 0.5f};
    motors = {now_us, {0.5f + 0.1f * roll, 0.5f - 0.1f * roll, 0.5f - 0.1f * roll, 0.5f + 0.1f * roll}};
    if (tick % kPositionDivider == 0) {
      truth = {now_us, 5.0f * std::cos(0.1f * t), 5.0f * std::sin(0.1f * t), -3.0f,
               -0.5f * std::sin(0.1f * t), 0.5f * std::cos(0.1f * t), 0.0f, 0.1f * t};
      pos = truth;
      pos.x += 0.05f * std::sin(3.0f * t);
      pos.y += 0.05f * std::cos(2.0f * t);
    }
    if (tick % kStatusDivider == 0) {
      status = {now_us, static_cast<uint8_t>(t < 2.0f ? 1 : 2), 2, false, 0u};
      battery = {now_us, 16.8f - 0.01f * t, 8.0f, 1.0f - 0.001f * t};
    }
    if (tick % kNetworkDivider == 0) net = {now_us, {1.0f, 0.1f * roll, 0.0f}, {1.0f, 0.0f, 0.0f, 0.0f}, 3100u};
  }
};

struct SynthTopic {
  const StructDesc* desc;
  const void* latest;
  uint32_t native_hz;   // how often step() publishes it
};
inline constexpr std::size_t kSynthTopicCount = 10;
inline std::array<SynthTopic, kSynthTopicCount> topics(const SynthFlight& f) {
  constexpr uint32_t kPosHz = kTickHz / kPositionDivider, kStatusHz = kTickHz / kStatusDivider;
  return {{{&kAttDesc, &f.att, kTickHz}, {&kAttSpDesc, &f.att_sp, kTickHz}, {&kRateDesc, &f.rates, kTickHz},
           {&kRateSpDesc, &f.rate_sp, kTickHz}, {&kMotorDesc, &f.motors, kTickHz}, {&kPosDesc, &f.pos, kPosHz},
           {&kTruthDesc, &f.truth, kPosHz}, {&kStatusDesc, &f.status, kStatusHz},
           {&kBatteryDesc, &f.battery, kStatusHz}, {&kNetDesc, &f.net, kTickHz / kNetworkDivider}}};
}

}  // namespace canopy::sitl::log

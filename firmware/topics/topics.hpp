// topics: the flight core's typed publish/subscribe (in the spirit of PX4's uORB). Owns the
// message structs (plain data, each beginning with `uint64_t timestamp`, board microseconds,
// named after PX4's uORB messages), their canopy::StructDesc field tables, the per-topic
// seqlock and generation counter, and the registry (Hub) a logger iterates.
// Never allocates, never blocks, never reads a clock. One publisher per topic; any number of
// subscribers. A topic's publisher and readers share one context (the scheduler's tasks) and
// copy plainly (or read the topic's copy in place: SubscriptionData); a topic that a driver publishes from an interrupt is Context::kIsr, published
// and read through a seqlock (no critical section; see SeqLock and Context). No locks either way.
#pragma once

#include <array>
#include <atomic>
#include <cstddef>
#include <cstdint>
#include <cstring>
#include <span>
#include <tuple>
#include <type_traits>
#include <utility>

#include "firmware/base/base.hpp"

namespace canopy::topics {

// ---- messages ------------------------------------------------------------------------------
// Units SI, frames NED (world) / FRD (body), quaternions Hamilton (w, x, y, z) body to world.
// Fields are ordered so no struct has padding before its last field (checked below): a
// logger may write the first packed_size(desc) bytes of a message as its ULog data.

inline constexpr std::size_t kMaxMotors = 8;          // = hal::kMaxMotors (checked by flight)
inline constexpr std::size_t kNetworkOutputs = 7;     // x, y, z, qw, qx, qy, qz

// Calibrated IMU sample (the IMU stage's output, one per gyro loop tick with new data).
struct SensorCombined {
  uint64_t timestamp;                 // sample time
  float gyro_rad[3];                  // body rates minus the calibrated bias, FRD
  float accelerometer_m_s2[3];        // specific force, FRD
  uint32_t gyro_integral_dt;          // us since the previous sample (0: first sample)
};

// The IMU stage's health (published every gyro loop tick).
struct SensorsStatusImu {
  uint64_t timestamp;
  uint64_t last_sample_us;            // board time the last sample was accepted (UINT64_MAX: never)
  bool healthy;                       // false after a read fault, until a good sample
  bool calibrated;                    // gyro calibration at rest has finished
};

struct SensorMag {
  uint64_t timestamp;
  float x, y, z;                      // gauss, body FRD
};

struct DistanceSensor {
  uint64_t timestamp;
  float current_distance;             // m along body +Z
  bool valid;                         // false: out of range / no return
};

struct SensorOpticalFlow {
  uint64_t timestamp;
  float integration_timespan_s;
  float pixel_flow[2];                // integrated flow about body X, Y (rad)
  float delta_angle[2];               // body rotation over the same interval (rad)
  uint8_t quality;                    // 0 (bad) .. 255 (best)
};

// Height from the raw rangefinder (tilt-corrected) and its low-passed rate: what the IMU-loss
// descent and the land detector use while the estimator cannot propagate.
struct RangeHeight {
  uint64_t timestamp;                 // board time of the last valid return
  float height;                       // m
  float climb_rate;                   // m/s, up positive
};

struct VehicleAttitude {
  uint64_t timestamp;
  float q[4];                         // body to NED
  bool initialised;                   // the estimator has an attitude
  bool valid;                         // initialised and past its fast convergence
};

// Filtered body rates (what the rate controller acts on).
struct VehicleAngularVelocity {
  uint64_t timestamp;
  float xyz[3];                       // rad/s, FRD
};

struct VehicleLocalPosition {
  uint64_t timestamp;
  float x, y, z;                      // m, NED from the arming/start point
  float vx, vy, vz;                   // m/s, NED
  float dist_bottom;                  // m above ground (the filter's height)
  bool xy_valid;
  bool z_valid;
};

struct VehicleRatesSetpoint {
  uint64_t timestamp;
  float roll, pitch, yaw;             // rad/s, FRD
  float thrust;                       // collective 0..1
};

// The mode manager's attitude target (the attitude controller's input).
struct VehicleAttitudeSetpoint {
  uint64_t timestamp;
  float q_d[4];                       // desired attitude, body to NED
  float yaw_body;                     // rad, the yaw target the sticks integrate
  float yaw_sp_move_rate;             // rad/s feed-forward (stick yaw rate + the network's turn)
  float thrust;                       // collective 0..1
  bool rates_direct;                  // rate mode / disarmed: no attitude loop, rates given
};

// The outer loop's (altitude / position / autonomy) target for the mode manager.
struct OuterLoopSetpoint {
  uint64_t timestamp;
  float q_d[4];                       // attitude from the position loop (body to NED)
  float thrust;                       // collective 0..1
  float yaw_rate_ff;                  // rad/s (the network's turns)
  float yaw_override;                 // rad: the yaw target autonomy sets (when yaw_overridden)
  uint32_t reset_count;               // hold_capture messages seen when this was computed
  bool valid;                         // false: no outer setpoint (the mode manager's own)
  bool yaw_overridden;
};

// What the mode manager captured when the vehicle armed or changed mode: the hold targets the
// outer loop restarts from, and counters so every stage knows a restart happened.
struct HoldCapture {
  uint64_t timestamp;
  uint32_t arm_count;                 // arming edges so far
  uint32_t mode_count;                // mode changes so far
  float home_x, home_y;               // m, NED: position estimate at the last arming
  float x, y, z;                      // m, NED: position estimate at the capture
  float height;                       // m above ground at the capture
};

// Body torque and collective from the rate loop (the mixer's input).
struct VehicleTorqueSetpoint {
  uint64_t timestamp;
  float xyz[3];                       // normalised torque, FRD
  float thrust;                       // collective 0..1
  uint8_t kind;                       // TorqueKind: mix, equal motors (open loop), stop
};
enum class TorqueKind : uint8_t { kMix, kEqualMotors, kStop };

struct ControlAllocatorStatus {
  uint64_t timestamp;
  bool saturated;                     // the last mix could not give every demand
};

// The collective that hovers, learned in steady flight (0 before).
struct HoverThrustEstimate {
  uint64_t timestamp;
  float hover_thrust;
  bool valid;
};

struct ActuatorMotors {
  uint64_t timestamp;
  float control[kMaxMotors];          // 0..1 as written to the ESCs
  uint8_t count;
  bool armed;
};

struct ManualControlSetpoint {
  uint64_t timestamp;                 // board time it was received
  uint64_t timestamp_sample;          // the link's own time stamp
  float roll, pitch, yaw;             // -1..1
  float throttle;                     // 0..1
  bool arm;                           // arm switch
  uint8_t mode_slot;                  // hal::ModeSwitch
};

// Published when the vehicle state machine's outputs change (checked after its tick and every CLI
// line).
struct VehicleStatus {
  uint64_t timestamp;
  uint8_t arming_state;               // vehicle::ArmState
  uint8_t nav_state;                  // vehicle::Mode (the active one)
  uint8_t failsafe_action;            // vehicle::FailsafeAction
  uint8_t failsafe_flags;             // bit i: vehicle::Failsafe(i) active
  bool failsafe;                      // any failsafe action running
};

struct FailsafeFlags {
  uint64_t timestamp;
  bool imu_timeout;                   // vehicle::Failsafe::kSensorTimeout
  bool manual_control_signal_lost;    // vehicle::Failsafe::kPilotLinkLoss
  bool params_invalid;                // pre-arm: the parameters are not all applied
  uint8_t battery_warning;            // battery::Warning (vehicle::Failsafe::kBatteryLow/Critical)
  bool battery_unhealthy;             // vehicle::Failsafe::kBatteryTelemetryLoss
};

// The flight pack (firmware/battery), PX4's battery_status names where they fit. Published on
// every monitor sample and when the telemetry times out.
struct BatteryStatus {
  uint64_t timestamp;
  float voltage_v;                    // pack, as reported
  float voltage_cell_v;               // voltage_v / cell_count
  float current_a;                    // < 0: unknown
  float remaining;                    // 0..1; < 0: unknown
  float temperature;                  // deg C; NaN: unknown
  uint8_t cell_count;                 // set (bat_n_cells) or detected from the first sample
  uint8_t warning;                    // battery::Warning: 0 none, 1 low, 2 critical (latched)
  bool connected;                     // a sample within bat_timeout_ms
  uint8_t id;
};

// One finished inference of the network (timestamp: the frame's capture time).
struct NetworkOutput {
  uint64_t timestamp;
  float outputs[kNetworkOutputs];     // x, y, z, qw, qx, qy, qz as the network gave them
  uint32_t slices;                    // scheduler slices the job took
  uint8_t result;                     // autonomy::Reason the guidance gave it (0 accepted)
};

// The autonomy guidance's setpoint in autonomous mode.
struct GuidanceSetpoint {
  uint64_t timestamp;
  float vx, vy, vz;                   // m/s, NED
  float height;                       // m above ground
  float yaw;                          // rad
  float yaw_rate;                     // rad/s feed-forward
  bool holding;                       // no usable network output: position hold
  bool speed_limited;
  bool yaw_rate_limited;
  uint8_t band;                       // autonomy::BandLimit
  uint8_t fence;                      // autonomy::FenceAction
};

// A ground station's position target (firmware/gcs: offboard setpoints, the mission item or the
// takeoff target being flown), read by the position stage in the modes that fly it
// (vehicle::flies_trajectory). NaN in a position axis: that axis follows velocity only; NaN yaw:
// keep the heading. The publisher decides freshness (its own clock): the stage flies the latest.
struct TrajectorySetpoint {
  uint64_t timestamp;                 // publisher's time
  float position[3];                  // m, NED (local frame)
  float velocity[3];                  // m/s, NED feed-forward (0 when not given)
  float yaw;                          // rad
  float yaw_rate;                     // rad/s feed-forward
};

// ---- field tables --------------------------------------------------------------------------
namespace detail {
template <typename T>
constexpr FieldType field_type() {
  using U = std::remove_cv_t<T>;
  if constexpr (std::is_same_v<U, bool>) return FieldType::kBool;
  else if constexpr (std::is_same_v<U, char>) return FieldType::kChar;
  else if constexpr (std::is_same_v<U, uint8_t>) return FieldType::kUint8;
  else if constexpr (std::is_same_v<U, int8_t>) return FieldType::kInt8;
  else if constexpr (std::is_same_v<U, uint16_t>) return FieldType::kUint16;
  else if constexpr (std::is_same_v<U, int16_t>) return FieldType::kInt16;
  else if constexpr (std::is_same_v<U, uint32_t>) return FieldType::kUint32;
  else if constexpr (std::is_same_v<U, int32_t>) return FieldType::kInt32;
  else if constexpr (std::is_same_v<U, uint64_t>) return FieldType::kUint64;
  else if constexpr (std::is_same_v<U, int64_t>) return FieldType::kInt64;
  else if constexpr (std::is_same_v<U, float>) return FieldType::kFloat;
  else {
    static_assert(std::is_same_v<U, double>, "topic field of a type ULog cannot describe");
    return FieldType::kDouble;
  }
}
template <typename M>
constexpr FieldDesc make_field(const char* name, std::size_t offset) {
  using E = std::remove_all_extents_t<M>;
  static_assert(std::rank_v<M> <= 1, "topic fields are scalars or one-dimensional arrays");
  constexpr std::size_t n = std::rank_v<M> == 1 ? std::extent_v<M> : 1;
  return FieldDesc{name, field_type<E>(), static_cast<uint16_t>(n), static_cast<uint16_t>(offset)};
}
}  // namespace detail

// One entry of a field table: the C++ member's own name is the field's name (no string to
// misspell), its type and length are deduced.
#define CANOPY_TOPIC_FIELD(Struct, member) \
  ::canopy::topics::detail::make_field<decltype(Struct::member)>(#member, offsetof(Struct, member))

constexpr std::size_t field_type_size(FieldType t) {
  switch (t) {
    case FieldType::kUint8: case FieldType::kInt8: case FieldType::kBool: case FieldType::kChar:
      return 1;
    case FieldType::kUint16: case FieldType::kInt16: return 2;
    case FieldType::kUint32: case FieldType::kInt32: case FieldType::kFloat: return 4;
    case FieldType::kUint64: case FieldType::kInt64: case FieldType::kDouble: return 8;
  }
  return 0;
}

constexpr bool same_name(const char* a, const char* b) {
  std::size_t i = 0;
  for (; a[i] != '\0' && b[i] != '\0'; ++i) {
    if (a[i] != b[i]) return false;
  }
  return a[i] == b[i];
}

// The bytes a message's fields span (sizeof minus tail padding).
constexpr std::size_t packed_size(const StructDesc& d) {
  if (d.field_count == 0) return 0;
  const FieldDesc& f = d.fields[d.field_count - 1];
  return f.offset + field_type_size(f.type) * f.array_len;
}

// A topic's table is well formed: it starts with `uint64_t timestamp` at offset 0, each field
// starts where the previous one ended (no padding, no member left out of the table) and the
// fields end within sizeof. Checked at compile time for every topic in the registry.
constexpr bool well_formed(const StructDesc& d) {
  if (d.field_count == 0) return false;
  // (A null test on a table's address is not a constant expression under -fsanitize=undefined;
  // the tables checked at compile time are never null.)
  if (!std::is_constant_evaluated() && (d.name == nullptr || d.fields == nullptr)) return false;
  const FieldDesc& ts = d.fields[0];
  if (ts.offset != 0 || ts.type != FieldType::kUint64 || ts.array_len != 1) return false;
  if (!same_name(ts.name, "timestamp")) return false;
  std::size_t end = 0;
  for (std::size_t i = 0; i < d.field_count; ++i) {
    if (d.fields[i].offset != end || d.fields[i].array_len == 0) return false;
    end += field_type_size(d.fields[i].type) * d.fields[i].array_len;
  }
  return end <= d.size;
}

// kDesc<T>: the StructDesc of topic T (ULog message name = PX4's uORB name where one fits).
template <typename T>
inline constexpr StructDesc kDesc{};

#define CANOPY_TOPIC_DESC(Struct, ulog_name, ...)                                           \
  inline constexpr FieldDesc k##Struct##Fields[] = {__VA_ARGS__};                          \
  template <>                                                                              \
  inline constexpr StructDesc kDesc<Struct>{                                               \
      ulog_name, k##Struct##Fields,                                                        \
      static_cast<uint16_t>(sizeof(k##Struct##Fields) / sizeof(FieldDesc)),                \
      static_cast<uint16_t>(sizeof(Struct))};                                              \
  static_assert(well_formed(kDesc<Struct>), #Struct ": field table incomplete or padded")

#define F_(S, m) CANOPY_TOPIC_FIELD(S, m)
CANOPY_TOPIC_DESC(SensorCombined, "sensor_combined", F_(SensorCombined, timestamp),
                  F_(SensorCombined, gyro_rad), F_(SensorCombined, accelerometer_m_s2),
                  F_(SensorCombined, gyro_integral_dt));
CANOPY_TOPIC_DESC(SensorsStatusImu, "sensors_status_imu", F_(SensorsStatusImu, timestamp),
                  F_(SensorsStatusImu, last_sample_us), F_(SensorsStatusImu, healthy),
                  F_(SensorsStatusImu, calibrated));
CANOPY_TOPIC_DESC(RangeHeight, "range_height", F_(RangeHeight, timestamp),
                  F_(RangeHeight, height), F_(RangeHeight, climb_rate));
CANOPY_TOPIC_DESC(SensorMag, "sensor_mag", F_(SensorMag, timestamp), F_(SensorMag, x),
                  F_(SensorMag, y), F_(SensorMag, z));
CANOPY_TOPIC_DESC(DistanceSensor, "distance_sensor", F_(DistanceSensor, timestamp),
                  F_(DistanceSensor, current_distance), F_(DistanceSensor, valid));
CANOPY_TOPIC_DESC(SensorOpticalFlow, "sensor_optical_flow", F_(SensorOpticalFlow, timestamp),
                  F_(SensorOpticalFlow, integration_timespan_s), F_(SensorOpticalFlow, pixel_flow),
                  F_(SensorOpticalFlow, delta_angle), F_(SensorOpticalFlow, quality));
CANOPY_TOPIC_DESC(VehicleAttitude, "vehicle_attitude", F_(VehicleAttitude, timestamp),
                  F_(VehicleAttitude, q), F_(VehicleAttitude, initialised),
                  F_(VehicleAttitude, valid));
CANOPY_TOPIC_DESC(VehicleAngularVelocity, "vehicle_angular_velocity",
                  F_(VehicleAngularVelocity, timestamp), F_(VehicleAngularVelocity, xyz));
CANOPY_TOPIC_DESC(VehicleLocalPosition, "vehicle_local_position",
                  F_(VehicleLocalPosition, timestamp), F_(VehicleLocalPosition, x),
                  F_(VehicleLocalPosition, y), F_(VehicleLocalPosition, z),
                  F_(VehicleLocalPosition, vx), F_(VehicleLocalPosition, vy),
                  F_(VehicleLocalPosition, vz), F_(VehicleLocalPosition, dist_bottom),
                  F_(VehicleLocalPosition, xy_valid),
                  F_(VehicleLocalPosition, z_valid));
CANOPY_TOPIC_DESC(VehicleRatesSetpoint, "vehicle_rates_setpoint",
                  F_(VehicleRatesSetpoint, timestamp), F_(VehicleRatesSetpoint, roll),
                  F_(VehicleRatesSetpoint, pitch), F_(VehicleRatesSetpoint, yaw),
                  F_(VehicleRatesSetpoint, thrust));
CANOPY_TOPIC_DESC(VehicleAttitudeSetpoint, "vehicle_attitude_setpoint",
                  F_(VehicleAttitudeSetpoint, timestamp), F_(VehicleAttitudeSetpoint, q_d),
                  F_(VehicleAttitudeSetpoint, yaw_body),
                  F_(VehicleAttitudeSetpoint, yaw_sp_move_rate),
                  F_(VehicleAttitudeSetpoint, thrust), F_(VehicleAttitudeSetpoint, rates_direct));
CANOPY_TOPIC_DESC(OuterLoopSetpoint, "outer_loop_setpoint", F_(OuterLoopSetpoint, timestamp),
                  F_(OuterLoopSetpoint, q_d), F_(OuterLoopSetpoint, thrust),
                  F_(OuterLoopSetpoint, yaw_rate_ff), F_(OuterLoopSetpoint, yaw_override),
                  F_(OuterLoopSetpoint, reset_count), F_(OuterLoopSetpoint, valid),
                  F_(OuterLoopSetpoint, yaw_overridden));
CANOPY_TOPIC_DESC(HoldCapture, "hold_capture", F_(HoldCapture, timestamp),
                  F_(HoldCapture, arm_count), F_(HoldCapture, mode_count),
                  F_(HoldCapture, home_x), F_(HoldCapture, home_y), F_(HoldCapture, x),
                  F_(HoldCapture, y), F_(HoldCapture, z), F_(HoldCapture, height));
CANOPY_TOPIC_DESC(VehicleTorqueSetpoint, "vehicle_torque_setpoint",
                  F_(VehicleTorqueSetpoint, timestamp), F_(VehicleTorqueSetpoint, xyz),
                  F_(VehicleTorqueSetpoint, thrust), F_(VehicleTorqueSetpoint, kind));
CANOPY_TOPIC_DESC(ControlAllocatorStatus, "control_allocator_status",
                  F_(ControlAllocatorStatus, timestamp), F_(ControlAllocatorStatus, saturated));
CANOPY_TOPIC_DESC(HoverThrustEstimate, "hover_thrust_estimate",
                  F_(HoverThrustEstimate, timestamp), F_(HoverThrustEstimate, hover_thrust),
                  F_(HoverThrustEstimate, valid));
CANOPY_TOPIC_DESC(ActuatorMotors, "actuator_motors", F_(ActuatorMotors, timestamp),
                  F_(ActuatorMotors, control), F_(ActuatorMotors, count),
                  F_(ActuatorMotors, armed));
CANOPY_TOPIC_DESC(ManualControlSetpoint, "manual_control_setpoint",
                  F_(ManualControlSetpoint, timestamp),
                  F_(ManualControlSetpoint, timestamp_sample), F_(ManualControlSetpoint, roll),
                  F_(ManualControlSetpoint, pitch), F_(ManualControlSetpoint, yaw),
                  F_(ManualControlSetpoint, throttle), F_(ManualControlSetpoint, arm),
                  F_(ManualControlSetpoint, mode_slot));
CANOPY_TOPIC_DESC(VehicleStatus, "vehicle_status", F_(VehicleStatus, timestamp),
                  F_(VehicleStatus, arming_state), F_(VehicleStatus, nav_state),
                  F_(VehicleStatus, failsafe_action), F_(VehicleStatus, failsafe_flags),
                  F_(VehicleStatus, failsafe));
CANOPY_TOPIC_DESC(FailsafeFlags, "failsafe_flags", F_(FailsafeFlags, timestamp),
                  F_(FailsafeFlags, imu_timeout), F_(FailsafeFlags, manual_control_signal_lost),
                  F_(FailsafeFlags, params_invalid), F_(FailsafeFlags, battery_warning),
                  F_(FailsafeFlags, battery_unhealthy));
CANOPY_TOPIC_DESC(BatteryStatus, "battery_status", F_(BatteryStatus, timestamp),
                  F_(BatteryStatus, voltage_v), F_(BatteryStatus, voltage_cell_v),
                  F_(BatteryStatus, current_a), F_(BatteryStatus, remaining),
                  F_(BatteryStatus, temperature), F_(BatteryStatus, cell_count),
                  F_(BatteryStatus, warning), F_(BatteryStatus, connected), F_(BatteryStatus, id));
CANOPY_TOPIC_DESC(NetworkOutput, "network_output", F_(NetworkOutput, timestamp),
                  F_(NetworkOutput, outputs), F_(NetworkOutput, slices),
                  F_(NetworkOutput, result));
CANOPY_TOPIC_DESC(GuidanceSetpoint, "guidance_setpoint", F_(GuidanceSetpoint, timestamp),
                  F_(GuidanceSetpoint, vx), F_(GuidanceSetpoint, vy), F_(GuidanceSetpoint, vz),
                  F_(GuidanceSetpoint, height), F_(GuidanceSetpoint, yaw),
                  F_(GuidanceSetpoint, yaw_rate), F_(GuidanceSetpoint, holding),
                  F_(GuidanceSetpoint, speed_limited), F_(GuidanceSetpoint, yaw_rate_limited),
                  F_(GuidanceSetpoint, band), F_(GuidanceSetpoint, fence));
CANOPY_TOPIC_DESC(TrajectorySetpoint, "trajectory_setpoint", F_(TrajectorySetpoint, timestamp),
                  F_(TrajectorySetpoint, position), F_(TrajectorySetpoint, velocity),
                  F_(TrajectorySetpoint, yaw), F_(TrajectorySetpoint, yaw_rate));
#undef F_

// ---- seqlock -------------------------------------------------------------------------------
// A sequence counter: odd while a publish is under way, +2 per publish, so seq / 2 is the
// topic's generation (publishes so far; 0 = never published). A reader copies, then checks
// the counter did not move; if it did (a publish interrupted the copy, or ran on another core)
// it copies again. Published bytes are stored through relaxed word-sized atomics (Word), so a
// racing copy is well-defined C++ (and a plain load/store on a Cortex-M4) and the counter's
// acquire/release fences order it. Interrupt rules on one core: a publish that interrupts a read makes the read
// retry once; a read that interrupts a publish (the reader's ISR preempts the publisher) cannot
// wait for it, so it gives up after kMaxReadTries and reports "nothing new", never a torn copy.
class SeqLock {
 public:
  static constexpr uint32_t kMaxReadTries = 4;

  // Writer side (one writer per topic): write_begin() returns the (odd) sequence value that
  // write_end() is given back.
  uint32_t write_begin() {
    const uint32_t s = seq_.load(std::memory_order_relaxed) + 1;
    seq_.store(s, std::memory_order_relaxed);
    std::atomic_thread_fence(std::memory_order_release);
    return s;
  }
  void write_end(uint32_t begun) { seq_.store(begun + 1, std::memory_order_release); }

  // Reader side: begin, copy, then valid(begin's value) says whether the copy is whole.
  uint32_t read_begin() const { return seq_.load(std::memory_order_acquire); }
  bool read_valid(uint32_t begin) const {
    std::atomic_thread_fence(std::memory_order_acquire);
    return (begin & 1u) == 0 && seq_.load(std::memory_order_relaxed) == begin;
  }

  // Publishes so far (wraps after 2^31; subscribers compare for inequality only).
  uint32_t generation() const { return seq_.load(std::memory_order_acquire) >> 1; }

 private:
  std::atomic<uint32_t> seq_{0};
};

// The unit a message is stored and copied in: the widest word the target loads and stores
// atomically without a lock (64 bits on x86-64 and aarch64, 32 on a Cortex-M4). Every message is
// a multiple of 8 bytes (it begins with a uint64_t), so either divides it.
using Word = std::conditional_t<std::atomic<uint64_t>::is_always_lock_free, uint64_t, uint32_t>;

namespace detail {
// One word of a seqlocked buffer, stored / loaded as a relaxed atomic (src is never const
// storage: Topic::words_; atomic_ref<const T> is C++26).
inline void store_word(Word& dst, const unsigned char* src) {
  Word w;
  std::memcpy(&w, src, sizeof(w));
  std::atomic_ref<Word>(dst).store(w, std::memory_order_relaxed);
}
inline void load_word(const Word& src, unsigned char* dst) {
  const Word w = std::atomic_ref<Word>(const_cast<Word&>(src)).load(std::memory_order_relaxed);
  std::memcpy(dst, &w, sizeof(w));
}

// Copies `words` words out of a seqlocked buffer. `begin` is a sequence value the caller has
// already loaded (read_begin), or kNoBegin. Returns the generation copied, or 0 when nothing
// was ever published or every try was torn (out is then unspecified).
inline constexpr uint32_t kNoBegin = 1;   // odd: "load it first"
inline uint32_t seq_read(const SeqLock& lock, const Word* src, std::size_t words, void* out,
                         uint32_t begin = kNoBegin) {
  auto* dst = static_cast<unsigned char*>(out);
  for (uint32_t attempt = 0; attempt < SeqLock::kMaxReadTries; ++attempt) {
    if (attempt > 0 || begin == kNoBegin) begin = lock.read_begin();
    if (begin == 0) return 0;   // never published
    for (std::size_t i = 0; i < words; ++i) load_word(src[i], dst + i * sizeof(Word));
    if (lock.read_valid(begin)) return begin >> 1;
  }
  return 0;
}
// The same for a size known at compile time: the word copies unrolled (a topic's read is a few
// loads and stores, no loop).
template <std::size_t kWords>
inline uint32_t seq_read_n(const SeqLock& lock, const Word* src, void* out, uint32_t begin) {
  auto* dst = static_cast<unsigned char*>(out);
  for (uint32_t attempt = 0; attempt < SeqLock::kMaxReadTries; ++attempt) {
    if (attempt > 0 || begin == kNoBegin) begin = lock.read_begin();
    if (begin == 0) return 0;   // never published
    [&]<std::size_t... I>(std::index_sequence<I...>) {
      (load_word(src[I], dst + I * sizeof(Word)), ...);
    }(std::make_index_sequence<kWords>{});
    if (lock.read_valid(begin)) return begin >> 1;
  }
  return 0;
}
}  // namespace detail

// A type-erased view of one topic: what a logger or link that iterates the registry needs.
// Context::kIsr: lock and words (the seqlocked copy); Context::kTask: sequence and message (the
// publish count x 2 and the message itself; lock and words are null).
struct RawTopic {
  const StructDesc* desc = nullptr;
  const SeqLock* lock = nullptr;
  const Word* words = nullptr;
  const uint32_t* sequence = nullptr;
  const void* message = nullptr;

  uint32_t generation() const { return lock != nullptr ? lock->generation() : *sequence >> 1; }
  // Copies the latest message into out (out.size() >= desc->size). Returns its generation,
  // 0 when never published or torn (see SeqLock). Cost: one copy of the message.
  uint32_t read(std::span<std::byte> out) const {
    CANOPY_ASSERT(out.size() >= desc->size);
    if (lock == nullptr) {
      if (*sequence == 0) return 0;
      std::memcpy(out.data(), message, desc->size);
      return *sequence >> 1;
    }
    return detail::seq_read(*lock, words, desc->size / sizeof(Word), out.data());
  }
};

// ---- one topic -----------------------------------------------------------------------------
// Who may publish and read a topic at the same time (kPublisher<T>):
// - Context::kTask (every topic of the flight core today): the publisher and every reader run
//   in one context, the scheduler's tasks, which never preempt one another (see
//   firmware/scheduler: not for ISRs). A copy cannot be interrupted by a publish, so publish
//   and read are plain copies and the sequence only counts publishes: no retry, no fence.
// - Context::kIsr: a driver publishes from an interrupt (or another core or thread reads): the
//   seqlock above, every word an atomic, readers retry (at most SeqLock::kMaxReadTries).
// Specialise kPublisher for a topic that a driver publishes from an interrupt.
enum class Context : uint8_t { kTask, kIsr };
template <typename T>
inline constexpr Context kPublisher = Context::kTask;

template <typename T, Context C = kPublisher<T>>
class Topic {
  static_assert(std::is_trivially_copyable_v<T> && std::is_standard_layout_v<T>,
                "a topic is a plain struct");
  static_assert(alignof(T) == alignof(uint64_t) && sizeof(T) % sizeof(Word) == 0,
                "a topic begins with uint64_t timestamp");
  static_assert(well_formed(kDesc<T>), "topic without a well-formed kDesc<T>");

 public:
  static constexpr std::size_t kWords = sizeof(T) / sizeof(Word);
  static constexpr Context kContext = C;

  // Publishes a copy of msg (one publisher per topic). Cost: one copy.
  void publish(const T& msg) {
    if constexpr (C == Context::kTask) {
      store_ = msg;
      seq_ += 2;   // no reader can be part-way through a copy (see Context)
    } else {
      const auto* src = reinterpret_cast<const unsigned char*>(&msg);
      const uint32_t begun = seq_.write_begin();
      [&]<std::size_t... I>(std::index_sequence<I...>) {
        (detail::store_word(store_[I], src + I * sizeof(Word)), ...);
      }(std::make_index_sequence<kWords>{});
      seq_.write_end(begun);
    }
  }

  // The message a SubscriptionData reader sees before the first publish (T{} unless seeded;
  // read() still reports "never published"). Only before the first publish.
  void seed(const T& msg) {
    CANOPY_ASSERT(generation() == 0);
    if constexpr (C == Context::kTask) {
      store_ = msg;
    } else {
      const auto* src = reinterpret_cast<const unsigned char*>(&msg);
      for (std::size_t i = 0; i < kWords; ++i) detail::store_word(store_[i], src + i * sizeof(Word));
    }
  }

  // Context::kTask only: fill(T&) writes the whole next message into the topic's own copy
  // (no copy through the publisher's stack), then the publish is counted. fill must not read
  // the topic: until it returns, the copy is part old, part new.
  template <typename Fill>
  void publish_in_place(Fill&& fill) {
    static_assert(C == Context::kTask, "a Context::kIsr topic is published whole (publish)");
    fill(store_);
    seq_ += 2;
  }

  // Context::kTask only: the same when fill(T&) returns true; fill returns false without
  // having written anything when it has no message this time (no publish is counted).
  template <typename Fill>
  bool publish_in_place_if(Fill&& fill) {
    static_assert(C == Context::kTask, "a Context::kIsr topic is published whole (publish)");
    if (!fill(store_)) return false;
    seq_ += 2;
    return true;
  }
  // Context::kTask only: the topic's own copy (the latest message, or the seed).
  const T& latest() const {
    static_assert(C == Context::kTask, "a Context::kIsr topic is read by copy (read)");
    return store_;
  }

  // Copies the latest message into out. Returns its generation; 0 when never published (out
  // untouched) or, for Context::kIsr only, torn after SeqLock::kMaxReadTries (out then holds a
  // torn copy: use it only when the result is non-zero).
  uint32_t read(T& out) const { return read_from(detail::kNoBegin, out); }
  // The same from a sequence value already loaded (sequence()).
  uint32_t read_from(uint32_t begin, T& out) const {
    if constexpr (C == Context::kTask) {
      if (begin == detail::kNoBegin) begin = seq_;
      if (begin == 0) return 0;   // never published
      out = store_;
      return begin >> 1;
    } else {
      return detail::seq_read_n<kWords>(seq_, store_.data(), &out, begin);
    }
  }
  uint32_t sequence() const {
    if constexpr (C == Context::kTask) return seq_;
    else return seq_.read_begin();
  }

  uint32_t generation() const { return sequence() >> 1; }
  RawTopic raw() const {
    if constexpr (C == Context::kTask) return RawTopic{&kDesc<T>, nullptr, nullptr, &seq_, &store_};
    else return RawTopic{&kDesc<T>, &seq_, store_.data(), nullptr, nullptr};
  }

 private:
  template <typename, Context>
  friend class Subscription;
  template <typename, Context>
  friend class SubscriptionData;
  // kTask: publishes x 2 and the message; kIsr: the seqlock and the message's words, each
  // stored and loaded as a relaxed atomic.
  using Sequence = std::conditional_t<C == Context::kTask, uint32_t, SeqLock>;
  using Storage = std::conditional_t<C == Context::kTask, T, std::array<Word, kWords>>;
  Sequence seq_{};
  alignas(uint64_t) Storage store_{};
};

// A subscriber's cursor on one topic: remembers the sequence value (2 x generation) it last
// copied, so "anything new?" is one load and one compare.
template <typename T, Context C = kPublisher<T>>
class Subscription {
 public:
  explicit Subscription(const Topic<T, C>& topic) : topic_(&topic) {}

  // True when a message was published since the last copy (does not copy).
  bool updated() const {
    const uint32_t g = topic_->generation();
    return g != 0 && g != last_generation();
  }
  // Copies into *out only when there is news; true when it copied. (Never published: the
  // sequence is 0, the value seen_ starts at.)
  bool update(T* out) {
    const uint32_t begin = topic_->sequence();
    if (begin == seen_) return false;
    if constexpr (C == Context::kTask) {
      *out = topic_->store_;   // cannot be torn (see Context)
      seen_ = begin;
      return true;
    } else {
      return copied(topic_->read_from(begin, *out));
    }
  }
  // Copies the latest message whatever was seen before; false when never published (out
  // untouched) or the copy was torn (Context::kIsr only; out unspecified; see SeqLock).
  bool copy(T* out) { return copied(topic_->read(*out)); }
  uint32_t last_generation() const { return seen_ >> 1; }

 private:
  bool copied(uint32_t generation) {
    if (generation == 0) return false;
    seen_ = generation << 1;
    return true;
  }
  const Topic<T, C>* topic_;
  uint32_t seen_ = 0;
};

// A subscription to the latest message (PX4's uORB::SubscriptionData): get() is the latest
// message, or the topic's seed (Topic::seed) before the first publish; update() says whether
// something was published since the last update() (get() does not take the news).
// Context::kTask: get() is the topic's own copy, by reference (no copy, no check: publisher and
// readers share one context, so the message cannot change under a reader; a reader must not
// hold the reference across a publish of the same topic in its own task). Context::kIsr: a
// whole copy, taken when there is news (a torn copy keeps the previous one).
template <typename T, Context C = kPublisher<T>>
class SubscriptionData {
 public:
  // Constructed before the first publish (a Context::kIsr reader copies the seed).
  explicit SubscriptionData(const Topic<T, C>& topic) : topic_(&topic) {
    if constexpr (C == Context::kIsr) {
      auto* dst = reinterpret_cast<unsigned char*>(&copy_.data);
      for (std::size_t i = 0; i < Topic<T, C>::kWords; ++i) {
        detail::load_word(topic.store_[i], dst + i * sizeof(Word));
      }
    }
  }

  // True when a message was published since the last update().
  bool update() {
    const uint32_t seq = topic_->sequence();
    if (seq == seen_) return false;
    seen_ = seq;
    return true;
  }
  const T& get() {
    if constexpr (C == Context::kTask) {
      return topic_->store_;
    } else {
      const uint32_t seq = topic_->sequence();
      if (seq != copy_.seq) {
        T tmp;
        const uint32_t generation = topic_->read_from(seq, tmp);
        if (generation != 0) {   // torn: keep the previous copy
          copy_.seq = generation << 1;
          copy_.data = tmp;
        }
      }
      return copy_.data;
    }
  }
  // A message has been published (false: get() is still the seed).
  bool published() const { return topic_->generation() != 0; }

 private:
  struct None {};
  struct Copy {
    uint32_t seq = 0;   // the sequence value data was copied at
    T data{};
  };
  const Topic<T, C>* topic_;
  uint32_t seen_ = 0;   // the sequence value (2 x generation) update() last saw
  [[no_unique_address]] std::conditional_t<C == Context::kIsr, Copy, None> copy_{};
};

// ---- registry ------------------------------------------------------------------------------
template <typename... Ts>
class BasicHub {
 public:
  static constexpr std::size_t kCount = sizeof...(Ts);
  // Every topic's description, in registry order (a logger's FORMAT messages).
  static constexpr std::array<const StructDesc*, kCount> kDescs{&kDesc<Ts>...};

  BasicHub() = default;
  BasicHub(const BasicHub&) = delete;
  BasicHub& operator=(const BasicHub&) = delete;

  template <typename T>
  Topic<T>& get() { return std::get<Topic<T>>(topics_); }
  template <typename T>
  const Topic<T>& get() const { return std::get<Topic<T>>(topics_); }
  template <typename T>
  void publish(const T& msg) { get<T>().publish(msg); }
  template <typename T>
  Subscription<T> subscribe() const { return Subscription<T>(get<T>()); }

  // Topic i of the registry, type-erased (i < kCount).
  RawTopic raw(std::size_t i) const {
    CANOPY_ASSERT(i < kCount);
    return raw_at(i, std::index_sequence_for<Ts...>{});
  }
  // Index of a topic by its ULog name; kCount when there is none.
  static constexpr std::size_t index_of(const char* name) {
    for (std::size_t i = 0; i < kCount; ++i) {
      if (same_name(kDescs[i]->name, name)) return i;
    }
    return kCount;
  }

 private:
  template <std::size_t... I>
  RawTopic raw_at(std::size_t i, std::index_sequence<I...>) const {
    RawTopic r{};
    ((I == i ? (r = std::get<I>(topics_).raw(), 0) : 0), ...);
    return r;
  }
  std::tuple<Topic<Ts>...> topics_;
};

// The flight core's topics. A logger iterates Hub::kDescs / Hub::raw(i).
using Hub = BasicHub<SensorCombined, SensorsStatusImu, SensorMag, DistanceSensor,
                     SensorOpticalFlow, RangeHeight, VehicleAttitude, VehicleAngularVelocity,
                     VehicleLocalPosition, ManualControlSetpoint, VehicleStatus, FailsafeFlags,
                     HoldCapture, OuterLoopSetpoint, VehicleAttitudeSetpoint,
                     VehicleRatesSetpoint, VehicleTorqueSetpoint, ControlAllocatorStatus,
                     ActuatorMotors, HoverThrustEstimate, NetworkOutput, GuidanceSetpoint,
                     TrajectorySetpoint, BatteryStatus>;

}  // namespace canopy::topics

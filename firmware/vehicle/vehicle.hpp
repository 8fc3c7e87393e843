// vehicle: the arming state machine, flight-mode selection and the failsafe table. Pure
// logic: it owns no sensor, reads no clock, drives no output; the caller passes the time and
// what it knows (sensor ages, estimates, sticks) and reads back what the vehicle should do.
// Never allocates, never blocks; one Vehicle per flight core, called from its thread only.
#pragma once

#include <array>
#include <cstddef>
#include <cstdint>

#include "firmware/base/base.hpp"
#include "firmware/params/params.hpp"

namespace canopy::vehicle {

// ---- states, modes, reasons ----------------------------------------------------------------
// disarmed -> armed (landed <-> flying) -> disarmed.
enum class ArmState : uint8_t { kDisarmed, kLanded, kFlying };

// kOffboard, kMission and kTakeoff fly a ground station's setpoints (topics::TrajectorySetpoint,
// published by firmware/gcs) through the position controller; they have no RC switch position.
enum class Mode : uint8_t { kRate, kAngle, kAltitudeHold, kPositionHold, kAutonomous, kOffboard, kMission, kTakeoff };
inline constexpr std::size_t kModeCount = 8;
// The modes whose position target comes from topics::TrajectorySetpoint.
constexpr bool flies_trajectory(Mode m) {
  return m == Mode::kOffboard || m == Mode::kMission || m == Mode::kTakeoff;
}

// Every check that can stop arming. The report carries all that fail, not just the first.
enum class PreArm : uint8_t {
  kSensorsUnhealthy,   // IMU (or a sensor the mode needs) faulted or stale
  kNotLevel,           // tilt above the arming limit
  kThrottleNotLow,     // throttle stick above the arming limit
  kFailsafeActive,     // a failsafe is running
  kParamsInvalid,      // the parameter store fell back to defaults or holds a bad value
  kNotCalibrated,      // gyro calibration has not finished
  kModeUnavailable,    // the selected flight mode cannot run now (see ModeRefusal)
};
inline constexpr std::size_t kPreArmCount = 7;

// Why a mode switch was refused.
enum class ModeRefusal : uint8_t {
  kNone,
  kNoAttitudeEstimate,
  kNoAltitudeEstimate,
  kNoPositionEstimate,
};

// kRangeLoss: no rangefinder sample for range_timeout_ms, or its valid readings frozen
// (bit-identical) in flight (firmware/stages/sensor_check); kFlowLoss: no optical-flow sample
// for flow_timeout_ms; kGyroStuck: every gyro axis bit-identical for gyro_stuck_ms.
enum class Failsafe : uint8_t {
  kSensorTimeout, kPilotLinkLoss, kBatteryLow, kBatteryCritical, kBatteryTelemetryLoss,
  kRangeLoss, kFlowLoss, kGyroStuck,
};
inline constexpr std::size_t kFailsafeCount = 8;

// What the flight core does while a failsafe holds (higher value wins when several hold).
enum class FailsafeAction : uint8_t {
  kNone,
  kLand,            // level attitude, controlled descent at the landing rate, then disarm
  kLevelDescend,    // no attitude feedback: equal motors at the descent throttle, then disarm
};

// Why the vehicle disarmed last (shown by `status`). The crash reasons come from
// firmware/stages/crash_detect through Vehicle::crash().
enum class DisarmReason : uint8_t {
  kNone, kPilotSwitch, kCommand, kLanded, kFailsafeLanded, kCrashFlip, kCrashFreeFall, kCrashImpact,
};
constexpr bool is_crash(DisarmReason r) {
  return r == DisarmReason::kCrashFlip || r == DisarmReason::kCrashFreeFall ||
         r == DisarmReason::kCrashImpact;
}

// Who asked to arm/disarm.
enum class Source : uint8_t { kRcSwitch, kCommand };

const char* to_string(ArmState s);
const char* to_string(Mode m);
const char* to_string(PreArm p);
const char* to_string(ModeRefusal r);
const char* to_string(Failsafe f);
const char* to_string(FailsafeAction a);
const char* to_string(DisarmReason r);

// Parses a CLI mode name ("rate"/"acro", "angle", "althold", "poshold", "auto").
// Returns false (mode untouched) for anything else.
bool mode_from_string(const char* name, Mode& mode);

// All failing pre-arm checks of one evaluation.
struct PreArmReport {
  uint16_t failed = 0;   // bit i set: PreArm(i) failed
  ModeRefusal mode_refusal = ModeRefusal::kNone;
  constexpr bool ok() const { return failed == 0; }
  constexpr bool has(PreArm p) const { return (failed & (1u << static_cast<unsigned>(p))) != 0; }
  std::size_t count() const;
};

// ---- the failsafe table --------------------------------------------------------------------
// One row per failsafe: what it watches, when it triggers, what it does and when it ends.
// kImu, kPilotLink, kBatteryTelemetry: an input's age (trigger_ms); kBatteryLow/Critical: the
// battery monitor's level (firmware/battery debounces and latches it; trigger and recover 0).
// kRange / kFlow: the latest live sample (a frozen rangefinder reading is not live); kGyro: the
// latest gyro sample that differed from the one before it. Battery telemetry, range, flow and
// gyro are not watched before their first sample (a board without that sensor).
enum class Watched : uint8_t {
  kImu, kPilotLink, kBatteryLow, kBatteryCritical, kBatteryTelemetry, kRange, kFlow, kGyro,
};

struct FailsafeRule {
  Failsafe id;
  Watched watched;
  uint32_t trigger_ms;     // input older than this -> failsafe (named default, settable)
  uint32_t recover_ms;     // input fresh again for this long -> failsafe ends
  FailsafeAction action;
  const char* exit_condition;  // human text for `status` / docs
};

inline constexpr uint32_t kImuTimeoutMs = 50;       // IMU stale -> level and descend
inline constexpr uint32_t kImuRecoverMs = 200;
inline constexpr uint32_t kRcTimeoutMs = 500;       // pilot link stale -> land
inline constexpr uint32_t kRcRecoverMs = 1000;
inline constexpr uint32_t kBatteryTimeoutMs = 2000;   // battery telemetry stale -> warning
inline constexpr uint32_t kBatteryRecoverMs = 1000;
// Rangefinder / flow silent this long -> land (PX4 "no position": level, controlled descent).
// 0.5 s: 25 samples at 50 Hz, so 60 % random frame loss (0.6^25 ~ 3e-6 per sample) never
// trips it; the position estimate stays valid on dead reckoning as long.
inline constexpr uint32_t kRangeTimeoutMs = 500;
inline constexpr uint32_t kFlowTimeoutMs = 500;
inline constexpr uint32_t kSensorRecoverMs = 1000;
// A gyro with noise never repeats all three axes bit for bit for this long (50 samples at
// 1 kHz); a stuck one leaves the rate loop blind -> level descend, as for IMU loss.
inline constexpr uint32_t kGyroStuckMs = 50;
inline constexpr uint32_t kGyroRecoverMs = 200;

inline constexpr std::array<FailsafeRule, kFailsafeCount> kFailsafeTable{{
    {Failsafe::kSensorTimeout, Watched::kImu, kImuTimeoutMs, kImuRecoverMs,
     FailsafeAction::kLevelDescend, "IMU samples fresh again for recover_ms, or disarm on ground"},
    {Failsafe::kPilotLinkLoss, Watched::kPilotLink, kRcTimeoutMs, kRcRecoverMs,
     FailsafeAction::kLand, "pilot link fresh again for recover_ms, or disarm on ground"},
    {Failsafe::kBatteryLow, Watched::kBatteryLow, 0, 0, FailsafeAction::kNone,
     "a warning: the monitor's level is latched until it is reset"},
    {Failsafe::kBatteryCritical, Watched::kBatteryCritical, 0, 0, FailsafeAction::kLand,
     "latched: lands, then disarms on the ground; arming is refused while it holds"},
    {Failsafe::kBatteryTelemetryLoss, Watched::kBatteryTelemetry, kBatteryTimeoutMs, kBatteryRecoverMs,
     FailsafeAction::kNone, "a warning: battery samples fresh again for recover_ms (only once a monitor was seen)"},
    {Failsafe::kRangeLoss, Watched::kRange, kRangeTimeoutMs, kSensorRecoverMs,
     FailsafeAction::kLand, "live range samples for recover_ms, or disarm on touchdown"},
    {Failsafe::kFlowLoss, Watched::kFlow, kFlowTimeoutMs, kSensorRecoverMs,
     FailsafeAction::kLand, "flow samples for recover_ms, or disarm on touchdown"},
    {Failsafe::kGyroStuck, Watched::kGyro, kGyroStuckMs, kGyroRecoverMs,
     FailsafeAction::kLevelDescend, "gyro moving again for recover_ms, or disarm on ground"},
}};

// ---- configuration -------------------------------------------------------------------------
inline constexpr float kDefaultMaxArmTiltDeg = 25.0f;
inline constexpr float kDefaultArmThrottleMax = 0.05f;   // stick fraction
inline constexpr float kDefaultLandThrottleMax = 0.30f;  // collective below this may be landed
inline constexpr float kDefaultTakeoffThrottle = 0.35f;  // collective above this -> flying
inline constexpr float kDefaultLandClimbRateMax = 0.3f;  // m/s, |vertical speed| when landed
inline constexpr float kDefaultLandAltitudeMax = 0.15f;  // m above ground when landed
inline constexpr uint32_t kDefaultLandDetectMs = 500;
inline constexpr uint32_t kDefaultAutoDisarmMs = 2000;   // landed after flight -> disarm
inline constexpr uint32_t kDefaultPreflightDisarmMs = 10000;  // armed, never took off -> disarm
inline constexpr uint32_t kDefaultFailsafeDisarmMs = 15000;   // failsafe descent, no altitude

struct Config {
  float max_arm_tilt_deg = kDefaultMaxArmTiltDeg;
  float arm_throttle_max = kDefaultArmThrottleMax;
  float land_throttle_max = kDefaultLandThrottleMax;
  float takeoff_throttle = kDefaultTakeoffThrottle;
  float land_climb_rate_max = kDefaultLandClimbRateMax;
  float land_altitude_max = kDefaultLandAltitudeMax;
  uint32_t land_detect_ms = kDefaultLandDetectMs;
  uint32_t auto_disarm_ms = kDefaultAutoDisarmMs;
  uint32_t preflight_disarm_ms = kDefaultPreflightDisarmMs;
  uint32_t failsafe_disarm_ms = kDefaultFailsafeDisarmMs;
  std::array<uint32_t, kFailsafeCount> trigger_ms{kImuTimeoutMs,     kRcTimeoutMs,    0,
                                                  0,                 kBatteryTimeoutMs, kRangeTimeoutMs,
                                                  kFlowTimeoutMs,    kGyroStuckMs};
  std::array<uint32_t, kFailsafeCount> recover_ms{kImuRecoverMs,     kRcRecoverMs,     0,
                                                  0,                 kBatteryRecoverMs, kSensorRecoverMs,
                                                  kSensorRecoverMs,  kGyroRecoverMs};
};

// The parameters of the state machine (the rest of Config keeps its named defaults).
struct VehicleParams {
  int32_t imu_timeout_ms = static_cast<int32_t>(kImuTimeoutMs);
  int32_t rc_timeout_ms = static_cast<int32_t>(kRcTimeoutMs);
  float arm_max_tilt_deg = kDefaultMaxArmTiltDeg;
  float arm_thr_max = kDefaultArmThrottleMax;
  int32_t auto_disarm_ms = static_cast<int32_t>(kDefaultAutoDisarmMs);
  int32_t range_timeout_ms = static_cast<int32_t>(kRangeTimeoutMs);
  int32_t flow_timeout_ms = static_cast<int32_t>(kFlowTimeoutMs);
  int32_t gyro_stuck_ms = static_cast<int32_t>(kGyroStuckMs);
};
inline constexpr auto kVehicleParams = params::table<VehicleParams>({
    params::field(&VehicleParams::imu_timeout_ms, "imu_timeout_ms",
                  static_cast<int32_t>(kImuTimeoutMs), 5, 90, "ms",
                  "IMU stale -> level-and-descend failsafe"),
    params::field(&VehicleParams::rc_timeout_ms, "rc_timeout_ms",
                  static_cast<int32_t>(kRcTimeoutMs), 100, 5000, "ms",
                  "pilot link stale -> land failsafe"),
    params::field(&VehicleParams::arm_max_tilt_deg, "arm_max_tilt", kDefaultMaxArmTiltDeg, 5.0f,
                  90.0f, "deg",
                  "pre-arm: maximum tilt"),
    params::field(&VehicleParams::arm_thr_max, "arm_thr_max", kDefaultArmThrottleMax, 0.0f, 0.3f, "",
                  "pre-arm: maximum throttle stick"),
    params::field(&VehicleParams::auto_disarm_ms, "auto_disarm_ms",
                  static_cast<int32_t>(kDefaultAutoDisarmMs), 500, 60000, "ms",
                  "landed this long -> disarm"),
    params::field(&VehicleParams::range_timeout_ms, "range_timeout_ms",
                  static_cast<int32_t>(kRangeTimeoutMs), 100, 5000, "ms",
                  "rangefinder silent or frozen -> land failsafe"),
    params::field(&VehicleParams::flow_timeout_ms, "flow_timeout_ms",
                  static_cast<int32_t>(kFlowTimeoutMs), 100, 5000, "ms",
                  "optical flow silent -> land failsafe"),
    params::field(&VehicleParams::gyro_stuck_ms, "gyro_stuck_ms",
                  static_cast<int32_t>(kGyroStuckMs), 10, 1000, "ms",
                  "gyro bit-identical -> level-and-descend failsafe"),
});
static_assert(params::check_table(kVehicleParams));

// c with the parameters applied.
constexpr Config with_params(Config c, const VehicleParams& p) {
  c.max_arm_tilt_deg = p.arm_max_tilt_deg;
  c.arm_throttle_max = p.arm_thr_max;
  c.auto_disarm_ms = static_cast<uint32_t>(p.auto_disarm_ms);
  c.trigger_ms[static_cast<std::size_t>(Failsafe::kSensorTimeout)] =
      static_cast<uint32_t>(p.imu_timeout_ms);
  c.trigger_ms[static_cast<std::size_t>(Failsafe::kPilotLinkLoss)] =
      static_cast<uint32_t>(p.rc_timeout_ms);
  c.trigger_ms[static_cast<std::size_t>(Failsafe::kRangeLoss)] = static_cast<uint32_t>(p.range_timeout_ms);
  c.trigger_ms[static_cast<std::size_t>(Failsafe::kFlowLoss)] = static_cast<uint32_t>(p.flow_timeout_ms);
  c.trigger_ms[static_cast<std::size_t>(Failsafe::kGyroStuck)] = static_cast<uint32_t>(p.gyro_stuck_ms);
  return c;
}

// ---- what the caller tells the vehicle each tick ------------------------------------------
inline constexpr uint64_t kNever = UINT64_MAX;   // "no sample yet" for *_last_us

struct Inputs {
  uint64_t now_us = 0;
  uint64_t imu_last_us = kNever;      // time of the latest good IMU sample
  uint64_t rc_last_us = kNever;       // time of the latest good pilot-input sample
  uint64_t battery_last_us = kNever;  // latest battery sample (kNever: no monitor, no telemetry failsafe)
  uint8_t battery_warning = 0;        // battery::Warning: 0 none, 1 low, 2 critical
  uint64_t range_last_us = kNever;    // the latest live rangefinder sample (kNever: none yet)
  uint64_t flow_last_us = kNever;     // the latest optical-flow sample (kNever: none yet)
  uint64_t gyro_moved_us = kNever;    // the latest gyro sample unlike the one before it
  bool imu_healthy = false;           // driver reports no fault
  bool calibrated = false;            // gyro calibration done
  bool params_valid = true;
  bool attitude_valid = false;        // estimator converged
  bool altitude_valid = false;        // altitude above ground known (rangefinder)
  bool position_valid = false;        // horizontal position/velocity known (flow)
  float tilt_deg = 0.0f;              // angle between body down and world down
  float throttle_stick = 0.0f;        // 0..1
  float collective = 0.0f;            // thrust demand sent to the mixer, 0..1
  float climb_rate_m_s = 0.0f;        // up positive (altitude_valid, or a land failsafe without
                                      // altitude: the dead-reckoned vertical speed)
  float altitude_m = 0.0f;            // above ground (only used when altitude_valid)
  bool arm_switch = false;            // RC arm switch (only read while the link is fresh)
  Mode mode_switch = Mode::kAngle;    // RC mode switch (only read while the link is fresh)
};

// What the flight core must do after an update.
static_assert(kFailsafeCount <= 8, "Outputs::failsafes (and topics' failsafe_flags) hold one bit per failsafe");
struct Outputs {
  ArmState state = ArmState::kDisarmed;
  Mode mode = Mode::kAngle;               // active mode (may differ from the switch)
  FailsafeAction action = FailsafeAction::kNone;
  uint8_t failsafes = 0;                  // bit i: Failsafe(i) active
  constexpr bool armed() const { return state != ArmState::kDisarmed; }
  constexpr bool failsafe(Failsafe f) const {
    return (failsafes & (1u << static_cast<unsigned>(f))) != 0;
  }
};

class Vehicle {
 public:
  Vehicle() = default;

  // Configuration (validated by the params table; asserted here). Call between updates.
  void set_config(const Config& c);
  const Config& config() const { return config_; }

  // One tick: failsafes, RC switch edges, mode selection, land detection, auto-disarm.
  // Cost: a few dozen comparisons. Call at the control rate; in.now_us must not go backwards.
  const Outputs& update(const Inputs& in);

  // Evaluates every pre-arm check against the latest inputs without arming.
  PreArmReport prearm_check() const;

  // Arms if every pre-arm check passes; otherwise returns the full report and stays disarmed.
  // Arming while armed is a no-op that succeeds.
  PreArmReport arm(Source source);
  // Disarms unconditionally (the pilot is always allowed to stop the motors).
  void disarm(Source source);
  // A crash was detected (why: one of the crash reasons): disarms now, whatever the state or
  // failsafe; the reason stays for `status` until the next arming.
  void crash(DisarmReason why);

  // Requests a flight mode from the CLI (the RC switch requests through Inputs). Refused modes
  // leave the active mode unchanged and name why. While the RC link is fresh, the switch
  // position wins again on its next change.
  ModeRefusal request_mode(Mode m);

  // Lands now (MAVLink's NAV_LAND): the land action (level, descent at the landing rate) until
  // touchdown, then disarm (reason landed). False, and nothing changes, while disarmed or without an
  // altitude estimate (touchdown could not be seen). Cleared
  // by any disarm; a failsafe's stronger action still wins while it holds.
  bool land(Source source);
  bool landing_requested() const { return land_requested_; }

  const Outputs& outputs() const { return out_; }
  ModeRefusal last_mode_refusal() const { return mode_refusal_; }
  DisarmReason last_disarm_reason() const { return disarm_reason_; }
  uint32_t arm_count() const { return arm_count_; }
  uint64_t armed_since_us() const { return armed_since_us_; }

  // Returns to power-on state (disarmed, angle mode, no failsafe).
  void reset();

 private:
  static uint64_t age_ms(uint64_t now_us, uint64_t last_us);
  static bool older_than_ms(uint64_t now_us, uint64_t last_us, uint32_t ms);
  ModeRefusal mode_available(Mode m) const;
  void update_failsafes();
  void update_mode();
  void update_landing();
  void do_disarm(DisarmReason why);

  Config config_{};
  Inputs in_{};
  Outputs out_{};
  Mode requested_mode_ = Mode::kAngle;
  ModeRefusal mode_refusal_ = ModeRefusal::kNone;
  DisarmReason disarm_reason_ = DisarmReason::kNone;
  std::array<uint64_t, kFailsafeCount> fresh_since_us_{kNever, kNever, kNever, kNever,
                                                      kNever, kNever, kNever, kNever};
  bool have_rc_edge_ref_ = false;
  bool prev_arm_switch_ = false;
  Mode prev_mode_switch_ = Mode::kAngle;
  uint64_t land_candidate_since_us_ = kNever;
  uint64_t landed_since_us_ = kNever;
  uint64_t failsafe_since_us_ = kNever;
  bool has_flown_ = false;
  bool land_requested_ = false;
  uint64_t armed_since_us_ = 0;
  uint32_t arm_count_ = 0;
};

}  // namespace canopy::vehicle

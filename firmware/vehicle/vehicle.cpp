#include "firmware/vehicle/vehicle.hpp"

#include <cstring>

namespace canopy::vehicle {
namespace {

constexpr uint64_t kUsPerMs = 1000;
constexpr uint8_t kBatteryWarningLow = 1;        // battery::Warning::kLow
constexpr uint8_t kBatteryWarningCritical = 2;   // battery::Warning::kCritical

constexpr unsigned bit(PreArm p) { return 1u << static_cast<unsigned>(p); }
constexpr unsigned bit(Failsafe f) { return 1u << static_cast<unsigned>(f); }

// What each mode needs from the estimator (a table, not an if-chain).
struct ModeNeeds {
  bool attitude;
  bool altitude;
  bool position;
};
constexpr std::array<ModeNeeds, kModeCount> kModeNeeds{{
    {false, false, false},  // rate: gyro only
    {true, false, false},   // angle
    {true, true, false},    // altitude hold
    {true, true, true},     // position hold
    {true, true, true},     // autonomous (holds position until the network exists)
    {true, true, true},     // offboard
    {true, true, true},     // mission
    {true, true, true},     // takeoff
}};

// Mode each mode degrades to when what it needs is lost.
constexpr std::array<Mode, kModeCount> kFallback{
    Mode::kRate, Mode::kRate, Mode::kAngle, Mode::kAltitudeHold, Mode::kPositionHold,
    Mode::kPositionHold, Mode::kPositionHold, Mode::kPositionHold};

struct ModeName {
  const char* name;
  Mode mode;
};
constexpr std::array<ModeName, 10> kModeNames{{
    {"rate", Mode::kRate},
    {"acro", Mode::kRate},
    {"angle", Mode::kAngle},
    {"althold", Mode::kAltitudeHold},
    {"poshold", Mode::kPositionHold},
    {"auto", Mode::kAutonomous},
    {"autonomous", Mode::kAutonomous},
    {"offboard", Mode::kOffboard},
    {"mission", Mode::kMission},
    {"takeoff", Mode::kTakeoff},
}};

}  // namespace

const char* to_string(ArmState s) {
  switch (s) {
    case ArmState::kDisarmed: return "disarmed";
    case ArmState::kLanded: return "armed_landed";
    case ArmState::kFlying: return "armed_flying";
  }
  return "?";
}

const char* to_string(Mode m) {
  switch (m) {
    case Mode::kRate: return "rate";
    case Mode::kAngle: return "angle";
    case Mode::kAltitudeHold: return "althold";
    case Mode::kPositionHold: return "poshold";
    case Mode::kAutonomous: return "auto";
    case Mode::kOffboard: return "offboard";
    case Mode::kMission: return "mission";
    case Mode::kTakeoff: return "takeoff";
  }
  return "?";
}

const char* to_string(PreArm p) {
  switch (p) {
    case PreArm::kSensorsUnhealthy: return "sensors_unhealthy";
    case PreArm::kNotLevel: return "not_level";
    case PreArm::kThrottleNotLow: return "throttle_not_low";
    case PreArm::kFailsafeActive: return "failsafe_active";
    case PreArm::kParamsInvalid: return "params_invalid";
    case PreArm::kNotCalibrated: return "not_calibrated";
    case PreArm::kModeUnavailable: return "mode_unavailable";
  }
  return "?";
}

const char* to_string(ModeRefusal r) {
  switch (r) {
    case ModeRefusal::kNone: return "none";
    case ModeRefusal::kNoAttitudeEstimate: return "no_attitude_estimate";
    case ModeRefusal::kNoAltitudeEstimate: return "no_altitude_estimate";
    case ModeRefusal::kNoPositionEstimate: return "no_position_estimate";
  }
  return "?";
}

const char* to_string(Failsafe f) {
  switch (f) {
    case Failsafe::kSensorTimeout: return "sensor_timeout";
    case Failsafe::kPilotLinkLoss: return "pilot_link_loss";
    case Failsafe::kBatteryLow: return "battery_low";
    case Failsafe::kBatteryCritical: return "battery_critical";
    case Failsafe::kBatteryTelemetryLoss: return "battery_telemetry_loss";
    case Failsafe::kRangeLoss: return "range_loss";
    case Failsafe::kFlowLoss: return "flow_loss";
    case Failsafe::kGyroStuck: return "gyro_stuck";
  }
  return "?";
}

const char* to_string(FailsafeAction a) {
  switch (a) {
    case FailsafeAction::kNone: return "none";
    case FailsafeAction::kLand: return "land";
    case FailsafeAction::kLevelDescend: return "level_descend";
  }
  return "?";
}

const char* to_string(DisarmReason r) {
  switch (r) {
    case DisarmReason::kNone: return "none";
    case DisarmReason::kPilotSwitch: return "rc_switch";
    case DisarmReason::kCommand: return "command";
    case DisarmReason::kLanded: return "landed";
    case DisarmReason::kFailsafeLanded: return "failsafe_landed";
    case DisarmReason::kCrashFlip: return "crash_flip";
    case DisarmReason::kCrashFreeFall: return "crash_free_fall";
    case DisarmReason::kCrashImpact: return "crash_impact";
  }
  return "?";
}

bool mode_from_string(const char* name, Mode& mode) {
  if (name == nullptr) return false;
  for (const ModeName& m : kModeNames) {
    if (std::strcmp(m.name, name) == 0) {
      mode = m.mode;
      return true;
    }
  }
  return false;
}

std::size_t PreArmReport::count() const {
  std::size_t n = 0;
  for (std::size_t i = 0; i < kPreArmCount; ++i) n += (failed >> i) & 1u;
  return n;
}

void Vehicle::set_config(const Config& c) {
  CANOPY_ASSERT(c.max_arm_tilt_deg > 0.0f && c.max_arm_tilt_deg <= 90.0f);
  CANOPY_ASSERT(c.arm_throttle_max >= 0.0f && c.arm_throttle_max <= 1.0f);
  CANOPY_ASSERT(c.land_throttle_max <= c.takeoff_throttle);
  config_ = c;
}

void Vehicle::reset() {
  const Config keep = config_;
  *this = Vehicle{};
  config_ = keep;
}

uint64_t Vehicle::age_ms(uint64_t now_us, uint64_t last_us) {
  if (last_us == kNever) return UINT64_MAX;
  if (last_us >= now_us) return 0;
  return (now_us - last_us) / kUsPerMs;
}

// age_ms(now_us, last_us) > ms without the 64-bit division (a library call on 32-bit boards):
// floor(d / 1000) > ms exactly when d > ms * 1000 + 999.
bool Vehicle::older_than_ms(uint64_t now_us, uint64_t last_us, uint32_t ms) {
  if (last_us == kNever) return true;
  if (last_us >= now_us) return false;
  return now_us - last_us > uint64_t{ms} * kUsPerMs + (kUsPerMs - 1);
}

ModeRefusal Vehicle::mode_available(Mode m) const {
  const ModeNeeds& need = kModeNeeds[static_cast<std::size_t>(m)];
  if (need.attitude && !in_.attitude_valid) return ModeRefusal::kNoAttitudeEstimate;
  if (need.altitude && !in_.altitude_valid) return ModeRefusal::kNoAltitudeEstimate;
  if (need.position && !in_.position_valid) return ModeRefusal::kNoPositionEstimate;
  return ModeRefusal::kNone;
}

const Outputs& Vehicle::update(const Inputs& in) {
  CANOPY_ASSERT(in.now_us >= in_.now_us);
  in_ = in;
  update_failsafes();

  // RC switches, only while the pilot link is fresh. Arming happens on a rising edge only, so a
  // switch that is already on when the link appears (or comes back) never arms by itself.
  // A disarm from the switch is honoured at once, even while the link failsafe is recovering.
  const bool link_ok = !older_than_ms(in_.now_us, in_.rc_last_us,
                                      config_.trigger_ms[static_cast<std::size_t>(Failsafe::kPilotLinkLoss)]);
  if (link_ok) {
    if (!have_rc_edge_ref_) {
      have_rc_edge_ref_ = true;
      requested_mode_ = in_.mode_switch;
      // Link (re)gained with the switch off while armed: the pilot wants the motors stopped.
      if (out_.armed() && !in_.arm_switch) do_disarm(DisarmReason::kPilotSwitch);
    } else {
      if (in_.arm_switch && !prev_arm_switch_) {
        arm(Source::kRcSwitch);
      } else if (!in_.arm_switch && prev_arm_switch_) {
        disarm(Source::kRcSwitch);
      }
      if (in_.mode_switch != prev_mode_switch_) requested_mode_ = in_.mode_switch;
    }
    prev_arm_switch_ = in_.arm_switch;
    prev_mode_switch_ = in_.mode_switch;
  } else {
    have_rc_edge_ref_ = false;
  }

  update_mode();
  update_landing();
  return out_;
}

void Vehicle::update_failsafes() {
  uint8_t active = out_.failsafes;
  FailsafeAction action = FailsafeAction::kNone;
  // Unrolled: each rule's `watched` is then a constant and the switch folds away (no jump
  // table walked kFailsafeCount times per tick).
#pragma GCC unroll 16
  for (std::size_t i = 0; i < kFailsafeCount; ++i) {
    const FailsafeRule& rule = kFailsafeTable[i];
    bool stale = false;
    switch (rule.watched) {
      case Watched::kImu: stale = older_than_ms(in_.now_us, in_.imu_last_us, config_.trigger_ms[i]); break;
      case Watched::kPilotLink: stale = older_than_ms(in_.now_us, in_.rc_last_us, config_.trigger_ms[i]); break;
      case Watched::kBatteryLow: stale = in_.battery_warning >= kBatteryWarningLow; break;
      case Watched::kBatteryCritical: stale = in_.battery_warning >= kBatteryWarningCritical; break;
      case Watched::kBatteryTelemetry:
        stale = in_.battery_last_us != kNever && older_than_ms(in_.now_us, in_.battery_last_us, config_.trigger_ms[i]);
        break;
      // Not before the first sample (kNever): a board without that sensor is no fault.
      case Watched::kRange:
        stale = in_.range_last_us != kNever && older_than_ms(in_.now_us, in_.range_last_us, config_.trigger_ms[i]);
        break;
      case Watched::kFlow:
        stale = in_.flow_last_us != kNever && older_than_ms(in_.now_us, in_.flow_last_us, config_.trigger_ms[i]);
        break;
      case Watched::kGyro:
        stale = in_.gyro_moved_us != kNever && older_than_ms(in_.now_us, in_.gyro_moved_us, config_.trigger_ms[i]);
        break;
    }
    const unsigned mask = bit(rule.id);
    if (stale) {
      fresh_since_us_[i] = kNever;
      active = static_cast<uint8_t>(active | mask);
    } else if ((active & mask) != 0) {
      if (fresh_since_us_[i] == kNever) fresh_since_us_[i] = in_.now_us;
      // Exit condition: fresh for recover_ms while armed; at once while disarmed.
      const uint64_t fresh_ms = (in_.now_us - fresh_since_us_[i]) / kUsPerMs;
      if (!out_.armed() || fresh_ms >= config_.recover_ms[i]) {
        active = static_cast<uint8_t>(active & ~mask);
        fresh_since_us_[i] = kNever;
      }
    }
    if ((active & mask) != 0 && rule.action > action) action = rule.action;
  }
  if (active != 0 && out_.failsafes == 0) failsafe_since_us_ = in_.now_us;
  if (active == 0) failsafe_since_us_ = kNever;
  out_.failsafes = active;
  if (land_requested_ && action < FailsafeAction::kLand) action = FailsafeAction::kLand;
  // Failsafe actions only steer an armed vehicle; disarmed they just block arming.
  out_.action = out_.armed() ? action : FailsafeAction::kNone;
}

void Vehicle::update_mode() {
  mode_refusal_ = ModeRefusal::kNone;
  if (requested_mode_ != out_.mode) {
    const ModeRefusal why = mode_available(requested_mode_);
    if (why == ModeRefusal::kNone) {
      out_.mode = requested_mode_;
    } else {
      mode_refusal_ = why;
    }
  }
  // The active mode lost what it needs: step down until one can run (rate always can).
  for (std::size_t guard = 0; guard < kModeCount; ++guard) {
    const ModeRefusal why = mode_available(out_.mode);
    if (why == ModeRefusal::kNone) break;
    mode_refusal_ = why;
    out_.mode = kFallback[static_cast<std::size_t>(out_.mode)];
  }
}

void Vehicle::update_landing() {
  if (!out_.armed()) return;
  const uint64_t now = in_.now_us;
  const bool in_failsafe = out_.action != FailsafeAction::kNone;

  if (out_.state == ArmState::kLanded) {
    const bool lifted = in_.altitude_valid ? in_.altitude_m > config_.land_altitude_max
                                           : in_.collective > config_.takeoff_throttle;
    if (lifted && !in_failsafe) {
      out_.state = ArmState::kFlying;
      has_flown_ = true;
      land_candidate_since_us_ = kNever;
      landed_since_us_ = kNever;
    }
  }

  if (out_.state == ArmState::kFlying) {
    // In a failsafe descent the collective is the failsafe's, so only altitude decides.
    const bool throttle_low = in_failsafe || in_.collective < config_.land_throttle_max;
    bool candidate;
    if (in_.altitude_valid) {
      candidate = throttle_low && in_.altitude_m < config_.land_altitude_max &&
                  in_.climb_rate_m_s < config_.land_climb_rate_max &&
                  in_.climb_rate_m_s > -config_.land_climb_rate_max;
    } else if (out_.action == FailsafeAction::kLand) {
      // A land failsafe without altitude (rangefinder lost): touchdown is the descent stopped
      // on the dead-reckoned vertical speed while the loop has wound the collective down.
      candidate = in_.collective < config_.land_throttle_max &&
                  in_.climb_rate_m_s < config_.land_climb_rate_max &&
                  in_.climb_rate_m_s > -config_.land_climb_rate_max;
    } else {
      candidate = !in_failsafe && throttle_low;
    }
    if (!candidate) {
      land_candidate_since_us_ = kNever;
    } else if (land_candidate_since_us_ == kNever) {
      land_candidate_since_us_ = now;
    } else if ((now - land_candidate_since_us_) / kUsPerMs >= config_.land_detect_ms) {
      out_.state = ArmState::kLanded;
      landed_since_us_ = now;
    }
  }

  if (out_.state == ArmState::kLanded && in_failsafe) {
    // Safety-critical: a failsafe on the ground (or right after touching down in one) has
    // nothing to fly: stop the motors now.
    do_disarm(out_.failsafes == 0 && land_requested_ ? DisarmReason::kLanded : DisarmReason::kFailsafeLanded);
    return;
  }

  if (out_.state == ArmState::kLanded) {
    if (landed_since_us_ == kNever) landed_since_us_ = now;
    const uint64_t landed_ms = (now - landed_since_us_) / kUsPerMs;
    const uint32_t limit = has_flown_ ? config_.auto_disarm_ms : config_.preflight_disarm_ms;
    const bool throttle_low = in_.collective < config_.land_throttle_max;
    if (throttle_low && landed_ms >= limit) {
      do_disarm(DisarmReason::kLanded);
    } else if (!throttle_low) {
      landed_since_us_ = now;  // pilot is spooling up: restart the idle timer
    }
  }

  // Failsafe descent without altitude: disarm after the bounded descent time.
  if (out_.armed() && in_failsafe && !in_.altitude_valid && failsafe_since_us_ != kNever &&
      (now - failsafe_since_us_) / kUsPerMs >= config_.failsafe_disarm_ms) {
    do_disarm(DisarmReason::kFailsafeLanded);
  }
}

PreArmReport Vehicle::prearm_check() const {
  PreArmReport r;
  unsigned f = 0;
  const bool imu_stale =
      age_ms(in_.now_us, in_.imu_last_us) >
      config_.trigger_ms[static_cast<std::size_t>(Failsafe::kSensorTimeout)];
  if (!in_.imu_healthy || imu_stale) f |= bit(PreArm::kSensorsUnhealthy);
  if (!in_.attitude_valid || !(in_.tilt_deg <= config_.max_arm_tilt_deg)) f |= bit(PreArm::kNotLevel);
  if (!(in_.throttle_stick <= config_.arm_throttle_max)) f |= bit(PreArm::kThrottleNotLow);
  if (out_.failsafes != 0) f |= bit(PreArm::kFailsafeActive);
  if (!in_.params_valid) f |= bit(PreArm::kParamsInvalid);
  if (!in_.calibrated) f |= bit(PreArm::kNotCalibrated);
  r.mode_refusal = mode_available(requested_mode_);
  if (r.mode_refusal != ModeRefusal::kNone) f |= bit(PreArm::kModeUnavailable);
  r.failed = static_cast<uint16_t>(f);
  return r;
}

PreArmReport Vehicle::arm(Source source) {
  (void)source;
  if (out_.armed()) return PreArmReport{};
  const PreArmReport r = prearm_check();
  if (!r.ok()) return r;
  // Safety-critical: from here the motors may spin.
  out_.state = ArmState::kLanded;
  out_.mode = requested_mode_;
  out_.action = FailsafeAction::kNone;
  armed_since_us_ = in_.now_us;
  landed_since_us_ = in_.now_us;
  land_candidate_since_us_ = kNever;
  has_flown_ = false;
  disarm_reason_ = DisarmReason::kNone;
  ++arm_count_;
  return r;
}

void Vehicle::disarm(Source source) {
  if (!out_.armed()) return;
  do_disarm(source == Source::kRcSwitch ? DisarmReason::kPilotSwitch : DisarmReason::kCommand);
}

void Vehicle::crash(DisarmReason why) {
  CANOPY_ASSERT(is_crash(why));
  if (!out_.armed()) return;
  do_disarm(why);
}

void Vehicle::do_disarm(DisarmReason why) {
  // Safety-critical: motors stop on the next output.
  out_.state = ArmState::kDisarmed;
  out_.action = FailsafeAction::kNone;
  disarm_reason_ = why;
  land_requested_ = false;
  land_candidate_since_us_ = kNever;
  landed_since_us_ = kNever;
  has_flown_ = false;
}

bool Vehicle::land(Source source) {
  (void)source;
  if (!out_.armed() || !in_.altitude_valid) return false;
  land_requested_ = true;
  if (out_.action < FailsafeAction::kLand) out_.action = FailsafeAction::kLand;   // this tick already
  return true;
}

ModeRefusal Vehicle::request_mode(Mode m) {
  const ModeRefusal why = mode_available(m);
  if (why != ModeRefusal::kNone) return why;
  requested_mode_ = m;
  out_.mode = m;
  mode_refusal_ = ModeRefusal::kNone;
  return ModeRefusal::kNone;
}

}  // namespace canopy::vehicle

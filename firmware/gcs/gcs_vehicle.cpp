// gcs: the vehicle side of the link: telemetry streams read from the flight core's topics,
// STATUSTEXT on arming / mode / failsafe changes, and commands (COMMAND_LONG / COMMAND_INT ->
// COMMAND_ACK). See gcs.hpp.
#include <algorithm>
#include <cmath>
#include <cstdio>
#include <cstring>
#include <new>

#include "firmware/gcs/gcs.hpp"

namespace canopy::gcs {
namespace {

namespace mav = canopy::mavlink;

// MAV_CMD numbers (common.xml).
constexpr uint16_t kCmdNavLand = 21;
constexpr uint16_t kCmdNavTakeoff = 22;
constexpr uint16_t kCmdDoSetMode = 176;
constexpr uint16_t kCmdPreflightReboot = 246;
constexpr uint16_t kCmdComponentArmDisarm = 400;
constexpr uint16_t kCmdGetMessageInterval = 510;
constexpr uint16_t kCmdSetMessageInterval = 511;
constexpr uint16_t kCmdRequestMessage = 512;
constexpr uint16_t kCmdRequestAutopilotCapabilities = 520;

// MAV_SYS_STATUS_SENSOR bits.
constexpr uint32_t kSensorGyro = 1u << 0, kSensorAccel = 1u << 1, kSensorMag = 1u << 2,
                   kSensorFlow = 1u << 6, kSensorLaser = 1u << 8, kSensorRateControl = 1u << 10,
                   kSensorAttitudeControl = 1u << 11, kSensorMotors = 1u << 15, kSensorRc = 1u << 16,
                   kSensorAhrs = 1u << 21, kSensorBattery = 1u << 25;
constexpr uint8_t kMavStateCritical = 5;                // MAV_STATE_CRITICAL: a failsafe runs
constexpr uint16_t kVoltageUnknown = UINT16_MAX;        // SYS_STATUS: no battery monitor
constexpr int16_t kCurrentUnknown = -1;
constexpr int8_t kRemainingUnknown = -1;
constexpr uint16_t kCellAbsent = UINT16_MAX;            // BATTERY_STATUS voltages[i]
constexpr uint16_t kVoltageMaxMv = UINT16_MAX - 1;
constexpr int16_t kTemperatureUnknown = INT16_MAX;
constexpr int32_t kConsumedUnknown = -1;
constexpr uint8_t kBatteryFunctionAll = 1;              // MAV_BATTERY_FUNCTION_ALL
constexpr uint8_t kBatteryTypeLipo = 1;                 // MAV_BATTERY_TYPE_LIPO
constexpr uint8_t kChargeStateOk = 1, kChargeStateLow = 2, kChargeStateCritical = 3;   // MAV_BATTERY_CHARGE_STATE
constexpr float kMilli = 1000.0f, kCenti = 100.0f, kPercent = 100.0f;

uint16_t millivolts(float v) {
  const float mv = std::round(v * kMilli);
  return mv <= 0.0f ? 0 : mv >= static_cast<float>(kVoltageMaxMv) ? kVoltageMaxMv : static_cast<uint16_t>(mv);
}
int16_t centiamps(float a) {   // < 0: unknown (-1)
  if (!(a >= 0.0f)) return kCurrentUnknown;
  const float ca = std::round(a * kCenti);
  return ca >= static_cast<float>(INT16_MAX) ? INT16_MAX : static_cast<int16_t>(ca);
}
int8_t percent(float remaining) {   // < 0: unknown (-1)
  if (!(remaining >= 0.0f)) return kRemainingUnknown;
  return static_cast<int8_t>(std::lround(std::min(remaining, 1.0f) * kPercent));
}
constexpr uint16_t kDropRateScale = 10000;              // drop_rate_comm in c%
constexpr uint16_t kHighresImuAccelGyro = 0x3F;         // HIGHRES_IMU_UPDATED_FLAGS x/y/z acc, gyro
constexpr uint16_t kPwmMin = 1000, kPwmSpan = 1000;     // RC_CHANNELS / SERVO_OUTPUT_RAW in us
constexpr uint16_t kPwmMid = kPwmMin + kPwmSpan / 2;
constexpr uint16_t kChannelUnused = UINT16_MAX;
constexpr uint8_t kRssiUnknown = 255;
constexpr uint8_t kRcChannelCount = 6;                  // roll, pitch, throttle, yaw, arm, mode
constexpr uint8_t kVtolUndefined = 0;
constexpr uint8_t kFirmwareTypeOfficial = 255;          // FIRMWARE_VERSION_TYPE_OFFICIAL
constexpr uint64_t kCapabilityMavlink2 = 1u << 13;      // MAV_PROTOCOL_CAPABILITY_MAVLINK2
constexpr uint64_t kCapabilityParamFloat = 1u << 1;     // PARAM_FLOAT
constexpr uint64_t kCapabilityCommandInt = 1u << 3;     // COMMAND_INT
constexpr uint64_t kCapabilityParamEncodeCCast = 1u << 12;  // PARAM_ENCODE_C_CAST
constexpr float kForceArmMagic = 21196.0f;              // param2 of ARM_DISARM: skip checks

uint32_t ms(uint64_t us) { return static_cast<uint32_t>(us / 1000u); }

uint16_t pwm(float unit) {   // 0..1 -> 1000..2000 us
  const float c = unit < 0.0f ? 0.0f : (unit > 1.0f ? 1.0f : unit);
  return static_cast<uint16_t>(kPwmMin + std::lround(c * kPwmSpan));
}
uint16_t pwm_signed(float s) { return pwm(0.5f * (s + 1.0f)); }   // -1..1 -> 1000..2000 us

// "MAJOR.MINOR.PATCH" -> MAVLink's (major << 24 | minor << 16 | patch << 8 | type).
uint32_t version_number(const char* v) {
  uint32_t parts[3] = {0, 0, 0};
  std::size_t p = 0;
  for (std::size_t i = 0; v[i] != '\0' && p < 3 && i < 32; ++i) {
    if (v[i] == '.') ++p;
    else if (v[i] >= '0' && v[i] <= '9') parts[p] = parts[p] * 10 + static_cast<uint32_t>(v[i] - '0');
    else break;
  }
  return (parts[0] & 0xFFu) << 24 | (parts[1] & 0xFFu) << 16 | (parts[2] & 0xFFu) << 8 | kFirmwareTypeOfficial;
}

// Failing pre-arm checks as "arm refused: sensors_unhealthy not_calibrated (no_attitude_estimate)".
void prearm_text(const vehicle::PreArmReport& r, char (&out)[kMaxTextLen + 1]) {
  std::size_t used = static_cast<std::size_t>(std::snprintf(out, sizeof out, "arm refused:"));
  for (std::size_t i = 0; i < vehicle::kPreArmCount && used < kMaxTextLen; ++i) {
    const auto p = static_cast<vehicle::PreArm>(i);
    if (!r.has(p)) continue;
    const int n = std::snprintf(out + used, sizeof out - used, " %s", vehicle::to_string(p));
    if (n < 0) break;
    used += static_cast<std::size_t>(n);
  }
  if (r.mode_refusal != vehicle::ModeRefusal::kNone && used < kMaxTextLen) {
    std::snprintf(out + used, sizeof out - used, " (%s)", vehicle::to_string(r.mode_refusal));
  }
}

}  // namespace

struct Link::Feeds {
  explicit Feeds(const topics::Hub& h)
      : status(h.get<topics::VehicleStatus>()),
        imu_status(h.get<topics::SensorsStatusImu>()),
        imu(h.get<topics::SensorCombined>()),
        mag(h.get<topics::SensorMag>()),
        range(h.get<topics::DistanceSensor>()),
        flow(h.get<topics::SensorOpticalFlow>()),
        attitude(h.get<topics::VehicleAttitude>()),
        rates(h.get<topics::VehicleAngularVelocity>()),
        position(h.get<topics::VehicleLocalPosition>()),
        manual(h.get<topics::ManualControlSetpoint>()),
        failsafe(h.get<topics::FailsafeFlags>()),
        motors(h.get<topics::ActuatorMotors>()),
        battery(h.get<topics::BatteryStatus>()) {}
  topics::SubscriptionData<topics::VehicleStatus> status;
  topics::SubscriptionData<topics::SensorsStatusImu> imu_status;
  topics::SubscriptionData<topics::SensorCombined> imu;
  topics::SubscriptionData<topics::SensorMag> mag;
  topics::SubscriptionData<topics::DistanceSensor> range;
  topics::SubscriptionData<topics::SensorOpticalFlow> flow;
  topics::SubscriptionData<topics::VehicleAttitude> attitude;
  topics::SubscriptionData<topics::VehicleAngularVelocity> rates;
  topics::SubscriptionData<topics::VehicleLocalPosition> position;
  topics::SubscriptionData<topics::ManualControlSetpoint> manual;
  topics::SubscriptionData<topics::FailsafeFlags> failsafe;
  topics::SubscriptionData<topics::ActuatorMotors> motors;
  topics::SubscriptionData<topics::BatteryStatus> battery;
  topics::VehicleStatus said{};     // the status the last STATUSTEXTs described
  bool said_any = false;
};

void Link::attach(const topics::Hub& hub, vehicle::Vehicle& vehicle,
                  topics::Topic<topics::TrajectorySetpoint>* trajectory) {
  static_assert(sizeof(Feeds) <= sizeof(feeds_storage_), "raise feeds_storage_");
  static_assert(alignof(Feeds) <= 8, "feeds_storage_ alignment");
  static_assert(std::is_trivially_destructible_v<Feeds>, "feeds_storage_ is never destroyed explicitly");
  CANOPY_ASSERT(feeds_ == nullptr);   // once
  feeds_ = new (feeds_storage_.data()) Feeds(hub);   // placement: no heap
  vehicle_ = &vehicle;
  trajectory_ = trajectory;
}

// STATUSTEXT for every arming, mode and failsafe change the vehicle_status topic shows.
void Link::watch_status() {
  if (feeds_ == nullptr || !feeds_->status.update()) return;
  const topics::VehicleStatus& s = feeds_->status.get();
  topics::VehicleStatus& was = feeds_->said;
  char text[mav::kStatusTextLen + 1];
  const bool first = !feeds_->said_any;
  const bool armed = s.arming_state != static_cast<uint8_t>(vehicle::ArmState::kDisarmed);
  const bool was_armed = was.arming_state != static_cast<uint8_t>(vehicle::ArmState::kDisarmed);
  if (!first && armed != was_armed) {
    if (armed) {
      std::snprintf(text, sizeof text, "armed (mode %s)", vehicle::to_string(static_cast<vehicle::Mode>(s.nav_state)));
    } else {
      std::snprintf(text, sizeof text, "disarmed: %s",
                    vehicle_ != nullptr ? vehicle::to_string(vehicle_->last_disarm_reason()) : "?");
    }
    status_text(mav::kSeverityInfo, text);
  }
  if (first || s.nav_state != was.nav_state) {
    std::snprintf(text, sizeof text, "mode %s", vehicle::to_string(static_cast<vehicle::Mode>(s.nav_state)));
    status_text(mav::kSeverityInfo, text);
  }
  for (std::size_t i = 0; i < vehicle::kFailsafeCount; ++i) {
    const uint8_t bit = static_cast<uint8_t>(1u << i);
    const bool on = (s.failsafe_flags & bit) != 0;
    const bool was_on = !first && (was.failsafe_flags & bit) != 0;
    if (on == was_on) continue;
    const auto f = static_cast<vehicle::Failsafe>(i);
    if (on) {
      std::snprintf(text, sizeof text, "failsafe %s: %s", vehicle::to_string(f),
                    vehicle::to_string(static_cast<vehicle::FailsafeAction>(s.failsafe_action)));
      status_text(mav::kSeverityError, text);
    } else {
      std::snprintf(text, sizeof text, "failsafe %s ended", vehicle::to_string(f));
      status_text(mav::kSeverityInfo, text);
    }
  }
  was = s;
  feeds_->said_any = true;
}

bool Link::send_stream(uint32_t msgid) {
  if (msgid == mav::AutopilotVersion::kId) {
    mav::AutopilotVersion m{};
    m.capabilities = kCapabilityMavlink2 | kCapabilityParamFloat | kCapabilityCommandInt | kCapabilityParamEncodeCCast;
    m.flight_sw_version = version_number(cfg_.version);
    send(m);
    return true;
  }
  if (msgid == mav::Heartbeat::kId) {
    if (vehicle_ == nullptr) return false;
    const vehicle::Outputs& o = vehicle_->outputs();
    // A commanded landing flies the land action too; only a failsafe makes the state critical.
    const bool failsafe = o.action != vehicle::FailsafeAction::kNone && o.failsafes != 0;
    const uint8_t state = failsafe                                   ? kMavStateCritical
                          : o.armed()                                ? mav::kMavStateActive
                                                                     : mav::kMavStateStandby;
    send_heartbeat({o.armed(), static_cast<uint32_t>(o.mode), state});
    return true;
  }
  if (feeds_ == nullptr) return false;
  Feeds& fd = *feeds_;
  switch (msgid) {
    case mav::SysStatus::kId: {
      const topics::SensorsStatusImu& imu = fd.imu_status.get();
      mav::SysStatus m{};
      uint32_t present = kSensorGyro | kSensorAccel | kSensorAhrs | kSensorRateControl | kSensorAttitudeControl |
                         kSensorMotors;
      uint32_t health = 0;
      if (imu.healthy) health |= kSensorGyro | kSensorAccel;
      if (fd.attitude.get().valid) health |= kSensorAhrs;
      health |= kSensorRateControl | kSensorAttitudeControl | kSensorMotors;
      (void)fd.mag.get();
      if (fd.mag.published()) { present |= kSensorMag; health |= kSensorMag; }
      if (fd.range.get().valid) health |= kSensorLaser;
      if (fd.range.published()) present |= kSensorLaser;
      if (fd.flow.get().quality > 0) health |= kSensorFlow;
      if (fd.flow.published()) present |= kSensorFlow;
      (void)fd.manual.get();
      if (fd.manual.published()) present |= kSensorRc;
      if (!fd.failsafe.get().manual_control_signal_lost && fd.manual.published()) health |= kSensorRc;
      m.onboard_control_sensors_present = present;
      m.onboard_control_sensors_enabled = present;
      m.onboard_control_sensors_health = health & present;
      m.voltage_battery = kVoltageUnknown;   // until a battery monitor reports
      m.current_battery = kCurrentUnknown;
      m.battery_remaining = kRemainingUnknown;
      const topics::BatteryStatus& b = fd.battery.get();
      if (fd.battery.published()) {
        m.onboard_control_sensors_present |= kSensorBattery;
        m.onboard_control_sensors_enabled |= kSensorBattery;
        if (b.connected && b.warning == 0) m.onboard_control_sensors_health |= kSensorBattery;
        m.voltage_battery = millivolts(b.voltage_v);
        m.current_battery = centiamps(b.current_a);
        m.battery_remaining = percent(b.remaining);
      }
      const mav::ParserStats& p = parser_.stats();
      uint32_t drops = 0;
      for (const auto& d : p.dropped) drops += d.value;
      const uint32_t seen = drops + p.frames.value;
      m.drop_rate_comm = static_cast<uint16_t>(seen == 0 ? 0 : uint64_t{drops} * kDropRateScale / seen);
      m.errors_comm = static_cast<uint16_t>(drops > UINT16_MAX ? UINT16_MAX : drops);
      send(m);
      return true;
    }
    case mav::ExtendedSysState::kId: {
      mav::ExtendedSysState m{};
      m.vtol_state = kVtolUndefined;
      m.landed_state = fd.status.get().arming_state == static_cast<uint8_t>(vehicle::ArmState::kFlying)
                           ? mav::kLandedInAir
                           : mav::kLandedOnGround;
      send(m);
      return true;
    }
    case mav::Attitude::kId:
    case mav::AttitudeQuaternion::kId: {
      const topics::VehicleAttitude& a = fd.attitude.get();
      const topics::VehicleAngularVelocity& w = fd.rates.get();
      const double qw = a.q[0], qx = a.q[1], qy = a.q[2], qz = a.q[3];
      if (msgid == mav::AttitudeQuaternion::kId) {
        mav::AttitudeQuaternion m{};
        m.time_boot_ms = ms(a.timestamp);
        m.q1 = a.q[0]; m.q2 = a.q[1]; m.q3 = a.q[2]; m.q4 = a.q[3];
        m.rollspeed = w.xyz[0]; m.pitchspeed = w.xyz[1]; m.yawspeed = w.xyz[2];
        send(m);
        return true;
      }
      mav::Attitude m{};
      m.time_boot_ms = ms(a.timestamp);
      const double s = 2.0 * (qw * qy - qz * qx);
      m.roll = static_cast<float>(std::atan2(2.0 * (qw * qx + qy * qz), 1.0 - 2.0 * (qx * qx + qy * qy)));
      m.pitch = static_cast<float>(std::asin(s > 1.0 ? 1.0 : (s < -1.0 ? -1.0 : s)));
      m.yaw = static_cast<float>(std::atan2(2.0 * (qw * qz + qx * qy), 1.0 - 2.0 * (qy * qy + qz * qz)));
      m.rollspeed = w.xyz[0]; m.pitchspeed = w.xyz[1]; m.yawspeed = w.xyz[2];
      send(m);
      return true;
    }
    case mav::LocalPositionNed::kId: {
      const topics::VehicleLocalPosition& p = fd.position.get();
      mav::LocalPositionNed m{};
      m.time_boot_ms = ms(p.timestamp);
      m.x = p.x; m.y = p.y; m.z = p.z; m.vx = p.vx; m.vy = p.vy; m.vz = p.vz;
      send(m);
      return true;
    }
    case mav::HighresImu::kId: {
      const topics::SensorCombined& s = fd.imu.get();
      mav::HighresImu m{};
      m.time_usec = s.timestamp;
      m.xacc = s.accelerometer_m_s2[0]; m.yacc = s.accelerometer_m_s2[1]; m.zacc = s.accelerometer_m_s2[2];
      m.xgyro = s.gyro_rad[0]; m.ygyro = s.gyro_rad[1]; m.zgyro = s.gyro_rad[2];
      m.fields_updated = fd.imu.published() ? kHighresImuAccelGyro : 0;
      send(m);
      return true;
    }
    case mav::RcChannels::kId: {
      const topics::ManualControlSetpoint& r = fd.manual.get();
      mav::RcChannels m{};
      m.time_boot_ms = ms(r.timestamp);
      const bool have = fd.manual.published() && !fd.failsafe.get().manual_control_signal_lost;
      m.chancount = have ? kRcChannelCount : 0;
      uint16_t* ch[] = {&m.chan1_raw, &m.chan2_raw, &m.chan3_raw, &m.chan4_raw, &m.chan5_raw, &m.chan6_raw,
                        &m.chan7_raw, &m.chan8_raw, &m.chan9_raw, &m.chan10_raw, &m.chan11_raw, &m.chan12_raw,
                        &m.chan13_raw, &m.chan14_raw, &m.chan15_raw, &m.chan16_raw, &m.chan17_raw, &m.chan18_raw};
      for (uint16_t* c : ch) *c = kChannelUnused;
      if (have) {
        m.chan1_raw = pwm_signed(r.roll);
        m.chan2_raw = pwm_signed(r.pitch);
        m.chan3_raw = pwm(r.throttle);
        m.chan4_raw = pwm_signed(r.yaw);
        m.chan5_raw = r.arm ? kPwmMin + kPwmSpan : kPwmMin;
        m.chan6_raw = static_cast<uint16_t>(kPwmMin + r.mode_slot * (kPwmSpan / 2));   // 3-position switch
      }
      m.rssi = kRssiUnknown;
      send(m);
      return true;
    }
    case mav::ServoOutputRaw::kId: {
      const topics::ActuatorMotors& a = fd.motors.get();
      mav::ServoOutputRaw m{};
      m.time_usec = static_cast<uint32_t>(a.timestamp);
      uint16_t* out[] = {&m.servo1_raw, &m.servo2_raw, &m.servo3_raw, &m.servo4_raw,
                         &m.servo5_raw, &m.servo6_raw, &m.servo7_raw, &m.servo8_raw};
      for (std::size_t i = 0; i < topics::kMaxMotors && i < a.count; ++i) *out[i] = a.armed ? pwm(a.control[i]) : kPwmMin;
      send(m);
      return true;
    }
    case mav::BatteryStatus::kId: {
      const topics::BatteryStatus& b = fd.battery.get();
      if (!fd.battery.published()) return false;   // no battery monitor: not offered
      mav::BatteryStatus m{};
      m.id = b.id;
      m.battery_function = kBatteryFunctionAll;
      m.type = kBatteryTypeLipo;
      m.temperature = kTemperatureUnknown;
      if (std::isfinite(b.temperature)) {
        const float cdeg = std::round(b.temperature * kCenti);
        m.temperature = cdeg >= static_cast<float>(INT16_MAX - 1)   ? static_cast<int16_t>(INT16_MAX - 1)
                        : cdeg <= static_cast<float>(INT16_MIN) ? INT16_MIN
                                                                    : static_cast<int16_t>(cdeg);
      }
      for (uint16_t& v : m.voltages) v = kCellAbsent;
      m.voltages[0] = millivolts(b.voltage_v);     // no per-cell readings: the pack in cell 0
      m.current_battery = centiamps(b.current_a);
      m.current_consumed = kConsumedUnknown;
      m.energy_consumed = kConsumedUnknown;
      m.battery_remaining = percent(b.remaining);
      m.charge_state = b.warning >= 2 ? kChargeStateCritical : b.warning == 1 ? kChargeStateLow : kChargeStateOk;
      send(m);
      return true;
    }
    default: return false;
  }
}

bool Link::position_now(float (&pos)[3], float& yaw, float& height) const {
  if (feeds_ == nullptr) return false;
  const topics::VehicleLocalPosition& p = feeds_->position.get();
  if (!p.xy_valid || !p.z_valid) return false;
  pos[0] = p.x;
  pos[1] = p.y;
  pos[2] = p.z;
  height = p.dist_bottom;
  const float* q = feeds_->attitude.get().q;
  yaw = static_cast<float>(std::atan2(2.0 * (double{q[0]} * q[3] + double{q[1]} * q[2]),
                                      1.0 - 2.0 * (double{q[2]} * q[2] + double{q[3]} * q[3])));
  return true;
}

hal::ReadStatus ManualControlInput::read(hal::PilotSticks& out) {
  if (!pending_) return hal::ReadStatus::kNoData;
  pending_ = false;
  out = sticks_;
  return hal::ReadStatus::kNew;
}

void Link::on_manual_control(const mav::ManualControl& m, uint64_t now_us) {
  auto axis = [](int16_t v, float& out) {   // -1000..1000 -> -1..1; INT16_MAX: centred
    if (v == kManualAxisInvalid) { out = 0.0f; return true; }
    if (v < -kManualAxisMax || v > kManualAxisMax) return false;
    out = static_cast<float>(v) / kManualAxisMax;
    return true;
  };
  hal::PilotSticks s{};
  float forward = 0.0f;
  const bool ok = axis(m.x, forward) && axis(m.y, s.roll) && axis(m.r, s.yaw) && m.z != kManualAxisInvalid &&
                  m.z >= 0 && m.z <= kManualAxisMax;
  if (!ok) {
    stats_.manual_refused.bump();
    if (!manual_refusal_said_) {
      char text[kMaxTextLen + 1];
      std::snprintf(text, sizeof text, "manual control refused: x %d y %d z %d r %d (want -1000..1000, z 0..1000)",
                    m.x, m.y, m.z, m.r);
      status_text(mav::kSeverityWarning, text);
      manual_refusal_said_ = true;
    }
    return;
  }
  manual_refusal_said_ = false;
  s.pitch = -forward;   // stick forward is nose down; PilotSticks' pitch is nose-up positive
  s.throttle = static_cast<float>(m.z) / kManualAxisMax;
  s.timestamp_us = now_us;
  if (vehicle_ != nullptr) {   // the switches follow the vehicle: no edges from this link
    const vehicle::Outputs& o = vehicle_->outputs();
    s.arm = o.armed();
    // Modes with no switch position (offboard, mission, takeoff) keep the last one: no edge.
    s.mode = vehicle::flies_trajectory(o.mode) ? manual_.sticks_.mode : static_cast<hal::ModeSwitch>(o.mode);
  }
  manual_.sticks_ = s;
  manual_.pending_ = true;
  manual_.last_us_ = now_us;
  stats_.manual_accepted.bump();
}

void Link::ack(const Command& c, uint8_t result) {
  mav::CommandAck m{};
  m.command = c.command;
  m.result = result;
  m.target_system = c.sysid;
  m.target_component = c.compid;
  send(m);
  if (result == mav::kResultAccepted) stats_.commands_accepted.bump();
  else if (result == mav::kResultUnsupported) stats_.commands_unsupported.bump();
  else stats_.commands_refused.bump();
}

void Link::on_command(const Command& c) { ack(c, command_result(c)); }

uint8_t Link::command_result(const Command& c) {
  char text[kMaxTextLen + 1];
  auto refuse = [&](uint8_t result, const char* why) {
    status_text(mav::kSeverityWarning, why);
    return result;
  };
  for (float p : c.param) {
    if (std::isnan(p) && c.command != kCmdNavTakeoff && c.command != kCmdNavLand) {
      // NaN means "unchanged" only in the NAV commands' position fields; nowhere else here.
      std::snprintf(text, sizeof text, "command %u: NaN parameter", unsigned{c.command});
      return refuse(mav::kResultDenied, text);
    }
  }
  switch (c.command) {
    case kCmdComponentArmDisarm: {
      if (vehicle_ == nullptr) break;
      if (c.param[0] == 0.0f) {   // the CLI's `disarm`: always allowed
        vehicle_->disarm(vehicle::Source::kCommand);
        return mav::kResultAccepted;
      }
      if (c.param[0] != 1.0f) return refuse(mav::kResultDenied, "arm: param1 must be 0 or 1");
      if (c.param[1] == kForceArmMagic) return refuse(mav::kResultDenied, "arm: forced arming is not offered");
      if (vehicle_->outputs().armed()) return mav::kResultAccepted;   // the CLI: "already armed"
      const vehicle::PreArmReport r = vehicle_->arm(vehicle::Source::kCommand);   // the CLI's `arm`
      if (r.ok()) return mav::kResultAccepted;
      prearm_text(r, text);
      return refuse(mav::kResultDenied, text);
    }
    case kCmdDoSetMode: {   // param1 MAV_MODE_FLAG (custom mode enabled), param2 Canopy's mode
      if (vehicle_ == nullptr) break;
      if ((static_cast<uint32_t>(c.param[0]) & mav::kModeFlagCustomModeEnabled) == 0) {
        return refuse(mav::kResultDenied, "set mode: only custom modes (base_mode bit 0)");
      }
      const float mf = c.param[1];
      if (mf < 0.0f || mf >= static_cast<float>(vehicle::kModeCount) || mf != std::trunc(mf)) {
        std::snprintf(text, sizeof text, "set mode: no mode %g (0 rate .. %u %s)", static_cast<double>(mf),
                      static_cast<unsigned>(vehicle::kModeCount - 1),
                      vehicle::to_string(static_cast<vehicle::Mode>(vehicle::kModeCount - 1)));
        return refuse(mav::kResultDenied, text);
      }
      const auto m = static_cast<vehicle::Mode>(static_cast<uint8_t>(mf));
      if (const char* no = mode_entry_refusal(m); no != nullptr) {
        std::snprintf(text, sizeof text, "mode %s refused: %s", vehicle::to_string(m), no);
        return refuse(kResultTemporarilyRejected, text);
      }
      const vehicle::ModeRefusal why = vehicle_->request_mode(m);   // the CLI's `mode`
      if (why == vehicle::ModeRefusal::kNone) return mav::kResultAccepted;
      std::snprintf(text, sizeof text, "mode %s refused: %s", vehicle::to_string(m), vehicle::to_string(why));
      return refuse(kResultTemporarilyRejected, text);
    }
    case kCmdSetMessageInterval: {
      const float idf = c.param[0];
      const float us = c.param[1];
      const auto id = static_cast<uint32_t>(idf < 0.0f ? 0.0f : idf);
      std::size_t i = 0;
      while (i < kStreams.size() && kStreams[i].msgid != id) ++i;
      if (idf < 0.0f || idf != std::trunc(idf) || i == kStreams.size()) {
        std::snprintf(text, sizeof text, "interval: message %g is not a stream", static_cast<double>(idf));
        return refuse(mav::kResultDenied, text);
      }
      if (us == -1.0f) interval_us_[i] = 0;
      else if (us == 0.0f) interval_us_[i] = kStreams[i].default_interval_us;
      else if (us >= static_cast<float>(kMinIntervalUs) && us <= static_cast<float>(UINT32_MAX / 2) && us == std::trunc(us)) {
        interval_us_[i] = static_cast<uint32_t>(us);
      } else {
        std::snprintf(text, sizeof text, "interval %g us: want -1, 0 or >= %u", static_cast<double>(us),
                      static_cast<unsigned>(kMinIntervalUs));
        return refuse(mav::kResultDenied, text);
      }
      next_due_us_[i] = 0;
      return mav::kResultAccepted;
    }
    case kCmdGetMessageInterval: {
      const auto id = static_cast<uint32_t>(c.param[0] < 0.0f ? 0.0f : c.param[0]);
      mav::MessageInterval m{};
      m.message_id = static_cast<uint16_t>(id);
      const int64_t v = interval_us(id);
      m.interval_us = v < 0 ? 0 : (v == 0 ? -1 : static_cast<int32_t>(v));   // 0: not available, -1: off
      send(m);
      return mav::kResultAccepted;
    }
    case kCmdRequestMessage: {
      const float idf = c.param[0];
      if (idf >= 0.0f && idf == std::trunc(idf) && idf <= static_cast<float>(mav::kMaxMessageId)) {
        const auto id = static_cast<uint32_t>(idf);
        if (id == mav::MessageInterval::kId) {
          return command_result({kCmdGetMessageInterval, {c.param[1]}, c.sysid, c.compid});
        }
        if (send_stream(id)) return mav::kResultAccepted;
      }
      std::snprintf(text, sizeof text, "request: message %g not offered", static_cast<double>(idf));
      return refuse(mav::kResultDenied, text);
    }
    case kCmdRequestAutopilotCapabilities:
      send_stream(mav::AutopilotVersion::kId);
      return mav::kResultAccepted;
    case kCmdPreflightReboot:
      if (!cfg_.can_reboot) return refuse(mav::kResultUnsupported, "reboot: not on this board");
      break;
    case kCmdNavLand: {   // the land action the failsafes fly: descent at land_speed, disarm
      if (vehicle_ == nullptr) break;
      if (!vehicle_->outputs().armed()) return refuse(mav::kResultDenied, "land: not armed");
      if (!vehicle_->land(vehicle::Source::kCommand)) {
        return refuse(mav::kResultDenied, "land: no altitude estimate");
      }
      return mav::kResultAccepted;
    }
    case kCmdNavTakeoff:
      if (vehicle_ == nullptr) break;
      return takeoff_command(c);
    default: break;
  }
  std::snprintf(text, sizeof text, "command %u not supported", unsigned{c.command});
  return refuse(mav::kResultUnsupported, text);
}

}  // namespace canopy::gcs

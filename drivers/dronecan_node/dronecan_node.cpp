#include "drivers/dronecan_node/dronecan_node.hpp"

#include <cmath>

namespace canopy::dronecan_node {
namespace {

using dronecan::Transfer;

constexpr uint64_t kUsPerSecond = 1'000'000;

bool finite3(const std::array<float, 3>& v) {
  return std::isfinite(v[0]) && std::isfinite(v[1]) && std::isfinite(v[2]);
}
bool within3(const std::array<float, 3>& v, float limit) {
  return std::fabs(v[0]) <= limit && std::fabs(v[1]) <= limit && std::fabs(v[2]) <= limit;
}

}  // namespace

const char* to_string(Input i) {
  switch (i) {
    case Input::kImu: return "imu";
    case Input::kMag: return "mag";
    case Input::kRange: return "range";
    case Input::kFlow: return "flow";
    case Input::kRc: return "rc";
    case Input::kEscStatus: return "esc_status";
    case Input::kBattery: return "battery";
  }
  return "?";
}

const char* to_string(Reject r) {
  switch (r) {
    case Reject::kBadFrame: return "bad_frame";
    case Reject::kOutOfRange: return "out_of_range";
    case Reject::kNotFinite: return "not_finite";
    case Reject::kRxFailsafe: return "rx_failsafe";
  }
  return "?";
}

const char* to_string(TxError e) {
  switch (e) {
    case TxError::kBusy: return "busy";
    case TxError::kBadFrame: return "bad_frame";
    case TxError::kFault: return "fault";
    case TxError::kEncode: return "encode";
  }
  return "?";
}

float rc_centered(uint16_t us) { return (static_cast<float>(us) - kRcCenterUs) / kRcHalfRangeUs; }
float rc_throttle(uint16_t us) { return (static_cast<float>(us) - kRcMinUs) / kRcFullRangeUs; }

hal::ModeSwitch rc_mode(uint16_t us) {
  constexpr std::array<hal::ModeSwitch, 5> kModes{
      hal::ModeSwitch::kRate, hal::ModeSwitch::kAngle, hal::ModeSwitch::kAltitudeHold,
      hal::ModeSwitch::kPositionHold, hal::ModeSwitch::kAutonomous};
  std::size_t i = 0;
  while (i < kRcModeThresholdsUs.size() && us >= kRcModeThresholdsUs[i]) ++i;
  return kModes[i];
}

int16_t output_to_raw(float output) {
  if (!std::isfinite(output) || output <= 0.0f) return 0;
  if (output >= 1.0f) return kRawCommandFull;
  return static_cast<int16_t>(std::lround(output * static_cast<float>(kRawCommandFull)));
}

DroneCanNode::DroneCanNode(hal::CanBus& bus, const NodeConfig& config)
    : bus_(bus),
      config_(config),
      wire_(bus.fd_enabled() ? dronecan::Wire::kFd : dronecan::Wire::kClassic) {
  CANOPY_ASSERT(config.node_id >= 1 && config.node_id <= dronecan::kMaxNodeId);
  CANOPY_ASSERT(config.esc_count >= 1 && config.esc_count <= kMaxEsc);
}

void DroneCanNode::reject(Input i, Reject r) {
  stats_.rejected[static_cast<std::size_t>(i)][static_cast<std::size_t>(r)].bump();
}

uint64_t DroneCanNode::age_us(Input i) const {
  uint64_t t = kNeverUs;
  switch (i) {
    case Input::kImu: t = imu_slot_.received_us; break;
    case Input::kMag: t = mag_slot_.received_us; break;
    case Input::kRange: t = range_slot_.received_us; break;
    case Input::kFlow: t = flow_slot_.received_us; break;
    case Input::kRc: t = rc_slot_.received_us; break;
    case Input::kBattery: t = battery_slot_.received_us; break;
    case Input::kEscStatus:
      for (std::size_t k = 0; k < config_.esc_count; ++k) {
        const uint64_t r = esc_telemetry_[k].received_us;
        if (r != kNeverUs && (t == kNeverUs || r > t)) t = r;
      }
      break;
  }
  if (t == kNeverUs) return kNeverUs;
  return now_us_ > t ? now_us_ - t : 0;
}

const EscTelemetry& DroneCanNode::esc_telemetry(std::size_t index) const {
  CANOPY_ASSERT(index < kMaxEsc);
  return esc_telemetry_[index];
}

const RemoteNode& DroneCanNode::remote(uint8_t node_id) const {
  CANOPY_ASSERT(node_id <= dronecan::kMaxNodeId);
  return remotes_[node_id];
}

template <typename S, typename Base, uint64_t kStaleUs>
hal::ReadStatus DroneCanNode::Reader<S, Base, kStaleUs>::read(S& out) {
  if (slot_.fresh) {
    out = slot_.sample;
    slot_.fresh = false;
    return hal::ReadStatus::kNew;
  }
  if (slot_.received_us == kNeverUs || node_.now_us_ - slot_.received_us > kStaleUs) {
    return hal::ReadStatus::kFault;
  }
  return hal::ReadStatus::kNoData;
}

PollResult DroneCanNode::poll(uint64_t now_us, bool stop_after_imu) {
  PollResult result;
  if (now_us > now_us_) now_us_ = now_us;
  latest_msg_timestamp_us_ = 0;
  for (std::size_t i = 0; i < kMaxFramesPerPoll; ++i) {
    hal::CanFrame frame;
    if (bus_.receive(frame) != hal::CanStatus::kOk) break;
    ++result.frames;
    rejected_imu_timestamp_us_ = 0;
    if (handle_frame(frame, now_us_)) {
      result.imu_received = true;
      result.imu_timestamp_us = imu_slot_.sample.timestamp_us;
      if (stop_after_imu) break;
    }
    if (rejected_imu_timestamp_us_ != 0) {
      result.imu_rejected = true;
      result.rejected_imu_timestamp_us = rejected_imu_timestamp_us_;
      if (stop_after_imu) break;
    }
  }
  rx_.expire(now_us_);
  result.latest_timestamp_us = latest_msg_timestamp_us_;
  return result;
}

bool DroneCanNode::handle_frame(const hal::CanFrame& frame, uint64_t now_us) {
  if (now_us > now_us_) now_us_ = now_us;
  Transfer t;
  if (rx_.accept(frame, now_us_, t) != dronecan::RxResult::kComplete) return false;
  switch (t.data_type_id) {
    case dronecan::RawImu::kDataTypeId: return on_raw_imu(t);
    case dronecan::MagneticFieldStrength2::kDataTypeId: on_mag(t); break;
    case dronecan::RangeMeasurement::kDataTypeId: on_range(t); break;
    case dronecan::FlowMeasurement::kDataTypeId: on_flow(t); break;
    case dronecan::RcInput::kDataTypeId: on_rc(t); break;
    case dronecan::EscStatus::kDataTypeId: on_esc_status(t); break;
    case dronecan::BatteryInfo::kDataTypeId: on_battery_info(t); break;
    case dronecan::NodeStatus::kDataTypeId: on_node_status(t); break;
    default: stats_.ignored.bump(); break;
  }
  return false;
}

bool DroneCanNode::on_raw_imu(const Transfer& t) {
  dronecan::RawImu m;
  if (!dronecan::decode_transfer(t, m)) {
    reject(Input::kImu, Reject::kBadFrame);
    return false;
  }
  // From here on the frame is a well-formed RawIMU: even if its sample is rejected, its
  // timestamp closes a lockstep step (the board must still answer with a RawCommand).
  rejected_imu_timestamp_us_ = m.timestamp_us != 0 ? m.timestamp_us : now_us_;
  if (!finite3(m.rate_gyro_latest) || !finite3(m.accelerometer_latest) ||
      !std::isfinite(m.integration_interval_s)) {
    reject(Input::kImu, Reject::kNotFinite);
    return false;
  }
  if (!within3(m.rate_gyro_latest, kMaxGyroRadS) || !within3(m.accelerometer_latest, kMaxAccelMs2) ||
      m.integration_interval_s < 0.0f) {
    reject(Input::kImu, Reject::kOutOfRange);
    return false;
  }
  rejected_imu_timestamp_us_ = 0;
  hal::ImuSample& s = imu_slot_.sample;
  s.timestamp_us = m.timestamp_us != 0 ? m.timestamp_us : now_us_;
  s.gyro_rad_s = m.rate_gyro_latest;
  s.accel_m_s2 = m.accelerometer_latest;
  s.integration_interval_s = m.integration_interval_s;
  imu_slot_.fresh = true;
  // The IMU's timestamp is the board clock under lockstep: time moves with it.
  if (s.timestamp_us > now_us_) now_us_ = s.timestamp_us;
  if (m.timestamp_us > latest_msg_timestamp_us_) latest_msg_timestamp_us_ = m.timestamp_us;
  imu_slot_.received_us = now_us_;
  accept(Input::kImu);
  return true;
}

void DroneCanNode::on_mag(const Transfer& t) {
  dronecan::MagneticFieldStrength2 m;
  if (!dronecan::decode_transfer(t, m)) return reject(Input::kMag, Reject::kBadFrame);
  if (!finite3(m.magnetic_field_ga)) return reject(Input::kMag, Reject::kNotFinite);
  if (!within3(m.magnetic_field_ga, kMaxFieldGauss)) return reject(Input::kMag, Reject::kOutOfRange);
  mag_slot_.sample.timestamp_us = now_us_;
  mag_slot_.sample.field_gauss = m.magnetic_field_ga;
  mag_slot_.fresh = true;
  mag_slot_.received_us = now_us_;
  accept(Input::kMag);
}

void DroneCanNode::on_range(const Transfer& t) {
  dronecan::RangeMeasurement m;
  if (!dronecan::decode_transfer(t, m)) return reject(Input::kRange, Reject::kBadFrame);
  if (!std::isfinite(m.range)) return reject(Input::kRange, Reject::kNotFinite);
  if (m.range < 0.0f || m.range > kMaxRangeM) return reject(Input::kRange, Reject::kOutOfRange);
  if (m.timestamp_us > latest_msg_timestamp_us_) latest_msg_timestamp_us_ = m.timestamp_us;
  hal::RangeSample& s = range_slot_.sample;
  s.timestamp_us = (m.timestamp_us != 0 && m.timestamp_us <= now_us_) ? m.timestamp_us : now_us_;
  s.range_m = m.range;
  // Too close / too far is a reading, not a fault: delivered as "no valid return".
  s.valid = m.reading_type == dronecan::RangeMeasurement::kReadingValid;
  range_slot_.fresh = true;
  range_slot_.received_us = now_us_;
  accept(Input::kRange);
}

void DroneCanNode::on_flow(const Transfer& t) {
  dronecan::FlowMeasurement m;
  if (!dronecan::decode_transfer(t, m)) return reject(Input::kFlow, Reject::kBadFrame);
  const bool finite = std::isfinite(m.integration_interval) &&
                      std::isfinite(m.flow_integral[0]) && std::isfinite(m.flow_integral[1]) &&
                      std::isfinite(m.rate_gyro_integral[0]) &&
                      std::isfinite(m.rate_gyro_integral[1]);
  if (!finite) return reject(Input::kFlow, Reject::kNotFinite);
  const bool in_range = m.integration_interval > 0.0f &&
                        m.integration_interval <= kMaxFlowIntervalS &&
                        std::fabs(m.flow_integral[0]) <= kMaxFlowIntegralRad &&
                        std::fabs(m.flow_integral[1]) <= kMaxFlowIntegralRad &&
                        std::fabs(m.rate_gyro_integral[0]) <= kMaxFlowIntegralRad &&
                        std::fabs(m.rate_gyro_integral[1]) <= kMaxFlowIntegralRad;
  if (!in_range) return reject(Input::kFlow, Reject::kOutOfRange);
  hal::FlowSample& s = flow_slot_.sample;
  s.timestamp_us = now_us_;
  s.integration_interval_s = m.integration_interval;
  s.flow_integral_rad = m.flow_integral;
  s.gyro_integral_rad = m.rate_gyro_integral;
  s.quality = m.quality;
  flow_slot_.fresh = true;
  flow_slot_.received_us = now_us_;
  accept(Input::kFlow);
}

void DroneCanNode::on_rc(const Transfer& t) {
  dronecan::RcInput m;
  if (!dronecan::decode_transfer(t, m)) return reject(Input::kRc, Reject::kBadFrame);
  if (m.count < kRcMinChannels) return reject(Input::kRc, Reject::kBadFrame);
  if ((m.status & dronecan::RcInput::kStatusFailsafe) != 0) {
    return reject(Input::kRc, Reject::kRxFailsafe);
  }
  const std::size_t used = m.count < kRcMode + 1 ? m.count : kRcMode + 1;
  for (std::size_t i = 0; i < used; ++i) {
    if (m.rcin[i] < kRcValidMinUs || m.rcin[i] > kRcValidMaxUs) {
      return reject(Input::kRc, Reject::kOutOfRange);
    }
  }
  hal::PilotSticks& s = rc_slot_.sample;
  s.timestamp_us = now_us_;
  s.roll = rc_centered(m.rcin[kRcRoll]);
  s.pitch = rc_centered(m.rcin[kRcPitch]);
  s.throttle = rc_throttle(m.rcin[kRcThrottle]);
  s.yaw = rc_centered(m.rcin[kRcYaw]);
  s.arm = m.count > kRcArm && m.rcin[kRcArm] > kRcArmThresholdUs;
  s.mode = m.count > kRcMode ? rc_mode(m.rcin[kRcMode]) : hal::ModeSwitch::kAngle;
  rc_slot_.fresh = true;
  rc_slot_.received_us = now_us_;
  accept(Input::kRc);
}

void DroneCanNode::on_esc_status(const Transfer& t) {
  dronecan::EscStatus m;
  if (!dronecan::decode_transfer(t, m)) return reject(Input::kEscStatus, Reject::kBadFrame);
  if (!std::isfinite(m.voltage) || !std::isfinite(m.current) || !std::isfinite(m.temperature)) {
    return reject(Input::kEscStatus, Reject::kNotFinite);
  }
  if (m.esc_index >= config_.esc_count) return reject(Input::kEscStatus, Reject::kOutOfRange);
  EscTelemetry& e = esc_telemetry_[m.esc_index];
  e.received_us = now_us_;
  e.error_count = m.error_count;
  e.voltage = m.voltage;
  e.current = m.current;
  e.temperature_k = m.temperature;
  e.rpm = m.rpm;
  e.power_rating_pct = m.power_rating_pct;
  accept(Input::kEscStatus);
}

void DroneCanNode::on_battery_info(const Transfer& t) {
  dronecan::BatteryInfo m;
  if (!dronecan::decode_transfer(t, m)) return reject(Input::kBattery, Reject::kBadFrame);
  // Voltage and state of charge are required (DSDL); current and temperature may be NaN.
  if (!std::isfinite(m.voltage)) return reject(Input::kBattery, Reject::kNotFinite);
  if (m.voltage < 0.0f || m.voltage > kMaxBatteryV || m.state_of_charge_pct > kMaxStateOfChargePct) {
    return reject(Input::kBattery, Reject::kOutOfRange);
  }
  hal::BatterySample& s = battery_slot_.sample;
  s.timestamp_us = now_us_;
  s.voltage_v = m.voltage;
  s.current_a = std::isfinite(m.current) && m.current >= 0.0f ? m.current : -1.0f;
  s.remaining = static_cast<float>(m.state_of_charge_pct) / static_cast<float>(kMaxStateOfChargePct);
  s.temperature_k = std::isfinite(m.temperature) && m.temperature > 0.0f ? m.temperature : -1.0f;
  s.id = m.battery_id;
  battery_slot_.fresh = true;
  battery_slot_.received_us = now_us_;
  accept(Input::kBattery);
}

void DroneCanNode::on_node_status(const Transfer& t) {
  dronecan::NodeStatus m;
  if (!dronecan::decode_transfer(t, m)) {
    stats_.ignored.bump();
    return;
  }
  RemoteNode& r = remotes_[t.source_node & dronecan::kMaxNodeId];
  r.last_seen_us = now_us_;
  r.uptime_sec = m.uptime_sec;
  r.health = m.health;
  r.mode = m.mode;
}

template <typename M>
void DroneCanNode::send(const M& msg, uint8_t priority, dronecan::TransferIdCounter& tid) {
  std::array<hal::CanFrame, dronecan::kMaxFramesPerTransfer> frames{};
  const auto n = dronecan::encode_message(msg, priority, config_.node_id, tid.next(), wire_,
                                          now_us_, frames);
  if (!n) {
    stats_.tx_errors[static_cast<std::size_t>(TxError::kEncode)].bump();
    return;
  }
  for (std::size_t i = 0; i < *n; ++i) {
    const hal::CanStatus st = bus_.send(frames[i]);
    if (st == hal::CanStatus::kOk) continue;
    const TxError e = st == hal::CanStatus::kBusy       ? TxError::kBusy
                      : st == hal::CanStatus::kBadFrame ? TxError::kBadFrame
                                                        : TxError::kFault;
    stats_.tx_errors[static_cast<std::size_t>(e)].bump();
    return;
  }
}

void DroneCanNode::Esc::write(const hal::MotorCommand& cmd) { node_.send_raw_command(cmd); }

void DroneCanNode::send_raw_command(const hal::MotorCommand& cmd) {
  dronecan::EscRawCommand m;
  m.count = config_.esc_count;
  for (std::size_t i = 0; i < m.count; ++i) {
    // Safety-critical: disarmed (or a motor the command does not cover) sends 0 = stop.
    m.cmd[i] = (cmd.armed && i < cmd.count) ? output_to_raw(cmd.output[i]) : int16_t{0};
  }
  last_cmd_ = m;
  send(m, config_.priority_esc, tid_raw_command_);
  stats_.raw_commands_sent.bump();
}

void DroneCanNode::publish_node_status_if_due(uint64_t now_us) {
  if (now_us > now_us_) now_us_ = now_us;
  const bool changed = health_ != published_health_ || mode_ != published_mode_;
  if (!changed && last_status_us_ != kNeverUs && now_us_ - last_status_us_ < kNodeStatusPeriodUs) return;
  last_status_us_ = now_us_;
  publish_node_status();
}

void DroneCanNode::publish_node_status() {
  dronecan::NodeStatus m;
  m.uptime_sec = static_cast<uint32_t>(now_us_ / kUsPerSecond);
  m.health = health_;
  m.mode = mode_;
  published_health_ = health_;
  published_mode_ = mode_;
  send(m, config_.priority_status, tid_node_status_);
  stats_.node_status_sent.bump();
}

}  // namespace canopy::dronecan_node

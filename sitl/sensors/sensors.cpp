// Sensor and ESC models (see sensors.hpp).
#include "sitl/sensors/sensors.hpp"

#include <algorithm>
#include <cmath>

namespace canopy::sitl {
namespace {
constexpr double kPi = 3.14159265358979323846;
constexpr double kEscCommandFull = 8191.0;
constexpr double kAmbientK = 298.15;
constexpr uint8_t kFlowQualityGood = 255;
}  // namespace

SensorSuite::SensorSuite(const SensorNoise& noise, uint64_t seed) : n_(noise), rng_(seed) {
  for (int i = 0; i < 3; ++i) {
    gyro_bias_[i] = n_.gyro_bias_initial_rad_s * gauss();
    accel_bias_[i] = n_.accel_bias_initial_m_s2 * gauss();
  }
}

double SensorSuite::ground_range(const RigidState& s) {
  const Eigen::Vector3d axis = s.attitude * Eigen::Vector3d(0, 0, 1);  // body +Z in NED
  const double height = -s.position_ned.z();                            // sensor at the origin
  if (axis.z() <= 1e-6 || height <= 0.0) return -1.0;
  return height / axis.z();
}

void SensorSuite::accumulate(const RigidState& s, double dt) {
  const double sq = std::sqrt(dt);
  for (int i = 0; i < 3; ++i) {
    gyro_bias_[i] += n_.gyro_bias_walk_rad_s_sqrt_s * sq * gauss();
    accel_bias_[i] += n_.accel_bias_walk_m_s2_sqrt_s * sq * gauss();
  }
  for (int i = 0; i < 3; ++i) {
    gyro_latest_[i] = s.angular_velocity_body[i] + gyro_bias_[i] + n_.gyro_noise_rad_s * gauss();
    accel_latest_[i] = s.specific_force_body[i] + accel_bias_[i] + n_.accel_noise_m_s2 * gauss();
  }
  gyro_int_ += gyro_latest_ * dt;
  accel_int_ += accel_latest_ * dt;
  imu_dt_ += dt;

  // Flow sees the body rates (a separate, noiseless-bias gyro in the flow sensor) plus the
  // translation over the range along the camera axis.
  const double d = ground_range(s);
  const Eigen::Vector3d axis = s.attitude * Eigen::Vector3d(0, 0, 1);
  ++flow_steps_;
  const Eigen::Vector3d& w = s.angular_velocity_body;
  flow_gyro_int_[0] += w.x() * dt;
  flow_gyro_int_[1] += w.y() * dt;
  if (d < kRangeMinM || d > kRangeMaxM || axis.z() < kMaxFlowTiltCos) {
    ++flow_bad_steps_;
    flow_int_[0] += w.x() * dt;
    flow_int_[1] += w.y() * dt;
  } else {
    const Eigen::Vector3d v_body = s.attitude.conjugate() * s.velocity_ned;
    flow_int_[0] += (w.x() + v_body.y() / d + n_.flow_noise_rad_s * gauss()) * dt;
    flow_int_[1] += (w.y() - v_body.x() / d + n_.flow_noise_rad_s * gauss()) * dt;
  }
  flow_dt_ += dt;
}

dronecan::RawImu SensorSuite::imu(const RigidState& s) {
  dronecan::RawImu m;
  m.timestamp_us = s.time_us;
  m.integration_interval_s = static_cast<float>(imu_dt_);
  for (int i = 0; i < 3; ++i) {
    m.rate_gyro_latest[i] = static_cast<float>(gyro_latest_[i]);
    m.accelerometer_latest[i] = static_cast<float>(accel_latest_[i]);
    m.rate_gyro_integral[i] = static_cast<float>(gyro_int_[i]);
    m.accelerometer_integral[i] = static_cast<float>(accel_int_[i]);
  }
  gyro_int_.setZero();
  accel_int_.setZero();
  imu_dt_ = 0.0;
  return m;
}

dronecan::MagneticFieldStrength2 SensorSuite::mag(const RigidState& s) {
  dronecan::MagneticFieldStrength2 m;
  m.sensor_id = 0;
  const Eigen::Vector3d b = s.attitude.conjugate() * kEarthFieldNedGauss;
  for (int i = 0; i < 3; ++i) m.magnetic_field_ga[i] = static_cast<float>(b[i] + n_.mag_noise_gauss * gauss());
  return m;
}

dronecan::RangeMeasurement SensorSuite::range(const RigidState& s) {
  dronecan::RangeMeasurement m;
  m.timestamp_us = s.time_us;
  m.sensor_id = 0;
  m.orientation_defined = true;
  m.fixed_axis_roll_pitch_yaw = {0, -6, 0};  // pitch -90 deg (pi/12 units): looking down
  m.field_of_view = static_cast<float>(kRangeFovRad);
  m.sensor_type = dronecan::RangeMeasurement::kSensorLidar;
  const double d = ground_range(s);
  if (d < 0.0 || d > kRangeMaxM) {
    m.reading_type = dronecan::RangeMeasurement::kReadingTooFar;
    m.range = static_cast<float>(kRangeMaxM);
  } else if (d < kRangeMinM) {
    m.reading_type = dronecan::RangeMeasurement::kReadingTooClose;
    m.range = static_cast<float>(kRangeMinM);
  } else {
    m.reading_type = dronecan::RangeMeasurement::kReadingValid;
    m.range = static_cast<float>(std::max(kRangeMinM, d + n_.range_noise_m * gauss()));
  }
  return m;
}

dronecan::FlowMeasurement SensorSuite::flow(const RigidState&) {
  dronecan::FlowMeasurement m;
  m.integration_interval = static_cast<float>(flow_dt_);
  for (int i = 0; i < 2; ++i) {
    m.flow_integral[i] = static_cast<float>(flow_int_[i]);
    m.rate_gyro_integral[i] = static_cast<float>(flow_gyro_int_[i]);
  }
  const int good = flow_steps_ - flow_bad_steps_;
  m.quality = static_cast<uint8_t>(flow_steps_ == 0 ? 0 : kFlowQualityGood * good / flow_steps_);
  flow_int_ = {};
  flow_gyro_int_ = {};
  flow_dt_ = 0.0;
  flow_steps_ = 0;
  flow_bad_steps_ = 0;
  return m;
}

EscConfig esc_config(const BatteryConfig& b) {
  EscConfig c;
  c.cells = b.cells;
  c.capacity_ah = b.capacity_mah * 1e-3;
  c.internal_resistance_ohm = b.internal_resistance_ohm;
  return c;
}

std::array<double, kRotorCount> EscModel::command_timeout() {
  if (!timed_out_) ++timeouts_;
  timed_out_ = true;
  demand_.fill(0.0);
  return demand_;
}

double EscModel::state_of_charge() const { return std::clamp(1.0 - used_ah_ / cfg_.capacity_ah, 0.0, 1.0); }

std::array<double, kRotorCount> EscModel::apply(const dronecan::EscRawCommand& cmd) {
  timed_out_ = false;
  for (int i = 0; i < kRotorCount; ++i) {
    if (i >= cmd.count) {  // a command that does not address this ESC: stop, count it
      ++errors_[i];
      demand_[i] = 0.0;
      continue;
    }
    const int16_t c = cmd.cmd[i];
    if (c < 0) {
      ++errors_[i];
      demand_[i] = 0.0;
    } else {
      demand_[i] = std::min(1.0, static_cast<double>(c) / kEscCommandFull);
    }
  }
  return demand_;
}

void EscModel::update(const RigidState& s, const RotorConstants& r, double dt) {
  const double full = cfg_.cells * cfg_.cell_full_v;
  const double empty = cfg_.cells * cfg_.cell_empty_v;
  const double soc = state_of_charge();
  const double open_circuit = sag_v_per_cell_ >= 0.0 ? cfg_.cells * sag_v_per_cell_ : empty + (full - empty) * soc;
  double total = cfg_.avionics_current_a;
  const double v_est = std::max(1.0, voltage_);
  for (int i = 0; i < kRotorCount; ++i) {
    const double w = s.rotor_omega[i];
    const double shaft_w = r.k_torque * w * w * w;
    current_[i] = shaft_w / cfg_.efficiency / v_est;
    total += current_[i];
  }
  total_current_ = total;
  voltage_ = open_circuit - cfg_.internal_resistance_ohm * total;
  used_ah_ += total * dt / 3600.0;
  average_power_w_ += (voltage_ * total - average_power_w_) * dt / kAveragePowerTauS;
}

dronecan::BatteryInfo EscModel::battery_info() const {
  dronecan::BatteryInfo m;
  const double full_wh = cfg_.capacity_ah * cfg_.cells * kNominalCellV;
  m.temperature = static_cast<float>(kAmbientK);
  m.voltage = static_cast<float>(voltage_);
  m.current = static_cast<float>(total_current_);
  m.average_power_10sec = static_cast<float>(average_power_w_);
  m.remaining_capacity_wh = static_cast<float>(full_wh * state_of_charge());
  m.full_charge_capacity_wh = static_cast<float>(full_wh);
  m.hours_to_full_charge = 0.0f;
  m.status_flags = dronecan::BatteryInfo::kFlagInUse;
  m.state_of_health_pct = dronecan::BatteryInfo::kStateOfHealthUnknown;
  m.state_of_charge_pct = static_cast<uint8_t>(std::lround(state_of_charge() * 100.0));
  m.state_of_charge_pct_stdev = 1;
  constexpr char kModel[] = "canopy-sitl";
  m.model_name_len = sizeof kModel - 1;
  for (std::size_t i = 0; i < m.model_name_len; ++i) m.model_name[i] = static_cast<uint8_t>(kModel[i]);
  return m;
}

dronecan::EscStatus EscModel::status(int i, const RigidState& s) const {
  dronecan::EscStatus m;
  m.error_count = errors_[i];
  m.voltage = static_cast<float>(voltage_);
  m.current = static_cast<float>(current_[i]);
  m.temperature = static_cast<float>(kAmbientK);
  m.rpm = static_cast<int32_t>(std::lround(s.rotor_omega[i] * 60.0 / (2.0 * kPi)));
  m.power_rating_pct = static_cast<uint8_t>(std::lround(demand_[i] * 100.0));
  m.esc_index = static_cast<uint8_t>(i);
  return m;
}

}  // namespace canopy::sitl

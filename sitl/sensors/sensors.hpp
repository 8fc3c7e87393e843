// sitl/sensors: the simulated CAN sensor nodes and ESCs. Turns the true airframe state into
// DroneCAN messages (IMU 1 kHz, magnetometer 100 Hz, rangefinder and optical flow 50 Hz) with
// white noise and bias random walk from a seeded generator, and models the four ESCs (RawCommand
// in, Status out, battery sag). Host-only; no I/O, no clock: time and state come in as arguments.
//
// Flow convention (matches firmware/estimation): integrals are equivalent body rotations about
// X and Y; flow_integral = rate_gyro_integral + (v_body_y, -v_body_x) * dt / range, so the
// compensated flow (flow - gyro) of a pure translation is (+v_y, -v_x) / range.
#pragma once

#include <array>
#include <cstdint>
#include <random>

#include "firmware/dronecan/dronecan.hpp"
#include "sitl/airframe/airframe.hpp"

namespace canopy::sitl {

// Node IDs on the SITL bus (TEAM.md shared contract).
inline constexpr uint8_t kNodeFlightController = 1;
inline constexpr uint8_t kNodeImu = 10;
inline constexpr uint8_t kNodeMag = 11;
inline constexpr uint8_t kNodeRange = 12;
inline constexpr uint8_t kNodeFlow = 13;
inline constexpr uint8_t kNodeRc = 14;
inline constexpr uint8_t kNodeEscBase = 20;

struct SensorNoise {
  double gyro_noise_rad_s = 0.003;         // white noise per sample (1 sigma)
  double gyro_bias_walk_rad_s_sqrt_s = 2e-4;
  double gyro_bias_initial_rad_s = 0.005;  // 1 sigma of the turn-on bias
  double accel_noise_m_s2 = 0.05;
  double accel_bias_walk_m_s2_sqrt_s = 2e-3;
  double accel_bias_initial_m_s2 = 0.05;
  double mag_noise_gauss = 0.003;
  double range_noise_m = 0.005;
  double flow_noise_rad_s = 0.005;          // on the flow rate, per sample
};

// Earth field at the sim origin (NED, gauss): mid-latitude, inclination ~64 deg, declination 0
// (magnetic north = true north, so the firmware heading and the true heading agree).
inline const Eigen::Vector3d kEarthFieldNedGauss{0.20, 0.0, 0.42};  // no declination

class SensorSuite {
 public:
  static constexpr uint64_t kImuPeriodUs = 1000;
  static constexpr uint64_t kMagPeriodUs = 10'000;
  static constexpr uint64_t kRangePeriodUs = 20'000;
  static constexpr uint64_t kFlowPeriodUs = 20'000;
  static constexpr double kRangeMinM = 0.05;
  static constexpr double kRangeMaxM = 12.0;
  static constexpr double kRangeFovRad = 0.05;
  static constexpr double kMaxFlowTiltCos = 0.5;   // beyond 60 deg tilt the flow is unusable

  SensorSuite(const SensorNoise& noise, uint64_t seed);
  // Called once per physics step with the state at its end (dt = 1 ms): accumulates the flow
  // and IMU integrals and advances the bias random walks.
  void accumulate(const RigidState& s, double dt_s);
  // Samples due at time t (call after accumulate()). Each resets its own integrals.
  dronecan::RawImu imu(const RigidState& s);
  dronecan::MagneticFieldStrength2 mag(const RigidState& s);
  dronecan::RangeMeasurement range(const RigidState& s);
  dronecan::FlowMeasurement flow(const RigidState& s);

  const Eigen::Vector3d& gyro_bias() const { return gyro_bias_; }
  // Distance along body +Z to the ground plane, or a negative number when it does not hit.
  static double ground_range(const RigidState& s);

 private:
  double gauss() { return normal_(rng_); }
  SensorNoise n_;
  std::mt19937_64 rng_;
  std::normal_distribution<double> normal_{0.0, 1.0};
  Eigen::Vector3d gyro_bias_{0, 0, 0};
  Eigen::Vector3d accel_bias_{0, 0, 0};
  // IMU integrals since the last imu() call.
  Eigen::Vector3d gyro_int_{0, 0, 0};
  Eigen::Vector3d accel_int_{0, 0, 0};
  double imu_dt_ = 0.0;
  Eigen::Vector3d gyro_latest_{0, 0, 0};
  Eigen::Vector3d accel_latest_{0, 0, 0};
  // Flow integrals since the last flow() call.
  std::array<double, 2> flow_int_{};
  std::array<double, 2> flow_gyro_int_{};
  double flow_dt_ = 0.0;
  int flow_bad_steps_ = 0;
  int flow_steps_ = 0;
};

// Battery + four ESCs. Command 0..8191 maps to motor demand u = cmd / 8191; negative commands
// (reverse) are not supported by this airframe: they count as an ESC error and mean stop.
// Like real DroneCAN ESCs, each stops its motor when no RawCommand has arrived for
// kCommandTimeoutUs (a lost bus must not leave the motors at the last command forever), and
// starts again with the next command.
struct EscConfig {
  double cells = 4;
  double cell_full_v = 4.2;
  double cell_empty_v = 3.3;
  double capacity_ah = 5.0;
  double internal_resistance_ohm = 0.02;
  double efficiency = 0.75;              // shaft power / electrical power
  double avionics_current_a = 0.5;
};
// The pack of an airframe file (sitl/airframe BatteryConfig).
EscConfig esc_config(const BatteryConfig& battery);

inline constexpr uint8_t kNodeBattery = 16;            // the pack's monitor (BatteryInfo)
inline constexpr uint64_t kBatteryInfoPeriodUs = 100'000;   // 10 Hz

class EscModel {
 public:
  static constexpr uint64_t kCommandTimeoutUs = 200'000;
  static constexpr double kNominalCellV = 3.7;          // Wh figures of BatteryInfo
  static constexpr double kAveragePowerTauS = 10.0;     // average_power_10sec

  explicit EscModel(const EscConfig& cfg) : cfg_(cfg) {}
  // Applies a received RawCommand; returns the motor demands in [0, 1].
  std::array<double, kRotorCount> apply(const dronecan::EscRawCommand& cmd);
  // The command timeout expired: every motor stops (counted per ESC as a timeout).
  std::array<double, kRotorCount> command_timeout();
  // Integrates the battery over dt with the rotors' shaft power.
  void update(const RigidState& s, const RotorConstants& r, double dt_s);
  // --fault battery-sag: from now on every cell's open-circuit voltage is v_per_cell (a failing
  // cell group); the charge counter (state of charge) goes on as before.
  void sag_to(double v_per_cell) { sag_v_per_cell_ = v_per_cell; }
  dronecan::EscStatus status(int esc_index, const RigidState& s) const;
  dronecan::BatteryInfo battery_info() const;
  double voltage() const { return voltage_; }
  double total_current() const { return total_current_; }
  uint32_t error_count(int esc) const { return errors_[esc]; }
  uint64_t timeouts() const { return timeouts_; }
  double used_ah() const { return used_ah_; }
  double state_of_charge() const;

 private:
  EscConfig cfg_;
  std::array<double, kRotorCount> demand_{};
  std::array<double, kRotorCount> current_{};
  std::array<uint32_t, kRotorCount> errors_{};
  double voltage_ = 16.8;
  double total_current_ = 0.0;
  double used_ah_ = 0.0;
  double average_power_w_ = 0.0;
  double sag_v_per_cell_ = -1.0;   // < 0: no sag
  bool timed_out_ = false;
  uint64_t timeouts_ = 0;
};

}  // namespace canopy::sitl

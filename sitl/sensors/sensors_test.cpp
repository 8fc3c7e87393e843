#include <gtest/gtest.h>

#include <cmath>

#include "sitl/sensors/sensors.hpp"

namespace canopy::sitl {
namespace {

SensorNoise quiet() {
  SensorNoise n;
  n.gyro_noise_rad_s = n.gyro_bias_walk_rad_s_sqrt_s = n.gyro_bias_initial_rad_s = 0;
  n.accel_noise_m_s2 = n.accel_bias_walk_m_s2_sqrt_s = n.accel_bias_initial_m_s2 = 0;
  n.mag_noise_gauss = n.range_noise_m = n.flow_noise_rad_s = 0;
  return n;
}

RigidState hovering(double height) {
  RigidState s;
  s.position_ned = {0, 0, -height};
  s.specific_force_body = {0, 0, -9.80665};
  s.time_us = 5000;
  return s;
}

TEST(Sensors, ImuReportsRatesForceAndIntegralsOverTheInterval) {
  SensorSuite ss(quiet(), 1);
  RigidState s = hovering(2);
  s.angular_velocity_body = {0.1, -0.2, 0.3};
  for (int i = 0; i < 1; ++i) ss.accumulate(s, 0.001);
  const dronecan::RawImu m = ss.imu(s);
  EXPECT_EQ(m.timestamp_us, 5000u);
  EXPECT_FLOAT_EQ(m.integration_interval_s, 0.001f);
  EXPECT_FLOAT_EQ(m.rate_gyro_latest[1], -0.2f);
  EXPECT_FLOAT_EQ(m.accelerometer_latest[2], -9.80665f);
  EXPECT_NEAR(m.rate_gyro_integral[2], 0.0003, 1e-9);
  const dronecan::RawImu again = ss.imu(s);
  EXPECT_FLOAT_EQ(again.integration_interval_s, 0.0f) << "integrals reset per sample";
}

TEST(Sensors, NoiseAndBiasAreSeededAndPresent) {
  SensorSuite a(SensorNoise{}, 3), b(SensorNoise{}, 3), c(SensorNoise{}, 4);
  const RigidState s = hovering(2);
  double diff_ab = 0, diff_ac = 0;
  for (int i = 0; i < 100; ++i) {
    a.accumulate(s, 0.001);
    b.accumulate(s, 0.001);
    c.accumulate(s, 0.001);
    const auto ma = a.imu(s), mb = b.imu(s), mc = c.imu(s);
    diff_ab += std::abs(ma.rate_gyro_latest[0] - mb.rate_gyro_latest[0]);
    diff_ac += std::abs(ma.rate_gyro_latest[0] - mc.rate_gyro_latest[0]);
  }
  EXPECT_EQ(diff_ab, 0.0);
  EXPECT_GT(diff_ac, 0.0);
  EXPECT_GT(a.gyro_bias().norm(), 0.0);
}

TEST(Sensors, RangefinderReadsHeightOverCosTiltAndFlagsOutOfRange) {
  SensorSuite ss(quiet(), 1);
  RigidState s = hovering(2.0);
  EXPECT_NEAR(ss.range(s).range, 2.0, 1e-3);
  EXPECT_EQ(ss.range(s).reading_type, dronecan::RangeMeasurement::kReadingValid);
  s.attitude = Eigen::Quaterniond(Eigen::AngleAxisd(0.3, Eigen::Vector3d::UnitX()));
  EXPECT_NEAR(ss.range(s).range, 2.0 / std::cos(0.3), 1e-3);
  s.position_ned.z() = -20.0;
  EXPECT_EQ(ss.range(s).reading_type, dronecan::RangeMeasurement::kReadingTooFar);
  s.position_ned.z() = -0.01;
  EXPECT_EQ(ss.range(s).reading_type, dronecan::RangeMeasurement::kReadingTooClose);
}

TEST(Sensors, FlowOfForwardTranslationMatchesEstimatorConvention) {
  SensorSuite ss(quiet(), 1);
  RigidState s = hovering(2.0);
  s.velocity_ned = {1.0, 0.5, 0.0};
  for (int i = 0; i < 20; ++i) ss.accumulate(s, 0.001);
  const dronecan::FlowMeasurement f = ss.flow(s);
  EXPECT_NEAR(f.integration_interval, 0.02, 1e-6);
  // compensated flow = (+v_y, -v_x) / range
  EXPECT_NEAR((f.flow_integral[0] - f.rate_gyro_integral[0]) / 0.02, 0.5 / 2.0, 1e-4);
  EXPECT_NEAR((f.flow_integral[1] - f.rate_gyro_integral[1]) / 0.02, -1.0 / 2.0, 1e-4);
  EXPECT_EQ(f.quality, 255);
}

TEST(Sensors, FlowOfPureRotationEqualsItsGyroIntegral) {
  SensorSuite ss(quiet(), 1);
  RigidState s = hovering(2.0);
  s.angular_velocity_body = {0.4, -0.3, 0.0};
  for (int i = 0; i < 20; ++i) ss.accumulate(s, 0.001);
  const dronecan::FlowMeasurement f = ss.flow(s);
  EXPECT_NEAR(f.flow_integral[0], f.rate_gyro_integral[0], 1e-7);
  EXPECT_NEAR(f.flow_integral[1], f.rate_gyro_integral[1], 1e-7);
}

TEST(Sensors, FlowOnTheGroundHasNoQuality) {
  SensorSuite ss(quiet(), 1);
  RigidState s = hovering(0.01);
  for (int i = 0; i < 20; ++i) ss.accumulate(s, 0.001);
  EXPECT_EQ(ss.flow(s).quality, 0);
}

TEST(Sensors, MagnetometerRotatesEarthFieldIntoBody) {
  SensorSuite ss(quiet(), 1);
  RigidState s = hovering(1);
  s.attitude = Eigen::Quaterniond(Eigen::AngleAxisd(3.14159265358979 / 2, Eigen::Vector3d::UnitZ()));
  const auto m = ss.mag(s);
  // Facing east: the north component appears on body -Y.
  EXPECT_NEAR(m.magnetic_field_ga[1], -kEarthFieldNedGauss.x(), 1e-3);
  EXPECT_NEAR(m.magnetic_field_ga[2], kEarthFieldNedGauss.z(), 1e-3);
}

TEST(Esc, CommandsMapToDemandsAndReverseCountsAsError) {
  EscModel esc(EscConfig{});
  dronecan::EscRawCommand c;
  c.count = 4;
  c.cmd = {8191, 4096, 0, -100};
  const auto u = esc.apply(c);
  EXPECT_DOUBLE_EQ(u[0], 1.0);
  EXPECT_NEAR(u[1], 0.5, 1e-3);
  EXPECT_DOUBLE_EQ(u[2], 0.0);
  EXPECT_DOUBLE_EQ(u[3], 0.0);
  EXPECT_EQ(esc.error_count(3), 1u);
  EXPECT_EQ(esc.error_count(0), 0u);
  c.count = 2;
  esc.apply(c);
  EXPECT_EQ(esc.error_count(2), 1u) << "a command too short for ESC 2 is an error";
}

TEST(Esc, SpinningRotorsDrawCurrentAndSagVoltage) {
  EscModel esc(EscConfig{});
  const RotorConstants r = rotor_constants(AirframeConfig{});
  RigidState s;
  esc.update(s, r, 0.001);
  const double idle_v = esc.voltage();
  s.rotor_omega = {r.omega_max * 0.77, r.omega_max * 0.77, r.omega_max * 0.77, r.omega_max * 0.77};
  for (int i = 0; i < 10; ++i) esc.update(s, r, 0.001);
  EXPECT_GT(esc.total_current(), 5.0);
  EXPECT_LT(esc.total_current(), 40.0);
  EXPECT_LT(esc.voltage(), idle_v);
  const auto st = esc.status(1, s);
  EXPECT_EQ(st.esc_index, 1);
  EXPECT_NEAR(st.rpm, 0.77 * 6396.667, 2.0);
  EXPECT_GT(st.current, 1.0f);
}

TEST(Battery, DefaultPackEndsATenMinuteHoverFarAboveTheLowThreshold) {
  // The default airframe hovers near 0.58 of full thrust (omega ~ 0.77 omega_max).
  const AirframeConfig af;
  EscModel esc(esc_config(af.battery));
  const RotorConstants r = rotor_constants(af);
  RigidState s;
  s.rotor_omega.fill(r.omega_max * 0.77);
  for (int i = 0; i < 600'000; ++i) esc.update(s, r, 0.001);   // 10 minutes
  const double per_cell = esc.voltage() / af.battery.cells;
  EXPECT_GT(per_cell, 3.8) << "a nominal 10-minute flight must end far above 3.5 V per cell";
  EXPECT_LT(per_cell, 4.1) << "the charge used shows";
  EXPECT_GT(esc.used_ah(), 0.5);
  EXPECT_LT(esc.used_ah(), 2.0);
  const dronecan::BatteryInfo b = esc.battery_info();
  EXPECT_NEAR(b.voltage, esc.voltage(), 1e-3);
  EXPECT_NEAR(b.current, esc.total_current(), 1e-3);
  EXPECT_NEAR(b.state_of_charge_pct, 100.0 * (1.0 - esc.used_ah() / 5.0), 0.6);
  EXPECT_NEAR(b.full_charge_capacity_wh, 5.0 * 4 * 3.7, 1e-3);
  EXPECT_GT(b.average_power_10sec, 50.0f);
}

TEST(Battery, VoltageFallsWithChargeUsedAndWithCurrent) {
  BatteryConfig bc;
  bc.cells = 3;
  bc.capacity_mah = 1000;
  bc.internal_resistance_ohm = 0.1;
  EscModel esc(esc_config(bc));
  const RotorConstants r = rotor_constants(AirframeConfig{});
  RigidState s;
  esc.update(s, r, 0.001);
  EXPECT_NEAR(esc.voltage(), 3 * 4.2 - 0.1 * 0.5, 1e-3) << "full, avionics current only";
  s.rotor_omega.fill(r.omega_max);
  esc.update(s, r, 0.001);
  const double loaded = esc.voltage();
  EXPECT_LT(loaded, 3 * 4.2 - 0.1 * 10.0) << "full throttle draws more than 10 A and sags";
  for (int i = 0; i < 60'000; ++i) esc.update(s, r, 0.001);
  EXPECT_LT(esc.voltage(), loaded - 0.3) << "a minute at full throttle uses charge";
  s.rotor_omega.fill(0.0);
  esc.update(s, r, 0.001);
  EXPECT_GT(esc.voltage(), loaded - 0.3) << "the sag recovers when the load goes";
}

TEST(Battery, SagFaultSetsTheCellVoltage) {
  EscModel esc(EscConfig{});
  const RotorConstants r = rotor_constants(AirframeConfig{});
  RigidState s;
  esc.sag_to(3.2);
  esc.update(s, r, 0.001);
  EXPECT_NEAR(esc.voltage(), 4 * 3.2 - 0.02 * 0.5, 1e-3);
  EXPECT_EQ(esc.battery_info().state_of_charge_pct, 100) << "the charge counter does not see a sagging cell";
}

TEST(Esc, CommandTimeoutStopsEveryMotorUntilTheNextCommand) {
  EscModel esc(EscConfig{});
  dronecan::EscRawCommand c;
  c.count = 4;
  c.cmd = {4096, 4096, 4096, 4096};
  esc.apply(c);
  const auto u = esc.command_timeout();
  for (double d : u) EXPECT_EQ(d, 0.0);
  esc.command_timeout();
  EXPECT_EQ(esc.timeouts(), 1u) << "one timeout, however many steps it lasts";
  EXPECT_NEAR(esc.apply(c)[0], 0.5, 1e-3) << "starts again with the next command";
}

}  // namespace
}  // namespace canopy::sitl

// The flight stages one at a time: each gets its inputs as the wiring would read them from the
// topics and its outputs are checked as messages.
#include <gtest/gtest.h>

#include <cmath>
#include <cstring>

#include "firmware/stages/attitude/attitude.hpp"
#include "firmware/stages/estimator/estimator.hpp"
#include "firmware/stages/imu_filter/imu_filter.hpp"
#include "firmware/stages/mixer/mixer.hpp"
#include "firmware/stages/mode_manager/mode_manager.hpp"
#include "firmware/stages/network/network.hpp"
#include "firmware/stages/position/position.hpp"
#include "firmware/stages/rate/rate.hpp"

namespace {
using namespace canopy;
using namespace canopy::stages;

constexpr float kG = 9.80665f;

hal::ImuSample level_sample(uint64_t t_us, float gyro_x = 0.0f) {
  hal::ImuSample s;
  s.timestamp_us = t_us;
  s.gyro_rad_s = {gyro_x, 0.0f, 0.0f};
  s.accel_m_s2 = {0.0f, 0.0f, -kG};
  return s;
}

// ---- imu_filter ----
topics::SensorsStatusImu status_of(const ImuFilter& f, uint64_t now_us) {
  topics::SensorsStatusImu st{};
  f.status(now_us, st);
  return st;
}

TEST(ImuFilterStage, WritesTheSampleOnlyWhenItIsNew) {
  // The flight core passes the topic's own copy: anything but kNew must leave it as it was.
  ImuFilter f;
  topics::SensorCombined sc{};
  ASSERT_EQ(f.update(hal::ReadStatus::kNew, level_sample(1000), 1000, false, sc), ImuEvent::kNew);
  const topics::SensorCombined before = sc;
  EXPECT_EQ(f.update(hal::ReadStatus::kNoData, level_sample(2000, 0.3f), 2000, false, sc), ImuEvent::kNone);
  EXPECT_EQ(f.update(hal::ReadStatus::kFault, level_sample(3000, 0.3f), 3000, false, sc), ImuEvent::kFault);
  EXPECT_EQ(f.update(hal::ReadStatus::kNew, level_sample(4000, NAN), 4000, false, sc), ImuEvent::kRejected);
  EXPECT_EQ(std::memcmp(&before, &sc, sizeof sc), 0);
}

TEST(ImuFilterStage, FirstSampleHasNoTimeStepThenTheSampleInterval) {
  ImuFilter f;
  topics::SensorCombined sc{};
  ASSERT_EQ(f.update(hal::ReadStatus::kNew, level_sample(1000), 1000, false, sc), ImuEvent::kNew);
  EXPECT_EQ(sc.gyro_integral_dt, 0u);
  ASSERT_EQ(f.update(hal::ReadStatus::kNew, level_sample(2000), 2000, false, sc), ImuEvent::kNew);
  EXPECT_EQ(sc.gyro_integral_dt, 1000u);
  EXPECT_EQ(sc.timestamp, 2000u);
  EXPECT_FLOAT_EQ(sc.accelerometer_m_s2[2], -kG);
}

TEST(ImuFilterStage, FaultMakesItUnhealthyAndNonFiniteIsRejected) {
  ImuFilter f;
  topics::SensorCombined sc{};
  EXPECT_EQ(f.update(hal::ReadStatus::kNoData, level_sample(1000), 1000, false, sc), ImuEvent::kNone);
  EXPECT_EQ(status_of(f, 1000).last_sample_us, UINT64_MAX);
  ASSERT_EQ(f.update(hal::ReadStatus::kNew, level_sample(1000), 1000, false, sc), ImuEvent::kNew);
  EXPECT_TRUE(status_of(f, 1000).healthy);
  EXPECT_EQ(f.update(hal::ReadStatus::kFault, level_sample(2000), 2000, false, sc), ImuEvent::kFault);
  EXPECT_FALSE(status_of(f, 2000).healthy);
  EXPECT_EQ(status_of(f, 2000).last_sample_us, 1000u);
  EXPECT_EQ(f.update(hal::ReadStatus::kNew, level_sample(3000, NAN), 3000, false, sc),
            ImuEvent::kRejected);
}

TEST(ImuFilterStage, CalibratesTheBiasWhileDisarmedAndRemovesIt) {
  ImuFilter f;
  f.configure(ImuFilterParams{100}, 1000);   // 100 ms at 1 kHz: 100 samples
  topics::SensorCombined sc{};
  for (uint64_t k = 1; k <= 100; ++k) {
    f.update(hal::ReadStatus::kNew, level_sample(k * 1000, 0.02f), k * 1000, false, sc);
  }
  ASSERT_TRUE(status_of(f, 0).calibrated);
  f.update(hal::ReadStatus::kNew, level_sample(101'000, 0.52f), 101'000, true, sc);
  EXPECT_NEAR(sc.gyro_rad[0], 0.5f, 1e-6f);
}

TEST(ImuFilterStage, DoesNotCalibrateWhileArmed) {
  ImuFilter f;
  f.configure(ImuFilterParams{100}, 1000);
  topics::SensorCombined sc{};
  for (uint64_t k = 1; k <= 200; ++k) {
    f.update(hal::ReadStatus::kNew, level_sample(k * 1000, 0.02f), k * 1000, true, sc);
  }
  EXPECT_FALSE(status_of(f, 0).calibrated);
}

// ---- estimator ----
TEST(EstimatorStage, IntegratesFromTheSecondSampleAndPublishesAValidAttitude) {
  Estimator e;
  topics::SensorCombined sc{};
  sc.accelerometer_m_s2[2] = -kG;
  sc.timestamp = 1000;
  EXPECT_FALSE(e.update_imu(sc, false));   // no time step yet
  bool valid = false;
  for (uint64_t k = 2; k < 5000 && !valid; ++k) {
    sc.timestamp = k * 1000;
    sc.gyro_integral_dt = 1000;
    ASSERT_TRUE(e.update_imu(sc, false));
    topics::VehicleAttitude att{};
    e.attitude(sc.timestamp, att);
    valid = att.valid;
  }
  EXPECT_TRUE(valid) << "level and still: valid after the fast convergence";
  topics::VehicleAttitude a{};
  e.attitude(7, a);
  EXPECT_EQ(a.timestamp, 7u);
  EXPECT_NEAR(std::fabs(a.q[0]), 1.0f, 1e-3f);
  topics::VehicleLocalPosition p{};
  p.xy_valid = true;   // every field is written
  e.local_position(0, p);
  EXPECT_FALSE(p.xy_valid);
  topics::VehicleAngularVelocity w{};
  w.xyz[2] = 9.0f;
  e.angular_velocity(8, w);
  EXPECT_EQ(w.timestamp, 8u);
  EXPECT_LT(std::fabs(w.xyz[2]), 0.1f);   // level and still
}

TEST(EstimatorStage, RangeHeightIsTiltCorrectedAndItsRateFiltered) {
  Estimator e;
  EXPECT_FALSE(e.range_valid());
  hal::RangeSample r;
  r.valid = true;
  r.range_m = 1.0f;
  r.timestamp_us = 100'000;
  e.update_range(r, 100'000);
  ASSERT_TRUE(e.range_valid());
  r.range_m = 1.1f;
  e.update_range(r, 200'000);   // +0.1 m in 0.1 s: 1 m/s, low-passed
  const topics::RangeHeight h = e.range_height();
  EXPECT_EQ(h.timestamp, 200'000u);
  EXPECT_NEAR(h.height, 1.1f, 1e-6f);
  EXPECT_NEAR(h.climb_rate, Estimator::kRangeClimbFilter * 1.0f, 1e-4f);
}

// ---- rate ----
RateInput armed_flying() {
  RateInput in;
  in.now_us = 1000;
  in.armed = true;
  in.flying = true;
  in.imu_new = true;
  in.dt_us = 1000;
  in.collective = 0.5f;
  return in;
}

TEST(RateStage, DisarmedStopsTheMotors) {
  RateStage r;
  RateInput in = armed_flying();
  in.armed = false;
  topics::VehicleTorqueSetpoint out{};
  ASSERT_TRUE(r.update(in, out));
  EXPECT_EQ(out.kind, static_cast<uint8_t>(topics::TorqueKind::kStop));
}

TEST(RateStage, NoNewSampleNoNewSetpoint) {
  RateStage r;
  RateInput in = armed_flying();
  in.imu_new = false;
  topics::VehicleTorqueSetpoint out{};
  out.thrust = 0.25f;   // the topic's last setpoint, which must stay as it was
  out.kind = static_cast<uint8_t>(topics::TorqueKind::kEqualMotors);
  const topics::VehicleTorqueSetpoint before = out;
  EXPECT_FALSE(r.update(in, out));
  EXPECT_EQ(std::memcmp(&before, &out, sizeof out), 0);
}

TEST(RateStage, RateErrorGivesTorqueOfTheRightSign) {
  RateStage r;
  ASSERT_TRUE(r.configure(RateParams{}, 1000, 0.55f));
  RateInput in = armed_flying();
  in.rate_sp = math::Vec3<float>(1.0f, 0.0f, 0.0f);   // roll right wanted, gyro still
  topics::VehicleTorqueSetpoint out{};
  ASSERT_TRUE(r.update(in, out));
  EXPECT_EQ(out.kind, static_cast<uint8_t>(topics::TorqueKind::kMix));
  EXPECT_GT(out.xyz[0], 0.0f);
  EXPECT_FLOAT_EQ(out.thrust, 0.5f);
}

TEST(RateStage, ImuLossDescendsOnEqualMotorsFromTheLearnedHover) {
  RateStage r;
  RateParams p;
  p.fs_descend = 0.8f;
  ASSERT_TRUE(r.configure(p, 1000, 0.55f));
  RateInput in = armed_flying();
  in.imu_lost = true;
  topics::VehicleTorqueSetpoint out{};
  ASSERT_TRUE(r.update(in, out));
  EXPECT_EQ(out.kind, static_cast<uint8_t>(topics::TorqueKind::kEqualMotors));
  EXPECT_FLOAT_EQ(out.thrust, 0.55f * 0.8f);   // hover_thr before one is learned
  in.hover_learned = 0.5f;
  r.update(in, out);
  EXPECT_FLOAT_EQ(out.thrust, 0.5f * 0.8f);
  // A fresh rangefinder: a descent rate held around the hover, within its bounds.
  in.range_fresh = true;
  in.range_height_m = 10.0f;    // high: the fastest descent
  in.range_climb_m_s = 0.0f;    // not sinking yet: less than hover
  r.update(in, out);
  EXPECT_LT(out.thrust, 0.5f);
  EXPECT_GE(out.thrust, RateStage::kFsMinFraction * 0.5f);
}

// ---- mixer ----
TEST(MixerStage, StopZeroesAndTheIdleFloorHoldsWhileArmed) {
  MixerStage m;
  m.configure(MixerParams{true, 0.1f});
  topics::VehicleTorqueSetpoint sp{};
  sp.kind = static_cast<uint8_t>(topics::TorqueKind::kStop);
  m.mix(sp);
  const hal::MotorCommand armed = m.command(5, true);
  for (std::size_t i = 0; i < 4; ++i) EXPECT_FLOAT_EQ(armed.output[i], 0.1f);
  const hal::MotorCommand disarmed = m.command(5, false);
  for (std::size_t i = 0; i < 4; ++i) EXPECT_FLOAT_EQ(disarmed.output[i], 0.0f);
  EXPECT_FALSE(disarmed.armed);
}

TEST(MixerStage, RollTorqueSpeedsUpTheLeftMotors) {
  MixerStage m;
  m.configure(MixerParams{true, 0.0f});
  topics::VehicleTorqueSetpoint sp{};
  sp.kind = static_cast<uint8_t>(topics::TorqueKind::kMix);
  sp.thrust = 0.5f;
  sp.xyz[0] = 0.1f;
  EXPECT_FALSE(m.mix(sp));
  EXPECT_FALSE(m.allocator_status(7).saturated);
  EXPECT_EQ(m.allocator_status(7).timestamp, 7u);
  const hal::MotorCommand c = m.command(5, true);
  // Quad-X (design note): PWM1 and PWM4 get +roll, PWM2 and PWM3 -roll.
  EXPECT_GT(c.output[0], c.output[1]);
  EXPECT_GT(c.output[3], c.output[2]);
  topics::ActuatorMotors a{};
  a.count = 99;   // every field is written
  a.control[7] = 9.0f;
  m.actuator_motors(c, a);
  EXPECT_EQ(a.count, 4);
  EXPECT_FLOAT_EQ(a.control[0], c.output[0]);
  EXPECT_EQ(a.control[7], 0.0f);
  EXPECT_EQ(a.timestamp, 5u);
  EXPECT_TRUE(a.armed);
}

// ---- mode manager + attitude ----
ModeInput disarmed_angle() {
  ModeInput in;
  in.now_us = 2000;
  in.dt_s = 0.002f;
  in.vehicle.mode = vehicle::Mode::kAngle;
  in.position.position_ned_m = math::Vec3<float>(1.0f, 2.0f, -3.0f);
  in.position.height_agl_m = 3.0f;
  return in;
}

TEST(ModeManagerStage, ArmingCapturesTheHoldTargetsAndTheHome) {
  ModeManager m;
  ModeOutput out;
  ModeInput in = disarmed_angle();
  m.update(in, out);
  EXPECT_FALSE(out.captured);
  EXPECT_TRUE(out.attitude.rates_direct) << "disarmed: zero rates, no attitude loop";
  in.vehicle.state = vehicle::ArmState::kLanded;
  m.update(in, out);
  ASSERT_TRUE(out.captured);
  EXPECT_EQ(out.capture.arm_count, 1u);
  EXPECT_EQ(out.capture.mode_count, 0u);
  EXPECT_FLOAT_EQ(out.capture.home_x, 1.0f);
  EXPECT_FLOAT_EQ(out.capture.height, 3.0f);
  in.vehicle.mode = vehicle::Mode::kAltitudeHold;
  in.position.position_ned_m.x() = 5.0f;
  m.update(in, out);
  ASSERT_TRUE(out.captured);
  EXPECT_EQ(out.capture.mode_count, 1u);
  EXPECT_FLOAT_EQ(out.capture.x, 5.0f);
  EXPECT_FLOAT_EQ(out.capture.home_x, 1.0f) << "home stays where it armed";
}

TEST(ModeManagerStage, RateModeGivesShapedRatesDirectly) {
  ModeManager m;
  ModeManagerParams p;
  p.rate_expo = 0.0f;
  p.rate_max_rp_dps = 100.0f;
  m.configure(p, 0.55f, 0.85f);
  ModeInput in = disarmed_angle();
  in.vehicle.state = vehicle::ArmState::kFlying;
  in.vehicle.mode = vehicle::Mode::kRate;
  in.sticks.roll = 0.5f;
  in.sticks.throttle = 0.6f;
  ModeOutput out;
  m.update(in, out);
  ASSERT_TRUE(out.attitude.rates_direct);
  EXPECT_NEAR(out.rates.roll, 50.0f * kDegToRad, 1e-5f);
  EXPECT_FLOAT_EQ(out.rates.thrust, 0.6f);
  EXPECT_FLOAT_EQ(m.collective(), 0.6f);
}

TEST(ModeManagerStage, OuterSetpointCountsOnlyAfterTheLatestCapture) {
  ModeManager m;
  ModeInput in = disarmed_angle();
  in.vehicle.state = vehicle::ArmState::kFlying;
  in.vehicle.mode = vehicle::Mode::kAltitudeHold;
  in.sticks.throttle = 0.2f;
  ModeOutput out;
  m.update(in, out);   // arming + mode change: capture 1
  ASSERT_TRUE(out.captured);
  in.outer.valid = true;
  in.outer.thrust = 0.47f;
  in.outer.reset_count = 0;   // computed before the capture: stale
  m.update(in, out);
  EXPECT_FLOAT_EQ(out.attitude.thrust, 0.2f) << "stale outer setpoint ignored: the stick";
  in.outer.reset_count = 1;
  m.update(in, out);
  EXPECT_FLOAT_EQ(out.attitude.thrust, 0.47f);
  EXPECT_FALSE(out.attitude.rates_direct);
}

TEST(AttitudeStage, TiltErrorGivesARateTowardsTheTarget) {
  AttitudeStage a;
  ASSERT_TRUE(a.configure(AttitudeParams{}, 200.0f));
  topics::VehicleAttitudeSetpoint sp{};
  store(math::quat_from_euler(0.2f, 0.0f, 0.0f), sp.q_d);
  sp.thrust = 0.4f;
  const topics::VehicleRatesSetpoint r = a.update(7, math::Quat<float>::Identity(), sp);
  EXPECT_GT(r.roll, 0.0f);
  EXPECT_NEAR(r.pitch, 0.0f, 1e-6f);
  EXPECT_FLOAT_EQ(r.thrust, 0.4f);
  EXPECT_EQ(r.timestamp, 7u);
}

// ---- position ----
PositionInput hovering_althold() {
  PositionInput in;
  in.now_us = 10'000;
  in.dt_us = 10'000;
  in.vehicle.state = vehicle::ArmState::kFlying;
  in.vehicle.mode = vehicle::Mode::kAltitudeHold;
  in.position.z_valid = true;
  in.position.height_agl_m = 2.0f;
  in.sticks.throttle = 0.5f;   // centre: hold
  in.collective = 0.5f;
  return in;
}

TEST(PositionStage, AltitudeHoldBelowTheCapturedHeightClimbs) {
  PositionStage p;
  ASSERT_TRUE(p.configure(PositionParams{}));
  PositionInput in = hovering_althold();
  in.capture_new = true;
  in.capture.arm_count = 1;
  in.capture.height = 3.0f;   // captured 1 m higher than the vehicle now is
  in.capture_generation = 1;
  const topics::OuterLoopSetpoint o = p.update(in);
  EXPECT_TRUE(o.valid);
  EXPECT_EQ(o.reset_count, 1u);
  EXPECT_GT(o.thrust, PositionParams{}.hover_thr);
  EXPECT_FALSE(o.yaw_overridden);
}

TEST(PositionStage, LearnsTheHoverOnlyOffTheGround) {
  PositionStage p;
  ASSERT_TRUE(p.configure(PositionParams{}));
  PositionInput in = hovering_althold();
  in.position.height_agl_m = 0.05f;   // flying (by the state machine) but still on the ground
  for (int i = 0; i < 50; ++i) p.update(in);
  EXPECT_FALSE(p.airborne());
  EXPECT_FALSE(p.hover_updated());
  EXPECT_FLOAT_EQ(p.hover(0).hover_thrust, PositionParams{}.hover_thr);
}

TEST(PositionStage, LearnsAHeavyAirframesHoverAndFliesItAsTheFeedForward) {
  // Steady hover at collective 0.84 (a 1.4 kg quad on the default motors): the estimate leaves
  // hover_thr (0.55) for the truth within a few seconds; the altitude loop's collective does
  // not jump as the estimate moves (its integrator is rescaled to the new feed-forward).
  PositionStage p;
  ASSERT_TRUE(p.configure(PositionParams{}));
  PositionInput in = hovering_althold();
  in.collective = 0.84f;
  in.capture_new = true;
  in.capture.arm_count = 1;
  in.capture.height = 2.0f;
  in.capture_generation = 1;
  float prev = p.update(in).thrust, max_jump = 0.0f;
  in.capture_new = false;
  for (int i = 0; i < 500; ++i) {   // 5 s at 100 Hz
    in.now_us += in.dt_us;
    const float t = p.update(in).thrust;
    max_jump = std::max(max_jump, std::fabs(t - prev));
    prev = t;
  }
  EXPECT_TRUE(p.airborne());
  EXPECT_NEAR(p.hover(0).hover_thrust, 0.84f, 0.02f);
  EXPECT_TRUE(p.hover(0).valid);
  EXPECT_LT(max_jump, 0.01f);
  // Climbing but not accelerating: the estimate holds.
  const float before = p.hover(0).hover_thrust;
  in.position.velocity_ned_m_s.z() = -1.0f;
  for (int i = 0; i < 100; ++i) p.update(in);
  EXPECT_NEAR(p.hover(0).hover_thrust, before, 0.01f);
}

TEST(PositionStage, RearmingStartsTheHoverFromTheParameterAgain) {
  PositionStage p;
  ASSERT_TRUE(p.configure(PositionParams{}));
  PositionInput in = hovering_althold();
  in.collective = 0.8f;
  for (int i = 0; i < 300; ++i) p.update(in);
  ASSERT_GT(p.hover(0).hover_thrust, 0.7f);
  in.capture_new = true;
  in.capture.arm_count = 2;
  in.capture_generation = 2;
  in.vehicle.state = vehicle::ArmState::kLanded;
  p.update(in);
  EXPECT_FLOAT_EQ(p.hover(0).hover_thrust, PositionParams{}.hover_thr);
  EXPECT_FALSE(p.airborne());
}

TEST(PositionStage, WantsTheGuidanceOnlyInAutonomousModeWithAPosition) {
  PositionInput in = hovering_althold();
  in.vehicle.mode = vehicle::Mode::kAutonomous;
  EXPECT_FALSE(PositionStage::wants_guidance(in)) << "no horizontal estimate";
  in.position.xy_valid = true;
  EXPECT_TRUE(PositionStage::wants_guidance(in));
  in.vehicle.action = vehicle::FailsafeAction::kLand;
  EXPECT_FALSE(PositionStage::wants_guidance(in));
}

TEST(PositionStage, AutonomyHandsItsYawTargetToTheModeManager) {
  PositionStage p;
  PositionInput in = hovering_althold();
  in.vehicle.mode = vehicle::Mode::kAutonomous;
  in.position.xy_valid = true;
  autonomy::Setpoint sp;
  sp.yaw_rad = 2.0f;           // far from the current yaw (0): led by at most 0.5 rad
  sp.yaw_rate_rad_s = 0.3f;
  in.guidance = &sp;
  const topics::OuterLoopSetpoint o = p.update(in);
  EXPECT_TRUE(o.yaw_overridden);
  EXPECT_NEAR(o.yaw_override, PositionStage::kYawSetpointLeadMaxRad, 1e-6f);
  EXPECT_FLOAT_EQ(o.yaw_rate_ff, 0.3f);
}

// ---- network ----
TEST(NetworkStage, WithoutACameraEverySliceEndsTheJob) {
  NetworkStage n;
  topics::NetworkOutput out{};
  bool inferred = true;
  EXPECT_TRUE(n.slice(0, NetworkDevices{}, true, autonomy::VehicleState{}, out, &inferred));
  EXPECT_FALSE(inferred);
  EXPECT_EQ(n.status().frames.value, 0u);
}

TEST(NetworkStage, HoldsWithoutAnOutputAndRefusesAnEmptyBand) {
  NetworkStage n;
  ASSERT_TRUE(n.configure(NetworkParams{}));
  autonomy::VehicleState st;
  st.valid = true;
  st.height_agl_m = 4.0f;
  topics::GuidanceSetpoint g{};
  const autonomy::Setpoint sp = n.setpoint(1000, st, g);
  EXPECT_TRUE(sp.hold);
  EXPECT_TRUE(g.holding);
  EXPECT_TRUE(n.status().holding);
  NetworkParams bad;
  bad.h_min = 5.0f;
  bad.h_max = 4.0f;
  EXPECT_FALSE(n.configure(bad));
}
}  // namespace

// Vehicle: arming, pre-arm refusals, modes, failsafes and landing, driven tick by tick with
// time passed in.
#include "firmware/vehicle/vehicle.hpp"

#include <gtest/gtest.h>

#include <cstring>

namespace {
using namespace canopy::vehicle;

constexpr uint64_t kTickUs = 2000;  // 500 Hz

// A healthy vehicle on the ground, RC link fresh, sticks centred, throttle down.
class VehicleTest : public ::testing::Test {
 protected:
  void SetUp() override {
    in.now_us = 1'000'000;
    in.imu_last_us = in.now_us;
    in.rc_last_us = in.now_us;
    in.imu_healthy = true;
    in.calibrated = true;
    in.params_valid = true;
    in.attitude_valid = true;
    in.altitude_valid = true;
    in.position_valid = true;
    in.altitude_m = 0.05f;
    in.mode_switch = Mode::kAngle;
    step();  // first RC sample: establishes the switch reference
  }

  // Advances time by dt, keeping IMU/RC fresh unless told otherwise.
  const Outputs& step(uint64_t dt_us = kTickUs, bool imu = true, bool rc = true) {
    in.now_us += dt_us;
    if (imu) in.imu_last_us = in.now_us;
    if (rc) in.rc_last_us = in.now_us;
    return v.update(in);
  }
  void run_ms(uint32_t ms, bool imu = true, bool rc = true) {
    for (uint32_t t = 0; t < ms * 1000; t += kTickUs) step(kTickUs, imu, rc);
  }
  void arm_by_switch() {
    in.arm_switch = true;
    step();
  }
  void take_off() {
    in.collective = 0.6f;
    in.altitude_m = 1.0f;
    step();
    ASSERT_EQ(v.outputs().state, ArmState::kFlying);
  }

  Vehicle v;
  Inputs in;
};

TEST_F(VehicleTest, StartsDisarmedInAngleMode) {
  EXPECT_EQ(v.outputs().state, ArmState::kDisarmed);
  EXPECT_EQ(v.outputs().mode, Mode::kAngle);
  EXPECT_EQ(v.outputs().failsafes, 0);
}

TEST_F(VehicleTest, ArmSwitchRisingEdgeArmsWhenChecksPass) {
  arm_by_switch();
  EXPECT_EQ(v.outputs().state, ArmState::kLanded);
  EXPECT_TRUE(v.outputs().armed());
  EXPECT_EQ(v.arm_count(), 1u);
}

TEST_F(VehicleTest, ArmSwitchAlreadyOnWhenLinkAppearsDoesNotArm) {
  Vehicle fresh;
  Inputs i = in;
  i.arm_switch = true;
  fresh.update(i);
  i.now_us += kTickUs;
  i.rc_last_us = i.imu_last_us = i.now_us;
  fresh.update(i);
  EXPECT_FALSE(fresh.outputs().armed());
}

TEST_F(VehicleTest, ArmSwitchOffDisarms) {
  arm_by_switch();
  in.arm_switch = false;
  step();
  EXPECT_FALSE(v.outputs().armed());
  EXPECT_EQ(v.last_disarm_reason(), DisarmReason::kPilotSwitch);
}

TEST_F(VehicleTest, ACrashDisarmsAtOnceNamedAndTheSwitchMustCycleToArmAgain) {
  arm_by_switch();
  v.crash(DisarmReason::kCrashFlip);
  EXPECT_FALSE(v.outputs().armed());
  EXPECT_EQ(v.last_disarm_reason(), DisarmReason::kCrashFlip);
  EXPECT_STREQ(canopy::vehicle::to_string(DisarmReason::kCrashFlip), "crash_flip");
  EXPECT_TRUE(canopy::vehicle::is_crash(DisarmReason::kCrashImpact));
  EXPECT_FALSE(canopy::vehicle::is_crash(DisarmReason::kLanded));
  step();   // the arm switch is still on: no re-arming without a new rising edge
  EXPECT_FALSE(v.outputs().armed());
  EXPECT_EQ(v.last_disarm_reason(), DisarmReason::kCrashFlip);
}

TEST_F(VehicleTest, CommandArmAndDisarm) {
  EXPECT_TRUE(v.arm(Source::kCommand).ok());
  EXPECT_TRUE(v.outputs().armed());
  v.disarm(Source::kCommand);
  EXPECT_FALSE(v.outputs().armed());
  EXPECT_EQ(v.last_disarm_reason(), DisarmReason::kCommand);
}

TEST_F(VehicleTest, RefusesArmWithThrottleUpAndNamesIt) {
  in.throttle_stick = 0.4f;
  step();
  const PreArmReport r = v.arm(Source::kCommand);
  EXPECT_FALSE(r.ok());
  EXPECT_TRUE(r.has(PreArm::kThrottleNotLow));
  EXPECT_EQ(r.count(), 1u);
  EXPECT_FALSE(v.outputs().armed());
}

TEST_F(VehicleTest, RefusesArmWhenTiltedBeyondLimit) {
  in.tilt_deg = kDefaultMaxArmTiltDeg + 1.0f;
  step();
  const PreArmReport r = v.arm(Source::kCommand);
  EXPECT_TRUE(r.has(PreArm::kNotLevel));
  EXPECT_EQ(r.count(), 1u);
  in.tilt_deg = kDefaultMaxArmTiltDeg - 1.0f;
  step();
  EXPECT_TRUE(v.arm(Source::kCommand).ok());
}

TEST_F(VehicleTest, TiltLimitFollowsConfig) {
  Config c;
  c.max_arm_tilt_deg = 5.0f;
  v.set_config(c);
  in.tilt_deg = 8.0f;
  step();
  EXPECT_TRUE(v.arm(Source::kCommand).has(PreArm::kNotLevel));
}

TEST_F(VehicleTest, RefusesArmUncalibratedOrWithInvalidParams) {
  in.calibrated = false;
  in.params_valid = false;
  step();
  const PreArmReport r = v.arm(Source::kCommand);
  EXPECT_TRUE(r.has(PreArm::kNotCalibrated));
  EXPECT_TRUE(r.has(PreArm::kParamsInvalid));
  EXPECT_EQ(r.count(), 2u);
}

TEST_F(VehicleTest, ReportsEveryFailingReasonAtOnce) {
  in.imu_healthy = false;
  in.attitude_valid = false;
  in.throttle_stick = 0.9f;
  in.params_valid = false;
  in.calibrated = false;
  in.position_valid = false;
  in.altitude_valid = false;
  in.mode_switch = Mode::kPositionHold;
  step(kTickUs, true, false);
  run_ms(kRcTimeoutMs + 10, true, false);  // RC stale -> failsafe too
  const PreArmReport r = v.prearm_check();
  EXPECT_EQ(r.count(), kPreArmCount);
  for (std::size_t i = 0; i < kPreArmCount; ++i) {
    EXPECT_TRUE(r.has(static_cast<PreArm>(i))) << to_string(static_cast<PreArm>(i));
  }
}

TEST_F(VehicleTest, RefusesArmWhileImuStale) {
  run_ms(kImuTimeoutMs + 10, false, true);
  const PreArmReport r = v.arm(Source::kCommand);
  EXPECT_TRUE(r.has(PreArm::kSensorsUnhealthy));
  EXPECT_TRUE(r.has(PreArm::kFailsafeActive));
}

TEST_F(VehicleTest, RefusesArmWhenSelectedModeUnavailable) {
  in.position_valid = false;
  in.mode_switch = Mode::kPositionHold;
  step();
  const PreArmReport r = v.arm(Source::kCommand);
  EXPECT_TRUE(r.has(PreArm::kModeUnavailable));
  EXPECT_EQ(r.mode_refusal, ModeRefusal::kNoPositionEstimate);
}

TEST_F(VehicleTest, RefusedSwitchArmNeedsSwitchCycle) {
  in.throttle_stick = 0.5f;
  arm_by_switch();
  EXPECT_FALSE(v.outputs().armed());
  in.throttle_stick = 0.0f;
  step();
  EXPECT_FALSE(v.outputs().armed()) << "a held switch must not arm later";
  in.arm_switch = false;
  step();
  arm_by_switch();
  EXPECT_TRUE(v.outputs().armed());
}

TEST_F(VehicleTest, ModeSwitchSelectsMode) {
  in.mode_switch = Mode::kRate;
  step();
  EXPECT_EQ(v.outputs().mode, Mode::kRate);
  in.mode_switch = Mode::kAltitudeHold;
  step();
  EXPECT_EQ(v.outputs().mode, Mode::kAltitudeHold);
}

TEST_F(VehicleTest, PositionHoldRefusedWithoutPositionEstimate) {
  in.position_valid = false;
  in.mode_switch = Mode::kPositionHold;
  step();
  EXPECT_EQ(v.outputs().mode, Mode::kAngle);
  EXPECT_EQ(v.last_mode_refusal(), ModeRefusal::kNoPositionEstimate);
  EXPECT_STREQ(to_string(v.last_mode_refusal()), "no_position_estimate");
  // Once the estimate is valid the held switch position takes effect.
  in.position_valid = true;
  step();
  EXPECT_EQ(v.outputs().mode, Mode::kPositionHold);
}

TEST_F(VehicleTest, AltitudeHoldRefusedWithoutAltitude) {
  in.altitude_valid = false;
  step();
  EXPECT_EQ(v.request_mode(Mode::kAltitudeHold), ModeRefusal::kNoAltitudeEstimate);
  step();
  EXPECT_EQ(v.outputs().mode, Mode::kAngle);
}

TEST_F(VehicleTest, CommandModeRequestRefusedLeavesModeUnchanged) {
  in.attitude_valid = false;
  step();  // angle mode degrades to rate without attitude
  EXPECT_EQ(v.outputs().mode, Mode::kRate);
  EXPECT_EQ(v.request_mode(Mode::kAngle), ModeRefusal::kNoAttitudeEstimate);
  EXPECT_EQ(v.outputs().mode, Mode::kRate);
}

TEST_F(VehicleTest, LosingPositionEstimateDegradesToAltitudeHold) {
  in.mode_switch = Mode::kPositionHold;
  step();
  ASSERT_EQ(v.outputs().mode, Mode::kPositionHold);
  in.position_valid = false;
  step();
  EXPECT_EQ(v.outputs().mode, Mode::kAltitudeHold);
  EXPECT_EQ(v.last_mode_refusal(), ModeRefusal::kNoPositionEstimate);
}

TEST_F(VehicleTest, AutonomousModeRequiresPosition) {
  in.position_valid = false;
  step();
  EXPECT_EQ(v.request_mode(Mode::kAutonomous), ModeRefusal::kNoPositionEstimate);
  in.position_valid = true;
  step();
  EXPECT_EQ(v.request_mode(Mode::kAutonomous), ModeRefusal::kNone);
  EXPECT_EQ(v.outputs().mode, Mode::kAutonomous);
}

TEST_F(VehicleTest, ImuStaleBeyondTimeoutTriggersLevelDescend) {
  arm_by_switch();
  take_off();
  const uint64_t last_imu = in.imu_last_us;
  // Just inside the timeout: no failsafe.
  while (in.now_us - last_imu < kImuTimeoutMs * 1000) step(kTickUs, false, true);
  EXPECT_FALSE(v.outputs().failsafe(Failsafe::kSensorTimeout));
  step(kTickUs, false, true);
  step(kTickUs, false, true);
  EXPECT_TRUE(v.outputs().failsafe(Failsafe::kSensorTimeout));
  EXPECT_EQ(v.outputs().action, FailsafeAction::kLevelDescend);
  EXPECT_LE(in.now_us - last_imu, 100'000u);
}

TEST_F(VehicleTest, SensorFailsafeEndsAfterImuFreshForRecoveryTime) {
  arm_by_switch();
  take_off();
  run_ms(kImuTimeoutMs + 20, false, true);
  ASSERT_EQ(v.outputs().action, FailsafeAction::kLevelDescend);
  run_ms(kImuRecoverMs - 20);
  EXPECT_EQ(v.outputs().action, FailsafeAction::kLevelDescend) << "recovery too early";
  run_ms(40);
  EXPECT_EQ(v.outputs().action, FailsafeAction::kNone);
  EXPECT_TRUE(v.outputs().armed());
}

TEST_F(VehicleTest, RcLossTriggersLand) {
  arm_by_switch();
  take_off();
  run_ms(kRcTimeoutMs - 10, true, false);
  EXPECT_EQ(v.outputs().action, FailsafeAction::kNone);
  run_ms(20, true, false);
  EXPECT_TRUE(v.outputs().failsafe(Failsafe::kPilotLinkLoss));
  EXPECT_EQ(v.outputs().action, FailsafeAction::kLand);
}

TEST_F(VehicleTest, RcRecoveryReturnsControlAfterRecoveryTime) {
  arm_by_switch();
  take_off();
  run_ms(kRcTimeoutMs + 20, true, false);
  ASSERT_EQ(v.outputs().action, FailsafeAction::kLand);
  run_ms(kRcRecoverMs / 2);
  EXPECT_EQ(v.outputs().action, FailsafeAction::kLand);
  run_ms(kRcRecoverMs / 2 + 10);
  EXPECT_EQ(v.outputs().action, FailsafeAction::kNone);
  EXPECT_TRUE(v.outputs().armed());
}

TEST_F(VehicleTest, RcRegainedWithArmSwitchOffDisarms) {
  arm_by_switch();
  take_off();
  run_ms(kRcTimeoutMs + 20, true, false);
  in.arm_switch = false;
  step();
  EXPECT_FALSE(v.outputs().armed());
  EXPECT_EQ(v.last_disarm_reason(), DisarmReason::kPilotSwitch);
}

TEST_F(VehicleTest, ImuLossOutranksRcLoss) {
  arm_by_switch();
  take_off();
  run_ms(kRcTimeoutMs + 20, false, false);
  EXPECT_TRUE(v.outputs().failsafe(Failsafe::kPilotLinkLoss));
  EXPECT_TRUE(v.outputs().failsafe(Failsafe::kSensorTimeout));
  EXPECT_EQ(v.outputs().action, FailsafeAction::kLevelDescend);
}

TEST_F(VehicleTest, FailsafeWhileDisarmedBlocksArmingButClearsAtOnce) {
  run_ms(kRcTimeoutMs + 20, true, false);
  EXPECT_TRUE(v.arm(Source::kCommand).has(PreArm::kFailsafeActive));
  EXPECT_EQ(v.outputs().action, FailsafeAction::kNone);
  step();
  EXPECT_EQ(v.outputs().failsafes, 0);
  EXPECT_TRUE(v.arm(Source::kCommand).ok());
}

TEST_F(VehicleTest, AutoDisarmsAfterLanding) {
  arm_by_switch();
  take_off();
  in.collective = 0.1f;
  in.altitude_m = 0.05f;
  in.climb_rate_m_s = 0.0f;
  run_ms(kDefaultLandDetectMs + 10);
  EXPECT_EQ(v.outputs().state, ArmState::kLanded);
  run_ms(kDefaultAutoDisarmMs - 100);
  EXPECT_TRUE(v.outputs().armed());
  run_ms(200);
  EXPECT_FALSE(v.outputs().armed());
  EXPECT_EQ(v.last_disarm_reason(), DisarmReason::kLanded);
}

TEST_F(VehicleTest, NoLandingWhileDescendingFast) {
  arm_by_switch();
  take_off();
  in.collective = 0.1f;
  in.altitude_m = 0.1f;
  in.climb_rate_m_s = -1.0f;
  run_ms(kDefaultLandDetectMs * 3);
  EXPECT_EQ(v.outputs().state, ArmState::kFlying);
}

TEST_F(VehicleTest, ArmedButNeverFlownDisarmsAfterPreflightTimeout) {
  arm_by_switch();
  run_ms(kDefaultAutoDisarmMs + 100);
  EXPECT_TRUE(v.outputs().armed()) << "preflight timeout is longer than the landing one";
  run_ms(kDefaultPreflightDisarmMs);
  EXPECT_FALSE(v.outputs().armed());
}

TEST_F(VehicleTest, RcLossLandingDisarmsOnGround) {
  arm_by_switch();
  take_off();
  run_ms(kRcTimeoutMs + 20, true, false);
  ASSERT_EQ(v.outputs().action, FailsafeAction::kLand);
  in.collective = 0.5f;  // the failsafe's own descent collective
  in.altitude_m = 0.05f;
  run_ms(kDefaultLandDetectMs + kDefaultAutoDisarmMs + 50, true, false);
  EXPECT_FALSE(v.outputs().armed());
  EXPECT_EQ(v.last_disarm_reason(), DisarmReason::kFailsafeLanded);
}

TEST_F(VehicleTest, FailsafeWhileArmedOnTheGroundDisarmsAtOnce) {
  arm_by_switch();
  ASSERT_EQ(v.outputs().state, ArmState::kLanded);
  run_ms(kImuTimeoutMs + 2, false, true);
  EXPECT_FALSE(v.outputs().armed());
  EXPECT_EQ(v.last_disarm_reason(), DisarmReason::kFailsafeLanded);
}

TEST_F(VehicleTest, FailsafeWithoutAltitudeDisarmsAfterBoundedDescent) {
  arm_by_switch();
  take_off();
  in.altitude_valid = false;
  run_ms(kImuTimeoutMs + 10, false, true);
  ASSERT_EQ(v.outputs().action, FailsafeAction::kLevelDescend);
  run_ms(kDefaultFailsafeDisarmMs - 500, false, true);
  EXPECT_TRUE(v.outputs().armed());
  run_ms(600, false, true);
  EXPECT_FALSE(v.outputs().armed());
}

TEST_F(VehicleTest, BatteryLowWarnsWithoutAnAction) {
  arm_by_switch();
  take_off();
  in.battery_last_us = in.now_us;
  in.battery_warning = 1;
  step();
  EXPECT_TRUE(v.outputs().failsafe(Failsafe::kBatteryLow));
  EXPECT_FALSE(v.outputs().failsafe(Failsafe::kBatteryCritical));
  EXPECT_EQ(v.outputs().action, FailsafeAction::kNone) << "low is a warning, the pilot flies on";
  EXPECT_TRUE(v.outputs().armed());
}

TEST_F(VehicleTest, BatteryCriticalLandsAndRefusesArming) {
  arm_by_switch();
  take_off();
  in.battery_last_us = in.now_us;
  in.battery_warning = 2;
  step();
  EXPECT_TRUE(v.outputs().failsafe(Failsafe::kBatteryLow));
  EXPECT_TRUE(v.outputs().failsafe(Failsafe::kBatteryCritical));
  EXPECT_EQ(v.outputs().action, FailsafeAction::kLand);
  // Touchdown: disarmed by the failsafe, and arming is refused while the pack is critical.
  in.collective = 0.1f;
  in.altitude_m = 0.05f;
  in.battery_last_us = in.now_us + 3'000'000;   // keep the telemetry fresh through the landing
  run_ms(kDefaultLandDetectMs + 100);
  EXPECT_FALSE(v.outputs().armed());
  EXPECT_EQ(v.last_disarm_reason(), DisarmReason::kFailsafeLanded);
  in.arm_switch = false;
  step();
  arm_by_switch();
  EXPECT_FALSE(v.outputs().armed());
  EXPECT_TRUE(v.prearm_check().has(PreArm::kFailsafeActive));
}

TEST_F(VehicleTest, BatteryTelemetryLossWarnsOnlyOnceAMonitorWasSeen) {
  arm_by_switch();
  take_off();
  run_ms(kBatteryTimeoutMs + 100);
  EXPECT_EQ(v.outputs().failsafes, 0) << "no battery monitor: no telemetry failsafe";
  in.battery_last_us = in.now_us;
  run_ms(kBatteryTimeoutMs - 10);
  EXPECT_FALSE(v.outputs().failsafe(Failsafe::kBatteryTelemetryLoss));
  run_ms(20);
  EXPECT_TRUE(v.outputs().failsafe(Failsafe::kBatteryTelemetryLoss));
  EXPECT_EQ(v.outputs().action, FailsafeAction::kNone);
  // Fresh again for recover_ms: cleared.
  for (uint32_t t = 0; t < kBatteryRecoverMs + 20; t += 2) {
    in.battery_last_us = in.now_us;
    step();
  }
  EXPECT_FALSE(v.outputs().failsafe(Failsafe::kBatteryTelemetryLoss));
}

TEST(VehicleNames, EveryEnumHasADistinctName) {
  for (std::size_t i = 0; i < kPreArmCount; ++i) {
    for (std::size_t j = i + 1; j < kPreArmCount; ++j) {
      EXPECT_STRNE(to_string(static_cast<PreArm>(i)), to_string(static_cast<PreArm>(j)));
    }
  }
  for (std::size_t i = 0; i < kModeCount; ++i) {
    Mode parsed = Mode::kRate;
    const Mode m = static_cast<Mode>(i);
    ASSERT_TRUE(mode_from_string(to_string(m), parsed)) << to_string(m);
    EXPECT_EQ(parsed, m);
  }
  Mode m = Mode::kAngle;
  EXPECT_FALSE(mode_from_string("warp", m));
  EXPECT_FALSE(mode_from_string(nullptr, m));
  EXPECT_EQ(m, Mode::kAngle);
}

TEST(VehicleTable, FailsafeTableMatchesContract) {
  EXPECT_EQ(kFailsafeTable[0].id, Failsafe::kSensorTimeout);
  EXPECT_EQ(kFailsafeTable[0].action, FailsafeAction::kLevelDescend);
  EXPECT_LT(kFailsafeTable[0].trigger_ms, 100u) << "IMU failsafe must trigger within 100 ms";
  EXPECT_EQ(kFailsafeTable[1].id, Failsafe::kPilotLinkLoss);
  EXPECT_EQ(kFailsafeTable[1].action, FailsafeAction::kLand);
  for (std::size_t i = 0; i < kFailsafeCount; ++i) {
    EXPECT_EQ(static_cast<std::size_t>(kFailsafeTable[i].id), i) << "row i is Failsafe(i)";
    for (std::size_t j = i + 1; j < kFailsafeCount; ++j)
      EXPECT_STRNE(to_string(kFailsafeTable[i].id), to_string(kFailsafeTable[j].id));
  }
  EXPECT_EQ(kFailsafeTable[3].id, Failsafe::kBatteryCritical);
  EXPECT_EQ(kFailsafeTable[3].action, FailsafeAction::kLand);
  EXPECT_EQ(kFailsafeTable[2].action, FailsafeAction::kNone);
  EXPECT_EQ(kFailsafeTable[4].action, FailsafeAction::kNone);
  EXPECT_EQ(kFailsafeTable[5].action, FailsafeAction::kLand) << "range loss: land on the estimate left";
  EXPECT_EQ(kFailsafeTable[6].action, FailsafeAction::kLand) << "flow loss: level, land, drift";
  EXPECT_EQ(kFailsafeTable[7].action, FailsafeAction::kLevelDescend) << "stuck gyro: no rate feedback";
  EXPECT_EQ(kFailsafeTable[5].watched, Watched::kRange);
  EXPECT_EQ(kFailsafeTable[6].watched, Watched::kFlow);
  EXPECT_EQ(kFailsafeTable[7].watched, Watched::kGyro);
  EXPECT_LE(kFailsafeTable[5].trigger_ms, 500u);
  EXPECT_LE(kFailsafeTable[7].trigger_ms, 50u) << "a stuck gyro flips the vehicle in well under a second";
}

}  // namespace

namespace {
TEST_F(VehicleTest, CommandedLandDescendsThenDisarmsAsLanded) {
  EXPECT_FALSE(v.land(Source::kCommand));   // disarmed: nothing to land
  EXPECT_FALSE(v.landing_requested());
  ASSERT_TRUE(v.arm(Source::kCommand).ok());
  take_off();
  ASSERT_TRUE(v.land(Source::kCommand));
  EXPECT_EQ(v.outputs().action, FailsafeAction::kLand);
  EXPECT_EQ(step().action, FailsafeAction::kLand);   // holds over ticks, no failsafe bit
  EXPECT_EQ(v.outputs().failsafes, 0u);
  in.altitude_m = 0.05f;                              // touchdown
  in.climb_rate_m_s = 0.0f;
  run_ms(kDefaultLandDetectMs + 20);
  EXPECT_FALSE(v.outputs().armed());
  EXPECT_EQ(v.last_disarm_reason(), DisarmReason::kLanded);
  EXPECT_FALSE(v.landing_requested());
  ASSERT_TRUE(v.arm(Source::kCommand).ok());          // a new flight starts without it
  EXPECT_EQ(step().action, FailsafeAction::kNone);
}

TEST_F(VehicleTest, CommandedLandNeedsAnAltitudeEstimate) {
  ASSERT_TRUE(v.arm(Source::kCommand).ok());
  take_off();
  in.altitude_valid = false;
  step();
  EXPECT_FALSE(v.land(Source::kCommand));
  EXPECT_EQ(v.outputs().action, FailsafeAction::kNone);
}
}  // namespace

namespace {
// The optional sensors' failsafes (range_loss, flow_loss, gyro_stuck): none before the sensor
// was ever seen, each named with its action once it goes stale, and a land without altitude
// ends on the dead-reckoned vertical speed.
TEST_F(VehicleTest, AnOptionalSensorNeverSeenIsNoFailsafe) {
  run_ms(2000);
  EXPECT_EQ(v.outputs().failsafes, 0) << "range, flow and gyro-moved times are kNever";
  arm_by_switch();
  EXPECT_TRUE(v.outputs().armed());
}

TEST_F(VehicleTest, RangeFlowAndGyroStuckTriggerTheirFailsafesByName) {
  struct Row {
    Failsafe id;
    uint64_t Inputs::*last;
    uint32_t ms;
    FailsafeAction action;
    const char* name;
  };
  const Row rows[] = {
      {Failsafe::kRangeLoss, &Inputs::range_last_us, kRangeTimeoutMs, FailsafeAction::kLand, "range_loss"},
      {Failsafe::kFlowLoss, &Inputs::flow_last_us, kFlowTimeoutMs, FailsafeAction::kLand, "flow_loss"},
      {Failsafe::kGyroStuck, &Inputs::gyro_moved_us, kGyroStuckMs, FailsafeAction::kLevelDescend, "gyro_stuck"},
  };
  for (const Row& r : rows) {
    SCOPED_TRACE(r.name);
    v = Vehicle{};
    in = Inputs{};
    SetUp();
    in.range_last_us = in.flow_last_us = in.gyro_moved_us = in.now_us;
    arm_by_switch();
    take_off();
    const uint64_t since = in.now_us;
    in.*(r.last) = since;
    for (const Row& o : rows) if (o.last != r.last) in.*(o.last) = since;
    while (in.now_us - since < uint64_t{r.ms} * 1000) {
      for (const Row& o : rows) if (o.last != r.last) in.*(o.last) = in.now_us + kTickUs;
      step();
    }
    EXPECT_FALSE(v.outputs().failsafe(r.id));
    for (const Row& o : rows) if (o.last != r.last) in.*(o.last) = in.now_us + 2 * kTickUs;
    step();
    step();
    EXPECT_TRUE(v.outputs().failsafe(r.id));
    EXPECT_EQ(v.outputs().action, r.action);
    EXPECT_STREQ(to_string(r.id), r.name);
  }
}

TEST_F(VehicleTest, ALandWithoutAltitudeDisarmsWhenTheDescentHasStopped) {
  in.range_last_us = in.now_us;
  arm_by_switch();
  take_off();
  // The rangefinder goes silent: no altitude, the land failsafe descends.
  in.altitude_valid = false;
  in.climb_rate_m_s = -0.5f;
  in.collective = 0.55f;
  run_ms(kRangeTimeoutMs + 20);
  ASSERT_TRUE(v.outputs().failsafe(Failsafe::kRangeLoss));
  ASSERT_EQ(v.outputs().action, FailsafeAction::kLand);
  run_ms(3000);
  EXPECT_TRUE(v.outputs().armed()) << "still descending";
  // Touchdown: stopped, and the loop has dropped the collective.
  in.climb_rate_m_s = 0.02f;
  in.collective = 0.1f;
  run_ms(kDefaultLandDetectMs + 50);
  EXPECT_FALSE(v.outputs().armed());
  EXPECT_EQ(v.last_disarm_reason(), DisarmReason::kFailsafeLanded);
}
}  // namespace

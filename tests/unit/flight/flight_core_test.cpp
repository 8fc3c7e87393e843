// FlightCore on host fakes: init, parameters, CLI, arming refusals, and the closed loop around
// the host board's rigid-body plant (hover, angle step, failsafes).
#include <gtest/gtest.h>

#include <algorithm>
#include <cmath>
#include <fstream>
#include <iterator>
#include <sstream>
#include <string>
#include <vector>

#include "firmware/stages/imu_filter/imu_filter.hpp"
#include "firmware/stages/mode_manager/mode_manager.hpp"
#include "tests/unit/flight/rig.hpp"

namespace {
using namespace canopy;
using namespace canopy::flight;
using namespace canopy::flight::test;

TEST(FlightCoreInit, RefusesMissingRequiredDevice) {
  Devices d;  // no clock, imu or esc
  FlightCore core(d);
  const auto r = core.init();
  ASSERT_FALSE(r);
  EXPECT_EQ(r.error(), InitError::kMissingDevice);
}

TEST(FlightCoreInit, RegistersTaskTableAndParameters) {
  Rig rig;
  ASSERT_TRUE(rig.init());
  scheduler::Scheduler& s = rig.core->scheduler();
  EXPECT_EQ(s.task_count(), 9u);
  for (const char* name : {"imu", "rate", "motors", "rx", "attitude", "position", "telemetry", "cli",
                           "network"}) {
    EXPECT_LT(s.find(name), s.task_count()) << name;
  }
  EXPECT_EQ(s.loop_rate_hz(), 1000u);
  EXPECT_EQ(s.rate_hz(s.find("attitude")), 500u);
  EXPECT_EQ(s.rate_hz(s.find("position")), 100u);
  EXPECT_NE(rig.core->params().find("rate_roll_p"), nullptr);
  EXPECT_NE(rig.core->params().find("imu_timeout_ms"), nullptr);
  EXPECT_TRUE(rig.core->load_report().used_defaults);
}

// A board task (a flight log's writer) runs at its own rate in a low-priority slot, is listed by
// `tasks`, and cannot be added after init() or beyond the fixed table.
TEST(FlightCoreInit, BoardTaskRunsInItsSlotAndIsRefusedAfterInit) {
  Rig rig;
  struct Count {
    uint32_t runs = 0;
    uint64_t last_us = 0;
  } count;
  const auto fn = [](void* ctx, const scheduler::TaskTick& t) {
    auto* c = static_cast<Count*>(ctx);
    ++c->runs;
    c->last_us = t.now_us;
  };
  ASSERT_TRUE(rig.core->add_task(scheduler::periodic_task("log", 50, kPrioBoardLow, 500, fn, &count)));
  ASSERT_TRUE(rig.core->add_task(scheduler::periodic_task("extra", 10, kPrioBoardLow, 500, fn, &count)));
  const auto full = rig.core->add_task(scheduler::periodic_task("more", 10, 1, 500, fn, &count));
  ASSERT_FALSE(full);
  EXPECT_EQ(full.error(), TaskError::kFull);
  ASSERT_TRUE(rig.init());
  const auto late = rig.core->add_task(scheduler::periodic_task("late", 10, 1, 500, fn, &count));
  ASSERT_FALSE(late);
  EXPECT_EQ(late.error(), TaskError::kTooLate);
  scheduler::Scheduler& s = rig.core->scheduler();
  EXPECT_EQ(s.task_count(), 11u);
  ASSERT_LT(s.find("log"), s.task_count());
  rig.run_ms(1000);
  EXPECT_NEAR(static_cast<double>(s.stats(s.find("log")).runs.value), 50.0, 1.0);
  EXPECT_NEAR(static_cast<double>(s.stats(s.find("extra")).runs.value), 10.0, 1.0);
  EXPECT_EQ(count.runs, s.stats(s.find("log")).runs.value + s.stats(s.find("extra")).runs.value);
  // `tasks` lists it at 50 Hz: a row "<id> log 50 ...".
  std::istringstream rows(rig.cli("tasks"));
  bool listed = false;
  for (std::string row; std::getline(rows, row);) {
    std::istringstream words(row);
    std::string id, name, rate;
    words >> id >> name >> rate;
    listed = listed || (name == "log" && rate == "50");
  }
  EXPECT_TRUE(listed) << rig.cli("tasks");
}

TEST(FlightCoreInit, CorruptStorageFallsBackToDefaultsAndSaysSo) {
  MemoryStorage storage;
  for (std::size_t i = 0; i < 64; ++i) storage.bytes()[i] = std::byte{0x5A};
  RigOptions o;
  o.storage = &storage;
  Rig rig(o);
  ASSERT_TRUE(rig.init());
  EXPECT_TRUE(rig.core->load_report().used_defaults);
  EXPECT_EQ(rig.core->load_report().status, params::LoadStatus::kBadMagic);
}

TEST(FlightCoreParams, SavedValueSurvivesARestart) {
  MemoryStorage storage;
  RigOptions o;
  o.storage = &storage;
  {
    Rig rig(o);
    ASSERT_TRUE(rig.init());
    const std::string set = rig.cli("set angle_max = 42");
    EXPECT_EQ(set.find("error"), std::string::npos) << set;
    const std::string save = rig.cli("save");
    EXPECT_EQ(save.find("error"), std::string::npos) << save;
  }
  Rig rig2(o);
  ASSERT_TRUE(rig2.init());
  EXPECT_EQ(rig2.core->load_report().status, params::LoadStatus::kLoaded);
  EXPECT_FLOAT_EQ(*rig2.core->params().get_float("angle_max"), 42.0f);
  EXPECT_NE(rig2.cli("diff").find("angle_max"), std::string::npos);
}

// A parameter image saved by the firmware before parameters were declared beside their stages
// (every one of them set away from its default): it must load unchanged, every value by name.
std::vector<std::string> sorted_lines(const std::string& text) {
  std::vector<std::string> lines;
  std::istringstream in(text);
  for (std::string l; std::getline(in, l);) {
    if (!l.empty()) lines.push_back(l);
  }
  std::sort(lines.begin(), lines.end());
  return lines;
}

TEST(FlightCoreParams, ImageSavedByEarlierFirmwareLoadsUnchanged) {
  std::ifstream bin(CANOPY_FLIGHT_TEST_DATA "/params_v1.bin", std::ios::binary);
  ASSERT_TRUE(bin) << "missing test data params_v1.bin";
  MemoryStorage storage;
  bin.read(reinterpret_cast<char*>(storage.bytes().data()),
           static_cast<std::streamsize>(storage.bytes().size()));
  ASSERT_EQ(bin.gcount(), static_cast<std::streamsize>(MemoryStorage::kSize));
  std::ifstream txt(CANOPY_FLIGHT_TEST_DATA "/params_v1.get");
  ASSERT_TRUE(txt) << "missing test data params_v1.get";
  const std::string expected((std::istreambuf_iterator<char>(txt)), std::istreambuf_iterator<char>());
  RigOptions o;
  o.storage = &storage;
  Rig rig(o);
  ASSERT_TRUE(rig.init());
  const params::LoadReport& lr = rig.core->load_report();
  EXPECT_EQ(lr.status, params::LoadStatus::kLoaded);
  EXPECT_EQ(lr.unknown, 0u);
  EXPECT_EQ(lr.rejected, 0u);
  const std::vector<std::string> want = sorted_lines(expected);
  EXPECT_EQ(lr.applied, want.size());
  // Parameters added since v1 are not in the image: they read their defaults.
  const std::vector<std::string> added_since_v1 = {"bat_n_cells = 0\r",       "bat_timeout_ms = 2000\r",
                                                   "bat_v_crit = 3.3\r",      "bat_v_low = 3.5\r",
                                                   "flow_timeout_ms = 500\r", "gyro_stuck_ms = 50\r",
                                                   "range_timeout_ms = 500\r"};
  std::vector<std::string> got;
  for (const std::string& l : sorted_lines(rig.cli("get"))) {
    if (std::find(added_since_v1.begin(), added_since_v1.end(), l) == added_since_v1.end()) got.push_back(l);
  }
  EXPECT_EQ(got.size() + added_since_v1.size(), sorted_lines(rig.cli("get")).size()) << "a new parameter is not at its default";
  EXPECT_EQ(got, want);
  EXPECT_NE(rig.cli("diff").find(std::to_string(want.size()) + " of"), std::string::npos);
  EXPECT_EQ(rig.cli("status").find("params_invalid"), std::string::npos);
}

TEST(FlightCoreParams, OutOfRangeValueRefusedByName) {
  Rig rig;
  ASSERT_TRUE(rig.init());
  const std::string out = rig.cli("set imu_timeout_ms = 500");
  EXPECT_NE(out.find("error"), std::string::npos) << out;
  EXPECT_EQ(*rig.core->params().get_int("imu_timeout_ms"), 50);
}

TEST(FlightCoreCli, StatusNamesStateModeAndPrearm) {
  Rig rig;
  ASSERT_TRUE(rig.init());
  rig.run_ms(50);
  const std::string out = rig.cli("status");
  EXPECT_NE(out.find("state disarmed"), std::string::npos) << out;
  EXPECT_NE(out.find("(switch angle)"), std::string::npos) << out;
  EXPECT_NE(out.find("pre-arm refused"), std::string::npos) << out;
  EXPECT_NE(out.find("not_calibrated"), std::string::npos) << out;
}

TEST(FlightCoreCli, TasksShowMeasuredRates) {
  Rig rig;
  ASSERT_TRUE(rig.init());
  rig.run_ms(2000);
  const std::string out = rig.cli("tasks");
  EXPECT_NE(out.find("imu"), std::string::npos) << out;
  EXPECT_NE(out.find("attitude"), std::string::npos) << out;
  scheduler::Scheduler& s = rig.core->scheduler();
  EXPECT_NEAR(static_cast<double>(s.measured_rate_hz(s.find("imu"))), 1000.0, 20.0);
  EXPECT_NEAR(static_cast<double>(s.measured_rate_hz(s.find("attitude"))), 500.0, 10.0);
  EXPECT_NEAR(static_cast<double>(s.measured_rate_hz(s.find("position"))), 100.0, 5.0);
}

TEST(FlightCoreCli, ArmBeforeCalibrationIsRefusedWithReasons) {
  Rig rig;
  ASSERT_TRUE(rig.init());
  rig.run_ms(100);
  const std::string out = rig.cli("arm");
  EXPECT_NE(out.find("arm refused"), std::string::npos) << out;
  EXPECT_NE(out.find("not_calibrated"), std::string::npos) << out;
  EXPECT_NE(out.find("not_level"), std::string::npos) << out;  // AHRS still converging
  EXPECT_FALSE(rig.core->vehicle().outputs().armed());
}

TEST(FlightCoreCli, ArmRefusedWithThrottleUpThenArmsAndDisarms) {
  Rig rig;
  ASSERT_TRUE(rig.init());
  rig.sticks.throttle = 0.6f;
  rig.run_ms(kSettleMs);
  std::string out = rig.cli("arm");
  EXPECT_NE(out.find("throttle_not_low"), std::string::npos) << out;
  EXPECT_EQ(out.find("not_calibrated"), std::string::npos) << out;
  rig.sticks.throttle = 0.0f;
  rig.run_ms(50);
  out = rig.cli("arm");
  EXPECT_NE(out.find("armed"), std::string::npos) << out;
  EXPECT_TRUE(rig.core->vehicle().outputs().armed());
  rig.run_ms(10);
  EXPECT_TRUE(rig.esc.last().armed);
  out = rig.cli("disarm");
  EXPECT_NE(out.find("disarmed"), std::string::npos) << out;
  rig.run_ms(10);
  EXPECT_FALSE(rig.esc.last().armed);
}

TEST(FlightCoreCli, ParameterChangesRefusedWhileArmed) {
  Rig rig;
  ASSERT_TRUE(rig.init());
  rig.settle_and_arm(vehicle::Mode::kAngle);
  ASSERT_TRUE(rig.core->vehicle().outputs().armed());
  const std::string out = rig.cli("set angle_max = 20");
  EXPECT_NE(out.find("armed"), std::string::npos) << out;
  EXPECT_FLOAT_EQ(*rig.core->params().get_float("angle_max"), 30.0f);
}

TEST(FlightCoreCli, PositionHoldRefusedWithoutFlowNamesReason) {
  RigOptions o;
  o.with_flow = false;
  Rig rig(o);
  ASSERT_TRUE(rig.init());
  rig.run_ms(kSettleMs);
  const std::string out = rig.cli("mode poshold");
  EXPECT_NE(out.find("no_position_estimate"), std::string::npos) << out;
  EXPECT_NE(rig.cli("mode althold").find("mode althold"), std::string::npos);
  EXPECT_NE(rig.cli("mode warp").find("unknown mode"), std::string::npos);
}

TEST(FlightCoreCli, GarbageLinesGetAnErrorNotACrash) {
  Rig rig;
  ASSERT_TRUE(rig.init());
  EXPECT_NE(rig.cli("arm now please").find("error"), std::string::npos);
  EXPECT_NE(rig.cli("frobnicate").find("error"), std::string::npos);
  rig.console.feed(std::string("\x01\x02\xff garbage\r\nstatus\r\n"));
  rig.run_ms(50);
  EXPECT_NE(rig.console.output().find("state disarmed"), std::string::npos);
}

TEST(FlightCoreMotors, DisarmedSendsStopArmedIdlesAtMotorIdle) {
  Rig rig;
  ASSERT_TRUE(rig.init());
  rig.run_ms(kSettleMs);
  EXPECT_FALSE(rig.esc.last().armed);
  for (std::size_t i = 0; i < 4; ++i) EXPECT_EQ(rig.esc.last().output[i], 0.0f);
  rig.sticks.arm = true;
  rig.run_ms(20);
  ASSERT_TRUE(rig.esc.last().armed);
  for (std::size_t i = 0; i < 4; ++i) EXPECT_GE(rig.esc.last().output[i], 0.05f - 1e-6f);
  EXPECT_TRUE(rig.quad.state().on_ground) << "idle must not lift off";
}

TEST(FlightClosedLoop, HoversInAltitudeHold) {
  Rig rig;
  ASSERT_TRUE(rig.init());
  rig.take_off_althold(1.5f);
  ASSERT_EQ(rig.core->vehicle().outputs().state, vehicle::ArmState::kFlying);
  const float h0 = rig.quad.altitude_m();
  EXPECT_GT(h0, 1.0f);
  float max_dev = 0.0f, max_tilt = 0.0f;
  for (int i = 0; i < 5000; ++i) {
    rig.step();
    max_dev = std::max(max_dev, std::fabs(rig.quad.altitude_m() - h0));
    max_tilt = std::max(max_tilt, rig.quad.tilt_deg());
  }
  EXPECT_LT(max_dev, 0.15f);
  EXPECT_LT(max_tilt, 3.0f);
  EXPECT_NEAR(rig.core->telemetry().altitude_m, rig.quad.altitude_m() + 0.05f, 0.1f);
}

TEST(FlightClosedLoop, AngleModeRollStepFollowsStick) {
  Rig rig;
  ASSERT_TRUE(rig.init());
  rig.take_off_althold(1.5f);
  rig.sticks.roll = 0.5f;  // 15 deg with angle_max 30
  const float target = 15.0f;
  const uint32_t rise_ms = rig.run_until(1000, [&] { return rig.quad.roll_deg() > 0.9f * target; });
  EXPECT_LT(rise_ms, 300u) << "rise to 90 % took " << rise_ms << " ms";
  float peak = 0.0f;
  for (int i = 0; i < 300; ++i) {
    rig.step();
    peak = std::max(peak, rig.quad.roll_deg());
  }
  EXPECT_NEAR(rig.quad.roll_deg(), target, 2.0f);
  EXPECT_LT(peak, target * 1.15f) << "overshoot";
  EXPECT_LT(std::fabs(rig.quad.pitch_deg()), 2.0f) << "roll step must not couple into pitch";
  // The firmware tracks its own estimate closely (the estimate itself drifts a little while
  // the vehicle accelerates sideways: accelerometer-based tilt correction).
  EXPECT_NEAR(rig.core->telemetry().euler_deg[0], target, 1.5f);
  rig.sticks.roll = 0.0f;
  rig.run_ms(800);
  EXPECT_LT(std::fabs(rig.core->telemetry().euler_deg[0]), 1.0f);
  EXPECT_LT(std::fabs(rig.quad.roll_deg()), 6.0f);
}

TEST(FlightClosedLoop, ImuStopTriggersFailsafeWithin100ms) {
  Rig rig;
  ASSERT_TRUE(rig.init());
  rig.take_off_althold(1.5f);
  rig.imu.set_silent(true);
  const uint32_t ms = rig.run_until(500, [&] {
    return rig.core->vehicle().outputs().failsafe(vehicle::Failsafe::kSensorTimeout);
  });
  EXPECT_LE(ms, 100u);
  EXPECT_EQ(rig.core->vehicle().outputs().action, vehicle::FailsafeAction::kLevelDescend);
  rig.run_ms(5);
  const auto& m = rig.esc.last();
  EXPECT_TRUE(m.armed);
  EXPECT_FLOAT_EQ(m.output[0], m.output[1]);
  EXPECT_FLOAT_EQ(m.output[0], m.output[2]);
  EXPECT_FLOAT_EQ(m.output[0], m.output[3]);
  // Descends without flipping, then the land detector stops the motors.
  const float h = rig.quad.altitude_m();
  float max_tilt = 0.0f;
  for (int i = 0; i < 15000 && rig.core->vehicle().outputs().armed(); ++i) {
    rig.step();
    max_tilt = std::max(max_tilt, rig.quad.tilt_deg());
  }
  EXPECT_LT(max_tilt, 20.0f);
  EXPECT_LT(rig.quad.altitude_m(), h);
  EXPECT_FALSE(rig.core->vehicle().outputs().armed());
  EXPECT_EQ(rig.core->vehicle().last_disarm_reason(), vehicle::DisarmReason::kFailsafeLanded);
}

TEST(FlightClosedLoop, RcLossLandsAndDisarms) {
  Rig rig;
  ASSERT_TRUE(rig.init());
  rig.take_off_althold(1.5f);
  rig.pilot.set_silent(true);
  const uint32_t ms = rig.run_until(2000, [&] {
    return rig.core->vehicle().outputs().action == vehicle::FailsafeAction::kLand;
  });
  EXPECT_GT(ms, 400u);
  EXPECT_LE(ms, 600u);
  const float h = rig.quad.altitude_m();
  rig.run_ms(1000);
  EXPECT_LT(rig.quad.altitude_m(), h - 0.2f) << "must descend";
  float max_tilt = 0.0f;
  const uint32_t t = rig.run_until(15000, [&] {
    max_tilt = std::max(max_tilt, rig.quad.tilt_deg());
    return !rig.core->vehicle().outputs().armed();
  });
  EXPECT_LT(t, 15000u);
  EXPECT_TRUE(rig.quad.state().on_ground);
  EXPECT_LT(max_tilt, 5.0f);
  EXPECT_EQ(rig.core->vehicle().last_disarm_reason(), vehicle::DisarmReason::kFailsafeLanded);
}

TEST(FlightClosedLoop, BatteryLowWarnsThenCriticalLandsAndDisarms) {
  RigOptions o;
  o.with_battery = true;
  Rig rig(o);
  ASSERT_TRUE(rig.init());
  rig.take_off_althold(1.5f);
  topics::BatteryStatus b{};
  ASSERT_NE(rig.core->topics().get<topics::BatteryStatus>().read(b), 0u);
  EXPECT_EQ(b.cell_count, 4) << "detected from the first sample";
  EXPECT_EQ(b.warning, 0);
  EXPECT_TRUE(b.connected);
  EXPECT_EQ(rig.core->vehicle().outputs().failsafes, 0);
  // 3.4 V a cell: low after 0.5 s, a warning only.
  rig.battery.voltage_v = 13.6f;
  const uint32_t low_ms = rig.run_until(2000, [&] {
    return rig.core->vehicle().outputs().failsafe(vehicle::Failsafe::kBatteryLow);
  });
  EXPECT_GE(low_ms, 500u);
  EXPECT_LE(low_ms, 620u);
  rig.run_ms(500);
  EXPECT_EQ(rig.core->vehicle().outputs().action, vehicle::FailsafeAction::kNone);
  EXPECT_NE(rig.cli("status").find("battery_low"), std::string::npos) << rig.cli("status");
  // 3.2 V a cell: critical, land, disarm on the ground.
  rig.battery.voltage_v = 12.8f;
  const uint32_t crit_ms = rig.run_until(2000, [&] {
    return rig.core->vehicle().outputs().action == vehicle::FailsafeAction::kLand;
  });
  EXPECT_LE(crit_ms, 620u);
  const uint32_t t = rig.run_until(15000, [&] { return !rig.core->vehicle().outputs().armed(); });
  EXPECT_LT(t, 15000u);
  EXPECT_TRUE(rig.quad.state().on_ground);
  EXPECT_EQ(rig.core->vehicle().last_disarm_reason(), vehicle::DisarmReason::kFailsafeLanded);
  rig.core->topics().get<topics::BatteryStatus>().read(b);
  EXPECT_EQ(b.warning, 2);
  EXPECT_FLOAT_EQ(b.voltage_cell_v, 3.2f);
  topics::FailsafeFlags f{};
  rig.core->topics().get<topics::FailsafeFlags>().read(f);
  EXPECT_EQ(f.battery_warning, 2);
}

TEST(FlightClosedLoop, BatteryTelemetryLossWarns) {
  RigOptions o;
  o.with_battery = true;
  Rig rig(o);
  ASSERT_TRUE(rig.init());
  rig.take_off_althold(1.5f);
  rig.battery.silent = true;
  const uint32_t ms = rig.run_until(4000, [&] {
    return rig.core->vehicle().outputs().failsafe(vehicle::Failsafe::kBatteryTelemetryLoss);
  });
  EXPECT_GE(ms, 1900u);
  EXPECT_LE(ms, 2120u);
  EXPECT_EQ(rig.core->vehicle().outputs().action, vehicle::FailsafeAction::kNone);
  rig.run_ms(20);   // the position task (100 Hz) publishes the timeout
  topics::BatteryStatus b{};
  rig.core->topics().get<topics::BatteryStatus>().read(b);
  EXPECT_FALSE(b.connected);
  topics::FailsafeFlags f{};
  rig.core->topics().get<topics::FailsafeFlags>().read(f);
  EXPECT_TRUE(f.battery_unhealthy);
  EXPECT_TRUE(rig.core->vehicle().outputs().armed());
}

TEST(FlightClosedLoop, PositionHoldKeepsPlaceFromFlow) {
  Rig rig;
  ASSERT_TRUE(rig.init());
  rig.take_off_althold(1.5f);
  rig.sticks.mode = hal::ModeSwitch::kPositionHold;
  rig.run_ms(500);
  ASSERT_EQ(rig.core->vehicle().outputs().mode, vehicle::Mode::kPositionHold);
  const auto p0 = rig.quad.state().pos_ned_m;
  float drift = 0.0f;
  for (int i = 0; i < 5000; ++i) {
    rig.step();
    const auto& p = rig.quad.state().pos_ned_m;
    drift = std::max(drift, std::hypot(p[0] - p0[0], p[1] - p0[1]));
  }
  EXPECT_LT(drift, 0.3f);
  EXPECT_NEAR(rig.quad.altitude_m(), 1.5f, 0.3f);
}

TEST(FlightClosedLoop, LandsAndAutoDisarmsWhenPilotDescends) {
  Rig rig;
  ASSERT_TRUE(rig.init());
  rig.take_off_althold(1.0f);
  rig.sticks.throttle = 0.0f;  // full descent demand
  const uint32_t t = rig.run_until(15000, [&] { return !rig.core->vehicle().outputs().armed(); });
  EXPECT_LT(t, 15000u);
  EXPECT_EQ(rig.core->vehicle().last_disarm_reason(), vehicle::DisarmReason::kLanded);
  EXPECT_TRUE(rig.quad.state().on_ground);
}

TEST(FlightHelpers, ShapeRateIsLinearAtZeroExpoAndKeepsFullScale) {
  EXPECT_FLOAT_EQ(stages::shape_rate(0.5f, 400.0f, 0.0f), 200.0f);
  EXPECT_FLOAT_EQ(stages::shape_rate(1.0f, 400.0f, 0.7f), 400.0f);
  EXPECT_FLOAT_EQ(stages::shape_rate(-1.0f, 400.0f, 0.7f), -400.0f);
  EXPECT_LT(stages::shape_rate(0.5f, 400.0f, 0.7f), 200.0f) << "expo softens the centre";
  EXPECT_FLOAT_EQ(stages::shape_rate(NAN, 400.0f, 0.3f), 0.0f);
}

TEST(FlightHelpers, DeadbandZeroesCentreAndRescales) {
  EXPECT_FLOAT_EQ(stages::apply_deadband(0.05f, 0.1f), 0.0f);
  EXPECT_FLOAT_EQ(stages::apply_deadband(1.0f, 0.1f), 1.0f);
  EXPECT_NEAR(stages::apply_deadband(0.55f, 0.1f), 0.5f, 1e-6f);
  EXPECT_NEAR(stages::apply_deadband(-0.55f, 0.1f), -0.5f, 1e-6f);
}

TEST(GyroCalibratorTest, AveragesBiasAtRest) {
  stages::GyroCalibrator c;
  c.set_config(200);
  for (int i = 0; i < 199; ++i) EXPECT_FALSE(c.update({0.01f, -0.02f, 0.005f}));
  EXPECT_TRUE(c.update({0.01f, -0.02f, 0.005f}));
  EXPECT_NEAR(c.bias()[0], 0.01f, 1e-6f);
  EXPECT_NEAR(c.bias()[1], -0.02f, 1e-6f);
}

TEST(GyroCalibratorTest, RestartsWhenVehicleMoves) {
  stages::GyroCalibrator c;
  c.set_config(100);
  for (int i = 0; i < 50; ++i) c.update({0.0f, 0.0f, 0.0f});
  c.update({0.5f, 0.0f, 0.0f});  // bumped
  EXPECT_EQ(c.restarts(), 1u);
  for (int i = 0; i < 98; ++i) EXPECT_FALSE(c.update({0.0f, 0.0f, 0.0f}));
  EXPECT_TRUE(c.update({0.0f, 0.0f, 0.0f}));
}

// Tasks::configure calls set_config on every parameter change: the same settings must not throw
// away the samples so far (a `set` of another parameter during calibration), new ones must.
TEST(GyroCalibratorTest, OnlyChangedSettingsRestartIt) {
  stages::GyroCalibrator c;
  c.set_config(100);
  for (int i = 0; i < 60; ++i) c.update({0.01f, 0.0f, 0.0f});
  c.set_config(100);
  for (int i = 0; i < 39; ++i) EXPECT_FALSE(c.update({0.01f, 0.0f, 0.0f}));
  EXPECT_TRUE(c.update({0.01f, 0.0f, 0.0f})) << "100 samples in all, across the repeated set_config";
  c.set_config(50);
  EXPECT_FALSE(c.done()) << "a new sample count starts over";
  for (int i = 0; i < 49; ++i) EXPECT_FALSE(c.update({0.01f, 0.0f, 0.0f}));
  EXPECT_TRUE(c.update({0.01f, 0.0f, 0.0f}));
}

}  // namespace

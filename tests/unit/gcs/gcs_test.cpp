// gcs::Link: heartbeat timing and fields, the parameter protocol against a small store
// (list, read by name and index, set accepted / refused with the old value and a STATUSTEXT).
#include "firmware/gcs/gcs.hpp"

#include <gtest/gtest.h>

#include <cmath>
#include <cstring>
#include <string>
#include <vector>

namespace mav = canopy::mavlink;
namespace params = canopy::params;
using canopy::gcs::Link;

namespace {

constexpr const char* kModes[] = {"RATE", "ANGLE", "HOLD"};
constexpr params::ParamDef kGroup[] = {
    params::float_param("rate_roll_p", 0.15f, 0.0f, 1.0f, "", "roll rate P gain"),
    params::int_param("loop_rate", 1000, 100, 8000, "Hz", "gyro loop rate"),
    params::bool_param("auto_fence", false, "fence in autonomous mode"),
    params::enum_param("mode_default", 1, kModes, "mode at boot"),
    params::float_param("abcdefghijklmnop", 2.0f, 0.0f, 10.0f, "", "a 16-character name"),
};
static_assert(params::check_group(kGroup) == params::DefError::kNone);

constexpr uint8_t kGcsSys = 255, kGcsComp = 190;

struct Fixture {
  params::ParamStore store;
  Link link{store, {}};
  mav::Parser rx;   // the ground station's parser
  uint8_t seq = 0;
  Fixture() { EXPECT_TRUE(store.add_group(kGroup)); }

  template <typename M>
  void send(const M& m) {
    std::array<uint8_t, mav::kMaxFrameLen> out{};
    auto n = mav::encode(m, {seq++, kGcsSys, kGcsComp}, out);
    link.receive(std::span<const uint8_t>(out.data(), *n), 0);
    link.end_of_input();
  }
  std::vector<mav::Frame> drain() {
    std::vector<mav::Frame> frames;
    for (auto f = link.next_frame(); !f.empty(); f = link.next_frame()) {
      rx.feed(f, [&](const mav::Frame& fr) { frames.push_back(fr); });
    }
    return frames;
  }
  template <typename M>
  std::vector<M> all(const std::vector<mav::Frame>& frames) {
    std::vector<M> out;
    for (const auto& f : frames) {
      M m{};
      if (mav::decode(f, m)) out.push_back(m);
    }
    return out;
  }
};

mav::ParamSet set_msg(const char* name, float v, uint8_t type) {
  mav::ParamSet m{};
  m.target_system = 1;
  m.target_component = 1;
  std::strncpy(m.param_id, name, sizeof m.param_id);
  m.param_value = v;
  m.param_type = type;
  return m;
}

std::string id(const mav::ParamValue& p) { return std::string(p.param_id, strnlen(p.param_id, 16)); }
std::string text(const mav::StatusText& s) { return std::string(s.text, strnlen(s.text, 50)); }

}  // namespace

TEST(GcsLink, HeartbeatOncePerSecondSaysQuadrotorAndArmed) {
  Fixture fx;
  fx.link.update({false, 2, mav::kMavStateStandby}, 0);
  fx.link.update({false, 2, mav::kMavStateStandby}, 500'000);
  fx.link.update({true, 3, mav::kMavStateActive}, 1'000'000);
  const auto frames = fx.drain();
  const auto hbs = fx.all<mav::Heartbeat>(frames);
  ASSERT_EQ(hbs.size(), 2u);
  EXPECT_EQ(frames[0].sysid, 1);
  EXPECT_EQ(frames[0].compid, 1);
  EXPECT_EQ(hbs[0].type, mav::kMavTypeQuadrotor);
  EXPECT_EQ(hbs[0].autopilot, mav::kMavAutopilotGeneric);
  EXPECT_EQ(hbs[0].base_mode & mav::kModeFlagSafetyArmed, 0);
  EXPECT_EQ(hbs[0].custom_mode, 2u);
  EXPECT_NE(hbs[1].base_mode & mav::kModeFlagSafetyArmed, 0);
  EXPECT_EQ(hbs[1].system_status, mav::kMavStateActive);
  EXPECT_EQ(hbs[1].mavlink_version, mav::kMavlinkVersion);
  EXPECT_EQ(frames[1].seq, frames[0].seq + 1);
}

TEST(GcsLink, ParamListSendsEveryParameterWithItsIndexCountAndType) {
  Fixture fx;
  fx.link.update({}, 0);
  (void)fx.drain();
  fx.send(mav::ParamRequestList{1, 1});
  std::vector<mav::ParamValue> values;
  for (int i = 0; i < 10; ++i) {   // paced over several updates
    fx.link.update({}, 1);
    for (const auto& p : fx.all<mav::ParamValue>(fx.drain())) values.push_back(p);
  }
  ASSERT_EQ(values.size(), std::size(kGroup));
  for (std::size_t i = 0; i < values.size(); ++i) {
    EXPECT_EQ(values[i].param_index, i);
    EXPECT_EQ(values[i].param_count, std::size(kGroup));
    EXPECT_EQ(id(values[i]), kGroup[i].name);
    EXPECT_EQ(values[i].param_type, canopy::gcs::mav_param_type(kGroup[i].type));
  }
  EXPECT_FLOAT_EQ(values[0].param_value, 0.15f);
  EXPECT_EQ(values[1].param_value, 1000.0f);
  EXPECT_EQ(values[2].param_value, 0.0f);
  EXPECT_EQ(values[3].param_value, 1.0f);
  EXPECT_EQ(id(values[4]), "abcdefghijklmnop");   // 16 characters, no NUL on the wire
}

TEST(GcsLink, ParamReadByNameAndByIndexAndUnknownNamesAreAnswered) {
  Fixture fx;
  mav::ParamRequestRead r{};
  r.target_system = 1;
  r.target_component = 0;   // MAV_COMP_ID_ALL
  std::strncpy(r.param_id, "loop_rate", sizeof r.param_id);
  r.param_index = -1;
  fx.send(r);
  r.param_index = 4;
  fx.send(r);
  r.param_index = -1;
  std::strncpy(r.param_id, "no_such_param", sizeof r.param_id);
  fx.send(r);
  r.param_index = 99;
  fx.send(r);
  const auto frames = fx.drain();
  const auto values = fx.all<mav::ParamValue>(frames);
  ASSERT_EQ(values.size(), 2u);
  EXPECT_EQ(id(values[0]), "loop_rate");
  EXPECT_EQ(values[0].param_index, 1);
  EXPECT_EQ(id(values[1]), "abcdefghijklmnop");
  const auto texts = fx.all<mav::StatusText>(frames);
  ASSERT_EQ(texts.size(), 2u);
  EXPECT_NE(text(texts[0]).find("no_such_param"), std::string::npos) << text(texts[0]);
  EXPECT_NE(text(texts[1]).find("99"), std::string::npos) << text(texts[1]);
  EXPECT_EQ(fx.link.stats().unknown_params.value, 2u);
}

TEST(GcsLink, ParamSetChangesTheStoreAndEchoesTheNewValue) {
  Fixture fx;
  fx.send(set_msg("rate_roll_p", 0.25f, mav::kParamTypeReal32));
  fx.send(set_msg("loop_rate", 500.0f, mav::kParamTypeInt32));
  fx.send(set_msg("auto_fence", 1.0f, mav::kParamTypeUint8));
  fx.send(set_msg("mode_default", 2.0f, mav::kParamTypeUint8));
  const auto values = fx.all<mav::ParamValue>(fx.drain());
  ASSERT_EQ(values.size(), 4u);
  EXPECT_FLOAT_EQ(values[0].param_value, 0.25f);
  EXPECT_EQ(values[1].param_value, 500.0f);
  EXPECT_FLOAT_EQ(fx.store.get_float("rate_roll_p").value(), 0.25f);
  EXPECT_EQ(fx.store.get_int("loop_rate").value(), 500);
  EXPECT_TRUE(fx.store.get_bool("auto_fence").value());
  EXPECT_EQ(fx.store.get_enum("mode_default").value(), 2);
  EXPECT_EQ(fx.link.stats().param_sets_accepted.value, 4u);
}

TEST(GcsLink, RefusedSetsAnswerTheOldValueAndSayWhy) {
  Fixture fx;
  fx.send(set_msg("rate_roll_p", 5.0f, mav::kParamTypeReal32));            // out of range
  fx.send(set_msg("rate_roll_p", std::nanf(""), mav::kParamTypeReal32));   // not finite
  fx.send(set_msg("loop_rate", 500.5f, mav::kParamTypeInt32));             // not an integer
  fx.send(set_msg("loop_rate", 500.0f, mav::kParamTypeReal32));            // wrong type
  fx.send(set_msg("auto_fence", 2.0f, mav::kParamTypeUint8));              // not 0/1
  fx.send(set_msg("mode_default", 7.0f, mav::kParamTypeUint8));            // no such mode
  const auto frames = fx.drain();
  const auto values = fx.all<mav::ParamValue>(frames);
  const auto texts = fx.all<mav::StatusText>(frames);
  ASSERT_EQ(values.size(), 6u);
  ASSERT_EQ(texts.size(), 6u);
  EXPECT_FLOAT_EQ(values[0].param_value, 0.15f);
  EXPECT_FLOAT_EQ(values[1].param_value, 0.15f);
  EXPECT_EQ(values[2].param_value, 1000.0f);
  EXPECT_EQ(values[3].param_value, 1000.0f);
  EXPECT_NE(text(texts[0]).find("range"), std::string::npos) << text(texts[0]);
  EXPECT_NE(text(texts[2]).find("integer"), std::string::npos) << text(texts[2]);
  EXPECT_NE(text(texts[3]).find("TYPE"), std::string::npos) << text(texts[3]);
  for (const auto& t : texts) EXPECT_EQ(t.severity, mav::kSeverityWarning);
  EXPECT_FLOAT_EQ(fx.store.get_float("rate_roll_p").value(), 0.15f);
  EXPECT_EQ(fx.store.get_int("loop_rate").value(), 1000);
  EXPECT_FALSE(fx.store.get_bool("auto_fence").value());
  EXPECT_EQ(fx.link.stats().param_sets_refused.value, 6u);
}

TEST(GcsLink, TheWriteGuardRefusesSetsWhileArmed) {
  Fixture fx;
  bool armed = true;
  fx.link.set_write_guard([](void* ctx) -> const char* { return *static_cast<bool*>(ctx) ? "vehicle is armed" : nullptr; },
                          &armed);
  fx.send(set_msg("loop_rate", 500.0f, mav::kParamTypeInt32));
  auto frames = fx.drain();
  ASSERT_EQ(fx.all<mav::ParamValue>(frames).size(), 1u);
  EXPECT_EQ(fx.all<mav::ParamValue>(frames)[0].param_value, 1000.0f);
  ASSERT_EQ(fx.all<mav::StatusText>(frames).size(), 1u);
  EXPECT_EQ(text(fx.all<mav::StatusText>(frames)[0]), "loop_rate: vehicle is armed");
  armed = false;
  fx.send(set_msg("loop_rate", 500.0f, mav::kParamTypeInt32));
  EXPECT_EQ(fx.store.get_int("loop_rate").value(), 500);
}

TEST(GcsLink, UnknownNamesAndOtherTargetsAreCountedNotApplied) {
  Fixture fx;
  fx.send(set_msg("no_such_param", 1.0f, mav::kParamTypeReal32));
  mav::ParamSet other = set_msg("loop_rate", 500.0f, mav::kParamTypeInt32);
  other.target_system = 7;
  fx.send(other);
  const auto frames = fx.drain();
  EXPECT_TRUE(fx.all<mav::ParamValue>(frames).empty());
  ASSERT_EQ(fx.all<mav::StatusText>(frames).size(), 1u);
  EXPECT_EQ(fx.link.stats().unknown_params.value, 1u);
  EXPECT_EQ(fx.link.stats().not_for_us.value, 1u);
  EXPECT_EQ(fx.store.get_int("loop_rate").value(), 1000);
}

TEST(GcsLink, AFullQueueDropsAndCountsInsteadOfBlocking) {
  Fixture fx;
  mav::ParamRequestRead r{};
  r.target_system = 1;
  r.param_index = 0;
  for (std::size_t i = 0; i < canopy::gcs::kQueueFrames + 3; ++i) fx.send(r);
  EXPECT_EQ(fx.link.queued(), canopy::gcs::kQueueFrames);
  EXPECT_EQ(fx.link.stats().queue_full.value, 3u);
  EXPECT_EQ(fx.drain().size(), canopy::gcs::kQueueFrames);
}

TEST(GcsLink, GarbageBetweenRequestsIsCountedAndTheLinkGoesOn) {
  Fixture fx;
  const uint8_t junk[] = {0xFD, 0x05, 0x00, 0x00, 0x01, 0xFF, 0x13};
  fx.link.receive(junk, 0);
  fx.link.end_of_input();
  fx.send(set_msg("loop_rate", 400.0f, mav::kParamTypeInt32));
  EXPECT_EQ(fx.store.get_int("loop_rate").value(), 400);
  EXPECT_GT(fx.link.parser_stats().drops(mav::Drop::kTruncated) + fx.link.parser_stats().garbage_bytes.value, 0u);
}

// ---- attached to topics and a vehicle: streams, commands, STATUSTEXT on changes --------------
namespace {

namespace topics = canopy::topics;
namespace vehicle = canopy::vehicle;

constexpr uint16_t kArmDisarm = 400, kSetMode = 176, kSetInterval = 511, kGetInterval = 510,
                   kRequestMessage = 512, kReboot = 246, kTakeoff = 22, kLand = 21;
constexpr uint64_t kPumpUs = 5'000;   // the SITL board's pump period

struct Attached : Fixture {
  topics::Hub hub;
  vehicle::Vehicle veh;
  Attached() { link.attach(hub, veh); }
  // Inputs under which every pre-arm check passes (angle mode, level, sticks low, link fresh).
  void healthy(uint64_t now_us) {
    vehicle::Inputs in{};
    in.now_us = now_us;
    in.imu_last_us = now_us;
    in.rc_last_us = now_us;
    in.imu_healthy = true;
    in.calibrated = true;
    in.attitude_valid = true;
    veh.update(in);
  }
  mav::CommandAck command(uint16_t cmd, float p1 = 0, float p2 = 0, float p7 = 0) {
    mav::CommandLong c{};
    c.target_system = 1;
    c.target_component = 1;
    c.command = cmd;
    c.param1 = p1;
    c.param2 = p2;
    c.param7 = p7;
    send(c);
    last = drain();
    const auto acks = all<mav::CommandAck>(last);
    EXPECT_EQ(acks.size(), 1u) << "command " << cmd;
    return acks.empty() ? mav::CommandAck{} : acks[0];
  }
  // Every STATUSTEXT, one a line, chunks (same id, chunk_seq 1, 2, ...) joined.
  std::string texts() {
    std::string s;
    for (const auto& t : all<mav::StatusText>(last)) {
      if (t.id != 0 && t.chunk_seq > 0 && !s.empty()) s.pop_back();
      s += text(t) + "\n";
    }
    return s;
  }
  std::vector<mav::Frame> last;
};

}  // namespace

TEST(GcsStreams, MessagesCarryTheTopicsAtTheirDefaultRates) {
  Attached fx;
  topics::VehicleAttitude att{};
  att.timestamp = 2'000'000;
  const float roll = 0.3f;   // about x: q = (cos r/2, sin r/2, 0, 0)
  att.q[0] = std::cos(roll / 2);
  att.q[1] = std::sin(roll / 2);
  att.valid = true;
  fx.hub.get<topics::VehicleAttitude>().publish(att);
  topics::VehicleLocalPosition pos{};
  pos.x = 1.5f;
  pos.z = -3.0f;
  pos.vy = 0.25f;
  fx.hub.get<topics::VehicleLocalPosition>().publish(pos);
  EXPECT_EQ(fx.link.interval_us(mav::AttitudeQuaternion::kId), 0);   // off on a radio: ask for it
  EXPECT_EQ(fx.command(kSetInterval, mav::AttitudeQuaternion::kId, 200'000).result, mav::kResultAccepted);
  std::vector<mav::Frame> frames;
  for (uint64_t t = 0; t < 1'000'000; t += kPumpUs) {   // one second of pumps
    fx.link.update({}, t);
    for (const auto& f : fx.drain()) frames.push_back(f);
  }
  const auto atts = fx.all<mav::Attitude>(frames);
  ASSERT_GE(atts.size(), 14u);   // 15 Hz
  EXPECT_LE(atts.size(), 16u);
  EXPECT_NEAR(atts[0].roll, roll, 1e-5);
  EXPECT_NEAR(atts[0].pitch, 0.0f, 1e-6);
  EXPECT_EQ(atts[0].time_boot_ms, 2000u);
  const auto q = fx.all<mav::AttitudeQuaternion>(frames);
  ASSERT_FALSE(q.empty());
  EXPECT_NEAR(q[0].q2, std::sin(roll / 2), 1e-6);
  const auto lp = fx.all<mav::LocalPositionNed>(frames);
  ASSERT_GE(lp.size(), 4u);   // 5 Hz
  EXPECT_EQ(lp[0].x, 1.5f);
  EXPECT_EQ(lp[0].z, -3.0f);
  EXPECT_EQ(lp[0].vy, 0.25f);
  const auto ss = fx.all<mav::SysStatus>(frames);
  ASSERT_EQ(ss.size(), 1u);   // 1 Hz
  EXPECT_NE(ss[0].onboard_control_sensors_present & 1u, 0u);     // gyro present
  EXPECT_EQ(ss[0].onboard_control_sensors_health & 1u, 0u);      // ... not healthy: no sample
  EXPECT_EQ(ss[0].voltage_battery, UINT16_MAX);                  // no battery monitor
  const auto ext = fx.all<mav::ExtendedSysState>(frames);
  ASSERT_EQ(ext.size(), 1u);
  EXPECT_EQ(ext[0].landed_state, mav::kLandedOnGround);
  EXPECT_FALSE(fx.all<mav::HighresImu>(frames).empty());
  EXPECT_FALSE(fx.all<mav::RcChannels>(frames).empty());
  EXPECT_FALSE(fx.all<mav::ServoOutputRaw>(frames).empty());
  EXPECT_EQ(fx.link.stats().queue_full.value, 0u);
}

TEST(GcsStreams, BatteryStatusFeedsSysStatusAndBatteryStatus) {
  Attached fx;
  std::vector<mav::Frame> frames;
  for (uint64_t t = 0; t < 1'000'000; t += kPumpUs) {
    fx.link.update({}, t);
    for (const auto& f : fx.drain()) frames.push_back(f);
  }
  EXPECT_TRUE(fx.all<mav::BatteryStatus>(frames).empty()) << "no battery monitor: BATTERY_STATUS not offered";
  topics::BatteryStatus b{};
  b.timestamp = 1'500'000;
  b.voltage_v = 13.6f;
  b.voltage_cell_v = 3.4f;
  b.current_a = 7.25f;
  b.remaining = 0.42f;
  b.temperature = 31.5f;
  b.cell_count = 4;
  b.warning = 1;   // low
  b.connected = true;
  fx.hub.get<topics::BatteryStatus>().publish(b);
  frames.clear();
  for (uint64_t t = 1'000'000; t < 3'000'000; t += kPumpUs) {
    fx.link.update({}, t);
    for (const auto& f : fx.drain()) frames.push_back(f);
  }
  auto ss = fx.all<mav::SysStatus>(frames);
  ASSERT_EQ(ss.size(), 2u);   // 1 Hz
  ss.erase(ss.begin());
  EXPECT_EQ(ss[0].voltage_battery, 13600);
  EXPECT_EQ(ss[0].current_battery, 725);
  EXPECT_EQ(ss[0].battery_remaining, 42);
  EXPECT_NE(ss[0].onboard_control_sensors_present & (1u << 25), 0u) << "MAV_SYS_STATUS_SENSOR_BATTERY";
  EXPECT_EQ(ss[0].onboard_control_sensors_health & (1u << 25), 0u) << "a low battery is not healthy";
  const auto bs = fx.all<mav::BatteryStatus>(frames);
  ASSERT_EQ(bs.size(), 1u);   // 0.5 Hz
  EXPECT_EQ(bs[0].voltages[0], 13600);
  EXPECT_EQ(bs[0].voltages[1], UINT16_MAX);
  EXPECT_EQ(bs[0].current_battery, 725);
  EXPECT_EQ(bs[0].battery_remaining, 42);
  EXPECT_EQ(bs[0].temperature, 3150);
  EXPECT_EQ(bs[0].charge_state, 2) << "MAV_BATTERY_CHARGE_STATE_LOW";
}

TEST(GcsStreams, SetMessageIntervalChangesTheRateAndIsReadBack) {
  Attached fx;
  EXPECT_EQ(fx.command(kSetInterval, mav::Attitude::kId, 50'000).result, mav::kResultAccepted);
  EXPECT_EQ(fx.link.interval_us(mav::Attitude::kId), 50'000);
  fx.command(kGetInterval, mav::Attitude::kId);
  auto mi = fx.all<mav::MessageInterval>(fx.last);
  ASSERT_EQ(mi.size(), 1u);
  EXPECT_EQ(mi[0].message_id, mav::Attitude::kId);
  EXPECT_EQ(mi[0].interval_us, 50'000);
  std::size_t n = 0;
  for (uint64_t t = 0; t < 1'000'000; t += kPumpUs) {
    fx.link.update({}, t);
    n += fx.all<mav::Attitude>(fx.drain()).size();
  }
  EXPECT_GE(n, 19u);   // 20 Hz now
  EXPECT_LE(n, 21u);
  EXPECT_EQ(fx.command(kSetInterval, mav::Attitude::kId, -1).result, mav::kResultAccepted);   // off
  fx.command(kGetInterval, mav::Attitude::kId);
  mi = fx.all<mav::MessageInterval>(fx.last);
  ASSERT_EQ(mi.size(), 1u);
  EXPECT_EQ(mi[0].interval_us, -1);
  for (uint64_t t = 1'000'000; t < 2'000'000; t += kPumpUs) {
    fx.link.update({}, t);
    EXPECT_TRUE(fx.all<mav::Attitude>(fx.drain()).empty());
  }
  EXPECT_EQ(fx.command(kSetInterval, mav::Attitude::kId, 0).result, mav::kResultAccepted);   // default
  EXPECT_EQ(fx.link.interval_us(mav::Attitude::kId), 66'667);
  // Refused: a message that is not a stream, faster than 100 Hz, a fraction of a microsecond.
  EXPECT_EQ(fx.command(kSetInterval, 9999, 100'000).result, mav::kResultDenied);
  EXPECT_NE(fx.texts().find("not a stream"), std::string::npos);
  EXPECT_EQ(fx.command(kSetInterval, mav::Attitude::kId, 100).result, mav::kResultDenied);
  EXPECT_EQ(fx.command(kSetInterval, mav::Attitude::kId, 20'000.5f).result, mav::kResultDenied);
  EXPECT_EQ(fx.link.interval_us(mav::Attitude::kId), 66'667);
}

TEST(GcsCommands, ArmIsRefusedWithTheVehiclesReasonsThenAccepted) {
  Attached fx;
  const mav::CommandAck no = fx.command(kArmDisarm, 1);
  EXPECT_EQ(no.result, mav::kResultDenied);
  EXPECT_EQ(no.command, kArmDisarm);
  EXPECT_EQ(no.target_system, kGcsSys);
  EXPECT_EQ(no.target_component, kGcsComp);
  const std::string why = fx.texts();
  EXPECT_NE(why.find("arm refused: sensors_unhealthy"), std::string::npos) << why;
  EXPECT_NE(why.find("not_calibrated"), std::string::npos) << why;
  EXPECT_FALSE(fx.veh.outputs().armed());
  EXPECT_EQ(fx.command(kArmDisarm, 1, 21196).result, mav::kResultDenied);   // no forced arming
  EXPECT_FALSE(fx.veh.outputs().armed());

  fx.healthy(1'000'000);
  EXPECT_EQ(fx.command(kArmDisarm, 1).result, mav::kResultAccepted);
  EXPECT_TRUE(fx.veh.outputs().armed());
  fx.link.update({}, 2'000'000);
  const auto hb = fx.all<mav::Heartbeat>(fx.drain());
  ASSERT_EQ(hb.size(), 1u);
  EXPECT_NE(hb[0].base_mode & mav::kModeFlagSafetyArmed, 0);   // from the vehicle, not the caller
  EXPECT_EQ(hb[0].custom_mode, static_cast<uint32_t>(vehicle::Mode::kAngle));
  EXPECT_EQ(fx.command(kArmDisarm, 0).result, mav::kResultAccepted);
  EXPECT_FALSE(fx.veh.outputs().armed());
  EXPECT_EQ(fx.command(kArmDisarm, 2).result, mav::kResultDenied);
}

TEST(GcsCommands, SetModeTakesCanopysModesAndRefusesOthersWithAReason) {
  Attached fx;
  fx.healthy(1'000'000);
  EXPECT_EQ(fx.command(kSetMode, 1, static_cast<float>(vehicle::Mode::kRate)).result, mav::kResultAccepted);
  EXPECT_EQ(fx.veh.outputs().mode, vehicle::Mode::kRate);
  EXPECT_EQ(fx.command(kSetMode, 1, 9).result, mav::kResultDenied);   // no mode 9
  EXPECT_NE(fx.texts().find("no mode 9"), std::string::npos) << fx.texts();
  EXPECT_EQ(fx.command(kSetMode, 1, 1.5f).result, mav::kResultDenied);
  EXPECT_EQ(fx.command(kSetMode, 0, 1).result, mav::kResultDenied);   // not a custom mode
  EXPECT_EQ(fx.command(kSetMode, 1, static_cast<float>(vehicle::Mode::kPositionHold)).result,
            canopy::gcs::kResultTemporarilyRejected);   // no position estimate
  EXPECT_NE(fx.texts().find("mode poshold refused"), std::string::npos) << fx.texts();
  EXPECT_EQ(fx.veh.outputs().mode, vehicle::Mode::kRate);
}

TEST(GcsCommands, LandFliesTheLandActionAndRefusesWithAReason) {
  Attached fx;
  fx.healthy(1'000'000);
  EXPECT_EQ(fx.command(kLand).result, mav::kResultDenied);
  EXPECT_NE(fx.texts().find("land: not armed"), std::string::npos) << fx.texts();
  ASSERT_EQ(fx.command(kArmDisarm, 1).result, mav::kResultAccepted);
  EXPECT_EQ(fx.command(kLand).result, mav::kResultDenied);   // healthy() gives no altitude
  EXPECT_NE(fx.texts().find("land: no altitude estimate"), std::string::npos) << fx.texts();
  EXPECT_EQ(fx.veh.outputs().action, vehicle::FailsafeAction::kNone);
  vehicle::Inputs in{};
  in.now_us = 1'010'000;
  in.imu_last_us = in.rc_last_us = in.now_us;
  in.imu_healthy = in.calibrated = in.attitude_valid = in.altitude_valid = true;
  in.altitude_m = 2.0f;
  fx.veh.update(in);
  EXPECT_EQ(fx.command(kLand, 0, 0, std::nanf("")).result, mav::kResultAccepted);   // NaN: "here"
  EXPECT_EQ(fx.veh.outputs().action, vehicle::FailsafeAction::kLand);
  EXPECT_EQ(fx.veh.outputs().failsafes, 0u);
}

TEST(GcsCommands, RequestsRebootUnknownCommandsAndNaN) {
  Attached fx;
  EXPECT_EQ(fx.command(kRequestMessage, mav::AutopilotVersion::kId).result, mav::kResultAccepted);
  const auto av = fx.all<mav::AutopilotVersion>(fx.last);
  ASSERT_EQ(av.size(), 1u);
  EXPECT_EQ(av[0].flight_sw_version, 0x000000FFu);   // Config's default "0.0.0", official
  EXPECT_EQ(fx.command(kRequestMessage, mav::ExtendedSysState::kId).result, mav::kResultAccepted);
  EXPECT_EQ(fx.all<mav::ExtendedSysState>(fx.last).size(), 1u);
  EXPECT_EQ(fx.command(kRequestMessage, 9999).result, mav::kResultDenied);
  EXPECT_EQ(fx.command(kReboot, 1).result, mav::kResultUnsupported);
  EXPECT_EQ(fx.command(kTakeoff, 0, 0, 3).result, mav::kResultUnsupported);
  EXPECT_EQ(fx.command(31337).result, mav::kResultUnsupported);
  EXPECT_EQ(fx.command(kArmDisarm, std::nanf("")).result, mav::kResultDenied);
  EXPECT_NE(fx.texts().find("NaN"), std::string::npos);
  EXPECT_EQ(fx.link.stats().commands_unsupported.value, 3u);
  EXPECT_EQ(fx.link.stats().commands_accepted.value, 2u);
  EXPECT_EQ(fx.link.stats().commands_refused.value, 2u);
}

TEST(GcsStatusText, ArmingModeAndFailsafeChangesAreSaid) {
  Attached fx;
  topics::VehicleStatus s{};
  s.nav_state = static_cast<uint8_t>(vehicle::Mode::kAngle);
  fx.hub.get<topics::VehicleStatus>().publish(s);
  fx.link.update({}, 0);
  fx.last = fx.drain();
  EXPECT_EQ(fx.texts(), "mode angle\n");
  s.arming_state = static_cast<uint8_t>(vehicle::ArmState::kLanded);
  s.failsafe_flags = 1u << static_cast<unsigned>(vehicle::Failsafe::kPilotLinkLoss);
  s.failsafe_action = static_cast<uint8_t>(vehicle::FailsafeAction::kLand);
  fx.hub.get<topics::VehicleStatus>().publish(s);
  fx.link.update({}, kPumpUs);
  fx.last = fx.drain();
  const std::string t = fx.texts();
  EXPECT_NE(t.find("armed (mode angle)"), std::string::npos) << t;
  EXPECT_NE(t.find("failsafe pilot_link_loss: land"), std::string::npos) << t;
  fx.link.update({}, 2 * kPumpUs);   // nothing new: nothing said
  fx.last = fx.drain();
  EXPECT_EQ(fx.texts(), "");
}

TEST(GcsManualControl, SticksAreScaledOnceEachAndOutOfRangeIsRefused) {
  Attached fx;
  fx.healthy(1'000'000);
  ASSERT_FALSE(fx.veh.arm(vehicle::Source::kCommand).failed);
  canopy::hal::PilotSticks s{};
  EXPECT_EQ(fx.link.manual_input().read(s), canopy::hal::ReadStatus::kNoData);   // nothing yet
  mav::ManualControl m{};
  m.target = 1;
  m.x = 500;      // forward: nose down
  m.y = -250;
  m.z = 400;
  m.r = canopy::gcs::kManualAxisInvalid;   // no yaw axis: centred
  fx.send(m);
  ASSERT_EQ(fx.link.manual_input().read(s), canopy::hal::ReadStatus::kNew);
  EXPECT_FLOAT_EQ(s.pitch, -0.5f);
  EXPECT_FLOAT_EQ(s.roll, -0.25f);
  EXPECT_FLOAT_EQ(s.throttle, 0.4f);
  EXPECT_FLOAT_EQ(s.yaw, 0.0f);
  EXPECT_TRUE(s.arm);   // the switches follow the vehicle: no disarm edge
  EXPECT_EQ(s.mode, canopy::hal::ModeSwitch::kAngle);
  EXPECT_EQ(fx.link.manual_input().read(s), canopy::hal::ReadStatus::kNoData);   // once each
  m.x = 1001;
  fx.send(m);
  m.x = 0;
  m.z = canopy::gcs::kManualAxisInvalid;   // thrust must be given
  fx.send(m);
  EXPECT_EQ(fx.link.manual_input().read(s), canopy::hal::ReadStatus::kNoData);
  EXPECT_EQ(fx.link.stats().manual_refused.value, 2u);
  EXPECT_EQ(fx.link.stats().manual_accepted.value, 1u);
  fx.last = fx.drain();
  EXPECT_EQ(fx.all<mav::StatusText>(fx.last).size(), 2u);   // one refusal said (two chunks)
  m.target = 7;   // another vehicle's
  m.z = 100;
  fx.send(m);
  EXPECT_EQ(fx.link.manual_input().read(s), canopy::hal::ReadStatus::kNoData);
}

TEST(GcsUnsupported, WithoutATrajectoryInputMissionsAndOffboardAreRefusedAndLogListIsEmpty) {
  Attached fx;   // attached without the core's trajectory topic
  mav::MissionCount mc{};
  mc.target_system = 1;
  mc.target_component = 1;
  mc.count = 3;
  fx.send(mc);
  fx.last = fx.drain();
  const auto acks = fx.all<mav::MissionAck>(fx.last);
  ASSERT_EQ(acks.size(), 1u);
  EXPECT_EQ(acks[0].type, canopy::gcs::kMissionUnsupported);
  EXPECT_EQ(acks[0].target_system, kGcsSys);
  EXPECT_NE(fx.texts().find("no trajectory input"), std::string::npos) << fx.texts();
  mav::SetPositionTargetLocalNed sp{};
  sp.target_system = 1;
  sp.target_component = 1;
  fx.send(sp);
  fx.send(sp);
  fx.last = fx.drain();
  EXPECT_EQ(fx.texts(), "offboard: no trajectory input on this board\n");   // said once
  EXPECT_EQ(fx.link.stats().offboard_refused.value, 2u);
  mav::LogRequestList ll{};
  ll.target_system = 1;
  ll.target_component = 1;
  ll.end = 0xFFFF;
  fx.send(ll);
  const auto entries = fx.all<mav::LogEntry>(fx.drain());
  ASSERT_EQ(entries.size(), 1u);
  EXPECT_EQ(entries[0].num_logs, 0u);
  EXPECT_EQ(fx.link.stats().unsupported.value, 1u);
  EXPECT_EQ(fx.link.stats().mission_refused.value, 1u);
}

TEST(GcsStreams, ACoarsePumpDoesNotSlowAStream) {
  Attached fx;   // canopy-fw pumps every 5 ms, but every 20 ms while it waits for an idle bus
  std::size_t n = 0;
  for (uint64_t t = 0; t < 2'000'000; t += 4 * kPumpUs) {
    fx.link.update({}, t);
    n += fx.all<mav::Attitude>(fx.drain()).size();
  }
  EXPECT_GE(n, 29u);   // 15 Hz for 2 s, not the 12.5 Hz of "next = now + interval"
  EXPECT_LE(n, 31u);
}

// gcs::Link with a trajectory topic: NAV_TAKEOFF, offboard setpoints (refusals, entry, the
// loss failsafe: hold, then land) and missions (upload, refusals by MAV_MISSION_RESULT,
// download, clear, set current, flying the items with MISSION_ITEM_REACHED).
#include <gtest/gtest.h>

#include <cmath>
#include <cstring>
#include <string>
#include <vector>

#include "firmware/gcs/gcs.hpp"

namespace mav = canopy::mavlink;
namespace params = canopy::params;
namespace topics = canopy::topics;
namespace vehicle = canopy::vehicle;
namespace gcs = canopy::gcs;

namespace {

constexpr uint8_t kGcsSys = 255, kGcsComp = 190;
constexpr uint16_t kArmDisarm = 400, kSetMode = 176, kTakeoff = 22;
constexpr uint64_t kPumpUs = 5'000;
constexpr uint16_t kPositionOnly = 0x0DF8;   // type_mask: velocity, acceleration, yaw, yaw rate ignored
constexpr uint16_t kWaypoint = 16, kLand = 21;

struct Guided {
  params::ParamStore store;
  gcs::Link link{store, {}};
  topics::Hub hub;
  vehicle::Vehicle veh;
  mav::Parser rx;
  uint8_t seq = 0;
  uint64_t now = 1'000'000;
  std::vector<mav::Frame> last;
  Guided() {
    EXPECT_TRUE(store.add_group(gcs::kLinkParams.defs));
    link.attach(hub, veh, &hub.get<topics::TrajectorySetpoint>());
    at(0, 0, 0);
  }
  // The vehicle at (x, y, z) NED, on the ground at z = 0, every estimate valid.
  void at(float x, float y, float z) {
    topics::VehicleLocalPosition p{};
    p.x = x;
    p.y = y;
    p.z = z;
    p.dist_bottom = -z;
    p.xy_valid = p.z_valid = true;
    hub.get<topics::VehicleLocalPosition>().publish(p);
    topics::VehicleAttitude a{};
    a.q[0] = 1.0f;
    a.valid = true;
    hub.get<topics::VehicleAttitude>().publish(a);
    vehicle::Inputs in{};
    in.now_us = now;
    in.imu_last_us = in.rc_last_us = now;
    in.imu_healthy = in.calibrated = in.attitude_valid = in.altitude_valid = in.position_valid = true;
    in.altitude_m = -z;
    in.collective = 0.5f;
    veh.update(in);
  }
  template <typename M>
  void send(const M& m) {
    std::array<uint8_t, mav::kMaxFrameLen> out{};
    auto n = mav::encode(m, {seq++, kGcsSys, kGcsComp}, out);
    link.receive(std::span<const uint8_t>(out.data(), *n), now);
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
  std::vector<M> all(const std::vector<mav::Frame>& frames) const {
    std::vector<M> out;
    for (const auto& f : frames) {
      M m{};
      if (mav::decode(f, m)) out.push_back(m);
    }
    return out;
  }
  std::string texts() const {
    std::string s;
    for (const auto& t : all<mav::StatusText>(last)) s += std::string(t.text, strnlen(t.text, 50)) + "\n";
    return s;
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
    EXPECT_EQ(acks.size(), 1u);
    return acks.empty() ? mav::CommandAck{} : acks[0];
  }
  // Pumps the link for dt_us; every frame it sends lands in `last`.
  void run(uint64_t dt_us) {
    last.clear();
    for (uint64_t end = now + dt_us; now < end; now += kPumpUs) {
      link.update({}, now);
      for (const auto& f : drain()) last.push_back(f);
    }
  }
  topics::TrajectorySetpoint target() const {
    topics::TrajectorySetpoint t{};
    EXPECT_NE(hub.get<topics::TrajectorySetpoint>().read(t), 0u) << "nothing published";
    return t;
  }
  mav::SetPositionTargetLocalNed setpoint(float x, float y, float z) const {
    mav::SetPositionTargetLocalNed m{};
    m.target_system = 1;
    m.target_component = 1;
    m.coordinate_frame = 1;   // MAV_FRAME_LOCAL_NED
    m.type_mask = kPositionOnly;
    m.x = x;
    m.y = y;
    m.z = z;
    return m;
  }
  void arm() { ASSERT_EQ(command(kArmDisarm, 1).result, mav::kResultAccepted) << texts(); }
};

mav::MissionItemInt item(uint16_t seq, uint16_t cmd, float x, float y, float z) {
  mav::MissionItemInt m{};
  m.target_system = 1;
  m.target_component = 1;
  m.seq = seq;
  m.frame = 1;
  m.command = cmd;
  m.autocontinue = 1;
  m.param4 = std::nanf("");
  m.x = static_cast<int32_t>(std::lround(x * 1e4f));
  m.y = static_cast<int32_t>(std::lround(y * 1e4f));
  m.z = z;
  return m;
}

mav::MissionCount count_msg(uint16_t n) {
  mav::MissionCount m{};
  m.target_system = 1;
  m.target_component = 1;
  m.count = n;
  return m;
}

}  // namespace

TEST(GcsTakeoff, ClimbsToParam7AndRefusesWithReasons) {
  Guided fx;
  EXPECT_EQ(fx.command(kTakeoff, 0, 0, 3).result, mav::kResultDenied);
  EXPECT_NE(fx.texts().find("takeoff: not armed"), std::string::npos) << fx.texts();
  fx.arm();
  EXPECT_EQ(fx.command(kTakeoff, 0, 0, std::nanf("")).result, mav::kResultDenied);
  EXPECT_NE(fx.texts().find("altitude (param7) nan"), std::string::npos) << fx.texts();
  EXPECT_EQ(fx.command(kTakeoff, 0, 0, 51).result, mav::kResultDenied);
  EXPECT_EQ(fx.command(kTakeoff, 0, 0, 3).result, mav::kResultAccepted) << fx.texts();
  EXPECT_EQ(fx.veh.outputs().mode, vehicle::Mode::kTakeoff);
  EXPECT_FLOAT_EQ(fx.target().position[2], -3.0f);
  EXPECT_FLOAT_EQ(fx.target().position[0], 0.0f);
  // COMMAND_INT: z is param7.
  mav::CommandInt ci{};
  ci.target_system = 1;
  ci.target_component = 1;
  ci.command = kTakeoff;
  ci.z = 4.0f;
  fx.send(ci);
  const auto acks = fx.all<mav::CommandAck>(fx.drain());
  ASSERT_EQ(acks.size(), 1u);
  EXPECT_EQ(acks[0].result, mav::kResultAccepted);
  EXPECT_FLOAT_EQ(fx.target().position[2], -4.0f);
  // Takeoff is not a mode to enter by number.
  EXPECT_EQ(fx.command(kSetMode, 1, static_cast<float>(vehicle::Mode::kTakeoff)).result,
            gcs::kResultTemporarilyRejected);
}

TEST(GcsOffboard, EntryNeedsARecentSetpointAndBadSetpointsAreRefusedAndCounted) {
  Guided fx;
  fx.arm();
  const float offboard = static_cast<float>(vehicle::Mode::kOffboard);
  EXPECT_EQ(fx.command(kSetMode, 1, offboard).result, gcs::kResultTemporarilyRejected);
  EXPECT_NE(fx.texts().find("no recent setpoint"), std::string::npos) << fx.texts();
  auto sp = fx.setpoint(std::nanf(""), 0, -3);
  fx.send(sp);
  fx.send(sp);   // a run of refusals is said once
  sp = fx.setpoint(0, 0, -3);
  sp.coordinate_frame = 8;   // MAV_FRAME_BODY_NED
  fx.send(sp);
  sp = fx.setpoint(2000, 0, -3);   // out of range
  fx.send(sp);
  sp = fx.setpoint(0, 0, -3);
  sp.type_mask = static_cast<uint16_t>(0x0FFF & ~0x0040);   // an acceleration
  fx.send(sp);
  sp = fx.setpoint(0, 0, -3);
  sp.type_mask = static_cast<uint16_t>(kPositionOnly | 0x0004);   // z has neither position nor velocity
  fx.send(sp);
  fx.last = fx.drain();
  EXPECT_EQ(fx.texts(), "offboard: x nan refused (|x| <= 1000 m)\n") << fx.texts();
  EXPECT_EQ(fx.link.stats().offboard_refused.value, 6u);
  EXPECT_EQ(fx.link.stats().offboard_accepted.value, 0u);
  EXPECT_EQ(fx.command(kSetMode, 1, offboard).result, gcs::kResultTemporarilyRejected);

  fx.send(fx.setpoint(4, 0, -3));
  EXPECT_EQ(fx.command(kSetMode, 1, offboard).result, mav::kResultAccepted) << fx.texts();
  EXPECT_EQ(fx.veh.outputs().mode, vehicle::Mode::kOffboard);
  fx.run(kPumpUs);
  EXPECT_FLOAT_EQ(fx.target().position[0], 4.0f);
  EXPECT_FLOAT_EQ(fx.target().position[2], -3.0f);
  EXPECT_TRUE(std::isnan(fx.target().yaw) || fx.target().yaw == 0.0f);
  // Velocity only in x (position ignored): the topic carries NaN there and the velocity.
  auto v = fx.setpoint(0, 0, -3);
  v.type_mask = static_cast<uint16_t>((kPositionOnly & ~0x0008) | 0x0001);   // vx instead of x
  v.vx = 1.5f;
  fx.send(v);
  fx.run(kPumpUs);
  EXPECT_TRUE(std::isnan(fx.target().position[0]));
  EXPECT_FLOAT_EQ(fx.target().velocity[0], 1.5f);
}

TEST(GcsOffboard, LostSetpointsHoldThenLand) {
  Guided fx;
  fx.arm();
  fx.at(1, 2, -3);
  fx.send(fx.setpoint(4, 0, -3));
  ASSERT_EQ(fx.command(kSetMode, 1, static_cast<float>(vehicle::Mode::kOffboard)).result, mav::kResultAccepted);
  fx.run(900'000);   // within of_loss_t (1 s)
  EXPECT_FLOAT_EQ(fx.target().position[0], 4.0f);
  EXPECT_EQ(fx.texts(), "");
  fx.run(200'000);   // past it: hold where the vehicle is
  EXPECT_NE(fx.texts().find("offboard: no setpoint for 1.0 s: hold"), std::string::npos) << fx.texts();
  EXPECT_FLOAT_EQ(fx.target().position[0], 1.0f);
  EXPECT_FLOAT_EQ(fx.target().position[1], 2.0f);
  EXPECT_EQ(fx.link.stats().offboard_losses.value, 1u);
  EXPECT_EQ(fx.veh.outputs().action, vehicle::FailsafeAction::kNone);
  fx.at(1, 2, -3);
  fx.run(4'800'000);   // of_land_t (5 s) of holding, not yet
  EXPECT_EQ(fx.veh.outputs().action, vehicle::FailsafeAction::kNone);
  fx.run(200'000);
  EXPECT_NE(fx.texts().find("offboard: setpoints lost: land"), std::string::npos) << fx.texts();
  EXPECT_EQ(fx.veh.outputs().action, vehicle::FailsafeAction::kLand);
}

TEST(GcsOffboard, SetpointsBackDuringTheHoldResume) {
  Guided fx;
  ASSERT_TRUE(fx.store.set_float("of_loss_t", 0.5f));
  fx.arm();
  fx.send(fx.setpoint(4, 0, -3));
  ASSERT_EQ(fx.command(kSetMode, 1, static_cast<float>(vehicle::Mode::kOffboard)).result, mav::kResultAccepted);
  fx.run(600'000);
  EXPECT_NE(fx.texts().find("hold"), std::string::npos) << fx.texts();
  fx.send(fx.setpoint(0, 4, -3));
  fx.run(kPumpUs);
  EXPECT_NE(fx.texts().find("offboard: setpoints back"), std::string::npos) << fx.texts();
  EXPECT_FLOAT_EQ(fx.target().position[1], 4.0f);
}

namespace {

// Uploads items as a ground station does: MISSION_COUNT, then each MISSION_REQUEST_INT answered.
std::vector<mav::MissionAck> upload(Guided& fx, const std::vector<mav::MissionItemInt>& items) {
  fx.send(count_msg(static_cast<uint16_t>(items.size())));
  std::vector<mav::MissionAck> acks;
  for (int guard = 0; guard < 64; ++guard) {
    const auto frames = fx.drain();
    for (const auto& a : fx.all<mav::MissionAck>(frames)) acks.push_back(a);
    const auto reqs = fx.all<mav::MissionRequestInt>(frames);
    if (reqs.empty()) break;
    EXPECT_EQ(reqs[0].target_system, kGcsSys);
    fx.send(items.at(reqs[0].seq));
  }
  return acks;
}

}  // namespace

TEST(GcsMission, UploadDownloadAndRefusalsByResultCode) {
  Guided fx;
  const std::vector<mav::MissionItemInt> three = {item(0, kWaypoint, 0, 0, -3), item(1, kWaypoint, 4, 0, -3),
                                                  item(2, kLand, 4, 4, 0)};
  auto acks = upload(fx, three);
  ASSERT_EQ(acks.size(), 1u);
  EXPECT_EQ(acks[0].type, gcs::kMissionAccepted);
  ASSERT_EQ(fx.link.mission().size(), 3u);
  EXPECT_FLOAT_EQ(fx.link.mission()[1].x, 4.0f);   // metres x 1e4 on the wire
  EXPECT_FLOAT_EQ(fx.link.mission()[2].y, 4.0f);

  // Download.
  mav::MissionRequestList rl{};
  rl.target_system = 1;
  rl.target_component = 1;
  fx.send(rl);
  const auto counts = fx.all<mav::MissionCount>(fx.drain());
  ASSERT_EQ(counts.size(), 1u);
  EXPECT_EQ(counts[0].count, 3u);
  mav::MissionRequestInt rq{};
  rq.target_system = 1;
  rq.target_component = 1;
  rq.seq = 1;
  fx.send(rq);
  const auto got = fx.all<mav::MissionItemInt>(fx.drain());
  ASSERT_EQ(got.size(), 1u);
  EXPECT_EQ(got[0].x, 40000);
  EXPECT_EQ(got[0].command, kWaypoint);
  EXPECT_EQ(got[0].frame, 1u);
  rq.seq = 3;
  fx.send(rq);
  fx.last = fx.drain();
  ASSERT_EQ(fx.all<mav::MissionAck>(fx.last).size(), 1u);
  EXPECT_EQ(fx.all<mav::MissionAck>(fx.last)[0].type, gcs::kMissionInvalidSequence);

  // Refusals: each leaves the stored mission as it was.
  auto bad = three;
  bad[1].frame = 0;   // MAV_FRAME_GLOBAL
  EXPECT_EQ(upload(fx, bad).at(0).type, gcs::kMissionUnsupportedFrame);
  bad = three;
  bad[1].command = 183;   // DO_SET_SERVO
  EXPECT_EQ(upload(fx, bad).at(0).type, gcs::kMissionUnsupported);
  bad = three;
  bad[2].z = std::nanf("");
  EXPECT_EQ(upload(fx, bad).at(0).type, gcs::kMissionInvalidZ);
  bad = three;
  bad[0].x = 20'000'000;   // 2 km
  EXPECT_EQ(upload(fx, bad).at(0).type, gcs::kMissionInvalidX);
  bad = three;
  bad[0].param1 = -1;   // hold time
  EXPECT_EQ(upload(fx, bad).at(0).type, gcs::kMissionInvalidParam1);
  fx.send(count_msg(gcs::kMissionMaxItems + 1));
  EXPECT_EQ(fx.all<mav::MissionAck>(fx.drain()).at(0).type, gcs::kMissionNoSpace);
  mav::MissionCount fence = count_msg(2);
  fence.mission_type = 1;   // MAV_MISSION_TYPE_FENCE
  fx.send(fence);
  EXPECT_EQ(fx.all<mav::MissionAck>(fx.drain()).at(0).type, gcs::kMissionUnsupported);
  EXPECT_EQ(fx.link.mission().size(), 3u);
  EXPECT_EQ(fx.link.stats().mission_refused.value, 8u);

  // An upload that stops is re-requested, then cancelled.
  fx.send(count_msg(2));
  (void)fx.drain();
  fx.run(3'500'000);
  EXPECT_EQ(fx.all<mav::MissionRequestInt>(fx.last).size(), gcs::kMissionRetries);
  ASSERT_EQ(fx.all<mav::MissionAck>(fx.last).size(), 1u);
  EXPECT_EQ(fx.all<mav::MissionAck>(fx.last)[0].type, gcs::kMissionCancelled);
  EXPECT_EQ(fx.link.mission().size(), 3u);

  // Set current, clear.
  mav::MissionSetCurrent sc{};
  sc.target_system = 1;
  sc.target_component = 1;
  sc.seq = 2;
  fx.send(sc);
  EXPECT_EQ(fx.all<mav::MissionCurrent>(fx.drain()).at(0).seq, 2u);
  EXPECT_EQ(fx.link.mission_current(), 2u);
  sc.seq = 7;
  fx.send(sc);
  fx.last = fx.drain();
  EXPECT_NE(fx.texts().find("no item 7"), std::string::npos) << fx.texts();
  EXPECT_EQ(fx.link.mission_current(), 2u);
  mav::MissionClearAll ca{};
  ca.target_system = 1;
  ca.target_component = 1;
  fx.send(ca);
  EXPECT_EQ(fx.all<mav::MissionAck>(fx.drain()).at(0).type, gcs::kMissionAccepted);
  EXPECT_TRUE(fx.link.mission().empty());
  EXPECT_EQ(fx.command(kSetMode, 1, static_cast<float>(vehicle::Mode::kMission)).result,
            gcs::kResultTemporarilyRejected);
  EXPECT_NE(fx.texts().find("no mission stored"), std::string::npos) << fx.texts();
}

TEST(GcsMission, MissionModeFliesEachItemAndSaysItReachedIt) {
  Guided fx;
  ASSERT_EQ(upload(fx, {item(0, 22, 0, 0, -3), item(1, kWaypoint, 4, 0, -3), item(2, kLand, 4, 4, 0)}).at(0).type,
            gcs::kMissionAccepted);
  fx.arm();
  ASSERT_EQ(fx.command(kSetMode, 1, static_cast<float>(vehicle::Mode::kMission)).result, mav::kResultAccepted);
  fx.run(kPumpUs);
  EXPECT_FLOAT_EQ(fx.target().position[2], -3.0f);   // takeoff: straight up
  EXPECT_TRUE(fx.all<mav::MissionItemReached>(fx.last).empty());
  fx.at(0, 0, -2.9f);   // within mis_acc_rad (0.5 m)
  fx.run(kPumpUs);
  ASSERT_EQ(fx.all<mav::MissionItemReached>(fx.last).size(), 1u);
  EXPECT_EQ(fx.all<mav::MissionItemReached>(fx.last)[0].seq, 0u);
  fx.run(kPumpUs);
  EXPECT_FLOAT_EQ(fx.target().position[0], 4.0f);
  fx.at(2, 0, -3);
  fx.run(100'000);
  EXPECT_TRUE(fx.all<mav::MissionItemReached>(fx.last).empty());
  fx.at(3.8f, 0.1f, -3);
  fx.run(kPumpUs);
  ASSERT_EQ(fx.all<mav::MissionItemReached>(fx.last).size(), 1u);
  EXPECT_EQ(fx.all<mav::MissionItemReached>(fx.last)[0].seq, 1u);
  EXPECT_EQ(fx.link.mission_current(), 2u);
  // Land: there at the height it began, then the land action; reached at touchdown.
  fx.run(kPumpUs);
  EXPECT_FLOAT_EQ(fx.target().position[1], 4.0f);
  EXPECT_FLOAT_EQ(fx.target().position[2], -3.0f);
  EXPECT_EQ(fx.veh.outputs().action, vehicle::FailsafeAction::kNone);
  fx.at(4, 3.9f, -3);
  fx.run(kPumpUs);
  EXPECT_EQ(fx.veh.outputs().action, vehicle::FailsafeAction::kLand);
  EXPECT_TRUE(fx.all<mav::MissionItemReached>(fx.last).empty());
  ASSERT_EQ(fx.command(kArmDisarm, 0).result, mav::kResultAccepted);   // as the land detector would
  fx.run(kPumpUs);
  ASSERT_EQ(fx.all<mav::MissionItemReached>(fx.last).size(), 1u);
  EXPECT_EQ(fx.all<mav::MissionItemReached>(fx.last)[0].seq, 2u);
  EXPECT_EQ(fx.link.stats().mission_items_reached.value, 3u);
  EXPECT_EQ(fx.link.mission_current(), 0u);
  // MISSION_CURRENT streams at 1 Hz while a mission is stored.
  fx.run(2'000'000);
  EXPECT_GE(fx.all<mav::MissionCurrent>(fx.last).size(), 2u);
  EXPECT_EQ(fx.all<mav::MissionCurrent>(fx.last)[0].total, 3u);
}

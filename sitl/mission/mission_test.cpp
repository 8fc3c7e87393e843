#include <gtest/gtest.h>

#include <string>
#include <utility>

#include "sitl/mission/mission.hpp"

namespace canopy::sitl {
namespace {

TEST(Mission, ParsesEveryCommandAndSkipsComments) {
  const auto p = parse_mission(
      "# demo\narm\nmode althold\nthrottle 0.6\nsticks 0 0 0 0.5\ntakeoff 2  # climb\n"
      "hold 30\nwait 1\nroll 20\npitch -10\nyaw 90\nmove 2 0\nland\ndisarm\n\n");
  ASSERT_TRUE(p.ok()) << p.error;
  ASSERT_EQ(p.steps.size(), 13u);
  EXPECT_EQ(p.steps[1].mode, FlightMode::kAltHold);
  EXPECT_EQ(p.steps[4].op, Op::kTakeoff);
  EXPECT_DOUBLE_EQ(p.steps[4].arg[0], 2.0);
  EXPECT_EQ(p.steps[4].line, 6);
  EXPECT_DOUBLE_EQ(p.steps[10].arg[0], 2.0);
}

TEST(Mission, BadLinesAreRejectedWithTheirLineNumber) {
  const std::pair<const char*, const char*> cases[] = {
      {"arm\nrol 20\n", "line 2: 'rol 20': unknown command 'rol'"},
      {"arm\n\ntakeoff\n", "line 3"},
      {"mode sport\n", "unknown mode 'sport'"},
      {"throttle 1.5\n", "throttle must be in 0..1"},
      {"hold ten\n", "'ten' is not a number"},
      {"roll 45\n", "angle must be within"},
      {"move 1\n", "takes 2 argument(s), got 1"},
      {"# nothing\n", "no commands"},
  };
  for (const auto& [text, want] : cases) {
    const auto p = parse_mission(text);
    EXPECT_FALSE(p.ok()) << text;
    EXPECT_NE(p.error.find(want), std::string::npos) << p.error;
    EXPECT_TRUE(p.steps.empty());
  }
}

TEST(Mission, RcChannelsFollowTheTeamChannelMap) {
  Sticks s;
  s.roll = 1.0;
  s.pitch = -0.5;
  s.throttle = 0.25;
  s.arm = true;
  s.mode = FlightMode::kPosHold;
  const auto ch = rc_channels(s);
  EXPECT_EQ(ch[0], 2000);
  EXPECT_EQ(ch[1], 1250);
  EXPECT_EQ(ch[2], 1250);
  EXPECT_EQ(ch[3], 1500);
  EXPECT_EQ(ch[4], 2000);
  EXPECT_EQ(ch[5], 1750);
}

TEST(Mission, ArmWaitsForMotorsThenTakeoffRaisesThrottleInAltHold) {
  auto p = parse_mission("mode althold\narm\ntakeoff 2\n");
  ASSERT_TRUE(p.ok());
  MissionRunner r(p.steps);
  RigidState s;
  s.position_ned = {0, 0, -0.06};
  for (int i = 0; i < 200; ++i) {
    s.time_us += 1000;
    r.update(s, false);
  }
  EXPECT_TRUE(r.sticks().arm);
  EXPECT_EQ(r.reports().size(), 1u) << "arm is still waiting for the motors";
  for (int i = 0; i < 600; ++i) {
    s.time_us += 1000;
    r.update(s, true);
  }
  EXPECT_EQ(r.reports().size(), 2u);
  EXPECT_GT(r.sticks().throttle, 0.6);
  s.position_ned.z() = -2.0;
  s.time_us += 1000;
  r.update(s, true);
  EXPECT_TRUE(r.done());
  EXPECT_DOUBLE_EQ(r.sticks().throttle, 0.5);
}

// A vehicle that never leaves the ground: takeoff H gives up after 10 s + 4 s per metre.
TEST(Mission, TakeoffThatNeverClimbsGivesUpInProportionToTheClimb) {
  for (const auto& [height, limit_s] : {std::pair{1.0, 14.0}, std::pair{3.0, 22.0}, std::pair{20.0, 60.0}}) {
    auto p = parse_mission("mode althold\ntakeoff " + std::to_string(height) + "\n");
    ASSERT_TRUE(p.ok());
    MissionRunner r(p.steps);
    RigidState s;
    for (int i = 0; i < 70'000 && !r.done(); ++i) {
      s.time_us += 1000;
      r.update(s, true);
    }
    ASSERT_TRUE(r.done()) << height;
    const StepReport& t = r.reports().back();
    EXPECT_FALSE(t.completed);
    EXPECT_NEAR(static_cast<double>(t.end_us - t.start_us) * 1e-6, limit_s, 0.01) << "takeoff " << height;
  }
}

TEST(Mission, RollStepReportsRiseTimeAndOvershoot) {
  auto p = parse_mission("roll 20\n");
  MissionRunner r(p.steps);
  RigidState s;
  s.position_ned = {0, 0, -2};
  const double target = 20.0 * 3.14159265358979 / 180.0;
  for (int i = 0; i < 3500 && !r.done(); ++i) {
    s.time_us += 1000;
    const double t = i * 0.001;
    // first-order response with 0.05 s time constant and a 10 % bump
    const double a = target * (1.0 - std::exp(-t / 0.05)) * (t < 0.3 ? 1.0 + t / 3.0 : 1.0);
    s.attitude = Eigen::Quaterniond(Eigen::AngleAxisd(t < 2.0 ? a : 0.0, Eigen::Vector3d::UnitX()));
    r.update(s, true);
  }
  ASSERT_TRUE(r.done());
  const StepReport& rep = r.reports()[0];
  EXPECT_NEAR(rep.rise_time_s, 0.05 * std::log(9.0), 0.02);
  EXPECT_GT(rep.overshoot_pct, 5.0);
  EXPECT_LT(rep.overshoot_pct, 12.0);
}

}  // namespace
}  // namespace canopy::sitl

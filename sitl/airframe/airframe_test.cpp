// Behaviour of the Simbody airframe: rotor constants, resting, climbing, landing, torque signs,
// config errors by name, determinism, and an allocation-free step.
#include <gtest/gtest.h>

#include <atomic>
#include <cmath>
#include <cstdlib>
#include <new>

#include "sitl/airframe/airframe.hpp"

namespace {
std::atomic<long> g_allocations{0};
}  // namespace

// Count every global allocation so a test can prove the step path allocates nothing.
void* operator new(std::size_t n) {
  g_allocations.fetch_add(1, std::memory_order_relaxed);
  if (void* p = std::malloc(n == 0 ? 1 : n)) return p;
  throw std::bad_alloc();
}
void* operator new[](std::size_t n) { return operator new(n); }
void operator delete(void* p) noexcept { std::free(p); }
void operator delete[](void* p) noexcept { std::free(p); }
void operator delete(void* p, std::size_t) noexcept { std::free(p); }
void operator delete[](void* p, std::size_t) noexcept { std::free(p); }

namespace canopy::sitl {
namespace {

void run(Airframe& a, double seconds) {
  const int n = static_cast<int>(std::lround(seconds / Airframe::kStepS));
  for (int i = 0; i < n; ++i) a.step();
}

double hover_command(const Airframe& a) {
  return a.config().mass_kg * a.config().gravity_m_s2 / (kRotorCount * a.rotors().thrust_max);
}

TEST(Airframe, DefaultRotorGivesAboutFourPointTwoNewtonsAtFullSpeed) {
  const RotorConstants r = rotor_constants(AirframeConfig{});
  EXPECT_NEAR(r.thrust_max, 4.18, 0.05);
  const double twr = 4.0 * r.thrust_max / (1.0 * 9.80665);
  EXPECT_NEAR(twr, 1.7, 0.05);
  EXPECT_GT(r.k_torque, 0.0);
  EXPECT_LT(r.k_torque, r.k_thrust);
}

TEST(Airframe, RestsOnGroundAndAccelerometerReadsMinusG) {
  Airframe a(AirframeConfig{}, 1);
  run(a, 2.0);
  const RigidState& s = a.state();
  EXPECT_TRUE(s.on_ground);
  EXPECT_LT(s.velocity_ned.norm(), 1e-3);
  EXPECT_NEAR(s.position_ned.z(), -a.config().gear_height_m, 0.005);
  EXPECT_NEAR(s.specific_force_body.z(), -9.80665, 0.02);
  EXPECT_NEAR(s.contact_force_n, 9.80665, 0.05);
  EXPECT_EQ(s.time_us, 2'000'000u);
}

TEST(Airframe, FullThrottleClimbsAndCutLandsWithoutSinkingThroughGround) {
  Airframe a(AirframeConfig{}, 1);
  a.set_motor_commands({1, 1, 1, 1});
  run(a, 1.5);
  EXPECT_LT(a.state().position_ned.z(), -1.0);
  EXPECT_FALSE(a.state().on_ground);
  EXPECT_LT(a.state().velocity_ned.z(), 0.0);
  a.set_motor_commands({0, 0, 0, 0});
  double deepest = 0.0;
  for (int i = 0; i < 5000; ++i) {
    a.step();
    const double feet_z = a.state().position_ned.z() + a.config().gear_height_m;
    deepest = std::max(deepest, feet_z);
  }
  EXPECT_TRUE(a.state().on_ground);
  EXPECT_LT(deepest, 0.05) << "feet went too far into the ground";
  EXPECT_LT(a.state().velocity_ned.norm(), 0.05);
}

// Terrain: a plane rising 0.25 m per metre to the north, 3 m above the datum at N 0.
constexpr double kSlope = 0.25;
double slope_ground_d(double north_m, double /*east_m*/) { return -3.0 - kSlope * north_m; }

TEST(Airframe, LandsOnASlopeAndRestsOnItWithoutSinkingOrSliding) {
  Airframe a(AirframeConfig{}, 1);
  a.set_ground(slope_ground_d);
  a.reset(0.0, 0.0, 0.0);
  // Placed with its feet on the terrain (the uphill feet touching), not on D = 0.
  EXPECT_NEAR(a.state().position_ned.z(), slope_ground_d(0.0965, 0.0) - a.config().gear_height_m, 1e-3);
  run(a, 0.5);
  EXPECT_TRUE(a.state().on_ground);
  // Carried 1 m above the slope, level, then a slow powered descent onto it.
  a.place({0.0, 0.0, slope_ground_d(0.0, 0.0) - 1.0}, Eigen::Quaterniond::Identity());
  EXPECT_FALSE(a.state().on_ground);
  const double h = hover_command(a);
  a.set_motor_commands({0.93 * h, 0.93 * h, 0.93 * h, 0.93 * h});
  double deepest = 0.0;
  bool touched = false;
  for (int i = 0; i < 20000 && !touched; ++i) {
    a.step();
    touched = a.state().on_ground;
  }
  ASSERT_TRUE(touched) << "never came down onto the slope";
  const double touch_speed = a.state().velocity_ned.norm();
  EXPECT_LT(touch_speed, 2.0);
  a.set_motor_commands({0, 0, 0, 0});
  for (int i = 0; i < 4000; ++i) {
    a.step();
    const RigidState& s = a.state();
    deepest = std::max(deepest, s.position_ned.z() + a.config().gear_height_m -
                                    slope_ground_d(s.position_ned.x(), s.position_ned.y()));
  }
  const RigidState& s = a.state();
  EXPECT_TRUE(s.on_ground);
  EXPECT_LT(s.velocity_ned.norm(), 0.02) << "slides down a slope flatter than the friction limit";
  // Resting on the slope, not on D = 0 below it and not in the air: the centre sits about
  // gear_height above the surface along its normal.
  const double surface = slope_ground_d(s.position_ned.x(), s.position_ned.y());
  const double expected = surface - a.config().gear_height_m * std::sqrt(1.0 + kSlope * kSlope);
  EXPECT_NEAR(s.position_ned.z(), expected, 0.02);
  EXPECT_LT(deepest, 0.08) << "feet went too far into the slope";
  // Feet on the plane: the body pitches nose-up with the rising ground (atan 0.25 = 14 deg).
  const Eigen::Vector3d fwd = s.attitude * Eigen::Vector3d(1, 0, 0);
  const double pitch = std::atan2(-fwd.z(), std::hypot(fwd.x(), fwd.y()));
  EXPECT_NEAR(pitch, std::atan(kSlope), 0.03);
  // The contact carries the weight along the normal plus friction: total ground force ~ m g.
  EXPECT_NEAR(s.specific_force_body.norm(), a.config().gravity_m_s2, 0.05);
}

TEST(Airframe, FlatGroundFunctionFliesTheDefaultTrajectory) {
  Airframe flat(AirframeConfig{}, 3), plane(AirframeConfig{}, 3);
  plane.set_ground([](double, double) { return 0.0; });
  plane.reset(0.0, 0.0, 0.0);
  for (Airframe* a : {&flat, &plane}) {
    a->set_motor_commands({0.7, 0.7, 0.7, 0.7});
    run(*a, 1.0);
    a->set_motor_commands({0.4, 0.4, 0.4, 0.4});
    run(*a, 3.0);
  }
  EXPECT_TRUE(flat.state().on_ground);
  EXPECT_NEAR((flat.state().position_ned - plane.state().position_ned).norm(), 0.0, 1e-9);
}

TEST(Airframe, PlaceMovesToAPoseAtRestKeepingTimeAndRotors) {
  Airframe a(AirframeConfig{}, 1);
  a.set_motor_commands({1, 1, 1, 1});
  run(a, 1.0);
  const uint64_t t = a.state().time_us;
  const auto omega = a.state().rotor_omega;
  const Eigen::Quaterniond q(Eigen::AngleAxisd(0.5, Eigen::Vector3d::UnitZ()));
  a.place({4.0, -2.0, -3.0}, q);
  const RigidState& s = a.state();
  EXPECT_EQ(s.time_us, t);
  EXPECT_NEAR((s.position_ned - Eigen::Vector3d(4.0, -2.0, -3.0)).norm(), 0.0, 1e-12);
  EXPECT_NEAR(s.velocity_ned.norm(), 0.0, 1e-12);
  EXPECT_NEAR(s.angular_velocity_body.norm(), 0.0, 1e-12);
  EXPECT_NEAR(s.attitude.angularDistance(q), 0.0, 1e-9);
  EXPECT_EQ(s.rotor_omega, omega);
  a.step();
  EXPECT_LT(a.state().position_ned.z(), -2.99) << "continues from the new pose";
}

TEST(Airframe, HoverCommandHoldsAltitudeApproximately) {
  Airframe a(AirframeConfig{}, 1);
  const double h = hover_command(a);
  EXPECT_NEAR(h, 0.587, 0.02);
  a.set_motor_commands({h + 0.1, h + 0.1, h + 0.1, h + 0.1});
  run(a, 1.0);
  a.set_motor_commands({h, h, h, h});
  run(a, 1.0);
  const double v0 = a.state().velocity_ned.z();
  run(a, 2.0);
  // Only drag acts: vertical speed decays, never grows.
  EXPECT_LT(std::abs(a.state().velocity_ned.z()), std::abs(v0) + 1e-6);
}

Eigen::Vector3d body_rate_after(const std::array<double, 4>& delta) {
  Airframe a(AirframeConfig{}, 1);
  const double h = hover_command(a);
  a.set_motor_commands({h + 0.05, h + 0.05, h + 0.05, h + 0.05});
  run(a, 0.5);  // airborne
  a.set_motor_commands({h + delta[0], h + delta[1], h + delta[2], h + delta[3]});
  run(a, 0.1);
  return a.state().angular_velocity_body;
}

TEST(Airframe, MixerSignsProducePositiveRollPitchYaw) {
  constexpr double d = 0.05;
  // PWM1 = T - yaw + roll + pitch; PWM2 = T + yaw - roll + pitch;
  // PWM3 = T - yaw - roll - pitch; PWM4 = T + yaw + roll - pitch.
  const Eigen::Vector3d roll = body_rate_after({d, -d, -d, d});
  const Eigen::Vector3d pitch = body_rate_after({d, d, -d, -d});
  const Eigen::Vector3d yaw = body_rate_after({-d, d, -d, d});
  EXPECT_GT(roll.x(), 0.1);
  EXPECT_LT(std::abs(roll.y()), 0.1 * roll.x());
  EXPECT_GT(pitch.y(), 0.1);
  EXPECT_LT(std::abs(pitch.x()), 0.1 * pitch.y());
  EXPECT_GT(yaw.z(), 0.01);
  EXPECT_LT(std::abs(yaw.x()) + std::abs(yaw.y()), 0.1 * yaw.z());
}

TEST(Airframe, AngularVelocityFollowsAttitudeChange) {
  Airframe a(AirframeConfig{}, 1);
  const double h = hover_command(a);
  a.set_motor_commands({h + 0.05, h + 0.05, h + 0.05, h + 0.05});
  run(a, 0.5);
  a.set_motor_commands({h + 0.02, h - 0.02, h - 0.02, h + 0.02});
  run(a, 0.2);
  const Eigen::Quaterniond q0 = a.state().attitude;
  const Eigen::Vector3d w = a.state().angular_velocity_body;
  a.step();
  const Eigen::Quaterniond dq = q0.conjugate() * a.state().attitude;  // body-frame increment
  const Eigen::Vector3d w_num = 2.0 * dq.vec() / Airframe::kStepS;
  EXPECT_NEAR(w_num.x(), w.x(), 0.05 * std::abs(w.x()) + 1e-3);
  EXPECT_NEAR(w_num.y(), w.y(), 0.05 * std::abs(w.x()) + 1e-3);
}

TEST(Airframe, SteadyWindPushesVehicleDownwind) {
  AirframeConfig c;
  c.wind.steady_ned_m_s = {0.0, 3.0, 0.0};
  Airframe a(c, 1);
  const double h = hover_command(a);
  a.set_motor_commands({h + 0.1, h + 0.1, h + 0.1, h + 0.1});
  run(a, 2.0);
  EXPECT_GT(a.state().velocity_ned.y(), 0.3);
}

TEST(Airframe, SameSeedSameTrajectoryDifferentSeedDiffers) {
  AirframeConfig c;
  c.wind.gust_std_m_s = 1.0;
  auto fly = [&](uint64_t seed) {
    Airframe a(c, seed);
    a.set_motor_commands({0.7, 0.7, 0.7, 0.7});
    run(a, 1.0);
    return a.state().position_ned;
  };
  const Eigen::Vector3d p1 = fly(7), p2 = fly(7), p3 = fly(8);
  EXPECT_EQ(p1, p2);
  EXPECT_NE(p1, p3);
}

TEST(Airframe, LeanStepDoesNotAllocate) {
  Airframe a(AirframeConfig{}, 1);
  a.set_motor_commands({0.7, 0.7, 0.7, 0.7});
  run(a, 0.1);
  const long before = g_allocations.load();
  run(a, 0.5);
  EXPECT_EQ(g_allocations.load() - before, 0);
}

// Simbody 3.7's forward-dynamics operator creates one temporary Vector per
// realize(Acceleration) (2 heap blocks); bound it so a regression shows.
TEST(Airframe, SimbodyStepAllocatesOnlySimbodysOneTemporary) {
  Airframe a(AirframeConfig{}, 1);
  a.set_motor_commands({0.7, 0.7, 0.7, 0.7});
  for (int i = 0; i < 100; ++i) a.step_simbody();
  constexpr long kSteps = 500;
  const long before = g_allocations.load();
  for (int i = 0; i < kSteps; ++i) a.step_simbody();
  EXPECT_LE(g_allocations.load() - before, kSteps * 2);
}

TEST(Airframe, LeanEquationsMatchSimbodysRealizeAcceleration) {
  AirframeConfig c;
  c.wind.gust_std_m_s = 2.0;
  Airframe a(c, 3);
  const double h = hover_command(a);
  const std::array<std::array<double, 4>, 4> commands = {{{h + 0.2, h + 0.2, h + 0.2, h + 0.2},
                                                          {h + 0.1, h - 0.1, h - 0.05, h + 0.1},
                                                          {h - 0.2, h + 0.2, h - 0.2, h + 0.2},
                                                          {0.0, 0.0, 0.0, 0.0}}};
  double worst = 0.0;
  for (const auto& cmd : commands) {
    a.set_motor_commands(cmd);
    for (int i = 0; i < 400; ++i) {
      a.step();
      if (i % 50 == 0) worst = std::max(worst, a.cross_check());
    }
  }
  EXPECT_LT(worst, 1e-9) << "lean udot differs from Simbody's";
}

TEST(Airframe, LeanAndSimbodyTrajectoriesAgree) {
  Airframe lean(AirframeConfig{}, 1), simbody(AirframeConfig{}, 1);
  const double h = hover_command(lean);
  for (int i = 0; i < 3000; ++i) {
    const double d = 0.01 * std::sin(i * 0.02);
    const std::array<double, 4> u{h + 0.05 + d, h + 0.05 - d, h + 0.05 + 0.5 * d, h + 0.05 - 0.5 * d};
    lean.set_motor_commands(u);
    simbody.set_motor_commands(u);
    lean.step();
    simbody.step_simbody();
  }
  EXPECT_LT((lean.state().position_ned - simbody.state().position_ned).norm(), 1e-6);
  EXPECT_LT(lean.state().attitude.angularDistance(simbody.state().attitude), 1e-6);
  EXPECT_LT(lean.state().position_ned.z(), -0.5) << "it flew";
}

TEST(AirframeConfig, UnknownKeyIsReportedByName) {
  try {
    parse_airframe_json(R"({"mass_kg": 1.2, "mas_kg": 1.0})");
    FAIL() << "expected ConfigError";
  } catch (const ConfigError& e) {
    EXPECT_NE(std::string(e.what()).find("'mas_kg'"), std::string::npos) << e.what();
  }
}

TEST(AirframeConfig, BadValuesAreReportedByName) {
  const std::pair<const char*, const char*> cases[] = {
      {R"({"mass_kg": -1})", "'mass_kg'"},
      {R"({"arm_m": "long"})", "'arm_m'"},
      {R"({"body_box_m": [1, 2]})", "'body_box_m'"},
      {R"({"wind": {"gust_std_m_s": -2}})", "'wind.gust_std_m_s'"},
      {R"({"wind": {"gusty": 1}})", "'wind.gusty'"},
      {R"({"motor_time_constant_s": 0.0001})", "'motor_time_constant_s'"},
  };
  for (const auto& [text, key] : cases) {
    try {
      parse_airframe_json(text);
      ADD_FAILURE() << "accepted " << text;
    } catch (const ConfigError& e) {
      EXPECT_NE(std::string(e.what()).find(key), std::string::npos) << e.what();
    }
  }
  EXPECT_THROW(parse_airframe_json("{not json"), ConfigError);
}

TEST(AirframeConfig, ValuesOutsideTheirPhysicalRangeAreRefusedWithTheRule) {
  const std::pair<const char*, const char*> cases[] = {
      {R"({"mass_kg": 1e9})", "airframe: 'mass_kg' 1e+09: must be within 0.05..20 kg"},
      {R"({"mass_kg": 0.01})", "'mass_kg' 0.01: must be within 0.05..20 kg"},
      {R"({"wind": {"steady_ned_m_s": [1e300, 0, 0]}})", "'wind.steady_ned_m_s[0]' 1e+300: must be within -30..30 m/s"},
      {R"({"wind": {"gust_std_m_s": 50}})", "'wind.gust_std_m_s' 50: must be within 0..20 m/s"},
      {R"({"max_rpm": 1e7})", "'max_rpm'"},
      {R"({"arm_m": 5})", "'arm_m'"},
      {R"({"gravity_m_s2": 1000})", "'gravity_m_s2'"},
      {R"({"air_density_kg_m3": 100})", "'air_density_kg_m3'"},
      {R"({"motor_time_constant_s": 10})", "'motor_time_constant_s'"},
      {R"({"contact_stiffness_n_per_m": 1})", "'contact_stiffness_n_per_m'"},
      {R"({"battery": {"cells": 20}})", "'battery.cells' 20: must be within 1..14"},
      {R"({"battery": {"cells": 3.5}})", "'battery.cells'"},
      {R"({"battery": {"capacity_mah": 1e7}})", "'battery.capacity_mah' 1e+07: must be within 50..100000 mAh"},
      {R"({"battery": {"internal_resistance_ohm": -0.1}})", "'battery.internal_resistance_ohm'"},
      {R"({"battery": {"volts": 12}})", "'battery.volts'"},
      {R"({"battery": 4})", "'battery'"},
  };
  for (const auto& [text, expected] : cases) {
    try {
      parse_airframe_json(text);
      ADD_FAILURE() << "accepted " << text;
    } catch (const ConfigError& e) {
      EXPECT_NE(std::string(e.what()).find(expected), std::string::npos) << e.what();
    }
  }
}

TEST(AirframeConfig, ANumberBeyondADoubleIsRefusedNotThrownAsAnotherError) {
  // nlohmann throws out_of_range (not parse_error) for 1e400: it must come out as ConfigError.
  try {
    parse_airframe_json(R"({"mass_kg": 1e400})");
    FAIL() << "accepted 1e400";
  } catch (const ConfigError& e) {
    EXPECT_NE(std::string(e.what()).find("does not fit a double"), std::string::npos) << e.what();
  }
}

TEST(AirframeConfig, TheDefaultsAndTheRangeEdgesAreAccepted) {
  EXPECT_NO_THROW(validate(AirframeConfig{}));
  EXPECT_NO_THROW(parse_airframe_json(R"({"mass_kg": 20, "wind": {"steady_ned_m_s": [-30, 30, 0], "gust_std_m_s": 20}})"));
  EXPECT_NO_THROW(parse_airframe_json(R"({"mass_kg": 0.3, "motor_mass_kg": 0.01})"));
}

TEST(AirframeConfig, ValidFileOverridesDefaults) {
  const AirframeConfig c = parse_airframe_json(R"({"mass_kg": 1.5, "wind": {"steady_ned_m_s": [1, 2, 0]}})");
  EXPECT_DOUBLE_EQ(c.mass_kg, 1.5);
  EXPECT_DOUBLE_EQ(c.wind.steady_ned_m_s.y(), 2.0);
  EXPECT_DOUBLE_EQ(c.arm_m, 0.2275);
  const AirframeConfig b = parse_airframe_json(R"({"battery": {"cells": 3, "capacity_mah": 2200, "internal_resistance_ohm": 0.05}})");
  EXPECT_DOUBLE_EQ(b.battery.cells, 3);
  EXPECT_DOUBLE_EQ(b.battery.capacity_mah, 2200);
  EXPECT_DOUBLE_EQ(b.battery.internal_resistance_ohm, 0.05);
}

}  // namespace
}  // namespace canopy::sitl

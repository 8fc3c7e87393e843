// Autonomous mode end to end on the host rig: FlightCore with a fake camera and an f405 int8
// model (nn/tools), closed around the QuadModel plant. The network slot infers at its rate in
// bounded slices, the guidance flies the network's waypoint, and an invalid output holds.
#include <gtest/gtest.h>

#include <cmath>
#include <cstring>
#include <memory>
#include <string>
#include <vector>

#include "firmware/autonomy/autonomy.hpp"
#include "nn/engine/engine.hpp"
#include "nn/format/format.hpp"
#include "nn/tools/tools.hpp"
#include "tests/unit/flight/rig.hpp"

namespace canopy::flight::test {
namespace {

const nn::Preset& kPreset = nn::kPresetF405;
constexpr uint32_t kSeed = 405;
constexpr float kTakeOffHeightM = 4.0f;   // inside the default height band (auto_h_min..auto_h_max)
constexpr uint32_t kAutoMs = 3000;
constexpr std::size_t kHeadLayer = nn::kLayersPerTower - 1;
constexpr float kHeadResolution = 1e-5f;

// Frames of the preset's size, stamped with the rig clock; the pattern moves every grab.
class FakeCamera final : public hal::Camera {
 public:
  explicit FakeCamera(const hal::Clock& clock)
      : clock_(clock), bgr_(static_cast<std::size_t>(kPreset.input_h * kPreset.input_w * 3)) {}
  hal::ReadStatus grab(hal::CameraFrame& out) override {
    if (fail_) return hal::ReadStatus::kFault;
    ++grabs_;
    for (std::size_t i = 0; i < bgr_.size(); ++i) {
      bgr_[i] = static_cast<uint8_t>((i * 7u + grabs_ * 13u) & 0xFFu);
    }
    out.timestamp_us = clock_.now_us();
    out.width = static_cast<uint16_t>(kPreset.input_w);
    out.height = static_cast<uint16_t>(kPreset.input_h);
    out.bgr = bgr_.data();
    return hal::ReadStatus::kNew;
  }
  void set_fail(bool f) { fail_ = f; }
  uint32_t grabs() const { return grabs_; }

 private:
  const hal::Clock& clock_;
  std::vector<uint8_t> bgr_;
  uint32_t grabs_ = 0;
  bool fail_ = false;
};

// A random f405 int8 model whose heads ignore their input (zero weights) and whose biases give
// `target` (x, y, z, qw, qx, qy, qz); the whole network still runs. `head_scale_x` overrides the
// x head's weight scale (a huge one makes the output overflow to Inf).
nn::tools::Int8Model constant_model(const nn::Outputs& target, float head_scale_x = 0.0f) {
  nn::tools::Int8Model m = nn::tools::random_int8_model(kPreset, kSeed);
  std::size_t k = 0;
  for (std::size_t t = 0; t < static_cast<std::size_t>(nn::kTowerCount); ++t) {
    std::fill(m.weight[t][kHeadLayer].begin(), m.weight[t][kHeadLayer].end(), int8_t{0});
    const float s_in = m.out_scale[t][kHeadLayer - 1];
    for (std::size_t c = 0; c < m.bias[t][kHeadLayer].size(); ++c, ++k) {
      // Fine output resolution (1e-5 per accumulator step) so the bias hits the target.
      m.weight_scale[t][kHeadLayer][c] = kHeadResolution / s_in;
      if (k == 0 && head_scale_x > 0.0f) m.weight_scale[t][kHeadLayer][c] = head_scale_x;
      const double s = static_cast<double>(s_in) * m.weight_scale[t][kHeadLayer][c];
      m.bias[t][kHeadLayer][c] = static_cast<int32_t>(std::lround(target[k] / s));
    }
  }
  return m;
}

// Decoded model + arena + prepared engine (the board's job).
struct Network {
  nn::tools::AlignedBytes file;
  nn::tools::AlignedBytes arena;
  nn::format::ModelView view{};
  nn::Int8Engine engine;
  bool ok = false;

  explicit Network(const nn::tools::Int8Model& m)
      : file(nn::tools::to_aligned(nn::tools::encode_int8_model(m))),
        arena(nn::Int8Engine::arena_bytes(kPreset)) {
    auto v = nn::format::decode(file.span(), kPreset);
    if (!v) return;
    view = *v;
    ok = static_cast<bool>(engine.prepare(view, arena.span()));
  }
};

class AutonomousRig {
 public:
  explicit AutonomousRig(Network* net) : camera(rig.clock) {
    Devices d = rig.core->devices();
    d.camera = net != nullptr ? &camera : nullptr;
    d.network = net != nullptr ? &net->engine : nullptr;
    const Options o = rig.core->options();
    rig.core.reset();
    rig.core = std::make_unique<FlightCore>(d, o);
  }
  // Takes off in altitude hold, then selects autonomous mode.
  void fly_autonomous(float take_off_height_m = kTakeOffHeightM) {
    rig.take_off_althold(take_off_height_m);
    rig.core->scheduler().reset_stats();
    start_n = rig.quad.state().pos_ned_m[0];
    start_e = rig.quad.state().pos_ned_m[1];
    rig.sticks.mode = hal::ModeSwitch::kAutonomous;
    rig.sticks.throttle = 0.5f;
  }
  float moved_m() const {
    const float dn = rig.quad.state().pos_ned_m[0] - start_n;
    const float de = rig.quad.state().pos_ned_m[1] - start_e;
    return std::sqrt(dn * dn + de * de);
  }
  const scheduler::TaskStats& stats(const char* name) {
    scheduler::Scheduler& s = rig.core->scheduler();
    return s.stats(s.find(name));
  }
  // No real-time-chain or network slot lost, no overrun anywhere.
  void expect_no_deadline_missed() {
    for (const char* name : {"imu", "rate", "motors", "attitude", "position", "network"}) {
      const scheduler::TaskStats& st = stats(name);
      EXPECT_EQ(st.overruns.value, 0u) << name;
      EXPECT_EQ(st.missed.value, 0u) << name;
    }
  }

  Rig rig;
  FakeCamera camera;
  float start_n = 0.0f, start_e = 0.0f;
};

constexpr nn::Outputs kForward = {0.05f, 0.0f, 0.0f, 1.0f, 0.0f, 0.0f, 0.0f};   // 1 m/s north

TEST(AutonomousFlight, ConstantModelGivesItsTargetOutputs) {
  Network net(constant_model(kForward));
  ASSERT_TRUE(net.ok);
  std::vector<uint8_t> img(static_cast<std::size_t>(kPreset.input_h * kPreset.input_w * 3), 90);
  nn::Outputs out{};
  ASSERT_TRUE(net.engine.run({img.data(), kPreset.input_h, kPreset.input_w}, out));
  for (std::size_t i = 0; i < out.size(); ++i) EXPECT_NEAR(out[i], kForward[i], 1e-4f) << i;
}

TEST(AutonomousFlight, InferenceCompletesAtSlotRateWithoutMissedDeadlines) {
  Network net(constant_model(kForward));
  ASSERT_TRUE(net.ok);
  AutonomousRig a(&net);
  ASSERT_TRUE(a.rig.init());
  ASSERT_TRUE(a.rig.core->network_status().present);
  a.fly_autonomous();
  const uint32_t before = a.rig.core->network_status().inferences.value;
  a.rig.run_ms(kAutoMs);
  const NetworkStatus& ns = a.rig.core->network_status();
  ASSERT_EQ(a.rig.core->vehicle().outputs().mode, vehicle::Mode::kAutonomous);
  const uint32_t done = ns.inferences.value - before;
  const uint32_t expected = kAutoMs * kNetworkSlotHz / 1000u;
  EXPECT_GE(done + 1u, expected);   // one job may straddle the window's edges
  EXPECT_LE(done, expected + 1u);
  EXPECT_GT(ns.last_job_slices, 1u) << "the job should be sliced";
  EXPECT_EQ(ns.engine_errors.value, 0u);
  EXPECT_EQ(ns.rejected.value, 0u);
  a.expect_no_deadline_missed();
}

TEST(AutonomousFlight, FliesTowardTheWaypointWithinTheSpeedLimit) {
  Network net(constant_model(kForward));
  ASSERT_TRUE(net.ok);
  AutonomousRig a(&net);
  ASSERT_TRUE(a.rig.init());
  a.fly_autonomous();
  float max_speed = 0.0f;
  for (uint32_t i = 0; i < kAutoMs; ++i) {
    a.rig.step();
    const auto& v = a.rig.quad.state().vel_ned_m_s;
    max_speed = std::max(max_speed, std::sqrt(v[0] * v[0] + v[1] * v[1]));
  }
  const NetworkStatus& ns = a.rig.core->network_status();
  EXPECT_FALSE(ns.holding) << ns.hold_reason;
  EXPECT_GT(a.rig.quad.state().pos_ned_m[0] - a.start_n, 1.0f);   // north, as the waypoint says
  EXPECT_LT(std::fabs(a.rig.quad.state().pos_ned_m[1] - a.start_e), 0.3f);
  EXPECT_LT(max_speed, 1.0f * 1.3f);   // auto_speed 1 m/s, some overshoot allowed
  EXPECT_NEAR(ns.velocity_sp_ned_m_s[0], 1.0f, 1e-3f);
}

TEST(AutonomousFlight, PaceScalesTheNetworksStepAndTheSpeedLimitStillCaps) {
  Network net(constant_model(kForward));   // 0.05 m per label period: 1 m/s at pace 1
  ASSERT_TRUE(net.ok);
  // Parameters are set on the ground (refused while armed); one flight per speed limit.
  auto fly = [&](const char* speed_limit, float expected_m_s) {
    AutonomousRig a(&net);
    ASSERT_TRUE(a.rig.init());
    const std::string set =
        a.rig.cli("set auto_pace = 2") + a.rig.cli(std::string("set auto_speed = ") + speed_limit);
    ASSERT_EQ(set.find("error"), std::string::npos) << set;
    a.fly_autonomous();
    a.rig.run_ms(kAutoMs);
    const NetworkStatus& ns = a.rig.core->network_status();
    EXPECT_FALSE(ns.holding) << ns.hold_reason;
    EXPECT_NEAR(ns.velocity_sp_ned_m_s[0], expected_m_s, 1e-3f) << "auto_speed " << speed_limit;
    EXPECT_GT(a.rig.quad.state().pos_ned_m[0] - a.start_n, 1.5f * expected_m_s);
    a.expect_no_deadline_missed();
  };
  fly("3", 2.0f);     // twice the step, under the limit
  fly("1.5", 1.5f);   // the limit caps the paced step
  Rig ground;
  ASSERT_TRUE(ground.init());
  EXPECT_NE(ground.cli("set auto_pace = 0").find("error"), std::string::npos);   // below 0.25
}

TEST(AutonomousFlight, TurnsOnTheSpotAtTheRateTheLabelsImply) {
  // The expert's turn on the spot: no step, 1.75 deg per 50 ms label (35 deg/s), read in the
  // firmware's default heading frame. The network runs at 10 Hz, half the label rate.
  constexpr float kTurnDeg = 1.75f;
  constexpr float kExpectedDegS = kTurnDeg / autonomy::kDefaultStepPeriodS;
  const float half = 0.5f * kTurnDeg * static_cast<float>(math::kPi / 180.0);
  Network net(constant_model({0.0f, 0.0f, 0.0f, std::cos(half), 0.0f, 0.0f, std::sin(half)}));
  ASSERT_TRUE(net.ok);
  // One flight per turn-rate limit (parameters are set on the ground); "" keeps the default.
  auto fly = [&](const std::string& set, double expected_deg_s, const char* cli_turn) {
    AutonomousRig a(&net);
    ASSERT_TRUE(a.rig.init());
    if (!set.empty()) {
      ASSERT_EQ(a.rig.cli(set).find("error"), std::string::npos) << set;
    }
    a.fly_autonomous();
    a.rig.run_ms(1000);   // settle into the turn
    double rate_sum = 0.0;
    constexpr uint32_t kMeasureMs = 2000;
    for (uint32_t i = 0; i < kMeasureMs; ++i) {
      a.rig.step();
      rate_sum += a.rig.quad.state().rate_frd_rad_s[2];
    }
    const double rate_deg_s = rate_sum / kMeasureMs * 180.0 / math::kPi;
    EXPECT_NEAR(rate_deg_s, expected_deg_s, 0.15 * expected_deg_s) << set;   // clockwise, as labelled
    const std::string report = a.rig.cli("network");
    EXPECT_NE(report.find(cli_turn), std::string::npos) << report;
    EXPECT_LT(a.moved_m(), 0.3f);                                             // on the spot
    EXPECT_FALSE(a.rig.core->network_status().holding);
    a.expect_no_deadline_missed();
  };
  fly("", kExpectedDegS, "turn 35.0 deg/s\r\n");   // under the 45 deg/s default: not limited
  // Under a 20 deg/s limit the turn is flown at the limit, and the report says the limit acted.
  fly("set auto_yaw_rate = 20", 20.0, "turn 20.0 deg/s (rate-limited)\r\n");
  AutonomousRig ground(&net);
  ASSERT_TRUE(ground.rig.init());
  EXPECT_NE(ground.rig.cli("set auto_yaw_rate = 0").find("error"), std::string::npos);   // below 5
}

TEST(AutonomousFlight, NonFiniteOutputMakesTheVehicleHold) {
  // x head scale 3e38: the x output overflows to +Inf.
  Network net(constant_model(kForward, 3.0e38f));
  ASSERT_TRUE(net.ok);
  AutonomousRig a(&net);
  ASSERT_TRUE(a.rig.init());
  a.fly_autonomous();
  a.rig.run_ms(kAutoMs);
  const NetworkStatus& ns = a.rig.core->network_status();
  ASSERT_GT(ns.inferences.value, 0u);
  EXPECT_FALSE(std::isfinite(ns.last_outputs[0])) << ns.last_outputs[0];
  EXPECT_TRUE(ns.holding);
  EXPECT_STREQ(ns.hold_reason, autonomy::to_string(autonomy::Reason::kNotFinite));
  EXPECT_EQ(ns.rejected.value, ns.inferences.value);
  EXPECT_EQ(ns.rejected_by_reason[static_cast<std::size_t>(autonomy::Reason::kNotFinite)],
            ns.inferences.value);
  EXPECT_LT(a.moved_m(), 0.3f);
  EXPECT_NEAR(a.rig.quad.altitude_m(), kTakeOffHeightM, 0.4f);
  a.expect_no_deadline_missed();
  const std::string report = a.rig.cli("network");
  EXPECT_NE(report.find("HOLD (output not finite"), std::string::npos) << report;
}

TEST(AutonomousFlight, HandedOverBelowTheBandHoldsAtItsFloor) {
  constexpr float kBelowBandM = 2.0f;
  constexpr uint32_t kClimbMs = 8000;
  Network net(constant_model(kForward, 3.0e38f));   // every output rejected: the vehicle holds
  ASSERT_TRUE(net.ok);
  AutonomousRig a(&net);
  ASSERT_TRUE(a.rig.init());
  const auto floor = a.rig.core->params().get_float("auto_h_min");   // the firmware's own value
  ASSERT_TRUE(floor.has_value());
  const float floor_m = *floor;
  ASSERT_GT(floor_m, kBelowBandM + 0.5f) << "the default band no longer starts above the test's take-off";
  a.fly_autonomous(kBelowBandM);
  a.rig.run_ms(kClimbMs);
  EXPECT_TRUE(a.rig.core->network_status().holding);
  EXPECT_NEAR(a.rig.quad.altitude_m(), floor_m, 0.25f);   // climbed into the band, not past its floor
  EXPECT_LT(a.moved_m(), 0.3f);                           // and held its position meanwhile
  a.expect_no_deadline_missed();
}

TEST(AutonomousFlight, CameraFaultMakesOutputStaleAndHolds) {
  Network net(constant_model(kForward));
  ASSERT_TRUE(net.ok);
  AutonomousRig a(&net);
  ASSERT_TRUE(a.rig.init());
  a.fly_autonomous();
  a.rig.run_ms(1000);
  ASSERT_FALSE(a.rig.core->network_status().holding);
  a.camera.set_fail(true);
  a.rig.run_ms(1000);
  const NetworkStatus& ns = a.rig.core->network_status();
  EXPECT_TRUE(ns.holding);
  EXPECT_STREQ(ns.hold_reason, autonomy::to_string(autonomy::Reason::kStale));
  EXPECT_GT(ns.camera_faults.value, 0u);
}

TEST(AutonomousFlight, WithoutCameraAutonomousModeHolds) {
  AutonomousRig a(nullptr);
  ASSERT_TRUE(a.rig.init());
  EXPECT_FALSE(a.rig.core->network_status().present);
  a.fly_autonomous();
  a.rig.run_ms(2000);
  const NetworkStatus& ns = a.rig.core->network_status();
  EXPECT_EQ(a.rig.core->vehicle().outputs().mode, vehicle::Mode::kAutonomous);
  EXPECT_TRUE(ns.holding);
  EXPECT_EQ(ns.inferences.value, 0u);
  EXPECT_LT(a.moved_m(), 0.3f);
  EXPECT_NE(a.rig.cli("network").find("network absent"), std::string::npos);
}

TEST(AutonomousFlight, EachSliceStaysWithinTheMacBudget) {
  Network net(constant_model(kForward));
  ASSERT_TRUE(net.ok);
  std::vector<uint8_t> img(static_cast<std::size_t>(kPreset.input_h * kPreset.input_w * 3), 40);
  ASSERT_TRUE(net.engine.start({img.data(), kPreset.input_h, kPreset.input_w}));
  const uint64_t budget = kDefaultNetworkSliceMacs;
  const uint64_t bound = budget + net.engine.max_unit_macs();
  uint32_t slices = 0;
  for (; slices < 10'000; ++slices) {
    auto r = net.engine.step(budget);
    ASSERT_TRUE(r);
    EXPECT_LE(r->macs, bound);
    if (r->done) break;
  }
  // The slot (kNetworkSlotHz) runs one slice per 1 ms scheduler pass: the job must fit a period.
  EXPECT_LT(slices + 1u, 1000u / kNetworkSlotHz);
}

}  // namespace
}  // namespace canopy::flight::test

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

// firmware/ulog through its public API: FORMAT text, the bytes a Logger writes (read back by a
// small walker here), rates, dropouts, parameter changes, sink failures; and the POSIX sink.
#include <gtest/gtest.h>

#include <cstring>
#include <map>
#include <string>
#include <vector>

#include "drivers/ulog_file/ulog_file.hpp"
#include "firmware/params/params.hpp"
#include "firmware/ulog/ulog.hpp"
#include "sitl/log/synth_topics.hpp"

namespace {

using namespace canopy;
using namespace canopy::sitl::log;

class MemorySink : public ulog::Sink {
 public:
  Status<ulog::Error> write(std::span<const uint8_t> b) override {
    if (fail_after >= 0 && bytes.size() + b.size() > static_cast<std::size_t>(fail_after))
      return unexpected(ulog::Error::kSinkFull);
    bytes.insert(bytes.end(), b.begin(), b.end());
    writes++;
    return {};
  }
  Status<ulog::Error> flush() override {
    flushes++;
    return {};
  }
  std::vector<uint8_t> bytes;
  long fail_after = -1;
  int writes = 0;
  int flushes = 0;
};

struct Msg {
  char type;
  std::vector<uint8_t> body;
};

// Splits a file into messages; fails the test on a malformed header or a partial message
// (unless allow_partial_tail: a sink that filled up may end inside one).
std::vector<Msg> walk(const std::vector<uint8_t>& f, bool allow_partial_tail = false) {
  std::vector<Msg> out;
  EXPECT_GE(f.size(), ulog::kFileHeaderBytes);
  EXPECT_EQ(0, std::memcmp(f.data(), ulog::kFileMagic.data(), ulog::kFileMagic.size()));
  EXPECT_EQ(ulog::kFileVersion, f[7]);
  std::size_t pos = ulog::kFileHeaderBytes;
  while (pos + ulog::kMsgHeaderBytes <= f.size()) {
    uint16_t size = 0;
    std::memcpy(&size, &f[pos], 2);
    const char type = static_cast<char>(f[pos + 2]);
    if (pos + 3 + size > f.size()) break;
    out.push_back({type, std::vector<uint8_t>(f.begin() + static_cast<long>(pos) + 3,
                                              f.begin() + static_cast<long>(pos) + 3 + size)});
    pos += 3 + size;
  }
  if (!allow_partial_tail) {
    EXPECT_EQ(pos, f.size()) << "partial message at " << pos;
  }
  return out;
}

std::map<uint16_t, int> data_counts(const std::vector<Msg>& msgs) {
  std::map<uint16_t, int> c;
  for (const Msg& m : msgs)
    if (m.type == 'D') {
      uint16_t id = 0;
      std::memcpy(&id, m.body.data(), 2);
      c[id]++;
    }
  return c;
}

int count_type(const std::vector<Msg>& msgs, char t) {
  int n = 0;
  for (const Msg& m : msgs) n += m.type == t;
  return n;
}

constexpr params::ParamDef kParams[] = {
    params::float_param("rate_roll_p", 0.15f, 0.0f, 1.0f, "", "roll rate P"),
    params::int_param("loop_rate", 1000, 100, 8000, "Hz", "loop rate"),
};

struct Rig {
  SynthFlight flight;
  std::vector<uint8_t> ring;
  ulog::Logger logger;
  MemorySink sink;
  explicit Rig(std::size_t ring_bytes = 65536) : ring(ring_bytes) {
    EXPECT_TRUE(logger.init(ring));
    for (const auto& t : topics(flight)) EXPECT_TRUE(logger.add_from_profile(*t.desc, t.latest));
  }
  // Runs the synthetic flight at 1 kHz, draining every drain_every ticks (0: never).
  void fly(uint64_t from_tick, uint64_t ticks, uint64_t drain_every = 20) {
    for (uint64_t k = from_tick; k < from_tick + ticks; ++k) {
      const uint64_t now = 1'000'000 + k * 1000;
      flight.step(k, now);
      logger.tick(now);
      if (drain_every != 0 && k % drain_every == drain_every - 1) logger.drain(now);
    }
  }
};

TEST(UlogFormat, NamesTypesArraysAndPaddingHoles) {
  char buf[ulog::kMaxMessageBytes];
  const auto n = ulog::format_text(kStatusDesc, buf);
  ASSERT_TRUE(n);
  EXPECT_EQ(std::string(buf, *n),
            "vehicle_status:uint64_t timestamp;uint8_t nav_state;uint8_t arming_state;bool failsafe;"
            "uint8_t[1] _padding0;uint32_t failsafe_flags;");
  const auto a = ulog::format_text(kAttSpDesc, buf);
  ASSERT_TRUE(a);
  EXPECT_EQ(std::string(buf, *a), "vehicle_attitude_setpoint:uint64_t timestamp;float[4] q_d;float thrust;");
  // Trailing padding (sizeof 32, fields end at 28) is not logged.
  EXPECT_EQ(sizeof(AttitudeSetpoint), 32u);
  EXPECT_EQ(ulog::logged_size(kAttSpDesc), 28u);
}

TEST(UlogFormat, RejectsStructsWithoutLeadingTimestampOrWithOverlaps) {
  const FieldDesc no_ts[] = {{"x", FieldType::kFloat, 1, 0}};
  EXPECT_EQ(ulog::validate({"bad", no_ts, 1, 4}).error(), ulog::Error::kBadStruct);
  const FieldDesc overlap[] = {{"timestamp", FieldType::kUint64, 1, 0}, {"x", FieldType::kFloat, 1, 4}};
  EXPECT_EQ(ulog::validate({"bad", overlap, 2, 16}).error(), ulog::Error::kBadStruct);
  const FieldDesc ok[] = {{"timestamp", FieldType::kUint64, 1, 0}, {"x", FieldType::kFloat, 1, 8}};
  EXPECT_EQ(ulog::validate({"bad name", ok, 2, 16}).error(), ulog::Error::kBadStruct);
  EXPECT_EQ(ulog::validate({"ok", ok, 2, 8}).error(), ulog::Error::kBadStruct);   // past sizeof
  EXPECT_TRUE(ulog::validate({"ok", ok, 2, 16}));
}

TEST(UlogLogger, WritesHeaderFlagBitsDefinitionsThenData) {
  Rig rig;
  params::ParamStore store;
  ASSERT_TRUE(store.add_group(kParams));
  rig.logger.set_params(&store);
  ASSERT_TRUE(rig.logger.add_info({"sys_name", "Canopy"}));
  ASSERT_TRUE(rig.logger.start(1'000'000, rig.sink));
  rig.fly(0, 100);
  rig.logger.finish(1'100'000);
  uint64_t ts = 0;
  std::memcpy(&ts, &rig.sink.bytes[8], 8);
  EXPECT_EQ(ts, 1'000'000u);
  const auto msgs = walk(rig.sink.bytes);
  ASSERT_GT(msgs.size(), 3u);
  EXPECT_EQ(msgs[0].type, 'B');
  EXPECT_EQ(msgs[0].body.size(), ulog::kFlagBitsBytes);
  EXPECT_EQ(msgs[1].type, 'I');
  EXPECT_EQ(count_type(msgs, 'F'), static_cast<int>(kSynthTopicCount));
  EXPECT_EQ(count_type(msgs, 'A'), static_cast<int>(kSynthTopicCount));
  EXPECT_EQ(count_type(msgs, 'P'), 2);
  // Definitions (B I F P) all precede the first A, and every D follows the As.
  std::size_t first_a = 0;
  while (msgs[first_a].type != 'A') ++first_a;
  for (std::size_t i = 0; i < msgs.size(); ++i) {
    const bool def = std::strchr("BIFP", msgs[i].type) != nullptr;
    EXPECT_EQ(def, i < first_a) << i << " " << msgs[i].type;
  }
  EXPECT_EQ(rig.logger.stats().bytes_written, rig.sink.bytes.size());
}

TEST(UlogLogger, LogsEachTopicAtItsProfileRate) {
  Rig rig;
  ASSERT_TRUE(rig.logger.start(1'000'000, rig.sink));
  rig.fly(0, 2000);   // 2 s
  rig.logger.finish(3'000'000);
  const auto counts = data_counts(walk(rig.sink.bytes));
  for (std::size_t i = 0; i < rig.logger.source_count(); ++i) {
    const ulog::Source& s = rig.logger.source(i);
    const int native = std::string(s.desc->name).find("position") != std::string::npos ? 100
                       : s.desc == &kStatusDesc || s.desc == &kBatteryDesc     ? 50
                       : s.desc == &kNetDesc                                   ? 20
                                                                               : 1000;
    const int expected = 2 * (s.rate_hz == 0 || s.rate_hz > native ? native : s.rate_hz);
    EXPECT_EQ(counts.at(static_cast<uint16_t>(i)), expected) << s.desc->name;
  }
}

// rearm(): a second log with the same configuration, complete on its own, counted afresh.
TEST(UlogLogger, RearmStartsASecondWholeLogAfterFinish) {
  Rig rig;
  ASSERT_TRUE(rig.logger.start(1'000'000, rig.sink));
  rig.fly(0, 1000);
  rig.logger.finish(2'000'000);
  EXPECT_FALSE(rig.logger.start(2'000'000, rig.sink)) << "start() without rearm() must refuse";
  rig.logger.rearm();
  EXPECT_EQ(rig.logger.state(), ulog::State::kIdle);
  EXPECT_EQ(rig.logger.stats().messages, 0u);
  MemorySink second;
  ASSERT_TRUE(rig.logger.start(2'000'000, second));
  rig.fly(1000, 1000);
  rig.logger.finish(3'000'000);
  uint64_t ts = 0;
  std::memcpy(&ts, &second.bytes[8], 8);
  EXPECT_EQ(ts, 2'000'000u);
  const auto counts = data_counts(walk(second.bytes));
  const auto first = data_counts(walk(rig.sink.bytes));
  EXPECT_EQ(counts, first) << "the same second of flight logs the same samples per topic";
  EXPECT_EQ(rig.logger.stats().bytes_written, second.bytes.size());
}

TEST(UlogLogger, ATopicNeverPublishedIsNotLogged) {
  Rig rig;
  VehicleAttitude silent{};   // timestamp 0: nobody published it
  ASSERT_TRUE(rig.logger.add_source({&kAttDesc, &silent, 250}));
  ASSERT_TRUE(rig.logger.start(1'000'000, rig.sink));
  rig.fly(0, 100);
  rig.logger.finish(1'100'000);
  const auto counts = data_counts(walk(rig.sink.bytes));
  EXPECT_EQ(counts.count(static_cast<uint16_t>(kSynthTopicCount)), 0u);
  EXPECT_EQ(counts.at(0), 25);
}

TEST(UlogLogger, FullRingDropsWholeMessagesAndRecordsOneDropout) {
  Rig rig(ulog::kMinRingBytes);   // 2 KiB: about 60 messages
  ASSERT_TRUE(rig.logger.start(1'000'000, rig.sink));
  rig.fly(0, 200, 0);   // 200 ms without draining
  const ulog::Stats s1 = rig.logger.stats();
  EXPECT_GT(s1.dropped_messages, 0u);
  EXPECT_EQ(s1.dropouts, 1u);
  EXPECT_LE(s1.ring_peak, ulog::kMinRingBytes);
  rig.logger.drain(1'200'000);
  rig.fly(200, 100);   // drained again: the next push writes a DROPOUT first
  rig.logger.finish(1'300'000);
  const auto msgs = walk(rig.sink.bytes);   // every message whole
  ASSERT_EQ(count_type(msgs, 'O'), 1);
  for (const Msg& m : msgs)
    if (m.type == 'O') {
      uint16_t ms = 0;
      std::memcpy(&ms, m.body.data(), 2);
      EXPECT_GT(ms, 100);   // the ring filled within ~60 ms of a 200 ms gap
      EXPECT_LE(ms, 200);
    }
  EXPECT_EQ(rig.logger.stats().stop_reason, ulog::Error::kNone);
}

TEST(UlogLogger, ParameterChangeIsLoggedOnceAfterTheStart) {
  Rig rig;
  params::ParamStore store;
  ASSERT_TRUE(store.add_group(kParams));
  rig.logger.set_params(&store);
  ASSERT_TRUE(rig.logger.start(1'000'000, rig.sink));
  rig.fly(0, 10);
  ASSERT_TRUE(store.set_float("rate_roll_p", 0.2f));
  rig.fly(10, 10);
  ASSERT_TRUE(store.set_float("rate_roll_p", 0.2f));   // no change in value: nothing new
  rig.fly(20, 10);
  rig.logger.finish(1'030'000);
  const auto msgs = walk(rig.sink.bytes);
  EXPECT_EQ(count_type(msgs, 'P'), 3);   // two at start, one change
  EXPECT_EQ(rig.logger.stats().param_changes, 1u);
  const Msg* last = nullptr;
  for (const Msg& m : msgs)
    if (m.type == 'P') last = &m;
  ASSERT_NE(last, nullptr);
  const std::string key(reinterpret_cast<const char*>(&last->body[1]), last->body[0]);
  EXPECT_EQ(key, "float rate_roll_p");
  float v = 0;
  std::memcpy(&v, &last->body[1 + last->body[0]], 4);
  EXPECT_EQ(v, 0.2f);
}

TEST(UlogLogger, TextMessagesCarryLevelAndTimestamp) {
  Rig rig;
  ASSERT_TRUE(rig.logger.start(1'000'000, rig.sink));
  rig.logger.text(ulog::LogLevel::kWarning, 1'234'567, "failsafe: rc lost");
  rig.logger.finish(1'300'000);
  for (const Msg& m : walk(rig.sink.bytes))
    if (m.type == 'L') {
      EXPECT_EQ(m.body[0], '4');
      uint64_t ts = 0;
      std::memcpy(&ts, &m.body[1], 8);
      EXPECT_EQ(ts, 1'234'567u);
      EXPECT_EQ(std::string(m.body.begin() + 9, m.body.end()), "failsafe: rc lost");
      return;
    }
  FAIL() << "no LOGGING message";
}

TEST(UlogLogger, LongTextIsCutAndCountedAndLongInfoRefused) {
  Rig rig;
  const std::string long_value(ulog::kMaxTextBytes + 1, 'x');
  EXPECT_EQ(rig.logger.add_info({"sys_name", long_value.c_str()}).error(), ulog::Error::kTooLarge);
  ASSERT_TRUE(rig.logger.start(1'000'000, rig.sink));
  rig.logger.text(ulog::LogLevel::kInfo, 1'000'001, long_value);
  rig.logger.finish(1'100'000);
  EXPECT_EQ(rig.logger.stats().truncated_texts, 1u);
  for (const Msg& m : walk(rig.sink.bytes))
    if (m.type == 'L') {
      EXPECT_EQ(m.body.size(), 1 + 8 + ulog::kMaxTextBytes);
    }
}

TEST(UlogLogger, SinkFailureStopsLoggingWithAReasonWhileTicksGoOn) {
  Rig rig;
  rig.sink.fail_after = 20'000;
  ASSERT_TRUE(rig.logger.start(1'000'000, rig.sink));
  rig.fly(0, 3000);   // the producer keeps being called after the sink is full
  EXPECT_EQ(rig.logger.state(), ulog::State::kStopped);
  EXPECT_EQ(rig.logger.stats().stop_reason, ulog::Error::kSinkFull);
  EXPECT_EQ(rig.logger.stats().sink_errors, 1u);
  EXPECT_LE(rig.sink.bytes.size(), 20'000u);
  const uint32_t msgs = rig.logger.stats().messages;
  rig.fly(3000, 100);
  EXPECT_EQ(rig.logger.stats().messages, msgs);   // stopped: tick is a no-op
  EXPECT_GT(count_type(walk(rig.sink.bytes, true), 'D'), 100);   // what was written reads back
}

TEST(UlogLogger, StartFailsWhenTheSinkRefusesTheDefinitions) {
  Rig rig;
  rig.sink.fail_after = 100;
  const auto r = rig.logger.start(1'000'000, rig.sink);
  ASSERT_FALSE(r);
  EXPECT_EQ(r.error(), ulog::Error::kSinkFull);
  EXPECT_EQ(rig.logger.state(), ulog::State::kStopped);
}

TEST(UlogLogger, ConfigurationIsRefusedAfterStartAndForUnknownTopics) {
  Rig rig;
  VehicleAttitude other{};
  const StructDesc unknown{"not_in_profile", kAttFields, 2, sizeof(VehicleAttitude)};
  EXPECT_EQ(rig.logger.add_from_profile(unknown, &other).error(), ulog::Error::kNotInProfile);
  ASSERT_TRUE(rig.logger.start(1'000'000, rig.sink));
  EXPECT_EQ(rig.logger.add_source({&kAttDesc, &other, 10}).error(), ulog::Error::kNotIdle);
}

TEST(UlogRing, RejectsStorageThatIsNotAPowerOfTwo) {
  std::vector<uint8_t> s(3000);
  ulog::Ring r;
  EXPECT_EQ(r.init(s).error(), ulog::Error::kBadRing);
}

TEST(UlogRing, WholeMessagesAcrossTheWrap) {
  std::vector<uint8_t> s(ulog::kMinRingBytes);
  ulog::Ring r;
  ASSERT_TRUE(r.init(s));
  std::vector<uint8_t> a(700, 1), b(700, 2), got;
  for (int round = 0; round < 10; ++round) {
    ASSERT_TRUE(r.push(a, b));
    EXPECT_FALSE(r.push(a, b));   // 2800 > 2048: nothing written
    EXPECT_EQ(r.used(), 1400u);
    got.clear();
    for (int i = 0; i < 2; ++i) {
      const auto p = r.peek();
      got.insert(got.end(), p.begin(), p.end());
      r.pop(p.size());
    }
    ASSERT_EQ(got.size(), 1400u);
    EXPECT_EQ(got[699], 1);
    EXPECT_EQ(got[700], 2);
  }
}

TEST(UlogFileSink, UnwritablePathAndFullDeviceAreNamed) {
  ulog_file::FileSink f;
  const auto r = f.open("/nonexistent-dir/x.ulg");
  ASSERT_FALSE(r);
  EXPECT_EQ(r.error(), ulog::Error::kSinkIo);
  EXPECT_EQ(f.errno_value(), ENOENT);
  ASSERT_TRUE(f.open("/dev/full"));
  const uint8_t b[16] = {};
  const auto w = f.write(b);
  ASSERT_FALSE(w);
  EXPECT_EQ(w.error(), ulog::Error::kSinkFull);
  EXPECT_EQ(f.errno_value(), ENOSPC);
}

}  // namespace

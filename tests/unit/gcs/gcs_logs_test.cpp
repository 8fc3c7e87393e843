// gcs::Link log download over a LogStore held in memory: the listing (one LOG_ENTRY per log,
// ranges), LOG_DATA chunks that rebuild the log byte for byte, bounded per update(), bad ids and
// offsets answered with count 0 and a STATUSTEXT, LOG_ERASE refused while the guard refuses.
#include <gtest/gtest.h>

#include <cstring>
#include <string>
#include <vector>

#include "firmware/gcs/gcs.hpp"

namespace mav = canopy::mavlink;
namespace gcs = canopy::gcs;

namespace {

constexpr uint8_t kGcsSys = 255, kGcsComp = 190;

class MemoryLogs final : public gcs::LogStore {
 public:
  std::vector<std::vector<uint8_t>> logs;
  int refreshes = 0, ends = 0, erases = 0;
  bool fail_reads = false;
  uint16_t refresh() override {
    ++refreshes;
    return count();
  }
  uint16_t count() const override { return static_cast<uint16_t>(logs.size()); }
  bool entry(uint16_t id, Entry& out) const override {
    if (id >= logs.size()) return false;
    out.size = static_cast<uint32_t>(logs[id].size());
    out.time_utc = 1'700'000'000u + id;
    return true;
  }
  int32_t read(uint16_t id, uint32_t ofs, std::span<uint8_t> out) override {
    if (fail_reads) return -1;
    const auto& l = logs.at(id);
    if (ofs >= l.size()) return 0;
    const std::size_t n = std::min(out.size(), l.size() - ofs);
    std::memcpy(out.data(), l.data() + ofs, n);
    return static_cast<int32_t>(n);
  }
  const char* erase_all() override {
    ++erases;
    logs.clear();
    return nullptr;
  }
  void end() override { ++ends; }
};

const char* refuse_armed(void* ctx) { return *static_cast<bool*>(ctx) ? "vehicle is armed" : nullptr; }

struct Fixture {
  canopy::params::ParamStore store;
  gcs::Link link{store, {}};
  MemoryLogs logs;
  mav::Parser rx;
  uint8_t seq = 0;
  bool armed = false;
  Fixture() {
    link.set_log_store(&logs);
    link.set_write_guard(refuse_armed, &armed);
    std::vector<uint8_t> a(1000), b(90);
    for (std::size_t i = 0; i < a.size(); ++i) a[i] = static_cast<uint8_t>(i * 7 + 3);
    for (std::size_t i = 0; i < b.size(); ++i) b[i] = static_cast<uint8_t>(255 - i);
    logs.logs = {a, b};
  }
  template <typename M>
  void send(M m) {
    m.target_system = 1;
    m.target_component = 1;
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
  // update() until nothing more comes (at most `updates` times), every frame of type M.
  template <typename M>
  std::vector<M> pump(int updates, std::string* texts = nullptr) {
    std::vector<M> out;
    for (int i = 0; i < updates; ++i) {
      link.update({}, 0);
      for (const auto& f : drain()) {
        M m{};
        if (mav::decode(f, m)) out.push_back(m);
        mav::StatusText st{};
        if (texts != nullptr && mav::decode(f, st)) *texts += std::string(st.text, strnlen(st.text, 50)) + "\n";
      }
    }
    return out;
  }
  mav::LogRequestData data_request(uint16_t id, uint32_t ofs, uint32_t count) {
    mav::LogRequestData r{};
    r.id = id;
    r.ofs = ofs;
    r.count = count;
    return r;
  }
};

}  // namespace

TEST(GcsLogs, ListSendsOneEntryPerLogWithSizeTimeAndCount) {
  Fixture fx;
  mav::LogRequestList l{};
  l.end = 0xFFFF;
  fx.send(l);
  const auto e = fx.pump<mav::LogEntry>(3);
  ASSERT_EQ(e.size(), 2u);
  EXPECT_EQ(fx.logs.refreshes, 1);
  for (uint16_t i = 0; i < 2; ++i) {
    EXPECT_EQ(e[i].id, i);
    EXPECT_EQ(e[i].num_logs, 2u);
    EXPECT_EQ(e[i].last_log_num, 1u);
    EXPECT_EQ(e[i].time_utc, 1'700'000'000u + i);
  }
  EXPECT_EQ(e[0].size, 1000u);
  EXPECT_EQ(e[1].size, 90u);
  l.start = 1;
  l.end = 1;
  fx.send(l);
  const auto one = fx.pump<mav::LogEntry>(3);
  ASSERT_EQ(one.size(), 1u);
  EXPECT_EQ(one[0].id, 1u);
}

TEST(GcsLogs, AnEmptyStoreAnswersOneEntryWithNoLogsAndARangePastTheEndIsSaid) {
  Fixture fx;
  mav::LogRequestList l{};
  l.start = 5;
  l.end = 0xFFFF;
  fx.send(l);
  std::string texts;
  EXPECT_TRUE(fx.pump<mav::LogEntry>(2, &texts).empty());
  EXPECT_NE(texts.find("log list: no logs in 5..65535 (2 logs)"), std::string::npos) << texts;
  fx.logs.logs.clear();
  l.start = 0;
  fx.send(l);
  const auto e = fx.pump<mav::LogEntry>(2);
  ASSERT_EQ(e.size(), 1u);
  EXPECT_EQ(e[0].num_logs, 0u);
}

TEST(GcsLogs, DataChunksRebuildTheLogByteForByteAndArePacedPerUpdate) {
  Fixture fx;
  fx.send(fx.data_request(0, 0, gcs::kLogDataToEnd));
  EXPECT_EQ(fx.link.queued(), 0u);   // nothing before update()
  fx.link.update({}, 0);
  std::size_t first = 0;
  std::vector<uint8_t> got;
  for (const auto& f : fx.drain()) {
    mav::LogData d{};
    if (!mav::decode(f, d)) continue;
    ++first;
    EXPECT_EQ(d.ofs, got.size());
    got.insert(got.end(), d.data, d.data + d.count);
  }
  EXPECT_EQ(first, gcs::kLogDataPerUpdate);
  for (const auto& d : fx.pump<mav::LogData>(10)) {
    EXPECT_EQ(d.ofs, got.size());
    EXPECT_LE(d.count, mav::kLogDataLen);
    got.insert(got.end(), d.data, d.data + d.count);
  }
  EXPECT_EQ(got, fx.logs.logs[0]);
  EXPECT_EQ(fx.link.stats().log_data_sent.value, 12u);   // ceil(1000 / 90)
  // A middle range: exactly the bytes asked for.
  fx.send(fx.data_request(0, 500, 100));
  const auto mid = fx.pump<mav::LogData>(3);
  ASSERT_EQ(mid.size(), 2u);
  EXPECT_EQ(mid[0].ofs, 500u);
  EXPECT_EQ(mid[0].count, 90u);
  EXPECT_EQ(mid[1].ofs, 590u);
  EXPECT_EQ(mid[1].count, 10u);
  EXPECT_EQ(0, std::memcmp(mid[1].data, fx.logs.logs[0].data() + 590, 10));
  mav::LogRequestEnd end{};
  fx.send(end);
  EXPECT_EQ(fx.logs.ends, 1);
}

TEST(GcsLogs, BadIdsAndOffsetsAreAnsweredWithCountZeroAndSaid) {
  Fixture fx;
  fx.send(fx.data_request(7, 0, 90));
  std::string texts;
  auto d = fx.pump<mav::LogData>(2, &texts);
  ASSERT_EQ(d.size(), 1u);
  EXPECT_EQ(d[0].id, 7u);
  EXPECT_EQ(d[0].count, 0u);
  EXPECT_NE(texts.find("log data: no log id 7 (2 logs)"), std::string::npos) << texts;
  fx.send(fx.data_request(1, 90, 90));    // exactly at the end: end of log
  d = fx.pump<mav::LogData>(2);
  ASSERT_EQ(d.size(), 1u);
  EXPECT_EQ(d[0].ofs, 90u);
  EXPECT_EQ(d[0].count, 0u);
  fx.send(fx.data_request(1, 5000, 90));  // past it: end of log too, counted
  d = fx.pump<mav::LogData>(2);
  ASSERT_EQ(d.size(), 1u);
  EXPECT_EQ(d[0].count, 0u);
  EXPECT_EQ(fx.link.stats().log_refused.value, 2u);
  fx.logs.fail_reads = true;               // a failing read stops the transfer and says where
  fx.send(fx.data_request(0, 180, 900));
  texts.clear();
  EXPECT_TRUE(fx.pump<mav::LogData>(3, &texts).empty());
  EXPECT_NE(texts.find("log data: read of log 0 failed at 180"), std::string::npos) << texts;
}

TEST(GcsLogs, EraseIsRefusedWhileArmedAndOtherwiseEmptiesTheStore) {
  Fixture fx;
  fx.armed = true;
  mav::LogErase e{};
  fx.send(e);
  std::string texts;
  fx.pump<mav::LogEntry>(1, &texts);
  EXPECT_NE(texts.find("log erase refused: vehicle is armed"), std::string::npos) << texts;
  EXPECT_EQ(fx.logs.erases, 0);
  EXPECT_EQ(fx.logs.logs.size(), 2u);
  fx.armed = false;
  fx.send(e);
  texts.clear();
  fx.pump<mav::LogEntry>(1, &texts);
  EXPECT_NE(texts.find("log erase: all logs erased"), std::string::npos) << texts;
  EXPECT_TRUE(fx.logs.logs.empty());
}

TEST(GcsLogs, RequestsForAnotherSystemAreNotAnswered) {
  Fixture fx;
  mav::LogRequestList l{};
  l.end = 0xFFFF;
  l.target_system = 9;
  std::array<uint8_t, mav::kMaxFrameLen> out{};
  auto n = mav::encode(l, {0, kGcsSys, kGcsComp}, out);
  fx.link.receive(std::span<const uint8_t>(out.data(), *n), 0);
  EXPECT_TRUE(fx.pump<mav::LogEntry>(2).empty());
  EXPECT_EQ(fx.link.stats().not_for_us.value, 1u);
}

// serial_mux::SerialMux: the CLI keeps the port until a MAVLink start byte, the link then owns
// it (CLI output dropped, frames paced at the line's byte rate) until kIdleToCliUs without a
// frame; CLI bytes are never lost when the CLI reads slowly.
#include "firmware/serial_mux/serial_mux.hpp"

#include <gtest/gtest.h>

#include <cstring>
#include <deque>
#include <string>
#include <vector>

namespace mav = canopy::mavlink;
namespace params = canopy::params;
using canopy::serial_mux::Owner;
using canopy::serial_mux::SerialMux;

namespace {

class FakePort final : public canopy::hal::Console {
 public:
  std::deque<char> in;
  std::string out;
  std::vector<std::size_t> writes;   // bytes per write() call
  std::size_t read(std::span<char> o) override {
    std::size_t n = 0;
    for (; n < o.size() && !in.empty(); ++n) {
      o[n] = in.front();
      in.pop_front();
    }
    return n;
  }
  void write(std::span<const char> t) override {
    out.append(t.data(), t.size());
    writes.push_back(t.size());
  }
  void feed(std::span<const uint8_t> b) { in.insert(in.end(), b.begin(), b.end()); }
  void feed(const char* s) { in.insert(in.end(), s, s + std::strlen(s)); }
};

constexpr params::ParamDef kGroup[] = {
    params::float_param("rate_roll_p", 0.15f, 0.0f, 1.0f, "", "roll rate P gain"),
    params::int_param("loop_rate", 1000, 100, 8000, "Hz", "gyro loop rate"),
};

constexpr uint32_t kBaud = 115'200;

struct Fixture {
  params::ParamStore store;
  canopy::gcs::Link link{store, {}};
  FakePort port;
  SerialMux mux{port, link, kBaud};
  uint8_t seq = 0;
  Fixture() { EXPECT_TRUE(store.add_group(kGroup)); }
  template <typename M>
  void send(const M& m) {
    std::array<uint8_t, mav::kMaxFrameLen> b{};
    auto n = mav::encode(m, {seq++, 255, 190}, b);
    port.feed(std::span<const uint8_t>(b.data(), *n));
  }
  std::string cli() {
    std::array<char, 128> b{};
    return std::string(b.data(), mux.read(b));
  }
  std::vector<mav::Frame> frames() {
    std::vector<mav::Frame> f;
    mav::Parser rx;
    rx.feed(std::span<const uint8_t>(reinterpret_cast<const uint8_t*>(port.out.data()), port.out.size()),
            [&](const mav::Frame& fr) { f.push_back(fr); });
    return f;
  }
  void run(uint64_t from_us, uint64_t to_us, uint64_t step_us) {
    for (uint64_t t = from_us; t < to_us; t += step_us) mux.poll({}, t);
  }
};

mav::Heartbeat gcs_heartbeat() {
  mav::Heartbeat hb{};
  hb.type = mav::kMavTypeGcs;
  hb.autopilot = mav::kMavAutopilotInvalid;
  hb.mavlink_version = mav::kMavlinkVersion;
  return hb;
}

}  // namespace

TEST(SerialMux, TextIsTheClisAndItsOutputGoesOut) {
  Fixture fx;
  fx.port.feed("get loop_rate\r");
  fx.mux.poll({}, 0);
  EXPECT_EQ(fx.cli(), "get loop_rate\r");
  fx.mux.write(std::span<const char>("loop_rate = 1000\r\n", 18));
  EXPECT_EQ(fx.port.out, "loop_rate = 1000\r\n");
  fx.run(0, 2'000'000, 1000);   // no heartbeat into a CLI session
  EXPECT_EQ(fx.port.out, "loop_rate = 1000\r\n");
  EXPECT_EQ(fx.mux.owner(), Owner::kCli);
}

TEST(SerialMux, AMavlinkFrameHandsThePortToTheLinkWhichAnswers) {
  Fixture fx;
  fx.send(gcs_heartbeat());
  mav::ParamRequestList l{};
  l.target_system = 1;
  l.target_component = 1;
  fx.send(l);
  fx.run(0, 200'000, 100);
  EXPECT_EQ(fx.mux.owner(), Owner::kMavlink);
  EXPECT_EQ(fx.mux.stats().to_mavlink.value, 1u);
  EXPECT_EQ(fx.cli(), "");   // the frame's bytes never reach the CLI
  std::size_t heartbeats = 0, values = 0;
  for (const auto& f : fx.frames()) {
    heartbeats += f.msgid == mav::Heartbeat::kId;
    values += f.msgid == mav::ParamValue::kId;
  }
  EXPECT_EQ(heartbeats, 1u);
  EXPECT_EQ(values, 2u);
  EXPECT_EQ(fx.link.parser_stats().drops(mav::Drop::kBadCrc), 0u);
  const std::size_t before = fx.port.out.size();
  fx.mux.write(std::span<const char>("text\r\n", 6));   // the CLI's output is dropped now
  EXPECT_EQ(fx.port.out.size(), before);
  EXPECT_EQ(fx.mux.stats().cli_bytes_dropped.value, 6u);
}

TEST(SerialMux, FramesGoOutNoFasterThanTheLineCarriesThem) {
  Fixture fx;
  fx.send(gcs_heartbeat());
  mav::ParamRequestList l{};
  l.target_system = 1;
  l.target_component = 1;
  fx.send(l);
  fx.run(0, 5'000, 10);   // polls every 10 us: far faster than 115200 baud moves bytes
  const double line_bytes = 5'000e-6 * kBaud / 10.0;   // 57.6 in 5 ms
  EXPECT_LE(fx.port.out.size(), line_bytes + canopy::serial_mux::kTxSlackBytes + 1);
  EXPECT_GE(fx.port.out.size(), line_bytes - 2);
  for (std::size_t w : fx.port.writes) EXPECT_LE(w, canopy::serial_mux::kTxSlackBytes);
  fx.run(5'000, 20'000, 10);   // heartbeat 21 B + two PARAM_VALUEs 37 B each, whole
  EXPECT_EQ(fx.port.out.size(), 21u + 2 * 37u);
  EXPECT_EQ(fx.frames().size(), 3u);
}

TEST(SerialMux, TheClisAgainAfterTheGroundStationFallsSilent) {
  Fixture fx;
  fx.send(gcs_heartbeat());
  fx.run(0, 1'000'000, 1000);
  fx.send(gcs_heartbeat());
  fx.run(1'000'000, 3'900'000, 1000);   // 2.9 s after the second heartbeat: still the link's
  EXPECT_EQ(fx.mux.owner(), Owner::kMavlink);
  fx.run(3'900'000, 4'200'000, 1000);
  EXPECT_EQ(fx.mux.owner(), Owner::kCli);
  EXPECT_EQ(fx.mux.stats().to_cli.value, 1u);
  fx.port.out.clear();
  fx.port.feed("help\r");
  fx.run(4'200'000, 6'000'000, 1000);
  EXPECT_EQ(fx.cli(), "help\r");
  EXPECT_EQ(fx.port.out, "");   // no more heartbeats into the CLI session
}

TEST(SerialMux, ASlowCliLosesNoBytes) {
  Fixture fx;
  std::string line(200, 'x');
  fx.port.feed(line.c_str());
  std::string got;
  for (int i = 0; i < 60; ++i) {
    fx.mux.poll({}, static_cast<uint64_t>(i) * 1000);
    std::array<char, 4> b{};   // the CLI reads 4 bytes per turn, the port brings more
    got.append(b.data(), fx.mux.read(b));
  }
  EXPECT_EQ(got, line);
  EXPECT_GT(fx.mux.stats().cli_rx_full.value, 0u);
}

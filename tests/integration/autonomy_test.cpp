// Autonomous flight over the userspace bus with real processes: `canopy run --autonomous`
// starts canopy-sim in the forest with the 20 Hz camera and canopy-fw with the camera slot and
// the shipped int8 model; the mission takes off and hands over to the network. Assertions
// read the JSON summary (firmware task/deadline/network counters), the track CSV and the
// firmware's network log. Also: the SITL deadline clock and the heading-frame guidance as
// pure logic, and canopy-fw's refusal of bad model files.
//
// Sanitized (Debug + ASan) builds fly the short mission and do not assert the rate-loop
// deadlines: instrumented code is many times slower than the firmware the deadlines are for
// (the optimised build asserts them).
#include <gtest/gtest.h>
#include <sys/wait.h>
#include <unistd.h>

#include <nlohmann/json.hpp>

#include <cmath>
#include <cstdio>
#include <fstream>
#include <sstream>
#include <string>
#include <vector>

#include "boards/sitl/sitl.hpp"
#include "firmware/autonomy/autonomy.hpp"
#include "nn/model/model.hpp"
#include "nn/tools/tools.hpp"

namespace {

using nlohmann::json;
using namespace canopy;

#ifdef CANOPY_SANITIZED
constexpr bool kSanitized = true;
#else
constexpr bool kSanitized = false;
#endif

// Horizontal path in autonomous mode at the 1 m/s limit (measured: 4.4 m in 5 s from hover).
constexpr double kMinPathM = kSanitized ? 2.0 : 30.0;
constexpr double kMinOutputsHz = 9.5;                   // the 10 Hz slot, minus start-up
constexpr double kMaxOutputsHz = 20.5;                  // never faster than the 20 Hz camera
constexpr double kHoldDriftM = 0.5;
constexpr int kExitMissionFailed = 3;                   // canopy run: a step, a collision or a failsafe
constexpr double kPi = 3.14159265358979;
// Sanitized builds: the camera at 10 Hz (the network slot's rate, each job still gets a new
// frame): canopy-sim's renderer under ASan dominates these tests' wall time.
const std::string kCamera = kSanitized ? " --camera-rate 10" : "";
// Isolated late starts the host alone can cause: in a VM, time the hypervisor takes from the
// vCPU still counts as this thread's CPU time (measured here: rare single jumps of 1-4 ms).
// A real overrun repeats with every network job (hundreds per minute, see the oversized test).
constexpr double kHostNoiseLateSteps = 3;

std::string slurp(const std::string& path) {
  std::ifstream f(path);
  std::stringstream ss;
  ss << f.rdbuf();
  return ss.str();
}

std::string tmp(const std::string& name) {
  return ::testing::TempDir() + "canopy-auto-" + std::to_string(::getpid()) + "-" + name;
}

std::string mission(const std::string& name) {
  return std::string(CANOPY_SOURCE_DIR) + "/tests/integration/missions/" + name;
}

int run_shell(const std::string& cmd, std::string& output) {
  output.clear();
  std::FILE* p = ::popen((cmd + " 2>&1").c_str(), "r");
  if (!p) return -1;
  char buf[4096];
  while (std::fgets(buf, sizeof buf, p)) output += buf;
  const int st = ::pclose(p);
  return WIFEXITED(st) ? WEXITSTATUS(st) : 128 + WTERMSIG(st);
}

struct Flight {
  int exit_status = -1;
  json summary;
  std::string output;
  std::vector<std::vector<std::string>> track;    // CSV rows (header first)
  std::vector<std::vector<std::string>> network;  // network log rows (header first)
};

std::vector<std::vector<std::string>> read_csv(const std::string& path) {
  std::vector<std::vector<std::string>> rows;
  std::istringstream in(slurp(path));
  std::string line;
  while (std::getline(in, line)) {
    std::vector<std::string> f;
    std::stringstream ls(line);
    std::string cell;
    while (std::getline(ls, cell, ',')) f.push_back(cell);
    rows.push_back(f);
  }
  return rows;
}

Flight fly(const std::string& tag, const std::string& mission_file, const std::string& flags) {
  Flight f;
  const std::string json_path = tmp(tag + ".json"), csv_path = tmp(tag + ".csv");
  const std::string cmd = std::string("CANOPY_FW=") + CANOPY_FW_PATH + " " + CANOPY_LAUNCHER +
                          " run --quiet --speed max --script " + mission_file + " --json " +
                          json_path + " --csv " + csv_path + " " + flags;
  f.exit_status = run_shell(cmd, f.output);
  f.summary = json::parse(slurp(json_path), nullptr, false);
  f.track = read_csv(csv_path);
  f.network = read_csv(json_path + ".network.csv");
  return f;
}

#define ASSERT_FLOWN(f)                                                                        \
  ASSERT_FALSE((f).summary.is_discarded()) << "no summary; output:\n" << (f).output;           \
  ASSERT_EQ((f).exit_status, 0) << (f).summary.value("error", std::string()) << "\n" << (f).output; \
  ASSERT_TRUE((f).summary["ok"].get<bool>()) << (f).summary.dump(2)

// Start of the `mode auto` step in seconds of sim time.
double auto_start_s(const Flight& f) {
  for (const json& s : f.summary["mission"]["steps"])
    if (s["command"] == "mode auto") return s["start_s"].get<double>();
  return -1.0;
}

std::size_t column(const std::vector<std::string>& header, const std::string& name) {
  for (std::size_t i = 0; i < header.size(); ++i)
    if (header[i] == name) return i;
  return header.size();
}

// Horizontal path length (true position) from t0 on.
double path_after(const Flight& f, double t0) {
  if (f.track.size() < 2) return 0.0;
  const std::size_t t = column(f.track[0], "t_s"), n = column(f.track[0], "n_m"),
                    e = column(f.track[0], "e_m");
  double len = 0.0, pn = 0.0, pe = 0.0;
  bool have = false;
  for (std::size_t r = 1; r < f.track.size(); ++r) {
    const auto& row = f.track[r];
    if (row.size() <= std::max({t, n, e}) || std::stod(row[t]) < t0) continue;
    const double cn = std::stod(row[n]), ce = std::stod(row[e]);
    if (have) len += std::hypot(cn - pn, ce - pe);
    pn = cn;
    pe = ce;
    have = true;
  }
  return len;
}

// Network-log rows whose result is `result` with time at or after t0 (seconds).
int network_rows(const Flight& f, const std::string& result, double t0) {
  if (f.network.empty()) return 0;
  const std::size_t t = column(f.network[0], "time_us"), r = column(f.network[0], "result");
  int count = 0;
  for (std::size_t i = 1; i < f.network.size(); ++i) {
    const auto& row = f.network[i];
    if (row.size() <= std::max(t, r) || std::stod(row[t]) * 1e-6 < t0) continue;
    if (result.empty() || row[r] == result) ++count;
  }
  return count;
}

double json_number(const json& j, const char* a, const char* b) {
  if (!j.contains(a) || !j[a].contains(b)) return -1.0;
  return j[a][b].get<double>();
}

// ---- the flights -----------------------------------------------------------------------------

TEST(SitlAutonomy, FliesTheForestOnItsOwnWithOutputsAtSlotRateAndNoMissedDeadline) {
  // The shipped fly-forward model (nn/models: constant 0.05 m per frame ahead, heading frame,
  // computed by the full int8 network on every frame): a known answer, so this checks the
  // firmware pipeline (camera -> slices -> guidance -> position controller), not a model's skill.
  const std::string model = std::string(CANOPY_SOURCE_DIR) + "/nn/models/f405_forward_int8.mtrl";
  if (!std::ifstream(model)) GTEST_SKIP() << "missing " << model;
  const Flight f = fly("forest", mission(kSanitized ? "auto_short.mission" : "auto_forest.mission"),
                       "--autonomous --env forest --model " + model + kCamera);
  // Flying straight ahead, it may meet a trunk: `canopy run` then says the mission failed with a
  // collision (exit 3). The pipeline is what this test checks; any other failure fails it.
  ASSERT_FALSE(f.summary.is_discarded()) << "no summary; output:\n" << f.output;
  if (f.exit_status == kExitMissionFailed) {
    ASSERT_EQ(f.summary["mission"].value("reason", std::string()).rfind("collision", 0), 0u) << f.output;
  } else {
    ASSERT_EQ(f.exit_status, 0) << f.summary.value("error", std::string()) << "\n" << f.output;
  }
  for (const json& s : f.summary["mission"]["steps"]) EXPECT_TRUE(s["completed"].get<bool>()) << s.dump();
  EXPECT_NE(slurp(tmp("forest.json") + ".fw.log").find("--set auto_fence=40"), std::string::npos)
      << "--autonomous gives the firmware a geofence 10 m inside the forest's 50 m";
  const json& fw = f.summary["firmware"];
  ASSERT_TRUE(fw.contains("network")) << "no firmware network summary:\n" << fw.dump(2);
  const double t0 = auto_start_s(f);
  ASSERT_GT(t0, 0.0);
  const double t_end = f.summary["sim_time_s"].get<double>();
  // Skip the first second of auto: the job in flight when the mode switched, the first frame.
  const double window = t_end - t0 - 1.0;
  ASSERT_GT(window, 2.0);
  const double accepted_hz = network_rows(f, "accepted", t0 + 1.0) / window;
  const double all_hz = network_rows(f, "", t0 + 1.0) / window;
  std::printf("autonomous %.1f s: path %.1f m, outputs %.2f Hz (accepted %.2f Hz), hold reason '%s'\n",
              t_end - t0, path_after(f, t0), all_hz, accepted_hz,
              fw["network"].value("hold_reason", std::string("?")).c_str());
  EXPECT_GE(accepted_hz, kMinOutputsHz);
  EXPECT_LE(all_hz, kMaxOutputsHz);
  EXPECT_GT(path_after(f, t0), kMinPathM) << "the vehicle should fly, not hover";
  EXPECT_EQ(json_number(fw, "network", "engine_errors"), 0.0);
  const double late = json_number(fw, "rate_loop", "late"), missed = json_number(fw, "rate_loop", "missed");
  std::printf("rate loop: late %.0f missed %.0f; deadline late steps %.0f (max %.0f us)\n", late, missed,
              json_number(fw, "deadline", "late_steps"), json_number(fw, "deadline", "max_late_us"));
  ASSERT_GE(late, 0.0) << "no rate_loop summary";
  EXPECT_EQ(missed, 0.0);
  if (kSanitized) {
    std::printf("sanitized build: rate-loop deadlines reported, not asserted (instrumented code)\n");
  } else {
    EXPECT_LE(json_number(fw, "deadline", "late_steps"), kHostNoiseLateSteps)
        << "steps started late: the firmware's work overran the 1 ms period";
    EXPECT_LE(late, 3 * kHostNoiseLateSteps) << "the real-time chain (imu, rate, motors) started late";
  }
}

TEST(SitlAutonomy, OversizedNetworkSliceShowsUpAsRateLoopDeadlineMisses) {
  // The whole inference in one slice, charged at 10x this host's CPU time (a slower MCU; the
  // sanitized build is slow enough at 1x): each network job overruns the 1 ms step.
  const std::string scale = kSanitized ? "1" : "10";
  const Flight f = fly("oversized", mission("auto_short.mission"),
                       "--autonomous --env forest --fw-arg --network-slice-macs=1000000000 --fw-arg --cpu-scale=" + scale + kCamera);
  ASSERT_FLOWN(f);
  const json& fw = f.summary["firmware"];
  const double jobs = json_number(fw, "network", "inferences");
  const double late = json_number(fw, "rate_loop", "late");
  std::printf("oversized slice: %.0f inferences, rate loop late %.0f, deadline late steps %.0f (max %.0f us)\n",
              jobs, late, json_number(fw, "deadline", "late_steps"), json_number(fw, "deadline", "max_late_us"));
  ASSERT_GT(jobs, 10.0);
  EXPECT_EQ(json_number(fw, "network", "last_slices"), 1.0);
  // Every job spills into the next step: the chain starts late after (nearly) each one.
  EXPECT_GE(late, 0.9 * jobs);
  EXPECT_GT(json_number(fw, "deadline", "max_late_us"), 1000.0);
}

TEST(SitlAutonomy, SameSeedFliesTheSameAutonomousFlight) {
  if (kSanitized) GTEST_SKIP() << "checked in the optimised build (two more sanitized flights are too slow)";
  // Fixed slices + lockstep camera timestamps: the network sees the same frames at the same
  // steps, so an evaluation run is reproducible.
  const Flight a = fly("same-a", mission("auto_short.mission"), "--autonomous --env forest");
  const Flight b = fly("same-b", mission("auto_short.mission"), "--autonomous --env forest");
  ASSERT_FLOWN(a);
  ASSERT_FLOWN(b);
  ASSERT_GT(a.network.size(), 20u);
  EXPECT_EQ(a.network, b.network) << "network log differs between two runs of one seed";
  EXPECT_EQ(a.track, b.track) << "track differs between two runs of one seed";
}

// An f405 int8 model whose heads ignore their input and output `target` (the whole network
// still runs): nn/tools' random model with zero head weights and biases set to the target.
std::string constant_model_file(const nn::Outputs& target, const std::string& name) {
  const nn::Preset& p = nn::kPresetF405;
  nn::tools::Int8Model m = nn::tools::random_int8_model(p, 405);
  constexpr std::size_t kHead = nn::kLayersPerTower - 1;
  constexpr float kResolution = 1e-4f;
  std::size_t k = 0;
  for (std::size_t t = 0; t < static_cast<std::size_t>(nn::kTowerCount); ++t) {
    std::fill(m.weight[t][kHead].begin(), m.weight[t][kHead].end(), int8_t{0});
    const float s_in = m.out_scale[t][kHead - 1];
    for (std::size_t c = 0; c < m.bias[t][kHead].size(); ++c, ++k) {
      m.weight_scale[t][kHead][c] = kResolution / s_in;
      const double s = static_cast<double>(s_in) * m.weight_scale[t][kHead][c];
      m.bias[t][kHead][c] = static_cast<int32_t>(std::lround(target[k] / s));
    }
  }
  const std::vector<std::byte> bytes = nn::tools::encode_int8_model(m);
  const std::string path = tmp(name);
  std::string err;
  EXPECT_TRUE(nn::tools::write_file(path, bytes, err)) << err;
  return path;
}

TEST(SitlAutonomy, OutOfRangeNetworkOutputHoldsPositionWithTheReason) {
  // A 50 m waypoint (auto_wp_max is 3 m): every output is rejected, the vehicle holds.
  const std::string model = constant_model_file({50.0f, 0.0f, 0.0f, 1.0f, 0.0f, 0.0f, 0.0f}, "far.mtrl");
  const Flight f = fly("far", mission("auto_short.mission"), "--env forest --model " + model + kCamera);
  ASSERT_FLOWN(f);
  const json& fw = f.summary["firmware"];
  const double t0 = auto_start_s(f);
  EXPECT_EQ(json_number(fw, "network", "accepted"), 0.0);
  EXPECT_GT(json_number(fw, "network", "waypoint_range"), 20.0);
  EXPECT_EQ(network_rows(f, "accepted", 0.0), 0);
  EXPECT_GT(network_rows(f, "waypoint_range", t0), 20);
  EXPECT_EQ(fw["network"].value("hold_reason", std::string()), "waypoint beyond range limit");
  for (const json& s : f.summary["mission"]["steps"]) {
    if (s["command"] == "hold 5") {
      EXPECT_LT(s["drift_m"].get<double>(), kHoldDriftM) << "held position";
    }
  }
}

TEST(SitlAutonomy, NotFiniteNetworkOutputHoldsWithTheReason) {
  // A head scale so large the x output overflows to Inf.
  const nn::Preset& p = nn::kPresetF405;
  nn::tools::Int8Model m = nn::tools::random_int8_model(p, 405);
  constexpr std::size_t kHead = nn::kLayersPerTower - 1;
  std::fill(m.weight[0][kHead].begin(), m.weight[0][kHead].end(), int8_t{127});
  m.weight_scale[0][kHead][0] = 1e38f;
  const std::string path = tmp("inf.mtrl");
  std::string err;
  ASSERT_TRUE(nn::tools::write_file(path, nn::tools::encode_int8_model(m), err)) << err;
  const Flight f = fly("inf", mission("auto_short.mission"), "--env forest --model " + path + kCamera);
  if (f.output.find("engine refused") != std::string::npos || f.exit_status == 2) {
    GTEST_SKIP() << "the engine refuses this model at load (accumulator bounds): " << f.output;
  }
  ASSERT_FLOWN(f);
  const json& fw = f.summary["firmware"];
  EXPECT_EQ(json_number(fw, "network", "accepted"), 0.0);
  EXPECT_GT(json_number(fw, "network", "not_finite"), 20.0);
  EXPECT_EQ(fw["network"].value("hold_reason", std::string()), "output not finite (NaN/Inf)");
}

// ---- canopy-fw flag errors -------------------------------------------------------------------

TEST(SitlAutonomy, BadModelFilesAreRefusedByNameWithExitTwo) {
  std::string out;
  const std::string bus = "canopy-auto-bad-" + std::to_string(::getpid());
  const std::string fw = std::string(CANOPY_FW_PATH) + " --bus local:" + bus + " --console none --model ";
  const std::string missing = tmp("missing.mtrl");
  EXPECT_EQ(run_shell(fw + missing, out), 2) << out;
  EXPECT_NE(out.find(missing), std::string::npos) << out;
  EXPECT_NE(out.find("cannot open"), std::string::npos) << out;

  const std::string junk = tmp("junk.mtrl");
  std::ofstream(junk) << "this is not a model";
  EXPECT_EQ(run_shell(fw + junk, out), 2) << out;
  EXPECT_NE(out.find(junk), std::string::npos) << out;

  // A real model cut short: the container check names it.
  const std::string shipped = std::string(CANOPY_SOURCE_DIR) + "/nn/models/f405_synthetic_int8.mtrl";
  const std::string cut = tmp("cut.mtrl");
  {
    const std::string bytes = slurp(shipped);
    ASSERT_GT(bytes.size(), 1000u);
    std::ofstream(cut, std::ios::binary) << bytes.substr(0, bytes.size() / 2);
  }
  EXPECT_EQ(run_shell(fw + cut, out), 2) << out;
  EXPECT_NE(out.find(cut), std::string::npos) << out;
  EXPECT_NE(out.find("truncated"), std::string::npos) << out;
  // Refused before joining the bus: no shared-memory segment is left behind.
  EXPECT_FALSE(std::ifstream("/dev/shm/canopy-bus-" + bus).good());
}

// ---- the deadline clock (pure) ---------------------------------------------------------------

class FakeCpu final : public hal::Clock {
 public:
  uint64_t now_us() const override { return t; }
  uint64_t t = 5000;
};

// One step: its work takes work_us of CPU, then the board waits wait_us (CPU not charged:
// e.g. a busy-polling wait for the simulator).
void step(boards::sitl::DeadlineClock& c, FakeCpu& cpu, uint64_t sample_us, uint64_t work_us,
          uint64_t wait_us = 300) {
  c.begin_step(sample_us);
  cpu.t += work_us;
  c.end_step();
  cpu.t += wait_us;
}

TEST(SitlDeadlineClock, ReadsTheSampleTimeWhileTheWorkFitsItsPeriod) {
  FakeCpu cpu;
  boards::sitl::DeadlineClock c(cpu);
  cpu.t += 100'000;               // start-up work before the first step delays nothing
  step(c, cpu, 1000, 900);
  for (uint64_t k = 2; k < 100; ++k) {
    c.begin_step(k * 1000);       // 0.9 ms of work per 1 ms step, waits not charged
    EXPECT_EQ(c.now_us(), k * 1000);
    cpu.t += 900;
    c.end_step();
    cpu.t += 5000;
  }
  EXPECT_EQ(c.late_steps(), 0u);
}

TEST(SitlDeadlineClock, WorkBeyondThePeriodMakesTheNextStepsLateUntilCaughtUp) {
  FakeCpu cpu;
  boards::sitl::DeadlineClock c(cpu);
  step(c, cpu, 1000, 3500);       // one 3.5 ms job
  c.begin_step(2000);
  EXPECT_EQ(c.now_us(), 4500u);   // starts when the work ended
  EXPECT_EQ(c.last_lateness_us(), 2500u);
  cpu.t += 100;
  c.end_step();
  c.begin_step(3000);
  EXPECT_EQ(c.now_us(), 4600u);   // still behind
  cpu.t += 100;
  c.end_step();
  c.begin_step(4000);
  EXPECT_EQ(c.now_us(), 4700u);
  cpu.t += 100;
  c.end_step();
  c.begin_step(5000);
  EXPECT_EQ(c.now_us(), 5000u);   // caught up
  EXPECT_EQ(c.late_steps(), 3u);
  EXPECT_EQ(c.max_lateness_us(), 2500u);
}

TEST(SitlDeadlineClock, ScaleChargesMoreFirmwareTimePerHostMicrosecond) {
  FakeCpu cpu;
  boards::sitl::DeadlineClock c(cpu, 10.0);
  step(c, cpu, 1000, 200);        // 200 us here = 2 ms on a 10x slower CPU
  c.begin_step(2000);
  EXPECT_EQ(c.now_us(), 3000u);
  EXPECT_EQ(c.last_work_us(), 2000u);
}

TEST(SitlDeadlineClock, NeverGoesBackwards) {
  FakeCpu cpu;
  boards::sitl::DeadlineClock c(cpu);
  step(c, cpu, 5000, 10);
  c.begin_step(3000);             // an older sample (a restarted simulator)
  EXPECT_EQ(c.now_us(), 5010u);   // where the last step's work ended, not 3000
}

// ---- heading-frame guidance (the forest model's labels) --------------------------------------

autonomy::NetworkValues values(float x, float y, float z, float yaw) {
  return {x, y, z, std::cos(yaw / 2), 0.0f, 0.0f, std::sin(yaw / 2)};
}

autonomy::VehicleState facing(float yaw) {
  autonomy::VehicleState s;
  s.position_ned_m = {1.0f, 2.0f, -4.0f};
  s.height_agl_m = 4.0f;   // inside the default band
  s.yaw_rad = yaw;
  s.valid = true;
  return s;
}

TEST(SitlAutonomyGuidance, HeadingFrameQuaternionYawIsATurnFromTheCaptureHeading) {
  autonomy::Guidance g;
  autonomy::GuidanceConfig c;
  c.frame = autonomy::WaypointFrame::kHeading;
  c.yaw_source = autonomy::YawSource::kQuaternion;
  ASSERT_TRUE(g.configure(c));
  const auto s = facing(static_cast<float>(kPi / 2));   // facing east
  // Label: 0.03 rad turn to the right of the heading at capture (34 deg/s, under the limit).
  ASSERT_EQ(g.submit(values(0.05f, 0.0f, 0.0f, 0.03f), 1000, s), autonomy::Reason::kNone);
  // One label period (50 ms) after the capture the turn has ramped to the label's.
  const autonomy::Setpoint sp = g.update(1000 + 50'000, s);
  EXPECT_NEAR(sp.yaw_rad, kPi / 2 + 0.03, 1e-4);
  EXPECT_NEAR(sp.velocity_ned_m_s.y(), 1.0f, 1e-4f);   // forward = east
  EXPECT_NEAR(sp.velocity_ned_m_s.x(), 0.0f, 1e-4f);
}

TEST(SitlAutonomyGuidance, HeadingFrameBearingPointsAlongTheRotatedStep) {
  autonomy::Guidance g;
  autonomy::GuidanceConfig c;
  c.frame = autonomy::WaypointFrame::kHeading;
  c.yaw_source = autonomy::YawSource::kBearing;
  ASSERT_TRUE(g.configure(c));
  const auto s = facing(static_cast<float>(kPi / 2));
  // Forward and as much to the right: bearing = heading + 45 deg (south-east), quaternion ignored.
  ASSERT_EQ(g.submit(values(0.03f, 0.03f, 0.0f, 1.0f), 1000, s), autonomy::Reason::kNone);
  const autonomy::Setpoint sp = g.update(1100, s);
  EXPECT_NEAR(sp.yaw_rad, 3 * kPi / 4, 1e-4);
  EXPECT_LT(sp.velocity_ned_m_s.x(), 0.0f);   // south
  EXPECT_GT(sp.velocity_ned_m_s.y(), 0.0f);   // east
}

}  // namespace

// SITL flights with real processes: `canopy run` starts the bus, canopy-sim and canopy-fw and
// flies a mission script at max speed; the assertions read its JSON summary (and CSV / candump
// captures). Thresholds are the ones in issue 3.
#include <gtest/gtest.h>
#include <dirent.h>
#include <signal.h>
#include <sys/wait.h>
#include <unistd.h>

#include <nlohmann/json.hpp>

#include <cmath>
#include <cstdio>
#include <cstdlib>
#include <fstream>
#include <map>
#include <sstream>
#include <string>
#include <vector>

#include "drivers/canlog/canlog.hpp"
#include "firmware/dronecan/dronecan.hpp"

namespace {

using nlohmann::json;

std::string slurp(const std::string& path) {
  std::ifstream f(path);
  std::stringstream ss;
  ss << f.rdbuf();
  return ss.str();
}

std::string tmp(const std::string& name) {
  return ::testing::TempDir() + "canopy-it-" + std::to_string(::getpid()) + "-" + name;
}

std::string mission(const std::string& name) { return std::string(CANOPY_SOURCE_DIR) + "/tests/integration/missions/" + name; }

struct Flight {
  int exit_status = -1;
  json summary;
  std::string csv;
  std::string output;
};

int run_shell(const std::string& cmd, std::string& output) {
  output.clear();
  std::FILE* p = ::popen((cmd + " 2>&1").c_str(), "r");
  if (!p) return -1;
  char buf[4096];
  while (std::fgets(buf, sizeof buf, p)) output += buf;
  const int st = ::pclose(p);
  return WIFEXITED(st) ? WEXITSTATUS(st) : 128 + WTERMSIG(st);
}

// Flies `mission_file` with `canopy run`; extra: flags after `--` for canopy-sim.
Flight fly(const std::string& tag, const std::string& mission_file, const std::string& extra = "",
           const std::string& launcher_flags = "") {
  Flight f;
  const std::string json_path = tmp(tag + ".json"), csv_path = tmp(tag + ".csv");
  std::string cmd = std::string("CANOPY_FW=") + CANOPY_FW_PATH + " " + CANOPY_LAUNCHER + " run --quiet --speed max --script " +
                    mission_file + " --json " + json_path + " --csv " + csv_path + " " + launcher_flags;
  if (!extra.empty()) cmd += " -- " + extra;
  f.exit_status = run_shell(cmd, f.output);
  f.summary = json::parse(slurp(json_path), nullptr, false);
  f.csv = slurp(csv_path);
  return f;
}

const json& step(const Flight& f, const std::string& command) {
  static const json kNone = json::object();
  for (const json& s : f.summary["mission"]["steps"])
    if (s["command"] == command) return s;
  return kNone;
}

#define ASSERT_FLOWN(f)                                                                       \
  ASSERT_FALSE((f).summary.is_discarded()) << "no summary; output:\n" << (f).output;          \
  ASSERT_EQ((f).exit_status, 0) << (f).summary.value("error", std::string()) << "\n" << (f).output; \
  ASSERT_TRUE((f).summary["ok"].get<bool>()) << (f).summary.dump(2)

TEST(SitlFlight, HoversThirtySecondsInPositionHoldFromFlow) {
  const Flight f = fly("hover", mission("hover.mission"));
  ASSERT_FLOWN(f);
  const json& takeoff = step(f, "takeoff 2");
  EXPECT_TRUE(takeoff["completed"].get<bool>()) << "did not reach 2 m";
  const json& hold = step(f, "hold 30");
  ASSERT_TRUE(hold["completed"].get<bool>());
  EXPECT_LT(hold["drift_m"].get<double>(), 0.3) << "horizontal drift in 30 s position hold";
  EXPECT_LT(hold["alt_error_m"].get<double>(), 0.1) << "altitude error in 30 s position hold";
  EXPECT_TRUE(f.summary["collisions"].empty());
}

TEST(SitlFlight, RollStepInAngleModeRisesFastWithLittleOvershoot) {
  const Flight f = fly("roll", mission("attitude.mission"));
  ASSERT_FLOWN(f);
  const json& roll = step(f, "roll 20");
  ASSERT_TRUE(roll["completed"].get<bool>());
  const double rise = roll["rise_time_s"].get<double>();
  EXPECT_GT(rise, 0.0) << "never reached 90 % of the 20 deg step";
  EXPECT_LT(rise, 0.3);
  EXPECT_LT(roll["overshoot_pct"].get<double>(), 15.0);
}

TEST(SitlFlight, NinetyDegreeYawSettlesWithinTwoSeconds) {
  const Flight f = fly("yaw", mission("attitude.mission"));
  ASSERT_FLOWN(f);
  const json& yaw = step(f, "yaw 90");
  ASSERT_TRUE(yaw["completed"].get<bool>());
  EXPECT_LT(yaw["settle_time_s"].get<double>(), 2.0) << "heading not within 5 % of the turn for good";
}

TEST(SitlFlight, LandsAndDisarmsByItself) {
  const Flight f = fly("land", mission("land.mission"));
  ASSERT_FLOWN(f);
  const json& land = step(f, "land");
  ASSERT_TRUE(land["completed"].get<bool>()) << "no touchdown + auto-disarm";
  const double t = land["disarm_time_s"].get<double>();
  EXPECT_GE(t, 0.0);
  EXPECT_LT(t, 5.0) << "auto-disarm took too long after touchdown";
  EXPECT_FALSE(f.summary["motors_running_at_end"].get<bool>());
  EXPECT_TRUE(f.summary["final_on_ground"].get<bool>());
  EXPECT_GT(f.summary["max_altitude_m"].get<double>(), 1.3);
}

TEST(SitlFlight, ImuFramesStoppedGiveFailsafeWithin100msWithoutFlip) {
  const Flight f = fly("imustop", mission("failsafe.mission"), "--fault imu-stop@14");
  ASSERT_FLOWN(f);
  ASSERT_GT(f.summary["max_altitude_m"].get<double>(), 1.5) << "was not flying when the IMU stopped";
  const double response = f.summary["faults"]["failsafe_response_ms"].get<double>();
  EXPECT_GE(response, 0.0) << "motors never went to the level-descend failsafe (equal outputs)";
  EXPECT_LE(response, 100.0);
  EXPECT_LT(f.summary["faults"]["max_tilt_after_imu_stop_deg"].get<double>(), 30.0) << "it flipped";
  for (const json& c : f.summary["collisions"]) EXPECT_NE(c["obstacle"].get<int>(), -1) << c["text"];
}

TEST(SitlFlight, StillHoversWithTenPercentOfFramesDropped) {
  const Flight f = fly("drop", mission("land.mission"), "--fault drop@0.1");
  ASSERT_FLOWN(f);
  EXPECT_GT(f.summary["frames"]["dropped_by_fault"].get<double>(), 1000.0);
  const json& hold = step(f, "hold 3");
  ASSERT_TRUE(hold["completed"].get<bool>());
  EXPECT_LT(hold["drift_m"].get<double>(), 0.5);
  EXPECT_LT(hold["alt_error_m"].get<double>(), 0.2);
  EXPECT_LT(f.summary["max_tilt_deg"].get<double>(), 15.0);
  EXPECT_TRUE(step(f, "land")["completed"].get<bool>());
}

TEST(SitlFlight, MalformedFramesAreCountedAndIgnored) {
  const Flight f = fly("malformed", mission("land.mission"), "--fault malformed@50");
  ASSERT_FLOWN(f);
  const json& inj = f.summary["frames"]["malformed_injected"];
  const uint64_t total = f.summary["frames"]["malformed_injected_total"].get<uint64_t>();
  ASSERT_GT(total, 100u);
  // Every reassembly-level fault is one rejection in the firmware's DroneCAN counters (the
  // truncated RawIMU is a decode fault, counted by the node, not by the reassembler).
  const uint64_t reassembly = total - inj.value("truncated_raw_imu", uint64_t{0});
  ASSERT_TRUE(f.summary["firmware"].contains("rx_rejected")) << f.summary["firmware"].dump(2);
  EXPECT_GE(f.summary["firmware"]["rx_rejected"].get<uint64_t>(), reassembly);
  const json& hold = step(f, "hold 3");
  EXPECT_LT(hold["drift_m"].get<double>(), 0.3) << "the flight was disturbed";
  EXPECT_TRUE(step(f, "land")["completed"].get<bool>());
}

// canopy-fw charges its host CPU time against each 1 ms step (boards/sitl DeadlineClock); on a
// loaded machine, and in sanitized builds, a step is now and then charged over 1 ms and the
// next one starts late, which changes the flight (docs/evaluation.md §1; seen here in
// sitl-asan under ctest -j2: 8 and 9 late steps, trajectories apart). At --cpu-scale 0.01, as
// canopy-evaluate flies, only a step over 100 ms of CPU is late: the same seed must then give
// the same bytes.
TEST(SitlFlight, TwoRunsWithTheSameSeedFlyTheSameTrajectory) {
  const std::string scale = "--seed 42 --fw-arg --cpu-scale=0.01";
  const Flight a = fly("det-a", mission("short.mission"), "--gust 1.0", scale);
  const Flight b = fly("det-b", mission("short.mission"), "--gust 1.0", scale);
  ASSERT_FLOWN(a);
  ASSERT_FLOWN(b);
  ASSERT_GT(a.csv.size(), 10000u);
  EXPECT_TRUE(a.csv == b.csv) << "trajectories differ; deadline late steps "
                              << a.summary["firmware"].value("deadline", json::object()).dump() << " / "
                              << b.summary["firmware"].value("deadline", json::object()).dump();
  EXPECT_EQ(a.summary["steps"], b.summary["steps"]);
}

TEST(SitlFlight, BadScriptLineIsRejectedBeforeAnythingStarts) {
  const std::string bad = tmp("bad.mission");
  std::ofstream(bad) << "arm\ntakeof 2\n";
  std::string out;
  const int st = run_shell(std::string(CANOPY_LAUNCHER) + " run --script " + bad + " --json " + tmp("bad.json"), out);
  EXPECT_EQ(st, 2);
  EXPECT_NE(out.find("line 2: 'takeof 2': unknown command 'takeof'"), std::string::npos) << out;
}

// A parameter the firmware refuses at start: the launcher stops the simulator at once (it
// would otherwise wait for the firmware's first motor frame) and names the firmware's reason.
TEST(SitlFlight, AParameterTheFirmwareRefusesIsNamedAndEndsTheRun) {
  const Flight f = fly("refused", mission("short.mission"), "", "--fw-arg --set=auto_h_min=33");
  EXPECT_EQ(f.exit_status, 1) << f.output;
  EXPECT_NE(f.output.find("canopy-fw exited early (status 2)"), std::string::npos) << f.output;
  EXPECT_NE(f.output.find("auto_h_min: 33 out of range [0.3, 10] m"), std::string::npos) << f.output;
  EXPECT_EQ(f.output.find("no ESC RawCommand"), std::string::npos) << f.output;
  ASSERT_FALSE(f.summary.is_discarded()) << f.output;
  EXPECT_FALSE(f.summary["ok"].get<bool>());
  EXPECT_TRUE(f.summary["firmware"]["died_early"].get<bool>());
}

// Every process whose command line names this bus.
std::vector<int> processes_on(const std::string& bus) {
  std::vector<int> pids;
  DIR* d = ::opendir("/proc");
  if (!d) return pids;
  while (dirent* e = ::readdir(d)) {
    const int pid = std::atoi(e->d_name);
    if (pid <= 0) continue;
    std::string cmd = slurp("/proc/" + std::string(e->d_name) + "/cmdline");
    for (char& c : cmd)
      if (c == '\0') c = ' ';
    if (cmd.find(bus) != std::string::npos) pids.push_back(pid);
  }
  ::closedir(d);
  return pids;
}

TEST(SitlFlight, StoppingTheLauncherLeavesNoProcessesBehind) {
  const pid_t pid = ::fork();
  ASSERT_GE(pid, 0);
  if (pid == 0) {
    const std::string m = mission("hover.mission"), j = tmp("stop.json");
    ::setenv("CANOPY_FW", CANOPY_FW_PATH, 1);
    ::execl(CANOPY_LAUNCHER, CANOPY_LAUNCHER, "run", "--quiet", "--speed", "realtime", "--script", m.c_str(), "--json",
            j.c_str(), static_cast<char*>(nullptr));
    ::_exit(127);
  }
  const std::string bus = "local:canopy-" + std::to_string(pid);
  bool seen = false;
  for (int i = 0; i < 100 && !seen; ++i) {   // up to 2 s for both children to start
    ::usleep(20'000);
    seen = processes_on(bus).size() >= 2;
  }
  EXPECT_TRUE(seen) << "canopy-sim and canopy-fw did not start";
  ::kill(pid, SIGTERM);
  int st = 0;
  ::waitpid(pid, &st, 0);
  EXPECT_TRUE(processes_on(bus).empty()) << "children left behind on " << bus;
}

// ---- real kernel SocketCAN inside User-Mode Linux -------------------------------------------
TEST(SitlFlightVcan, ScriptedFlightOverRealVcanInUmlDecodesCleanly) {
#ifdef CANOPY_SANITIZED
  GTEST_SKIP() << "the vcan flight in UML runs in the sitl preset (sanitized processes in UML are too slow)";
#endif
  const std::string uml = std::string(CANOPY_SOURCE_DIR) + "/scripts/uml-vcan";
  std::string out;
  if (run_shell(uml + " --check", out) != 0) GTEST_SKIP() << "User-Mode Linux unavailable: " << out;
  const std::string cap = tmp("vcan.candump"), simlog = tmp("vcan-sim.candump"), j = tmp("vcan.json");
  const std::string inner = std::string("candump -r 16777216 -L vcan0 > ") + cap + " & CD=$!; sleep 0.5; CANOPY_FW=" +
                            CANOPY_FW_PATH + " " + CANOPY_LAUNCHER + " run --quiet --bus vcan0 --speed max --script " +
                            mission("vcan.mission") + " --json " + j + " --log-candump " + simlog + " -- --lockstep-timeout 20000" +
                            "; RC=$?; sleep 0.5; kill $CD; exit $RC";
  const int st = run_shell(uml + " --mem 512M --timeout 200 -- sh -c '" + inner + "'", out);
  if (st == 77) GTEST_SKIP() << "User-Mode Linux cannot run here: " << out;
  ASSERT_EQ(st, 0) << out;
  const json s = json::parse(slurp(j), nullptr, false);
  ASSERT_FALSE(s.is_discarded()) << out;
  EXPECT_TRUE(s["ok"].get<bool>()) << s.dump(2);
  EXPECT_NE(s["bus"].get<std::string>().find("vcan0"), std::string::npos);
  const double sim_s = s["sim_time_s"].get<double>();
  ASSERT_GT(sim_s, 3.0);

  namespace dc = canopy::dronecan;
  struct Decoded {
    std::map<uint32_t, uint64_t> transfers;   // (node << 16) | type
    uint64_t frames = 0;
    uint64_t rejected = 0;
    double rate(uint8_t node, uint16_t type, double seconds) const {
      const auto it = transfers.find((uint32_t{node} << 16) | type);
      return it == transfers.end() ? 0.0 : static_cast<double>(it->second) / seconds;
    }
  };
  // Decodes a candump -L file with the project's DroneCAN decoder (CRC, toggles, tails).
  auto decode = [](const std::string& path, Decoded& d) {
    std::FILE* fp = std::fopen(path.c_str(), "r");
    ASSERT_NE(fp, nullptr) << "no capture " << path;
    canopy::canlog::Reader reader(fp);
    canopy::canlog::Record rec;
    dc::Reassembler rx;
    for (;;) {
      const auto r = reader.next(rec);
      ASSERT_TRUE(r) << path << " line " << r.error().line;
      if (!*r) break;
      ++d.frames;
      dc::Transfer t;
      if (rx.accept(rec.frame, rec.frame.timestamp_us, t) == dc::RxResult::kComplete)
        ++d.transfers[(static_cast<uint32_t>(t.source_node) << 16) | t.data_type_id];
    }
    d.rejected = rx.stats().total_rejected();
    std::fclose(fp);
  };
  Decoded kernel, sim;
  decode(cap, kernel);
  decode(simlog, sim);
  // What crossed the kernel bus, seen by candump: every type from every node, no bad frame.
  ASSERT_GT(kernel.frames, 1000u);
  EXPECT_EQ(kernel.rejected, 0u) << "bad CRC / toggle / tail in the candump capture";
  EXPECT_GT(static_cast<double>(kernel.frames), 0.5 * static_cast<double>(sim.frames))
      << "candump (starved inside UML) lost most frames";
  const std::pair<uint8_t, uint16_t> expected[] = {
      {10, dc::RawImu::kDataTypeId}, {1, dc::EscRawCommand::kDataTypeId}, {11, dc::MagneticFieldStrength2::kDataTypeId},
      {12, dc::RangeMeasurement::kDataTypeId}, {13, dc::FlowMeasurement::kDataTypeId}, {14, dc::RcInput::kDataTypeId},
      {20, dc::EscStatus::kDataTypeId}, {23, dc::EscStatus::kDataTypeId}, {10, dc::NodeStatus::kDataTypeId},
      {1, dc::NodeStatus::kDataTypeId}};
  for (const auto& [node, type] : expected)
    EXPECT_GT(kernel.rate(node, type, sim_s), 0.0) << "type " << type << " from node " << int{node} << " not captured";
  // Rates from the simulator's own log of the same bus (every frame it sent and received).
  EXPECT_EQ(sim.rejected, 0u);
  EXPECT_NEAR(sim.rate(10, dc::RawImu::kDataTypeId, sim_s), 1000.0, 20.0);
  EXPECT_NEAR(sim.rate(1, dc::EscRawCommand::kDataTypeId, sim_s), 1000.0, 20.0);
  EXPECT_NEAR(sim.rate(11, dc::MagneticFieldStrength2::kDataTypeId, sim_s), 100.0, 3.0);
  EXPECT_NEAR(sim.rate(12, dc::RangeMeasurement::kDataTypeId, sim_s), 50.0, 2.0);
  EXPECT_NEAR(sim.rate(13, dc::FlowMeasurement::kDataTypeId, sim_s), 50.0, 2.0);
  EXPECT_NEAR(sim.rate(14, dc::RcInput::kDataTypeId, sim_s), 50.0, 2.0);
  for (uint8_t esc = 20; esc < 24; ++esc) EXPECT_NEAR(sim.rate(esc, dc::EscStatus::kDataTypeId, sim_s), 50.0, 2.0);
  std::printf("vcan in UML: %.2f s simulated at %.2fx real time; candump captured %llu of %llu frames\n", sim_s,
              s["real_time_factor"].get<double>(), static_cast<unsigned long long>(kernel.frames),
              static_cast<unsigned long long>(sim.frames));
}

}  // namespace

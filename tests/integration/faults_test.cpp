// The fault campaign (issue 25 item 3, docs/reliability.md "Fault campaign"): faults x flight
// phases flown in SITL through `canopy run`, each with its defined outcome asserted. The CI
// campaign (ctest label `faults`) flies every fault in hover and the faults whose outcome can
// differ by phase in fast forward and autonomous flight.
// Faults already proven by their own tests are not flown again here (the table in the doc
// names those tests). An outcome marked `gap` is the vehicle's present behaviour for a fault
// the firmware does not detect yet: asserted so a fix shows up here, and listed in the doc.
#include <gtest/gtest.h>
#include <nlohmann/json.hpp>
#include <sys/wait.h>
#include <unistd.h>

#include <cctype>
#include <cstdio>
#include <cstring>
#include <cstdlib>
#include <fstream>
#include <ostream>
#include <sstream>
#include <string>
#include <vector>

namespace {
using json = nlohmann::json;

constexpr int kExitMissionFailed = 3;
#ifdef CANOPY_SANITIZED
constexpr bool kSanitized = true;
#else
constexpr bool kSanitized = false;
#endif
constexpr const char* kSanitizedCase = "gyro-noise@0.01";

enum class Phase { kHover, kForward, kAuto };
enum class Outcome {
  kHolds,       // mission flown, no failsafe, no contact, still flying at the end
  kFailsafe,    // a failsafe (node health not OK) within kFailsafeWithinS of the fault, no contact
  kLost,        // a collision or hard ground impact: the mission fails (exit 3)
  kCrashStop,   // lost, and crash detection stopped the motors (health CRITICAL, disarmed)
  kNoTakeoff,   // the takeoff never completes (exit 3), no contact
  kNoArm,       // arming is refused (the arm step gives up, exit 3), the motors never start
  kNetHold,     // autonomous: the network's output is refused as stale, position held, no contact
  kWarns,       // a warning failsafe (health WARNING, never worse) within kWarnWithinS, flies on, no contact
  kFailsafeLands,  // a failsafe within failsafe_within_s(), then down without contact, motors stopped
  kRidesThrough,   // the mission is flown, no contact, still flying (a firmware failsafe may come and go)
};

constexpr double kFaultHoverS = 10.0;     // inside the hover mission's 10 s hold
constexpr double kFaultForwardS = 12.0;   // inside the 6 s of full-stick forward flight
constexpr double kFaultAutoS = 10.0;      // 2.3 s into the autonomous hold
constexpr double kFailsafeWithinS = 0.6;  // the slowest detector (pilot link) is 0.5 s
constexpr int kHealthCritical = 3;
constexpr int kHealthWarning = 1;
// The battery detectors: a level held 0.5 s (firmware/battery kBelowForUs) at 10 Hz samples; the
// telemetry timeout 2 s (bat_timeout_ms) after the last sample.
constexpr double kWarnWithinS = 2.3;
constexpr double kEscCommandTimeoutS = 0.2;    // the simulated ESCs' (sitl/sensors EscModel)
constexpr double kBusOffRecoveryS = 128.0 * 11.0 / 1e6;

struct Case {
  Phase phase;
  const char* fault;   // canopy-sim --fault, the time written as T
  Outcome outcome;
  double drift_max_m;  // largest drift over the last hold step (kHolds, kFailsafe); 0: not checked
  const char* gap;     // non-empty: an undetected fault, the behaviour asserted is today's
  const char* failsafe = "";   // non-empty: the first failsafe canopy-fw names (firmware.failsafes)
  const char* raised = "";     // non-empty: a vehicle::Failsafe canopy-fw's summary must list (failsafes_raised)
};

const Case kCases[] = {
    {Phase::kHover, "mag-stop@T", Outcome::kHolds, 0.5, ""},
    {Phase::kHover, "flow-stop@T", Outcome::kFailsafeLands, 0.0, "", "flow_loss"},
    {Phase::kHover, "range-stop@T", Outcome::kFailsafeLands, 0.0, "", "range_loss"},
    {Phase::kHover, "range-stuck@T", Outcome::kFailsafeLands, 0.0, "", "range_loss"},
    {Phase::kHover, "esc-stop@T", Outcome::kHolds, 0.5, ""},
    {Phase::kHover, "drop@0.3", Outcome::kHolds, 0.5, ""},
    {Phase::kHover, "drop@0.6", Outcome::kHolds, 0.5, ""},
    {Phase::kHover, "malformed@200", Outcome::kHolds, 0.5, ""},
    {Phase::kHover, "motor-stuck@T:1:0.5", Outcome::kHolds, 1.5, ""},
    {Phase::kHover, "gyro-noise@0.01", Outcome::kHolds, 0.5, ""},
    {Phase::kHover, "gyro-noise@0.05", Outcome::kNoArm, 0.0, ""},
    {Phase::kHover, "gyro-stuck@T", Outcome::kFailsafeLands, 0.0, "", "gyro_stuck"},
    {Phase::kForward, "imu-stop@T", Outcome::kFailsafe, 0.0, ""},
    {Phase::kForward, "drop@0.3", Outcome::kHolds, 1.5, ""},
    // No rate feedback: the open-loop descent keeps the 2 m/s it had and meets the ground.
    {Phase::kForward, "gyro-stuck@T", Outcome::kCrashStop, 0.0, "", "gyro_stuck"},
    {Phase::kForward, "rc-stop@T", Outcome::kFailsafe, 0.0, ""},
    {Phase::kForward, "motor-out@T:1", Outcome::kCrashStop, 0.0, ""},
    {Phase::kForward, "motor-stuck@T:1:0.5", Outcome::kHolds, 1.5, ""},
    {Phase::kForward, "mag-stop@T", Outcome::kHolds, 1.5, ""},
    {Phase::kForward, "flow-stop@T", Outcome::kFailsafeLands, 0.0, "", "flow_loss"},
    {Phase::kForward, "range-stop@T", Outcome::kFailsafeLands, 0.0, "", "range_loss"},
    {Phase::kForward, "range-stuck@T", Outcome::kFailsafeLands, 0.0, "", "range_loss"},
    {Phase::kAuto, "imu-stop@T", Outcome::kFailsafe, 0.0, ""},
    {Phase::kAuto, "rc-stop@T", Outcome::kFailsafe, 0.0, ""},
    {Phase::kAuto, "motor-out@T:1", Outcome::kCrashStop, 0.0, ""},
    {Phase::kAuto, "esc-stop@T", Outcome::kHolds, 0.0, ""},
    {Phase::kAuto, "camera-stop@T", Outcome::kNetHold, 0.0, ""},
    {Phase::kAuto, "flow-stop@T", Outcome::kFailsafe, 0.0, "", "flow_loss"},
    {Phase::kAuto, "drop@0.1", Outcome::kHolds, 0.0, ""},
    {Phase::kAuto, "malformed@200", Outcome::kHolds, 0.0, ""},
    {Phase::kAuto, "range-stop@T", Outcome::kFailsafe, 0.0, "", "range_loss"},
    {Phase::kAuto, "range-stuck@T", Outcome::kFailsafe, 0.0, "", "range_loss"},
    {Phase::kAuto, "gyro-stuck@T", Outcome::kFailsafe, 0.0, "", "gyro_stuck"},
    // The flight pack (sitl/sensors) and the firmware's battery failsafes (firmware/battery).
    {Phase::kHover, "battery-sag@T:3.4", Outcome::kWarns, 0.5, "", "", "battery_low"},
    {Phase::kHover, "battery-sag@T:3.2", Outcome::kFailsafeLands, 0.0, "", "", "battery_critical"},
    {Phase::kHover, "battery-stop@T", Outcome::kWarns, 0.5, "", "", "battery_telemetry_loss"},
    {Phase::kForward, "battery-sag@T:3.2", Outcome::kFailsafeLands, 0.0, "", "", "battery_critical"},
    {Phase::kAuto, "battery-sag@T:3.2", Outcome::kFailsafe, 0.0, "", "", "battery_critical"},
    // Bus faults: a loss shorter than the ESCs' 200 ms command timeout rides through; a longer
    // one stops the motors and the vehicle falls.
    {Phase::kHover, "burst@T:100", Outcome::kRidesThrough, 0.5, "", "", "sensor_timeout"},
    {Phase::kHover, "burst@T:1000", Outcome::kLost, 0.0, ""},
    {Phase::kForward, "burst@T:100", Outcome::kRidesThrough, 1.5, "", "", "sensor_timeout"},
    {Phase::kHover, "busoff@T:100", Outcome::kRidesThrough, 0.5, "FC bus-off is not seen by the firmware (no transmit-error feedback on the SITL bus)"},
    {Phase::kHover, "busoff@T:1000", Outcome::kCrashStop, 0.0, "FC bus-off unseen: the ESCs time out, it falls; crash detection stops the motors"},
    {Phase::kAuto, "busoff@T:100", Outcome::kRidesThrough, 0.0, ""},
};

// A land failsafe's window: the battery detectors are slower (kWarnWithinS) than the sensor ones.
double failsafe_within_s(const Case& c) {
  return std::string(c.fault).rfind("battery-", 0) == 0 ? kWarnWithinS : kFailsafeWithinS;
}

const char* phase_name(Phase p) { return p == Phase::kHover ? "hover" : p == Phase::kForward ? "forward" : "auto"; }

void PrintTo(const Case& c, std::ostream* os) { *os << phase_name(c.phase) << " + " << c.fault; }

std::string slurp(const std::string& path) {
  std::ifstream in(path);
  std::stringstream ss;
  ss << in.rdbuf();
  return ss.str();
}

std::string tmp(const std::string& name) {
  return ::testing::TempDir() + "canopy-faults-" + std::to_string(::getpid()) + "-" + name;
}

std::string write_file(const std::string& name, const std::string& text) {
  const std::string path = tmp(name);
  std::ofstream(path) << text;
  return path;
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

std::string phase_flags(Phase p, double& fault_s) {
  switch (p) {
    case Phase::kHover:
      fault_s = kFaultHoverS;
      return "--script " + write_file("hover.mission", "mode althold\narm\ntakeoff 2\nmode poshold\nhold 10\n");
    case Phase::kForward:
      fault_s = kFaultForwardS;
      return "--script " + write_file("forward.mission",
                                      "mode althold\narm\ntakeoff 3\nmode poshold\nsticks 0 -1 0 0.5\nwait 6\n"
                                      "sticks 0 0 0 0.5\nhold 5\n");
    case Phase::kAuto:
      fault_s = kFaultAutoS;
      return std::string("--script ") + CANOPY_SOURCE_DIR + "/tests/integration/missions/auto_short.mission" +
             " --autonomous --env forest --model " + CANOPY_SOURCE_DIR + "/nn/models/f405_forward_int8.mtrl";
  }
  return "";
}

std::string with_time(std::string fault, double t) {
  const auto at = fault.find('T');
  if (at != std::string::npos) {
    char b[16];
    std::snprintf(b, sizeof b, "%g", t);
    fault.replace(at, 1, b);
  }
  return fault;
}

void fly(const Case& c) {
  // A sanitized flight takes ~30 s of CPU: the campaign flies in the sitl preset, and one case
  // (a fault injected into every gyro sample) runs the fault path under the sanitizers.
  if (kSanitized && std::string(c.fault) != kSanitizedCase)
    GTEST_SKIP() << "flown in the sitl preset (a sanitized flight takes ~30 s; here only " << kSanitizedCase << ")";
  double fault_s = 0;
  const std::string flags = phase_flags(c.phase, fault_s);
  const std::string fault = with_time(c.fault, fault_s);
  const std::string j = tmp("run.json");
  std::remove(j.c_str());
  std::string out;
  const int st = run_shell(std::string("CANOPY_FW=") + CANOPY_FW_PATH + " " + CANOPY_LAUNCHER +
                               " run --quiet --speed max " + flags + " --json " + j + " -- --fault " + fault,
                           out);
  SCOPED_TRACE(std::string(phase_name(c.phase)) + " + " + fault + (*c.gap ? std::string(" (gap: ") + c.gap + ")" : ""));
  const json s = json::parse(slurp(j), nullptr, false);
  ASSERT_FALSE(s.is_discarded()) << out;
  double failsafe_s = -1;
  int worst = 0;
  for (const json& h : s["fc"]["health_changes"]) {
    const int health = h["health"].get<int>();
    if (health != 0 && failsafe_s < 0) failsafe_s = h["time_s"].get<double>();
    worst = std::max(worst, health);
  }
  const bool contact = !s["collisions"].empty();
  double drift = 0;
  for (const json& step : s["mission"]["steps"])
    if (step["op"] == "hold") drift = step["drift_m"].get<double>();
  const std::string why = s["mission"].value("reason", std::string()) + "\n" + out;
  switch (c.outcome) {
    case Outcome::kHolds:
      EXPECT_EQ(st, 0) << why;
      EXPECT_LT(failsafe_s, 0) << "an unexpected failsafe at " << failsafe_s << " s";
      EXPECT_FALSE(contact) << s["collisions"].dump();
      EXPECT_TRUE(s["motors_running_at_end"].get<bool>()) << "it stopped flying";
      break;
    case Outcome::kFailsafe:
      EXPECT_GE(failsafe_s, fault_s) << "no failsafe after the fault";
      EXPECT_LT(failsafe_s, fault_s + kFailsafeWithinS) << "the failsafe came late or never";
      if (c.phase != Phase::kForward) {   // a descent at 2 m/s among trunks may meet one
        EXPECT_EQ(st, 0) << why;
        EXPECT_FALSE(contact) << s["collisions"].dump();
      }
      break;
    case Outcome::kLost:
      EXPECT_EQ(st, kExitMissionFailed) << why;
      EXPECT_TRUE(contact) << "expected a collision";
      break;
    case Outcome::kCrashStop:
      EXPECT_EQ(st, kExitMissionFailed) << why;
      EXPECT_TRUE(contact) << "expected a collision";
      EXPECT_EQ(worst, kHealthCritical) << "crash detection did not fire";
      EXPECT_FALSE(s["motors_running_at_end"].get<bool>()) << "motors still running after the crash";
      break;
    case Outcome::kNoArm:
      EXPECT_EQ(st, kExitMissionFailed) << why;
      EXPECT_NE(s["mission"].value("reason", std::string()).find("'arm'"), std::string::npos) << why;
      EXPECT_LT(s["max_altitude_m"].get<double>(), 0.1) << "it left the ground";
      break;
    case Outcome::kNetHold: {
      EXPECT_EQ(st, 0) << why;
      EXPECT_FALSE(contact) << s["collisions"].dump();
      const json& n = s["firmware"]["network"];
      EXPECT_EQ(n.value("hold_reason", std::string()), "output stale") << n.dump();
      EXPECT_GT(n.value("no_frame", 0), 10) << n.dump();
      break;
    }
    case Outcome::kWarns:
      EXPECT_EQ(st, 0) << why;
      EXPECT_GE(failsafe_s, fault_s) << "no warning after the fault";
      EXPECT_LT(failsafe_s, fault_s + kWarnWithinS) << "the warning came late or never";
      EXPECT_EQ(worst, kHealthWarning) << "a warning, not more";
      EXPECT_FALSE(contact) << s["collisions"].dump();
      EXPECT_TRUE(s["motors_running_at_end"].get<bool>()) << "a warning must not stop the flight";
      break;
    case Outcome::kFailsafeLands:
      EXPECT_EQ(st, 0) << why;
      EXPECT_GE(failsafe_s, fault_s) << "no failsafe after the fault";
      EXPECT_LT(failsafe_s, fault_s + failsafe_within_s(c)) << "the failsafe came late or never";
      EXPECT_FALSE(contact) << s["collisions"].dump();
      EXPECT_TRUE(s["final_on_ground"].get<bool>()) << "it did not land";
      EXPECT_FALSE(s["motors_running_at_end"].get<bool>()) << "not disarmed after landing";
      break;
    case Outcome::kRidesThrough:
      EXPECT_EQ(st, 0) << why;
      EXPECT_FALSE(contact) << s["collisions"].dump();
      EXPECT_TRUE(s["motors_running_at_end"].get<bool>()) << "it stopped flying";
      break;
    case Outcome::kNoTakeoff:
      EXPECT_EQ(st, kExitMissionFailed) << why;
      EXPECT_NE(s["mission"].value("reason", std::string()).find("takeoff"), std::string::npos) << why;
      EXPECT_FALSE(contact) << s["collisions"].dump();
      break;
  }
  if (*c.failsafe) {
    const json& fs = s["firmware"].value("failsafes", json::array());
    ASSERT_FALSE(fs.empty()) << "canopy-fw named no failsafe";
    EXPECT_EQ(fs[0].value("name", std::string()), c.failsafe) << fs.dump();
    EXPECT_GE(fs[0].value("time_s", 0.0), fault_s) << fs.dump();
  }
  if (c.drift_max_m > 0) {
    EXPECT_LT(drift, c.drift_max_m) << "drift over the last hold";
  }
  if (*c.raised) {
    // canopy-fw's own account (its --summary): the failsafe it names for this fault.
    const json fw = json::parse(slurp(s["firmware"].value("summary", std::string())), nullptr, false);
    ASSERT_FALSE(fw.is_discarded()) << "no canopy-fw summary";
    bool named = false;
    for (const json& n : fw["failsafes_raised"]) named = named || n == c.raised;
    EXPECT_TRUE(named) << "canopy-fw did not name " << c.raised << ": " << fw["failsafes_raised"].dump();
  }
  // A bus loss (burst@T:MS, busoff@T:MS): the ESCs' command timeout fires exactly when the loss
  // outlasts it.
  const std::string f = c.fault;
  if (f.rfind("burst@", 0) == 0 || f.rfind("busoff@", 0) == 0) {
    const double loss_s = std::stod(f.substr(f.find(':') + 1)) * 1e-3 + (f.rfind("busoff@", 0) == 0 ? kBusOffRecoveryS : 0.0);
    const int timeouts = s["battery"]["esc_command_timeouts"].get<int>();
    if (loss_s < kEscCommandTimeoutS) {
      EXPECT_EQ(timeouts, 0) << "a " << loss_s << " s loss must not time the ESCs out";
    } else {
      EXPECT_GE(timeouts, 1) << "a " << loss_s << " s loss must time the ESCs out";
    }
  }
}

class Campaign : public ::testing::TestWithParam<Case> {};

TEST_P(Campaign, Flies) { fly(GetParam()); }

std::string case_name(const ::testing::TestParamInfo<Case>& info) {
  std::string n = std::string(phase_name(info.param.phase)) + "_";
  for (const char* p = info.param.fault; *p && *p != '@'; ++p) n += (*p == '-') ? '_' : *p;
  for (const char* p = std::strchr(info.param.fault, '@') + 1; *p; ++p)
    if (std::isalnum(static_cast<unsigned char>(*p)) && *p != 'T') n += *p;
  return n;
}

INSTANTIATE_TEST_SUITE_P(SitlFaults, Campaign, ::testing::ValuesIn(kCases), case_name);

}  // namespace

// What `canopy run` says when things go wrong (issue 25): exit codes and the reason line for a
// mission that fails, a bad airframe, a signal; /dev/shm left as it was found on every exit
// path; a child killed at a random point; two vehicles on one bus. Real processes over the
// userspace bus at max speed (realtime where a run must last long enough to be interrupted).
#include <gtest/gtest.h>
#include <dirent.h>
#include <signal.h>
#include <fcntl.h>
#include <sys/stat.h>
#include <sys/wait.h>
#include <unistd.h>

#include <nlohmann/json.hpp>

#include <algorithm>
#include <chrono>
#include <cstdio>
#include <cstdlib>
#include <fstream>
#include <random>
#include <set>
#include <sstream>
#include <string>
#include <thread>
#include <vector>

namespace {

using nlohmann::json;

constexpr int kExitRunError = 1;
constexpr int kExitBadInput = 2;
constexpr int kExitMissionFailed = 3;
#ifdef CANOPY_SANITIZED
constexpr double kStartSlackS = 3.0;   // sanitized processes start (exec, init) several times slower
#else
constexpr double kStartSlackS = 0.0;
#endif

std::string slurp(const std::string& path) {
  std::ifstream f(path);
  std::stringstream ss;
  ss << f.rdbuf();
  return ss.str();
}

std::string tmp(const std::string& name) {
  return ::testing::TempDir() + "canopy-rel-" + std::to_string(::getpid()) + "-" + name;
}

std::string mission(const std::string& name) { return std::string(CANOPY_SOURCE_DIR) + "/tests/integration/missions/" + name; }

std::string write_file(const std::string& name, const std::string& text) {
  const std::string p = tmp(name);
  std::ofstream(p) << text;
  return p;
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

std::string last_line(const std::string& text) {
  std::string t = text;
  while (!t.empty() && t.back() == '\n') t.pop_back();
  const auto nl = t.rfind('\n');
  return nl == std::string::npos ? t : t.substr(nl + 1);
}

std::string launcher(const std::string& args) {
  return std::string("CANOPY_FW=") + CANOPY_FW_PATH + " " + CANOPY_LAUNCHER + " run --quiet " + args;
}

// /dev/shm entries whose name contains `tag` (other users of the machine are left out).
std::set<std::string> shm_with(const std::string& tag) {
  std::set<std::string> out;
  DIR* d = ::opendir("/dev/shm");
  if (!d) return out;
  while (dirent* e = ::readdir(d)) {
    const std::string n = e->d_name;
    if (n.find(tag) != std::string::npos) out.insert(n);
  }
  ::closedir(d);
  return out;
}

std::string joined(const std::set<std::string>& s) {
  std::string o;
  for (const std::string& n : s) o += n + " ";
  return o;
}

// Every process whose command line contains `text` (not this test).
std::vector<int> processes_with(const std::string& text) {
  std::vector<int> pids;
  DIR* d = ::opendir("/proc");
  if (!d) return pids;
  while (dirent* e = ::readdir(d)) {
    const int pid = std::atoi(e->d_name);
    if (pid <= 0 || pid == ::getpid()) continue;
    std::string cmd = slurp("/proc/" + std::string(e->d_name) + "/cmdline");
    for (char& c : cmd)
      if (c == '\0') c = ' ';
    if (cmd.find(text) != std::string::npos) pids.push_back(pid);
  }
  ::closedir(d);
  return pids;
}

// A launcher started in the background, its output in a file.
struct Background {
  pid_t pid = -1;
  std::string out;
  std::string json;
  int wait_status() {
    int st = 0;
    ::waitpid(pid, &st, 0);
    return WIFEXITED(st) ? WEXITSTATUS(st) : 128 + WTERMSIG(st);
  }
  // Waits up to timeout_s; -1 when still running.
  int wait_for(double timeout_s) {
    const auto end = std::chrono::steady_clock::now() + std::chrono::duration<double>(timeout_s);
    while (std::chrono::steady_clock::now() < end) {
      int st = 0;
      if (::waitpid(pid, &st, WNOHANG) == pid) return WIFEXITED(st) ? WEXITSTATUS(st) : 128 + WTERMSIG(st);
      std::this_thread::sleep_for(std::chrono::milliseconds(10));
    }
    return -1;
  }
};

Background start(const std::string& tag, const std::vector<std::string>& args) {
  Background b;
  b.out = tmp(tag + ".out");
  b.json = tmp(tag + ".json");
  b.pid = ::fork();
  if (b.pid == 0) {
    const int fd = ::open(b.out.c_str(), O_WRONLY | O_CREAT | O_TRUNC, 0644);
    ::dup2(fd, 1);
    ::dup2(fd, 2);
    ::setenv("CANOPY_FW", CANOPY_FW_PATH, 1);
    std::vector<std::string> all = {CANOPY_LAUNCHER, "run", "--quiet", "--json", b.json};
    all.insert(all.end(), args.begin(), args.end());
    std::vector<char*> argv;
    for (std::string& a : all) argv.push_back(a.data());
    argv.push_back(nullptr);
    ::execv(argv[0], argv.data());
    ::_exit(127);
  }
  return b;
}

// Waits until `n` processes name `text` on their command line (up to timeout_s).
bool wait_processes(const std::string& text, std::size_t n, double timeout_s) {
  const auto end = std::chrono::steady_clock::now() + std::chrono::duration<double>(timeout_s);
  while (std::chrono::steady_clock::now() < end) {
    if (processes_with(text).size() >= n) return true;
    std::this_thread::sleep_for(std::chrono::milliseconds(10));
  }
  return false;
}

// ---- 1. honest exit codes ----------------------------------------------------------------------

TEST(Reliability, ABrickExitsWithTheMissionFailedCodeAndSaysWhy) {
  const std::string af = write_file("brick.json", R"({"mass_kg": 2.6})");
  const std::string m = write_file("brick.mission", "mode althold\narm\ntakeoff 1\n");
  const std::string j = tmp("brick-out.json");
  std::string out;
  const int st = run_shell(launcher("--speed max --script " + m + " --json " + j + " --airframe " + af), out);
  EXPECT_EQ(st, kExitMissionFailed) << out;
  EXPECT_NE(last_line(out).find("mission failed: step 'takeoff 1' (line 3) did not complete"), std::string::npos) << out;
  EXPECT_EQ(out.find("mission flown"), std::string::npos) << out;
  const json s = json::parse(slurp(j), nullptr, false);
  ASSERT_FALSE(s.is_discarded()) << out;
  EXPECT_FALSE(s["ok"].get<bool>());
  EXPECT_FALSE(s["mission"]["ok"].get<bool>());
  EXPECT_NE(s["mission"]["reason"].get<std::string>().find("takeoff 1"), std::string::npos) << s["mission"].dump();
  EXPECT_EQ(s["exit_status"].get<int>(), kExitMissionFailed);
  EXPECT_LT(s["max_altitude_m"].get<double>(), 0.5) << "a 2.6 kg quad on the default motors left the ground";
}

TEST(Reliability, AFlownMissionSaysOkInTheSummary) {
  const std::string j = tmp("ok.json");
  std::string out;
  ASSERT_EQ(run_shell(launcher("--speed max --script " + mission("short.mission") + " --json " + j), out), 0) << out;
  const json s = json::parse(slurp(j), nullptr, false);
  ASSERT_FALSE(s.is_discarded()) << out;
  EXPECT_TRUE(s["mission"]["ok"].get<bool>()) << s["mission"].dump();
  EXPECT_EQ(s["mission"]["reason"].get<std::string>(), "every step completed");
}

// A collision is a failed mission: a climb into the default world's trunk at N 6 E 2.
TEST(Reliability, ACollisionFailsTheMission) {
  const std::string m = write_file("crash.mission", "mode althold\narm\ntakeoff 1.5\nmode poshold\nmove 6 2\nland\n");
  const std::string j = tmp("crash.json");
  std::string out;
  const int st = run_shell(launcher("--speed max --script " + m + " --json " + j), out);
  const json s = json::parse(slurp(j), nullptr, false);
  ASSERT_FALSE(s.is_discarded()) << out;
  ASSERT_FALSE(s["collisions"].empty()) << "the route missed the trunk; pick another: " << s["final_position_ned_m"];
  EXPECT_EQ(st, kExitMissionFailed) << out;
  EXPECT_FALSE(s["mission"]["ok"].get<bool>());
  EXPECT_NE(last_line(out).find("collision"), std::string::npos) << out;
}

TEST(Reliability, SigintAndSigtermAreReportedAndExitWithTheSignal) {
  for (const int sig : {SIGINT, SIGTERM}) {
    const std::string tag = "sig" + std::to_string(sig);
    Background b = start(tag, {"--speed", "realtime", "--script", mission("hover.mission")});
    ASSERT_TRUE(wait_processes(b.json, 2, 5.0)) << "canopy-sim and canopy-fw did not start";
    std::this_thread::sleep_for(std::chrono::milliseconds(300));
    ::kill(b.pid, sig);
    const int st = b.wait_for(5.0);
    const std::string out = slurp(b.out);
    EXPECT_EQ(st, 128 + sig) << out;
    EXPECT_NE(last_line(out).find(std::string("interrupted by ") + (sig == SIGINT ? "SIGINT" : "SIGTERM")), std::string::npos)
        << out;
    EXPECT_EQ(out.find("mission flown"), std::string::npos) << out;
    const json s = json::parse(slurp(b.json), nullptr, false);
    ASSERT_FALSE(s.is_discarded()) << out;
    EXPECT_FALSE(s["ok"].get<bool>());
    EXPECT_TRUE(processes_with(b.json).empty()) << "children left behind";
  }
}

// ---- 2. bounded inputs -------------------------------------------------------------------------

TEST(Reliability, ABadAirframeValueIsNamedByTheLauncherInTheSimulatorsWords) {
  const std::pair<const char*, const char*> cases[] = {
      {R"({"mass_kg": 1e9})", "'mass_kg' 1e+09: must be within 0.05..20 kg"},
      {R"({"mass_kg": 1e400})", "does not fit a double"},
      {R"({"wind": {"steady_ned_m_s": [1e300, 0, 0]}})", "'wind.steady_ned_m_s[0]' 1e+300: must be within -30..30 m/s"},
  };
  int i = 0;
  for (const auto& [text, expected] : cases) {
    const std::string af = write_file("bad" + std::to_string(i++) + ".json", text);
    std::string out;
    const int st = run_shell(launcher("--speed max --script " + mission("short.mission") + " --json " + tmp("bad.json") +
                                      " --airframe " + af),
                             out);
    EXPECT_EQ(st, kExitBadInput) << text << "\n" << out;
    EXPECT_NE(out.find(expected), std::string::npos) << out;
    EXPECT_EQ(out.find("Aborted"), std::string::npos) << out;
  }
}

// ---- 3. bus hygiene: /dev/shm as it was found, on every exit path ----------------------------

std::string unique_name(const std::string& what) { return "rel" + std::to_string(::getpid()) + what; }

TEST(Reliability, AnExplicitLocalBusAndItsCameraSlotAreRemovedOnEveryExitPath) {
  // The end of a run (with the camera; a failed mission ends the same way), a bad airframe
  // (children started, the simulator refuses), an unwritable --json (refused before anything).
  const std::string bad_af = write_file("hyg-bad.json", R"({"mass_kg": 1e9})");
  const std::string hop = write_file("hyg-hop.mission", "mode althold\narm\ntakeoff 0.5\n");
  const struct {
    const char* what;
    std::string args;
    int status;
  } cases[] = {
      {"normal", "--script " + hop + " --autonomous --env plain --camera-rate 10 --json " + tmp("h1.json"), 0},
      {"airframe", "--script " + mission("short.mission") + " --airframe " + bad_af + " --json " + tmp("h3.json"), kExitBadInput},
      {"json", "--script " + mission("short.mission") + " --json /proc/canopy-no-such-dir/x.json", kExitBadInput},
  };
  for (const auto& c : cases) {
    const std::string name = unique_name(c.what);
    ASSERT_TRUE(shm_with(name).empty());
    std::string out;
    const int st = run_shell(launcher("--speed max --bus local:" + name + " " + c.args), out);
    EXPECT_EQ(st, c.status) << c.what << "\n" << out;
    EXPECT_TRUE(shm_with(name).empty()) << c.what << ": left in /dev/shm: " << joined(shm_with(name)) << "\n" << out;
  }
}

TEST(Reliability, TheLaunchersOwnBusIsRemovedAfterASignal) {
  Background b = start("hyg-sig", {"--speed", "realtime", "--script", mission("hover.mission")});
  const std::string name = "canopy-" + std::to_string(b.pid);
  ASSERT_TRUE(wait_processes("local:" + name, 2, 5.0)) << "canopy-sim and canopy-fw did not start";
  EXPECT_FALSE(shm_with(name).empty()) << "the bus file is not where the test looks";
  ::kill(b.pid, SIGINT);
  EXPECT_EQ(b.wait_for(5.0), 128 + SIGINT) << slurp(b.out);
  EXPECT_TRUE(shm_with(name).empty()) << "left in /dev/shm: " << joined(shm_with(name));
}

// kill -9 of either child at a random point of an autonomous flight: the launcher names who
// died and how within 1 s, stops the other, exits 1, and leaves no bus or camera slot.
TEST(Reliability, AChildKilledAtARandomPointIsNamedAndNothingIsLeft) {
  std::mt19937 rng(static_cast<unsigned>(::getpid()));
  for (const char* child : {"canopy-sim", "canopy-fw"}) {
    for (int round = 0; round < 2; ++round) {
      const std::string name = unique_name(std::string("kill") + child[7] + std::to_string(round));
      Background b = start(name, {"--speed", "realtime", "--bus", "local:" + name, "--autonomous", "--env", "plain",
                                  "--script", mission("auto_short.mission")});
      ASSERT_TRUE(wait_processes("local:" + name, 2, 5.0)) << "canopy-sim and canopy-fw did not start";
      std::this_thread::sleep_for(std::chrono::milliseconds(std::uniform_int_distribution<int>(50, 1500)(rng)));
      int victim = -1;
      for (int pid : processes_with("local:" + name)) {
        if (slurp("/proc/" + std::to_string(pid) + "/cmdline").find(std::string("/") + child) != std::string::npos) victim = pid;
      }
      ASSERT_GT(victim, 0) << child << " not found";
      ::kill(victim, SIGKILL);
      const auto t0 = std::chrono::steady_clock::now();
      const int st = b.wait_for(5.0);
      const double took = std::chrono::duration<double>(std::chrono::steady_clock::now() - t0).count();
      const std::string out = slurp(b.out);
      EXPECT_EQ(st, kExitRunError) << out;
      EXPECT_LT(took, 1.0) << "the launcher took " << took << " s to notice " << child << " died";
      EXPECT_NE(last_line(out).find(std::string(child) + " was killed by SIGKILL"), std::string::npos) << out;
      EXPECT_TRUE(processes_with("local:" + name).empty()) << "the other child is still running";
      EXPECT_TRUE(shm_with(name).empty()) << "left in /dev/shm: " << joined(shm_with(name));
    }
  }
}

// A process started by hand, output to a file.
pid_t spawn_logged(const std::vector<std::string>& args, const std::string& log) {
  const pid_t pid = ::fork();
  if (pid == 0) {
    const int fd = ::open(log.c_str(), O_WRONLY | O_CREAT | O_TRUNC, 0644);
    ::dup2(fd, 1);
    ::dup2(fd, 2);
    std::vector<std::string> all = args;
    std::vector<char*> argv;
    for (std::string& a : all) argv.push_back(a.data());
    argv.push_back(nullptr);
    ::execv(argv[0], argv.data());
    ::_exit(127);
  }
  return pid;
}

int wait_pid_for(pid_t pid, double timeout_s) {
  Background b;
  b.pid = pid;
  return b.wait_for(timeout_s);
}

double since(std::chrono::steady_clock::time_point t0) {
  return std::chrono::duration<double>(std::chrono::steady_clock::now() - t0).count();
}

// Two `canopy run` on one --bus local:X: each simulator sees frames from its own node IDs
// that it did not send, each firmware frames from node 1: both runs stop within 1 s and say so.
TEST(Reliability, TwoVehiclesOnOneBusAreRefusedByNodeIdWithinASecond) {
  const std::string name = unique_name("dup");
  Background a = start("dup-a", {"--speed", "realtime", "--bus", "local:" + name, "--script", mission("hover.mission")});
  ASSERT_TRUE(wait_processes(a.json, 2, 5.0)) << "the first run did not start";
  std::this_thread::sleep_for(std::chrono::milliseconds(300));
  const auto t0 = std::chrono::steady_clock::now();
  Background b = start("dup-b", {"--speed", "realtime", "--bus", "local:" + name, "--script", mission("hover.mission")});
  const int sb = b.wait_for(5.0);
  const double took_b = since(t0);
  const int sa = a.wait_for(5.0);
  const double took_a = since(t0);
  const std::string out_a = slurp(a.out), out_b = slurp(b.out);
  EXPECT_EQ(sb, kExitRunError) << out_b;
  EXPECT_EQ(sa, kExitRunError) << out_a;
  EXPECT_NE(out_b.find("is already on the bus local:" + name), std::string::npos) << out_b;
  EXPECT_NE(out_a.find("is already on the bus local:" + name), std::string::npos) << out_a;
  // Start-up of the second run (fork, exec, first frames) included.
  EXPECT_LT(took_b, 1.5 + kStartSlackS) << out_b;
  EXPECT_LT(took_a, 1.5 + kStartSlackS) << out_a;
  EXPECT_TRUE(shm_with(name).empty()) << "left in /dev/shm: " << joined(shm_with(name));
}

// A firmware started by hand on the bus of a running flight: whichever of the two sees the
// other's node-1 frame first says so on the bus (NodeStatus CRITICAL from node 1) and stops;
// the other then sees node 1 too and stops as well (the flight cannot go on with two answers to
// each step). Both exit 1 and both name node ID 1.
TEST(Reliability, ASecondFirmwareOnTheBusIsRefusedByNodeId) {
  const std::string name = unique_name("dupfw");
  Background a = start("dupfw-a", {"--speed", "realtime", "--bus", "local:" + name, "--script", mission("hover.mission")});
  ASSERT_TRUE(wait_processes("local:" + name, 3, 5.0)) << "the run did not start";
  std::this_thread::sleep_for(std::chrono::milliseconds(300));
  const std::string log = tmp("dupfw.log");
  const pid_t fw = spawn_logged({CANOPY_FW_PATH, "--bus", "local:" + name, "--console", "none"}, log);
  const int st_fw = wait_pid_for(fw, 2.5);
  if (st_fw < 0) ::kill(fw, SIGKILL);
  const int st_a = a.wait_for(2.0);
  const std::string hand = slurp(log), run = slurp(a.out);
  EXPECT_EQ(st_fw, 1) << hand;
  EXPECT_EQ(st_a, kExitRunError) << run;
  const std::string said = "node ID 1 is already on the bus local:" + name;
  EXPECT_NE(hand.find(said), std::string::npos) << hand;
  EXPECT_NE(last_line(run).find(said), std::string::npos) << run;
  ::unlink(("/dev/shm/canopy-bus-" + name).c_str());
}

// A canopy-fw started by hand whose simulator is killed exits within 1 s of the silence.
TEST(Reliability, AnOrphanedFirmwareExitsWhenItsSimulatorFallsSilent) {
  const std::string name = unique_name("orphan");
  const std::string fw_log = tmp("orphan-fw.log"), sim_log = tmp("orphan-sim.log");
  const pid_t fw = spawn_logged({CANOPY_FW_PATH, "--bus", "local:" + name, "--console", "none"}, fw_log);
  const std::string csv = tmp("orphan.csv");
  const pid_t sim = spawn_logged({CANOPY_SIM_PATH, "--bus", "local:" + name, "--speed", "realtime", "--mission",
                                  mission("hover.mission"), "--csv", csv},
                                 sim_log);
  // Until the simulator has stepped the firmware for a while (its CSV has rows).
  auto rows = [&] {
    const std::string text = slurp(csv);
    return std::count(text.begin(), text.end(), '\n');
  };
  for (int i = 0; i < 500 && rows() < 20; ++i) std::this_thread::sleep_for(std::chrono::milliseconds(10));
  ASSERT_GE(rows(), 20) << "canopy-sim did not step: " << slurp(sim_log);
  ASSERT_EQ(wait_pid_for(fw, 0.0), -1) << "canopy-fw stopped early: " << slurp(fw_log);
  ::kill(sim, SIGKILL);
  wait_pid_for(sim, 2.0);
  const auto t0 = std::chrono::steady_clock::now();
  const int st = wait_pid_for(fw, 3.0);
  const double took = since(t0);
  if (st < 0) ::kill(fw, SIGKILL);
  EXPECT_EQ(st, 1) << slurp(fw_log);
  EXPECT_NE(slurp(fw_log).find("the simulator has been silent for 1.0 s"), std::string::npos) << slurp(fw_log);
  EXPECT_LT(took, 1.5);
  // By hand, nobody removes the bus; the test does.
  ::unlink(("/dev/shm/canopy-bus-" + name).c_str());
}

// ---- 4. motor faults -------------------------------------------------------------------------

// One motor cut in a 2 m hover: with no crash detection in the firmware yet (issue 25 item 4,
// firmware work), the quad flips and hits the ground; `canopy run` says so instead of "flown".
TEST(Reliability, AMotorCutInHoverEndsInAnImpactThatTheRunReports) {
  const std::string j = tmp("motor-out.json");
  std::string out;
  const int st = run_shell(launcher("--speed max --script " + mission("failsafe.mission") + " --json " + j +
                                    " -- --fault motor-out@14:1"),
                           out);
  const json s = json::parse(slurp(j), nullptr, false);
  ASSERT_FALSE(s.is_discarded()) << out;
  ASSERT_EQ(s["motor_faults"].size(), 1u);
  EXPECT_LT(s["motor_faults"][0]["thrust_after_n"].get<double>(), 0.01);
  EXPECT_GT(s["motor_faults"][0]["thrust_before_n"].get<double>(), 1.0) << "motor 1 was not lifting before the cut";
  EXPECT_EQ(st, kExitMissionFailed) << out;
  EXPECT_NE(last_line(out).find("mission failed: collision"), std::string::npos) << out;
  EXPECT_GT(s["max_tilt_deg"].get<double>(), 90.0) << "it did not flip: the fault did not act";
}

// RC (pilot link) lost in a 2 m hold: the firmware's pilot-link-loss failsafe (500 ms) lands and
// disarms; the failsafe was asked for by the fault, so the mission is flown.
TEST(Reliability, RcLossInHoverLandsAndDisarmsAndTheRunIsFlown) {
  const std::string j = tmp("rc-stop.json");
  std::string out;
  const int st = run_shell(launcher("--speed max --script " + mission("failsafe.mission") + " --json " + j +
                                    " -- --fault rc-stop@14"),
                           out);
  const json s = json::parse(slurp(j), nullptr, false);
  ASSERT_FALSE(s.is_discarded()) << out;
  EXPECT_EQ(st, 0) << out;
  EXPECT_TRUE(s["mission"]["ok"].get<bool>()) << s["mission"].dump();
  double failsafe_s = -1;
  for (const json& h : s["fc"]["health_changes"])
    if (h["health"].get<int>() != 0 && failsafe_s < 0) failsafe_s = h["time_s"].get<double>();
  EXPECT_GE(failsafe_s, 14.5) << "failsafe before the 500 ms pilot-link timeout";
  EXPECT_LT(failsafe_s, 14.6) << "no pilot-link-loss failsafe within 600 ms of the last RC frame";
  EXPECT_TRUE(s["final_on_ground"].get<bool>()) << "it did not land";
  EXPECT_FALSE(s["motors_running_at_end"].get<bool>()) << "it did not disarm";
  EXPECT_TRUE(s["collisions"].empty()) << s["collisions"].dump();
}

}  // namespace

// The airframe envelope default parameters must fly (issue 25): corners of 0.6..1.45 kg on the
// default motors (thrust/weight down to 1.17), arms 0.15..0.35 m, motor time constants
// 10..50 ms, calm or 5 m/s steady wind with 1 m/s gusts. Each flies airframe.mission (take off
// in position hold, hold 20 s, turn 90 deg, land, disarm) in canopy run at max speed, and the
// test asserts: the mission completes (exit 0), no contact but the landing, position held
// within 1.5 m over the 20 s, disarmed as landed, and the learnt hover thrust within 15 % of
// the truth. A markdown row per airframe (hover estimate vs truth, hold error, yaw step) goes
// to stdout: docs/reliability.md's table. Eight corners by default (a half fraction of the 16:
// wind on when an odd number of the other three are at their high end);
// CANOPY_AIRFRAMES_ALL=1 flies all 16.
#include <gtest/gtest.h>
#include <sys/wait.h>
#include <unistd.h>

#include <nlohmann/json.hpp>

#include <cmath>
#include <cstdio>
#include <cstdlib>
#include <fstream>
#include <sstream>
#include <string>
#include <vector>

namespace {

using nlohmann::json;

// The default rotor (docs/sitl.md): 4.18 N at full speed, thrust linear in the command.
constexpr double kRotorThrustMaxN = 0.109919 * 1.225 * (6396.667 / 60.0) * (6396.667 / 60.0) *
                                    0.2286 * 0.2286 * 0.2286 * 0.2286;
constexpr double kGravity = 9.80665;
constexpr double kHoldErrorMaxM = 1.5;
constexpr double kHoverRelErrorMax = 0.15;

struct Corner {
  double mass_kg, arm_m, motor_tau_s;
  bool windy;
};

std::string slurp(const std::string& path) {
  std::ifstream f(path);
  std::stringstream ss;
  ss << f.rdbuf();
  return ss.str();
}

std::string tmp(const std::string& name) {
  return ::testing::TempDir() + "canopy-af-" + std::to_string(::getpid()) + "-" + name;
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

// "key=VALUE" from canopy-fw's end-of-run vehicle line; NAN when absent.
double fw_value(const std::string& log, const std::string& key) {
  const auto line = log.rfind("canopy-fw: vehicle ");
  if (line == std::string::npos) return NAN;
  const auto k = log.find(" " + key + "=", line);
  if (k == std::string::npos) return NAN;
  return std::strtod(log.c_str() + k + key.size() + 2, nullptr);
}
std::string fw_word(const std::string& log, const std::string& key) {
  const auto line = log.rfind("canopy-fw: vehicle ");
  if (line == std::string::npos) return "";
  const auto k = log.find(" " + key + "=", line);
  if (k == std::string::npos) return "";
  const auto b = k + key.size() + 2;
  return log.substr(b, log.find_first_of(" \n", b) - b);
}

const json* step(const json& summary, const std::string& command) {
  for (const json& s : summary["mission"]["steps"])
    if (s["command"] == command) return &s;
  return nullptr;
}

std::vector<Corner> corners() {
  const bool all = std::getenv("CANOPY_AIRFRAMES_ALL") != nullptr;
  std::vector<Corner> out;
  for (int m = 0; m < 2; ++m)
    for (int a = 0; a < 2; ++a)
      for (int t = 0; t < 2; ++t)
        for (int w = 0; w < 2; ++w) {
          if (!all && w != ((m + a + t) & 1)) continue;
          out.push_back({m ? 1.45 : 0.6, a ? 0.35 : 0.15, t ? 0.05 : 0.01, w == 1});
        }
#ifdef CANOPY_SANITIZED
  // A sanitized flight takes ~30 s of CPU: the matrix flies in the sitl preset; here one corner
  // (the last: heavy, long arms, slow motors) runs the same path under the sanitizers.
  if (!all) out.erase(out.begin(), out.end() - 1);
#endif
  return out;
}

TEST(Airframes, DefaultParametersFlyTheEnvelopesCorners) {
  std::printf("| mass kg | arm m | motor tau ms | wind | hover est | hover truth | hold error m | "
              "yaw 90 settle s | yaw overshoot %% | max tilt deg |\n"
              "|---|---|---|---|---|---|---|---|---|---|\n");
  int i = 0;
  for (const Corner& c : corners()) {
    SCOPED_TRACE(::testing::Message() << "mass " << c.mass_kg << " kg, arm " << c.arm_m << " m, tau "
                                      << c.motor_tau_s << " s" << (c.windy ? ", windy" : ", calm"));
    const std::string af = tmp("af" + std::to_string(i) + ".json");
    const std::string out = tmp("af" + std::to_string(i) + ".out.json");
    ++i;
    json a = {{"mass_kg", c.mass_kg}, {"arm_m", c.arm_m}, {"motor_time_constant_s", c.motor_tau_s}};
    if (c.windy) a["wind"] = {{"steady_ned_m_s", {5.0, 0.0, 0.0}}, {"gust_std_m_s", 1.0}};
    std::ofstream(af) << a.dump();
    std::string text;
    const int rc = run_shell(std::string("CANOPY_FW=") + CANOPY_FW_PATH + " " + CANOPY_LAUNCHER +
                                 " run --quiet --speed max --script " + CANOPY_SOURCE_DIR +
                                 "/tests/integration/missions/airframe.mission --json " + out +
                                 " --airframe " + af,
                             text);
    EXPECT_EQ(rc, 0) << text;
    json s;
    try {
      s = json::parse(slurp(out));
    } catch (const std::exception& e) {
      ADD_FAILURE() << "no summary: " << e.what() << "\n" << text;
      continue;
    }
    const std::string fw = slurp(out + ".fw.log");
    const double truth = c.mass_kg * kGravity / (4.0 * kRotorThrustMaxN);
    const double est = fw_value(fw, "hover_thrust");
    const json* hold = step(s, "hold 20");
    const json* yaw = step(s, "yaw 90");
    ASSERT_NE(hold, nullptr);
    ASSERT_NE(yaw, nullptr);
    EXPECT_TRUE(s["collisions"].empty()) << s["collisions"].dump();
    EXPECT_LE((*hold)["drift_m"].get<double>(), kHoldErrorMaxM);
    EXPECT_EQ(fw_word(fw, "disarm_reason"), "landed");
    EXPECT_FALSE(s["motors_running_at_end"].get<bool>());
    EXPECT_NEAR(est, truth, kHoverRelErrorMax * truth);
    std::printf("| %.2f | %.2f | %.0f | %s | %.3f | %.3f | %.2f | %.2f | %.0f | %.0f |\n", c.mass_kg,
                c.arm_m, c.motor_tau_s * 1e3, c.windy ? "5 m/s + 1 m/s gusts" : "calm", est, truth,
                (*hold)["drift_m"].get<double>(), (*yaw)["settle_time_s"].get<double>(),
                (*yaw)["overshoot_pct"].get<double>(), s["max_tilt_deg"].get<double>());
    std::fflush(stdout);
  }
}

}  // namespace

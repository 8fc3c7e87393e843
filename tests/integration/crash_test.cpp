// Crash detection in SITL (issue 25): one motor cut at 5 m flips the vehicle; the firmware
// disarms within 0.5 s of the flip (tilt past 90 deg) and names it (crash_flip: its CRASH line,
// end-of-run disarm_reason, node health CRITICAL in the summary). Aggressive but normal flight
// (30 deg attitude steps, a 180 deg turn, full-stick forward flight and a stop), on the default
// and on a heavy airframe in wind, never trips it.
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

constexpr double kFlipTiltDeg = 90.0;          // "flipped": past horizontal
constexpr double kDisarmWithinS = 0.5;
constexpr double kMotorOutAtS = 15.0;          // motor_out.mission is at 5 m by 12.5 s
constexpr int kHealthCritical = 3;

std::string slurp(const std::string& path) {
  std::ifstream f(path);
  std::stringstream ss;
  ss << f.rdbuf();
  return ss.str();
}

std::string tmp(const std::string& name) {
  return ::testing::TempDir() + "canopy-crash-" + std::to_string(::getpid()) + "-" + name;
}

int fly(const std::string& mission, const std::string& out, const std::string& extra, std::string& text) {
  text.clear();
  const std::string cmd = std::string("CANOPY_FW=") + CANOPY_FW_PATH + " " + CANOPY_LAUNCHER +
                          " run --quiet --speed max --script " + CANOPY_SOURCE_DIR +
                          "/tests/integration/missions/" + mission + " --json " + out + " --csv " +
                          out + ".csv " + extra + " 2>&1";
  std::FILE* p = ::popen(cmd.c_str(), "r");
  if (!p) return -1;
  char buf[4096];
  while (std::fgets(buf, sizeof buf, p)) text += buf;
  const int st = ::pclose(p);
  return WIFEXITED(st) ? WEXITSTATUS(st) : 128 + WTERMSIG(st);
}

struct Row {
  double t, roll_deg, pitch_deg;
  double motors[4];
};

// track CSV rows (t_s, ..., roll_deg, pitch_deg, ..., m0..m3, ...) by column name.
std::vector<Row> read_track(const std::string& path) {
  std::ifstream f(path);
  std::string line;
  std::getline(f, line);
  std::vector<std::string> head;
  {
    std::stringstream ss(line);
    std::string c;
    while (std::getline(ss, c, ',')) head.push_back(c);
  }
  auto col = [&](const std::string& n) {
    for (std::size_t i = 0; i < head.size(); ++i)
      if (head[i] == n) return static_cast<int>(i);
    return -1;
  };
  const int it = col("t_s"), ir = col("roll_deg"), ip = col("pitch_deg"), im = col("m0");
  std::vector<Row> rows;
  if (it < 0 || ir < 0 || ip < 0 || im < 0) return rows;
  while (std::getline(f, line)) {
    std::vector<std::string> v;
    std::stringstream ss(line);
    std::string c;
    while (std::getline(ss, c, ',')) v.push_back(c);
    if (static_cast<int>(v.size()) <= im + 3) continue;
    Row r{std::atof(v[it].c_str()), std::atof(v[ir].c_str()), std::atof(v[ip].c_str()), {}};
    for (int k = 0; k < 4; ++k) r.motors[k] = std::atof(v[im + k].c_str());
    rows.push_back(r);
  }
  return rows;
}

// Tilt from roll and pitch (ZYX Euler): cos(tilt) = cos(roll) cos(pitch).
double tilt_deg(const Row& r) {
  const double d = M_PI / 180.0;
  return std::acos(std::cos(r.roll_deg * d) * std::cos(r.pitch_deg * d)) / d;
}

TEST(SitlCrash, OneMotorOutAtFiveMetresFlipsAndEndsDisarmedWithinHalfASecondNamed) {
  const std::string out = tmp("mo.json");
  std::string text;
  char fault[64];
  std::snprintf(fault, sizeof fault, "-- --fault motor-out@%g:1", kMotorOutAtS);
  (void)fly("motor_out.mission", out, fault, text);   // the mission fails: the vehicle is lost
  const std::vector<Row> rows = read_track(out + ".csv");
  ASSERT_FALSE(rows.empty()) << text;
  double flip_t = -1, off_t = -1;
  for (const Row& r : rows) {
    if (r.t < kMotorOutAtS) continue;
    if (flip_t < 0 && tilt_deg(r) > kFlipTiltDeg) flip_t = r.t;
    if (off_t < 0 && r.motors[0] == 0 && r.motors[1] == 0 && r.motors[2] == 0 && r.motors[3] == 0) off_t = r.t;
  }
  ASSERT_GT(flip_t, 0) << "the vehicle never flipped after the motor cut";
  ASSERT_GT(off_t, 0) << "the motors never stopped";
  EXPECT_LE(off_t - flip_t, kDisarmWithinS) << "flip at " << flip_t << " s, motors off at " << off_t << " s";
  for (const Row& r : rows) {
    if (r.t > off_t) {
      EXPECT_EQ(r.motors[0] + r.motors[1] + r.motors[2] + r.motors[3], 0.0) << "motors again at t=" << r.t;
      if (r.motors[0] + r.motors[1] + r.motors[2] + r.motors[3] != 0.0) break;
    }
  }
  const std::string fw = slurp(out + ".fw.log");
  EXPECT_NE(fw.find("canopy-fw: CRASH detected (crash_flip)"), std::string::npos) << fw;
  EXPECT_NE(fw.find("disarm_reason=crash_flip"), std::string::npos);
  const json s = json::parse(slurp(out));
  EXPECT_EQ(s["fc"]["health"].get<int>(), kHealthCritical);
  EXPECT_FALSE(s["motors_running_at_end"].get<bool>());
}

TEST(SitlCrash, AggressiveNormalFlightNeverTripsIt) {
  const std::string heavy = tmp("heavy.json");
  std::ofstream(heavy) << R"({"mass_kg": 1.45, "wind": {"steady_ned_m_s": [5, 0, 0], "gust_std_m_s": 1}})";
  for (const std::string& extra : {std::string(), "--airframe " + heavy}) {
    SCOPED_TRACE(extra.empty() ? "default airframe" : "1.45 kg in wind");
    const std::string out = tmp(extra.empty() ? "ag.json" : "ag-heavy.json");
    std::string text;
    EXPECT_EQ(fly("aggressive.mission", out, extra, text), 0) << text;
    const std::string fw = slurp(out + ".fw.log");
    EXPECT_EQ(fw.find("CRASH"), std::string::npos) << fw;
    EXPECT_NE(fw.find("disarm_reason=landed"), std::string::npos);
    const json s = json::parse(slurp(out));
    EXPECT_GT(s["max_tilt_deg"].get<double>(), 20.0);   // it was flown hard
  }
}

}  // namespace

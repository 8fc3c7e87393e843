// sitl/collect: the expert pilot flies collision-free, labels are the trajectory's next-pose
// differences, the dataset passes nn-train's validator, bad arguments are named.
#include "sitl/collect/collect.hpp"

#include <gtest/gtest.h>
#include <sys/wait.h>

#include <cmath>
#include <cstdio>
#include <cstdlib>
#include <filesystem>
#include <fstream>
#include <sstream>

namespace canopy::sitl::collect {
namespace {

namespace fs = std::filesystem;

std::string temp_dir(const std::string& name) {
  const fs::path p = fs::path(::testing::TempDir()) / ("collect_test_" + name);
  fs::remove_all(p);
  return p.string();
}

std::string slurp(const std::string& path) {
  std::ifstream in(path, std::ios::binary);
  std::stringstream ss;
  ss << in.rdbuf();
  return ss.str();
}

// Runs a shell command, returns its exit status and output (stdout + stderr).
int run(const std::string& cmd, std::string& out) {
  out.clear();
  std::FILE* p = popen((cmd + " 2>&1").c_str(), "r");
  if (!p) return -1;
  char buf[512];
  while (std::fgets(buf, sizeof buf, p)) out += buf;
  const int st = pclose(p);
  return WIFEXITED(st) ? WEXITSTATUS(st) : -1;
}

void fly_and_check(env::Kind kind, uint64_t seed, double seconds) {
  const env::Environment w = env::Environment::generate(kind, seed);
  PilotConfig cfg;
  ExpertPilot pilot(w, cfg, seed);
  constexpr double kDt = 0.01;
  World collisions = w.to_world();   // what sitl/world would check in the simulator
  double min_clear = 1e9, max_tilt = 0, min_agl = 1e9, max_agl = -1e9;
  const int steps = static_cast<int>(seconds / kDt);
  for (int i = 0; i < steps; ++i) {
    const Pose& s = pilot.step(kDt);
    const double c = w.clearance(s.p, 10.0) - cfg.vehicle_radius_m;
    min_clear = std::min(min_clear, c);
    ASSERT_GT(c, 0.0) << env::kind_name(kind) << " seed " << seed << " collides at t=" << s.t_s;
    ASSERT_TRUE(w.inside_fence(s.p.x(), s.p.y())) << "left the geofence at t=" << s.t_s;
    if (kind != env::Kind::kMountain) {   // sitl/world assumes flat ground near D = 0
      RigidState rs;
      rs.time_us = static_cast<uint64_t>(s.t_s * 1e6);
      rs.position_ned = s.p;
      rs.velocity_ned = s.v;
      const auto ev = collisions.check(rs);
      ASSERT_FALSE(ev.has_value()) << ev->describe();
    }
    const double agl = -s.p.z() - w.ground_height(s.p.x(), s.p.y());
    min_agl = std::min(min_agl, agl);
    max_agl = std::max(max_agl, agl);
    const Eigen::Vector3d body_down = s.q * Eigen::Vector3d::UnitZ();
    max_tilt = std::max(max_tilt, std::acos(std::clamp(body_down.z(), -1.0, 1.0)));
  }
  EXPECT_GT(min_agl, 0.4);
  if (kind == env::Kind::kForest) {
    EXPECT_LT(max_agl, w.canopy_base_agl_m()) << "stays under the canopy";
  }
  // Flying, not hovering: most of the time at cruise speed.
  EXPECT_GT(pilot.distance_m(), 0.6 * cfg.speed_m_s * seconds) << env::kind_name(kind) << " seed " << seed;
  EXPECT_LT(pilot.distance_m(), 1.2 * cfg.speed_m_s * seconds);
  EXPECT_LT(max_tilt, 15.0 * 3.14159265 / 180.0) << "smooth flight, no aggressive attitudes";
  EXPECT_GT(max_agl - min_agl, 0.5) << "altitude varies within the band";
}

TEST(ExpertPilot, ForestRoutesAreCollisionFreeUnderTheCanopy) {
  fly_and_check(env::Kind::kForest, 1, 60.0);
  fly_and_check(env::Kind::kForest, 2, 45.0);
}

TEST(ExpertPilot, MountainAndPlainRoutesAreCollisionFree) {
  fly_and_check(env::Kind::kMountain, 3, 40.0);
  fly_and_check(env::Kind::kPlain, 4, 40.0);
}

TEST(ExpertPilot, HeadingChangesDuringTheFlight) {
  const env::Environment w = env::Environment::generate(env::Kind::kForest, 5);
  ExpertPilot pilot(w, PilotConfig{}, 5);
  double lo = 1e9, hi = -1e9, unwrapped = pilot.pose().yaw, prev = pilot.pose().yaw;
  for (int i = 0; i < 4000; ++i) {
    const double y = pilot.step(0.01).yaw;
    double d = y - prev;
    if (d > 3.14159265) d -= 2 * 3.14159265;
    if (d < -3.14159265) d += 2 * 3.14159265;
    unwrapped += d;
    prev = y;
    lo = std::min(lo, unwrapped);
    hi = std::max(hi, unwrapped);
  }
  EXPECT_GT(hi - lo, 1.0) << "an exploratory pilot turns (radians of heading range in 40 s)";
}

TEST(ExpertPilot, AttitudeTiltsIntoTheAcceleration) {
  const double g = 9.80665;
  // Hover: level, heading kept.
  const Eigen::Quaterniond level = attitude_from_acceleration(Eigen::Vector3d::Zero(), 0.7);
  const Eigen::Vector3d fwd = level * Eigen::Vector3d::UnitX();
  EXPECT_NEAR(std::atan2(fwd.y(), fwd.x()), 0.7, 1e-12);
  EXPECT_NEAR((level * Eigen::Vector3d::UnitZ()).z(), 1.0, 1e-12);
  // Accelerating north at 1.5 m/s^2, facing north: nose down by atan(a/g), no roll.
  const Eigen::Quaterniond q = attitude_from_acceleration(Eigen::Vector3d(1.5, 0, 0), 0.0);
  const Eigen::Vector3d x = q * Eigen::Vector3d::UnitX(), y = q * Eigen::Vector3d::UnitY();
  EXPECT_NEAR(std::asin(x.z()), std::atan(1.5 / g), 1e-9);   // x tips towards +D: nose down
  EXPECT_NEAR(y.z(), 0.0, 1e-12);
  // Accelerating east while facing north: roll right (right wing down).
  const Eigen::Quaterniond r = attitude_from_acceleration(Eigen::Vector3d(0, 1.0, 0), 0.0);
  EXPECT_NEAR(std::asin((r * Eigen::Vector3d::UnitY()).z()), std::atan(1.0 / g), 1e-9);
  // Thrust (body -Z) balances gravity plus acceleration.
  const Eigen::Vector3d a(0.3, -0.8, 0.2);
  const Eigen::Vector3d thrust_dir = -(attitude_from_acceleration(a, 1.0) * Eigen::Vector3d::UnitZ());
  EXPECT_NEAR(thrust_dir.dot((a - Eigen::Vector3d(0, 0, g)).normalized()), 1.0, 1e-12);
}

Options small_options(const std::string& out) {
  Options o;
  o.kind = env::Kind::kForest;
  o.seed = 11;
  o.minutes = 0.1;     // 120 frames
  o.flights = 2;
  o.width = 32;
  o.height = 24;
  o.out = out;
  o.quiet = true;
  o.command_line = "test";
  return o;
}

TEST(Collect, LabelsAreTheNextPoseDifferencesAndAttitude) {
  const Options o = small_options(temp_dir("labels"));
  Summary s;
  FlightLog log;
  ASSERT_FALSE(collect(o, s, {}, &log).has_value());
  ASSERT_EQ(log.size(), 2u);
  EXPECT_EQ(s.frames, 120);
  EXPECT_EQ(s.labelled, 120 - 2) << "the last frame of each flight has no successor";
  EXPECT_GT(s.min_clearance_m, 0.0);
  EXPECT_EQ(fs::file_size(fs::path(o.out) / "frames.bgr"), static_cast<uintmax_t>(s.labelled) * 32u * 24u * 3u);

  std::ifstream in(fs::path(o.out) / "labels.csv");
  std::string line;
  std::getline(in, line);
  EXPECT_EQ(line.rfind("frame,file,x,y,z,qw,qx,qy,qz", 0), 0u);
  int row = 0;
  for (std::size_t f = 0; f < log.size(); ++f) {
    for (std::size_t k = 0; k + 1 < log[f].size(); ++k, ++row) {
      ASSERT_TRUE(std::getline(in, line)) << "row " << row;
      int frame = -1, flight = -1;
      double x, y, z, qw, qx, qy, qz;
      ASSERT_EQ(std::sscanf(line.c_str(), "%d,,%lf,%lf,%lf,%lf,%lf,%lf,%lf,%d", &frame, &x, &y, &z, &qw, &qx, &qy, &qz, &flight), 9) << line;
      EXPECT_EQ(frame, row);
      EXPECT_EQ(flight, static_cast<int>(f));
      const Eigen::Vector3d d = log[f][k + 1].p - log[f][k].p;
      EXPECT_NEAR(x, d.x(), 1e-8);
      EXPECT_NEAR(y, d.y(), 1e-8);
      EXPECT_NEAR(z, d.z(), 1e-8);
      Eigen::Quaterniond q = log[f][k + 1].q;
      if (q.w() < 0) q.coeffs() = -q.coeffs();
      EXPECT_NEAR(qw, q.w(), 1e-8);
      EXPECT_NEAR(qx, q.x(), 1e-8);
      EXPECT_NEAR(qy, q.y(), 1e-8);
      EXPECT_NEAR(qz, q.z(), 1e-8);
      EXPECT_GE(qw, 0.0);
      EXPECT_NEAR(std::sqrt(qw * qw + qx * qx + qy * qy + qz * qz), 1.0, 1e-6);
      // At 20 fps and ~1 m/s a step is a few centimetres.
      EXPECT_LT(d.norm(), 0.1);
    }
  }
  EXPECT_FALSE(std::getline(in, line)) << "no extra rows";
  EXPECT_EQ(row, s.labelled);
}

TEST(Collect, EqualOptionsGiveIdenticalDatasets) {
  Options a = small_options(temp_dir("det_a")), b = small_options(temp_dir("det_b"));
  a.minutes = b.minutes = 0.03;
  Summary sa, sb;
  ASSERT_FALSE(collect(a, sa).has_value());
  ASSERT_FALSE(collect(b, sb).has_value());
  EXPECT_EQ(slurp(a.out + "/labels.csv"), slurp(b.out + "/labels.csv"));
  EXPECT_EQ(slurp(a.out + "/frames.bgr"), slurp(b.out + "/frames.bgr"));
}

TEST(Collect, DatasetPassesNnTrainValidator) {
  std::string out;
  if (run("/usr/bin/python3 -c 'import numpy'", out) != 0) GTEST_SKIP() << "/usr/bin/python3 with numpy is missing";
  const std::string validator = std::string(CANOPY_SOURCE_DIR) + "/nn/train/dataset.py";
  if (!fs::exists(validator)) GTEST_SKIP() << "nn/train/dataset.py is missing";
  for (Layout layout : {Layout::kPacked, Layout::kPpm}) {
    Options o = small_options(temp_dir(layout == Layout::kPacked ? "valid_packed" : "valid_ppm"));
    o.minutes = 0.03;
    o.layout = layout;
    Summary s;
    ASSERT_FALSE(collect(o, s).has_value());
    const int rc = run("/usr/bin/python3 " + validator + " check " + o.out, out);
    EXPECT_EQ(rc, 0) << out;
    EXPECT_NE(out.find(std::to_string(s.labelled) + " frames 32x24"), std::string::npos) << out;
  }
}

TEST(Collect, ParseArgsAcceptsTheDocumentedFlags) {
  const ParseResult r = parse_args({"--env", "mountain", "--seed", "7", "--minutes", "2.5", "--size", "224x224",
                                    "--out", "d", "--fps", "10", "--speed", "1.5", "--flights", "3", "--layout", "ppm"});
  ASSERT_TRUE(r.options.has_value()) << r.error;
  EXPECT_EQ(r.options->kind, env::Kind::kMountain);
  EXPECT_EQ(r.options->seed, 7u);
  EXPECT_DOUBLE_EQ(r.options->minutes, 2.5);
  EXPECT_EQ(r.options->width, 224);
  EXPECT_EQ(r.options->height, 224);
  EXPECT_DOUBLE_EQ(r.options->fps, 10.0);
  EXPECT_DOUBLE_EQ(r.options->speed_m_s, 1.5);
  EXPECT_EQ(r.options->flights, 3);
  EXPECT_EQ(r.options->layout, Layout::kPpm);
  EXPECT_EQ(r.options->out, "d");
  EXPECT_TRUE(parse_args({"--help"}).help);
}

TEST(Collect, ParseArgsNamesTheBadArgument) {
  struct Case {
    std::vector<std::string> args;
    const char* needle;
  };
  const Case cases[] = {
      {{"--env", "jungle", "--out", "d"}, "--env 'jungle'"},
      {{"--minutes", "-1", "--out", "d"}, "--minutes '-1'"},
      {{"--minutes", "0", "--out", "d"}, "--minutes '0'"},
      {{"--minutes", "nan", "--out", "d"}, "--minutes 'nan'"},
      {{"--size", "64", "--out", "d"}, "--size '64'"},
      {{"--size", "0x64", "--out", "d"}, "--size '0x64'"},
      {{"--size", "64x64x3", "--out", "d"}, "--size '64x64x3'"},
      {{"--seed", "-3", "--out", "d"}, "--seed '-3'"},
      {{"--fps", "0", "--out", "d"}, "--fps '0'"},
      {{"--speed", "9", "--out", "d"}, "--speed '9'"},
      {{"--layout", "png", "--out", "d"}, "--layout 'png'"},
      {{"--flights", "0", "--out", "d"}, "--flights '0'"},
      {{"--bogus", "1", "--out", "d"}, "unknown option '--bogus'"},
      {{"--env"}, "--env needs a value"},
      {{"--env", "forest"}, "--out DIR is required"},
  };
  for (const Case& c : cases) {
    const ParseResult r = parse_args(c.args);
    EXPECT_FALSE(r.options.has_value()) << c.needle;
    EXPECT_NE(r.error.find(c.needle), std::string::npos) << "got: " << r.error;
  }
}

TEST(Collect, CommandLineExitsWithTwoOnBadArguments) {
  std::string out;
  EXPECT_EQ(run(std::string(CANOPY_COLLECT_EXE) + " --env swamp --out x", out), 2);
  EXPECT_NE(out.find("--env 'swamp'"), std::string::npos) << out;
  EXPECT_EQ(run(std::string(CANOPY_COLLECT_EXE) + " --minutes -2 --out x", out), 2);
  EXPECT_NE(out.find("--minutes"), std::string::npos) << out;
  const std::string dir = temp_dir("cli");
  EXPECT_EQ(run(std::string(CANOPY_COLLECT_EXE) + " --minutes 0.02 --size 16x16 --out " + dir, out), 0) << out;
  EXPECT_NE(out.find("labelled frames"), std::string::npos) << out;
  EXPECT_TRUE(fs::exists(fs::path(dir) / "dataset.json"));
  // An --out that is a file is an I/O error (1), named.
  EXPECT_EQ(run(std::string(CANOPY_COLLECT_EXE) + " --minutes 0.02 --size 16x16 --out " + dir + "/labels.csv", out), 1);
  EXPECT_NE(out.find("not a directory"), std::string::npos) << out;
}

}  // namespace
}  // namespace canopy::sitl::collect

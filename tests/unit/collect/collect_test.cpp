// sitl/collect: the expert pilot flies collision-free, labels are the trajectory's next-pose
// differences, the dataset passes nn-train's validator, bad arguments are named.
#include "sitl/collect/collect.hpp"

#include <gtest/gtest.h>
#include <sys/wait.h>

#include <cmath>
#include <cstdio>
#include <cstdlib>
#include <cstring>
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

// ---- DAgger: the expert's advice at poses it did not fly, and --relabel ----------------------

// A pose at `agl` m above the ground at (n, e).
Eigen::Vector3d at_height(const env::Environment& w, double n, double e, double agl) {
  return {n, e, -(w.ground_height(n, e) + agl)};
}

TEST(ExpertAdvice, CruisesAheadInTheOpenAndClimbsBackIntoTheBand) {
  const env::Environment w = env::Environment::generate(env::Kind::kPlain, 3);
  const ExpertPilot pilot(w, PilotConfig{}, 3);
  const Eigen::Vector3d spawn = w.spawn_ned();
  const double yaw = 0.3;
  ASSERT_GT(w.clearance(at_height(w, spawn.x(), spawn.y(), 2.0), 10.0), 7.0) << "test needs open space at spawn";
  const auto a = pilot.advise(at_height(w, spawn.x(), spawn.y(), 2.0), yaw, 0.05);
  EXPECT_NEAR(a.speed_m_s, 1.0, 1e-9);
  EXPECT_NEAR(std::hypot(a.step_ned.x(), a.step_ned.y()), 0.05, 1e-9);   // 1 m/s over 50 ms
  EXPECT_NEAR(std::atan2(a.step_ned.y(), a.step_ned.x()), yaw, 0.02);
  EXPECT_NEAR(a.step_ned.z(), 0.0, 1e-9) << "inside the band: height kept";
  // Below the band (the network sank): it climbs (NED z falls), at most at the climb limit.
  const auto low = pilot.advise(at_height(w, spawn.x(), spawn.y(), 0.9), yaw, 0.05);
  EXPECT_LT(low.step_ned.z(), -0.01);
  EXPECT_GE(low.step_ned.z(), -PilotConfig{}.max_climb_m_s * 0.05 - 1e-12);
  // Advising does not move the pilot itself.
  EXPECT_EQ(pilot.pose().p, ExpertPilot(w, PilotConfig{}, 3).pose().p);
}

TEST(ExpertAdvice, StopsAndTurnsInFrontOfATrunk) {
  const env::Environment w = env::Environment::generate(env::Kind::kForest, 5);
  const ExpertPilot pilot(w, PilotConfig{}, 5);
  // Face a trunk 0.6 m from its surface, at 2 m above the ground.
  int checked = 0, right = 0;
  const World obstacles = w.to_world();
  for (const Cylinder& c : obstacles.trunks()) {
    if (c.radius_m < 0.1 || checked >= 5) continue;
    const double away = c.radius_m + 0.6 + 0.34;   // trunk radius + gap + vehicle radius
    const Eigen::Vector3d p = at_height(w, c.north_m - away, c.east_m, 2.0);
    if (w.clearance(p, 10.0) - 0.34 < 0.5) continue;   // another obstacle closer than this one
    ++checked;
    const auto a = pilot.advise(p, 0.0, 0.05);   // facing north, at the trunk
    EXPECT_EQ(a.speed_m_s, 0.0) << "trunk at N " << c.north_m << " E " << c.east_m;
    EXPECT_NEAR(a.yaw_next, 35.0 * 3.14159265358979 / 180.0 * 0.05, 1e-9) << "turns clockwise on the spot";
    EXPECT_NEAR(a.step_ned.head<2>().norm(), 0.0, 1e-12);
    if (a.yaw_next > 0) ++right;
  }
  EXPECT_GE(checked, 3);
  // Always clockwise, at the full rate (35 deg/s over 50 ms).
  EXPECT_EQ(right, checked);
}

void write_file(const fs::path& p, const std::string& text) {
  std::ofstream(p, std::ios::binary) << text;
}

TEST(Relabel, LabelsOnlyTheNetworksOwnPosesWithTheAdvice) {
  const fs::path flight = temp_dir("relabel_flight");
  fs::create_directories(flight);
  write_file(flight / "flight.json", "{\n  \"env\": \"plain\",\n  \"method\": \"mtrl\",\n  \"seed\": 3\n}\n");
  const env::Environment w = env::Environment::generate(env::Kind::kPlain, 3);
  const double datum_up = -w.spawn_ned().z();   // canopy-sim's D = 0 is the spawn point's ground
  const Eigen::Vector3d sp = w.spawn_ned();
  std::ostringstream track;
  track << "t_s,n_m,e_m,d_m,roll_deg,pitch_deg,yaw_deg,mode,on_ground,intervening\n";
  track << "1.0," << sp.x() << "," << sp.y() << ",-2.0,0,0,10,poshold,0,0\n";   // take-off: not the network
  track << "2.0," << sp.x() << "," << sp.y() << ",-2.0,1,-2,10,auto,0,0\n";
  track << "2.1," << sp.x() << "," << sp.y() << ",-2.0,0,0,20,auto,0,1\n";      // the safety pilot flies
  track << "2.2," << sp.x() + 0.1 << "," << sp.y() << ",-0.8,0,0,30,auto,0,0\n";
  write_file(flight / "track.csv", track.str());
  Options o;
  o.relabel = {flight.string()};
  o.out = temp_dir("relabel_out");
  o.width = o.height = 16;
  Summary s;
  ASSERT_FALSE(collect(o, s).has_value());
  EXPECT_EQ(s.labelled, 2);
  const std::string labels = slurp(o.out + "/labels.csv");
  std::istringstream in(labels);
  std::string line;
  std::getline(in, line);
  std::vector<std::vector<double>> rows;
  while (std::getline(in, line)) {
    std::vector<double> v;
    std::stringstream ls(line);
    std::string f;
    while (std::getline(ls, f, ',')) v.push_back(f.empty() ? NAN : std::atof(f.c_str()));
    rows.push_back(v);
  }
  ASSERT_EQ(rows.size(), 2u);
  const ExpertPilot pilot(w, PilotConfig{}, 3);
  const double yaws[2] = {10, 30};
  const double ts[2] = {2.0, 2.2};
  const Eigen::Vector3d ps[2] = {{sp.x(), sp.y(), -2.0 - datum_up}, {sp.x() + 0.1, sp.y(), -0.8 - datum_up}};
  for (int i = 0; i < 2; ++i) {
    const auto a = pilot.advise(ps[i], yaws[i] * 3.14159265358979 / 180.0, 1.0 / o.fps);
    EXPECT_NEAR(rows[i][2], a.step_ned.x(), 1e-7);   // x, y, z
    EXPECT_NEAR(rows[i][3], a.step_ned.y(), 1e-7);
    EXPECT_NEAR(rows[i][4], a.step_ned.z(), 1e-7);
    EXPECT_NEAR(rows[i][10], ts[i], 1e-9);           // t
    EXPECT_NEAR(rows[i][13], ps[i].z(), 1e-5);       // down, environment frame
    EXPECT_NEAR(rows[i][14], yaws[i], 1e-3);         // yaw_deg
  }
  EXPECT_LT(rows[1][4], 0.0) << "the low pose is advised to climb";
  // The frames are the camera's at those poses.
  const camera::Camera cam(camera::CameraConfig{16, 16, 90.0, 0.0});
  std::vector<uint8_t> expect(cam.frame_bytes());
  const Eigen::Quaterniond q = Eigen::AngleAxisd(10 * 3.14159265358979 / 180, Eigen::Vector3d::UnitZ()) *
                               Eigen::AngleAxisd(-2 * 3.14159265358979 / 180, Eigen::Vector3d::UnitY()) *
                               Eigen::AngleAxisd(1 * 3.14159265358979 / 180, Eigen::Vector3d::UnitX());
  cam.render(w, ps[0], q, expect);
  const std::string frames = slurp(o.out + "/frames.bgr");
  ASSERT_EQ(frames.size(), 2 * cam.frame_bytes());
  EXPECT_EQ(0, std::memcmp(frames.data(), expect.data(), expect.size()));
  // The dataset names where it came from and passes as a dataset (manifest members).
  const std::string man = slurp(o.out + "/dataset.json");
  EXPECT_NE(man.find("\"relabelled_from\""), std::string::npos) << man;
  EXPECT_NE(man.find("\"plain:3\""), std::string::npos) << man;
}

TEST(Relabel, BadFlightFoldersAreNamed) {
  const fs::path flight = temp_dir("relabel_bad");
  fs::create_directories(flight);
  Options o;
  o.relabel = {flight.string()};
  o.out = temp_dir("relabel_bad_out");
  Summary s;
  auto err = collect(o, s);
  ASSERT_TRUE(err.has_value());
  EXPECT_NE(err->find("neither a flight folder"), std::string::npos) << *err;
  write_file(flight / "flight.json", "{\"env\": \"swamp\", \"seed\": 1}");
  err = collect(o, s);
  ASSERT_TRUE(err.has_value());
  EXPECT_NE(err->find("\"env\""), std::string::npos) << *err;
  write_file(flight / "flight.json", "{\"env\": \"forest\", \"seed\": 1}");
  write_file(flight / "track.csv", "t_s,n_m,e_m,d_m,roll_deg,pitch_deg,yaw_deg,mode\n");
  err = collect(o, s);
  ASSERT_TRUE(err.has_value());
  EXPECT_NE(err->find("no 'intervening' column"), std::string::npos) << *err;
  write_file(flight / "track.csv", "t_s,n_m,e_m,d_m,roll_deg,pitch_deg,yaw_deg,mode,intervening\n1,2,3,x,0,0,0,auto,0\n");
  err = collect(o, s);
  ASSERT_TRUE(err.has_value());
  EXPECT_NE(err->find("line 2: 'd_m' is not a number"), std::string::npos) << *err;
  write_file(flight / "track.csv", "t_s,n_m,e_m,d_m,roll_deg,pitch_deg,yaw_deg,mode,intervening\n1,2,3,4,0,0,0,poshold,0\n");
  err = collect(o, s);
  ASSERT_TRUE(err.has_value());
  EXPECT_NE(err->find("no autonomous, unassisted pose"), std::string::npos) << *err;
  // --relabel takes the worlds from the flights: --env with it is refused by name.
  const ParseResult r = parse_args({"--relabel", flight.string(), "--env", "forest", "--out", "d"});
  ASSERT_FALSE(r.options.has_value());
  EXPECT_NE(r.error.find("--env does not go with --relabel"), std::string::npos) << r.error;
}

}  // namespace
}  // namespace canopy::sitl::collect

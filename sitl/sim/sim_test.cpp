// canopy-sim against an in-process test peer on the userspace bus: lockstep, timeouts,
// determinism, flags. (The real firmware is exercised by tests/integration.)
#include <gtest/gtest.h>
#include <unistd.h>

#include <nlohmann/json.hpp>

#include <algorithm>
#include <atomic>
#include <chrono>
#include <cmath>
#include <optional>
#include <fstream>
#include <sstream>
#include <thread>

#include "drivers/socketcan/socketcan.hpp"
#include "firmware/dronecan/dronecan.hpp"
#include "sitl/camera_link/camera_link.hpp"
#include "sitl/sim/sim.hpp"

namespace canopy::sitl {
namespace {

namespace dc = dronecan;

std::string unique_bus(const char* tag) {
  return std::string("simtest-") + tag + "-" + std::to_string(::getpid());
}

std::string slurp(const std::string& path) {
  std::ifstream f(path);
  std::stringstream ss;
  ss << f.rdbuf();
  return ss.str();
}

// A stand-in firmware: one RawCommand per RawIMU (fixed command), like the lockstep contract.
class Peer {
 public:
  explicit Peer(const std::string& bus, int16_t command, int skip_every = 0) : command_(command), skip_(skip_every) {
    auto b = socketcan::open_bus("local:" + bus);
    EXPECT_TRUE(b) << (b ? "" : b.error().what());
    if (b) bus_ = *b;
    thread_ = std::thread([this] { loop(); });
  }
  ~Peer() {
    stop_ = true;
    thread_.join();
  }
  uint64_t imus() const { return imus_; }

 private:
  void loop() {
    if (!bus_) return;
    dc::Reassembler rx;
    dc::TransferIdCounter tid;
    hal::CanFrame f;
    while (!stop_) {
      if (!bus_->wait_readable(10'000)) continue;
      while (bus_->receive(f) == hal::CanStatus::kOk) {
        dc::Transfer t;
        if (rx.accept(f, f.timestamp_us, t) != dc::RxResult::kComplete) continue;
        if (t.data_type_id != dc::RawImu::kDataTypeId || t.source_node != 10) continue;
        ++imus_;
        if (skip_ > 0 && imus_ % static_cast<uint64_t>(skip_) == 0) continue;
        dc::EscRawCommand c;
        c.count = 4;
        c.cmd = {command_, command_, command_, command_};
        std::array<hal::CanFrame, 4> out{};
        const auto n = dc::encode_message(c, dc::kPriorityHigh, 1, tid.next(), dc::Wire::kFd, 0, out);
        for (std::size_t i = 0; n && i < *n; ++i) bus_->send(out[i]);
      }
    }
  }
  socketcan::BusHandle bus_;
  int16_t command_;
  int skip_;
  std::atomic<bool> stop_{false};
  std::atomic<uint64_t> imus_{0};
  std::thread thread_;
};

SimOptions base(const std::string& bus, const std::string& tag) {
  SimOptions o;
  o.bus = "local:" + bus;
  o.pacing = Pacing::kMax;
  o.duration_s = 2.0;
  o.quiet = true;
  o.start_timeout_s = 5.0;
  o.json_file = ::testing::TempDir() + tag + ".json";
  o.csv_file = ::testing::TempDir() + tag + ".csv";
  return o;
}

TEST(Sim, LockstepRunsOneCommandPerImuAndLiftsOffAtFullCommand) {
  const std::string bus = unique_bus("lift");
  socketcan::unlink_local_bus(bus);
  SimOptions o = base(bus, "lift");
  {
    auto keep = socketcan::open_bus(o.bus);   // create the ring before the peer joins
    Peer peer(bus, 8191);
    EXPECT_EQ(run_simulator(o), 0);
  }
  const auto j = nlohmann::json::parse(slurp(o.json_file));
  EXPECT_TRUE(j["ok"].get<bool>());
  EXPECT_EQ(j["steps"].get<int>(), 2000);
  EXPECT_GE(j["lockstep"]["commands"].get<int>(), 1999);
  EXPECT_GT(j["max_altitude_m"].get<double>(), 1.0);
  EXPECT_LT(j["bus_load"]["total_pct"].get<double>(), 60.0);
  socketcan::unlink_local_bus(bus);
}

TEST(Sim, MissingCommandIsAReportedTimeoutNotAHang) {
  const std::string bus = unique_bus("timeout");
  socketcan::unlink_local_bus(bus);
  SimOptions o = base(bus, "timeout");
  o.lockstep_timeout_ms = 100;
  {
    auto keep = socketcan::open_bus(o.bus);
    Peer peer(bus, 4000, 500);   // answers 499 of every 500 RawIMU
    EXPECT_EQ(run_simulator(o), 1);
  }
  const auto j = nlohmann::json::parse(slurp(o.json_file));
  EXPECT_FALSE(j["ok"].get<bool>());
  EXPECT_NE(j["error"].get<std::string>().find("lockstep timeout"), std::string::npos);
  EXPECT_NEAR(j["sim_time_s"].get<double>(), 0.499, 0.002);
  socketcan::unlink_local_bus(bus);
}

TEST(Sim, NoFirmwareAtAllIsReportedAfterTheStartTimeout) {
  const std::string bus = unique_bus("nofw");
  socketcan::unlink_local_bus(bus);
  SimOptions o = base(bus, "nofw");
  o.start_timeout_s = 0.3;
  EXPECT_EQ(run_simulator(o), 1);
  const auto j = nlohmann::json::parse(slurp(o.json_file));
  EXPECT_NE(j["error"].get<std::string>().find("is canopy-fw running"), std::string::npos);
  socketcan::unlink_local_bus(bus);
}

TEST(Sim, SameSeedGivesBitIdenticalTrajectory) {
  std::string csv[3];
  for (int run = 0; run < 3; ++run) {
    const std::string bus = unique_bus("det");
    socketcan::unlink_local_bus(bus);
    SimOptions o = base(bus, "det" + std::to_string(run));
    o.gust = 1.0;
    o.seed = run < 2 ? 5 : 6;
    {
      auto keep = socketcan::open_bus(o.bus);
      Peer peer(bus, 5200);
      ASSERT_EQ(run_simulator(o), 0);
    }
    csv[run] = slurp(o.csv_file);
    socketcan::unlink_local_bus(bus);
  }
  EXPECT_GT(csv[0].size(), 1000u);
  EXPECT_EQ(csv[0], csv[1]);
  EXPECT_NE(csv[0], csv[2]);
}

TEST(Sim, CandumpLogReplaysInLockstep) {
  const std::string bus = unique_bus("replay");
  socketcan::unlink_local_bus(bus);
  SimOptions o = base(bus, "record");
  o.duration_s = 0.5;
  o.candump_file = ::testing::TempDir() + "record.candump";
  {
    auto keep = socketcan::open_bus(o.bus);
    Peer peer(bus, 5000);
    ASSERT_EQ(run_simulator(o), 0);
  }
  const std::string log = slurp(o.candump_file);
  EXPECT_NE(log.find(" 0803EB0A##"), std::string::npos) << "RawIMU from node 10 as an FD frame";
  SimOptions r = base(bus, "replay");
  r.duration_s = 0;
  r.replay_file = o.candump_file;
  {
    auto keep = socketcan::open_bus(r.bus);
    Peer peer(bus, 5000);
    ASSERT_EQ(run_simulator(r), 0);
  }
  const auto j = nlohmann::json::parse(slurp(r.json_file));
  EXPECT_TRUE(j["ok"].get<bool>());
  EXPECT_EQ(j["lockstep"]["commands"].get<int>(), 500) << "one answer per replayed RawIMU";
  std::ofstream(::testing::TempDir() + "bad.candump") << "(0.000001) vcan0 123#zz\n";
  SimOptions b = base(bus, "badreplay");
  b.replay_file = ::testing::TempDir() + "bad.candump";
  EXPECT_EQ(run_simulator(b), 2);
  const auto jb = nlohmann::json::parse(slurp(b.json_file));
  EXPECT_NE(jb["error"].get<std::string>().find("line 1"), std::string::npos) << jb.dump();
  socketcan::unlink_local_bus(bus);
}

TEST(SimMotorFault, OutAndStuckReplaceTheCommandFromTheirTimeOn) {
  const std::vector<MotorFault> faults = {{1.0, 2, 0.0, false}, {2.0, 4, 0.7, true}, {3.0, 4, 0.2, true}};
  const std::array<double, kRotorCount> cmd = {0.5, 0.5, 0.5, 0.5};
  EXPECT_EQ(apply_motor_faults(faults, 0.999, cmd), cmd);
  EXPECT_EQ(apply_motor_faults(faults, 1.0, cmd), (std::array<double, kRotorCount>{0.5, 0.0, 0.5, 0.5}));
  EXPECT_EQ(apply_motor_faults(faults, 2.5, cmd), (std::array<double, kRotorCount>{0.5, 0.0, 0.5, 0.7}));
  EXPECT_EQ(apply_motor_faults(faults, 3.0, cmd), (std::array<double, kRotorCount>{0.5, 0.0, 0.5, 0.2})) << "the later fault wins";
}

// The airframe's rotor thrust follows the injected level: motor 1 cut, motor 3 stuck at 90 %,
// the other two at the stand-in firmware's constant ~49 % command.
TEST(SimMotorFault, TheRotorThrustChangesAsInjected) {
  const std::string bus = unique_bus("motor");
  socketcan::unlink_local_bus(bus);
  SimOptions o = base(bus, "motor");
  o.duration_s = 1.5;
  o.faults.motors = {{0.6, 1, 0.0, false}, {0.6, 3, 0.9, true}};
  {
    auto keep = socketcan::open_bus(o.bus);
    Peer peer(bus, 4000);
    ASSERT_EQ(run_simulator(o), 0);
  }
  const auto j = nlohmann::json::parse(slurp(o.json_file));
  ASSERT_EQ(j["motor_faults"].size(), 2u) << j.dump(2);
  const auto& out = j["motor_faults"][0];
  const auto& stuck = j["motor_faults"][1];
  const double tmax = out["thrust_max_n"].get<double>();
  const double commanded = 4000.0 / 8191.0 * tmax;
  EXPECT_NEAR(out["thrust_before_n"].get<double>(), commanded, 0.05 * tmax) << "before the fault: the command";
  EXPECT_LT(out["thrust_after_n"].get<double>(), 0.01 * tmax) << "motor-out: no thrust 0.5 s later";
  EXPECT_NEAR(stuck["thrust_before_n"].get<double>(), commanded, 0.05 * tmax);
  EXPECT_NEAR(stuck["thrust_after_n"].get<double>(), 0.9 * tmax, 0.02 * tmax) << "motor-stuck at 0.9";
  EXPECT_EQ(out["motor"].get<int>(), 1);
  EXPECT_EQ(stuck["kind"].get<std::string>(), "motor-stuck");
  socketcan::unlink_local_bus(bus);
}

TEST(SimOptions, MotorFaultsParseAndBadOnesAreNamed) {
  const char* good[] = {"x", "--bus", "local:a", "--fault", "motor-out@5:1", "--fault", "motor-stuck@7.5:4:0.5",
                        "--fault", "rc-stop@3"};
  const SimParse p = parse_sim_options(9, good);
  ASSERT_TRUE(p.ok) << p.error;
  EXPECT_DOUBLE_EQ(p.options.faults.rc_stop_s, 3.0);
  ASSERT_EQ(p.options.faults.motors.size(), 2u);
  EXPECT_DOUBLE_EQ(p.options.faults.motors[0].time_s, 5.0);
  EXPECT_EQ(p.options.faults.motors[0].motor, 1);
  EXPECT_FALSE(p.options.faults.motors[0].stuck);
  EXPECT_EQ(p.options.faults.motors[1].motor, 4);
  EXPECT_DOUBLE_EQ(p.options.faults.motors[1].level, 0.5);
  EXPECT_TRUE(p.options.faults.motors[1].stuck);
  for (const char* bad : {"motor-out@5", "motor-out@5:0", "motor-out@5:5", "motor-out@5:1.5", "motor-out@-1:1",
                          "motor-out@5:1:0.5", "motor-stuck@5:1", "motor-stuck@5:1:1.5", "motor-stuck@1e400:1:0.5",
                          "motor-stuck@5:2:nan"}) {
    const char* argv[] = {"x", "--bus", "local:a", "--fault", bad};
    const SimParse q = parse_sim_options(5, argv);
    EXPECT_FALSE(q.ok) << bad;
    EXPECT_NE(q.error.find(std::string("--fault '") + bad + "': expected motor-"), std::string::npos) << q.error;
  }
}

TEST(SimOptions, SensorFaultsParseAndBadOnesAreNamed) {
  const char* good[] = {"x", "--bus", "local:a", "--fault", "mag-stop@1", "--fault", "flow-stop@2", "--fault",
                        "range-stop@3", "--fault", "esc-stop@4", "--fault", "camera-stop@5", "--fault",
                        "gyro-stuck@6", "--fault", "gyro-noise@0.2", "--fault", "range-stuck@7"};
  const SimParse p = parse_sim_options(19, good);
  ASSERT_TRUE(p.ok) << p.error;
  const FaultPlan& f = p.options.faults;
  EXPECT_DOUBLE_EQ(f.mag_stop_s, 1.0);
  EXPECT_DOUBLE_EQ(f.flow_stop_s, 2.0);
  EXPECT_DOUBLE_EQ(f.range_stop_s, 3.0);
  EXPECT_DOUBLE_EQ(f.esc_stop_s, 4.0);
  EXPECT_DOUBLE_EQ(f.camera_stop_s, 5.0);
  EXPECT_DOUBLE_EQ(f.gyro_stuck_s, 6.0);
  EXPECT_DOUBLE_EQ(f.gyro_noise_rad_s, 0.2);
  EXPECT_DOUBLE_EQ(f.range_stuck_s, 7.0);
  EXPECT_FALSE(f.sensor_stopped_by(0.5));
  EXPECT_TRUE(f.sensor_stopped_by(1.0)) << "mag-stop@1 asks for a failsafe from 1 s on";
  for (const char* bad : {"mag-stop@-1", "flow-stop@1e300", "range-stop@x", "esc-stop@", "camera-stop@nan",
                          "gyro-stuck@-0.1", "gyro-noise@11", "gyro-noise@-1", "range-stuck@-1"}) {
    const char* argv[] = {"x", "--bus", "local:a", "--fault", bad};
    const SimParse q = parse_sim_options(5, argv);
    EXPECT_FALSE(q.ok) << bad;
    EXPECT_NE(q.error.find(std::string("--fault '") + bad + "'"), std::string::npos) << q.error;
  }
}

TEST(SimOptions, BatteryAndBusFaultsParseAndBadOnesAreNamed) {
  const char* good[] = {"x", "--bus", "local:a", "--fault", "battery-sag@10:3.2", "--fault", "battery-stop@12",
                        "--fault", "burst@5:100", "--fault", "busoff@6:1000"};
  const SimParse p = parse_sim_options(11, good);
  ASSERT_TRUE(p.ok) << p.error;
  const FaultPlan& f = p.options.faults;
  EXPECT_DOUBLE_EQ(f.battery_sag_s, 10.0);
  EXPECT_DOUBLE_EQ(f.battery_sag_v_per_cell, 3.2);
  EXPECT_DOUBLE_EQ(f.battery_stop_s, 12.0);
  EXPECT_DOUBLE_EQ(f.burst_s, 5.0);
  EXPECT_DOUBLE_EQ(f.burst_ms, 100.0);
  EXPECT_DOUBLE_EQ(f.busoff_s, 6.0);
  EXPECT_DOUBLE_EQ(f.busoff_ms, 1000.0);
  EXPECT_FALSE(f.in_burst(4.999));
  EXPECT_TRUE(f.in_burst(5.0));
  EXPECT_TRUE(f.in_burst(5.099));
  EXPECT_FALSE(f.in_burst(5.1));
  EXPECT_TRUE(f.in_busoff(7.0 + 0.001)) << "bus-off lasts MS plus the 1.408 ms recovery";
  EXPECT_FALSE(f.in_busoff(7.0 + 0.0015));
  EXPECT_FALSE(f.sensor_stopped_by(4.9));
  EXPECT_TRUE(f.sensor_stopped_by(5.0)) << "a burst asks for a failsafe from its start";
  for (const char* bad : {"battery-sag@10", "battery-sag@10:6", "battery-sag@10:-1", "battery-sag@-1:3",
                          "battery-sag@10:nan", "battery-stop@-2", "burst@5", "burst@5:0", "burst@5:70000",
                          "busoff@1e400:10", "busoff@5:x"}) {
    const char* argv[] = {"x", "--bus", "local:a", "--fault", bad};
    const SimParse q = parse_sim_options(5, argv);
    EXPECT_FALSE(q.ok) << bad;
    EXPECT_NE(q.error.find(std::string("--fault '") + bad + "'"), std::string::npos) << q.error;
  }
}

TEST(SimOptions, BadFlagsAreNamed) {
  const std::pair<std::vector<const char*>, const char*> cases[] = {
      {{"x", "--bus", "local:a", "--speed", "fast"}, "--speed 'fast'"},
      {{"x", "--speed", "max"}, "--bus is required"},
      {{"x", "--bus", "local:a", "--fault", "imu-stop"}, "--fault 'imu-stop'"},
      {{"x", "--bus", "local:a", "--fault", "drop@1.5"}, "out of range"},
      {{"x", "--bus", "local:a", "--wind", "3"}, "--wind '3'"},
      {{"x", "--bus", "local:a", "--bogus"}, "unknown flag '--bogus'"},
      {{"x", "--bus"}, "--bus needs a value"},
      {{"x", "--bus", "local:a", "--wind", "1e300,0"}, "--wind '1e300,0'"},
      {{"x", "--bus", "local:a", "--wind", "1e400,0"}, "--wind '1e400,0'"},
      {{"x", "--bus", "local:a", "--gust", "1e400"}, "--gust '1e400'"},
      {{"x", "--bus", "local:a", "--fault", "imu-stop@1e300"}, "out of range"},
      {{"x", "--bus", "local:a", "--speed", "1e400"}, "--speed '1e400'"},
  };
  for (const auto& [argv, want] : cases) {
    const SimParse p = parse_sim_options(static_cast<int>(argv.size()), argv.data());
    EXPECT_FALSE(p.ok);
    EXPECT_NE(p.error.find(want), std::string::npos) << p.error;
  }
  const char* good[] = {"x", "--bus", "local:a", "--speed", "50", "--seed", "9", "--fault", "drop@0.1"};
  const SimParse p = parse_sim_options(9, good);
  ASSERT_TRUE(p.ok) << p.error;
  EXPECT_EQ(p.options.pacing, Pacing::kFactor);
  EXPECT_DOUBLE_EQ(p.options.speed, 50.0);
  EXPECT_EQ(p.options.seed, 9u);
  EXPECT_DOUBLE_EQ(p.options.faults.drop_probability, 0.1);
}

TEST(SimEnv, PlainEnvironmentLoadsAndSpawnsClearOfObstacles) {
  const char* argv[] = {"x", "--bus", "local:a", "--env", "plain", "--env-seed", "7"};
  const SimParse p = parse_sim_options(7, argv);
  ASSERT_TRUE(p.ok) << p.error;
  EXPECT_EQ(p.options.env, "plain");
  EXPECT_EQ(p.options.env_seed, 7u);
  const SimWorld w = make_sim_world(p.options);
  ASSERT_NE(w.environment, nullptr);
  EXPECT_EQ(w.environment->kind(), env::Kind::kPlain);
  EXPECT_EQ(w.environment->seed(), 7u);
  // The world's cylinders are the environment's ground-standing obstacles.
  EXPECT_EQ(w.world.trunks().size(), w.environment->collision_cylinders().size());
  EXPECT_FALSE(w.world.trunks().empty());
  // Spawn: on the physics ground, above the environment's spawn point, clear of every obstacle.
  EXPECT_DOUBLE_EQ(w.spawn_ned.z(), 0.0);
  const Eigen::Vector3d spawn_env = w.to_env(w.spawn_ned);
  EXPECT_NEAR((spawn_env - w.environment->spawn_ned()).norm(), 0.0, 1e-9);
  EXPECT_GT(w.world.clearance(w.spawn_ned), 0.0);
  EXPECT_GT(w.environment->clearance(spawn_env + Eigen::Vector3d(0, 0, -0.2)), World::kVehicleRadiusM);
  // Resting at the spawn point is no collision; the downward sensors see the local ground.
  RigidState s;
  s.position_ned = w.spawn_ned + Eigen::Vector3d(0, 0, -0.06);
  s.on_ground = true;
  World world = w.world;
  EXPECT_FALSE(world.check(s).has_value());
  s.position_ned = {10.0, -7.0, -3.0};
  const double expected_agl =
      3.0 + w.datum_up_m - w.environment->ground_height(10.0, -7.0);
  EXPECT_NEAR(-w.sensor_state(s).position_ned.z(), expected_agl, 1e-9);
}

TEST(SimEnv, DefaultWorldIsUnchangedWithoutEnv) {
  const char* argv[] = {"x", "--bus", "local:a"};
  const SimParse p = parse_sim_options(3, argv);
  ASSERT_TRUE(p.ok) << p.error;
  const SimWorld w = make_sim_world(p.options);
  EXPECT_EQ(w.environment, nullptr);
  EXPECT_EQ(w.world.trunks().size(), World::default_forest().trunks().size());
  RigidState s;
  s.position_ned = {1.0, 2.0, -3.0};
  EXPECT_EQ(w.sensor_state(s).position_ned, s.position_ned);
}

TEST(SimEnv, BadEnvFlagsAreNamed) {
  const std::pair<std::vector<const char*>, const char*> cases[] = {
      {{"x", "--bus", "local:a", "--env", "jungle"}, "--env 'jungle'"},
      {{"x", "--bus", "local:a", "--env"}, "--env needs a value"},
      {{"x", "--bus", "local:a", "--env", "plain", "--env-seed", "-3"}, "--env-seed '-3'"},
      {{"x", "--bus", "local:a", "--env", "plain", "--env-seed", "x1"}, "--env-seed 'x1'"},
      {{"x", "--bus", "local:a", "--env-seed", "4"}, "--env-seed needs --env"},
      {{"x", "--bus", "local:a", "--env", "forest", "--no-obstacles"}, "exclude each other"},
      {{"x", "--bus", "local:a", "--env", "plain@2"}, "plain has no trunks to scale"},
      {{"x", "--bus", "local:a", "--env", "forest@9"}, "density scale '9'"},
      {{"x", "--bus", "local:a", "--env", "forest@"}, "density scale ''"},
      {{"x", "--bus", "local:a", "--env", "forest@0.5x"}, "density scale '0.5x'"},
  };
  for (const auto& [argv, want] : cases) {
    const SimParse p = parse_sim_options(static_cast<int>(argv.size()), argv.data());
    EXPECT_FALSE(p.ok);
    EXPECT_NE(p.error.find(want), std::string::npos) << p.error;
  }
}

// The difficulty sweep's worlds: forest@D has D times the training forest's trunks (the same
// seed, the same gap between them while they fit).
TEST(SimEnv, ForestDensityScalesTheTrunks) {
  const char* argv[] = {"x", "--bus", "local:a", "--env", "forest@0.5"};
  ASSERT_TRUE(parse_sim_options(5, argv).ok);
  const int half = env::Environment::generate(*env::parse_spec("forest@0.5"), 1).census().trunks;
  const int one = env::Environment::generate(*env::parse_spec("forest"), 1).census().trunks;
  const int two = env::Environment::generate(*env::parse_spec("forest@2"), 1).census().trunks;
  EXPECT_EQ(one, env::Environment::generate(env::Kind::kForest, 1).census().trunks) << "forest is forest@1";
  EXPECT_NEAR(static_cast<double>(half) / one, 0.5, 0.05);
  EXPECT_NEAR(static_cast<double>(two) / one, 2.0, 0.1);
  std::printf("forest trunks at 0.5x / 1x / 2x: %d / %d / %d\n", half, one, two);
}

TEST(SimEnv, BadEnvNameIsRejectedByRunWithExitTwo) {
  SimOptions o;
  o.bus = "local:" + unique_bus("badenv");
  o.env = "jungle";   // bypasses the parser: run_simulator still refuses it
  o.quiet = true;
  EXPECT_EQ(run_simulator(o), 2);
}

TEST(SimCamera, FramesReachTheSharedMemorySlotAtTheSimulatedRate) {
  const std::string bus = unique_bus("cam");
  socketcan::unlink_local_bus(bus);
  SimOptions o = base(bus, "cam");
  o.pacing = Pacing::kRealtime;   // slow enough for the reader thread to see frames while it runs
  o.duration_s = 0.5;
  o.env = "plain";
  o.camera_width = 16;
  o.camera_height = 12;
  o.camera_hz = 20.0;
  o.camera_name = "simtest-cam-" + std::to_string(::getpid());
  std::atomic<bool> done{false};
  std::atomic<int> seen{0}, bad{0};
  std::thread reader([&] {
    camera_link::FrameReader r;
    hal::CameraFrame f;
    for (int i = 0; i < 200000 && !done; ++i) {
      if (r.last_sequence() == 0 && r.open(o.camera_name.c_str()) != camera_link::LinkError::kNone) {
        std::this_thread::sleep_for(std::chrono::microseconds(200));
        continue;
      }
      if (r.grab(f) != hal::ReadStatus::kNew) {
        std::this_thread::sleep_for(std::chrono::microseconds(200));
        continue;
      }
      ++seen;
      if (f.width != 16 || f.height != 12 || f.timestamp_us % 50'000 != 0) ++bad;
      // Sky above, ground below: the top and bottom rows differ.
      if (std::equal(f.bgr, f.bgr + 16 * 3, f.bgr + 11 * 16 * 3)) ++bad;
    }
  });
  {
    auto keep = socketcan::open_bus(o.bus);
    Peer peer(bus, 0);
    EXPECT_EQ(run_simulator(o), 0);
  }
  done = true;
  reader.join();
  const auto j = nlohmann::json::parse(slurp(o.json_file));
  // Captures every 50 ms from 0.05 s to 0.5 s; each is published 20 ms (the latency) later, so
  // the one captured at 0.5 s is still in flight when the flight ends.
  EXPECT_DOUBLE_EQ(j["camera"]["latency_ms"].get<double>(), 20.0);
  EXPECT_EQ(j["camera"]["frames"].get<int>(), 9);
  EXPECT_EQ(j["camera"]["write_errors"].get<int>(), 0);
  EXPECT_GT(seen.load(), 0);
  EXPECT_EQ(bad.load(), 0);
  camera_link::FrameReader after;
  EXPECT_EQ(after.open(o.camera_name.c_str()), camera_link::LinkError::kOpen);   // slot removed at exit
  socketcan::unlink_local_bus(bus);
}

TEST(SimCamera, BadCameraFlagsAreNamed) {
  const std::pair<std::vector<const char*>, const char*> cases[] = {
      {{"x", "--bus", "local:a", "--env", "plain", "--camera", "64x64"}, "--camera '64x64'"},
      {{"x", "--bus", "local:a", "--env", "plain", "--camera", "64@30"}, "--camera '64@30'"},
      {{"x", "--bus", "local:a", "--env", "plain", "--camera", "0x64@30"}, "--camera '0x64@30'"},
      {{"x", "--bus", "local:a", "--env", "plain", "--camera", "64x64@0"}, "rate HZ"},
      {{"x", "--bus", "local:a", "--camera", "64x64@30"}, "--camera needs --env"},
      {{"x", "--bus", "local:a", "--env", "plain", "--camera", "8x8@5", "--camera-name", "a/b"}, "--camera-name 'a/b'"},
      {{"x", "--bus", "local:a", "--camera-name", "c"}, "--camera-name needs --camera"},
  };
  for (const auto& [argv, want] : cases) {
    const SimParse p = parse_sim_options(static_cast<int>(argv.size()), argv.data());
    EXPECT_FALSE(p.ok);
    EXPECT_NE(p.error.find(want), std::string::npos) << p.error;
  }
  const char* good[] = {"x", "--bus", "local:b1", "--env", "plain", "--camera", "64x48@30"};
  const SimParse p = parse_sim_options(7, good);
  ASSERT_TRUE(p.ok) << p.error;
  EXPECT_EQ(p.options.camera_width, 64u);
  EXPECT_EQ(p.options.camera_height, 48u);
  EXPECT_DOUBLE_EQ(p.options.camera_hz, 30.0);
  EXPECT_EQ(p.options.camera_name, "b1");
}


// ---- interventions ---------------------------------------------------------------------------

SimWorld env_world(const char* kind, const char* seed) {
  const char* argv[] = {"x", "--bus", "local:a", "--env", kind, "--env-seed", seed, "--interventions"};
  const SimParse p = parse_sim_options(8, argv);
  EXPECT_TRUE(p.ok) << p.error;
  EXPECT_TRUE(p.options.interventions);
  return make_sim_world(p.options);
}

Eigen::Quaterniond yaw_q(double yaw) { return Eigen::Quaterniond(Eigen::AngleAxisd(yaw, Eigen::Vector3d::UnitZ())); }

// A state flying level at `agl` m above the terrain at (n, e), heading yaw, speed 1 m/s.
RigidState flying(const SimWorld& w, uint64_t t_us, double n, double e, double agl, double yaw) {
  RigidState s;
  s.time_us = t_us;
  s.position_ned = {n, e, w.ground_d(n, e) - agl};
  s.attitude = yaw_q(yaw);
  s.velocity_ned = {std::cos(yaw), std::sin(yaw), 0.0};
  return s;
}

// A straight 1 m/s approach to a forest trunk along which nothing else is near.
struct Approach {
  Eigen::Vector2d start, dir;
  double length = 0;   // to the trunk's bark
  Eigen::Vector2d trunk;
  double radius = 0;
};
std::optional<Approach> find_approach(const SimWorld& w) {
  const env::Environment& e = *w.environment;
  const auto& prims = e.primitives();
  for (std::size_t i = 0; i < prims.size(); ++i) {
    const env::Primitive& p = prims[i];
    if (p.role != env::Role::kTrunk || std::abs(p.a.x()) > 35 || std::abs(p.a.y()) > 35) continue;
    for (int k = 0; k < 8; ++k) {
      const double yaw = k * 3.14159265358979 / 4;
      const Eigen::Vector2d dir(std::cos(yaw), std::sin(yaw));
      const Eigen::Vector2d trunk(p.a.x(), p.a.y());
      const double len = 8.0;
      const Eigen::Vector2d start = trunk - dir * (len + p.radius);
      bool clear = true;
      for (double d = 0; d <= len && clear; d += 0.1) {
        const Eigen::Vector2d q = start + dir * d;
        const Eigen::Vector3d pe(q.x(), q.y(), -e.ground_height(q.x(), q.y()) - 1.5);
        const int near = e.nearest_obstacle(pe, 2.0);
        if (near >= 0 && near != static_cast<int>(i)) clear = false;
        // Nothing but this trunk in the forward box either (ground, crowns, bushes).
        const double box = e.depth_box_distance(pe, yaw_q(yaw), env::DepthBox{});
        if (box < 2.0 && len - d > 2.0) clear = false;
      }
      if (clear) return Approach{start, dir, len, trunk, p.radius};
    }
  }
  return std::nullopt;
}

// A vehicle in position hold that does what the sticks say: 2 m/s at full pitch/roll stick
// (the firmware's vel_max) in the heading frame, 1 rad/s of yaw per unit of yaw stick. Steps it
// at 1 kHz while the pilot has the sticks; `moves` false: it ignores them (stuck). Returns the
// placement if the pilot carried it, and the largest distance from the straight segment a-b.
struct Flown {
  RigidState s;
  std::optional<InterventionPilot::Placement> carried;
  bool handed_back = false;
};
Flown let_the_pilot_fly(InterventionPilot& pilot, RigidState s, bool moves = true) {
  constexpr double kVelMaxMS = 2.0;
  Flown f;
  for (int i = 0; i < 120'000; ++i) {
    Sticks st;
    st.mode = FlightMode::kAuto;
    if (!pilot.override_sticks(s, st)) {
      f.handed_back = true;
      break;
    }
    EXPECT_EQ(st.mode, FlightMode::kPosHold);
    EXPECT_EQ(st.throttle, 0.5) << "holds its altitude";
    const double yaw = std::atan2((s.attitude * Eigen::Vector3d::UnitX()).y(), (s.attitude * Eigen::Vector3d::UnitX()).x());
    const double fwd = moves ? -st.pitch * kVelMaxMS : 0.0, right = moves ? st.roll * kVelMaxMS : 0.0;
    s.velocity_ned = {std::cos(yaw) * fwd - std::sin(yaw) * right, std::sin(yaw) * fwd + std::cos(yaw) * right, 0.0};
    s.position_ned += s.velocity_ned * 1e-3;
    s.angular_velocity_body.z() = st.yaw;
    s.attitude = yaw_q(yaw + st.yaw * 1e-3);
    s.time_us += 1000;
    if (auto p = pilot.update(s, false, std::nullopt)) {
      f.carried = p;
      s.position_ned = p->position_ned;
      s.attitude = p->attitude;
      s.velocity_ned.setZero();
    }
  }
  f.s = s;
  return f;
}

TEST(SimIntervention, ObstacleAheadTripsTheDepthBoxAndThePilotFliesItBackAlongTheTrack) {
  const SimWorld w = env_world("forest", "1");
  const auto a = find_approach(w);
  ASSERT_TRUE(a) << "no clear straight approach to a trunk in forest seed 1";
  InterventionPilot pilot(w, InterventionConfig{});
  const double yaw = std::atan2(a->dir.y(), a->dir.x());
  RigidState s;
  double flown = 0.0;
  for (uint64_t t = 0; t <= 9'000'000 && !pilot.active(); t += 1000) {
    flown = static_cast<double>(t) * 1e-6;   // 1 m/s
    const Eigen::Vector2d q = a->start + a->dir * flown;
    s = flying(w, t, q.x(), q.y(), 1.5, yaw);
    EXPECT_FALSE(pilot.update(s, true, std::nullopt).has_value()) << "a depth-box trip is flown back, not carried";
  }
  ASSERT_TRUE(pilot.active()) << "flew into the trunk without an intervention";
  ASSERT_EQ(pilot.events().size(), 1u);
  const Intervention& iv = pilot.events()[0];
  EXPECT_EQ(iv.kind, InterventionKind::kDepthBox);
  EXPECT_STREQ(iv.seen, "trunk") << "the event names what the box saw";
  const double to_bark = a->length - flown;
  EXPECT_LT(to_bark, pilot.config().depth_box_m + 0.05);
  EXPECT_GT(to_bark, pilot.config().depth_box_m - 0.1) << "tripped late (checks run at 50 Hz)";
  // The safe point: on the track about backoff_s (3 m at 1 m/s) earlier, clear of everything.
  const Eigen::Vector2d back(iv.safe_ned.x(), iv.safe_ned.y());
  const double along = (back - a->start).dot(a->dir);
  EXPECT_NEAR((back - a->start - a->dir * along).norm(), 0.0, 1e-9);
  EXPECT_NEAR(flown - along, pilot.config().backoff_s, 0.15);
  EXPECT_NEAR(iv.return_m, flown - along, 0.15) << "the way back is the track";
  EXPECT_TRUE(pilot.safe(iv.safe_ned));
  EXPECT_STREQ(iv.safe_from, "track");
  EXPECT_TRUE(iv.flown_back);
  // No second intervention while the pilot has the sticks.
  EXPECT_FALSE(pilot.update(s, true, std::nullopt).has_value());
  // The pilot flies it back (stick back: it keeps facing the trunk), turns it and hands back.
  const Flown f = let_the_pilot_fly(pilot, s);
  ASSERT_TRUE(f.handed_back);
  EXPECT_FALSE(f.carried.has_value()) << "flown, not carried";
  EXPECT_LT((f.s.position_ned - iv.safe_ned).head<2>().norm(), pilot.config().return_arrived_m + 0.05);
  EXPECT_GT(iv.return_s, (flown - along) / 1.0) << "no faster than 1 m/s";
  EXPECT_LT(iv.return_s, pilot.config().return_timeout_base_s + pilot.config().return_timeout_per_m_s * iv.return_m);
  EXPECT_GT(iv.turn_s, iv.return_s) << "then the turn and the settle";
  // The new heading has a free depth box.
  RigidState after = f.s;
  after.attitude = yaw_q(iv.heading_rad);
  EXPECT_FALSE(pilot.check(after).has_value());
}

TEST(SimIntervention, AVehicleThatDoesNotComeBackIsCarriedAfterTheTimeout) {
  const SimWorld w = env_world("forest", "1");
  const auto a = find_approach(w);
  ASSERT_TRUE(a);
  InterventionPilot pilot(w, InterventionConfig{});
  const double yaw = std::atan2(a->dir.y(), a->dir.x());
  RigidState s;
  for (uint64_t t = 0; t <= 9'000'000 && !pilot.active(); t += 1000) {
    const Eigen::Vector2d q = a->start + a->dir * (static_cast<double>(t) * 1e-6);
    s = flying(w, t, q.x(), q.y(), 1.5, yaw);
    pilot.update(s, true, std::nullopt);
  }
  ASSERT_TRUE(pilot.active());
  const Flown f = let_the_pilot_fly(pilot, s, /*moves=*/false);
  ASSERT_TRUE(f.carried.has_value()) << "a vehicle that does not move is carried";
  const Intervention& iv = pilot.events()[0];
  EXPECT_FALSE(iv.flown_back);
  EXPECT_NEAR(iv.return_s, pilot.config().return_timeout_base_s + pilot.config().return_timeout_per_m_s * iv.return_m, 0.01);
  EXPECT_EQ((f.carried->position_ned - iv.safe_ned).norm(), 0.0);
  EXPECT_TRUE(f.handed_back) << "then it turns and hands back";
}

TEST(SimIntervention, ATripAtTheSameSpotWalksFurtherBackAlongTheTrack) {
  const SimWorld w = env_world("forest", "1");
  const auto a = find_approach(w);
  ASSERT_TRUE(a) << "no clear straight approach to a trunk in forest seed 1";
  InterventionPilot pilot(w, InterventionConfig{});
  const double yaw = std::atan2(a->dir.y(), a->dir.x());
  const double backoff = pilot.config().backoff_s;
  // Flies the approach at 1 m/s from `along` (m from its start) until the pilot takes over.
  uint64_t t = 0;
  auto fly_in = [&](double along) {
    RigidState s;
    for (const uint64_t end = t + 9'000'000; t <= end && !pilot.active(); t += 1000) {
      const Eigen::Vector2d q = a->start + a->dir * along;
      s = flying(w, t, q.x(), q.y(), 1.5, yaw);
      pilot.update(s, true, std::nullopt);
      along += 1e-3;
    }
    return s;
  };
  auto along_of = [&](const Eigen::Vector3d& p) { return (Eigen::Vector2d(p.x(), p.y()) - a->start).dot(a->dir); };
  Flown f = let_the_pilot_fly(pilot, fly_in(0.0));
  ASSERT_TRUE(f.handed_back);
  ASSERT_EQ(pilot.events().size(), 1u);
  const double first_along = along_of(pilot.events()[0].safe_ned);
  // The network flies the same line again from where it was left: the same trunk trips it.
  t = f.s.time_us;
  f = let_the_pilot_fly(pilot, fly_in(along_of(f.s.position_ned)));
  ASSERT_EQ(pilot.events().size(), 2u) << "the second approach did not trip";
  EXPECT_TRUE(f.handed_back);
  EXPECT_LT((pilot.events()[1].position_ned - pilot.events()[0].position_ned).norm(), 0.2);
  // A further backoff_s (3 m at 1 m/s) back along the first approach, not the same point.
  EXPECT_NEAR(first_along - along_of(pilot.events()[1].safe_ned), backoff, 0.15);
  EXPECT_NEAR(pilot.events()[1].return_m, along_of(pilot.events()[1].position_ned) - along_of(pilot.events()[1].safe_ned), 0.4)
      << "the way back: the second approach, then on along the first";
  EXPECT_TRUE(pilot.safe(pilot.events()[1].safe_ned));
}

// A trip before any kept point is backoff_s old (here 2 s into the network's flight) goes back
// to the oldest safe point kept, where it started, and is flown there: not carried to the
// spawn, a jump the vehicle's estimate would not see.
TEST(SimIntervention, ATripBeforeBackoffGoesToTheOldestKeptPointNotTheSpawn) {
  const SimWorld w = env_world("forest", "1");
  const auto a = find_approach(w);
  ASSERT_TRUE(a) << "no clear straight approach to a trunk in forest seed 1";
  InterventionPilot pilot(w, InterventionConfig{});
  const double yaw = std::atan2(a->dir.y(), a->dir.x());
  constexpr double kStartAlongM = 5.0;   // the trip comes about 2 m (2 s) later
  RigidState s;
  for (uint64_t t = 0; t <= 9'000'000 && !pilot.active(); t += 1000) {
    const Eigen::Vector2d q = a->start + a->dir * (kStartAlongM + static_cast<double>(t) * 1e-6);
    s = flying(w, t, q.x(), q.y(), 1.5, yaw);
    pilot.update(s, true, std::nullopt);
  }
  ASSERT_TRUE(pilot.active());
  const Intervention& iv = pilot.events()[0];
  ASSERT_LT(static_cast<double>(iv.time_us) * 1e-6, pilot.config().backoff_s) << "the trip came too late for this test";
  EXPECT_STREQ(iv.safe_from, "oldest");
  const Eigen::Vector2d back(iv.safe_ned.x(), iv.safe_ned.y());
  EXPECT_NEAR((back - a->start).dot(a->dir), kStartAlongM, 0.01) << "the first point of the track";
  EXPECT_GT((back - Eigen::Vector2d(w.spawn_ned.x(), w.spawn_ned.y())).norm(), 3.0) << "the test needs a start away from the spawn";
  EXPECT_TRUE(pilot.safe(iv.safe_ned));
  EXPECT_TRUE(iv.flown_back);
  const Flown f = let_the_pilot_fly(pilot, s);
  ASSERT_TRUE(f.handed_back);
  EXPECT_FALSE(f.carried.has_value()) << "flown, not carried";
  EXPECT_LT((f.s.position_ned - iv.safe_ned).head<2>().norm(), pilot.config().return_arrived_m + 0.05);
}

TEST(SimIntervention, LeavingTheGeofenceTripsAndTheNewHeadingPointsInside) {
  const SimWorld w = env_world("plain", "1");
  InterventionPilot pilot(w, InterventionConfig{});
  const double fence = w.environment->fence_half_size_m();
  RigidState s;
  double n = fence - 8.0;
  for (uint64_t t = 0; t < 20'000'000 && !pilot.active(); t += 1000) {
    n = fence - 8.0 + static_cast<double>(t) * 1e-6;
    s = flying(w, t, n, 0.0, 2.0, 0.0);
    pilot.update(s, true, std::nullopt);
  }
  ASSERT_TRUE(pilot.active());
  const Intervention& iv = pilot.events()[0];
  EXPECT_EQ(iv.kind, InterventionKind::kGeofence);
  EXPECT_STREQ(iv.seen, "none");
  EXPECT_GT(n, fence);
  EXPECT_LT(n, fence + 0.1);
  EXPECT_LT(iv.safe_ned.x(), fence - pilot.config().fence_margin_m);
  // North edge: the centre is to the south (yaw 180 deg), within 60 deg.
  EXPECT_LT(std::abs(std::abs(iv.heading_rad) - 3.14159265358979), 60.0 * 3.14159265358979 / 180 + 1e-9);
  const Flown f = let_the_pilot_fly(pilot, s);
  ASSERT_TRUE(f.handed_back);
  EXPECT_FALSE(f.carried.has_value());
  EXPECT_LT(f.s.position_ned.x(), fence - pilot.config().fence_margin_m + pilot.config().return_arrived_m) << "flown back inside";
}

// After a walk back the place it tripped can lie far off the old heading: the pilot turns away
// from it too. In the open plain (every heading free) from the spawn, old heading 5 deg: without
// the trip the smallest turn past the avoided +-30 deg is to -30 deg; with the trip 10 m away
// in that direction, the next smallest, +45 deg.
TEST(SimIntervention, TheNewHeadingAvoidsTheDirectionOfTheTrip) {
  const SimWorld w = env_world("plain", "1");
  InterventionPilot pilot(w, InterventionConfig{});
  const double deg = 3.14159265358979 / 180;
  const RigidState s = flying(w, 0, 0.0, 0.0, 2.0, 5 * deg);
  EXPECT_NEAR(pilot.freest_heading(s.position_ned, 5 * deg, false), -30 * deg, 1e-9) << "all headings free here";
  const Eigen::Vector3d trip = s.position_ned + Eigen::Vector3d(10 * std::cos(-30 * deg), 10 * std::sin(-30 * deg), 0);
  EXPECT_NEAR(pilot.freest_heading(s.position_ned, 5 * deg, false, &trip), 45 * deg, 1e-9);
}

TEST(SimIntervention, CollisionIsAnInterventionOnlyWhileAutonomous) {
  const SimWorld w = env_world("plain", "1");
  InterventionPilot pilot(w, InterventionConfig{});
  CollisionEvent c;
  c.obstacle = 3;
  EXPECT_FALSE(pilot.update(flying(w, 1000, 1.0, 1.0, 2.0, 0.0), false, c).has_value()) << "manual flight";
  ASSERT_TRUE(pilot.update(flying(w, 2000, 1.0, 1.0, 2.0, 0.0), true, c).has_value());
  EXPECT_EQ(pilot.events()[0].kind, InterventionKind::kCollision);
  EXPECT_EQ(pilot.events()[0].obstacle, 3);
  // No track yet: the pilot falls back to the spawn point, above the ground.
  EXPECT_LT(pilot.events()[0].safe_ned.z(), w.ground_d(0.0, 0.0) - 1.0);
  EXPECT_STREQ(pilot.events()[0].safe_from, "spawn");
  EXPECT_FALSE(pilot.events()[0].flown_back);
  // With a track, a collision is carried back too (the vehicle may not fly well after it).
  InterventionPilot second(w, InterventionConfig{});
  std::optional<InterventionPilot::Placement> placed;
  for (uint64_t t = 0; t <= 6'000'000 && !placed; t += 1000) {
    const RigidState s = flying(w, t, 1.0 + static_cast<double>(t) * 1e-6, 1.0, 2.0, 0.0);
    placed = second.update(s, true, t == 6'000'000 ? std::optional<CollisionEvent>(c) : std::nullopt);
  }
  ASSERT_TRUE(placed);
  EXPECT_FALSE(second.events()[0].flown_back);
  EXPECT_NEAR(placed->position_ned.x(), 1.0 + 6.0 - second.config().backoff_s, 0.15) << "on the track, backoff_s earlier";
}

// A vehicle in mode auto flown into the ground: the airframe climbs at full throttle, its
// motors stop and it falls. The world reports the hard ground impact in the step on_ground
// turns true, and that step is still the network's to answer for: one collision intervention.
// (The depth box and fence checks are off, so the contact is what trips.) A touchdown at less
// than the landing speed is no intervention.
TEST(SimIntervention, AGroundImpactInModeAutoIsACollisionIntervention) {
  const SimWorld w = env_world("plain", "1");
  InterventionConfig config;
  config.check_period_us = 3'600'000'000ULL;   // one depth-box check at the start, then none
  InterventionPilot pilot(w, config);
  Airframe a(AirframeConfig{}, 1);
  World world;
  world.set_cylinder_contacts(false);
  a.set_motor_commands({1, 1, 1, 1});
  for (int i = 0; i < 1500; ++i) a.step();
  ASSERT_FALSE(a.state().on_ground);
  a.set_motor_commands({0, 0, 0, 0});
  std::optional<CollisionEvent> impact;
  bool impact_on_ground = false;
  for (int i = 0; i < 5000 && !impact; ++i) {
    a.step();
    const RigidState& s = a.state();
    const std::optional<CollisionEvent> ev = world.check(s);
    pilot.update(s, pilot.answerable(true, s.on_ground, ev.has_value()), ev);
    if (ev) {
      impact = ev;
      impact_on_ground = s.on_ground;
    }
  }
  ASSERT_TRUE(impact) << "no ground impact seen";
  EXPECT_TRUE(impact_on_ground);
  EXPECT_EQ(impact->obstacle, -1) << "the ground";
  EXPECT_GT(impact->speed_m_s, World::kHardLandingMS);
  ASSERT_EQ(pilot.events().size(), 1u);
  EXPECT_EQ(pilot.events()[0].kind, InterventionKind::kCollision);
  EXPECT_EQ(pilot.events()[0].obstacle, -1);
  EXPECT_FALSE(pilot.answerable(false, false, true)) << "not in mode auto: not the network's";

  // A gentle touchdown (0.5 m/s) in mode auto: no event, no intervention.
  InterventionPilot gentle(w, config);
  World ground;
  RigidState s = flying(w, 0, 0.0, 0.0, 0.5, 0.0);
  s.velocity_ned = {0.0, 0.0, 0.5};
  gentle.update(s, gentle.answerable(true, false, false), ground.check(s));
  s.on_ground = true;
  s.time_us = 1000;
  const std::optional<CollisionEvent> touch = ground.check(s);
  EXPECT_FALSE(touch);
  gentle.update(s, gentle.answerable(true, true, touch.has_value()), touch);
  EXPECT_TRUE(gentle.events().empty());
}

TEST(SimIntervention, PilotHoldsPositionYawsToTheHeadingAndHandsBack) {
  const SimWorld w = env_world("forest", "1");
  const auto a = find_approach(w);
  ASSERT_TRUE(a);
  InterventionPilot pilot(w, InterventionConfig{});
  CollisionEvent c;
  RigidState s = flying(w, 5'000'000, a->start.x(), a->start.y(), 1.5, 0.3);
  ASSERT_TRUE(pilot.update(s, true, c).has_value());
  const double target = pilot.events()[0].heading_rad;
  // A vehicle whose yaw rate follows the stick (1 rad/s per unit stick).
  double yaw = 0.3;
  Sticks st;
  st.mode = FlightMode::kAuto;
  bool handed_back = false;
  double t_s = 0.0;
  for (int i = 0; i < 20000 && !handed_back; ++i) {
    s.time_us += 1000;
    t_s += 1e-3;
    s.attitude = yaw_q(yaw);
    Sticks out = st;
    handed_back = !pilot.override_sticks(s, out);
    if (handed_back) break;
    EXPECT_EQ(out.mode, FlightMode::kPosHold);
    EXPECT_EQ(out.roll, 0.0);
    EXPECT_EQ(out.pitch, 0.0);
    EXPECT_EQ(out.throttle, 0.5);
    s.angular_velocity_body.z() = out.yaw;
    yaw += out.yaw * 1e-3;
  }
  ASSERT_TRUE(handed_back);
  EXPECT_FALSE(pilot.active());
  EXPECT_LT(std::abs(std::remainder(yaw - target, 2 * 3.14159265358979)), 5.0 * 3.14159265358979 / 180);
  EXPECT_LT(t_s, pilot.config().turn_timeout_s + pilot.config().settle_s + 0.1);
  EXPECT_NEAR(pilot.events()[0].turn_s, t_s, 0.01);
}

TEST(SimIntervention, InterventionsNeedAnEnvironment) {
  const char* argv[] = {"x", "--bus", "local:a", "--interventions"};
  const SimParse p = parse_sim_options(4, argv);
  EXPECT_FALSE(p.ok);
  EXPECT_NE(p.error.find("--interventions needs --env"), std::string::npos) << p.error;
}

TEST(SimEnv, PhysicsGroundFollowsTheMountainTerrain) {
  const SimWorld w = env_world("mountain", "1");
  EXPECT_NEAR(w.ground_d(0.0, 0.0), 0.0, 1e-9) << "spawn ground is the sim datum";
  const env::Environment& e = *w.environment;
  double lo = 1e9, hi = -1e9;
  for (double n = -60; n <= 60; n += 10)
    for (double east = -60; east <= 60; east += 10) {
      EXPECT_NEAR(w.ground_d(n, east), w.datum_up_m - e.ground_height(n, east), 1e-12);
      lo = std::min(lo, w.ground_d(n, east));
      hi = std::max(hi, w.ground_d(n, east));
    }
  EXPECT_GT(hi - lo, 10.0) << "the mountain's relief reaches the physics";
}

}  // namespace
}  // namespace canopy::sitl

// canopy-fw (the SITL board) as a real process on a userspace bus: flags, lockstep (one
// RawCommand per RawIMU), arming over RC, malformed frames, the Unix-socket console, params
// file and clean shutdown. Also the flag parser directly.
#include <fcntl.h>
#include <signal.h>
#include <spawn.h>
#include <sys/socket.h>
#include <sys/stat.h>
#include <sys/un.h>
#include <sys/wait.h>
#include <unistd.h>

#include <gtest/gtest.h>
#include <nlohmann/json.hpp>

#include <array>
#include <chrono>
#include <cstdio>
#include <fstream>
#include <string>
#include <thread>
#include <vector>

#include "boards/sitl/sitl.hpp"
#include "drivers/socketcan/socketcan.hpp"
#include "firmware/dronecan/dronecan.hpp"

extern char** environ;

namespace {
using namespace canopy;
namespace dc = canopy::dronecan;

constexpr const char* kFw = CANOPY_FW_PATH;

// ---- flag parser ---------------------------------------------------------------------------
boards::sitl::ParseResult parse(std::vector<const char*> args) {
  args.insert(args.begin(), "canopy-fw");
  return boards::sitl::parse_options(static_cast<int>(args.size()), args.data());
}

TEST(SitlFlags, AcceptsTheDocumentedFlags) {
  const auto r = parse({"--bus", "local:x", "--console", "unix:/tmp/c.sock", "--params", "p.bin",
                        "--loop-rate", "2000", "--summary", "s.json", "--ulog", "f.ulg"});
  ASSERT_TRUE(r.ok) << r.error;
  EXPECT_EQ(r.options.ulog_file, "f.ulg");
  EXPECT_EQ(r.options.bus, "local:x");
  EXPECT_EQ(r.options.console, boards::sitl::ConsoleKind::kUnix);
  EXPECT_EQ(r.options.console_path, "/tmp/c.sock");
  EXPECT_EQ(r.options.params_file, "p.bin");
  EXPECT_EQ(r.options.loop_rate_hz, 2000u);
  EXPECT_EQ(r.options.summary_file, "s.json");
  const auto eq = parse({"--bus=vcan0", "--console=none"});
  ASSERT_TRUE(eq.ok) << eq.error;
  EXPECT_EQ(eq.options.bus, "vcan0");
  EXPECT_EQ(eq.options.console, boards::sitl::ConsoleKind::kNone);
}

TEST(SitlFlags, BadFlagsNameTheProblem) {
  EXPECT_NE(parse({}).error.find("missing --bus"), std::string::npos);
  EXPECT_NE(parse({"--bus"}).error.find("needs a value"), std::string::npos);
  EXPECT_NE(parse({"--bus", "vcan0", "--frobnicate"}).error.find("unknown flag"), std::string::npos);
  EXPECT_NE(parse({"--bus", "vcan0", "--console", "tty"}).error.find("--console"), std::string::npos);
  EXPECT_NE(parse({"--bus", "vcan0", "--loop-rate", "9k"}).error.find("--loop-rate"), std::string::npos);
  EXPECT_NE(parse({"--bus", "vcan0", "--loop-rate", "50"}).error.find("[100, 8000]"), std::string::npos);
  EXPECT_FALSE(parse({"--bus="}).ok);
  EXPECT_NE(parse({"--bus", "vcan0", "--set", "auto_fence"}).error.find("expected NAME=VALUE"), std::string::npos);
  EXPECT_NE(parse({"--bus", "vcan0", "--set", "=40"}).error.find("expected NAME=VALUE"), std::string::npos);
  EXPECT_NE(parse({"--bus", "vcan0", "--set=auto_fence="}).error.find("expected NAME=VALUE"), std::string::npos);
}

TEST(SitlFlags, SetIsRepeatableAndKeepsItsOrder) {
  const auto r = parse({"--bus", "vcan0", "--set", "auto_fence=40", "--set=auto_speed=0.5", "--set", "auto_fence=45"});
  ASSERT_TRUE(r.ok) << r.error;
  ASSERT_EQ(r.options.sets.size(), 3u);
  EXPECT_EQ(r.options.sets[0].first, "auto_fence");
  EXPECT_EQ(r.options.sets[0].second, "40");
  EXPECT_EQ(r.options.sets[1].first, "auto_speed");
  EXPECT_EQ(r.options.sets[1].second, "0.5");
  EXPECT_EQ(r.options.sets[2].second, "45");
}

// ---- the process ---------------------------------------------------------------------------
struct Process {
  pid_t pid = -1;
  int err_fd = -1;

  static Process start(const std::vector<std::string>& args) {
    Process p;
    int fds[2];
    if (::pipe(fds) != 0) return p;
    posix_spawn_file_actions_t fa;
    posix_spawn_file_actions_init(&fa);
    posix_spawn_file_actions_adddup2(&fa, fds[1], STDERR_FILENO);
    posix_spawn_file_actions_addopen(&fa, STDIN_FILENO, "/dev/null", O_RDONLY, 0);
    posix_spawn_file_actions_addclose(&fa, fds[0]);
    std::vector<char*> argv;
    std::vector<std::string> copy = args;
    copy.insert(copy.begin(), kFw);
    for (auto& a : copy) argv.push_back(a.data());
    argv.push_back(nullptr);
    if (posix_spawn(&p.pid, kFw, &fa, nullptr, argv.data(), environ) != 0) p.pid = -1;
    posix_spawn_file_actions_destroy(&fa);
    ::close(fds[1]);
    p.err_fd = fds[0];
    ::fcntl(p.err_fd, F_SETFL, O_NONBLOCK);
    return p;
  }
  // Exit status, or -1 on timeout (the process is then killed).
  int wait_exit(int timeout_ms) {
    for (int i = 0; i < timeout_ms; ++i) {
      int st = 0;
      if (::waitpid(pid, &st, WNOHANG) == pid) {
        pid = -1;
        return WIFEXITED(st) ? WEXITSTATUS(st) : 128 + WTERMSIG(st);
      }
      std::this_thread::sleep_for(std::chrono::milliseconds(1));
    }
    ::kill(pid, SIGKILL);
    ::waitpid(pid, nullptr, 0);
    pid = -1;
    return -1;
  }
  std::string stderr_text() {
    std::string s;
    char buf[4096];
    for (;;) {
      const ssize_t n = ::read(err_fd, buf, sizeof buf);
      if (n <= 0) break;
      s.append(buf, static_cast<std::size_t>(n));
    }
    return s;
  }
  ~Process() {
    if (pid > 0) {
      ::kill(pid, SIGKILL);
      ::waitpid(pid, nullptr, 0);
    }
    if (err_fd >= 0) ::close(err_fd);
  }
};

TEST(SitlProcess, BadFlagExitsTwoWithUsage) {
  Process p = Process::start({"--bogus"});
  ASSERT_GT(p.pid, 0);
  EXPECT_EQ(p.wait_exit(5000), 2);
  const std::string err = p.stderr_text();
  EXPECT_NE(err.find("unknown flag"), std::string::npos) << err;
  EXPECT_NE(err.find("usage: canopy-fw"), std::string::npos) << err;
}

TEST(SitlProcess, BadBusNameExitsTwo) {
  Process p = Process::start({"--bus", "local:bad/name"});
  ASSERT_GT(p.pid, 0);
  EXPECT_EQ(p.wait_exit(5000), 2);
  EXPECT_NE(p.stderr_text().find("--bus"), std::string::npos);
}

// A minimal simulator side of the lockstep protocol.
class SimSide {
 public:
  explicit SimSide(const std::string& name) : name_(name) {
    socketcan::unlink_local_bus(name_);
    auto b = socketcan::open_bus("local:" + name_);
    if (b) bus_ = *b;
  }
  ~SimSide() {
    bus_.reset();
    socketcan::unlink_local_bus(name_);
  }
  bool ok() const { return bus_ != nullptr; }

  template <typename M>
  void publish(const M& m, uint8_t node) {
    std::array<hal::CanFrame, dc::kMaxFramesPerTransfer> frames{};
    const auto n = dc::encode_message(m, dc::kPriorityMedium, node, tid_[node & 127].next(),
                                      dc::Wire::kFd, 0, frames);
    ASSERT_TRUE(n);
    for (std::size_t i = 0; i < *n; ++i) ASSERT_EQ(bus_->send(frames[i]), hal::CanStatus::kOk);
  }
  void send_raw(const hal::CanFrame& f) { bus_->send(f); }

  // One lockstep step: RawIMU at t (level, at rest, a milliradian of dither as a real gyro's
  // noise: a gyro repeating itself bit for bit is stuck), then wait for the RawCommand.
  bool step(uint64_t t_us, dc::EscRawCommand& cmd, uint32_t timeout_us = 2'000'000) {
    dc::RawImu imu;
    imu.timestamp_us = t_us;
    imu.integration_interval_s = 0.001f;
    const float dither = 1e-3f * static_cast<float>(static_cast<int>((t_us / 1000) % 5) - 2);
    imu.rate_gyro_latest = {dither, -dither, dither};
    imu.accelerometer_latest = {0.0f, 0.0f, -9.80665f};
    publish(imu, 10);
    return wait_command(t_us, cmd, timeout_us);
  }

  bool wait_command(uint64_t t_us, dc::EscRawCommand& cmd, uint32_t timeout_us) {
    const auto deadline = std::chrono::steady_clock::now() + std::chrono::microseconds(timeout_us);
    while (std::chrono::steady_clock::now() < deadline) {
      if (!bus_->wait_readable(20'000)) continue;
      hal::CanFrame f;
      while (bus_->receive(f) == hal::CanStatus::kOk) {
        dc::Transfer t;
        if (rx_.accept(f, t_us, t) != dc::RxResult::kComplete) continue;
        if (t.data_type_id == dc::NodeStatus::kDataTypeId) ++node_status_;
        if (t.data_type_id != dc::EscRawCommand::kDataTypeId || t.source_node != 1) continue;
        if (!dc::decode_transfer(t, cmd)) return false;
        return true;
      }
    }
    return false;
  }
  uint32_t node_status_seen() const { return node_status_; }

  // IMU outage step: only a range frame (timestamp t), then wait for the RawCommand.
  bool range_step(uint64_t t_us, dc::EscRawCommand& cmd) {
    dc::RangeMeasurement r;
    r.timestamp_us = t_us;
    r.reading_type = dc::RangeMeasurement::kReadingValid;
    r.sensor_type = dc::RangeMeasurement::kSensorLidar;
    r.range = 0.05f;
    publish(r, 12);
    return wait_command(t_us, cmd, 2'000'000);
  }

  // Waits until node 1 announces itself (NodeStatus), as a simulator should before stepping.
  bool wait_for_firmware(uint32_t timeout_ms) {
    const auto deadline = std::chrono::steady_clock::now() + std::chrono::milliseconds(timeout_ms);
    while (std::chrono::steady_clock::now() < deadline) {
      if (!bus_->wait_readable(20'000)) continue;
      hal::CanFrame f;
      while (bus_->receive(f) == hal::CanStatus::kOk) {
        dc::Transfer t;
        if (rx_.accept(f, 0, t) == dc::RxResult::kComplete &&
            t.data_type_id == dc::NodeStatus::kDataTypeId && t.source_node == 1) {
          return true;
        }
      }
    }
    return false;
  }

 private:
  std::string name_;
  socketcan::BusHandle bus_;
  dc::Reassembler rx_;
  std::array<dc::TransferIdCounter, 128> tid_{};
  uint32_t node_status_ = 0;
};

std::string unique_name(const char* tag) {
  return std::string("fwtest_") + tag + "_" + std::to_string(::getpid());
}

// The last handle to close removes a bus file; one that canopy-fw left because it was killed or
// refused too late is removed here (tests that start one without a SimSide).
struct BusFileRemover {
  std::string name;
  ~BusFileRemover() { socketcan::unlink_local_bus(name); }
};

// Whether the segment backing local:NAME is in /dev/shm.
bool bus_file_exists(const std::string& name) {
  std::array<char, 128> path{};
  if (socketcan::local_bus_path(name, path) == 0) return false;
  struct stat st{};
  return ::stat(path.data(), &st) == 0;
}

dc::RcInput rc(uint16_t throttle, uint16_t arm, uint16_t mode) {
  dc::RcInput m;
  m.status = dc::RcInput::kStatusQualityValid;
  m.quality = 255;
  m.count = 6;
  m.rcin[0] = 1500;
  m.rcin[1] = 1500;
  m.rcin[2] = throttle;
  m.rcin[3] = 1500;
  m.rcin[4] = arm;
  m.rcin[5] = mode;
  return m;
}

TEST(SitlProcess, SetWithABadNameOrValueExitsTwoNamingIt) {
  const std::string name = unique_name("set");
  SimSide sim(name);
  ASSERT_TRUE(sim.ok());
  Process unknown = Process::start({"--bus", "local:" + name, "--console", "none", "--set", "auto_fense=40"});
  ASSERT_GT(unknown.pid, 0);
  EXPECT_EQ(unknown.wait_exit(5000), 2);
  std::string err = unknown.stderr_text();
  EXPECT_NE(err.find("--set auto_fense=40"), std::string::npos) << err;
  EXPECT_NE(err.find("auto_fense"), err.rfind("auto_fense")) << "the reason names the parameter: " << err;
  Process range = Process::start({"--bus", "local:" + name, "--console", "none", "--set", "auto_fence=-3"});
  ASSERT_GT(range.pid, 0);
  EXPECT_EQ(range.wait_exit(5000), 2);
  err = range.stderr_text();
  EXPECT_NE(err.find("out of range"), std::string::npos) << err;
}

TEST(SitlProcess, OneRawCommandPerRawImuAndCleanShutdown) {
  const std::string name = unique_name("lockstep");
  SimSide sim(name);
  ASSERT_TRUE(sim.ok());
  Process p = Process::start({"--bus", "local:" + name, "--console", "none"});
  ASSERT_GT(p.pid, 0);
  ASSERT_TRUE(sim.wait_for_firmware(10000)) << "canopy-fw never announced node 1";
  uint32_t got = 0;
  constexpr uint32_t kSteps = 1500;
  for (uint32_t k = 1; k <= kSteps; ++k) {
    dc::EscRawCommand cmd;
    if (!sim.step(uint64_t{k} * 1000, cmd)) break;
    ++got;
    ASSERT_EQ(cmd.count, 4);
    for (std::size_t i = 0; i < 4; ++i) ASSERT_EQ(cmd.cmd[i], 0) << "disarmed must send 0";
  }
  EXPECT_EQ(got, kSteps);
  EXPECT_GE(sim.node_status_seen(), 1u) << "NodeStatus at 1 Hz of simulated time";
  ::kill(p.pid, SIGTERM);
  EXPECT_EQ(p.wait_exit(5000), 0);
  const std::string err = p.stderr_text();
  EXPECT_NE(err.find("bus local:" + name), std::string::npos) << err;
  EXPECT_NE(err.find("shutting down"), std::string::npos) << err;
}

// --summary: the end-of-run summary as JSON, with the same numbers as the stderr lines.
TEST(SitlProcess, SummaryFileHoldsTheEndOfRunSummaryAsJson) {
  const std::string name = unique_name("summary");
  const std::string path = "/tmp/" + name + ".json";
  ::unlink(path.c_str());
  SimSide sim(name);
  ASSERT_TRUE(sim.ok());
  Process p = Process::start({"--bus", "local:" + name, "--console", "none", "--summary", path});
  ASSERT_GT(p.pid, 0);
  ASSERT_TRUE(sim.wait_for_firmware(10000)) << "canopy-fw never announced node 1";
  constexpr uint32_t kSteps = 500;
  uint32_t got = 0;
  for (uint32_t k = 1; k <= kSteps; ++k) {
    dc::EscRawCommand cmd;
    if (!sim.step(uint64_t{k} * 1000, cmd)) break;
    ++got;
  }
  ASSERT_EQ(got, kSteps);
  ::kill(p.pid, SIGTERM);
  EXPECT_EQ(p.wait_exit(5000), 0);
  const std::string err = p.stderr_text();
  std::ifstream f(path);
  ASSERT_TRUE(f) << "no summary file; stderr:\n" << err;
  const nlohmann::json j = nlohmann::json::parse(f, nullptr, false);
  ::unlink(path.c_str());
  ASSERT_FALSE(j.is_discarded()) << "summary is not JSON";
  EXPECT_EQ(j["version"], boards::sitl::kSummaryVersion);
  EXPECT_EQ(j["exit_code"], 0);
  EXPECT_EQ(j["shutdown"]["steps"], kSteps);
  EXPECT_EQ(j["deadline"]["steps"], kSteps);
  for (const char* task : {"imu", "rate", "motors", "attitude", "position", "network"}) {
    ASSERT_TRUE(j["tasks"].contains(task)) << task;
  }
  EXPECT_EQ(j["tasks"]["imu"]["runs"], kSteps);
  // The same value the text line gives.
  const std::string line = "canopy-fw: task imu runs=" + std::to_string(kSteps) + " ";
  EXPECT_NE(err.find(line), std::string::npos) << err;
  EXPECT_EQ(j["network"]["present"], false);
  EXPECT_EQ(j["network"]["hold_reason"], "no network output yet");
  EXPECT_TRUE(j["network"].contains("not_finite"));
  EXPECT_FALSE(j.contains("camera"));
}

// --ulog: the flight log of 500 lockstep steps; the summary's logger stats match the file.
TEST(SitlProcess, UlogFileIsWrittenAndItsStatsAreInTheSummary) {
  const std::string name = unique_name("ulog");
  const std::string path = "/tmp/" + name + ".json", log = "/tmp/" + name + ".ulg";
  SimSide sim(name);
  ASSERT_TRUE(sim.ok());
  Process p = Process::start({"--bus", "local:" + name, "--console", "none", "--summary", path, "--ulog", log});
  ASSERT_GT(p.pid, 0);
  ASSERT_TRUE(sim.wait_for_firmware(10000)) << "canopy-fw never announced node 1";
  constexpr uint32_t kSteps = 500;
  for (uint32_t k = 1; k <= kSteps; ++k) {
    dc::EscRawCommand cmd;
    ASSERT_TRUE(sim.step(uint64_t{k} * 1000, cmd)) << "step " << k;
  }
  ::kill(p.pid, SIGTERM);
  EXPECT_EQ(p.wait_exit(5000), 0);
  const std::string err = p.stderr_text();
  std::ifstream f(path);
  const nlohmann::json j = nlohmann::json::parse(f, nullptr, false);
  std::ifstream lf(log, std::ios::binary);
  const std::string bytes((std::istreambuf_iterator<char>(lf)), {});
  ::unlink(path.c_str());
  ::unlink(log.c_str());
  ASSERT_FALSE(j.is_discarded()) << "summary is not JSON; stderr:\n" << err;
  ASSERT_TRUE(j.contains("ulog")) << j.dump(2);
  const nlohmann::json& u = j["ulog"];
  EXPECT_EQ(u["file"], log);
  EXPECT_EQ(u["stop_reason"], "");
  EXPECT_EQ(u["dropped_messages"], 0);
  EXPECT_EQ(u["bytes"].get<uint64_t>(), bytes.size());
  ASSERT_GT(bytes.size(), 16u);
  EXPECT_EQ(bytes.substr(0, 7), std::string("ULog\x01\x12\x35"));
  // 500 steps of 1 ms: 250 Hz topics give 125 samples, so there are at least that many messages.
  EXPECT_GT(u["messages"].get<uint32_t>(), 125u * 5);
  ASSERT_TRUE(u["topics"].contains("vehicle_attitude"));
  EXPECT_EQ(u["topics"]["vehicle_attitude"]["rate_hz"], 250);
  EXPECT_EQ(u["topics"]["vehicle_attitude"]["fields"][1], "q");
  EXPECT_NE(err.find("canopy-fw: ulog " + log + ": "), std::string::npos) << err;
}

// An output path that cannot be written: exit 2 naming it, before anything is created (no bus
// segment in /dev/shm, no params file).
void expect_refused_before_the_bus(const std::string& tag, const std::vector<std::string>& flags,
                                   const std::string& message) {
  const std::string name = unique_name(tag.c_str());
  const BusFileRemover remover{name};   // only if the refusal came too late
  const std::string params = "/tmp/" + name + ".params";
  std::vector<std::string> args = {"--bus", "local:" + name, "--console", "none", "--params", params};
  args.insert(args.end(), flags.begin(), flags.end());
  Process p = Process::start(args);
  ASSERT_GT(p.pid, 0);
  EXPECT_EQ(p.wait_exit(5000), 2);
  const std::string err = p.stderr_text();
  EXPECT_NE(err.find("canopy-fw: error: " + message), std::string::npos) << err;
  EXPECT_FALSE(bus_file_exists(name)) << "a refused start left its bus file; stderr:\n" << err;
  struct stat st{};
  EXPECT_NE(::stat(params.c_str(), &st), 0) << "a refused start created " << params;
  ::unlink(params.c_str());
}

TEST(SitlProcess, UlogPathThatCannotBeWrittenFailsBeforeFlying) {
  expect_refused_before_the_bus("noulog", {"--ulog", "/nonexistent-dir/f.ulg"},
                                "--ulog /nonexistent-dir/f.ulg: cannot create: No such file or directory");
  expect_refused_before_the_bus("dirulog", {"--ulog", "/tmp"}, "--ulog /tmp: cannot create: Is a directory");
}

TEST(SitlProcess, SummaryPathThatCannotBeWrittenFailsBeforeFlying) {
  expect_refused_before_the_bus("nosum", {"--summary", "/nonexistent-dir/summary.json"},
                                "--summary /nonexistent-dir/summary.json: cannot create: No such file or directory");
  // A file where the folder should be.
  expect_refused_before_the_bus("notdirsum", {"--summary", "/dev/null/summary.json"},
                                "--summary /dev/null/summary.json: cannot create: Not a directory");
}

TEST(SitlProcess, NetworkLogPathThatCannotBeWrittenFailsBeforeFlying) {
  expect_refused_before_the_bus("nonet", {"--network-log", "/nonexistent-dir/n.csv"},
                                "--network-log /nonexistent-dir/n.csv: cannot create: No such file or directory");
}

TEST(SitlProcess, ArmsOverRcAndMalformedFramesAreCountedNotFatal) {
  const std::string name = unique_name("arm");
  SimSide sim(name);
  ASSERT_TRUE(sim.ok());
  Process p = Process::start({"--bus", "local:" + name, "--console", "none"});
  ASSERT_GT(p.pid, 0);
  ASSERT_TRUE(sim.wait_for_firmware(10000)) << "canopy-fw never announced node 1";
  dc::EscRawCommand cmd;
  bool armed_output = false;
  for (uint32_t k = 1; k <= 4500; ++k) {
    if (k % 20 == 0) {
      // Arm switch off until 3.6 s (AHRS converged, gyro calibrated), then on; angle mode.
      sim.publish(rc(1000, k < 3600 ? 1000 : 2000, 1250), 14);
    }
    if (k % 100 == 0) {
      hal::CanFrame junk;
      junk.id = 0x1F000000u | k;
      junk.fd = true;
      junk.len = 5;
      junk.data = {0xDE, 0xAD, 0xBE, 0xEF, 0x00};
      sim.send_raw(junk);
    }
    ASSERT_TRUE(sim.step(uint64_t{k} * 1000, cmd)) << "no RawCommand at step " << k;
    if (k > 3700 && cmd.cmd[0] > 0) armed_output = true;
  }
  EXPECT_TRUE(armed_output) << "arming over RC should spin the motors at idle";
  EXPECT_GT(cmd.cmd[0], 0);
  EXPECT_LT(cmd.cmd[0], 2000) << "idle, not thrust, with the throttle down";
  ::kill(p.pid, SIGINT);
  EXPECT_EQ(p.wait_exit(5000), 0);
}

TEST(SitlProcess, ImuOutageKeepsTimeFromRangeFramesAndStopsTheMotors) {
  const std::string name = unique_name("outage");
  SimSide sim(name);
  ASSERT_TRUE(sim.ok());
  Process p = Process::start({"--bus", "local:" + name, "--console", "none"});
  ASSERT_GT(p.pid, 0);
  ASSERT_TRUE(sim.wait_for_firmware(10000)) << "canopy-fw never announced node 1";
  dc::EscRawCommand cmd;
  uint32_t k = 1;
  for (; k <= 3900; ++k) {
    if (k % 20 == 0) sim.publish(rc(1000, k < 3600 ? 1000 : 2000, 1250), 14);
    ASSERT_TRUE(sim.step(uint64_t{k} * 1000, cmd)) << "step " << k;
  }
  ASSERT_GT(cmd.cmd[0], 0) << "armed at idle before the outage";
  // RawIMU stops; range frames (50 Hz) keep the clock. Within 100 ms the IMU failsafe must
  // act; armed on the ground it stops the motors.
  uint64_t t = uint64_t{k} * 1000;
  bool stopped = false;
  uint64_t stopped_after_us = 0;
  for (int i = 0; i < 10; ++i) {
    t += 20'000;
    if (i % 5 == 0) sim.publish(rc(1000, 2000, 1250), 14);
    ASSERT_TRUE(sim.range_step(t, cmd)) << "no RawCommand during the IMU outage";
    if (!stopped && cmd.cmd[0] == 0 && cmd.cmd[3] == 0) {
      stopped = true;
      stopped_after_us = t - uint64_t{k - 1} * 1000;
    }
  }
  EXPECT_TRUE(stopped);
  EXPECT_LE(stopped_after_us, 100'000u);
  ::kill(p.pid, SIGTERM);
  EXPECT_EQ(p.wait_exit(5000), 0);
}

TEST(SitlProcess, UnixConsoleAnswersAndParamsFileIsCreated) {
  const std::string name = unique_name("cli");
  const std::string sock = "/tmp/" + name + ".sock";
  const std::string params = "/tmp/" + name + ".params";
  ::unlink(params.c_str());
  SimSide sim(name);
  ASSERT_TRUE(sim.ok());
  Process p = Process::start({"--bus", "local:" + name, "--console", "unix:" + sock, "--params", params});
  ASSERT_GT(p.pid, 0);
  int fd = -1;
  for (int i = 0; i < 1000 && fd < 0; ++i) {
    std::this_thread::sleep_for(std::chrono::milliseconds(10));
    const int s = ::socket(AF_UNIX, SOCK_STREAM, 0);
    sockaddr_un addr{};
    addr.sun_family = AF_UNIX;
    std::snprintf(addr.sun_path, sizeof addr.sun_path, "%s", sock.c_str());
    if (::connect(s, reinterpret_cast<sockaddr*>(&addr), sizeof addr) == 0) {
      fd = s;
    } else {
      ::close(s);
    }
  }
  ASSERT_GE(fd, 0) << "console socket never accepted: " << p.stderr_text();
  const char cmd[] = "status\nset angle_max = 33\nsave\n";
  ASSERT_EQ(::write(fd, cmd, sizeof cmd - 1), static_cast<ssize_t>(sizeof cmd - 1));
  std::string reply;
  for (int i = 0; i < 1000 && reply.find("saved") == std::string::npos; ++i) {
    std::this_thread::sleep_for(std::chrono::milliseconds(10));
    char buf[4096];
    const ssize_t n = ::recv(fd, buf, sizeof buf, MSG_DONTWAIT);
    if (n > 0) reply.append(buf, static_cast<std::size_t>(n));
  }
  ::close(fd);
  EXPECT_NE(reply.find("state disarmed"), std::string::npos) << reply;
  ::kill(p.pid, SIGTERM);
  EXPECT_EQ(p.wait_exit(5000), 0);
  struct stat st{};
  ASSERT_EQ(::stat(params.c_str(), &st), 0);
  EXPECT_EQ(static_cast<std::size_t>(st.st_size), boards::sitl::FileStorage::kSize);
  // Restart: the saved value is loaded from the file.
  Process p2 = Process::start({"--bus", "local:" + name, "--console", "none", "--params", params,
                               "--set", "auto_fence=40"});
  std::string err;
  for (int i = 0; i < 1000 && err.find("waiting for RawIMU") == std::string::npos; ++i) {
    std::this_thread::sleep_for(std::chrono::milliseconds(10));
    err += p2.stderr_text();
  }
  ::kill(p2.pid, SIGTERM);
  EXPECT_EQ(p2.wait_exit(5000), 0);
  err += p2.stderr_text();
  EXPECT_NE(err.find("params loaded"), std::string::npos) << err;
  EXPECT_GT(err.find("--set auto_fence=40"), err.find("params loaded")) << "applied after the load: " << err;
  EXPECT_NE(err.find("--set auto_fence=40"), std::string::npos) << err;
  EXPECT_EQ(err.find("canopy-fw: error"), std::string::npos) << err;
  ::unlink(params.c_str());
}

}  // namespace

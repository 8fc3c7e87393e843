// The simulator loop: physics, sensor nodes, lockstep with the firmware (see sim.hpp).
#include "sitl/sim/sim.hpp"

#include <signal.h>
#include <sys/socket.h>
#include <sys/un.h>
#include <time.h>
#include <unistd.h>

#include <nlohmann/json.hpp>

#include <algorithm>
#include <chrono>
#include <cmath>
#include <cstdio>
#include <cstring>
#include <fstream>
#include <limits>
#include <map>
#include <memory>
#include <optional>
#include <random>
#include <sstream>
#include <stdexcept>

#include "drivers/canlog/canlog.hpp"
#include "drivers/socketcan/socketcan.hpp"
#include "firmware/dronecan/dronecan.hpp"
#include "sitl/airframe/airframe.hpp"
#include "sitl/camera/camera.hpp"
#include "sitl/camera_link/camera_link.hpp"
#include "sitl/mission/mission.hpp"
#include "sitl/sensors/sensors.hpp"
#include "sitl/world/world.hpp"

namespace canopy::sitl {
namespace {

using nlohmann::json;
namespace dc = dronecan;

volatile sig_atomic_t g_stop = 0;
void on_signal(int) { g_stop = 1; }

constexpr uint64_t kStepUs = Airframe::kStepUs;
constexpr uint8_t kNodeFaultInjector = 15;       // malformed frames come from this node
constexpr uint64_t kRcPeriodUs = 20'000;
constexpr uint64_t kEscStatusPeriodUs = 20'000;
constexpr uint64_t kNodeStatusPeriodUs = 1'000'000;
constexpr uint64_t kImuOutageClockUs = 20'000;   // firmware follows range time after this
constexpr uint32_t kOutageReplyTimeoutUs = 200'000;
constexpr uint32_t kStartRepublishUs = 100'000;
constexpr uint32_t kStartDrainUs = 30'000;
constexpr double kTelemetryPeriodS = 0.033;
constexpr uint64_t kCameraLatencyMaxUs = 20'000;   // capture to publication of a camera frame
constexpr double kUniformMotorsFraction = 2.5 / 8191.0;  // equal outputs (2 LSB): no attitude control
constexpr int kSendRetries = 1000;
constexpr uint64_t kCrossCheckEvery = 1000;        // lean physics vs Simbody's realize, steps
constexpr double kMotorFaultSettleS = 0.5;         // summary: rotor thrust this long after a motor fault

const uint8_t kSimNodes[] = {kNodeImu, kNodeMag, kNodeRange, kNodeFlow, kNodeRc,
                             kNodeEscBase, kNodeEscBase + 1, kNodeEscBase + 2, kNodeEscBase + 3, kNodeBattery};
constexpr uint64_t kBatteryInfoOffsetUs = 7 * kStepUs;   // staggered from the other 10 ms/20 ms publishers

double wall_now() {
  return std::chrono::duration<double>(std::chrono::steady_clock::now().time_since_epoch()).count();
}

void sleep_until_wall(double t) {
  const double now = wall_now();
  if (t <= now) return;
  const double d = t - now;
  timespec ts{static_cast<time_t>(d), static_cast<long>((d - std::floor(d)) * 1e9)};
  nanosleep(&ts, nullptr);
}

std::string read_file(const std::string& path, std::string& err) {
  std::ifstream f(path);
  if (!f) {
    err = "cannot open '" + path + "'";
    return {};
  }
  std::stringstream ss;
  ss << f.rdbuf();
  return ss.str();
}

// ---- the TUI link: a Unix datagram socket; sticks in, telemetry out -------------------------
class PilotLink {
 public:
  bool open(const std::string& path, std::string& err) {
    fd_ = ::socket(AF_UNIX, SOCK_DGRAM | SOCK_NONBLOCK | SOCK_CLOEXEC, 0);
    if (fd_ < 0) {
      err = std::string("pilot socket: ") + std::strerror(errno);
      return false;
    }
    sockaddr_un a{};
    a.sun_family = AF_UNIX;
    if (path.size() >= sizeof(a.sun_path)) {
      err = "--pilot path too long: " + path;
      return false;
    }
    std::strcpy(a.sun_path, path.c_str());
    ::unlink(path.c_str());
    if (::bind(fd_, reinterpret_cast<sockaddr*>(&a), sizeof a) != 0) {
      err = "pilot socket bind " + path + ": " + std::strerror(errno);
      return false;
    }
    path_ = path;
    return true;
  }
  ~PilotLink() {
    if (fd_ >= 0) ::close(fd_);
    if (!path_.empty()) ::unlink(path_.c_str());
  }
  // Reads every pending stick packet; returns true if the sticks changed. quit: the TUI left.
  bool poll(Sticks& sticks, bool& quit, std::string& cmd) {
    bool changed = false;
    char buf[2048];
    for (int guard = 0; guard < 64; ++guard) {
      sockaddr_un from{};
      socklen_t fl = sizeof from;
      const ssize_t n = ::recvfrom(fd_, buf, sizeof buf - 1, 0, reinterpret_cast<sockaddr*>(&from), &fl);
      if (n <= 0) break;
      buf[n] = '\0';
      peer_ = from;
      peer_len_ = fl;
      have_peer_ = true;
      const json j = json::parse(buf, nullptr, false);
      if (j.is_discarded() || !j.is_object()) {
        ++bad_packets_;
        continue;
      }
      if (j.value("quit", false)) quit = true;
      if (j.contains("cmd")) cmd = j.value("cmd", "");
      Sticks s = sticks;
      s.roll = std::clamp(j.value("roll", s.roll), -1.0, 1.0);
      s.pitch = std::clamp(j.value("pitch", s.pitch), -1.0, 1.0);
      s.yaw = std::clamp(j.value("yaw", s.yaw), -1.0, 1.0);
      s.throttle = std::clamp(j.value("throttle", s.throttle), 0.0, 1.0);
      s.arm = j.value("arm", s.arm);
      if (auto m = parse_mode(j.value("mode", std::string(mode_name(s.mode))))) s.mode = *m;
      if (!(s == sticks)) changed = true;
      sticks = s;
    }
    return changed;
  }
  void send(const std::string& text) {
    if (!have_peer_) return;
    ::sendto(fd_, text.data(), text.size(), MSG_DONTWAIT, reinterpret_cast<sockaddr*>(&peer_), peer_len_);
  }

 private:
  int fd_ = -1;
  std::string path_;
  sockaddr_un peer_{};
  socklen_t peer_len_ = 0;
  bool have_peer_ = false;
  uint64_t bad_packets_ = 0;
};

// ---- the simulator --------------------------------------------------------------------------
class Sim {
 public:
  explicit Sim(const SimOptions& o) : o_(o) {}
  int run();

 private:
  bool setup(std::string& err);
  bool send_frame(const hal::CanFrame& f);
  template <typename M>
  bool publish(const M& msg, uint8_t node, uint8_t priority, uint64_t t_us, bool droppable);
  void publish_step(uint64_t t_us, bool& imu_sent, bool& range_sent);
  void inject_malformed(uint64_t t_us);
  // --fault gyro-stuck@T and gyro-noise@SIGMA applied to one RawIMU sample.
  dc::RawImu gyro_faults(dc::RawImu m, uint64_t t);
  std::optional<std::array<float, 3>> gyro_stuck_;   // the rate the gyro stuck at
  // --fault range-stuck@T: the reading at T, repeated (its time stamp still advances).
  dc::RangeMeasurement range_faults(dc::RangeMeasurement m, uint64_t t);
  std::optional<dc::RangeMeasurement> range_stuck_;
  // Processes received frames; returns true if a RawCommand from node 1 arrived.
  bool drain(uint64_t t_us);
  enum class Wait { kGot, kTimeout, kStopped, kError };   // kError: error_ is set
  Wait wait_command(uint32_t timeout_us, uint64_t t_us);
  void physics_step();
  void after_step();
  void write_csv_row();
  void send_telemetry(bool force);
  json summary() const;
  // The mission's verdict: every step completed, no collision (without --interventions, where
  // collisions are the measured thing), no failsafe the faults did not ask for. Empty: ok.
  std::string mission_failure() const;
  int finish(int rc);
  int run_replay();

  SimOptions o_;
  socketcan::BusHandle bus_;
  std::unique_ptr<Airframe> air_;
  std::unique_ptr<SensorSuite> sensors_;
  std::unique_ptr<EscModel> esc_;
  World world_;
  SimWorld sim_world_;            // --env: the environment, its datum and spawn point
  // --camera: a renderer on its own thread, the shared-memory slot, the schedule. A frame is
  // begun at its capture time and published camera_latency_us_ of simulated time later, so the
  // render overlaps physics and firmware and the trajectory does not depend on thread timing.
  std::unique_ptr<camera::AsyncRenderer> camera_;
  camera_link::FrameWriter camera_writer_;
  uint64_t camera_frames_ = 0;       // published
  uint64_t camera_begun_ = 0;
  uint64_t camera_next_us_ = 0;      // capture time of the next frame
  uint64_t camera_publish_us_ = 0;   // when the frame in flight is published
  uint64_t camera_latency_us_ = 0;
  uint64_t camera_write_errors_ = 0;
  void camera_step();
  std::unique_ptr<MissionRunner> mission_;
  std::unique_ptr<PilotLink> pilot_;
  std::unique_ptr<InterventionPilot> interventions_;   // --interventions
  double distance_flown_m_ = 0.0;                       // path length while airborne
  double autonomous_distance_m_ = 0.0;                  // ... in mode auto, no pilot takeover
  bool env_touching_ = false;                           // --env: in contact with a shape
  int env_touch_obstacle_ = -1;
  uint64_t autonomous_us_ = 0;                          // mission in mode auto, motors running
  uint64_t airborne_us_ = 0;
  Sticks sticks_;
  dc::Reassembler rx_;
  std::map<uint32_t, dc::TransferIdCounter> tids_;
  std::mt19937_64 fault_rng_;
  std::uniform_real_distribution<double> uni_{0.0, 1.0};
  std::FILE* candump_ = nullptr;
  std::unique_ptr<canlog::Writer> candump_writer_;
  std::string iface_;
  std::FILE* csv_ = nullptr;
  uint64_t csv_every_ = 10;

  // Lockstep state.
  uint64_t step_ = 0;
  bool got_command_ = false;
  dc::EscRawCommand last_cmd_{};
  bool have_cmd_ = false;
  bool motors_running_ = false;
  std::array<double, kRotorCount> demand_{};
  uint64_t commands_ = 0, extra_commands_ = 0, timeouts_outage_ = 0, steps_waited_ = 0;
  uint64_t last_imu_sent_us_ = 0;
  bool imu_ever_sent_ = false;
  uint64_t last_cmd_us_ = 0;           // when the ESCs last got a RawCommand (command timeout)
  uint64_t fc_frames_lost_ = 0;        // --fault burst / busoff: the FC's frames that never arrived
  uint64_t commands_lost_ = 0;         // of which RawCommands
  uint64_t frames_lost_burst_ = 0;     // --fault burst: the simulated nodes' frames lost
  double min_battery_v_ = 1e9;
  std::string error_;
  // Frame accounting.
  std::map<uint16_t, uint64_t> sent_by_type_;   // data type ID -> transfers (no string per frame)
  uint64_t replayed_frames_ = 0;
  uint64_t frames_sent_ = 0, frames_received_ = 0, frames_dropped_ = 0, send_failures_ = 0;
  std::map<std::string, uint64_t> malformed_;
  double malformed_credit_ = 0.0;
  uint64_t rx_rejected_ = 0;
  uint8_t fc_health_ = 255;
  uint64_t fc_node_status_count_ = 0;
  std::vector<std::pair<uint64_t, int>> fc_health_changes_;
  // Metrics.
  double wall_start_ = 0.0, wall_end_ = 0.0;
  double last_telemetry_wall_ = 0.0;
  double max_tilt_deg_ = 0.0, max_tilt_after_fault_deg_ = 0.0;
  double distance_m_ = 0.0;
  Eigen::Vector3d last_pos_{0, 0, 0};
  double max_alt_m_ = 0.0;
  double failsafe_response_ms_ = -1.0;
  std::array<double, kMaxMotorFaults> motor_thrust_before_{};   // N, per --fault motor-*
  std::array<double, kMaxMotorFaults> motor_thrust_after_{};
  uint64_t armed_us_ = 0;
  bool quit_requested_ = false;
  double max_cross_check_ = 0.0;
  // Start-up: the step-0 frames, resent unchanged until the firmware answers (regenerating
  // them would consume noise draws and make the trajectory depend on the firmware's boot time).
  bool record_startup_ = true;
  std::vector<hal::CanFrame> startup_frames_;
};

bool Sim::send_frame(const hal::CanFrame& f) {
  if (record_startup_) startup_frames_.push_back(f);
  for (int i = 0; i < kSendRetries; ++i) {
    const hal::CanStatus st = bus_->send(f);
    if (st == hal::CanStatus::kOk) {
      ++frames_sent_;
      if (candump_writer_) candump_writer_->write(f, iface_);
      return true;
    }
    if (st != hal::CanStatus::kBusy) break;
  }
  ++send_failures_;
  return false;
}

template <typename M>
bool Sim::publish(const M& msg, uint8_t node, uint8_t priority, uint64_t t_us, bool droppable) {
  std::array<hal::CanFrame, 8> frames{};
  const uint32_t key = (static_cast<uint32_t>(node) << 16) | M::kDataTypeId;
  const auto n = dc::encode_message(msg, priority, node, tids_[key].next(), dc::Wire::kFd, t_us, frames);
  if (!n) {
    error_ = std::string("encode ") + M::kName + ": " + dc::encode_error_name(n.error());
    return false;
  }
  if (droppable && o_.faults.drop_probability > 0.0 && uni_(fault_rng_) < o_.faults.drop_probability) {
    ++frames_dropped_;
    return false;
  }
  for (std::size_t i = 0; i < *n; ++i) send_frame(frames[i]);
  ++sent_by_type_[M::kDataTypeId];
  return true;
}

void Sim::publish_step(uint64_t t, bool& imu_sent, bool& range_sent) {
  const RigidState& s = air_->state();
  RigidState shifted;
  const RigidState& down = sim_world_.environment ? (shifted = sim_world_.sensor_state(s), shifted) : s;
  imu_sent = range_sent = false;
  const double t_s = static_cast<double>(t) * 1e-6;
  if (o_.faults.in_burst(t_s)) {
    // Every frame lost; the lockstep clock goes on as a RawIMU of NaN samples (FaultPlan).
    dc::RawImu carrier = sensors_->imu(s);
    const float nan = std::numeric_limits<float>::quiet_NaN();
    carrier.rate_gyro_latest.fill(nan);
    carrier.accelerometer_latest.fill(nan);
    carrier.rate_gyro_integral.fill(nan);
    carrier.accelerometer_integral.fill(nan);
    carrier.integration_interval_s = nan;
    imu_sent = publish(carrier, kNodeImu, dc::kPriorityHigh, t, false);
    ++frames_lost_burst_;
    return;
  }
  const bool rc_stopped = o_.faults.rc_stop_s >= 0.0 && static_cast<double>(t) * 1e-6 >= o_.faults.rc_stop_s;
  if (t % kRcPeriodUs == 0 && !rc_stopped) {
    dc::RcInput rc;
    const auto ch = rc_channels(sticks_);
    rc.count = static_cast<uint8_t>(ch.size());
    for (std::size_t i = 0; i < ch.size(); ++i) rc.rcin[i] = ch[i];
    rc.status = dc::RcInput::kStatusQualityValid;
    rc.quality = 255;
    publish(rc, kNodeRc, dc::kPriorityMedium, t, true);
  }
  const auto stopped = [&](double at_s) { return at_s >= 0.0 && static_cast<double>(t) * 1e-6 >= at_s; };
  if (t % SensorSuite::kMagPeriodUs == 0 && !stopped(o_.faults.mag_stop_s))
    publish(sensors_->mag(s), kNodeMag, dc::kPriorityMedium, t, true);
  if (t % SensorSuite::kFlowPeriodUs == 0 && !stopped(o_.faults.flow_stop_s))
    publish(sensors_->flow(down), kNodeFlow, dc::kPriorityMedium, t, true);
  if (t % SensorSuite::kRangePeriodUs == 0 && !stopped(o_.faults.range_stop_s))
    range_sent = publish(range_faults(sensors_->range(down), t), kNodeRange, dc::kPriorityMedium, t, true);
  for (int i = 0; i < kRotorCount; ++i) {
    // Staggered by one step per ESC so the four Status frames do not burst together.
    if (t % kEscStatusPeriodUs == static_cast<uint64_t>(i + 1) * kStepUs && !stopped(o_.faults.esc_stop_s))
      publish(esc_->status(i, s), static_cast<uint8_t>(kNodeEscBase + i), dc::kPriorityLow, t, true);
  }
  if (t % kBatteryInfoPeriodUs == kBatteryInfoOffsetUs && !stopped(o_.faults.battery_stop_s))
    publish(esc_->battery_info(), kNodeBattery, dc::kPriorityLow, t, true);
  for (std::size_t i = 0; i < std::size(kSimNodes); ++i) {
    if (t % kNodeStatusPeriodUs == (i + 2) * kStepUs) {
      dc::NodeStatus ns;
      ns.uptime_sec = static_cast<uint32_t>(t / 1'000'000);
      publish(ns, kSimNodes[i], dc::kPriorityLow, t, false);
    }
  }
  if (o_.faults.malformed_per_s > 0.0) inject_malformed(t);
  const bool imu_stopped = o_.faults.imu_stop_s >= 0.0 && static_cast<double>(t) * 1e-6 >= o_.faults.imu_stop_s;
  if (!imu_stopped) {
    imu_sent = publish(gyro_faults(sensors_->imu(s), t), kNodeImu, dc::kPriorityHigh, t, true);   // RawIMU last
    if (imu_sent) {
      last_imu_sent_us_ = t;
      imu_ever_sent_ = true;
    }
  } else {
    sensors_->imu(s);   // keep integrals bounded
  }
}

dc::RangeMeasurement Sim::range_faults(dc::RangeMeasurement m, uint64_t t) {
  if (o_.faults.range_stuck_s < 0.0 || static_cast<double>(t) * 1e-6 < o_.faults.range_stuck_s) return m;
  if (!range_stuck_) range_stuck_ = m;
  dc::RangeMeasurement stuck = *range_stuck_;
  stuck.timestamp_us = m.timestamp_us;
  return stuck;
}

dc::RawImu Sim::gyro_faults(dc::RawImu m, uint64_t t) {
  const double t_s = static_cast<double>(t) * 1e-6;
  if (o_.faults.gyro_stuck_s >= 0.0 && t_s >= o_.faults.gyro_stuck_s) {
    if (!gyro_stuck_) gyro_stuck_ = m.rate_gyro_latest;
    m.rate_gyro_latest = *gyro_stuck_;
    for (std::size_t i = 0; i < 3; ++i) m.rate_gyro_integral[i] = (*gyro_stuck_)[i] * m.integration_interval_s;
  }
  if (o_.faults.gyro_noise_rad_s > 0.0) {
    std::normal_distribution<double> noise(0.0, o_.faults.gyro_noise_rad_s);
    for (std::size_t i = 0; i < 3; ++i) {
      const auto n = static_cast<float>(noise(fault_rng_));
      m.rate_gyro_latest[i] += n;
      m.rate_gyro_integral[i] += n * m.integration_interval_s;
    }
  }
  return m;
}

void Sim::inject_malformed(uint64_t t) {
  malformed_credit_ += o_.faults.malformed_per_s * 1e-3;
  while (malformed_credit_ >= 1.0) {
    malformed_credit_ -= 1.0;
    const int kind = static_cast<int>(uni_(fault_rng_) * 5.0);
    hal::CanFrame f;
    f.timestamp_us = t;
    f.fd = true;
    const uint8_t tid = static_cast<uint8_t>(uni_(fault_rng_) * 32.0) & dc::kTransferIdMask;
    switch (kind) {
      case 0:  // empty frame: no tail byte
        f.id = dc::make_message_id(dc::kPriorityMedium, dc::RawImu::kDataTypeId, kNodeFaultInjector);
        f.len = 0;
        ++malformed_["empty"];
        break;
      case 1:  // a middle frame of a transfer that never started
        f.id = dc::make_message_id(dc::kPriorityMedium, dc::MagneticFieldStrength2::kDataTypeId, kNodeFaultInjector);
        f.len = 8;
        f.data[7] = dc::make_tail(false, false, true, tid);
        ++malformed_["orphan_continuation"];
        break;
      case 2: {  // multi-frame RawIMU-sized transfer with a wrong CRC (start + end)
        f.id = dc::make_message_id(dc::kPriorityMedium, dc::RawImu::kDataTypeId, kNodeFaultInjector);
        f.len = 64;
        for (int i = 0; i < 63; ++i) f.data[i] = static_cast<uint8_t>(uni_(fault_rng_) * 256.0);
        f.data[63] = dc::make_tail(true, false, false, tid);
        send_frame(f);
        f.len = 8;
        f.data[7] = dc::make_tail(false, true, true, tid);
        ++malformed_["bad_crc"];
        break;
      }
      case 3:  // unknown data type
        f.id = dc::make_message_id(dc::kPriorityMedium, 999, kNodeFaultInjector);
        f.len = 8;
        f.data[7] = dc::make_tail(true, true, false, tid);
        ++malformed_["unknown_type"];
        break;
      default:  // a RawIMU that is far too short to decode
        f.id = dc::make_message_id(dc::kPriorityMedium, dc::RawImu::kDataTypeId, kNodeFaultInjector);
        f.len = 4;
        f.data[3] = dc::make_tail(true, true, false, tid);
        ++malformed_["truncated_raw_imu"];
        break;
    }
    send_frame(f);
  }
}

bool Sim::drain(uint64_t t) {
  bool got = false;
  hal::CanFrame f;
  for (int guard = 0; guard < 256; ++guard) {
    if (bus_->receive(f) != hal::CanStatus::kOk) break;
    ++frames_received_;
    if (candump_writer_) {
      hal::CanFrame logged = f;
      logged.timestamp_us = t;
      candump_writer_->write(logged, iface_);
    }
    const dc::CanId id = dc::parse_id(f.id);
    if (id.source_node != kNodeFlightController) continue;   // other sim nodes / injector
    dc::Transfer tr;
    const dc::RxResult r = rx_.accept(f, t, tr);
    if (r == dc::RxResult::kRejected) {
      ++rx_rejected_;
      continue;
    }
    if (r != dc::RxResult::kComplete) continue;
    const double t_s = static_cast<double>(t) * 1e-6;
    const bool lost = o_.faults.in_burst(t_s) || o_.faults.in_busoff(t_s);   // never reached the bus's nodes
    if (lost) ++fc_frames_lost_;
    if (tr.data_type_id == dc::EscRawCommand::kDataTypeId) {
      dc::EscRawCommand c;
      if (!dc::decode_transfer(tr, c)) {
        ++rx_rejected_;
        continue;
      }
      if (lost) {   // the firmware answered this step (lockstep), the ESCs never heard it
        ++commands_lost_;
        got = true;
        continue;
      }
      if (got) ++extra_commands_;
      last_cmd_ = c;
      last_cmd_us_ = t;
      have_cmd_ = true;
      got = true;
    } else if (tr.data_type_id == dc::NodeStatus::kDataTypeId && !lost) {
      dc::NodeStatus ns;
      if (dc::decode_transfer(tr, ns)) {
        ++fc_node_status_count_;
        if (ns.health != fc_health_) fc_health_changes_.push_back({t, ns.health});
        fc_health_ = ns.health;
      }
    }
  }
  if (const uint8_t dup = bus_->duplicate_node(); dup != 0 && error_.empty()) {
    // Said on the bus too (NodeStatus CRITICAL from that node): on a kernel bus, where both
    // sides refuse, the other one then sees its node ID even if it has sent nothing since.
    dc::NodeStatus ns;
    ns.uptime_sec = static_cast<uint32_t>(t / 1'000'000);
    ns.health = dc::NodeStatus::kHealthCritical;
    publish(ns, dup, dc::kPriorityLow, t, false);
    char b[240];
    std::snprintf(b, sizeof b, "node ID %u is already on the bus %s: a frame from it came from another process (two "
                  "simulators on one bus?); refusing to fly", static_cast<unsigned>(dup), o_.bus.c_str());
    error_ = b;
  }
  return got;
}

Sim::Wait Sim::wait_command(uint32_t timeout_us, uint64_t t) {
  const double deadline = wall_now() + timeout_us * 1e-6;
  for (;;) {
    if (drain(t)) return Wait::kGot;
    if (g_stop) return Wait::kStopped;
    if (!error_.empty()) return Wait::kError;
    const double left = deadline - wall_now();
    if (left <= 0) return Wait::kTimeout;
    bus_->wait_readable(static_cast<uint32_t>(std::min(left, 0.05) * 1e6) + 1);
  }
}

void Sim::physics_step() {
  const uint64_t now_us = step_ * kStepUs;
  if (o_.faults.battery_sag_s >= 0.0 && static_cast<double>(now_us) * 1e-6 >= o_.faults.battery_sag_s)
    esc_->sag_to(o_.faults.battery_sag_v_per_cell);
  if (have_cmd_) {
    // The ESCs' command timeout: no RawCommand for kCommandTimeoutUs stops the motors.
    demand_ = now_us - last_cmd_us_ > EscModel::kCommandTimeoutUs ? esc_->command_timeout() : esc_->apply(last_cmd_);
    motors_running_ = std::any_of(demand_.begin(), demand_.end(), [](double u) { return u > 0.0; });
  }
  // The firmware's command (demand_, in the CSV) and what the motors get (--fault motor-*).
  const double t_s = static_cast<double>(step_ * kStepUs) * 1e-6;
  air_->set_motor_commands(o_.faults.motors.empty() ? demand_ : apply_motor_faults(o_.faults.motors, t_s, demand_));
  if (o_.simbody_step) {
    air_->step_simbody();
  } else {
    air_->step();
  }
  ++step_;
  if (step_ % kCrossCheckEvery == 0) max_cross_check_ = std::max(max_cross_check_, air_->cross_check());
  const RigidState& s = air_->state();
  esc_->update(s, air_->rotors(), Airframe::kStepS);
  min_battery_v_ = std::min(min_battery_v_, esc_->voltage());
  if (sim_world_.environment) {
    sensors_->accumulate(sim_world_.sensor_state(s), Airframe::kStepS);
  } else {
    sensors_->accumulate(s, Airframe::kStepS);
  }
}

void Sim::after_step() {
  const RigidState& s = air_->state();
  std::optional<CollisionEvent> ev = world_.check(s);
  if (sim_world_.environment && !ev) {
    // Obstacle contact against the environment's exact shapes (what the camera renders and the
    // depth box sees): the vehicle's disc radius from the nearest surface.
    const Eigen::Vector3d pe = sim_world_.to_env(s.position_ned);
    const int k = sim_world_.environment->nearest_obstacle(pe, World::kVehicleRadiusM);
    const bool touching = k >= 0;
    if (touching && (!env_touching_ || k != env_touch_obstacle_)) {
      ev = CollisionEvent{s.time_us, s.position_ned, k, s.velocity_ned.norm()};
      world_.record(*ev);
    }
    env_touching_ = touching;
    env_touch_obstacle_ = k;
  }
  if (ev && !o_.quiet) std::fprintf(stderr, "canopy-sim: collision %s\n", ev->describe().c_str());
  for (std::size_t i = 0; i < o_.faults.motors.size(); ++i) {
    // Rotor thrust just before the fault and kMotorFaultSettleS after it (the lag settled).
    const MotorFault& mf = o_.faults.motors[i];
    const double since = static_cast<double>(s.time_us) * 1e-6 - mf.time_s;
    const double thrust = s.rotor_thrust[static_cast<std::size_t>(mf.motor - 1)];
    if (since < 0) motor_thrust_before_[i] = thrust;
    if (since <= kMotorFaultSettleS) motor_thrust_after_[i] = thrust;
  }
  const Eigen::Vector3d e = euler_zyx(s.attitude);
  const double tilt = std::acos(std::clamp((s.attitude * Eigen::Vector3d(0, 0, 1)).z(), -1.0, 1.0)) * 180.0 / 3.14159265358979;
  max_tilt_deg_ = std::max(max_tilt_deg_, tilt);
  const double t_s = static_cast<double>(s.time_us) * 1e-6;
  if (o_.faults.imu_stop_s >= 0.0 && t_s >= o_.faults.imu_stop_s) {
    max_tilt_after_fault_deg_ = std::max(max_tilt_after_fault_deg_, tilt);
    if (failsafe_response_ms_ < 0 && have_cmd_ && motors_running_) {
      const auto [lo, hi] = std::minmax_element(demand_.begin(), demand_.end());
      if (*hi - *lo < kUniformMotorsFraction) failsafe_response_ms_ = (t_s - o_.faults.imu_stop_s) * 1e3;
    }
  }
  (void)e;
  const double step_m = (s.position_ned - last_pos_).norm();
  distance_m_ += step_m;
  if (!s.on_ground) {
    distance_flown_m_ += step_m;
    airborne_us_ += kStepUs;
  }
  const bool mission_auto = mission_ && mission_->sticks().mode == FlightMode::kAuto && motors_running_;
  if (mission_auto) autonomous_us_ += kStepUs;
  // The table's distance: the network flying (the safety pilot's flights back are not its).
  if (mission_auto && !s.on_ground && !(interventions_ && interventions_->active())) autonomous_distance_m_ += step_m;
  if (interventions_) {
    const bool autonomous = interventions_->answerable(mission_auto, s.on_ground, ev.has_value());
    const std::size_t before = interventions_->events().size();
    const auto place = interventions_->update(s, autonomous, ev);
    const Intervention* iv = interventions_->events().empty() ? nullptr : &interventions_->events().back();
    if (!o_.quiet && iv != nullptr && interventions_->events().size() > before)
      std::fprintf(stderr, "canopy-sim: intervention %zu (%s) at t=%.3f s N %.2f E %.2f D %.2f: %s back to N %.2f E %.2f D %.2f (%.1f m of track), heading %.0f deg\n",
                   interventions_->events().size(), intervention_kind_name(iv->kind), static_cast<double>(iv->time_us) * 1e-6,
                   iv->position_ned.x(), iv->position_ned.y(), iv->position_ned.z(), iv->flown_back ? "flying" : "carried",
                   iv->safe_ned.x(), iv->safe_ned.y(), iv->safe_ned.z(), iv->return_m, iv->heading_rad * 180.0 / 3.14159265358979);
    if (place) {
      if (!o_.quiet && interventions_->events().size() == before)
        std::fprintf(stderr, "canopy-sim: intervention %zu: the flight back took %.1f s, carried the rest\n",
                     interventions_->events().size(), iv->return_s);
      air_->place(place->position_ned, place->attitude);
    }
  }
  last_pos_ = air_->state().position_ned;
  max_alt_m_ = std::max(max_alt_m_, -s.position_ned.z());
  if (motors_running_) armed_us_ += kStepUs;
  if (camera_ && !(o_.faults.camera_stop_s >= 0.0 && static_cast<double>(s.time_us) * 1e-6 >= o_.faults.camera_stop_s))
    camera_step();
  if (csv_ && step_ % csv_every_ == 0) write_csv_row();
}

void Sim::camera_step() {
  const RigidState& s = air_->state();
  // Called after the physics step to t_k and before the RawIMU of t_k goes out: a frame
  // published at t_k is in the slot, stamped t_k, before the firmware's step t_k can look, and
  // the firmware's SITL camera never shows it to an earlier step (camera_link's lockstep).
  if (camera_->in_flight() && s.time_us >= camera_publish_us_) {
    const std::optional<camera::AsyncRenderer::Frame> f = camera_->finish();
    if (camera_writer_.write(f->time_us, s.time_us, o_.camera_width, o_.camera_height, f->bgr) !=
        camera_link::LinkError::kNone)
      ++camera_write_errors_;
    ++camera_frames_;
  }
  if (!camera_->in_flight() && s.time_us >= camera_next_us_) {
    // Never busy here: the frame begun last was published above (latency < period).
    if (camera_->begin(sim_world_.to_env(s.position_ned), s.attitude, s.time_us) == camera::AsyncRenderer::BeginError::kNone) {
      camera_publish_us_ = s.time_us + camera_latency_us_;
      ++camera_begun_;
    }
    camera_next_us_ = static_cast<uint64_t>(std::llround(static_cast<double>(camera_begun_ + 1) * 1e6 / o_.camera_hz));
  }
}

void Sim::write_csv_row() {
  const RigidState& s = air_->state();
  const Eigen::Vector3d e = euler_zyx(s.attitude) * (180.0 / 3.14159265358979);
  std::fprintf(csv_,
               "%.3f,%.9g,%.9g,%.9g,%.9g,%.9g,%.9g,%.9g,%.9g,%.9g,%.9g,%.9g,%.9g,%.6g,%.6g,%.6g,%.6g,"
               "%.4g,%.4g,%.4g,%.4g,%.4g,%d,%s,%d",
               static_cast<double>(s.time_us) * 1e-6, s.position_ned.x(), s.position_ned.y(), s.position_ned.z(),
               s.velocity_ned.x(), s.velocity_ned.y(), s.velocity_ned.z(), e.x(), e.y(), e.z(),
               s.angular_velocity_body.x(), s.angular_velocity_body.y(), s.angular_velocity_body.z(), demand_[0],
               demand_[1], demand_[2], demand_[3], sticks_.roll, sticks_.pitch, sticks_.yaw, sticks_.throttle,
               esc_->voltage(), sticks_.arm ? 1 : 0, mode_name(sticks_.mode), s.on_ground ? 1 : 0);
  if (interventions_) std::fprintf(csv_, ",%d", interventions_->active() ? 1 : 0);
  std::fputc('\n', csv_);
}

void Sim::send_telemetry(bool force) {
  if (!pilot_) return;
  const double now = wall_now();
  if (!force && now - last_telemetry_wall_ < kTelemetryPeriodS) return;
  const double sim_s = static_cast<double>(step_) * 1e-3;
  const double wall_s = now - wall_start_;
  const RigidState& s = air_->state();
  const Eigen::Vector3d e = euler_zyx(s.attitude) * (180.0 / 3.14159265358979);
  json j;
  j["t"] = sim_s;
  j["pos"] = {s.position_ned.x(), s.position_ned.y(), s.position_ned.z()};
  j["vel"] = {s.velocity_ned.x(), s.velocity_ned.y(), s.velocity_ned.z()};
  j["euler"] = {e.x(), e.y(), e.z()};
  j["motors"] = {demand_[0], demand_[1], demand_[2], demand_[3]};
  j["armed"] = motors_running_;
  j["fc_health"] = fc_health_ == 255 ? -1 : fc_health_;
  j["mode"] = mode_name(sticks_.mode);
  j["sticks"] = {sticks_.roll, sticks_.pitch, sticks_.yaw, sticks_.throttle};
  j["arm_switch"] = sticks_.arm;
  j["rtf"] = (now - last_telemetry_wall_) > 0 && wall_s > 0 ? sim_s / wall_s : 0.0;
  j["cmd_rate_hz"] = sim_s > 0 ? static_cast<double>(commands_) / sim_s : 0.0;
  j["bus_load"] = bus_->load().load(std::max<uint64_t>(1, step_ * kStepUs));
  j["voltage"] = esc_->voltage();
  j["current"] = esc_->total_current();
  j["on_ground"] = s.on_ground;
  j["collisions"] = world_.events().size();
  if (!world_.events().empty()) j["last_collision"] = world_.events().back().describe();
  json trunks = json::array();
  for (const Cylinder& c : world_.trunks()) trunks.push_back({c.north_m, c.east_m, c.radius_m});
  j["trunks"] = trunks;
  j["speed"] = o_.pacing == Pacing::kMax ? std::string("max") : o_.pacing == Pacing::kRealtime ? std::string("1x") : std::to_string(o_.speed) + "x";
  pilot_->send(j.dump());
  last_telemetry_wall_ = now;
}

bool Sim::setup(std::string& err) {
  AirframeConfig ac;
  if (!o_.airframe_file.empty()) {
    try {
      ac = load_airframe_file(o_.airframe_file);
    } catch (const ConfigError& e) {
      err = e.what();
      return false;
    }
  }
  if (o_.wind_n != 0.0 || o_.wind_e != 0.0) ac.wind.steady_ned_m_s = {o_.wind_n, o_.wind_e, 0.0};
  if (o_.gust >= 0.0) ac.wind.gust_std_m_s = o_.gust;
  try {
    validate(ac);   // again, with the --wind / --gust overrides
    air_ = std::make_unique<Airframe>(ac, o_.seed);
  } catch (const std::exception& e) {   // ConfigError, or Simbody refusing the body it was given
    err = e.what();
    return false;
  }
  sensors_ = std::make_unique<SensorSuite>(SensorNoise{}, o_.seed * 7919u + 1u);
  esc_ = std::make_unique<EscModel>(esc_config(ac.battery));
  fault_rng_.seed(o_.seed * 104729u + 3u);
  try {
    sim_world_ = make_sim_world(o_);
  } catch (const std::invalid_argument& e) {
    err = e.what();
    return false;
  }
  world_ = sim_world_.world;
  // With --env obstacle contacts use the exact shapes (after_step); the cylinders stay for the
  // map and the intervention pilot's heading choice.
  if (sim_world_.environment) world_.set_cylinder_contacts(false);
  if (sim_world_.environment) {
    // The terrain under the physics: D_sim of the environment's ground (0 at the spawn point).
    air_->set_ground([w = &sim_world_](double n, double e) { return w->ground_d(n, e); });
    air_->reset(sim_world_.spawn_ned.x(), sim_world_.spawn_ned.y(), 0.0);
  }
  if (o_.interventions) interventions_ = std::make_unique<InterventionPilot>(sim_world_, InterventionConfig{});
  last_pos_ = air_->state().position_ned;
  if (o_.camera_width > 0) {
    if (!sim_world_.environment) {
      err = "--camera needs --env";
      return false;
    }
    camera::CameraConfig cc;
    cc.width = static_cast<int>(o_.camera_width);
    cc.height = static_cast<int>(o_.camera_height);
    if (auto msg = camera::validate(cc)) {
      err = "--camera: " + *msg;
      return false;
    }
    camera_ = std::make_unique<camera::AsyncRenderer>(cc, *sim_world_.environment);
    // Half a frame period, at most kCameraLatencyMaxUs, and at least one physics step.
    const auto period_us = static_cast<uint64_t>(std::llround(1e6 / o_.camera_hz));
    camera_latency_us_ = std::max<uint64_t>(kStepUs, std::min<uint64_t>(kCameraLatencyMaxUs, period_us / 2));
    camera_next_us_ = static_cast<uint64_t>(std::llround(1e6 / o_.camera_hz));   // first frame at 1/HZ
    const camera_link::LinkError le = camera_writer_.open(o_.camera_name.c_str(), o_.camera_width, o_.camera_height);
    if (le != camera_link::LinkError::kNone) {
      err = "--camera slot '" + o_.camera_name + "': " + camera_link::link_error_name(le);
      return false;
    }
  }
  if (!o_.mission_file.empty()) {
    const std::string text = read_file(o_.mission_file, err);
    if (!err.empty()) return false;
    MissionParse p = parse_mission(text);
    if (!p.ok()) {
      err = o_.mission_file + ": " + p.error;
      return false;
    }
    mission_ = std::make_unique<MissionRunner>(std::move(p.steps));
  }
  if (!o_.pilot_socket.empty()) {
    pilot_ = std::make_unique<PilotLink>();
    if (!pilot_->open(o_.pilot_socket, err)) return false;
  }
  auto bus = socketcan::open_bus(o_.bus);
  if (!bus) {
    err = bus.error().what();
    return false;
  }
  bus_ = *bus;
  iface_ = o_.bus.rfind("local:", 0) == 0 ? "local-" + o_.bus.substr(6) : o_.bus;
  if (!bus_->fd_enabled()) {
    err = "bus " + o_.bus + " has no CAN FD (RawIMU needs one FD frame)";
    return false;
  }
  if (!o_.candump_file.empty()) {
    candump_ = std::fopen(o_.candump_file.c_str(), "w");
    if (!candump_) {
      err = "cannot write --log-candump " + o_.candump_file + ": " + std::strerror(errno);
      return false;
    }
    candump_writer_ = std::make_unique<canlog::Writer>(candump_);
  }
  if (!o_.csv_file.empty()) {
    csv_ = std::fopen(o_.csv_file.c_str(), "w");
    if (!csv_) {
      err = "cannot write --csv " + o_.csv_file + ": " + std::strerror(errno);
      return false;
    }
    std::fprintf(csv_, "t_s,n_m,e_m,d_m,vn_m_s,ve_m_s,vd_m_s,roll_deg,pitch_deg,yaw_deg,p_rad_s,q_rad_s,r_rad_s,"
                       "m0,m1,m2,m3,stick_roll,stick_pitch,stick_yaw,stick_throttle,battery_v,arm_switch,mode,on_ground%s\n",
                 o_.interventions ? ",intervening" : "");
    csv_every_ = std::max<uint64_t>(1, static_cast<uint64_t>(std::lround(1000.0 / o_.csv_rate_hz)));
  }
  return true;
}

json Sim::summary() const {
  json j;
  const double sim_s = static_cast<double>(step_) * 1e-3;
  const double wall_s = wall_end_ - wall_start_;
  j["ok"] = error_.empty();
  if (!error_.empty()) j["error"] = error_;
  j["bus"] = bus_ ? bus_->describe() : o_.bus;
  j["seed"] = o_.seed;
  j["speed"] = o_.pacing == Pacing::kMax ? std::string("max") : o_.pacing == Pacing::kRealtime ? std::string("realtime") : std::to_string(o_.speed);
  j["sim_time_s"] = sim_s;
  j["wall_time_s"] = wall_s;
  j["real_time_factor"] = wall_s > 0 ? sim_s / wall_s : 0.0;
  j["steps"] = step_;
  if (air_) {
    const RigidState& s = air_->state();
    j["final_position_ned_m"] = {s.position_ned.x(), s.position_ned.y(), s.position_ned.z()};
    j["final_on_ground"] = s.on_ground;
  }
  j["distance_m"] = distance_m_;
  j["distance_flown_m"] = distance_flown_m_;
  j["autonomous_distance_m"] = autonomous_distance_m_;
  j["airborne_time_s"] = static_cast<double>(airborne_us_) * 1e-6;
  j["autonomous_time_s"] = static_cast<double>(autonomous_us_) * 1e-6;
  if (interventions_) {
    const InterventionConfig& c = interventions_->config();
    json evs = json::array();
    json by_kind = {{"collision", 0}, {"depth_box", 0}, {"geofence", 0}};
    for (const Intervention& iv : interventions_->events()) {
      by_kind[intervention_kind_name(iv.kind)] = by_kind[intervention_kind_name(iv.kind)].get<int>() + 1;
      const Eigen::Vector3d pe = sim_world_.to_env(iv.position_ned);
      evs.push_back({{"time_s", static_cast<double>(iv.time_us) * 1e-6}, {"kind", intervention_kind_name(iv.kind)},
                     {"position_ned_m", {iv.position_ned.x(), iv.position_ned.y(), iv.position_ned.z()}},
                     {"position_env_ned_m", {pe.x(), pe.y(), pe.z()}},
                     {"depth_box_m", iv.depth_m}, {"obstacle", iv.obstacle}, {"seen", iv.seen},
                     {"safe_ned_m", {iv.safe_ned.x(), iv.safe_ned.y(), iv.safe_ned.z()}}, {"safe_from", iv.safe_from},
                     {"heading_deg", iv.heading_rad * 180.0 / 3.14159265358979},
                     {"return", iv.flown_back ? "flown" : "carried"}, {"return_m", iv.return_m}, {"return_s", iv.return_s},
                     {"takeover_s", iv.turn_s}});
    }
    j["interventions"] = {{"count", interventions_->events().size()}, {"by_kind", by_kind},
                          {"depth_box_threshold_m", c.depth_box_m},
                          {"depth_box", {{"length_m", c.box.length_m}, {"half_width_m", c.box.half_width_m},
                                         {"half_height_m", c.box.half_height_m}}},
                          {"backoff_s", c.backoff_s}, {"events", evs}};
  }
  if (camera_) {
    j["camera"] = {{"width", o_.camera_width}, {"height", o_.camera_height}, {"rate_hz", o_.camera_hz},
                   {"slot", "/dev/shm/canopy-cam-" + o_.camera_name}, {"frames", camera_frames_},
                   {"latency_ms", static_cast<double>(camera_latency_us_) * 1e-3},
                   {"write_errors", camera_write_errors_}};
  }
  if (sim_world_.environment) {
    const env::Environment& e = *sim_world_.environment;
    j["environment"] = {{"kind", env::kind_name(e.kind())}, {"seed", e.seed()},
                        {"datum_up_m", sim_world_.datum_up_m}, {"obstacles", world_.trunks().size()},
                        {"spawn_ned_m", {sim_world_.spawn_ned.x(), sim_world_.spawn_ned.y(), sim_world_.spawn_ned.z()}}};
  }
  j["physics"] = {{"step", o_.simbody_step ? "simbody" : "lean"},
                  {"max_udot_mismatch_vs_simbody", max_cross_check_},
                  {"cross_check_every_steps", kCrossCheckEvery}};
  j["max_altitude_m"] = max_alt_m_;
  j["max_tilt_deg"] = max_tilt_deg_;
  j["armed_time_s"] = static_cast<double>(armed_us_) * 1e-6;
  j["motors_running_at_end"] = motors_running_;
  j["lockstep"] = {{"commands", commands_}, {"steps_waited", steps_waited_}, {"extra_commands", extra_commands_},
                   {"missing_during_imu_outage", timeouts_outage_}, {"timeout_ms", o_.lockstep_timeout_ms}};
  json frames = {{"sent", frames_sent_}, {"received", frames_received_}, {"dropped_by_fault", frames_dropped_},
                 {"send_failures", send_failures_}, {"rx_rejected_from_fc", rx_rejected_},
                 {"lost_by_reader", bus_ ? bus_->lost_frames() : 0}};
  json by_type = json::object();
  for (const auto& [k, v] : sent_by_type_) {
    const dc::TypeInfo* ti = dc::find_known_type(k);
    by_type[ti ? ti->name : std::to_string(k)] = v;
  }
  if (replayed_frames_ > 0) by_type["replayed_frames"] = replayed_frames_;
  frames["transfers_sent_by_type"] = by_type;
  json mal = json::object();
  uint64_t mal_total = 0;
  for (const auto& [k, v] : malformed_) {
    mal[k] = v;
    mal_total += v;
  }
  frames["malformed_injected"] = mal;
  frames["malformed_injected_total"] = mal_total;
  j["frames"] = frames;
  if (bus_) {
    const uint64_t window = std::max<uint64_t>(1, step_ * kStepUs);
    json load = json::object();
    for (const auto& e : bus_->load().entries()) {
      const dc::TypeInfo* ti = dc::find_known_type(e.data_type_id);
      load[ti ? ti->name : std::to_string(e.data_type_id)] = {
          {"frames", e.frames}, {"load_pct", 100.0 * static_cast<double>(e.wire_ns) / (static_cast<double>(window) * 1e3)}};
    }
    j["bus_load"] = {{"total_pct", 100.0 * bus_->load().load(window)},
                     {"nominal_bps", bus_->load().bitrate().nominal_bps},
                     {"data_bps", bus_->load().bitrate().data_bps},
                     {"by_type", load}};
  }
  json col = json::array();
  for (const CollisionEvent& c : world_.events())
    col.push_back({{"time_s", static_cast<double>(c.time_us) * 1e-6}, {"obstacle", c.obstacle},
                   {"position_ned_m", {c.position_ned.x(), c.position_ned.y(), c.position_ned.z()}},
                   {"speed_m_s", c.speed_m_s}, {"text", c.describe()}});
  j["collisions"] = col;
  json fc = {{"node_status_count", fc_node_status_count_}, {"health", fc_health_ == 255 ? -1 : fc_health_}};
  json hc = json::array();
  for (const auto& [t, h] : fc_health_changes_) hc.push_back({{"time_s", static_cast<double>(t) * 1e-6}, {"health", h}});
  fc["health_changes"] = hc;
  j["fc"] = fc;
  if (!o_.faults.motors.empty()) {
    json mf = json::array();
    for (std::size_t i = 0; i < o_.faults.motors.size(); ++i) {
      const MotorFault& f = o_.faults.motors[i];
      mf.push_back({{"kind", f.stuck ? "motor-stuck" : "motor-out"}, {"time_s", f.time_s}, {"motor", f.motor},
                    {"level", f.level}, {"thrust_before_n", motor_thrust_before_[i]},
                    {"thrust_after_n", motor_thrust_after_[i]}, {"after_s", kMotorFaultSettleS},
                    {"thrust_max_n", air_ ? air_->rotors().thrust_max : 0.0}});
    }
    j["motor_faults"] = mf;
  }
  if (o_.faults.sensor_stopped_by(1e300) || o_.faults.drop_probability > 0.0 || o_.faults.malformed_per_s > 0.0 ||
      o_.faults.gyro_noise_rad_s > 0.0) {
    j["faults"] = {{"imu_stop_s", o_.faults.imu_stop_s}, {"rc_stop_s", o_.faults.rc_stop_s},
                   {"mag_stop_s", o_.faults.mag_stop_s}, {"flow_stop_s", o_.faults.flow_stop_s},
                   {"range_stop_s", o_.faults.range_stop_s}, {"esc_stop_s", o_.faults.esc_stop_s},
                   {"camera_stop_s", o_.faults.camera_stop_s}, {"gyro_stuck_s", o_.faults.gyro_stuck_s},
                   {"range_stuck_s", o_.faults.range_stuck_s},
                   {"gyro_noise_rad_s", o_.faults.gyro_noise_rad_s},
                   {"drop_probability", o_.faults.drop_probability},
                   {"malformed_per_s", o_.faults.malformed_per_s},
                   {"failsafe_response_ms", failsafe_response_ms_},
                   {"max_tilt_after_imu_stop_deg", max_tilt_after_fault_deg_},
                   {"battery_sag_s", o_.faults.battery_sag_s},
                   {"battery_sag_v_per_cell", o_.faults.battery_sag_v_per_cell},
                   {"battery_stop_s", o_.faults.battery_stop_s},
                   {"burst_s", o_.faults.burst_s}, {"burst_ms", o_.faults.burst_ms},
                   {"busoff_s", o_.faults.busoff_s}, {"busoff_ms", o_.faults.busoff_ms},
                   {"fc_frames_lost", fc_frames_lost_}, {"raw_commands_lost", commands_lost_},
                   {"sim_steps_in_burst", frames_lost_burst_}};
  }
  j["battery"] = {{"voltage_end_v", esc_->voltage()}, {"voltage_min_v", min_battery_v_},
                  {"used_mah", esc_->used_ah() * 1e3}, {"state_of_charge_end", esc_->state_of_charge()},
                  {"esc_command_timeouts", esc_->timeouts()}};
  if (mission_) {
    json steps = json::array();
    for (const StepReport& r : mission_->reports()) {
      steps.push_back({{"line", r.step.line}, {"command", r.step.text}, {"op", op_name(r.step.op)},
                       {"start_s", static_cast<double>(r.start_us) * 1e-6}, {"end_s", static_cast<double>(r.end_us) * 1e-6},
                       {"completed", r.completed}, {"drift_m", r.drift_m}, {"alt_error_m", r.alt_error_m},
                       {"rise_time_s", r.rise_time_s}, {"overshoot_pct", r.overshoot_pct},
                       {"settle_time_s", r.settle_time_s}, {"disarm_time_s", r.disarm_time_s}});
    }
    const std::string failure = mission_failure();
    j["mission"] = {{"file", o_.mission_file}, {"done", mission_->done()}, {"ok", failure.empty()},
                    {"reason", failure.empty() ? std::string("every step completed") : failure}, {"steps", steps}};
  }
  return j;
}

std::string Sim::mission_failure() const {
  char b[320];
  if (!error_.empty()) return error_;
  // Causes before symptoms: the earlier of the first collision and the first failsafe no fault
  // asked for (a step that then timed out is their consequence), then a step that did not
  // complete, then steps not run.
  std::string cause;
  uint64_t cause_us = UINT64_MAX;
  if (!interventions_ && !world_.events().empty()) {
    cause = "collision " + world_.events().front().describe();
    cause_us = world_.events().front().time_us;
  }
  for (const auto& [t, h] : fc_health_changes_) {
    if (h == dc::NodeStatus::kHealthOk) continue;
    const double t_s = static_cast<double>(t) * 1e-6;
    // A sensor stop (--fault imu-stop@T, rc-stop@T, mag-, flow-, range-, esc-stop) asks for a
    // failsafe from T on, a motor fault for
    // whatever failsafe the firmware enters once it has happened.
    if (o_.faults.sensor_stopped_by(t_s)) continue;
    if (std::any_of(o_.faults.motors.begin(), o_.faults.motors.end(), [&](const MotorFault& f) { return t_s >= f.time_s; }))
      continue;
    if (t < cause_us) {
      std::snprintf(b, sizeof b, "the firmware reported a failsafe (node health %d) at t=%.3f s that no fault asked for", h, t_s);
      cause = b;
    }
    break;
  }
  if (!cause.empty()) return cause;
  for (const StepReport& r : mission_->reports()) {
    if (r.completed) continue;
    std::snprintf(b, sizeof b, "step '%s' (line %d) did not complete: gave up after %.1f s", r.step.text.c_str(),
                  r.step.line, static_cast<double>(r.end_us - r.start_us) * 1e-6);
    return b;
  }
  if (!mission_->done()) {
    const std::size_t n = mission_->reports().size();
    std::snprintf(b, sizeof b, "%s after %zu of %zu steps (%.3f s simulated)",
                  g_stop ? "interrupted" : quit_requested_ ? "the pilot quit" : "--duration reached", n,
                  mission_->step_count(), static_cast<double>(step_) * 1e-3);
    return b;
  }
  return {};
}

int Sim::finish(int rc) {
  wall_end_ = wall_now();
  if (camera_) {
    (void)camera_->finish();   // a frame still in flight is dropped, the thread joined
    camera_writer_.unlink();
  }
  if (csv_) std::fclose(csv_);
  csv_ = nullptr;
  if (candump_) std::fclose(candump_);
  candump_ = nullptr;
  const json j = summary();
  if (!o_.json_file.empty()) {
    std::ofstream f(o_.json_file);
    f << j.dump(2) << "\n";
    if (!f) {
      std::fprintf(stderr, "canopy-sim: error: cannot write --json %s\n", o_.json_file.c_str());
      if (rc == 0) rc = 1;
    }
  }
  if (!o_.quiet || rc != 0) {
    std::fprintf(stderr, "canopy-sim: %s after %.3f s simulated in %.3f s wall (%.1fx), %llu RawCommands%s%s\n",
                 rc == 0 ? "done" : "stopped", static_cast<double>(step_) * 1e-3, wall_end_ - wall_start_,
                 j.value("real_time_factor", 0.0), static_cast<unsigned long long>(commands_),
                 error_.empty() ? "" : ": ", error_.c_str());
  }
  return rc;
}

int Sim::run() {
  std::string err;
  if (!setup(err)) {
    std::fprintf(stderr, "canopy-sim: error: %s\n", err.c_str());
    return 2;
  }
  if (!o_.quiet) std::fprintf(stderr, "canopy-sim: bus %s, seed %llu, speed %s\n", bus_->describe(),
                              static_cast<unsigned long long>(o_.seed),
                              o_.pacing == Pacing::kMax ? "max" : std::to_string(o_.speed).c_str());
  if (!o_.replay_file.empty()) return run_replay();
  wall_start_ = wall_now();
  const uint64_t end_step = o_.duration_s > 0 ? static_cast<uint64_t>(std::llround(o_.duration_s * 1000.0)) : UINT64_MAX;
  while (step_ < end_step && !g_stop && !quit_requested_) {
    const uint64_t t = step_ * kStepUs;
    const RigidState& s = air_->state();
    if (mission_) {
      sticks_ = mission_->update(s, motors_running_);
      if (mission_->done() && o_.duration_s <= 0) break;
    }
    if (pilot_) {
      std::string cmd;
      pilot_->poll(sticks_, quit_requested_, cmd);
    }
    if (interventions_) interventions_->override_sticks(s, sticks_);
    if (drain(t)) ++extra_commands_;   // a command nobody asked for: counted, not applied twice
    bool imu_sent = false, range_sent = false;
    publish_step(t, imu_sent, range_sent);
    record_startup_ = false;
    if (!error_.empty()) return finish(1);
    const bool outage = !imu_sent && range_sent && imu_ever_sent_ && t - last_imu_sent_us_ > kImuOutageClockUs &&
                        o_.faults.imu_stop_s >= 0.0;
    if (imu_sent || outage) {
      ++steps_waited_;
      Wait w = Wait::kTimeout;
      if (!got_command_) {
        // Start-up: the firmware may still be booting; republish this step until it answers.
        const double give_up = wall_now() + o_.start_timeout_s;
        while ((w = wait_command(kStartRepublishUs, t)) == Wait::kTimeout && wall_now() < give_up) {
          for (const hal::CanFrame& f : startup_frames_) send_frame(f);
        }
        if (w == Wait::kGot) {
          got_command_ = true;
          const double until = wall_now() + kStartDrainUs * 1e-6;
          while (wall_now() < until) {   // answers to the republished copies
            drain(t);
            bus_->wait_readable(1000);
          }
          wall_start_ = wall_now();
        } else if (w == Wait::kError) {
          return finish(1);
        } else if (w == Wait::kTimeout) {
          char b[200];
          std::snprintf(b, sizeof b, "no ESC RawCommand from the firmware (node 1) within %.1f s of start: is canopy-fw running on %s?",
                        o_.start_timeout_s, o_.bus.c_str());
          error_ = b;
          return finish(1);
        }
      } else {
        w = wait_command(outage ? std::min(kOutageReplyTimeoutUs, o_.lockstep_timeout_ms * 1000u) : o_.lockstep_timeout_ms * 1000u, t);
      }
      if (w == Wait::kStopped) break;
      if (w == Wait::kError) return finish(1);
      if (w == Wait::kGot) {
        ++commands_;
      } else if (outage) {
        ++timeouts_outage_;
      } else {
        char b[200];
        std::snprintf(b, sizeof b, "lockstep timeout: no ESC RawCommand from node 1 within %u ms after RawIMU t=%.3f s",
                      o_.lockstep_timeout_ms, static_cast<double>(t) * 1e-6);
        error_ = b;
        return finish(1);
      }
    }
    physics_step();
    after_step();
    send_telemetry(false);
    if (o_.pacing != Pacing::kMax) sleep_until_wall(wall_start_ + static_cast<double>(step_) * 1e-3 / o_.speed);
  }
  send_telemetry(true);
  if (mission_ && !mission_->done() && o_.duration_s > 0 && !g_stop && !quit_requested_) {
    // Duration reached before the mission ended: not an error, but said.
    if (!o_.quiet) std::fprintf(stderr, "canopy-sim: --duration reached before the mission ended\n");
  }
  return finish(0);
}

int Sim::run_replay() {
  std::FILE* f = std::fopen(o_.replay_file.c_str(), "r");
  if (!f) {
    std::fprintf(stderr, "canopy-sim: error: cannot open --replay %s: %s\n", o_.replay_file.c_str(), std::strerror(errno));
    return 2;
  }
  canlog::Reader reader(f);
  canlog::Record rec;
  wall_start_ = wall_now();
  uint64_t first_us = UINT64_MAX;
  uint64_t replayed = 0;
  int rc = 0;
  for (;;) {
    const auto next = reader.next(rec);
    if (!next) {
      char b[200];
      std::snprintf(b, sizeof b, "%s: line %zu: %s", o_.replay_file.c_str(), next.error().line,
                    canlog::parse_reason_name(next.error().reason));
      error_ = b;
      rc = 2;
      break;
    }
    if (!*next || g_stop) break;
    const dc::CanId id = dc::parse_id(rec.frame.id);
    if (id.source_node == kNodeFlightController) continue;   // the live firmware answers instead
    if (first_us == UINT64_MAX) first_us = rec.frame.timestamp_us;
    const uint64_t rel = rec.frame.timestamp_us - first_us;
    if (o_.pacing != Pacing::kMax) sleep_until_wall(wall_start_ + static_cast<double>(rel) * 1e-6 / o_.speed);
    step_ = rel / kStepUs;
    send_frame(rec.frame);
    ++replayed;
    const dc::Tail tail = dc::parse_tail(rec.frame.len > 0 ? rec.frame.data[rec.frame.len - 1] : 0);
    if (id.data_type_id == dc::RawImu::kDataTypeId && id.source_node == kNodeImu && tail.end) {
      const Wait w = wait_command(got_command_ ? o_.lockstep_timeout_ms * 1000u : static_cast<uint32_t>(o_.start_timeout_s * 1e6), rel);
      if (w == Wait::kGot) {
        got_command_ = true;
        ++commands_;
      } else if (w == Wait::kTimeout) {
        char b[200];
        std::snprintf(b, sizeof b, "replay lockstep timeout: no RawCommand from node 1 after RawIMU at log t=%.3f s",
                      static_cast<double>(rel) * 1e-6);
        error_ = b;
        rc = 1;
        break;
      } else {
        if (w == Wait::kError) rc = 1;
        break;
      }
    }
  }
  std::fclose(f);
  replayed_frames_ = replayed;
  return finish(rc);
}

}  // namespace

std::array<double, kRotorCount> apply_motor_faults(const std::vector<MotorFault>& faults, double t_s,
                                                   const std::array<double, kRotorCount>& commanded) {
  std::array<double, kRotorCount> out = commanded;
  for (const MotorFault& f : faults) {
    if (t_s >= f.time_s && f.motor >= 1 && f.motor <= kRotorCount)
      out[static_cast<std::size_t>(f.motor - 1)] = f.stuck ? f.level : 0.0;
  }
  return out;
}

RigidState SimWorld::sensor_state(const RigidState& s) const {
  RigidState out = s;
  if (!environment) return out;
  const double height_agl = datum_up_m - environment->ground_height(s.position_ned.x(), s.position_ned.y()) -
                            s.position_ned.z();
  out.position_ned.z() = -height_agl;
  return out;
}

SimWorld make_sim_world(const SimOptions& o) {
  SimWorld w;
  if (o.env.empty()) {
    w.world = o.obstacles ? World::default_forest() : World();
    return w;
  }
  std::string why;
  const std::optional<env::Spec> spec = env::parse_spec(o.env, &why);
  if (!spec) throw std::invalid_argument("--env " + why);
  auto e = std::make_shared<const env::Environment>(env::Environment::generate(*spec, o.env_seed));
  const Eigen::Vector3d spawn_env = e->spawn_ned();
  w.datum_up_m = -spawn_env.z();
  w.spawn_ned = {spawn_env.x(), spawn_env.y(), 0.0};
  std::vector<Cylinder> cylinders = e->to_world().trunks();
  for (Cylinder& c : cylinders) c.height_m -= w.datum_up_m;   // top altitude above the sim's D = 0
  w.world = World(std::move(cylinders));
  w.environment = std::move(e);
  return w;
}

int run_simulator(const SimOptions& options) {
  struct sigaction sa{};
  sa.sa_handler = on_signal;
  sigemptyset(&sa.sa_mask);
  sigaction(SIGINT, &sa, nullptr);
  sigaction(SIGTERM, &sa, nullptr);
  signal(SIGPIPE, SIG_IGN);
  // Nothing that reaches here may abort the process: an exception is a run error with its text.
  try {
    Sim sim(options);
    return sim.run();
  } catch (const std::exception& e) {
    std::fprintf(stderr, "canopy-sim: error: %s\n", e.what());
    return 1;
  }
}

}  // namespace canopy::sitl

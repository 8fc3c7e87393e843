// bus_exchange: two processes exchange DroneCAN traffic over a bus in the SITL lockstep pattern,
// a capture is taken, and the capture is decoded and checked.
//
//   bus_exchange --bus vcan0 --capture FILE [--steps N]     (inside scripts/uml-vcan)
//   bus_exchange --bus local:NAME --capture FILE [--steps N] (userspace bus, host)
//   bus_exchange --verify FILE [--steps N]                   (check an existing capture)
//
// "sim" (child process) plays the sensor nodes of the SITL bus (IMU 10, mag 11, range 12, flow
// 13, RC 14, ESCs 20..23): per 1 ms step it publishes what is due (mag 100 Hz, range/flow/RC
// 50 Hz, ESC Status 50 Hz per ESC as classic multi-frame transfers, NodeStatus 1 Hz per node)
// with RawIMU last, then waits for the ESC RawCommand (timeout reported). "fc" (parent, node 1)
// answers every RawIMU with a RawCommand and sends its NodeStatus at 1 Hz. On vcan the capture
// is made by can-utils' `candump -L`; on a local bus by a monitor thread with canlog::Writer.
// The check decodes the capture with drivers/canlog + firmware/dronecan and asserts types,
// counts, rates in simulated time, lockstep order, valid CRCs/toggles and the bus load budget.
// Exit 0 on success; otherwise the failing check is printed.
#include <signal.h>
#include <sys/stat.h>
#include <sys/wait.h>
#include <unistd.h>

#include <atomic>
#include <chrono>
#include <cstdio>
#include <cstdlib>
#include <cstring>
#include <map>
#include <string>
#include <thread>
#include <vector>

#include "drivers/canlog/canlog.hpp"
#include "drivers/socketcan/socketcan.hpp"
#include "firmware/dronecan/dronecan.hpp"

namespace dc = canopy::dronecan;
namespace sc = canopy::socketcan;
namespace cl = canopy::canlog;
using canopy::hal::CanFrame;
using canopy::hal::CanStatus;

namespace {

sc::BusOptions g_options = [] {  // --spin-us; a large ring so a starved monitor never laps
  sc::BusOptions o;
  o.local_capacity = 1u << 16;
  return o;
}();

constexpr uint64_t kStepUs = 1000;                 // 1 kHz lockstep
constexpr uint8_t kFcNode = 1;
constexpr uint8_t kImuNode = 10, kMagNode = 11, kRangeNode = 12, kFlowNode = 13, kRcNode = 14;
constexpr uint8_t kEscNode0 = 20;
constexpr int kEscCount = 4;
constexpr int kMagDivider = 10, kSlowDivider = 20, kStatusDivider = 1000;
constexpr uint32_t kReplyTimeoutUs = 1'000'000;
constexpr uint32_t kFcIdleTimeoutUs = 5'000'000;
constexpr double kLoadBudget = 0.60;

uint64_t ceil_div(uint64_t a, uint64_t b) { return (a + b - 1) / b; }

constexpr uint64_t kEscStatusClassicFrames = 3;   // 14-byte payload + CRC over classic frames
constexpr uint64_t kNodes = 10;                    // 9 simulated nodes + the fc

// Frames the exchange puts on the bus for `steps` steps (every other message is one FD frame).
uint64_t expected_frames(int steps) {
  const uint64_t n = static_cast<uint64_t>(steps);
  return 2 * n                                                        // RawIMU + RawCommand
         + ceil_div(n, kMagDivider)                                   // mag
         + 3 * ceil_div(n, kSlowDivider)                              // range, flow, RC
         + kEscCount * kEscStatusClassicFrames * ceil_div(n, kSlowDivider)
         + kNodes * ceil_div(n, kStatusDivider);                      // NodeStatus
}

bool send_all(sc::Bus& bus, const std::vector<CanFrame>& frames) {
  std::size_t done = 0;
  for (int tries = 0; done < frames.size() && tries < 1000; ++tries) {
    done += bus.send_many(std::span<const CanFrame>(frames).subspan(done));
    if (done < frames.size()) ::usleep(50);   // TX queue full: let it drain
  }
  if (done < frames.size()) {
    std::fprintf(stderr, "send failed after %zu of %zu frames\n", done, frames.size());
    return false;
  }
  return true;
}

// Appends one transfer's frames to `step`; a whole lockstep step goes out in one send_many()
// (one sendmmsg syscall on SocketCAN), RawIMU last.
template <typename M>
bool publish(std::vector<CanFrame>& step, const M& msg, uint8_t node, dc::TransferIdCounter& tid, dc::Wire wire,
             uint64_t t) {
  std::array<CanFrame, dc::kMaxFramesPerTransfer> frames{};
  auto n = dc::encode_message(msg, dc::kPriorityHigh, node, tid.next(), wire, t, frames);
  if (!n) return false;
  step.insert(step.end(), frames.begin(), frames.begin() + static_cast<std::ptrdiff_t>(*n));
  return true;
}

// Raw CAN sockets bound to `iface` (lines of /proc/net/can/rcvlist_all); -1 if unreadable.
int count_can_receivers(const std::string& iface) {
  std::FILE* f = std::fopen("/proc/net/can/rcvlist_all", "r");
  if (f == nullptr) return -1;
  int n = 0;
  char line[256];
  while (std::fgets(line, sizeof line, f) != nullptr) {
    const char* p = line;
    while (*p == ' ') ++p;
    const std::size_t len = std::strlen(p);
    if (std::strncmp(p, iface.c_str(), iface.size()) == 0 && p[iface.size()] == ' ' && len >= 4 &&
        std::strstr(p, " raw") != nullptr) {
      ++n;
    }
  }
  std::fclose(f);
  return n;
}

// ---- sim: the sensor and ESC nodes ---------------------------------------------------------
int run_sim(const std::string& spec, int steps) {
  auto opened = sc::open_bus(spec, g_options);
  if (!opened) {
    std::fprintf(stderr, "sim: %s\n", opened.error().what());
    return 1;
  }
  sc::Bus& bus = **opened;
  dc::Reassembler rx;
  dc::TransferIdCounter t_imu, t_mag, t_range, t_flow, t_rc, t_esc[kEscCount], t_ns[9];
  const uint8_t nodes[9] = {kImuNode, kMagNode, kRangeNode, kFlowNode, kRcNode, 20, 21, 22, 23};
  const dc::Wire fd = dc::Wire::kFd;
  std::vector<CanFrame> step;
  step.reserve(64);
  for (int k = 0; k < steps; ++k) {
    const uint64_t t = kStepUs * static_cast<uint64_t>(k + 1);
    bool ok = true;
    step.clear();
    if (k % kStatusDivider == 0) {
      for (int i = 0; i < 9; ++i) {
        dc::NodeStatus ns;
        ns.uptime_sec = static_cast<uint32_t>(t / 1'000'000);
        ok &= publish(step, ns, nodes[i], t_ns[i], fd, t);
      }
    }
    if (k % kMagDivider == 0) {
      dc::MagneticFieldStrength2 mag;
      mag.magnetic_field_ga = {0.2f, 0.01f, 0.45f};
      ok &= publish(step, mag, kMagNode, t_mag, fd, t);
    }
    if (k % kSlowDivider == 0) {
      dc::RangeMeasurement r;
      r.timestamp_us = t;
      r.sensor_type = dc::RangeMeasurement::kSensorLidar;
      r.reading_type = dc::RangeMeasurement::kReadingValid;
      r.range = 1.5f;
      ok &= publish(step, r, kRangeNode, t_range, fd, t);
      dc::FlowMeasurement fl;
      fl.integration_interval = 0.02f;
      fl.quality = 200;
      ok &= publish(step, fl, kFlowNode, t_flow, fd, t);
      dc::RcInput rc;
      rc.status = dc::RcInput::kStatusQualityValid;
      rc.count = 6;
      rc.rcin = {1500, 1500, 1000, 1500, 1000, 1250};
      ok &= publish(step, rc, kRcNode, t_rc, fd, t);
      for (int e = 0; e < kEscCount; ++e) {  // classic CAN multi-frame: exercises toggles + CRC
        dc::EscStatus st;
        st.esc_index = static_cast<uint8_t>(e);
        st.voltage = 16.0f;
        st.rpm = 1000 * e;
        ok &= publish(step, st, static_cast<uint8_t>(kEscNode0 + e), t_esc[e], dc::Wire::kClassic, t);
      }
    }
    dc::RawImu imu;  // last: its timestamp is t_k
    imu.timestamp_us = t;
    imu.integration_interval_s = 0.001f;
    imu.accelerometer_latest = {0.0f, 0.0f, -9.81f};
    ok &= publish(step, imu, kImuNode, t_imu, fd, t);
    ok = ok && send_all(bus, step);
    if (!ok) {
      std::fprintf(stderr, "sim: sending step %d failed\n", k);
      return 1;
    }
    bool replied = false;
    for (int guard = 0; guard < 1000 && !replied; ++guard) {
      if (!bus.wait_readable(kReplyTimeoutUs)) {
        std::fprintf(stderr, "sim: no ESC RawCommand for step %d within %u us (lockstep timeout)\n", k,
                     kReplyTimeoutUs);
        return 1;
      }
      CanFrame f;
      while (bus.receive(f) == CanStatus::kOk) {
        dc::Transfer tr;
        if (rx.accept(f, f.timestamp_us, tr) == dc::RxResult::kComplete &&
            tr.data_type_id == dc::EscRawCommand::kDataTypeId) {
          replied = true;
        }
      }
    }
    if (!replied) {
      std::fprintf(stderr, "sim: step %d: traffic but no RawCommand\n", k);
      return 1;
    }
  }
  return 0;
}

// ---- fc: the flight controller node --------------------------------------------------------
int run_fc(sc::Bus& bus, int steps) {
  dc::Reassembler rx;
  dc::TransferIdCounter t_cmd, t_ns;
  std::vector<CanFrame> out;
  int imu_seen = 0;
  while (imu_seen < steps) {
    if (!bus.wait_readable(kFcIdleTimeoutUs)) {
      std::fprintf(stderr, "fc: no traffic for %u us after %d RawIMU\n", kFcIdleTimeoutUs, imu_seen);
      return 1;
    }
    CanFrame f;
    while (bus.receive(f) == CanStatus::kOk) {
      dc::Transfer tr;
      if (rx.accept(f, f.timestamp_us, tr) != dc::RxResult::kComplete) continue;
      if (tr.data_type_id != dc::RawImu::kDataTypeId) continue;
      dc::RawImu imu;
      if (!dc::decode_transfer(tr, imu)) {
        std::fprintf(stderr, "fc: RawIMU did not decode\n");
        return 1;
      }
      if (imu_seen % kStatusDivider == 0) {
        dc::NodeStatus ns;
        ns.uptime_sec = static_cast<uint32_t>(imu.timestamp_us / 1'000'000);
        if (!publish(out, ns, kFcNode, t_ns, dc::Wire::kFd, imu.timestamp_us)) return 1;
      }
      dc::EscRawCommand cmd;
      cmd.count = kEscCount;
      for (int e = 0; e < kEscCount; ++e) cmd.cmd[e] = static_cast<int16_t>((imu_seen + 1000 * e) % 8192);
      if (!publish(out, cmd, kFcNode, t_cmd, dc::Wire::kFd, imu.timestamp_us)) return 1;
      if (!send_all(bus, out)) return 1;
      out.clear();
      ++imu_seen;
    }
  }
  std::array<char, 512> line{};
  dc::format_stats(rx.stats(), line);
  std::printf("fc: rx %s\n", line.data());
  return 0;
}

// ---- verification --------------------------------------------------------------------------
int fail_check(const char* what) {
  std::printf("CHECK FAILED: %s\n", what);
  return 1;
}

int verify(const std::string& path, int steps) {
  std::FILE* f = std::fopen(path.c_str(), "r");
  if (f == nullptr) {
    std::printf("CHECK FAILED: cannot open capture %s\n", path.c_str());
    return 1;
  }
  cl::Reader reader(f);
  dc::Reassembler rx;
  rx.set_transfer_timeout_us(2'000'000);
  sc::BusLoad load;
  load.set_bitrate(sc::Bitrate{1'000'000, 5'000'000});
  std::map<uint16_t, uint64_t> transfers;
  std::map<uint16_t, uint64_t> decode_errors;
  uint64_t frames = 0, fd_frames = 0, classic_frames = 0;
  uint64_t first_ts = 0, last_ts = 0;
  uint64_t prev_imu_ts = 0, imu_spacing_errors = 0, lockstep_errors = 0;
  int cmds_since_imu = -1;
  cl::Record rec;
  while (true) {
    auto got = reader.next(rec);
    if (!got) {
      std::printf("CHECK FAILED: capture line %zu: %s\n", got.error().line, cl::parse_reason_name(got.error().reason));
      std::fclose(f);
      return 1;
    }
    if (!*got) break;
    ++frames;
    (rec.frame.fd ? fd_frames : classic_frames)++;
    if (first_ts == 0) first_ts = rec.frame.timestamp_us;
    last_ts = rec.frame.timestamp_us;
    load.record(rec.frame);
    dc::Transfer tr;
    if (rx.accept(rec.frame, rec.frame.timestamp_us, tr) != dc::RxResult::kComplete) continue;
    ++transfers[tr.data_type_id];
    bool ok = true;
    switch (tr.data_type_id) {
      case dc::RawImu::kDataTypeId: {
        dc::RawImu m;
        ok = dc::decode_transfer(tr, m).has_value();
        if (ok && prev_imu_ts != 0 && m.timestamp_us - prev_imu_ts != kStepUs) ++imu_spacing_errors;
        if (prev_imu_ts != 0 && cmds_since_imu != 1) ++lockstep_errors;  // previous step's reply
        prev_imu_ts = m.timestamp_us;
        cmds_since_imu = 0;
        break;
      }
      case dc::EscRawCommand::kDataTypeId: {
        dc::EscRawCommand m;
        ok = dc::decode_transfer(tr, m).has_value() && m.count == kEscCount;
        if (cmds_since_imu >= 0) ++cmds_since_imu;
        break;
      }
      case dc::MagneticFieldStrength2::kDataTypeId: { dc::MagneticFieldStrength2 m; ok = dc::decode_transfer(tr, m).has_value(); break; }
      case dc::RangeMeasurement::kDataTypeId: { dc::RangeMeasurement m; ok = dc::decode_transfer(tr, m).has_value() && m.range == 1.5f; break; }
      case dc::FlowMeasurement::kDataTypeId: { dc::FlowMeasurement m; ok = dc::decode_transfer(tr, m).has_value() && m.quality == 200; break; }
      case dc::RcInput::kDataTypeId: { dc::RcInput m; ok = dc::decode_transfer(tr, m).has_value() && m.count == 6 && m.rcin[2] == 1000; break; }
      case dc::EscStatus::kDataTypeId: { dc::EscStatus m; ok = dc::decode_transfer(tr, m).has_value() && m.voltage == 16.0f; break; }
      case dc::NodeStatus::kDataTypeId: { dc::NodeStatus m; ok = dc::decode_transfer(tr, m).has_value(); break; }
      default: break;
    }
    if (!ok) ++decode_errors[tr.data_type_id];
  }
  std::fclose(f);
  // The last IMU must also have been answered; the "!= 0" rule above checks each earlier one.
  // (cmds_since_imu counts RawCommands after the latest IMU; 1 is expected.)
  if (cmds_since_imu != 1) ++lockstep_errors;

  std::array<char, 512> line{};
  dc::format_stats(rx.stats(), line);
  std::printf("capture %s: %llu frames (%llu FD, %llu classic), %.3f s wall\n", path.c_str(),
              static_cast<unsigned long long>(frames), static_cast<unsigned long long>(fd_frames),
              static_cast<unsigned long long>(classic_frames), static_cast<double>(last_ts - first_ts) / 1e6);
  std::printf("decoder: %s\n", line.data());
  const double sim_s = static_cast<double>(steps) * static_cast<double>(kStepUs) / 1e6;
  const double wall_s = static_cast<double>(last_ts - first_ts) / 1e6;
  const uint64_t n = static_cast<uint64_t>(steps);
  struct Expect {
    uint16_t dtid;
    const char* name;
    uint64_t count;
  };
  const Expect expect[] = {
      {dc::RawImu::kDataTypeId, "RawIMU", n},
      {dc::EscRawCommand::kDataTypeId, "esc.RawCommand", n},
      {dc::MagneticFieldStrength2::kDataTypeId, "MagneticFieldStrength2", ceil_div(n, kMagDivider)},
      {dc::RangeMeasurement::kDataTypeId, "range_sensor.Measurement", ceil_div(n, kSlowDivider)},
      {dc::FlowMeasurement::kDataTypeId, "flow.Measurement", ceil_div(n, kSlowDivider)},
      {dc::RcInput::kDataTypeId, "rc.RCInput", ceil_div(n, kSlowDivider)},
      {dc::EscStatus::kDataTypeId, "esc.Status", kEscCount * ceil_div(n, kSlowDivider)},
      {dc::NodeStatus::kDataTypeId, "NodeStatus", 10 * ceil_div(n, kStatusDivider)},
  };
  int failures = 0;
  std::printf("%-26s %8s %8s %10s %10s\n", "type", "count", "expect", "Hz (sim)", "Hz (wall)");
  for (const Expect& e : expect) {
    const uint64_t got = transfers[e.dtid];
    std::printf("%-26s %8llu %8llu %10.1f %10.1f\n", e.name, static_cast<unsigned long long>(got),
                static_cast<unsigned long long>(e.count), static_cast<double>(got) / sim_s,
                wall_s > 0 ? static_cast<double>(got) / wall_s : 0.0);
    if (got != e.count) {
      std::printf("CHECK FAILED: %s: %llu transfers, expected %llu\n", e.name, static_cast<unsigned long long>(got),
                  static_cast<unsigned long long>(e.count));
      ++failures;
    }
    if (decode_errors[e.dtid] != 0) {
      std::printf("CHECK FAILED: %s: %llu transfers did not decode\n", e.name,
                  static_cast<unsigned long long>(decode_errors[e.dtid]));
      ++failures;
    }
  }
  for (const auto& [dtid, count] : transfers) {
    if (dc::find_known_type(dtid) == nullptr) {
      std::printf("CHECK FAILED: unexpected data type %u (%llu transfers)\n", dtid, static_cast<unsigned long long>(count));
      ++failures;
    }
  }
  if (rx.stats().total_rejected() != 0) failures += fail_check("frames rejected (CRC, toggle, length, ...) — see decoder line");
  if (rx.stats().multi_frame_transfers.value < kEscCount * ceil_div(n, kSlowDivider)) {
    failures += fail_check("fewer multi-frame transfers than ESC Status messages");
  }
  if (fd_frames == 0 || classic_frames == 0) failures += fail_check("capture lacks CAN FD or classic frames");
  if (frames != expected_frames(steps)) {
    std::printf("CHECK FAILED: capture has %llu frames, the exchange sends %llu\n",
                static_cast<unsigned long long>(frames), static_cast<unsigned long long>(expected_frames(steps)));
    ++failures;
  }
  if (imu_spacing_errors != 0) failures += fail_check("RawIMU timestamps not 1 ms apart");
  if (lockstep_errors != 0) failures += fail_check("not exactly one RawCommand after each RawIMU");
  // Bus load in simulated time (what a 1 kHz vehicle bus would carry).
  std::array<char, 2048> table{};
  load.format(static_cast<uint64_t>(sim_s * 1e6), table);
  std::printf("%s", table.data());
  const double l = load.load(static_cast<uint64_t>(sim_s * 1e6));
  if (l >= kLoadBudget) failures += fail_check("bus load at 1 Mbit/s nominal + 5 Mbit/s data is over 60 %");
  std::printf("%s\n", failures == 0 ? "BUS CHECK PASSED" : "BUS CHECK FAILED");
  return failures == 0 ? 0 : 1;
}

// Monitor for the local bus: writes every frame it sees as a candump -L line.
void monitor(sc::Bus& bus, const std::string& path, const std::string& iface, std::atomic<bool>& stop,
             std::atomic<bool>& ok) {
  std::FILE* f = std::fopen(path.c_str(), "w");
  if (f == nullptr) {
    ok = false;
    return;
  }
  cl::Writer w(f);
  const auto t0 = std::chrono::system_clock::now().time_since_epoch();
  const uint64_t base = static_cast<uint64_t>(std::chrono::duration_cast<std::chrono::microseconds>(t0).count());
  const uint64_t mono0 = [] {
    timespec ts{};
    clock_gettime(CLOCK_MONOTONIC, &ts);
    return static_cast<uint64_t>(ts.tv_sec) * 1'000'000 + static_cast<uint64_t>(ts.tv_nsec) / 1000;
  }();
  while (true) {
    const bool stopping = stop.load();
    bus.wait_readable(10'000);
    CanFrame fr;
    while (bus.receive(fr) == CanStatus::kOk) {
      fr.timestamp_us = base + (fr.timestamp_us - mono0);
      if (!w.write(fr, iface)) ok = false;
    }
    if (stopping) break;
  }
  if (bus.lost_frames() != 0) {
    std::fprintf(stderr, "monitor: lost %llu frames\n", static_cast<unsigned long long>(bus.lost_frames()));
    ok = false;
  }
  std::fclose(f);
}

}  // namespace

int main(int argc, char** argv) {
  std::string spec, capture, verify_path;
  int steps = 2000;
  for (int i = 1; i < argc; ++i) {
    const std::string a = argv[i];
    auto value = [&](const char* name) -> std::string {
      if (i + 1 >= argc) {
        std::fprintf(stderr, "bus_exchange: %s needs a value\n", name);
        std::exit(2);
      }
      return argv[++i];
    };
    if (a == "--bus") spec = value("--bus");
    else if (a == "--capture") capture = value("--capture");
    else if (a == "--verify") verify_path = value("--verify");
    else if (a == "--steps") steps = std::atoi(value("--steps").c_str());
    else if (a == "--spin-us") g_options.spin_us = static_cast<uint32_t>(std::atoi(value("--spin-us").c_str()));
    else {
      std::fprintf(stderr, "bus_exchange: unknown argument '%s'\n", a.c_str());
      return 2;
    }
  }
  if (steps <= 0 || steps > 1'000'000) {
    std::fprintf(stderr, "bus_exchange: --steps must be 1..1000000\n");
    return 2;
  }
  if (!verify_path.empty()) return verify(verify_path, steps);
  if (spec.empty() || capture.empty()) {
    std::fprintf(stderr, "usage: bus_exchange --bus SPEC --capture FILE [--steps N] | --verify FILE\n");
    return 2;
  }
  auto opened = sc::open_bus(spec, g_options);
  if (!opened) {
    std::fprintf(stderr, "bus_exchange: %s\n", opened.error().what());
    return 1;
  }
  sc::BusHandle fc_bus = *opened;
  std::printf("bus: %s\n", fc_bus->describe());
  std::fflush(stdout);
  const bool local = spec.rfind("local:", 0) == 0;

  // Fork the sim first (while this process has one thread); it waits on a pipe until the
  // capture is running.
  int go[2];
  if (::pipe(go) != 0) return 1;
  const pid_t sim = ::fork();
  if (sim == 0) {
    fc_bus.reset();
    ::close(go[1]);
    char c = 0;
    if (::read(go[0], &c, 1) != 1) ::_exit(3);
    ::_exit(run_sim(spec, steps));
  }
  ::close(go[0]);

  pid_t candump = -1;
  std::atomic<bool> stop{false}, mon_ok{true};
  std::thread mon;
  sc::BusHandle mon_bus;
  if (local) {
    auto m = sc::open_bus(spec, g_options);
    if (!m) return 1;
    mon_bus = *m;
    mon = std::thread(monitor, std::ref(*mon_bus), capture, spec.substr(6), std::ref(stop), std::ref(mon_ok));
  } else {
    const int before = count_can_receivers(spec);  // counted before candump exists
    candump = ::fork();
    if (candump == 0) {
      std::FILE* out = std::freopen(capture.c_str(), "w", stdout);
      if (out == nullptr) ::_exit(126);
      // -r: a 16 MiB socket buffer so a starved candump never drops frames (root uses
      // SO_RCVBUFFORCE; inside UML we are root).
      const std::string count = std::to_string(expected_frames(steps));
      ::execlp("candump", "candump", "-L", "-r", "16777216", "-n", count.c_str(), spec.c_str(),
               static_cast<char*>(nullptr));
      std::perror("bus_exchange: exec candump (apt-get install can-utils)");
      ::_exit(127);
    }
    // Traffic starts only once candump's socket is bound (exec under a loaded UML can take
    // seconds): watch the kernel's receiver list grow; without it, wait 2 s.
    if (before < 0) {
      ::usleep(2'000'000);
    } else {
      int waited_ms = 0;
      while (count_can_receivers(spec) <= before && waited_ms < 60'000) {
        int st = 0;
        if (::waitpid(candump, &st, WNOHANG) == candump) {
          std::printf("CHECK FAILED: candump exited before binding (status %d; is can-utils installed?)\n", st);
          return 1;
        }
        ::usleep(20'000);
        waited_ms += 20;
      }
      if (waited_ms >= 60'000) {
        std::printf("CHECK FAILED: candump did not bind to %s within 60 s\n", spec.c_str());
        return 1;
      }
    }
  }

  const auto t0 = std::chrono::steady_clock::now();
  if (::write(go[1], "g", 1) != 1) return 1;
  ::close(go[1]);
  const int fc_rc = run_fc(*fc_bus, steps);
  int sim_status = 0;
  ::waitpid(sim, &sim_status, 0);
  const double secs = std::chrono::duration<double>(std::chrono::steady_clock::now() - t0).count();
  std::printf("exchange: %d lockstep steps in %.3f s (%.1f steps/s, %.2fx real time)\n", steps, secs,
              steps / secs, static_cast<double>(steps) * 1e-3 / secs);
  std::array<char, 2048> table{};
  fc_bus->load().format(static_cast<uint64_t>(steps) * kStepUs, table);
  std::printf("fc view (sim time), %s", table.data());

  ::usleep(300'000);
  if (local) {
    stop = true;
    mon.join();
  } else if (candump > 0) {
    // candump was started with -n <expected frames>: it exits by itself (flushing the log)
    // once it has logged all of them, however far behind it is (it is slow under UML). If it
    // is still running after 120 s, frames went missing; stop it and let the check say so.
    bool exited = false;
    int st = 0;
    for (int waited_ms = 0; waited_ms < 120'000; waited_ms += 50) {
      if (::waitpid(candump, &st, WNOHANG) == candump) {
        exited = true;
        break;
      }
      ::usleep(50'000);
    }
    if (!exited) {
      std::printf("candump still running after 120 s: stopping it (capture incomplete)\n");
      ::kill(candump, SIGTERM);
      ::waitpid(candump, &st, 0);
    }
    if (WIFEXITED(st) && WEXITSTATUS(st) >= 126) {
      std::printf("CHECK FAILED: candump could not run (exit %d)\n", WEXITSTATUS(st));
      return 1;
    }
  }
  if (fc_rc != 0 || !WIFEXITED(sim_status) || WEXITSTATUS(sim_status) != 0) {
    std::printf("CHECK FAILED: exchange failed (fc %d, sim status %d)\n", fc_rc, sim_status);
    return 1;
  }
  if (local) {
    mon_bus.reset();
    fc_bus.reset();
    sc::unlink_local_bus(spec.substr(6));
  }
  if (!mon_ok) return fail_check("monitor could not write the capture or lost frames");
  return verify(capture, steps);
}

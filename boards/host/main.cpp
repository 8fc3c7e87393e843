// canopy-host: FlightCore on the host board. A fake clock drives the firmware against the host
// plant (QuadModel) with scripted sensors and a scripted RC link, and the CLI runs on
// stdin/stdout. Host commands (stick, switch, rc, imu, tilt, wait, sim, quit) steer the fakes.
//
//   canopy-host [--speed X] [--duration S]
//     --speed X     simulated seconds per wall second (default 1; 0 = as fast as possible)
//     --duration S  stop after S simulated seconds (default: until stdin closes or `quit`)
#include <chrono>
#include <cmath>
#include <cstdio>
#include <cstdlib>
#include <cstring>
#include <string>
#include <string_view>
#include <thread>

#include "boards/host/host.hpp"
#include "firmware/flight/flight.hpp"

namespace {

using namespace canopy;
using boards::host::QuadModel;

constexpr uint32_t kStepUs = 1000;            // plant + loop step
constexpr uint32_t kPaceChunkUs = 10'000;     // sleep granularity when paced
constexpr uint32_t kDrainAfterEofUs = 100'000;
constexpr float kFlowIntervalS = 0.02f;
constexpr int kExitBadFlags = 2;

// Reads stdin one line per read(), and holds input back while a `wait` is running, so a
// scripted session (`printf 'arm\nwait 2000\nstatus\n' | canopy-host`) runs in order.
class GatedConsole final : public hal::Console {
 public:
  explicit GatedConsole(const hal::Clock& clock) : clock_(clock) {}
  std::size_t read(std::span<char> out) override {
    if (clock_.now_us() < open_at_us_ || out.empty()) return 0;
    if (pending_.find('\n') == std::string::npos && !stdio_.eof()) {
      char buf[256];
      const std::size_t n = stdio_.read(buf);
      pending_.append(buf, n);
    }
    std::size_t take = pending_.find('\n');
    take = take == std::string::npos ? (stdio_.eof() ? pending_.size() : 0) : take + 1;
    if (take > out.size()) take = out.size();
    std::memcpy(out.data(), pending_.data(), take);
    pending_.erase(0, take);
    return take;
  }
  void write(std::span<const char> text) override { stdio_.write(text); }
  void hold_until(uint64_t t_us) { open_at_us_ = t_us; }
  bool holding() const { return clock_.now_us() < open_at_us_; }
  bool eof() const { return stdio_.eof() && pending_.empty(); }

 private:
  const hal::Clock& clock_;
  boards::host::StdioConsole stdio_;
  std::string pending_;
  uint64_t open_at_us_ = 0;
};

// Small deterministic sensor noise so calibration and filters have something to do.
struct Noise {
  uint32_t state = 12345;
  float next(float amplitude) {
    state = state * 1664525u + 1013904223u;
    return amplitude * (static_cast<float>(state >> 8) / 8388608.0f - 1.0f);
  }
};

struct Host {
  boards::host::FakeClock clock;
  QuadModel quad;
  Noise noise;
  hal::PilotSticks sticks{};
  GatedConsole console{clock};
  bool quit = false;
  std::array<float, 3> gyro_bias{0.004f, -0.006f, 0.002f};
};

bool parse_float(std::string_view s, float& out) {
  if (s.empty() || s.size() > 31) return false;
  char buf[32];
  std::memcpy(buf, s.data(), s.size());
  buf[s.size()] = '\0';
  char* end = nullptr;
  const float v = std::strtof(buf, &end);
  if (end != buf + s.size() || !std::isfinite(v)) return false;
  out = v;
  return true;
}

bool on_off(std::string_view s, bool& out) {
  if (s == "on" || s == "1") {
    out = true;
    return true;
  }
  if (s == "off" || s == "0") {
    out = false;
    return true;
  }
  return false;
}

void cmd_stick(void* ctx, console::Args a, console::Output& out) {
  auto& h = *static_cast<Host*>(ctx);
  float v = 0.0f;
  if (a.size() != 2 || !parse_float(a[1], v)) {
    out.error("usage: stick roll|pitch|yaw|thr VALUE  (-1..1, thr 0..1)");
    return;
  }
  const bool thr = a[0] == "thr" || a[0] == "throttle";
  if ((thr && (v < 0.0f || v > 1.0f)) || (!thr && (v < -1.0f || v > 1.0f))) {
    out.error("stick %.*s: %g out of range", static_cast<int>(a[0].size()), a[0].data(),
              static_cast<double>(v));
    return;
  }
  if (thr) {
    h.sticks.throttle = v;
  } else if (a[0] == "roll") {
    h.sticks.roll = v;
  } else if (a[0] == "pitch") {
    h.sticks.pitch = v;
  } else if (a[0] == "yaw") {
    h.sticks.yaw = v;
  } else {
    out.error("unknown stick '%.*s' (roll, pitch, yaw, thr)", static_cast<int>(a[0].size()), a[0].data());
    return;
  }
  out.println("stick %.*s %.2f", static_cast<int>(a[0].size()), a[0].data(), static_cast<double>(v));
}

void cmd_switch(void* ctx, console::Args a, console::Output& out) {
  auto& h = *static_cast<Host*>(ctx);
  if (a.size() == 2 && a[0] == "arm") {
    bool on = false;
    if (!on_off(a[1], on)) {
      out.error("usage: switch arm on|off");
      return;
    }
    h.sticks.arm = on;
    out.println("arm switch %s", on ? "on" : "off");
    return;
  }
  if (a.size() == 2 && a[0] == "mode") {
    constexpr std::pair<const char*, hal::ModeSwitch> kModes[] = {
        {"rate", hal::ModeSwitch::kRate},
        {"angle", hal::ModeSwitch::kAngle},
        {"althold", hal::ModeSwitch::kAltitudeHold},
        {"poshold", hal::ModeSwitch::kPositionHold},
        {"auto", hal::ModeSwitch::kAutonomous}};
    for (const auto& m : kModes) {
      if (a[1] == m.first) {
        h.sticks.mode = m.second;
        out.println("mode switch %s", m.first);
        return;
      }
    }
  }
  out.error("usage: switch arm on|off | switch mode rate|angle|althold|poshold|auto");
}

struct Faults {
  boards::host::ScriptedImu* imu = nullptr;
  boards::host::ScriptedPilot* pilot = nullptr;
  Host* host = nullptr;
};

void cmd_rc(void* ctx, console::Args a, console::Output& out) {
  auto& f = *static_cast<Faults*>(ctx);
  bool on = false;
  if (a.size() != 1 || !on_off(a[0], on)) {
    out.error("usage: rc on|off   (off: the RC link goes silent)");
    return;
  }
  f.pilot->set_silent(!on);
  out.println("rc link %s", on ? "on" : "off");
}

void cmd_imu(void* ctx, console::Args a, console::Output& out) {
  auto& f = *static_cast<Faults*>(ctx);
  bool on = false;
  if (a.size() != 1 || !on_off(a[0], on)) {
    out.error("usage: imu on|off   (off: IMU samples stop)");
    return;
  }
  f.imu->set_silent(!on);
  out.println("imu %s", on ? "on" : "off");
}

void cmd_tilt(void* ctx, console::Args a, console::Output& out) {
  auto& h = *static_cast<Host*>(ctx);
  float deg = 0.0f;
  if (a.size() != 1 || !parse_float(a[0], deg) || deg < -60.0f || deg > 60.0f) {
    out.error("usage: tilt DEG   (-60..60, rolls the vehicle resting on the ground)");
    return;
  }
  if (!h.quad.state().on_ground) {
    out.error("tilt refused: the vehicle is flying");
    return;
  }
  const float half = 0.5f * deg * 0.017453292f;
  h.quad.mutable_state().q_wxyz = {std::cos(half), std::sin(half), 0.0f, 0.0f};
  h.quad.reset(h.quad.state());
  out.println("vehicle rolled to %.1f deg on the ground", static_cast<double>(deg));
}

void cmd_wait(void* ctx, console::Args a, console::Output& out) {
  auto& h = *static_cast<Host*>(ctx);
  float ms = 0.0f;
  if (a.size() != 1 || !parse_float(a[0], ms) || ms < 0.0f || ms > 600000.0f) {
    out.error("usage: wait MS   (simulated milliseconds before the next line is read)");
    return;
  }
  h.console.hold_until(h.clock.now_us() + static_cast<uint64_t>(ms * 1000.0f));
}

void cmd_sim(void* ctx, console::Args, console::Output& out) {
  auto& h = *static_cast<Host*>(ctx);
  const auto& s = h.quad.state();
  out.println("plant t %.3f s  pos N %.2f E %.2f alt %.2f m  vel %.2f %.2f %.2f m/s  roll %.1f pitch %.1f deg  %s",
              static_cast<double>(h.clock.now_us()) * 1e-6, static_cast<double>(s.pos_ned_m[0]),
              static_cast<double>(s.pos_ned_m[1]), static_cast<double>(h.quad.altitude_m()),
              static_cast<double>(s.vel_ned_m_s[0]), static_cast<double>(s.vel_ned_m_s[1]),
              static_cast<double>(s.vel_ned_m_s[2]), static_cast<double>(h.quad.roll_deg()),
              static_cast<double>(h.quad.pitch_deg()), s.on_ground ? "on ground" : "airborne");
  out.println("sticks roll %.2f pitch %.2f yaw %.2f thr %.2f  arm %s", static_cast<double>(h.sticks.roll),
              static_cast<double>(h.sticks.pitch), static_cast<double>(h.sticks.yaw),
              static_cast<double>(h.sticks.throttle), h.sticks.arm ? "on" : "off");
}

void cmd_quit(void* ctx, console::Args, console::Output& out) {
  static_cast<Host*>(ctx)->quit = true;
  out.println("bye");
}

void usage(std::FILE* f) {
  std::fputs(
      "usage: canopy-host [--speed X] [--duration S]\n"
      "  --speed X     simulated seconds per wall second (default 1; 0 = as fast as possible)\n"
      "  --duration S  stop after S simulated seconds (default: until stdin closes or quit)\n"
      "The firmware CLI reads stdin; try: status, tasks, arm, sensors, help.\n"
      "Host commands: stick AXIS V, switch arm on|off, switch mode M, rc on|off, imu on|off,\n"
      "tilt DEG, wait MS, sim, quit.\n",
      f);
}

}  // namespace

int main(int argc, char** argv) {
  float speed = 1.0f;
  float duration_s = 0.0f;
  for (int i = 1; i < argc; ++i) {
    const std::string_view flag = argv[i];
    if (flag == "--help" || flag == "-h") {
      usage(stdout);
      return 0;
    }
    if ((flag == "--speed" || flag == "--duration") && i + 1 < argc) {
      float v = 0.0f;
      if (!parse_float(argv[i + 1], v) || v < 0.0f) {
        std::fprintf(stderr, "canopy-host: error: %s '%s': expected a number >= 0\n", argv[i], argv[i + 1]);
        usage(stderr);
        return kExitBadFlags;
      }
      (flag == "--speed" ? speed : duration_s) = v;
      ++i;
      continue;
    }
    std::fprintf(stderr, "canopy-host: error: unknown flag or missing value '%s'\n", argv[i]);
    usage(stderr);
    return kExitBadFlags;
  }

  static Host h;
  h.clock.set(kStepUs);
  boards::host::ScriptedImu imu(h.clock, 1000);
  boards::host::ScriptedMag mag(h.clock, 100);
  boards::host::ScriptedRange range(h.clock, 50);
  boards::host::ScriptedFlow flow(h.clock, 50);
  boards::host::ScriptedPilot pilot(h.clock, 50);
  imu.set_generator([](uint64_t, hal::ImuSample& s) {
    h.quad.imu(s);
    for (std::size_t i = 0; i < 3; ++i) {
      s.gyro_rad_s[i] += h.gyro_bias[i] + h.noise.next(0.003f);
      s.accel_m_s2[i] += h.noise.next(0.05f);
    }
  });
  mag.set_generator([](uint64_t, hal::MagSample& s) { h.quad.mag(s); });
  range.set_generator([](uint64_t, hal::RangeSample& s) { h.quad.range(s); });
  flow.set_generator([](uint64_t, hal::FlowSample& s) { h.quad.flow(kFlowIntervalS, s); });
  pilot.set_generator([](uint64_t, hal::PilotSticks& s) { s = h.sticks; });
  boards::host::RecordingEsc esc;
  boards::host::MemoryStorage storage;
  boards::host::MonotonicClock steady;

  flight::Devices d;
  d.clock = &h.clock;
  d.imu = &imu;
  d.mag = &mag;
  d.range = &range;
  d.flow = &flow;
  d.pilot = &pilot;
  d.esc = &esc;
  d.console = &h.console;
  d.storage = &storage;
  d.measure_clock = &steady;
  flight::Options o;
  o.board_name = "host";
  static flight::FlightCore core(d, o);
  std::fprintf(stderr,
               "canopy-host: host board, fake clock at %s, plant: 1 kg quad on the ground; "
               "console on stdin/stdout (help, status, tasks, arm; quit)\n",
               speed > 0.0f ? (speed == 1.0f ? "real time" : "scaled time") : "full speed");
  const auto init = core.init();
  if (!init) {
    std::fprintf(stderr, "canopy-host: error: %s\n", flight::to_string(init.error()));
    return 1;
  }
  static Faults faults{&imu, &pilot, &h};
  core.add_command("stick", "host: set a stick: stick roll|pitch|yaw|thr VALUE", cmd_stick, &h);
  core.add_command("switch", "host: switch arm on|off | switch mode NAME", cmd_switch, &h);
  core.add_command("rc", "host: rc on|off (simulate RC link loss)", cmd_rc, &faults);
  core.add_command("imu", "host: imu on|off (simulate IMU loss)", cmd_imu, &faults);
  core.add_command("tilt", "host: tilt DEG (roll the landed vehicle)", cmd_tilt, &h);
  core.add_command("wait", "host: wait MS of simulated time before reading on", cmd_wait, &h);
  core.add_command("sim", "host: plant truth (position, attitude) and stick positions", cmd_sim, &h);
  core.add_command("quit", "host: leave canopy-host", cmd_quit, &h);

  const auto wall_start = std::chrono::steady_clock::now();
  const uint64_t t0 = h.clock.now_us();
  const uint64_t end_us = duration_s > 0.0f ? t0 + static_cast<uint64_t>(duration_s * 1e6f) : UINT64_MAX;
  uint64_t eof_at = 0;
  while (!h.quit && h.clock.now_us() < end_us) {
    h.quad.step(esc.last(), static_cast<float>(kStepUs) * 1e-6f);
    h.clock.advance(kStepUs);
    core.run_until(h.clock.now_us());
    if (h.console.eof() && !h.console.holding()) {
      if (eof_at == 0) eof_at = h.clock.now_us();
      if (duration_s <= 0.0f && h.clock.now_us() - eof_at > kDrainAfterEofUs) break;
    }
    if (speed > 0.0f && (h.clock.now_us() - t0) % kPaceChunkUs == 0) {
      const auto due = wall_start + std::chrono::microseconds(static_cast<int64_t>(
                                        static_cast<double>(h.clock.now_us() - t0) / static_cast<double>(speed)));
      std::this_thread::sleep_until(due);
    }
  }
  std::fprintf(stderr, "canopy-host: stopped at %.3f s simulated\n", static_cast<double>(h.clock.now_us()) * 1e-6);
  return 0;
}

// Hardware in the loop: the MatekF405 image runs in QEMU in HIL mode; this test feeds it IMU
// samples and sticks over USART1 (one Sample frame per 1 ms control step), and runs the host
// build of the same flight core on the same frames. The motor outputs of every step must agree
// (within float rounding of two libm's), and the run must actually arm and fly the mixer.
#include <gtest/gtest.h>

#include <fcntl.h>
#include <poll.h>
#include <signal.h>
#include <sys/wait.h>
#include <unistd.h>

#include <array>
#include <chrono>
#include <cmath>
#include <string>

#include "drivers/hil/hil.hpp"
#include "firmware/flight/flight.hpp"

namespace canopy {
namespace {

constexpr float kTolerance = 1e-4f;     // normalised motor output (seen: ~1e-7, libm rounding)
// 4 ms steps: QEMU's USART model takes one byte per main-loop turn, ~10 ms per frame at 1 kHz.
constexpr uint64_t kStepUs = 4000;
constexpr int kSteps = 4'600'000 / static_cast<int>(kStepUs);
constexpr int kBootTimeoutMs = 20'000;
constexpr int kReplyTimeoutMs = 5'000;
constexpr float kG = 9.80665f;

class Qemu {
 public:
  bool start(const char* qemu, const char* elf) {
    int in[2], out[2];
    if (pipe(in) != 0 || pipe(out) != 0) return false;
    pid_ = fork();
    if (pid_ == 0) {
      dup2(in[0], 0);
      dup2(out[1], 1);
      dup2(out[1], 2);
      close(in[1]);
      close(out[0]);
      execlp(qemu, qemu, "-M", "netduinoplus2", "-nographic", "-monitor", "none", "-kernel", elf,
             static_cast<char*>(nullptr));
      _exit(127);
    }
    close(in[0]);
    close(out[1]);
    to_ = in[1];
    from_ = out[0];
    return pid_ > 0;
  }
  ~Qemu() {
    if (pid_ > 0) {
      kill(pid_, SIGKILL);
      waitpid(pid_, nullptr, 0);
    }
    if (to_ >= 0) close(to_);
    if (from_ >= 0) close(from_);
  }
  bool send(const void* data, std::size_t n) {
    const auto* p = static_cast<const uint8_t*>(data);
    while (n > 0) {
      const ssize_t w = write(to_, p, n);
      if (w <= 0) return false;
      p += w;
      n -= static_cast<std::size_t>(w);
    }
    return true;
  }
  // Reads one byte, waiting at most timeout_ms.
  bool get(uint8_t& b, int timeout_ms) {
    pollfd pfd{from_, POLLIN, 0};
    if (poll(&pfd, 1, timeout_ms) <= 0) return false;
    return read(from_, &b, 1) == 1;
  }
  // Reads text until `marker` appears; returns what was read.
  bool wait_for(const std::string& marker, int timeout_ms, std::string& seen) {
    const auto end = std::chrono::steady_clock::now() + std::chrono::milliseconds(timeout_ms);
    while (std::chrono::steady_clock::now() < end) {
      uint8_t b = 0;
      if (!get(b, 100)) continue;
      seen.push_back(static_cast<char>(b));
      if (seen.find(marker) != std::string::npos) return true;
    }
    return false;
  }
  bool read_motors(hil::Motors& m) {
    std::array<uint8_t, hil::kMotorsBytes> f{};
    std::size_t n = 0;
    // Bounded: a frame must arrive within the timeout; bytes before a sync are skipped.
    for (int guard = 0; guard < 4096; ++guard) {
      uint8_t b = 0;
      if (!get(b, kReplyTimeoutMs)) return false;
      if (n == 0 && b != hil::kSync) continue;
      f[n++] = b;
      if (n == f.size()) return hil::decode(f, m);
    }
    return false;
  }

 private:
  pid_t pid_ = -1;
  int to_ = -1, from_ = -1;
};

// The scenario both sides fly: at rest and level with the arm switch off (gyro calibration,
// attitude settles), arm, raise the throttle, then a roll-rate disturbance with roll stick.
hil::Sample scenario(int k) {
  hil::Sample s;
  s.t_us = kStepUs * static_cast<uint64_t>(k + 1);
  s.accel_m_s2 = {0.0f, 0.0f, -kG};
  s.sticks.mode = hal::ModeSwitch::kRate;
  const uint64_t t_ms = s.t_us / 1000;
  // The attitude estimate counts as valid after its 3 s fast-convergence phase.
  s.sticks.arm = t_ms >= 3500;
  s.sticks.throttle = t_ms >= 3800 ? 0.45f : 0.0f;
  // At rest: a milliradian of dither, as a real gyro's noise (one repeating itself bit for bit
  // is stuck, vehicle::Failsafe::kGyroStuck).
  const float dither = 1e-3f * static_cast<float>(static_cast<int>(k % 5) - 2);
  s.gyro_rad_s = {dither, -dither, dither};
  if (t_ms >= 4000) {
    s.gyro_rad_s = {0.4f * std::sin(static_cast<float>(t_ms) * 0.02f), -0.1f, 0.05f};
    s.sticks.roll = 0.2f;
    s.sticks.yaw = -0.1f;
  }
  return s;
}

TEST(BoardHil, QemuF405MotorOutputsMatchTheHostBuildStepByStep) {
  if (access(CANOPY_F405_ELF_PATH, R_OK) != 0) {
    GTEST_SKIP() << CANOPY_F405_ELF_PATH << " not built (cmake --build --preset matekf405)";
  }
  if (system("command -v " CANOPY_QEMU_ARM_PATH " > /dev/null 2>&1") != 0) {
    GTEST_SKIP() << "qemu-system-arm not found (Debian package qemu-system-arm)";
  }
  Qemu q;
  ASSERT_TRUE(q.start(CANOPY_QEMU_ARM_PATH, CANOPY_F405_ELF_PATH));
  // QEMU drops received bytes until the firmware has enabled the USART: request HIL mode once
  // the banner is out (the board listens for it for a moment before starting its core).
  std::string boot;
  ASSERT_TRUE(q.wait_for("Canopy flight stack on", kBootTimeoutMs, boot)) << boot;
  ASSERT_TRUE(q.send(hil::kRequest, sizeof(hil::kRequest) - 1));
  ASSERT_TRUE(q.wait_for("HIL mode", kBootTimeoutMs, boot)) << boot;
  ASSERT_TRUE(q.wait_for("\n", kBootTimeoutMs, boot)) << boot;

  // Host reference: the same core, the same HIL devices, no storage (defaults on both sides).
  static hil::Devices hd;
  struct : hal::Console {
    std::size_t read(std::span<char>) override { return 0; }
    void write(std::span<const char> t) override {
      if (verbose) std::fwrite(t.data(), 1, t.size(), stdout);
    }
    bool verbose = false;
  } quiet;
  flight::Devices dev;
  dev.clock = &hd.clock;
  dev.imu = &hd.imu;
  dev.pilot = &hd.pilot;
  dev.esc = &hd.esc;
  dev.console = &quiet;
  flight::Options opt;
  opt.board_name = "host-reference";
  opt.chain_locked_to_imu = true;
  opt.cli_greet = false;
  static flight::FlightCore core(dev, opt);
  ASSERT_TRUE(core.init());
  core.execute_line(hil::kSetup);   // the board applies the same line in HIL mode

  int armed_steps = 0, spinning_steps = 0, differing_motors = 0;
  float worst = 0.0f;
  for (int k = 0; k < kSteps; ++k) {
    const hil::Sample s = scenario(k);
    std::array<uint8_t, hil::kSampleBytes> frame{};
    hil::encode(s, frame);
    ASSERT_TRUE(q.send(frame.data(), frame.size()));

    hd.apply(s);
    core.on_gyro_sample(s.t_us);
    core.run_until(s.t_us);
    const hil::Motors host = hd.motors();

    hil::Motors mcu;
    ASSERT_TRUE(q.read_motors(mcu)) << "no Motors frame from QEMU for step " << k;
    ASSERT_EQ(mcu.t_us, s.t_us) << "step " << k;
    ASSERT_EQ(mcu.armed, host.armed) << "armed state differs at step " << k;
    for (std::size_t m = 0; m < hil::kHilMotors; ++m) {
      const float d = std::fabs(mcu.output[m] - host.output[m]);
      worst = std::max(worst, d);
      ASSERT_LE(d, kTolerance) << "motor " << m << " at step " << k << ": MCU " << mcu.output[m]
                               << " host " << host.output[m];
    }
    if (host.armed) ++armed_steps;
    if (host.output[0] > 0.1f) ++spinning_steps;
    if (std::fabs(host.output[0] - host.output[1]) > 0.01f) ++differing_motors;
  }
  quiet.verbose = true;   // what the host core thinks, printed with the result
  core.execute_line("status");
  quiet.verbose = false;
  // The comparison meant something: the vehicle armed, the motors spun, and the roll
  // disturbance made the mixer drive motors differently.
  EXPECT_GT(armed_steps, kSteps / 10);
  EXPECT_GT(spinning_steps, kSteps / 20);
  EXPECT_GT(differing_motors, kSteps / 40);
  RecordProperty("worst_motor_difference", std::to_string(worst));
  std::printf("HIL: %d steps, armed %d, spinning %d, worst |MCU - host| = %g\n", kSteps,
              armed_steps, spinning_steps, static_cast<double>(worst));
}

}  // namespace
}  // namespace canopy

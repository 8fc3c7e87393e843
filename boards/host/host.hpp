// boards/host: the host board. hal implementations fed from scripts (arrays or functions) so
// every module and the whole FlightCore can run in a unit test or in `canopy-host` without a
// bus or a simulator, plus a small quadrotor plant (QuadModel) that closes the loop.
// Host-only (uses std::function); not firmware. Nothing here reads the wall clock except
// MonotonicClock, which exists to measure execution time.
#pragma once

#include <array>
#include <cstddef>
#include <cstdint>
#include <functional>
#include <span>
#include <string>

#include "firmware/hal/hal.hpp"

namespace canopy::boards::host {

// A clock the test or the host loop moves by hand.
class FakeClock final : public hal::Clock {
 public:
  uint64_t now_us() const override { return now_us_; }
  void set(uint64_t t_us) { now_us_ = t_us > now_us_ ? t_us : now_us_; }
  void advance(uint64_t dt_us) { now_us_ += dt_us; }

 private:
  uint64_t now_us_ = 0;
};

// The host's steady clock (for execution-time measurement only).
class MonotonicClock final : public hal::Clock {
 public:
  MonotonicClock();
  uint64_t now_us() const override;

 private:
  int64_t origin_ns_ = 0;
};

// A sensor that produces a sample every period from a function of time, or plays an array.
// read() returns kNew once per due period (the sample stamped with the clock's time), kNoData
// in between, kFault while set_fault(true) or after the array ran out (if fault_at_end).
template <class Base, class Sample>
class Scripted final : public Base {
 public:
  using Generator = std::function<void(uint64_t now_us, Sample& out)>;

  Scripted(const hal::Clock& clock, uint32_t rate_hz) : clock_(clock) { set_rate_hz(rate_hz); }

  void set_rate_hz(uint32_t hz) { period_us_ = hz == 0 ? 0 : 1'000'000u / hz; }
  void set_generator(Generator g) { gen_ = std::move(g); samples_ = {}; }
  // Plays samples in order; each is delivered once its timestamp_us <= now.
  void set_samples(std::span<const Sample> s, bool fault_at_end) {
    samples_ = s;
    next_index_ = 0;
    fault_at_end_ = fault_at_end;
    gen_ = nullptr;
  }
  void set_fault(bool fault) { fault_ = fault; }
  // Stops producing (a sensor that went silent: the reader sees kNoData forever).
  void set_silent(bool silent) { silent_ = silent; }
  bool silent() const { return silent_; }
  uint32_t reads() const { return reads_; }

  hal::ReadStatus read(Sample& out) override {
    ++reads_;
    if (fault_) return hal::ReadStatus::kFault;
    if (silent_) return hal::ReadStatus::kNoData;
    const uint64_t now = clock_.now_us();
    if (!samples_.empty()) {
      if (next_index_ >= samples_.size()) {
        return fault_at_end_ ? hal::ReadStatus::kFault : hal::ReadStatus::kNoData;
      }
      if (samples_[next_index_].timestamp_us > now) return hal::ReadStatus::kNoData;
      out = samples_[next_index_++];
      return hal::ReadStatus::kNew;
    }
    if (!gen_ || period_us_ == 0) return hal::ReadStatus::kNoData;
    if (started_ && now < next_due_us_) return hal::ReadStatus::kNoData;
    if (!started_) {
      started_ = true;
      next_due_us_ = now;
    }
    while (next_due_us_ <= now) next_due_us_ += period_us_;
    gen_(now, out);
    out.timestamp_us = now;
    return hal::ReadStatus::kNew;
  }

 private:
  const hal::Clock& clock_;
  Generator gen_;
  std::span<const Sample> samples_{};
  std::size_t next_index_ = 0;
  uint32_t period_us_ = 0;
  uint64_t next_due_us_ = 0;
  uint32_t reads_ = 0;
  bool started_ = false;
  bool fault_ = false;
  bool silent_ = false;
  bool fault_at_end_ = false;
};

using ScriptedImu = Scripted<hal::Imu, hal::ImuSample>;
using ScriptedMag = Scripted<hal::Magnetometer, hal::MagSample>;
using ScriptedRange = Scripted<hal::RangeFinder, hal::RangeSample>;
using ScriptedFlow = Scripted<hal::OpticalFlow, hal::FlowSample>;
using ScriptedPilot = Scripted<hal::PilotInput, hal::PilotSticks>;

// Records what the flight core sends to the motors.
class RecordingEsc final : public hal::EscOutput {
 public:
  void write(const hal::MotorCommand& cmd) override {
    last_ = cmd;
    ++writes_;
    if (cmd.armed) ++armed_writes_;
  }
  const hal::MotorCommand& last() const { return last_; }
  uint32_t writes() const { return writes_; }
  uint32_t armed_writes() const { return armed_writes_; }

 private:
  hal::MotorCommand last_{};
  uint32_t writes_ = 0;
  uint32_t armed_writes_ = 0;
};

// Byte-addressed storage in memory (4 KiB, erased to 0xFF), with an injectable failure.
class MemoryStorage final : public hal::Storage {
 public:
  static constexpr std::size_t kSize = 4096;
  MemoryStorage() { bytes_.fill(std::byte{0xFF}); }
  std::size_t size() const override { return kSize; }
  bool read(std::size_t offset, std::span<std::byte> out) override;
  bool write(std::size_t offset, std::span<const std::byte> data) override;
  void set_failing(bool f) { failing_ = f; }
  std::span<std::byte> bytes() { return bytes_; }

 private:
  std::array<std::byte, kSize> bytes_{};
  bool failing_ = false;
};

// Console fed from a string; everything written is captured.
class BufferConsole final : public hal::Console {
 public:
  void feed(const std::string& text) { input_ += text; }
  std::size_t read(std::span<char> out) override;
  void write(std::span<const char> text) override { output_.append(text.data(), text.size()); }
  const std::string& output() const { return output_; }
  std::string take_output() {
    std::string s;
    s.swap(output_);
    return s;
  }

 private:
  std::string input_;
  std::size_t pos_ = 0;
  std::string output_;
};

// Console on the process's stdin/stdout (non-blocking read). eof() once stdin closed.
class StdioConsole final : public hal::Console {
 public:
  StdioConsole();
  std::size_t read(std::span<char> out) override;
  void write(std::span<const char> text) override;
  bool eof() const { return eof_; }

 private:
  bool eof_ = false;
};

// ---- plant ---------------------------------------------------------------------------------
// A rigid-body quad-X for closed-loop tests and canopy-host (not the simulator): mass, diagonal
// inertia, four rotors with first-order lag producing thrust and reaction torque, linear drag,
// flat ground at z = 0 (NED, so z <= 0 is airborne). Motor numbering and signs follow the
// mixer of DESIGN §4 (1 front-left, 2 front-right, 3 rear-right, 4 rear-left; see
// quad_model.cpp for the geometry and spin directions).
struct QuadParams {
  float mass_kg = 1.0f;
  std::array<float, 3> inertia_kg_m2{0.0066f, 0.0066f, 0.0122f};
  float arm_m = 0.2275f;
  float max_thrust_n = 4.2f;        // per rotor at output 1
  float yaw_torque_per_n = 0.016f;  // reaction torque per newton of thrust
  float motor_tau_s = 0.02f;
  float drag_n_per_m_s = 0.3f;
  float gravity_m_s2 = 9.80665f;
};

struct QuadState {
  std::array<float, 3> pos_ned_m{};
  std::array<float, 3> vel_ned_m_s{};
  std::array<float, 4> q_wxyz{1.0f, 0.0f, 0.0f, 0.0f};   // body -> world
  std::array<float, 3> rate_frd_rad_s{};
  std::array<float, 4> thrust_n{};                        // after motor lag
  bool on_ground = true;
};

class QuadModel {
 public:
  explicit QuadModel(const QuadParams& p = QuadParams{});
  void reset(const QuadState& s = QuadState{});
  // Integrates dt seconds with the given normalised motor outputs (0..1; disarmed -> 0).
  void step(const hal::MotorCommand& cmd, float dt_s);
  const QuadState& state() const { return s_; }
  QuadState& mutable_state() { return s_; }
  const QuadParams& params() const { return p_; }

  // Sensor views of the state, with a small white noise (uniform, kGyroNoiseRadS etc.): a
  // real sensor never repeats itself bit for bit, and the firmware's stuck-sensor checks
  // (firmware/stages/sensor_check) rely on that. Each read draws from the model's generator.
  static constexpr float kGyroNoiseRadS = 2e-4f;
  static constexpr float kAccelNoiseMS2 = 5e-3f;
  static constexpr float kRangeNoiseM = 1e-3f;
  void imu(hal::ImuSample& out) const;
  void range(hal::RangeSample& out) const;      // downward, body +Z
  void flow(float interval_s, hal::FlowSample& out) const;
  void mag(hal::MagSample& out) const;
  // Tilt from level and yaw in degrees (for assertions).
  float tilt_deg() const;
  float roll_deg() const;
  float pitch_deg() const;
  float altitude_m() const { return -s_.pos_ned_m[2]; }
  float hover_output() const;

 private:
  QuadParams p_;
  QuadState s_{};
  std::array<float, 3> last_accel_body_{0.0f, 0.0f, -9.80665f};
  mutable uint32_t noise_state_ = 0x2545F491u;
  float noise(float half_width) const;   // uniform in [-half_width, half_width)
};

}  // namespace canopy::boards::host

// hil: hardware-in-the-loop over a serial link. The host sends one Sample frame per control
// step (time, IMU, sticks); the board runs the flight core in lockstep on it and answers one
// Motors frame. The same devices (clock set from the frame, IMU and pilot fed from it, an ESC
// that records) run the host-side reference, so both sides see identical inputs.
// Never allocates or blocks; the parser takes bytes as they come. Not for interrupts.
#pragma once

#include <array>
#include <cstddef>
#include <cstdint>
#include <span>

#include "firmware/hal/hal.hpp"

namespace canopy::hil {

inline constexpr uint8_t kSync = 0xA5;
inline constexpr uint8_t kSampleTag = 'S';
inline constexpr uint8_t kMotorsTag = 'M';
// sync, tag, t u64, gyro 3 f32, accel 3 f32, roll pitch yaw throttle f32, mode u8, arm u8, sum
inline constexpr std::size_t kSampleBytes = 2 + 8 + 12 + 12 + 16 + 2 + 1;
// sync, tag, t u64, motors 4 f32, armed u8, sum
inline constexpr std::size_t kMotorsBytes = 2 + 8 + 16 + 1 + 1;
inline constexpr std::size_t kHilMotors = 4;
// Sent by the host at boot (before the board starts its core) to select HIL mode.
inline constexpr char kRequest[] = "HIL\r";
// CLI line both sides apply after init: a short gyro calibration keeps the HIL run (and the
// test) short; QEMU's serial model moves ~5 kB/s.
inline constexpr char kSetup[] = "set gyro_cal_ms = 100";

struct Sample {
  uint64_t t_us = 0;
  std::array<float, 3> gyro_rad_s{};
  std::array<float, 3> accel_m_s2{};
  hal::PilotSticks sticks{};
};
struct Motors {
  uint64_t t_us = 0;
  std::array<float, kHilMotors> output{};
  bool armed = false;
};

void encode(const Sample& s, std::span<uint8_t, kSampleBytes> out);
void encode(const Motors& m, std::span<uint8_t, kMotorsBytes> out);
bool decode(std::span<const uint8_t, kMotorsBytes> in, Motors& out);

// Byte-wise parser of Sample frames: resynchronises on kSync, drops frames whose checksum,
// tag or mode byte is wrong (counted).
class SampleParser {
 public:
  // Returns true when b completed a valid frame (then sample() holds it).
  bool push(uint8_t b);
  const Sample& sample() const { return sample_; }
  uint32_t bad_frames() const { return bad_; }

 private:
  std::array<uint8_t, kSampleBytes> buf_{};
  std::size_t n_ = 0;
  Sample sample_{};
  uint32_t bad_ = 0;
};

// The devices a HIL step feeds. apply() sets the clock and queues the IMU sample and sticks.
class Devices {
 public:
  class Clock final : public hal::Clock {
   public:
    uint64_t now_us() const override { return t_; }
    void set(uint64_t t) { if (t > t_) t_ = t; }
   private:
    uint64_t t_ = 0;
  };
  class Imu final : public hal::Imu {
   public:
    hal::ReadStatus read(hal::ImuSample& out) override;
    hal::ImuSample sample{};
    bool fresh = false;
    uint64_t last_t_ = 0;
  };
  class Pilot final : public hal::PilotInput {
   public:
    hal::ReadStatus read(hal::PilotSticks& out) override;
    hal::PilotSticks sticks{};
    bool fresh = false;
  };
  // Records the last command and forwards it (to the board's real outputs, or nowhere).
  class Esc final : public hal::EscOutput {
   public:
    explicit Esc(hal::EscOutput* forward) : forward_(forward) {}
    void write(const hal::MotorCommand& cmd) override;
    hal::MotorCommand last{};
   private:
    hal::EscOutput* forward_;
  };

  explicit Devices(hal::EscOutput* forward = nullptr) : esc(forward) {}
  void apply(const Sample& s);
  Motors motors() const;

  Clock clock;
  Imu imu;
  Pilot pilot;
  Esc esc;
};

}  // namespace canopy::hil

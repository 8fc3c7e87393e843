// hal: the interfaces between the portable core and a board. Interfaces and plain data only;
// drivers/ implement them, boards/ wire them. Nothing here allocates, blocks or throws.
// Units SI, time in microseconds of the board clock, body frame FRD, world frame NED.
//
// Calls are made from the scheduler's thread (or main loop) unless a method says otherwise.
// A driver that cannot deliver returns a status naming why; it never returns stale data as new.
#pragma once

#include <array>
#include <cstddef>
#include <cstdint>
#include <span>

namespace canopy::hal {

// Outcome of a non-blocking read.
enum class ReadStatus : uint8_t {
  kNew,      // a fresh sample was written to the output
  kNoData,   // nothing new since the last read (not a fault)
  kFault,    // the device is absent, misbehaving or timed out
};

// ---- time ----------------------------------------------------------------------------------
class Clock {
 public:
  virtual ~Clock() = default;
  // Monotonic microseconds since boot. Never goes backwards.
  virtual uint64_t now_us() const = 0;
};

// ---- inertial sensors ----------------------------------------------------------------------
struct ImuSample {
  uint64_t timestamp_us = 0;
  std::array<float, 3> gyro_rad_s{};     // body rates, FRD
  std::array<float, 3> accel_m_s2{};     // specific force, FRD (level at rest reads (0,0,-g))
  float integration_interval_s = 0.0f;   // time the sample covers (0 if unknown)
};

class Imu {
 public:
  virtual ~Imu() = default;
  virtual ReadStatus read(ImuSample& out) = 0;
};

struct MagSample {
  uint64_t timestamp_us = 0;
  std::array<float, 3> field_gauss{};    // body frame FRD
};

class Magnetometer {
 public:
  virtual ~Magnetometer() = default;
  virtual ReadStatus read(MagSample& out) = 0;
};

// Downward-looking rangefinder (distance along body +Z).
struct RangeSample {
  uint64_t timestamp_us = 0;
  float range_m = 0.0f;
  bool valid = false;                    // false: out of range / no return
};

class RangeFinder {
 public:
  virtual ~RangeFinder() = default;
  virtual ReadStatus read(RangeSample& out) = 0;
};

// Downward optical flow, integrated over integration_interval_s (PX4Flow / HereFlow style).
struct FlowSample {
  uint64_t timestamp_us = 0;
  float integration_interval_s = 0.0f;
  std::array<float, 2> flow_integral_rad{};      // about body X and Y
  std::array<float, 2> gyro_integral_rad{};      // body rotation over the same interval
  uint8_t quality = 0;                           // 0 (bad) .. 255 (best)
};

class OpticalFlow {
 public:
  virtual ~OpticalFlow() = default;
  virtual ReadStatus read(FlowSample& out) = 0;
};

// The flight pack as its monitor (a smart battery, a power module) reports it.
struct BatterySample {
  uint64_t timestamp_us = 0;
  float voltage_v = 0.0f;                // pack terminal voltage
  float current_a = -1.0f;               // discharge current; < 0: unknown
  float remaining = -1.0f;               // state of charge 0..1; < 0: unknown
  float temperature_k = -1.0f;           // < 0: unknown
  uint8_t id = 0;
};

class BatteryMonitor {
 public:
  virtual ~BatteryMonitor() = default;
  virtual ReadStatus read(BatterySample& out) = 0;
};

// ---- actuators -----------------------------------------------------------------------------
inline constexpr std::size_t kMaxMotors = 8;

// Normalised motor demands: 0 = stopped/idle floor handled by the driver, 1 = full.
struct MotorCommand {
  uint64_t timestamp_us = 0;
  std::array<float, kMaxMotors> output{};
  uint8_t count = 4;
  bool armed = false;                    // false: the driver sends its disarmed value
};

class EscOutput {
 public:
  virtual ~EscOutput() = default;
  virtual void write(const MotorCommand& cmd) = 0;
};

// ---- CAN -----------------------------------------------------------------------------------
inline constexpr std::size_t kCanClassicMaxData = 8;
inline constexpr std::size_t kCanFdMaxData = 64;

struct CanFrame {
  uint64_t timestamp_us = 0;
  uint32_t id = 0;                        // 29-bit extended identifier
  uint8_t len = 0;                        // bytes of data: 0..8 classic, CAN FD DLC sizes up to 64
  bool fd = false;                        // CAN FD frame (bit-rate switch assumed)
  std::array<uint8_t, kCanFdMaxData> data{};
};

enum class CanStatus : uint8_t {
  kOk,
  kNoData,       // receive: nothing pending
  kBusy,         // send: TX queue full, try later
  kBadFrame,     // send: length invalid for the frame kind
  kFault,        // the bus or controller is down
};

class CanBus {
 public:
  virtual ~CanBus() = default;
  virtual CanStatus send(const CanFrame& frame) = 0;
  virtual CanStatus receive(CanFrame& out) = 0;   // non-blocking
  virtual bool fd_enabled() const = 0;
};

// ---- camera --------------------------------------------------------------------------------
// A frame stays valid until the next grab() on the same camera.
struct CameraFrame {
  uint64_t timestamp_us = 0;
  uint16_t width = 0;
  uint16_t height = 0;
  const uint8_t* bgr = nullptr;           // width*height*3 bytes, row-major, BGR
};

class Camera {
 public:
  virtual ~Camera() = default;
  virtual ReadStatus grab(CameraFrame& out) = 0;
};

// ---- storage -------------------------------------------------------------------------------
class Storage {
 public:
  virtual ~Storage() = default;
  virtual std::size_t size() const = 0;
  // Return false if the range is outside size() or the device failed.
  virtual bool read(std::size_t offset, std::span<std::byte> out) = 0;
  virtual bool write(std::size_t offset, std::span<const std::byte> data) = 0;
};

// ---- console (CLI transport) ---------------------------------------------------------------
class Console {
 public:
  virtual ~Console() = default;
  // Non-blocking: copies up to out.size() pending bytes, returns how many.
  virtual std::size_t read(std::span<char> out) = 0;
  virtual void write(std::span<const char> text) = 0;
};

// ---- pilot input (RC link or terminal keyboard) --------------------------------------------
enum class ModeSwitch : uint8_t { kRate, kAngle, kAltitudeHold, kPositionHold, kAutonomous };

struct PilotSticks {
  uint64_t timestamp_us = 0;
  float roll = 0.0f;        // -1..1, right positive
  float pitch = 0.0f;       // -1..1, nose-up positive (stick back)
  float yaw = 0.0f;         // -1..1, clockwise (seen from above) positive
  float throttle = 0.0f;    // 0..1
  ModeSwitch mode = ModeSwitch::kAngle;
  bool arm = false;          // arm switch position
};

class PilotInput {
 public:
  virtual ~PilotInput() = default;
  virtual ReadStatus read(PilotSticks& out) = 0;
};

}  // namespace canopy::hal

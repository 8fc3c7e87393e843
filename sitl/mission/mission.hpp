// sitl/mission: scripted pilots for headless flights. Parses a mission script (one command a
// line, errors name the line) and turns it, step by step, into stick positions from the true
// vehicle state and sim time, the way a pilot would fly it. Also the stick state shared with
// the TUI and its RC-channel encoding. Host-only; no I/O, no clock.
//
// Script format (docs/sitl.md): '#' starts a comment; blank lines are ignored.
//   arm | disarm                 arm switch on / off (then 0.5 s for the firmware to react)
//   mode rate|angle|althold|poshold|auto
//   throttle T                   throttle stick 0..1 (kept until changed)
//   sticks R P Y T               raw sticks: roll, pitch, yaw -1..1, throttle 0..1
//   takeoff H                    climb to H m above ground (alt modes: throttle above centre;
//                                manual modes: the script closes the loop on throttle); not
//                                completed after 10 s + 4 s per metre of climb (at most 60 s)
//   hold S                       centre roll/pitch/yaw (alt modes: throttle centre) for S s
//   wait S                       keep the sticks as they are for S s
//   roll DEG | pitch DEG         attitude step: stick = DEG / angle_max (30 deg), held 2 s,
//                                then centred
//   yaw DEG                      turn DEG (positive clockwise from above): yaw stick 0.6 for as
//                                long as the firmware's heading setpoint needs (defaults
//                                rate_max_yaw 200 deg/s, expo 0.3), then centred; 3 s in all
//   move N E                     fly N m north and E m east (poshold), done within 0.3 m
//   land                         descend, wait for touchdown and the firmware's auto-disarm
#pragma once

#include <array>
#include <cstdint>
#include <optional>
#include <string>
#include <vector>

#include "sitl/airframe/airframe.hpp"

namespace canopy::sitl {

enum class FlightMode : uint8_t { kRate, kAngle, kAltHold, kPosHold, kAuto };
const char* mode_name(FlightMode m);
std::optional<FlightMode> parse_mode(const std::string& s);

struct Sticks {
  double roll = 0.0, pitch = 0.0, yaw = 0.0;   // -1..1 (pitch + = nose up)
  double throttle = 0.0;                       // 0..1
  bool arm = false;
  FlightMode mode = FlightMode::kAngle;
  bool operator==(const Sticks&) const = default;
};

// RCInput channels 1..6 in microseconds (TEAM.md channel map).
std::array<uint16_t, 6> rc_channels(const Sticks& s);

enum class Op : uint8_t { kArm, kDisarm, kMode, kThrottle, kSticks, kTakeoff, kHold, kWait,
                          kRoll, kPitch, kYaw, kMove, kLand };
const char* op_name(Op op);

struct MissionStep {
  Op op = Op::kWait;
  std::array<double, 4> arg{};
  FlightMode mode = FlightMode::kAngle;
  int line = 0;
  std::string text;        // the source line, trimmed
};

struct MissionParse {
  std::vector<MissionStep> steps;
  std::string error;       // "line 3: 'rol 20': unknown command 'rol'" (empty: ok)
  bool ok() const { return error.empty(); }
};
MissionParse parse_mission(const std::string& text);

// What happened during a step, for the summary and the tests.
struct StepReport {
  MissionStep step;
  uint64_t start_us = 0;
  uint64_t end_us = 0;
  bool completed = false;          // false: timed out
  // Per-kind metrics (NaN when not applicable).
  double drift_m = 0.0;            // hold: max horizontal distance from the start position
  double alt_error_m = 0.0;        // hold: max |altitude - altitude at start|
  double rise_time_s = -1.0;       // roll/pitch: 10 % -> 90 % of the step
  double overshoot_pct = 0.0;      // roll/pitch/yaw: beyond the target, % of the step
  double settle_time_s = -1.0;     // yaw: within 5 % of the step for good
  double disarm_time_s = -1.0;     // land: touchdown -> motors stopped
};

class MissionRunner {
 public:
  static constexpr double kAngleMaxDeg = 30.0;       // firmware param angle_max default
  static constexpr double kArmDelayS = 0.5;
  static constexpr double kStepHoldS = 2.0;
  static constexpr double kStepTimeoutS = 60.0;

  explicit MissionRunner(std::vector<MissionStep> steps) : steps_(std::move(steps)) {}
  // One call per physics step with the true state; motors_running: the last RawCommand had a
  // non-zero output. Returns the stick state to publish.
  const Sticks& update(const RigidState& s, bool motors_running);
  bool done() const { return index_ >= steps_.size(); }
  std::size_t step_count() const { return steps_.size(); }
  const std::vector<StepReport>& reports() const { return reports_; }
  const Sticks& sticks() const { return sticks_; }

 private:
  void begin(const RigidState& s);
  bool run_step(const RigidState& s, bool motors_running);
  void finish(const RigidState& s, bool completed);
  bool alt_mode() const { return sticks_.mode == FlightMode::kAltHold || sticks_.mode == FlightMode::kPosHold || sticks_.mode == FlightMode::kAuto; }

  std::vector<MissionStep> steps_;
  std::size_t index_ = 0;
  bool started_ = false;
  Sticks sticks_;
  std::vector<StepReport> reports_;
  StepReport cur_;
  // Step working state.
  Eigen::Vector3d start_pos_{0, 0, 0};
  double start_angle_ = 0.0;       // roll/pitch/yaw at the step start (rad)
  double peak_ = 0.0;
  double t10_ = -1.0, t90_ = -1.0;
  double last_outside_ = 0.0;
  uint64_t touchdown_us_ = 0;
  bool released_ = false;
  double yaw_sp_turned_ = 0.0;     // yaw: the firmware's heading setpoint change so far (rad)
  double hover_throttle_ = 0.55;
};

// Euler angles (roll, pitch, yaw) ZYX of a body-to-world quaternion, radians.
Eigen::Vector3d euler_zyx(const Eigen::Quaterniond& q);

}  // namespace canopy::sitl

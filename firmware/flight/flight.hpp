// flight: the composition root every board runs. FlightCore owns the stages
// (firmware/stages/*), the topics they meet on (firmware/topics), the vehicle state machine,
// the parameter store, the scheduler task table and the CLI, and wires each stage to a task:
// a task reads its stage's topics, calls it and publishes what it returns (docs/flight-core.md).
// It owns no hardware and reads time only through the hal::Clock it is given; all storage is
// fixed members (no heap), nothing blocks. One FlightCore per board, one thread.
//
// Tasks: the real-time chain per IMU sample at the loop rate: imu (imu_filter, estimator) ->
// rate (rate stage) -> motors (mixer/ESC stage); rx 100 Hz (pilot input); attitude 500 Hz
// (vehicle state machine, mode manager, attitude stage); position 100 Hz (slow sensors into the
// estimator, position stage, and in autonomous mode the guidance's setpoint); telemetry; cli;
// and the sliced network slot (10 Hz): with a camera and a prepared int8 engine the network
// stage grabs a frame, runs the network in bounded slices and hands the outputs to the guidance.
#pragma once

#include <array>
#include <cstddef>
#include <cstdint>
#include <span>
#include <string_view>

#include "firmware/base/base.hpp"
#include "firmware/console/console.hpp"
#include "firmware/hal/hal.hpp"
#include "firmware/params/params.hpp"
#include "firmware/scheduler/scheduler.hpp"
#include "firmware/stages/network/network.hpp"
#include "firmware/stages/sensor_check/sensor_check.hpp"
#include "firmware/topics/topics.hpp"
#include "firmware/hover_thrust/hover_thrust.hpp"
#include "firmware/vehicle/vehicle.hpp"

namespace canopy::nn {
class Int8Engine;
}

namespace canopy::flight {

// ---- the one parameter the composition owns (each stage declares its own beside it) ---------
struct CoreParams {
  int32_t loop_rate = 1000;
};
inline constexpr auto kCoreParams = params::table<CoreParams>({
    params::field(&CoreParams::loop_rate, "loop_rate", 1000, 100, 8000, "Hz",
                  "gyro loop (real-time chain) rate"),
});
static_assert(params::check_table(kCoreParams));

// ---- wiring --------------------------------------------------------------------------------
// What a board hands the core. clock, imu and esc are required; the rest may be null (a
// missing sensor makes the modes that need it unavailable, with a reason).
struct Devices {
  const hal::Clock* clock = nullptr;
  hal::Imu* imu = nullptr;
  hal::Magnetometer* mag = nullptr;
  hal::RangeFinder* range = nullptr;
  hal::OpticalFlow* flow = nullptr;
  hal::PilotInput* pilot = nullptr;
  hal::BatteryMonitor* battery = nullptr;   // null: no battery monitor (no battery failsafes)
  hal::EscOutput* esc = nullptr;
  hal::Console* console = nullptr;
  hal::Storage* storage = nullptr;
  // Clock used to measure task execution time (e.g. the host's steady clock under SITL
  // lockstep, where the schedule clock stands still during a step). Null: the schedule clock.
  const hal::Clock* measure_clock = nullptr;
  // Autonomy (optional): a camera and an int8 engine the board has already prepare()d with
  // its model and arena (both outlive the core). Either null: autonomous mode holds position.
  hal::Camera* camera = nullptr;
  nn::Int8Engine* network = nullptr;
};

// The network slot's rate: one frame grabbed and inferred per period.
inline constexpr uint32_t kNetworkSlotHz = 10;
// Multiply-accumulates the network runs per scheduler slice; the board sizes it so one slice
// stays within the slot's time budget on its CPU (host default).
inline constexpr uint64_t kDefaultNetworkSliceMacs = 250'000;

struct Options {
  // SITL lockstep: the chain runs once per on_gyro_sample() instead of on its own clock.
  bool chain_locked_to_imu = false;
  const char* board_name = "unknown";
  bool cli_echo = false;     // echo typed characters (a raw terminal); off for line-mode input
  bool cli_greet = true;     // print the banner and prompt at init
  uint64_t network_slice_macs = kDefaultNetworkSliceMacs;
  // A board's parameter table (e.g. gcs::kLinkParams.defs), registered after the core's and
  // loaded with them; static storage.
  std::span<const params::ParamDef> board_params{};
};

enum class InitError : uint8_t {
  kMissingDevice,     // clock, imu or esc is null
  kParams,            // a parameter table failed to register
  kScheduler,         // the task table was refused
  kConsole,           // a CLI command failed to register
};
enum class TaskError : uint8_t {
  kTooLate,           // add_task() after init()
  kFull,              // kMaxBoardTasks already added
};
const char* to_string(TaskError e);

// Board tasks (a flight log's writer): at most this many, added before init().
inline constexpr std::size_t kMaxBoardTasks = 2;
// Priority for a board's low-priority slot: below every flight task (rx, attitude, position,
// telemetry), level with the CLI, above the sliced network so a long inference cannot starve it.
inline constexpr uint8_t kPrioBoardLow = 2;
const char* to_string(InitError e);

// What the core knows, refreshed every attitude tick (read by the CLI, boards and tests).
struct Telemetry {
  uint64_t time_us = 0;
  std::array<float, 3> euler_deg{};        // roll, pitch, yaw
  std::array<float, 3> rates_dps{};        // filtered body rates
  std::array<float, 3> rate_sp_dps{};      // rate setpoint
  std::array<float, 3> euler_sp_deg{};     // attitude setpoint (angle-based modes)
  std::array<float, 3> position_ned_m{};
  std::array<float, 3> velocity_ned_m_s{};
  float altitude_m = 0.0f;                 // above ground (estimate)
  float collective = 0.0f;
  std::array<float, hal::kMaxMotors> motors{};
  uint8_t motor_count = 4;
  bool attitude_valid = false;
  bool altitude_valid = false;
  bool position_valid = false;
  bool gyro_calibrated = false;
  bool mixer_saturated = false;
  vehicle::Outputs vehicle{};
  hal::PilotSticks sticks{};
  uint64_t imu_age_us = UINT64_MAX;
  uint64_t rc_age_us = UINT64_MAX;
};

// Counters the `sensors` command prints.
struct SensorCounters {
  SaturatingCounter imu_samples, imu_faults, imu_rejected;
  SaturatingCounter mag_samples, mag_faults;
  SaturatingCounter range_samples, range_faults, range_rejected;
  SaturatingCounter flow_samples, flow_faults, flow_rejected;
  SaturatingCounter rc_samples, rc_faults;
  SaturatingCounter battery_samples, battery_rejected;
  SaturatingCounter motor_writes;
};

using stages::NetworkStatus;

// Implementation detail: the controllers, estimator and CLI live behind this (defined in
// flight.cpp) so the public header stays free of their templates.
struct Internals;
struct Tasks;

// Logged strings (a flight log's STATUSTEXT-like messages) for what changed from `prev` to `now`
// in vehicle_status: arming state, mode, each failsafe raised or cleared, the failsafe action.
// prev null: the first message (arming state and mode as they are). Calls fn once per change;
// text is at most kStatusTextChars and only valid during the call. (flight_status_text.cpp)
inline constexpr std::size_t kStatusTextChars = 64;
using StatusTextFn = void (*)(void* ctx, bool warning, const char* text);
void status_texts(const topics::VehicleStatus* prev, const topics::VehicleStatus& now, StatusTextFn fn, void* ctx);
// The same, following the Hub's vehicle_status: update() calls fn for each change published
// since the last call (one copy when there is news, a counter load otherwise).
class StatusTexts {
 public:
  void update(const topics::Hub& hub, StatusTextFn fn, void* ctx);

 private:
  topics::VehicleStatus last_{};
  uint32_t generation_ = 0;
};

class FlightCore {
 public:
  // Room for the stages, the topics and their subscriptions (Internals); checked at compile
  // time on every target.
  static constexpr std::size_t kInternalsBytes = 6144;
  static constexpr std::size_t kInternalsAlign = 16;   // Eigen fixed-size members

  explicit FlightCore(const Devices& devices, const Options& options = Options{});
  ~FlightCore();
  FlightCore(const FlightCore&) = delete;
  FlightCore& operator=(const FlightCore&) = delete;

  // Registers parameters, loads them from storage (defaults, said why, when it is empty or
  // corrupt), builds the task table and the CLI. Call once before running.
  Status<InitError> init();
  const params::LoadReport& load_report() const;

  // Lockstep: run every task due up to now_us (the board clock must already read now_us).
  std::size_t run_until(uint64_t now_us);
  // Main loop of a board with a free-running clock: one scheduler pass.
  bool run_once();
  // Lockstep: a new IMU sample at t_us is available (pairs with chain_locked_to_imu).
  void on_gyro_sample(uint64_t t_us);
  // Services the CLI outside the scheduler (a SITL board waiting for the simulator).
  void poll_cli();

  // A board task (periodic, not in the real-time chain; scheduler::periodic_task()) appended to
  // the core's table at init(), after the core's own. Before init() only; the table is fixed
  // (kMaxBoardTasks, no heap). init() fails with kScheduler when the scheduler refuses it.
  Status<TaskError> add_task(const scheduler::TaskDef& task);

  // Board-level CLI command (e.g. `bus` on SITL). Strings must outlive the core.
  Status<console::Error> add_command(const char* name, const char* help, console::Handler fn,
                                     void* ctx);
  // The same for a listing command: one row per CLI job (console::RowHandler).
  Status<console::Error> add_listing_command(const char* name, const char* help, console::RowHandler rows,
                                             void* ctx);

  // Executes one CLI line as if typed (tests, scripts); output goes to the device console.
  void execute_line(std::string_view line);

  // Every topic the stages publish (a logger or link iterates topics::Hub::kDescs / raw(i)).
  const topics::Hub& topics() const;
  // The one topic published from outside the core: a ground station's position target
  // (offboard, mission, takeoff modes; firmware/gcs is its only publisher).
  topics::Topic<topics::TrajectorySetpoint>& trajectory_input();
  const Telemetry& telemetry() const { return telemetry_; }
  const SensorCounters& sensor_counters() const { return counters_; }
  const NetworkStatus& network_status() const;
  const hover_thrust::Status& hover_status() const;   // the position stage's estimator
  const stages::SensorCheck& sensor_check() const;      // gyro / rangefinder plausibility
  vehicle::Vehicle& vehicle() { return vehicle_; }
  const vehicle::Vehicle& vehicle() const { return vehicle_; }
  scheduler::Scheduler& scheduler() { return scheduler_; }
  const scheduler::Scheduler& scheduler() const { return scheduler_; }
  params::ParamStore& params() { return params_; }
  const Options& options() const { return options_; }
  const Devices& devices() const { return devices_; }

 private:
  friend struct Internals;
  friend struct Tasks;
  void publish_vehicle_status(uint64_t now_us);
  Devices devices_;
  Options options_;
  params::ParamStore params_;
  scheduler::Scheduler scheduler_;
  vehicle::Vehicle vehicle_;
  Telemetry telemetry_{};
  SensorCounters counters_{};
  params::LoadReport load_report_{};
  std::array<scheduler::TaskDef, kMaxBoardTasks> board_tasks_{};
  std::size_t board_task_count_ = 0;
  bool initialised_ = false;
  Internals* in_ = nullptr;   // points into storage_ (placement-constructed, never heap)
  alignas(kInternalsAlign) std::array<std::byte, kInternalsBytes> storage_{};
};

}  // namespace canopy::flight

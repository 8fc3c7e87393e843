// boards/sitl: the firmware as a SITL process (`canopy-fw`). The board is plumbing only: a
// lockstep clock that follows RawIMU timestamps and charges the firmware's own CPU time against
// its deadlines, a file-backed hal::Storage for --params, the CLI transport on stdio or a Unix
// socket, the camera (a sitl/camera_link slot), the int8 model loaded at init, the network
// CSV log, and flag parsing. The flight logic is FlightCore.
// Host/POSIX only. Nothing here allocates per frame (model, arena and frame copy: at init).
#pragma once

#include <array>
#include <cstddef>
#include <cstdint>
#include <cstdio>
#include <memory>
#include <span>
#include <string>
#include <utility>
#include <vector>

#include "firmware/hal/hal.hpp"
#include "nn/engine/engine.hpp"
#include "nn/format/format.hpp"
#include "sitl/camera_link/camera_link.hpp"

namespace canopy::boards::sitl {

namespace camera_link = ::canopy::sitl::camera_link;

// ---- flags ---------------------------------------------------------------------------------
enum class ConsoleKind : uint8_t { kStdio, kUnix, kNone };

struct Options {
  std::string bus;                 // --bus vcan0 | local:NAME (required)
  ConsoleKind console = ConsoleKind::kStdio;
  std::string console_path;        // --console unix:PATH
  std::string params_file;         // --params FILE (empty: parameters live in memory only)
  uint32_t loop_rate_hz = 1000;    // --loop-rate HZ (gyro loop; the RawIMU rate under lockstep)
  std::string camera_name;         // --camera NAME (sitl/camera_link slot; empty: no camera)
  std::string model_file;          // --model FILE (int8 .mtrl; empty: no network)
  std::string network_log;         // --network-log FILE (CSV, one row per network output)
  uint64_t network_slice_macs = 0; // --network-slice-macs N (0: kDefaultSliceMacs)
  double cpu_scale = 1.0;          // --cpu-scale X (firmware time per host CPU time)
  std::vector<std::pair<std::string, std::string>> sets;   // --set NAME=VALUE, in order
  std::string mavlink;             // --mavlink udp:... (empty or "off": no MAVLink port)
  std::string summary_file;        // --summary FILE (end-of-run summary as JSON; empty: none)
  std::string ulog_file;           // --ulog FILE (ULog flight log; empty: none)
  std::string log_dir;             // --log-dir DIR (logs MAVLink serves; empty: --ulog's folder)
  bool help = false;
};

struct ParseResult {
  bool ok = false;
  Options options;
  std::string error;               // one line naming the bad flag or value
};

// Parses argv (argv[0] is skipped). Never exits; main() prints error + usage and exits 2.
ParseResult parse_options(int argc, const char* const* argv);
const char* usage();

// MACs per network slice in SITL: 16.8 M-MAC f405 inference in 68 slices (one per 1 ms step,
// within the 100 ms slot), a few tens of microseconds per slice on a desktop core. Fixed (not
// timed at start-up) so the same seed flies the same autonomous trajectory.
inline constexpr uint64_t kDefaultSliceMacs = 250'000;
inline constexpr uint64_t kMaxSliceMacs = 4'000'000'000ULL;
inline constexpr double kMinCpuScale = 0.01;
inline constexpr double kMaxCpuScale = 1000.0;

// ---- clock ---------------------------------------------------------------------------------
// The CPU time this thread has used (CLOCK_THREAD_CPUTIME_ID), microseconds. Not wall time: a
// host that preempts the process does not make the firmware look slow.
class ThreadCpuClock final : public hal::Clock {
 public:
  uint64_t now_us() const override;
};

// Lockstep clock with honest deadlines. Step k starts when its RawIMU (time t_k) has arrived
// AND the firmware has finished the work of the steps before it, as on a flight controller
// whose loop is late when the previous pass ran long:
//   b_k = max(t_k, b_{k-1} + scale * w_{k-1}),   w = firmware CPU time of a step
// (thread CPU time from begin_step() to end_step(): the scheduler pass and the RawCommand, not
// the wait for the simulator; a host that preempts the process does not make it look slow).
// now_us() reads b_k for the whole step: t_k exactly while the firmware keeps up (so runs stay
// bit-reproducible), later than t_k once work spilled past the next sample; the scheduler then
// sees the real-time chain start late (its `late` count and jitter) as on the target.
// Two CPU-clock reads per step. Never goes backwards.
class DeadlineClock final : public hal::Clock {
 public:
  // `cpu` (usually a ThreadCpuClock) must outlive this; scale within [kMinCpuScale, kMaxCpuScale].
  explicit DeadlineClock(const hal::Clock& cpu, double scale = 1.0) : cpu_(&cpu), scale_(scale) {}
  uint64_t now_us() const override { return step_us_; }
  // A new step for a sample taken at sample_us.
  void begin_step(uint64_t sample_us);
  // The step's work is done (after the RawCommand went out).
  void end_step();
  uint64_t steps() const { return steps_; }
  uint64_t late_steps() const { return late_steps_; }       // steps with b_k > t_k
  uint64_t last_lateness_us() const { return last_late_us_; } // b_k - t_k of the last step
  uint64_t last_work_us() const { return last_work_us_; }     // scale * w_{k-1}
  uint64_t max_lateness_us() const { return max_lateness_us_; }
  double scale() const { return scale_; }

 private:
  const hal::Clock* cpu_;
  double scale_;
  uint64_t step_us_ = 0;
  uint64_t cpu_mark_us_ = 0;
  uint64_t steps_ = 0;
  uint64_t late_steps_ = 0;
  uint64_t last_late_us_ = 0;
  uint64_t last_work_us_ = 0;
  uint64_t work_us_ = 0;        // scaled CPU of the step that ended last
  bool in_step_ = false;
  uint64_t max_lateness_us_ = 0;
};

// ---- camera ----------------------------------------------------------------------------------
// hal::Camera over the sitl/camera_link slot NAME, in the lockstep: begin_step(t) with each
// step's sample time (the RawIMU timestamp), and grab() returns the newest frame the simulator
// published at or before t (never one it has already written for a later step), so the frame a
// step gets is a function of the simulation, not of scheduling. The simulator creates the slot
// before its first RawIMU; grab() opens it (one attempt) when it is not open yet, so the first
// frame a step can see does not depend on the board's wall-clock retries either. Until then
// grab() says kNoData (the network slot counts no_frame, autonomous mode holds). A frame whose
// size is not the model's input is refused (kFault) and remembered in size_mismatch() so the
// board can stop with the reason.
class SlotCamera final : public hal::Camera {
 public:
  void configure(const std::string& name, int expect_w, int expect_h) {
    name_ = name;
    expect_w_ = expect_w;
    expect_h_ = expect_h;
  }
  // One attempt to map the slot (no wait). True once open.
  bool try_open(camera_link::LinkError& why);
  bool is_open() const { return open_; }
  // The lockstep time of the step about to run (the RawIMU sample time, not the deadline
  // clock's possibly later start): frames published after it stay unseen in this step.
  void begin_step(uint64_t sample_us) { step_us_ = sample_us; }
  hal::ReadStatus grab(hal::CameraFrame& out) override;
  bool size_mismatch() const { return mismatch_; }
  uint32_t bad_width() const { return bad_w_; }
  uint32_t bad_height() const { return bad_h_; }
  const std::string& name() const { return name_; }
  const camera_link::FrameReader& reader() const { return reader_; }

 private:
  camera_link::FrameReader reader_;
  std::string name_;
  int expect_w_ = 0, expect_h_ = 0;
  uint64_t step_us_ = 0;
  bool open_ = false;
  bool mismatch_ = false;
  uint32_t bad_w_ = 0, bad_h_ = 0;
};

// ---- model -----------------------------------------------------------------------------------
// An int8 .mtrl read from a file, validated (nn::format::decode), and an Int8Engine prepared
// on an arena of its preset's size. Everything is allocated here, once, at init.
class LoadedModel {
 public:
  // Returns false with a one-line reason naming the file (missing, unreadable, not an int8
  // model, corrupt, unknown preset).
  bool load(const std::string& path, std::string& error);
  nn::Int8Engine& engine() { return engine_; }
  const nn::Preset& preset() const { return *preset_; }
  std::size_t file_bytes() const { return file_size_; }

 private:
  struct Free {
    void operator()(std::byte* p) const;
  };
  std::unique_ptr<std::byte, Free> file_;
  std::unique_ptr<std::byte, Free> arena_;
  std::size_t file_size_ = 0;
  nn::format::ModelView view_{};
  const nn::Preset* preset_ = nullptr;
  nn::Int8Engine engine_;
};

// ---- network log -----------------------------------------------------------------------------
// CSV, one row per network output the firmware received: see kNetworkLogHeader.
inline constexpr const char* kNetworkLogHeader =
    "time_us,frame_us,x,y,z,qw,qx,qy,qz,result,est_n_m,est_e_m,est_d_m,est_height_m,est_yaw_deg,"
    "est_valid";
class NetworkLog {
 public:
  NetworkLog() = default;
  ~NetworkLog();
  NetworkLog(const NetworkLog&) = delete;
  NetworkLog& operator=(const NetworkLog&) = delete;
  bool open(const std::string& path, std::string& error);
  bool is_open() const { return f_ != nullptr; }
  // result: "accepted" or a short reject reason (see result_token()).
  void row(uint64_t time_us, uint64_t frame_us, std::span<const float, 7> v, const char* result,
           std::span<const float, 3> est_ned, float est_height, float est_yaw_deg, bool est_valid);
  void flush();

 private:
  std::FILE* f_ = nullptr;
};
// autonomy::Reason index -> CSV token ("accepted", "not_finite", "waypoint_range", ...).
const char* result_token(uint8_t reason);

// ---- end-of-run summary (--summary FILE) ------------------------------------------------------
// The same facts as the "canopy-fw: task/deadline/network" lines on stderr, as one JSON object
// (summary_json() lists the keys); the counterpart of canopy-sim's --json.
inline constexpr int kSummaryVersion = 1;
struct TaskSummary {
  std::string name;
  uint32_t runs = 0, jobs = 0, overruns = 0, late = 0, missed = 0, max_us = 0, avg_us = 0;
};
struct RunSummary {
  int exit_code = 0;
  uint64_t steps = 0;                  // lockstep steps (RawIMU frames) flown
  double sim_time_s = 0.0;
  uint32_t raw_commands = 0, rx_rejected = 0, imu_ok = 0;
  std::vector<TaskSummary> tasks;
  uint64_t deadline_steps = 0, late_steps = 0, max_late_us = 0;
  double cpu_scale = 1.0;
  bool network_present = false;
  uint32_t frames = 0, inferences = 0, accepted = 0, rejected = 0, no_frame = 0,
           camera_faults = 0, engine_errors = 0, aborted = 0, last_slices = 0, fence_turns = 0;
  std::vector<std::pair<std::string, uint32_t>> rejected_by_reason;   // result_token() names
  std::string hold_reason;
  struct FailsafeEvent {
    std::string name;                  // vehicle::to_string(Failsafe)
    double time_s = 0.0;               // when it was raised
    std::string detail;                // what tripped it (a frozen reading, a silent sensor)
  };
  std::vector<FailsafeEvent> failsafes;   // every failsafe raised, in order (at most kMaxFailsafeEvents)
  static constexpr std::size_t kMaxFailsafeEvents = 32;
  bool camera = false;                 // a camera slot was given
  std::string camera_slot;
  uint64_t camera_last_frame = 0, camera_torn_reads = 0, camera_overrun_reads = 0;
  struct UlogTopic {
    std::string name;
    uint16_t rate_hz = 0;              // ulog::kEveryNewSample (0): every new sample
    std::vector<std::string> fields;   // the topic's StructDesc fields, in order
  };
  uint32_t failsafes_raised = 0;       // bit i: vehicle::Failsafe(i) was active at some step
  bool battery = false;                // a battery_status was published
  float battery_voltage_v = 0.0f, battery_voltage_cell_v = 0.0f, battery_remaining = -1.0f;
  uint8_t battery_cells = 0;
  std::string battery_warning;         // battery::Warning name
  bool battery_connected = false;
  uint32_t battery_samples = 0, battery_rejected = 0;
  bool ulog = false;                   // --ulog was given
  std::vector<UlogTopic> ulog_topics;  // what the logger was configured to log
  std::string ulog_file, ulog_state, ulog_stop_reason;
  uint64_t ulog_bytes = 0;
  uint32_t ulog_messages = 0, ulog_dropped = 0, ulog_dropouts = 0, ulog_sink_errors = 0,
           ulog_param_changes = 0, ulog_ring_peak = 0;
};
// {"version", "exit_code", "shutdown": {steps, sim_time_s, raw_commands, rx_rejected, imu_ok},
//  "tasks": {NAME: {runs, jobs, overruns, late, missed, max_us, avg_us}},
//  "deadline": {steps, late_steps, max_late_us, cpu_scale},
//  "network": {present, frames, inferences, accepted, rejected, no_frame, camera_faults,
//              engine_errors, aborted, last_slices, REASON..., fence_turns, hold_reason},
//  "failsafes": [{name, time_s, detail}] (every failsafe raised, in order),
//  "camera": {slot, last_frame, torn_reads, overrun_reads} (only with --camera),
//  "failsafes_raised": [NAME...] (vehicle::Failsafe names active at any step),
//  "battery": {voltage_v, voltage_cell_v, cell_count, remaining, warning, connected, samples,
//              rejected} (only once a battery_status was published),
//  "ulog": {file, state, stop_reason, bytes, messages, dropped_messages, dropouts,
//           sink_errors, param_changes, ring_peak, topics: {NAME: {rate_hz, fields}}}
//           (only with --ulog)}
std::string summary_json(const RunSummary& s);
// Creates (truncates) path now, so a path that cannot be written fails before the flight.
bool summary_open(const std::string& path, std::string& error);
// Whether an output file (--ulog, --summary, --network-log) could be created at path, asked
// without creating anything: its folder exists and is writable, and path, if there, is a
// writable file. main() asks before it opens the bus, so a refused start leaves no file behind.
// error: "FLAG PATH: cannot create: <cause>".
bool output_path_ok(const char* flag, const std::string& path, std::string& error);
bool summary_write(const std::string& path, const std::string& text, std::string& error);

// ---- storage -------------------------------------------------------------------------------
// Storage of kSize bytes mirrored in a file. A missing file reads as erased (0xFF); a file of
// another size is reported by open() and treated as erased (the params store then says the
// image was empty/corrupt and uses defaults). write() updates the file at once (flushed).
class FileStorage final : public hal::Storage {
 public:
  static constexpr std::size_t kSize = 8192;
  // Returns false with a message when the file cannot be read or created.
  bool open(const std::string& path, std::string& message);
  std::size_t size() const override { return kSize; }
  bool read(std::size_t offset, std::span<std::byte> out) override;
  bool write(std::size_t offset, std::span<const std::byte> data) override;
  const std::string& path() const { return path_; }

 private:
  std::string path_;
  std::array<std::byte, kSize> bytes_{};
  bool open_ = false;
};

// ---- console -------------------------------------------------------------------------------
// CLI transport over a file descriptor pair (stdio) or a Unix stream socket that accepts one
// client at a time (the TUI pane connects, disconnects, reconnects). Non-blocking both ways.
class PosixConsole final : public hal::Console {
 public:
  PosixConsole() = default;
  ~PosixConsole() override;
  PosixConsole(const PosixConsole&) = delete;
  PosixConsole& operator=(const PosixConsole&) = delete;

  bool open_stdio(std::string& message);
  bool open_unix(const std::string& path, std::string& message);
  std::size_t read(std::span<char> out) override;
  void write(std::span<const char> text) override;
  bool connected() const { return out_fd_ >= 0; }
  // A client (or stdin) is attached and has text pending or hung up; listening fd otherwise.
  int poll_fd() const { return in_fd_ >= 0 ? in_fd_ : listen_fd_; }

 private:
  void accept_client();
  void drop_client();
  int listen_fd_ = -1;
  int in_fd_ = -1;
  int out_fd_ = -1;
  bool is_socket_ = false;
  std::string path_;
};

}  // namespace canopy::boards::sitl

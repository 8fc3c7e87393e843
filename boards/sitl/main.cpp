// canopy-fw: the Canopy firmware as a SITL process. Joins the bus as DroneCAN node 1 and runs
// FlightCore in lockstep with the simulator (see TEAM contract and boards/sitl/README.md).
#include <poll.h>
#include <signal.h>
#include <unistd.h>

#include <chrono>
#include <cstdio>
#include <cstring>
#include <string>
#include <vector>

#include "canopy_version.hpp"
#include "boards/sitl/flight_log.hpp"
#include "boards/sitl/log_dir.hpp"
#include "boards/sitl/mavlink_port.hpp"
#include "boards/sitl/sitl.hpp"
#include "drivers/dronecan_node/dronecan_node.hpp"
#include "drivers/socketcan/socketcan.hpp"
#include "firmware/battery/battery.hpp"
#include "firmware/flight/flight.hpp"
#include "nn/model/model.hpp"

namespace {

using namespace canopy;
using boards::sitl::ConsoleKind;

volatile sig_atomic_t g_stop = 0;
void on_signal(int) { g_stop = 1; }

constexpr uint32_t kIdleWaitUs = 20'000;           // CLI stays responsive while the sim is idle
constexpr uint64_t kImuMissingUs = 20'000;         // RawIMU absent this long: follow range time
constexpr uint32_t kIdleAnnouncePeriod = 50;        // idle waits (~1 s) between NodeStatus
constexpr int kExitBadFlags = 2;
constexpr uint64_t kCameraRetryUs = 100'000;       // wall time between slot open attempts
constexpr uint64_t kCameraWarnUs = 5'000'000;      // say so once if the slot is still missing
constexpr std::size_t kMaxFrameBytes = 224 * 224 * 3;   // largest preset input (paper)
constexpr uint8_t kGreyLevel = 128;
constexpr uint64_t kLateStepsReported = 20;         // deadline lines printed, then counted only
constexpr int kExitRuntime = 1;
// Once the simulator has stepped us, this long without a frame from it (wall time) means it
// died or hangs: canopy-fw says so and exits instead of waiting forever.
constexpr uint64_t kSimulatorSilentUs = 1'000'000;

// Host steady clock: measures task execution time while the lockstep clock stands still.
class SteadyClock final : public hal::Clock {
 public:
  uint64_t now_us() const override {
    return static_cast<uint64_t>(std::chrono::duration_cast<std::chrono::microseconds>(
                                     std::chrono::steady_clock::now() - origin_)
                                     .count());
  }

 private:
  std::chrono::steady_clock::time_point origin_ = std::chrono::steady_clock::now();
};

// Storage in memory when no --params file is given.
class RamStorage final : public hal::Storage {
 public:
  std::size_t size() const override { return bytes_.size(); }
  bool read(std::size_t offset, std::span<std::byte> out) override {
    if (offset > bytes_.size() || out.size() > bytes_.size() - offset) return false;
    std::memcpy(out.data(), bytes_.data() + offset, out.size());
    return true;
  }
  bool write(std::size_t offset, std::span<const std::byte> data) override {
    if (offset > bytes_.size() || data.size() > bytes_.size() - offset) return false;
    std::memcpy(bytes_.data() + offset, data.data(), data.size());
    return true;
  }
  RamStorage() { bytes_.fill(std::byte{0xFF}); }

 private:
  std::array<std::byte, boards::sitl::FileStorage::kSize> bytes_{};
};

// The core writes motor commands here; the loop publishes exactly one RawCommand per step.
class LatchEsc final : public hal::EscOutput {
 public:
  void write(const hal::MotorCommand& cmd) override { last_ = cmd; }
  const hal::MotorCommand& last() const { return last_; }

 private:
  hal::MotorCommand last_{};
};

struct Board {
  socketcan::Bus* bus = nullptr;
  dronecan_node::DroneCanNode* node = nullptr;
  uint64_t steps = 0;
  uint64_t range_clock_steps = 0;
  uint64_t sim_elapsed_us = 0;
};

void cmd_bus(void* ctx, console::Args, console::Output& out) {
  auto* b = static_cast<Board*>(ctx);
  out.println("bus %s  steps %llu (range-clocked %llu)  lost %llu", b->bus->describe(),
              static_cast<unsigned long long>(b->steps),
              static_cast<unsigned long long>(b->range_clock_steps),
              static_cast<unsigned long long>(b->bus->lost_frames()));
  char stats[256];
  dronecan::format_stats(b->node->rx_stats(), stats);
  out.println("rx %s", stats);
  const auto& s = b->node->stats();
  for (std::size_t i = 0; i < dronecan_node::kInputCount; ++i) {
    const auto in = static_cast<dronecan_node::Input>(i);
    out.println("  %-10s ok %u bad_frame %u out_of_range %u not_finite %u rx_failsafe %u",
                dronecan_node::to_string(in), s.accepted_count(in),
                s.rejected_count(in, dronecan_node::Reject::kBadFrame),
                s.rejected_count(in, dronecan_node::Reject::kOutOfRange),
                s.rejected_count(in, dronecan_node::Reject::kNotFinite),
                s.rejected_count(in, dronecan_node::Reject::kRxFailsafe));
  }
  out.println("tx raw_command %u node_status %u busy %u fault %u  rx ignored %u",
              s.raw_commands_sent.value, s.node_status_sent.value,
              s.tx_errors[static_cast<std::size_t>(dronecan_node::TxError::kBusy)].value,
              s.tx_errors[static_cast<std::size_t>(dronecan_node::TxError::kFault)].value,
              s.ignored.value);
  const uint64_t window = b->sim_elapsed_us > 0 ? b->sim_elapsed_us : 1;
  char load[2048];
  const std::size_t n = b->bus->load().format(window, load);
  out.println("load over %.3f s of simulated time:", static_cast<double>(window) * 1e-6);
  out.write(std::string_view(load, n));
  out.write("\r\n");
}

void cmd_esc(void* ctx, console::Args, console::Output& out) {
  auto* b = static_cast<Board*>(ctx);
  const auto& cmd = b->node->last_command();
  for (std::size_t i = 0; i < b->node->config().esc_count; ++i) {
    const auto& t = b->node->esc_telemetry(i);
    out.println("esc%zu cmd %5d  rpm %6d  %5.2f V %5.2f A  %s", i, cmd.cmd[i], static_cast<int>(t.rpm),
                static_cast<double>(t.voltage), static_cast<double>(t.current),
                t.received_us == dronecan_node::kNeverUs ? "(no status)" : "");
  }
}

// End-of-run lines for people (programs read the same facts from --summary JSON):
//   canopy-fw: task NAME runs=.. jobs=.. overruns=.. late=.. missed=.. max_us=.. avg_us=..
//   canopy-fw: deadline steps=.. late_steps=.. max_late_us=.. cpu_scale=..
//   canopy-fw: network present=.. frames=.. inferences=.. accepted=.. rejected=.. no_frame=..
//              camera_faults=.. engine_errors=.. aborted=.. last_slices=.. REASON=.. ...
void print_summary(flight::FlightCore& core, const boards::sitl::DeadlineClock& clock) {
  const scheduler::Scheduler& sch = core.scheduler();
  for (std::size_t i = 0; i < sch.task_count(); ++i) {
    const scheduler::TaskStats& st = sch.stats(i);
    std::fprintf(stderr,
                 "canopy-fw: task %s runs=%u jobs=%u overruns=%u late=%u missed=%u max_us=%u "
                 "avg_us=%u\n",
                 sch.task(i).name, st.runs.value, st.jobs.value, st.overruns.value, st.late.value,
                 st.missed.value, st.max_exec_us, st.avg_exec_us());
  }
  std::fprintf(stderr, "canopy-fw: deadline steps=%llu late_steps=%llu max_late_us=%llu cpu_scale=%g\n",
               static_cast<unsigned long long>(clock.steps()),
               static_cast<unsigned long long>(clock.late_steps()),
               static_cast<unsigned long long>(clock.max_lateness_us()), clock.scale());
  const flight::NetworkStatus& ns = core.network_status();
  std::fprintf(stderr,
               "canopy-fw: network present=%d frames=%u inferences=%u accepted=%u rejected=%u "
               "no_frame=%u camera_faults=%u engine_errors=%u aborted=%u last_slices=%u",
               ns.present ? 1 : 0, ns.frames.value, ns.inferences.value, ns.accepted.value,
               ns.rejected.value, ns.no_frame.value, ns.camera_faults.value,
               ns.engine_errors.value, ns.aborted.value, ns.last_job_slices);
  for (std::size_t i = 1; i < ns.rejected_by_reason.size(); ++i) {
    std::fprintf(stderr, " %s=%u", boards::sitl::result_token(static_cast<uint8_t>(i)),
                 ns.rejected_by_reason[i]);
  }
  std::fprintf(stderr, " fence_turns=%u hold_reason=\"%s\"\n", ns.fence_turns, ns.hold_reason);
  const hover_thrust::Status& hs = core.hover_status();
  std::fprintf(stderr, "canopy-fw: vehicle disarm_reason=%s hover_thrust=%.4f hover_std=%.4f hover_fused=%u\n",
               vehicle::to_string(core.vehicle().last_disarm_reason()),
               static_cast<double>(hs.hover_thrust), static_cast<double>(hs.std), hs.fused);
}

// What tripped a failsafe, in words (the summary's failsafes[].detail).
const char* failsafe_detail(const flight::FlightCore& core, vehicle::Failsafe f) {
  switch (f) {
    case vehicle::Failsafe::kSensorTimeout: return "no IMU sample";
    case vehicle::Failsafe::kPilotLinkLoss: return "no pilot input";
    case vehicle::Failsafe::kBatteryLow: return "battery low";
    case vehicle::Failsafe::kBatteryCritical: return "battery critical";
    case vehicle::Failsafe::kBatteryTelemetryLoss: return "no battery sample";
    case vehicle::Failsafe::kRangeLoss:
      return core.sensor_check().range_frozen() ? "rangefinder reading frozen" : "no rangefinder sample";
    case vehicle::Failsafe::kFlowLoss: return "no optical-flow sample";
    case vehicle::Failsafe::kGyroStuck: return "gyro bit-identical on every axis";
  }
  return "";
}

// Each failsafe raised is named once on stderr and kept for the summary.
void report_failsafes(const flight::FlightCore& core, uint64_t step_us, uint8_t& said,
                      std::vector<boards::sitl::RunSummary::FailsafeEvent>& events) {
  const vehicle::Outputs& o = core.vehicle().outputs();
  for (std::size_t i = 0; i < vehicle::kFailsafeCount; ++i) {
    const auto bit = static_cast<uint8_t>(1u << i);
    const bool on = (o.failsafes & bit) != 0;
    if (on && (said & bit) == 0) {
      const auto f = static_cast<vehicle::Failsafe>(i);
      const double t_s = static_cast<double>(step_us) * 1e-6;
      std::fprintf(stderr, "canopy-fw: FAILSAFE %s (%s) at t=%.3f s: %s\n", vehicle::to_string(f),
                   failsafe_detail(core, f), t_s, vehicle::to_string(vehicle::kFailsafeTable[i].action));
      if (events.size() < boards::sitl::RunSummary::kMaxFailsafeEvents)
        events.push_back({vehicle::to_string(f), t_s, failsafe_detail(core, f)});
    }
    said = static_cast<uint8_t>(on ? (said | bit) : (said & ~bit));
  }
}

// MAVLink PARAM_SET is refused while armed, as the CLI's `set` is.
const char* refuse_while_armed(void* core) {
  return static_cast<flight::FlightCore*>(core)->vehicle().outputs().armed() ? "vehicle is armed" : nullptr;
}

// The end-of-run facts print_summary() prints, for --summary (main() adds the shutdown ones).
boards::sitl::RunSummary collect_summary(const flight::FlightCore& core,
                                         const boards::sitl::DeadlineClock& clock) {
  boards::sitl::RunSummary r;
  const scheduler::Scheduler& sch = core.scheduler();
  for (std::size_t i = 0; i < sch.task_count(); ++i) {
    const scheduler::TaskStats& st = sch.stats(i);
    r.tasks.push_back({sch.task(i).name, st.runs.value, st.jobs.value, st.overruns.value,
                       st.late.value, st.missed.value, st.max_exec_us, st.avg_exec_us()});
  }
  r.deadline_steps = clock.steps();
  r.late_steps = clock.late_steps();
  r.max_late_us = clock.max_lateness_us();
  r.cpu_scale = clock.scale();
  topics::BatteryStatus bs{};
  if (core.topics().get<topics::BatteryStatus>().read(bs) != 0) {
    r.battery = true;
    r.battery_voltage_v = bs.voltage_v;
    r.battery_voltage_cell_v = bs.voltage_cell_v;
    r.battery_cells = bs.cell_count;
    r.battery_remaining = bs.remaining;
    r.battery_warning = battery::to_string(static_cast<battery::Warning>(bs.warning));
    r.battery_connected = bs.connected;
  }
  r.battery_samples = core.sensor_counters().battery_samples.value;
  r.battery_rejected = core.sensor_counters().battery_rejected.value;
  const flight::NetworkStatus& ns = core.network_status();
  r.network_present = ns.present;
  r.frames = ns.frames.value;
  r.inferences = ns.inferences.value;
  r.accepted = ns.accepted.value;
  r.rejected = ns.rejected.value;
  r.no_frame = ns.no_frame.value;
  r.camera_faults = ns.camera_faults.value;
  r.engine_errors = ns.engine_errors.value;
  r.aborted = ns.aborted.value;
  r.last_slices = ns.last_job_slices;
  for (std::size_t i = 1; i < ns.rejected_by_reason.size(); ++i) {
    r.rejected_by_reason.emplace_back(boards::sitl::result_token(static_cast<uint8_t>(i)),
                                      ns.rejected_by_reason[i]);
  }
  r.fence_turns = ns.fence_turns;
  r.hold_reason = ns.hold_reason;
  return r;
}

}  // namespace

int main(int argc, char** argv) {
  if (const int rc = canopy::tool_info_flags(argc, argv, "canopy-fw", nullptr); rc >= 0) return rc;
  const auto parsed = boards::sitl::parse_options(argc, argv);
  if (!parsed.ok) {
    std::fprintf(stderr, "canopy-fw: error: %s\n%s", parsed.error.c_str(), boards::sitl::usage());
    return kExitBadFlags;
  }
  const auto& opt = parsed.options;
  if (opt.help) {
    std::fputs(boards::sitl::usage(), stdout);
    return 0;
  }

  std::string msg;
  // The output files first: a path that cannot be written refuses the start before anything
  // (console socket, params file, bus segment) is created.
  for (const auto& [flag, path] : {std::pair{"--ulog", &opt.ulog_file}, std::pair{"--summary", &opt.summary_file},
                                   std::pair{"--network-log", &opt.network_log}}) {
    if (!path->empty() && !boards::sitl::output_path_ok(flag, *path, msg)) {
      std::fprintf(stderr, "canopy-fw: error: %s\n", msg.c_str());
      return kExitBadFlags;
    }
  }

  boards::sitl::PosixConsole console;
  bool console_ok = true;
  if (opt.console == ConsoleKind::kStdio) console_ok = console.open_stdio(msg);
  if (opt.console == ConsoleKind::kUnix) console_ok = console.open_unix(opt.console_path, msg);
  if (!console_ok) {
    std::fprintf(stderr, "canopy-fw: error: %s\n", msg.c_str());
    return kExitRuntime;
  }
  if (opt.console != ConsoleKind::kNone) std::fprintf(stderr, "canopy-fw: %s\n", msg.c_str());

  boards::sitl::FileStorage file_storage;
  RamStorage ram_storage;
  hal::Storage* storage = &ram_storage;
  if (!opt.params_file.empty()) {
    if (!file_storage.open(opt.params_file, msg)) {
      std::fprintf(stderr, "canopy-fw: error: %s\n", msg.c_str());
      return kExitRuntime;
    }
    std::fprintf(stderr, "canopy-fw: %s\n", msg.c_str());
    storage = &file_storage;
  } else {
    std::fprintf(stderr, "canopy-fw: parameters in memory only (no --params FILE)\n");
  }

  // Autonomy: the model first (a bad file stops here, exit 2, before the bus is joined), then
  // the camera slot.
  boards::sitl::LoadedModel model;
  const bool have_model = !opt.model_file.empty();
  const uint64_t slice_macs =
      opt.network_slice_macs != 0 ? opt.network_slice_macs : boards::sitl::kDefaultSliceMacs;
  if (have_model) {
    if (!model.load(opt.model_file, msg)) {
      std::fprintf(stderr, "canopy-fw: error: %s\n", msg.c_str());
      return kExitBadFlags;
    }
    const nn::Preset& p = model.preset();
    const auto macs = static_cast<uint64_t>(nn::preset_macs(p));
    // One inference on a grey frame: proves the engine runs and says what a slice costs here.
    static std::array<uint8_t, kMaxFrameBytes> grey{};
    const std::size_t frame_bytes = static_cast<std::size_t>(p.input_h * p.input_w * 3);
    nn::Outputs probe{};
    double infer_ms = 0.0;
    if (frame_bytes <= grey.size()) {
      grey.fill(kGreyLevel);
      boards::sitl::ThreadCpuClock cpu;
      const uint64_t c0 = cpu.now_us();
      const auto ran = model.engine().run(nn::ImageView{grey.data(), p.input_h, p.input_w}, probe);
      infer_ms = static_cast<double>(cpu.now_us() - c0) * 1e-3;
      if (!ran) {
        std::fprintf(stderr, "canopy-fw: error: --model %s: inference failed: %s\n",
                     opt.model_file.c_str(), ran.error().what());
        return kExitBadFlags;
      }
    }
    const uint64_t slices = (macs + slice_macs - 1) / slice_macs;
    std::fprintf(stderr,
                 "canopy-fw: model %s (preset %.*s, input %dx%d BGR, int8, %zu bytes, %.1f M MACs, "
                 "kernels %s): one inference %.2f ms CPU here; %llu MACs per slice -> %llu slices "
                 "(~%.0f us each)\n",
                 opt.model_file.c_str(), static_cast<int>(p.name.size()), p.name.data(), p.input_w,
                 p.input_h, model.file_bytes(), static_cast<double>(macs) * 1e-6,
                 nn::Int8Engine::kernels(), infer_ms, static_cast<unsigned long long>(slice_macs),
                 static_cast<unsigned long long>(slices),
                 infer_ms * 1e3 / static_cast<double>(slices));
  } else {
    std::fprintf(stderr, "canopy-fw: no --model: autonomous mode holds (no network)\n");
  }
  static boards::sitl::MavlinkPort mavlink;   // before the bus too: a bad spec leaves nothing
  if (!opt.mavlink.empty()) {
    if (!mavlink.open(opt.mavlink, msg)) {
      std::fprintf(stderr, "canopy-fw: error: %s\n", msg.c_str());
      return kExitBadFlags;
    }
    std::fprintf(stderr, "canopy-fw: %s\n", msg.c_str());
  }
  // MAVLink log download: --log-dir (checked here, before the bus), else the folder of --ulog
  // (opened once the flight log has created its file there); never the file being written.
  static boards::sitl::LogDirectory log_dir;
  auto open_log_dir = [&](const std::string& dir) {
    if (!log_dir.open(dir, opt.ulog_file, msg)) return false;
    std::fprintf(stderr, "canopy-fw: mavlink log download serves %s/*.ulg%s\n", dir.c_str(),
                 opt.ulog_file.empty() ? "" : " (not the log being written)");
    return true;
  };
  if (mavlink.is_open() && !opt.log_dir.empty() && !open_log_dir(opt.log_dir)) {
    std::fprintf(stderr, "canopy-fw: error: %s\n", msg.c_str());
    return kExitBadFlags;
  }
  if (!mavlink.is_open() && !opt.log_dir.empty()) {
    std::fprintf(stderr, "canopy-fw: --log-dir %s: no MAVLink port open, nothing serves it\n", opt.log_dir.c_str());
  }
  // The bus after the model: a bad model file leaves no bus segment behind.
  auto bus_or = socketcan::open_bus(opt.bus);
  if (!bus_or) {
    const auto code = bus_or.error().code;
    std::fprintf(stderr, "canopy-fw: error: --bus %s: %s\n", opt.bus.c_str(), bus_or.error().what());
    const bool flag_problem = code == socketcan::BusErrorCode::kUnknownSpec ||
                              code == socketcan::BusErrorCode::kBadName;
    if (flag_problem) std::fputs(boards::sitl::usage(), stderr);
    return flag_problem ? kExitBadFlags : kExitRuntime;
  }
  socketcan::BusHandle bus = *bus_or;
  std::fprintf(stderr, "canopy-fw: bus %s\n", bus->describe());

  boards::sitl::SlotCamera camera;
  const bool have_camera = !opt.camera_name.empty();
  if (have_camera) {
    camera.configure(opt.camera_name, have_model ? model.preset().input_w : 0,
                     have_model ? model.preset().input_h : 0);
    boards::sitl::camera_link::LinkError why{};
    const bool open_now = camera.try_open(why);
    std::fprintf(stderr, "canopy-fw: camera slot %s (/dev/shm/canopy-cam-%s): %s\n",
                 opt.camera_name.c_str(), opt.camera_name.c_str(),
                 open_now ? "open"
                 : why == boards::sitl::camera_link::LinkError::kOpen
                     ? "not there yet, retrying (autonomous mode holds until frames come)"
                     : boards::sitl::camera_link::link_error_name(why));
  } else {
    std::fprintf(stderr, "canopy-fw: no --camera: autonomous mode holds (no frames)\n");
  }
  boards::sitl::NetworkLog netlog;
  if (!opt.network_log.empty()) {
    if (!netlog.open(opt.network_log, msg)) {
      std::fprintf(stderr, "canopy-fw: error: %s\n", msg.c_str());
      return kExitRuntime;
    }
    std::fprintf(stderr, "canopy-fw: network log %s\n", opt.network_log.c_str());
  }
  if (!opt.summary_file.empty() && !boards::sitl::summary_open(opt.summary_file, msg)) {
    std::fprintf(stderr, "canopy-fw: error: %s\n", msg.c_str());
    return kExitRuntime;
  }

  boards::sitl::ThreadCpuClock cpu_clock;
  boards::sitl::DeadlineClock clock(cpu_clock, opt.cpu_scale);
  SteadyClock steady;
  dronecan_node::DroneCanNode node(*bus);
  LatchEsc esc;

  flight::Devices dev;
  dev.clock = &clock;
  dev.imu = &node.imu();
  dev.mag = &node.magnetometer();
  dev.range = &node.rangefinder();
  dev.flow = &node.optical_flow();
  dev.battery = &node.battery();
  boards::sitl::PilotMux pilot(node.pilot_input());   // MANUAL_CONTROL or the bus's RC
  dev.pilot = mavlink.is_open() ? static_cast<hal::PilotInput*>(&pilot) : &node.pilot_input();
  dev.esc = &esc;
  dev.console = opt.console == ConsoleKind::kNone ? nullptr : &console;
  dev.storage = storage;
  dev.measure_clock = &steady;
  dev.camera = have_camera ? &camera : nullptr;
  dev.network = have_model ? &model.engine() : nullptr;
  flight::Options fopt;
  fopt.chain_locked_to_imu = true;
  fopt.board_name = "sitl";
  fopt.network_slice_macs = slice_macs;
  fopt.board_params = gcs::kLinkParams.defs;   // listed with or without --mavlink
  static flight::FlightCore core(dev, fopt);   // static: large, lives for the process
  // The flight log's writer is a low-priority scheduler slot; it idles until the log opens.
  static boards::sitl::FlightLog flight_log;   // static: the ring and buffers are large
  if (const auto t = core.add_task(flight_log.task()); !t) {
    std::fprintf(stderr, "canopy-fw: error: log task: %s\n", flight::to_string(t.error()));
    return kExitRuntime;
  }
  const auto init = core.init();
  if (!init) {
    std::fprintf(stderr, "canopy-fw: error: flight core init failed: %s\n",
                 flight::to_string(init.error()));
    return kExitRuntime;
  }
  const auto& lr = core.load_report();
  std::fprintf(stderr, "canopy-fw: params %s (applied %u, unknown %u, rejected %u)\n",
               params::to_string(lr.status), lr.applied, lr.unknown, lr.rejected);
  for (const auto& [name, value] : opt.sets) {
    if (auto st = core.params().from_string(name, value); !st) {
      char why[160];
      core.params().explain(st.error(), name, value, why);
      std::fprintf(stderr, "canopy-fw: error: --set %s=%s: %s\n", name.c_str(), value.c_str(), why);
      return kExitBadFlags;
    }
    std::fprintf(stderr, "canopy-fw: --set %s=%s\n", name.c_str(), value.c_str());
  }
  if (opt.loop_rate_hz != 1000) {
    const auto st = core.params().set_int("loop_rate", static_cast<int32_t>(opt.loop_rate_hz));
    if (!st) std::fprintf(stderr, "canopy-fw: --loop-rate refused: %s\n", params::to_string(st.error()));
  }

  // The flight log last before flying: all parameters (--set included) are in its header.
  if (!opt.ulog_file.empty()) {
    if (!flight_log.open(opt.ulog_file, core, msg)) {
      std::fprintf(stderr, "canopy-fw: error: %s\n", msg.c_str());
      return kExitRuntime;
    }
    std::fprintf(stderr, "canopy-fw: ulog %s\n", opt.ulog_file.c_str());
    const std::size_t slash = opt.ulog_file.rfind('/');
    const std::string folder =
        slash == std::string::npos ? "." : (slash == 0 ? "/" : opt.ulog_file.substr(0, slash));
    if (mavlink.is_open() && opt.log_dir.empty() && !open_log_dir(folder)) {
      std::fprintf(stderr, "canopy-fw: mavlink log download off: %s\n", msg.c_str());
    }
  }

  Board board;
  board.bus = bus.get();
  board.node = &node;
  core.add_command("bus", "bus and DroneCAN counters per message and reason", cmd_bus, &board);
  core.add_command("esc", "last RawCommand and ESC status per motor", cmd_esc, &board);
  if (mavlink.is_open()) {
    gcs::Link& link = mavlink.attach(core.params());
    link.set_write_guard(refuse_while_armed, &core);
    link.attach(core.topics(), core.vehicle(), &core.trajectory_input());
    if (log_dir.is_open()) link.set_log_store(&log_dir);
    pilot.set_manual(&link.manual_input());
  }
  auto pump_mavlink = [&] {
    const vehicle::Outputs& o = core.vehicle().outputs();
    const uint8_t status = o.armed() ? mavlink::kMavStateActive : mavlink::kMavStateStandby;
    mavlink.pump({o.armed(), static_cast<uint32_t>(o.mode), status}, steady.now_us());
  };

  struct sigaction sa{};
  sa.sa_handler = on_signal;
  sigemptyset(&sa.sa_mask);
  sigaction(SIGINT, &sa, nullptr);
  sigaction(SIGTERM, &sa, nullptr);
  signal(SIGPIPE, SIG_IGN);

  uint64_t last_imu_us = 0;
  uint64_t last_step_sample_us = 0;   // sample time of the last step (the clock may run later)
  bool crash_said = false;            // the crash line is printed once per crash
  uint8_t failsafes_said = 0;         // the failsafes whose line was printed (raised)
  std::vector<boards::sitl::RunSummary::FailsafeEvent> failsafe_events;
  bool have_imu = false;
  uint32_t failsafes_raised = 0;      // every vehicle::Failsafe seen active (the summary's list)
  uint64_t logged_inferences = 0;
  uint64_t next_camera_try_us = 0;
  const uint64_t camera_warn_us = steady.now_us() + kCameraWarnUs;
  bool camera_warned = false;
  bool camera_said_open = camera.is_open();   // the start-up line said "open" already
  int exit_code = 0;
  std::fprintf(stderr, "canopy-fw: node %u up, waiting for RawIMU (lockstep)\n",
               node.config().node_id);
  // Announce node 1 at once, then once a second of wall time until the first step, so the
  // simulator can wait for the firmware to join before it starts stepping.
  node.publish_node_status();
  uint32_t idle_waits = 0;
  uint64_t last_frame_wall_us = steady.now_us();
  while (g_stop == 0) {
    if (have_camera && !camera.is_open() && steady.now_us() >= next_camera_try_us) {
      next_camera_try_us = steady.now_us() + kCameraRetryUs;
      boards::sitl::camera_link::LinkError why{};
      if (camera.try_open(why)) {
        // "opened" is said below (the first step asking for a frame may open it too)
      } else if (why == boards::sitl::camera_link::LinkError::kBadVersion && !camera_warned) {
        camera_warned = true;
        std::fprintf(stderr,
                     "canopy-fw: camera slot %s has layout version %u, this canopy-fw reads "
                     "version %u: %s. Still retrying (a canopy-sim of this build re-creates it).\n",
                     opt.camera_name.c_str(), camera.reader().found_version(),
                     boards::sitl::camera_link::kVersion,
                     boards::sitl::camera_link::link_error_name(why));
      } else if (!camera_warned && steady.now_us() >= camera_warn_us) {
        camera_warned = true;
        std::fprintf(stderr,
                     "canopy-fw: camera slot %s still missing (%s) after %.0f s: is canopy-sim "
                     "running with --camera WxH@HZ --camera-name %s? Still retrying.\n",
                     opt.camera_name.c_str(), boards::sitl::camera_link::link_error_name(why),
                     static_cast<double>(kCameraWarnUs) * 1e-6, opt.camera_name.c_str());
      }
    }
    if (have_camera && camera.is_open() && !camera_said_open) {
      camera_said_open = true;   // opened here or by the first step that asked for a frame
      std::fprintf(stderr, "canopy-fw: camera slot %s opened\n", opt.camera_name.c_str());
    }
    pump_mavlink();
    if (const uint8_t dup = bus->duplicate_node(); dup != 0) {
      // Said on the bus too: on a kernel bus, where both sides refuse, the other firmware then
      // sees node 1 again and stops as well (on the local bus only the newcomer refuses).
      node.set_health(dronecan::NodeStatus::kHealthCritical, dronecan::NodeStatus::kModeOperational);
      node.publish_node_status();
      std::fprintf(stderr,
                   "canopy-fw: error: node ID %u is already on the bus %s: a frame from it came "
                   "from another process (two firmwares on one bus?); refusing to fly\n",
                   static_cast<unsigned>(dup), opt.bus.c_str());
      exit_code = kExitRuntime;
      break;
    }
    if (!bus->wait_readable(kIdleWaitUs)) {
      if (board.steps > 0 && steady.now_us() - last_frame_wall_us > kSimulatorSilentUs) {
        std::fprintf(stderr,
                     "canopy-fw: error: the simulator has been silent for %.1f s on %s (no frame "
                     "since sim time %.3f s): it died or hangs; exiting\n",
                     static_cast<double>(steady.now_us() - last_frame_wall_us) * 1e-6,
                     opt.bus.c_str(), static_cast<double>(last_step_sample_us) * 1e-6);
        exit_code = kExitRuntime;
        break;
      }
      core.poll_cli();
      if (board.steps == 0 && ++idle_waits % kIdleAnnouncePeriod == 0) node.publish_node_status();
      continue;
    }
    last_frame_wall_us = steady.now_us();
    // Drain: stop after each RawIMU so every step gets its own control tick and RawCommand.
    for (int guard = 0; guard < 64 && g_stop == 0; ++guard) {
      const dronecan_node::PollResult r = node.poll(last_step_sample_us);
      if (r.frames == 0) break;
      uint64_t step_time = 0;
      bool step = false;
      if (r.imu_received) {
        step_time = r.imu_timestamp_us;
        last_imu_us = step_time;
        have_imu = true;
        step = true;
        core.on_gyro_sample(step_time);
      } else if (r.imu_rejected && r.rejected_imu_timestamp_us > last_step_sample_us) {
        // A RawIMU whose sample was rejected (e.g. beyond the 16 g range at a hard touchdown)
        // still closes its step: the chain ticks without a fresh sample (the IMU timeout
        // failsafe takes over if this persists) and the simulator gets its RawCommand.
        step_time = r.rejected_imu_timestamp_us;
        step = true;
        core.on_gyro_sample(step_time);
      } else if (r.latest_timestamp_us > last_step_sample_us &&
                 (!have_imu || r.latest_timestamp_us - last_imu_us > kImuMissingUs)) {
        // No RawIMU: time follows the other timestamped sensors so failsafes still run.
        step_time = r.latest_timestamp_us;
        step = true;
        ++board.range_clock_steps;
        // The chain still ticks (it finds no IMU sample): the motors task must keep writing
        // the failsafe's output, or the last flying command would stay latched.
        core.on_gyro_sample(step_time);
      }
      if (!step) continue;
      last_step_sample_us = step_time;
      clock.begin_step(step_time);
      camera.begin_step(step_time);   // frames published after the sample time stay unseen
      if (clock.last_lateness_us() > 0 && clock.late_steps() <= kLateStepsReported) {
        std::fprintf(stderr,
                     "canopy-fw: deadline: step t=%.3f s starts %llu us late (the work before it "
                     "took %llu us of firmware time)%s\n",
                     static_cast<double>(step_time) * 1e-6,
                     static_cast<unsigned long long>(clock.last_lateness_us()),
                     static_cast<unsigned long long>(clock.last_work_us()),
                     clock.late_steps() == kLateStepsReported ? "; no more of these lines" : "");
      }
      core.run_until(clock.now_us());
      flight_log.tick(clock.now_us());   // the rate loop's context: after the gyro chain
      const flight::NetworkStatus& ns = core.network_status();
      if (ns.inferences.value != logged_inferences) {
        logged_inferences = ns.inferences.value;
        netlog.row(clock.now_us(), ns.last_frame_us, ns.last_outputs,
                   boards::sitl::result_token(ns.last_result), ns.last_capture_ned_m,
                   ns.last_capture_height_m, ns.last_capture_yaw_deg, ns.last_capture_valid);
      }
      if (camera.size_mismatch()) {
        std::fprintf(stderr,
                     "canopy-fw: error: camera slot %s sends %ux%u frames, model %s (preset "
                     "%.*s) needs %dx%d: use canopy-sim --camera %dx%d@HZ or a model of that "
                     "size\n",
                     opt.camera_name.c_str(), camera.bad_width(), camera.bad_height(),
                     opt.model_file.c_str(), static_cast<int>(model.preset().name.size()),
                     model.preset().name.data(), model.preset().input_w, model.preset().input_h,
                     model.preset().input_w, model.preset().input_h);
        exit_code = kExitBadFlags;
        g_stop = 1;
      }
      node.esc_output().write(esc.last());   // exactly one RawCommand per step
      const vehicle::DisarmReason disarm = core.vehicle().last_disarm_reason();
      const bool crashed = vehicle::is_crash(disarm) && !core.vehicle().outputs().armed();
      if (crashed && !crash_said) {
        std::fprintf(stderr, "canopy-fw: CRASH detected (%s) at t=%.3f s: motors disarmed\n",
                     vehicle::to_string(disarm), static_cast<double>(step_time) * 1e-6);
      }
      crash_said = crashed;
      report_failsafes(core, step_time, failsafes_said, failsafe_events);
      failsafes_raised |= core.vehicle().outputs().failsafes;
      node.set_health(crashed ? dronecan::NodeStatus::kHealthCritical
                      : core.telemetry().vehicle.failsafes != 0
                          ? dronecan::NodeStatus::kHealthWarning
                          : dronecan::NodeStatus::kHealthOk,
                      dronecan::NodeStatus::kModeOperational);
      node.publish_node_status_if_due(step_time);
      clock.end_step();
      ++board.steps;
      board.sim_elapsed_us = step_time;
    }
  }

  const auto& s = node.stats();
  std::fprintf(stderr,
               "canopy-fw: shutting down after %llu steps (sim time %.3f s): raw_command %u, "
               "rx rejected %u, imu ok %u\n",
               static_cast<unsigned long long>(board.steps),
               static_cast<double>(clock.now_us()) * 1e-6, s.raw_commands_sent.value,
               node.rx_stats().total_rejected(), s.accepted_count(dronecan_node::Input::kImu));
  netlog.flush();
  flight_log.finish(clock.now_us());
  print_summary(core, clock);
  mavlink.print_summary();
  if (have_camera) {
    const auto& cr = camera.reader();
    std::fprintf(stderr, "canopy-fw: camera slot %s: last frame %llu, torn_reads=%llu overrun_reads=%llu\n",
                 opt.camera_name.c_str(), static_cast<unsigned long long>(cr.last_sequence()),
                 static_cast<unsigned long long>(cr.torn_reads()),
                 static_cast<unsigned long long>(cr.overrun_reads()));
  }
  if (!opt.summary_file.empty()) {
    boards::sitl::RunSummary sum = collect_summary(core, clock);
    sum.failsafes_raised = failsafes_raised;
    sum.exit_code = exit_code;
    sum.steps = board.steps;
    sum.sim_time_s = static_cast<double>(clock.now_us()) * 1e-6;
    sum.raw_commands = s.raw_commands_sent.value;
    sum.rx_rejected = node.rx_stats().total_rejected();
    sum.imu_ok = s.accepted_count(dronecan_node::Input::kImu);
    if (have_camera) {
      const auto& cr = camera.reader();
      sum.camera = true;
      sum.camera_slot = opt.camera_name;
      sum.camera_last_frame = cr.last_sequence();
      sum.camera_torn_reads = cr.torn_reads();
      sum.camera_overrun_reads = cr.overrun_reads();
    }
    sum.failsafes = failsafe_events;
    flight_log.fill_summary(sum);
    if (!boards::sitl::summary_write(opt.summary_file, boards::sitl::summary_json(sum), msg)) {
      std::fprintf(stderr, "canopy-fw: error: %s\n", msg.c_str());
      if (exit_code == 0) exit_code = kExitRuntime;
    }
  }
  return exit_code;
}

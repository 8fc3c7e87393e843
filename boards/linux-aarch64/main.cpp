// canopy-linux: the firmware as a process on an aarch64 Linux board (Raspberry Pi 4 + CAN
// HAT). CAN IMU, sensors, RC and ESCs over SocketCAN through the same DroneCAN node as SITL;
// parameters in a file; the CLI on stdin/stdout. The control chain runs on one real-time
// thread (SCHED_FIFO when permitted, said when not). With --model and --camera the network
// runs in its scheduler slot as in canopy-fw (one frame per period, inferred in slices).
//
//   canopy-linux [--bus can0|vcan0|local:NAME] [--params FILE] [--duration S] [--rt-priority N]
//                [--model FILE.mtrl] [--camera v4l2:/dev/videoN | slot:NAME] [--console none]
//                [--set NAME=VALUE]... [--network-log FILE.csv] [--frames-dir DIR] [--ulog FILE]
//   canopy-linux --version | --help          (as every Canopy tool: exit 0)
// --ulog: the ULog flight log, written as canopy-fw writes it (boards/sitl/flight_log: the
// default profile, every parameter, state changes as logged strings; ver_hw linux-aarch64);
// a path that cannot be created is an error (exit 1) before flying.
// --network-log: one CSV row per network output (frame time, the seven outputs to 9 digits,
// which round-trip a float exactly, the guidance's verdict). --frames-dir: every frame the
// network was handed, as DIR/<frame_us>.ppm (diagnostics: a file write per frame, 10 Hz), so
// another engine (mtrl-infer on x86) can be checked against this one frame by frame.
#include <pthread.h>
#include <signal.h>
#include <sys/stat.h>

#include <array>
#include <cerrno>
#include <cstdio>
#include <cstdlib>
#include <cstring>
#include <string>
#include <string_view>

#include "boards/linux-aarch64/linux_board.hpp"
#include "boards/sitl/flight_log.hpp"
#include "canopy_version.hpp"
#include "drivers/dronecan_node/dronecan_node.hpp"
#include "drivers/socketcan/socketcan.hpp"
#include "drivers/v4l2/v4l2.hpp"
#include "firmware/flight/flight.hpp"
#include "sitl/camera_link/camera_link.hpp"

namespace {

using namespace canopy;
namespace lb = boards::linux_aarch64;

constexpr int kExitRuntime = 1;
constexpr int kExitBadFlags = 2;
constexpr int kExitNoBus = 3;
constexpr int kDefaultRtPriority = 80;
constexpr uint32_t kIdleWaitUs = 200;   // sleep on the bus when no task is due
constexpr int kExitNoCamera = 4;
constexpr std::size_t kMaxSets = 16;   // --set flags kept
constexpr uint64_t kSlotRetryUs = 100'000;   // between attempts to map a missing camera slot

constexpr const char* kUsage =
    "usage: canopy-linux [--bus can0|vcan0|local:NAME] [--params FILE] [--duration S] "
    "[--rt-priority 1..99] [--model FILE.mtrl] [--camera v4l2:/dev/videoN|slot:NAME]\n"
    "       [--console none] [--set NAME=VALUE]... [--network-log FILE.csv] [--frames-dir DIR] "
    "[--ulog FILE]\n"
    "       canopy-linux --version | --help\n";

struct Flags {
  const char* bus = "can0";
  const char* params = "canopy-params.bin";
  double duration_s = 0.0;   // 0: until stdin closes or SIGINT/SIGTERM
  int rt_priority = kDefaultRtPriority;
  const char* model = nullptr;    // --model FILE (int8 .mtrl; none: no network)
  lb::CameraSpec camera{};        // --camera v4l2:PATH | slot:NAME (none: no frames)
  bool console = true;            // --console none: no CLI, run until a signal (launchers)
  std::array<const char*, kMaxSets> sets{};   // --set NAME=VALUE, applied in order after init
  std::size_t set_count = 0;
  const char* network_log = nullptr;   // --network-log FILE
  const char* frames_dir = nullptr;    // --frames-dir DIR
  const char* ulog = nullptr;          // --ulog FILE
};

// A camera that also writes each new frame as DIR/<timestamp_us>.ppm (RGB, P6).
class RecordingCamera final : public hal::Camera {
 public:
  RecordingCamera(hal::Camera& inner, const char* dir) : inner_(inner), dir_(dir) {}
  hal::ReadStatus grab(hal::CameraFrame& out) override {
    const hal::ReadStatus st = inner_.grab(out);
    if (st == hal::ReadStatus::kNew) write(out);
    return st;
  }
  uint32_t write_failures() const { return failures_; }

 private:
  static constexpr std::size_t kRowPixelsMax = 4096;
  void write(const hal::CameraFrame& f) {
    char path[512];
    std::snprintf(path, sizeof path, "%s/%llu.ppm", dir_, static_cast<unsigned long long>(f.timestamp_us));
    std::FILE* file = std::fopen(path, "wb");
    if (file == nullptr || f.width > kRowPixelsMax) {
      if (file != nullptr) std::fclose(file);
      ++failures_;
      return;
    }
    std::fprintf(file, "P6\n%u %u\n255\n", f.width, f.height);
    for (uint32_t y = 0; y < f.height; ++y) {
      const uint8_t* row = f.bgr + static_cast<std::size_t>(y) * f.width * 3;
      for (uint32_t x = 0; x < f.width; ++x) {   // BGR -> RGB
        rgb_[x * 3] = row[x * 3 + 2];
        rgb_[x * 3 + 1] = row[x * 3 + 1];
        rgb_[x * 3 + 2] = row[x * 3];
      }
      std::fwrite(rgb_.data(), 1, static_cast<std::size_t>(f.width) * 3, file);
    }
    if (std::fclose(file) != 0) ++failures_;
  }
  hal::Camera& inner_;
  const char* dir_;
  uint32_t failures_ = 0;
  std::array<uint8_t, kRowPixelsMax * 3> rgb_{};
};

volatile sig_atomic_t g_stop = 0;
void on_signal(int) { g_stop = 1; }

bool parse(int argc, char** argv, Flags& f) {
  for (int i = 1; i < argc; ++i) {
    const std::string_view a = argv[i];
    const bool has_value = i + 1 < argc;
    if (a == "--bus" && has_value) {
      f.bus = argv[++i];
    } else if (a == "--params" && has_value) {
      f.params = argv[++i];
    } else if (a == "--duration" && has_value) {
      char* end = nullptr;
      f.duration_s = std::strtod(argv[++i], &end);
      if (end == argv[i] || *end != '\0' || !(f.duration_s >= 0.0)) {
        std::fprintf(stderr, "canopy-linux: --duration wants seconds >= 0, got '%s'\n", argv[i]);
        return false;
      }
    } else if (a == "--rt-priority" && has_value) {
      char* end = nullptr;
      const long p = std::strtol(argv[++i], &end, 10);
      if (end == argv[i] || *end != '\0' || p < 1 || p > 99) {
        std::fprintf(stderr, "canopy-linux: --rt-priority wants 1..99, got '%s'\n", argv[i]);
        return false;
      }
      f.rt_priority = static_cast<int>(p);
    } else if (a == "--model" && has_value) {   // the network: flags as in canopy-fw
      f.model = argv[++i];
    } else if (a == "--camera" && has_value) {
      if (!lb::parse_camera(argv[++i], f.camera)) {
        std::fprintf(stderr,
                     "canopy-linux: --camera wants v4l2:/dev/videoN or slot:NAME, got '%s'\n",
                     argv[i]);
        return false;
      }
    } else if (a == "--network-log" && has_value) {
      f.network_log = argv[++i];
    } else if (a == "--frames-dir" && has_value) {
      f.frames_dir = argv[++i];
    } else if (a == "--ulog" && has_value) {
      f.ulog = argv[++i];
    } else if (a == "--console" && has_value) {
      if (std::string_view(argv[++i]) != "none") {
        std::fprintf(stderr, "canopy-linux: --console takes only 'none' (the CLI is on stdio)\n");
        return false;
      }
      f.console = false;
    } else if (a == "--set" && has_value) {
      if (f.set_count == kMaxSets || std::strchr(argv[i + 1], '=') == nullptr) {
        std::fprintf(stderr, "canopy-linux: --set wants NAME=VALUE (at most %zu), got '%s'\n",
                     kMaxSets, argv[i + 1]);
        return false;
      }
      f.sets[f.set_count++] = argv[++i];
    } else {
      std::fprintf(stderr, "canopy-linux: unknown or incomplete flag '%s'\n%s", argv[i], kUsage);
      return false;
    }
  }
  return true;
}

struct Context {
  Flags flags;
  socketcan::BusHandle bus;
  lb::ModelFile* model = nullptr;          // loaded, or nullptr
  hal::Camera* camera = nullptr;           // started, or nullptr
  sitl::camera_link::FrameReader* slot = nullptr;   // the slot camera (may still be unmapped)
  std::FILE* network_log = nullptr;        // --network-log, open
  int exit_code = 0;
};

void print_network(const flight::NetworkStatus& ns) {
  std::printf("network: present=%d frames=%u inferences=%u accepted=%u rejected=%u no_frame=%u "
              "camera_faults=%u engine_errors=%u aborted=%u last_slices=%u last=%s\n",
              ns.present ? 1 : 0, ns.frames.value, ns.inferences.value, ns.accepted.value,
              ns.rejected.value, ns.no_frame.value, ns.camera_faults.value,
              ns.engine_errors.value, ns.aborted.value, ns.last_job_slices, ns.last_result_text);
}

void* control_thread(void* arg) {
  auto& ctx = *static_cast<Context*>(arg);
  const lb::RealtimeResult rt = lb::make_realtime(ctx.flags.rt_priority);
  std::printf("%s\n", rt.message.data());

  static lb::MonotonicClock clock;
  static lb::StdioConsole console;
  static lb::FileStorage storage;
  lb::FileStorage::Error err{};
  if (!storage.open(ctx.flags.params, &err)) {
    std::printf("params: cannot open '%s' (%s); running on defaults, `save` will fail\n",
                ctx.flags.params, std::strerror(errno));
  } else {
    std::printf("params: file %s%s\n", ctx.flags.params,
                err == lb::FileStorage::Error::kShortFile ? " (short file: rest read as erased)" : "");
  }

  static dronecan_node::DroneCanNode node(*ctx.bus);
  // The sensors' time base: the clock follows the CAN IMU's timestamps (ImuDisciplinedClock).
  static lb::ImuDisciplinedClock board_clock(clock);
  std::printf("clock: follows the CAN IMU's timestamps (0 until the first RawIMU)\n");
  flight::Devices dev;
  dev.clock = &board_clock;
  dev.imu = &node.imu();
  dev.mag = &node.magnetometer();
  dev.range = &node.rangefinder();
  dev.flow = &node.optical_flow();
  dev.battery = &node.battery();
  dev.pilot = &node.pilot_input();
  dev.esc = &node.esc_output();
  dev.console = ctx.flags.console ? &console : nullptr;
  dev.storage = &storage;
  dev.camera = ctx.camera;
  dev.network = ctx.model != nullptr ? &ctx.model->engine() : nullptr;
  flight::Options opt;
  opt.board_name = "linux-aarch64";
  static flight::FlightCore core(dev, opt);
  // The flight log's writer slot, only with --ulog (a run without it schedules what it did before).
  static boards::sitl::FlightLog flight_log;   // static: the ring and buffers are large
  if (ctx.flags.ulog != nullptr) {
    if (const auto t = core.add_task(flight_log.task()); !t) {
      std::printf("--ulog: no writer slot: %s\n", flight::to_string(t.error()));
      ctx.exit_code = kExitRuntime;
      return nullptr;
    }
  }
  if (const auto r = core.init(); !r) {
    std::printf("flight core init failed: %s\n", flight::to_string(r.error()));
    ctx.exit_code = 1;
    return nullptr;
  }
  const params::LoadReport& lr = core.load_report();
  std::printf("params: %s (%u applied, %u unknown, %u rejected)\n", params::to_string(lr.status),
              static_cast<unsigned>(lr.applied), static_cast<unsigned>(lr.unknown),
              static_cast<unsigned>(lr.rejected));
  for (std::size_t i = 0; i < ctx.flags.set_count; ++i) {
    const std::string_view kv = ctx.flags.sets[i];
    const std::size_t eq = kv.find('=');   // present: checked by parse()
    const std::string_view name = kv.substr(0, eq);
    const std::string_view value = kv.substr(eq + 1);
    if (auto st = core.params().from_string(name, value); !st) {
      char why[160];
      core.params().explain(st.error(), name, value, why);
      std::printf("--set %s: %s\n", ctx.flags.sets[i], why);
      ctx.exit_code = kExitBadFlags;
      return nullptr;
    }
    std::printf("--set %s\n", ctx.flags.sets[i]);
  }
  // The flight log last before flying: all parameters (--set included) are in its header.
  if (ctx.flags.ulog != nullptr) {
    std::string why;
    if (!flight_log.open(ctx.flags.ulog, core, why, "canopy-linux", "linux-aarch64")) {
      std::fprintf(stderr, "canopy-linux: error: %s\n", why.c_str());
      ctx.exit_code = kExitRuntime;
      return nullptr;
    }
    std::fprintf(stderr, "canopy-linux: ulog %s\n", ctx.flags.ulog);
  }
  std::fflush(stdout);

  const uint64_t start = clock.now_us();
  uint64_t next_slot_try_us = start;
  uint32_t logged_inferences = 0;
  const uint64_t stop_after = static_cast<uint64_t>(ctx.flags.duration_s * 1e6);
  while (!g_stop) {
    const uint64_t now = clock.now_us();
    if (stop_after != 0 && now - start >= stop_after) break;
    if (ctx.slot != nullptr && !ctx.slot->is_open() && now >= next_slot_try_us) {
      next_slot_try_us = now + kSlotRetryUs;
      if (ctx.slot->open(ctx.flags.camera.target) == sitl::camera_link::LinkError::kNone) {
        std::printf("camera: slot %s opened\n", ctx.flags.camera.target);
      }
    }
    const dronecan_node::PollResult polled = node.poll(board_clock.now_us(), false);
    if (polled.imu_received) board_clock.on_imu(polled.imu_timestamp_us);
    const bool ran = core.run_once();
    if (ran) flight_log.tick(board_clock.now_us());   // the rate loop's context, after the pass
    const flight::NetworkStatus& ns = core.network_status();
    if (ctx.network_log != nullptr && ns.inferences.value != logged_inferences) {
      logged_inferences = ns.inferences.value;
      std::fprintf(ctx.network_log, "%llu", static_cast<unsigned long long>(ns.last_frame_us));
      for (const float v : ns.last_outputs) std::fprintf(ctx.network_log, ",%.9g", static_cast<double>(v));
      std::fprintf(ctx.network_log, ",%s\n", ns.last_result_text);
    }
    node.publish_node_status_if_due(board_clock.now_us());
    if (ctx.flags.console && console.eof() && stop_after == 0) break;
    if (!ran) ctx.bus->wait_readable(kIdleWaitUs);
  }
  print_network(core.network_status());
  flight_log.finish(board_clock.now_us());
  if (ctx.network_log != nullptr) std::fclose(ctx.network_log);
  return nullptr;
}

}  // namespace

int main(int argc, char** argv) {
  if (const int rc = canopy::tool_info_flags(argc, argv, "canopy-linux", kUsage); rc >= 0) return rc;
  Context ctx;
  if (!parse(argc, argv, ctx.flags)) return kExitBadFlags;
  std::setvbuf(stdout, nullptr, _IOLBF, 0);
  std::printf("Canopy flight stack on linux-aarch64\n");

  // The network: the model first (a bad file stops here, exit 2), then the camera.
  static lb::ModelFile model;
  if (ctx.flags.model != nullptr) {
    std::array<char, 320> why{};
    if (!model.load(ctx.flags.model, why)) {
      std::fprintf(stderr, "canopy-linux: %s\n", why.data());
      return kExitBadFlags;
    }
    const nn::Preset& p = model.preset();
    std::printf("network: model %s (preset %.*s, input %dx%d BGR, int8, %zu B, arena %zu B, "
                "kernels %s)\n",
                ctx.flags.model, static_cast<int>(p.name.size()), p.name.data(), p.input_w,
                p.input_h, model.file_bytes(), model.arena_bytes(), nn::Int8Engine::kernels());
    ctx.model = &model;
  } else {
    std::printf("network: no --model: autonomous mode holds\n");
  }
  static v4l2::LinuxDevice v4l2_device;
  static v4l2::Camera v4l2_camera(v4l2_device);
  static sitl::camera_link::FrameReader slot_camera;
  if (ctx.flags.camera.kind == lb::CameraKind::kV4l2) {
    v4l2::Config cc;
    cc.path = ctx.flags.camera.target;
    if (ctx.model != nullptr) {
      cc.output_width = static_cast<uint16_t>(model.preset().input_w);
      cc.output_height = static_cast<uint16_t>(model.preset().input_h);
    }
    if (const auto st = v4l2_camera.init(cc); !st) {
      std::fprintf(stderr, "canopy-linux: --camera v4l2:%s: %s (%s)\n", cc.path,
                   v4l2::to_string(st.error()), std::strerror(v4l2_camera.last_errno()));
      return kExitNoCamera;
    }
    const v4l2::Negotiated& n = v4l2_camera.negotiated();
    std::printf("camera: v4l2 %s %ux%u YUYV, %u buffers -> %ux%u BGR\n", cc.path, n.width,
                n.height, n.buffers, cc.output_width, cc.output_height);
    ctx.camera = &v4l2_camera;
  } else if (ctx.flags.camera.kind == lb::CameraKind::kSlot) {
    const auto e = slot_camera.open(ctx.flags.camera.target);
    std::printf("camera: slot %s: %s\n", ctx.flags.camera.target,
                e == sitl::camera_link::LinkError::kNone ? "open"
                : e == sitl::camera_link::LinkError::kOpen
                    ? "not there yet, retrying"
                    : sitl::camera_link::link_error_name(e));
    if (e != sitl::camera_link::LinkError::kNone && e != sitl::camera_link::LinkError::kOpen) {
      return kExitNoCamera;
    }
    ctx.camera = &slot_camera;
    ctx.slot = &slot_camera;
  } else {
    std::printf("camera: no --camera: autonomous mode holds\n");
  }
  static std::FILE* network_log = nullptr;
  if (ctx.flags.network_log != nullptr) {
    network_log = std::fopen(ctx.flags.network_log, "w");
    if (network_log == nullptr) {
      std::fprintf(stderr, "canopy-linux: --network-log %s: %s\n", ctx.flags.network_log, std::strerror(errno));
      return kExitBadFlags;
    }
    std::fprintf(network_log, "frame_us,x,y,z,qw,qx,qy,qz,result\n");
    ctx.network_log = network_log;
  }
  if (ctx.flags.frames_dir != nullptr) {
    struct stat st{};
    if (ctx.camera == nullptr || ::stat(ctx.flags.frames_dir, &st) != 0 || !S_ISDIR(st.st_mode)) {
      std::fprintf(stderr, "canopy-linux: --frames-dir %s: %s\n", ctx.flags.frames_dir,
                   ctx.camera == nullptr ? "needs --camera" : "not a directory");
      return kExitBadFlags;
    }
    static RecordingCamera recorder(*ctx.camera, ctx.flags.frames_dir);
    ctx.camera = &recorder;
  }

  socketcan::BusOptions bo;
  bo.require_fd = false;   // CAN HATs (MCP2515) are classic CAN; DroneCAN frames fit both
  auto bus = socketcan::open_bus(ctx.flags.bus, bo);
  if (!bus) {
    std::fprintf(stderr, "canopy-linux: bus '%s': %s\n", ctx.flags.bus, bus.error().what());
    return kExitNoBus;
  }
  ctx.bus = *bus;
  std::printf("bus: %s\n", ctx.bus->describe());

  signal(SIGINT, on_signal);
  signal(SIGTERM, on_signal);
  pthread_t t{};
  if (pthread_create(&t, nullptr, control_thread, &ctx) != 0) {
    std::fprintf(stderr, "canopy-linux: cannot start the control thread\n");
    return 1;
  }
  pthread_join(t, nullptr);
  return ctx.exit_code;
}

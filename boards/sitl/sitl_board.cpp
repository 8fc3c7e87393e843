#include <fcntl.h>
#include <poll.h>
#include <sys/socket.h>
#include <sys/stat.h>
#include <sys/un.h>
#include <unistd.h>

#include <time.h>

#include <cerrno>
#include <cmath>
#include <cstdio>
#include <cstdlib>
#include <cstring>
#include <new>

#include <nlohmann/json.hpp>

#include "boards/sitl/sitl.hpp"
#include "firmware/vehicle/vehicle.hpp"

namespace canopy::boards::sitl {

namespace {
constexpr uint32_t kMinLoopRateHz = 100;
constexpr uint32_t kMaxLoopRateHz = 8000;

bool parse_u32(const std::string& s, uint32_t& out) {
  if (s.empty() || s.size() > 9) return false;
  uint32_t v = 0;
  for (char c : s) {
    if (c < '0' || c > '9') return false;
    v = v * 10 + static_cast<uint32_t>(c - '0');
  }
  out = v;
  return true;
}

bool parse_u64(const std::string& s, uint64_t& out) {
  if (s.empty() || s.size() > 19) return false;
  uint64_t v = 0;
  for (char c : s) {
    if (c < '0' || c > '9') return false;
    v = v * 10 + static_cast<uint64_t>(c - '0');
  }
  out = v;
  return true;
}

bool parse_double(const std::string& s, double& out) {
  if (s.empty()) return false;
  char* end = nullptr;
  errno = 0;
  const double v = std::strtod(s.c_str(), &end);
  if (errno != 0 || end == s.c_str() || *end != '\0' || !std::isfinite(v)) return false;
  out = v;
  return true;
}
}  // namespace

const char* usage() {
  return "usage: canopy-fw --bus vcan0|local:NAME [--console stdio|unix:PATH|none]\n"
         "                 [--params FILE] [--loop-rate HZ] [--camera NAME] [--model FILE]\n"
         "                 [--network-log FILE] [--network-slice-macs N] [--cpu-scale X]\n"
         "                 [--set NAME=VALUE]... [--summary FILE] [--ulog FILE] [--log-dir DIR]\n"
         "                 [--mavlink udp:PORT[:HOST:PORT]|off] [--help]\n"
         "  --bus        CAN bus to join as DroneCAN node 1 (kernel SocketCAN interface or\n"
         "               the userspace shared-memory bus local:NAME); required, printed at start\n"
         "  --console    where the CLI lives: stdio (default), unix:PATH (a Unix stream\n"
         "               socket the TUI connects to), none\n"
         "  --params     file that persists parameters (`save` writes it); default: in memory\n"
         "  --loop-rate  gyro loop rate in Hz, 100..8000 (default 1000, the RawIMU rate)\n"
         "  --camera     camera = the sitl/camera_link slot NAME (/dev/shm/canopy-cam-NAME,\n"
         "               canopy-sim --camera-name); retried until it appears (no_frame meanwhile)\n"
         "  --model      int8 .mtrl model for autonomous mode, loaded and prepared at start\n"
         "  --network-log  CSV with one row per network output (values, verdict, estimate)\n"
         "  --network-slice-macs  multiply-accumulates per network slice (default 250000)\n"
         "  --cpu-scale  firmware time charged per host CPU time for deadlines (default 1)\n"
         "  --set        set a parameter at start, after --params is loaded (not saved);\n"
         "               repeatable; a bad name or value is an error, e.g. --set auto_fence=40\n"
         "  --mavlink    MAVLink v2 over UDP: bind PORT, send to HOST:PORT (default 127.0.0.1:14550);\n"
         "               heartbeat and parameter protocol (docs/mavlink.md); default off\n"
         "  --summary    write the end-of-run summary (tasks, deadline, network) to FILE as\n"
         "               JSON; the same lines still go to stderr\n"
         "  --ulog       write a PX4 ULog flight log to FILE (docs/logging.md); a path that\n"
         "               cannot be created is an error before the flight\n"
         "  --log-dir    the folder whose *.ulg logs MAVLink log download serves (default: the\n"
         "               folder of --ulog FILE; the file being written is never served)\n"
         "Lockstep: the clock is the latest RawIMU timestamp, pushed later when the firmware's\n"
         "own CPU time overran the step; after each RawIMU the firmware runs everything due\n"
         "and publishes one esc.RawCommand.\n";
}

ParseResult parse_options(int argc, const char* const* argv) {
  ParseResult r;
  bool have_bus = false;
  for (int i = 1; i < argc; ++i) {
    const std::string flag = argv[i] != nullptr ? argv[i] : "";
    if (flag == "--help" || flag == "-h") {
      r.options.help = true;
      r.ok = true;
      return r;
    }
    std::string value;
    std::string name = flag;
    const std::size_t eq = flag.find('=');
    bool inline_value = false;
    if (flag.rfind("--", 0) == 0 && eq != std::string::npos) {
      name = flag.substr(0, eq);
      value = flag.substr(eq + 1);
      inline_value = true;
    }
    const bool known = name == "--bus" || name == "--console" || name == "--params" ||
                       name == "--loop-rate" || name == "--camera" || name == "--model" ||
                       name == "--network-log" || name == "--network-slice-macs" ||
                       name == "--cpu-scale" || name == "--set" || name == "--summary" ||
                       name == "--mavlink" || name == "--ulog" || name == "--log-dir";
    if (!known) {
      r.error = "unknown flag '" + flag + "'";
      return r;
    }
    if (!inline_value) {
      if (i + 1 >= argc || argv[i + 1] == nullptr) {
        r.error = "flag " + name + " needs a value";
        return r;
      }
      value = argv[++i];
    }
    if (value.empty()) {
      r.error = "flag " + name + " has an empty value";
      return r;
    }
    if (name == "--bus") {
      r.options.bus = value;
      have_bus = true;
    } else if (name == "--console") {
      if (value == "stdio") {
        r.options.console = ConsoleKind::kStdio;
      } else if (value == "none") {
        r.options.console = ConsoleKind::kNone;
      } else if (value.rfind("unix:", 0) == 0 && value.size() > 5) {
        r.options.console = ConsoleKind::kUnix;
        r.options.console_path = value.substr(5);
        if (r.options.console_path.size() >= sizeof(sockaddr_un{}.sun_path)) {
          r.error = "--console unix:PATH: path longer than " +
                    std::to_string(sizeof(sockaddr_un{}.sun_path) - 1) + " characters";
          return r;
        }
      } else {
        r.error = "--console '" + value + "': expected stdio, unix:PATH or none";
        return r;
      }
    } else if (name == "--params") {
      r.options.params_file = value;
    } else if (name == "--loop-rate") {
      uint32_t hz = 0;
      if (!parse_u32(value, hz) || hz < kMinLoopRateHz || hz > kMaxLoopRateHz) {
        r.error = "--loop-rate '" + value + "': expected an integer in [100, 8000]";
        return r;
      }
      r.options.loop_rate_hz = hz;
    } else if (name == "--camera") {
      char path[camera_link::kMaxNameChars + 16];
      if (!camera_link::slot_path(value.c_str(), path)) {
        r.error = "--camera '" + value + "': a slot name is 1.." +
                  std::to_string(camera_link::kMaxNameChars) + " characters of [A-Za-z0-9_.-]";
        return r;
      }
      r.options.camera_name = value;
    } else if (name == "--model") {
      r.options.model_file = value;
    } else if (name == "--mavlink") {
      r.options.mavlink = value == "off" ? std::string() : value;
    } else if (name == "--network-log") {
      r.options.network_log = value;
    } else if (name == "--summary") {
      r.options.summary_file = value;
    } else if (name == "--ulog") {
      r.options.ulog_file = value;
    } else if (name == "--log-dir") {
      r.options.log_dir = value;
    } else if (name == "--network-slice-macs") {
      uint64_t macs = 0;
      if (!parse_u64(value, macs) || macs == 0 || macs > kMaxSliceMacs) {
        r.error = "--network-slice-macs '" + value + "': expected an integer in [1, " +
                  std::to_string(kMaxSliceMacs) + "]";
        return r;
      }
      r.options.network_slice_macs = macs;
    } else if (name == "--cpu-scale") {
      double x = 0.0;
      if (!parse_double(value, x) || x < kMinCpuScale || x > kMaxCpuScale) {
        r.error = "--cpu-scale '" + value + "': expected a number in [0.01, 1000]";
        return r;
      }
      r.options.cpu_scale = x;
    } else if (name == "--set") {
      const std::size_t at = value.find('=');
      if (at == 0 || at == std::string::npos || at + 1 == value.size()) {
        r.error = "--set '" + value + "': expected NAME=VALUE";
        return r;
      }
      r.options.sets.emplace_back(value.substr(0, at), value.substr(at + 1));
    }
  }
  if (!have_bus) {
    r.error = "missing --bus (vcan0 or local:NAME)";
    return r;
  }
  r.ok = true;
  return r;
}

// ---- clocks --------------------------------------------------------------------------------
uint64_t ThreadCpuClock::now_us() const {
  timespec ts{};
  ::clock_gettime(CLOCK_THREAD_CPUTIME_ID, &ts);
  return static_cast<uint64_t>(ts.tv_sec) * 1'000'000u + static_cast<uint64_t>(ts.tv_nsec) / 1000u;
}

void DeadlineClock::begin_step(uint64_t sample_us) {
  if (in_step_) end_step();   // a step without end_step(): its work ran until now
  // The first step is never late: before it the CPU went to start-up (model, params).
  last_work_us_ = steps_ == 0 ? 0 : work_us_;
  const uint64_t busy_until = step_us_ + last_work_us_;
  uint64_t b = sample_us > busy_until ? sample_us : busy_until;
  if (b < step_us_) b = step_us_;   // never backwards (a sample older than the last step)
  last_late_us_ = b > sample_us ? b - sample_us : 0;
  if (last_late_us_ > 0) {
    ++late_steps_;
    if (last_late_us_ > max_lateness_us_) max_lateness_us_ = last_late_us_;
  }
  step_us_ = b;
  work_us_ = 0;
  in_step_ = true;
  cpu_mark_us_ = cpu_->now_us();
  ++steps_;
}

void DeadlineClock::end_step() {
  if (!in_step_) return;
  const uint64_t cpu = cpu_->now_us();
  const uint64_t used = cpu > cpu_mark_us_ ? cpu - cpu_mark_us_ : 0;
  work_us_ = static_cast<uint64_t>(static_cast<double>(used) * scale_);
  in_step_ = false;
}

// ---- camera ----------------------------------------------------------------------------------
bool SlotCamera::try_open(camera_link::LinkError& why) {
  if (open_) return true;
  why = reader_.open(name_.c_str());
  open_ = why == camera_link::LinkError::kNone;
  return open_;
}

hal::ReadStatus SlotCamera::grab(hal::CameraFrame& out) {
  if (!open_ && !name_.empty()) {
    camera_link::LinkError why{};
    (void)try_open(why);   // the board's retry loop reports why it stays closed
  }
  if (!open_) return hal::ReadStatus::kNoData;
  const hal::ReadStatus st = reader_.grab_at(step_us_, out);
  if (st != hal::ReadStatus::kNew) return st;
  if (out.width != expect_w_ || out.height != expect_h_) {
    if (!mismatch_) {
      bad_w_ = out.width;
      bad_h_ = out.height;
    }
    mismatch_ = true;
    return hal::ReadStatus::kFault;
  }
  return st;
}

// ---- model -----------------------------------------------------------------------------------
void LoadedModel::Free::operator()(std::byte* p) const { ::operator delete[](p, std::align_val_t{nn::kArenaAlignment}); }

namespace {
std::byte* aligned_bytes(std::size_t n) {
  return static_cast<std::byte*>(::operator new[](n == 0 ? 1 : n, std::align_val_t{nn::kArenaAlignment}, std::nothrow));
}
}  // namespace

bool LoadedModel::load(const std::string& path, std::string& error) {
  std::FILE* f = std::fopen(path.c_str(), "rb");
  if (f == nullptr) {
    error = "--model " + path + ": cannot open: " + std::strerror(errno);
    return false;
  }
  std::fseek(f, 0, SEEK_END);
  const long size = std::ftell(f);
  std::fseek(f, 0, SEEK_SET);
  if (size <= 0) {
    std::fclose(f);
    error = "--model " + path + ": empty or unreadable file";
    return false;
  }
  file_size_ = static_cast<std::size_t>(size);
  file_.reset(aligned_bytes(file_size_));
  if (!file_) {
    std::fclose(f);
    error = "--model " + path + ": out of memory for " + std::to_string(file_size_) + " bytes";
    return false;
  }
  const std::size_t n = std::fread(file_.get(), 1, file_size_, f);
  std::fclose(f);
  if (n != file_size_) {
    error = "--model " + path + ": short read";
    return false;
  }
  const std::span<const std::byte> bytes(file_.get(), file_size_);
  const auto pre = nn::format::peek_preset(bytes);
  if (!pre) {
    error = "--model " + path + ": not a model: " + pre.error().what();
    return false;
  }
  preset_ = *pre;
  const auto view = nn::format::decode(bytes, *preset_, nn::format::ModelKind::int8);
  if (!view) {
    error = "--model " + path + ": " + view.error().what();
    return false;
  }
  view_ = *view;
  const std::size_t arena_size = nn::Int8Engine::arena_bytes(*preset_);
  arena_.reset(aligned_bytes(arena_size));
  if (!arena_) {
    error = "--model " + path + ": out of memory for the arena";
    return false;
  }
  const auto prep = engine_.prepare(view_, std::span<std::byte>(arena_.get(), arena_size));
  if (!prep) {
    error = "--model " + path + ": engine refused it: " + prep.error().what();
    return false;
  }
  return true;
}

// ---- network log -----------------------------------------------------------------------------
const char* result_token(uint8_t reason) {
  static constexpr const char* kTokens[] = {"accepted",      "no_output",  "not_finite",
                                            "waypoint_range", "quat_norm", "stale",
                                            "from_future",   "no_estimate"};
  return reason < sizeof(kTokens) / sizeof(kTokens[0]) ? kTokens[reason] : "unknown";
}

NetworkLog::~NetworkLog() {
  if (f_ != nullptr) std::fclose(f_);
}

std::string summary_json(const RunSummary& s) {
  using nlohmann::json;
  json j = json::object();
  j["version"] = kSummaryVersion;
  j["exit_code"] = s.exit_code;
  j["shutdown"] = {{"steps", s.steps},
                   {"sim_time_s", s.sim_time_s},
                   {"raw_commands", s.raw_commands},
                   {"rx_rejected", s.rx_rejected},
                   {"imu_ok", s.imu_ok}};
  json tasks = json::object();
  for (const TaskSummary& t : s.tasks) {
    tasks[t.name] = {{"runs", t.runs},         {"jobs", t.jobs},     {"overruns", t.overruns},
                     {"late", t.late},         {"missed", t.missed}, {"max_us", t.max_us},
                     {"avg_us", t.avg_us}};
  }
  j["tasks"] = tasks;
  j["deadline"] = {{"steps", s.deadline_steps},
                   {"late_steps", s.late_steps},
                   {"max_late_us", s.max_late_us},
                   {"cpu_scale", s.cpu_scale}};
  json n = {{"present", s.network_present}, {"frames", s.frames},
            {"inferences", s.inferences},    {"accepted", s.accepted},
            {"rejected", s.rejected},        {"no_frame", s.no_frame},
            {"camera_faults", s.camera_faults}, {"engine_errors", s.engine_errors},
            {"aborted", s.aborted},          {"last_slices", s.last_slices}};
  for (const auto& [reason, count] : s.rejected_by_reason) n[reason] = count;
  n["fence_turns"] = s.fence_turns;
  n["hold_reason"] = s.hold_reason;
  j["network"] = n;
  json fs = json::array();
  for (const RunSummary::FailsafeEvent& e : s.failsafes) fs.push_back({{"name", e.name}, {"time_s", e.time_s}, {"detail", e.detail}});
  j["failsafes"] = fs;
  if (s.camera) {
    j["camera"] = {{"slot", s.camera_slot},
                   {"last_frame", s.camera_last_frame},
                   {"torn_reads", s.camera_torn_reads},
                   {"overrun_reads", s.camera_overrun_reads}};
  }
  json raised = json::array();
  for (std::size_t i = 0; i < vehicle::kFailsafeCount; ++i) {
    if ((s.failsafes_raised & (1u << i)) != 0) raised.push_back(vehicle::to_string(static_cast<vehicle::Failsafe>(i)));
  }
  j["failsafes_raised"] = raised;
  if (s.battery) {
    j["battery"] = {{"voltage_v", s.battery_voltage_v},   {"voltage_cell_v", s.battery_voltage_cell_v},
                    {"cell_count", s.battery_cells},      {"remaining", s.battery_remaining},
                    {"warning", s.battery_warning},       {"connected", s.battery_connected},
                    {"samples", s.battery_samples},       {"rejected", s.battery_rejected}};
  }
  if (s.ulog) {
    j["ulog"] = {{"file", s.ulog_file},
                 {"state", s.ulog_state},
                 {"stop_reason", s.ulog_stop_reason},
                 {"bytes", s.ulog_bytes},
                 {"messages", s.ulog_messages},
                 {"dropped_messages", s.ulog_dropped},
                 {"dropouts", s.ulog_dropouts},
                 {"sink_errors", s.ulog_sink_errors},
                 {"param_changes", s.ulog_param_changes},
                 {"ring_peak", s.ulog_ring_peak}};
    json topics = json::object();
    for (const RunSummary::UlogTopic& t : s.ulog_topics) topics[t.name] = {{"rate_hz", t.rate_hz}, {"fields", t.fields}};
    j["ulog"]["topics"] = topics;
  }
  return j.dump(2) + "\n";
}

bool summary_open(const std::string& path, std::string& error) {
  std::FILE* f = std::fopen(path.c_str(), "w");
  if (f == nullptr) {
    error = "--summary " + path + ": cannot create: " + std::strerror(errno);
    return false;
  }
  std::fclose(f);
  return true;
}

bool output_path_ok(const char* flag, const std::string& path, std::string& error) {
  const std::size_t slash = path.rfind('/');
  const std::string dir = slash == std::string::npos ? "." : (slash == 0 ? "/" : path.substr(0, slash));
  struct stat st{};
  int cause = 0;
  if (::stat(path.c_str(), &st) == 0) {
    if (S_ISDIR(st.st_mode)) cause = EISDIR;
    else if (::access(path.c_str(), W_OK) != 0) cause = errno;
  } else if (errno != ENOENT) {
    cause = errno;
  } else if (::stat(dir.c_str(), &st) != 0) {
    cause = errno;
  } else if (!S_ISDIR(st.st_mode)) {
    cause = ENOTDIR;
  } else if (::access(dir.c_str(), W_OK | X_OK) != 0) {
    cause = errno;
  }
  if (cause == 0) return true;
  error = std::string(flag) + " " + path + ": cannot create: " + std::strerror(cause);
  return false;
}

bool summary_write(const std::string& path, const std::string& text, std::string& error) {
  std::FILE* f = std::fopen(path.c_str(), "w");
  if (f == nullptr) {
    error = "--summary " + path + ": cannot create: " + std::strerror(errno);
    return false;
  }
  const bool wrote = std::fwrite(text.data(), 1, text.size(), f) == text.size();
  const bool closed = std::fclose(f) == 0;
  if (!wrote || !closed) {
    error = "--summary " + path + ": write failed: " + std::strerror(errno);
    return false;
  }
  return true;
}

bool NetworkLog::open(const std::string& path, std::string& error) {
  f_ = std::fopen(path.c_str(), "w");
  if (f_ == nullptr) {
    error = "--network-log " + path + ": cannot create: " + std::strerror(errno);
    return false;
  }
  std::fprintf(f_, "%s\n", kNetworkLogHeader);
  std::fflush(f_);
  return true;
}

void NetworkLog::row(uint64_t time_us, uint64_t frame_us, std::span<const float, 7> v,
                     const char* result, std::span<const float, 3> est_ned, float est_height,
                     float est_yaw_deg, bool est_valid) {
  if (f_ == nullptr) return;
  std::fprintf(f_, "%llu,%llu", static_cast<unsigned long long>(time_us),
               static_cast<unsigned long long>(frame_us));
  for (float x : v) std::fprintf(f_, ",%.6g", static_cast<double>(x));
  std::fprintf(f_, ",%s,%.4f,%.4f,%.4f,%.4f,%.2f,%d\n", result, static_cast<double>(est_ned[0]),
               static_cast<double>(est_ned[1]), static_cast<double>(est_ned[2]),
               static_cast<double>(est_height), static_cast<double>(est_yaw_deg),
               est_valid ? 1 : 0);
  std::fflush(f_);   // readers tail it live (the TUI's HUD); at most one row per network job
}

void NetworkLog::flush() {
  if (f_ != nullptr) std::fflush(f_);
}

// ---- FileStorage ---------------------------------------------------------------------------
bool FileStorage::open(const std::string& path, std::string& message) {
  path_ = path;
  bytes_.fill(std::byte{0xFF});
  std::FILE* f = std::fopen(path.c_str(), "rb");
  if (f == nullptr) {
    if (errno != ENOENT) {
      message = "cannot read params file '" + path + "': " + std::strerror(errno);
      return false;
    }
    f = std::fopen(path.c_str(), "wb");
    if (f == nullptr) {
      message = "cannot create params file '" + path + "': " + std::strerror(errno);
      return false;
    }
    const std::size_t n = std::fwrite(bytes_.data(), 1, kSize, f);
    std::fclose(f);
    if (n != kSize) {
      message = "cannot write params file '" + path + "'";
      return false;
    }
    message = "params file '" + path + "' created (defaults)";
    open_ = true;
    return true;
  }
  const std::size_t n = std::fread(bytes_.data(), 1, kSize, f);
  const bool longer = std::fgetc(f) != EOF;
  std::fclose(f);
  if (n != kSize || longer) {
    message = "params file '" + path + "' has " + (longer ? "more" : std::to_string(n)) +
              " bytes, expected " + std::to_string(kSize) + ": treated as erased";
    bytes_.fill(std::byte{0xFF});
  } else {
    message = "params file '" + path + "' opened";
  }
  open_ = true;
  return true;
}

bool FileStorage::read(std::size_t offset, std::span<std::byte> out) {
  if (!open_ || offset > kSize || out.size() > kSize - offset) return false;
  std::memcpy(out.data(), bytes_.data() + offset, out.size());
  return true;
}

bool FileStorage::write(std::size_t offset, std::span<const std::byte> data) {
  if (!open_ || offset > kSize || data.size() > kSize - offset) return false;
  std::memcpy(bytes_.data() + offset, data.data(), data.size());
  // Write the whole image to a temporary file and rename it over: a crash never leaves half.
  const std::string tmp = path_ + ".tmp";
  std::FILE* f = std::fopen(tmp.c_str(), "wb");
  if (f == nullptr) return false;
  const bool ok = std::fwrite(bytes_.data(), 1, kSize, f) == kSize && std::fflush(f) == 0;
  std::fclose(f);
  if (!ok) return false;
  return std::rename(tmp.c_str(), path_.c_str()) == 0;
}

// ---- PosixConsole --------------------------------------------------------------------------
PosixConsole::~PosixConsole() {
  drop_client();
  if (listen_fd_ >= 0) {
    ::close(listen_fd_);
    ::unlink(path_.c_str());
  }
}

bool PosixConsole::open_stdio(std::string& message) {
  in_fd_ = STDIN_FILENO;
  out_fd_ = STDOUT_FILENO;
  is_socket_ = false;
  message = "console on stdio";
  return true;
}

bool PosixConsole::open_unix(const std::string& path, std::string& message) {
  sockaddr_un addr{};
  if (path.size() >= sizeof(addr.sun_path)) {
    message = "console socket path too long: " + path;
    return false;
  }
  listen_fd_ = ::socket(AF_UNIX, SOCK_STREAM | SOCK_NONBLOCK | SOCK_CLOEXEC, 0);
  if (listen_fd_ < 0) {
    message = std::string("console socket: ") + std::strerror(errno);
    return false;
  }
  addr.sun_family = AF_UNIX;
  std::memcpy(addr.sun_path, path.c_str(), path.size() + 1);
  struct stat st{};
  if (::stat(path.c_str(), &st) == 0 && S_ISSOCK(st.st_mode)) ::unlink(path.c_str());
  if (::bind(listen_fd_, reinterpret_cast<sockaddr*>(&addr), sizeof(addr)) != 0 ||
      ::listen(listen_fd_, 1) != 0) {
    message = "console socket " + path + ": " + std::strerror(errno);
    ::close(listen_fd_);
    listen_fd_ = -1;
    return false;
  }
  path_ = path;
  is_socket_ = true;
  message = "console on unix:" + path;
  return true;
}

void PosixConsole::accept_client() {
  if (listen_fd_ < 0 || in_fd_ >= 0) return;
  const int fd = ::accept4(listen_fd_, nullptr, nullptr, SOCK_NONBLOCK | SOCK_CLOEXEC);
  if (fd < 0) return;
  in_fd_ = fd;
  out_fd_ = fd;
  static constexpr char kHello[] = "canopy-fw CLI (type help)\r\n# ";
  write(std::span<const char>(kHello, sizeof(kHello) - 1));
}

void PosixConsole::drop_client() {
  if (is_socket_ && in_fd_ >= 0) ::close(in_fd_);
  in_fd_ = -1;
  out_fd_ = -1;
}

std::size_t PosixConsole::read(std::span<char> out) {
  if (out.empty()) return 0;
  if (in_fd_ < 0) accept_client();
  if (in_fd_ < 0) return 0;
  pollfd p{in_fd_, POLLIN, 0};
  if (::poll(&p, 1, 0) <= 0) return 0;
  const ssize_t n = ::read(in_fd_, out.data(), out.size());
  if (n > 0) return static_cast<std::size_t>(n);
  if (n == 0 || (errno != EAGAIN && errno != EINTR)) {
    // EOF: a socket client left (wait for the next); stdin closed (run without a console).
    if (is_socket_) {
      drop_client();
    } else {
      in_fd_ = -1;
    }
  }
  return 0;
}

void PosixConsole::write(std::span<const char> text) {
  if (out_fd_ < 0) return;
  std::size_t done = 0;
  for (int guard = 0; done < text.size() && guard < 64; ++guard) {
    const ssize_t n = is_socket_ ? ::send(out_fd_, text.data() + done, text.size() - done,
                                          MSG_NOSIGNAL)
                                 : ::write(out_fd_, text.data() + done, text.size() - done);
    if (n > 0) {
      done += static_cast<std::size_t>(n);
      continue;
    }
    if (n < 0 && (errno == EAGAIN || errno == EINTR)) {
      pollfd p{out_fd_, POLLOUT, 0};
      ::poll(&p, 1, 10);
      continue;
    }
    if (is_socket_) drop_client();
    return;
  }
}

}  // namespace canopy::boards::sitl

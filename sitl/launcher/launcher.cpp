// Process management and `canopy run` (see launcher.hpp).
#include "sitl/launcher/launcher.hpp"

#include <fcntl.h>
#include <signal.h>
#include <sys/mman.h>
#include <sys/prctl.h>
#include <sys/stat.h>
#include <sys/wait.h>
#include <time.h>
#include <unistd.h>

#include <nlohmann/json.hpp>

#include <algorithm>
#include <cerrno>
#include <cstdlib>
#include <cstdio>
#include <cstring>
#include <fstream>
#include <sstream>

#include "drivers/socketcan/socketcan.hpp"
#include "nn/format/format.hpp"
#include "sitl/camera_link/camera_link.hpp"
#include "sitl/environments/environments.hpp"
#include "sitl/mission/mission.hpp"

namespace canopy::sitl::launcher {
namespace {

volatile sig_atomic_t g_stop = 0;   // the signal that asked us to stop (0: none)
void on_signal(int sig) { g_stop = sig; }

void install_signals() {
  struct sigaction sa{};
  sa.sa_handler = on_signal;
  sigemptyset(&sa.sa_mask);
  sigaction(SIGINT, &sa, nullptr);
  sigaction(SIGTERM, &sa, nullptr);
  sigaction(SIGHUP, &sa, nullptr);
  signal(SIGPIPE, SIG_IGN);
}

void sleep_ms(int ms) {
  timespec ts{ms / 1000, (ms % 1000) * 1'000'000L};
  nanosleep(&ts, nullptr);
}

std::string slurp(const std::string& path) {
  std::ifstream f(path);
  std::stringstream ss;
  ss << f.rdbuf();
  return ss.str();
}

std::string tail_lines(const std::string& text, int n) {
  std::size_t pos = text.size();
  for (int i = 0; i < n && pos > 0; ++i) {
    pos = text.rfind('\n', pos - 1);
    if (pos == std::string::npos) return text;
  }
  return text.substr(pos == 0 ? 0 : pos + 1);
}

}  // namespace

std::string last_error_line(const std::string& log_text) {
  std::string last;
  std::size_t begin = 0;
  while (begin < log_text.size()) {
    std::size_t nl = log_text.find('\n', begin);
    if (nl == std::string::npos) nl = log_text.size();
    std::string line = log_text.substr(begin, nl - begin);
    if (!line.empty() && line.back() == '\r') line.pop_back();
    if (line.find("error:") != std::string::npos) last = std::move(line);   // not counters like engine_errors=0
    begin = nl + 1;
  }
  return last;
}

namespace {
std::string signal_name(int sig) {
  const char* abbrev = ::sigabbrev_np(sig);
  return abbrev ? std::string("SIG") + abbrev : "signal " + std::to_string(sig);
}
bool killed(int status) { return status > kExitSignalBase && status < kExitSignalBase + NSIG; }
}  // namespace

std::string describe_exit(int status) {
  if (killed(status)) return "was killed by " + signal_name(status - kExitSignalBase);
  return "exited with status " + std::to_string(status);
}

ShmCleanup::ShmCleanup(const std::string& bus) {
  if (bus.rfind("local:", 0) == 0) local_bus_ = bus.substr(6);
}

ShmCleanup::~ShmCleanup() {
  if (!local_bus_.empty()) socketcan::unlink_local_bus(local_bus_);
  char path[camera_link::kMaxNameChars + 16];
  if (!camera_slot_.empty() && camera_link::slot_path(camera_slot_.c_str(), path)) ::shm_unlink(path);
}

std::string find_binary(const std::string& name, std::string& error) {
  const BinaryLookup b = lookup_binary(name, {"boards/sitl", "sitl/sim", "sitl/collect", "sitl/evaluate"});
  if (!b.path.empty() || !b.error.empty()) {
    error = b.error;
    return b.path;
  }
  error = "cannot find " + name + " next to the canopy binary (" + self_dir() +
          ") or in the build tree; build it (cmake --build --preset sitl) or set $" + b.env;
  return {};
}

namespace {
constexpr const char* kAarch64Board = "linux-aarch64";
constexpr const char* kQemuAarch64 = "qemu-aarch64-static";
constexpr const char* kAarch64Sysroot = "/usr/aarch64-linux-gnu";
constexpr const char* kAarch64Image = "canopy-linux";
constexpr const char* kF405Board = "matekf405";
constexpr const char* kQemuArm = "qemu-system-arm";
constexpr const char* kF405Image = "canopy_matekf405.elf";
constexpr const char* kF405ImageEnv = "CANOPY_F405_IMAGE";
constexpr const char* kHilBridge = "canopy-hil";
// QEMU's -icount shift: 2^3 = 8 ns of virtual time per instruction, the nearest power of two
// not faster than a 168 MHz Cortex-M4 at 0.75-1 instruction per cycle (docs/boards.md).
constexpr int kF405IcountShift = 3;

std::string find_in_path(const std::string& name) {
  const char* path = std::getenv("PATH");
  std::string dirs = path != nullptr ? path : "/usr/bin:/bin";
  std::size_t start = 0;
  while (start <= dirs.size()) {
    const std::size_t colon = std::min(dirs.find(':', start), dirs.size());
    const std::string dir = dirs.substr(start, colon - start);
    const std::string candidate = (dir.empty() ? std::string(".") : dir) + "/" + name;
    if (is_executable(candidate)) return candidate;
    start = colon + 1;
  }
  return {};
}
}  // namespace

namespace {
// --board matekf405: canopy-hil (the bridge) with qemu-system-arm and the F405 image.
bool f405_argv(const std::string& bus, const std::string& summary_file, const std::vector<std::string>& fw_args,
               std::vector<std::string>& argv, std::string& error) {
  // The autonomy flags become canopy-hil's: the camera slot and the network CSV (the image
  // flies the model embedded in it at build time, so --model only picks the camera size).
  std::vector<std::string> hil_args;
  for (std::size_t i = 0; i < fw_args.size(); ++i) {
    const bool has_value = i + 1 < fw_args.size();
    if ((fw_args[i] == "--camera" || fw_args[i] == "--network-log" || fw_args[i] == "--frames-dir") && has_value) {
      hil_args.insert(hil_args.end(), {fw_args[i], fw_args[i + 1]});
      ++i;
    } else if (fw_args[i] == "--model" && has_value) {
      ++i;
    } else if (fw_args[i] == "--console" && has_value && fw_args[i + 1].rfind("unix:", 0) == 0) {
      hil_args.insert(hil_args.end(), {"--console", fw_args[++i]});   // the board's CLI (over HIL frames)
    } else if (fw_args[i] == "--console") {
      error = "--board matekf405: --console takes unix:PATH (the board's CLI on a socket), not " +
              (has_value ? "'" + fw_args[i + 1] + "'" : std::string("nothing"));
      return false;
    } else if (fw_args[i] == "--set" && has_value) {   // sent to the board's CLI before lockstep
      hil_args.insert(hil_args.end(), {"--set", fw_args[++i]});
    } else if (fw_args[i].rfind("--set=", 0) == 0) {
      hil_args.insert(hil_args.end(), {"--set", fw_args[i].substr(6)});
    } else {
      error = "--board matekf405 flies the image's own parameters: canopy-fw flag " + fw_args[i] + " does not apply";
      return false;
    }
  }
  const std::string qemu = find_in_path(kQemuArm);
  if (qemu.empty()) {
    error = std::string("--board matekf405 needs ") + kQemuArm +
            " on $PATH (Debian package qemu-system-arm: scripts/deps.sh installs it)";
    return false;
  }
  std::string image;
  if (const char* e = std::getenv(kF405ImageEnv); e != nullptr && *e != '\0') {
    if (!is_file(e)) {
      error = std::string("$") + kF405ImageEnv + "=" + e + " is not a file";
      return false;
    }
    image = e;
  } else {
    for (const std::string& d : tree_dirs("build/matekf405/boards/matekf405")) {
      if (is_file(d + "/" + kF405Image)) {
        image = d + "/" + kF405Image;
        break;
      }
    }
  }
  if (image.empty()) {
    error = std::string("--board matekf405: the F405 image ") + kF405Image +
            " is not built (cmake --preset matekf405 && cmake --build --preset matekf405 --target "
            "canopy_matekf405) or set $" + kF405ImageEnv;
    return false;
  }
  std::string err;
  const std::string bridge = find_binary(kHilBridge, err);
  if (bridge.empty()) {
    error = "--board matekf405: " + err;
    return false;
  }
  argv = {bridge, "--bus", bus, "--qemu", qemu, "--image", image, "--icount", std::to_string(kF405IcountShift)};
  if (!summary_file.empty()) argv.insert(argv.end(), {"--summary", summary_file});
  argv.insert(argv.end(), hil_args.begin(), hil_args.end());
  return true;
}
}  // namespace

bool board_firmware_argv(const std::string& board, const std::string& bus, const std::string& params_file,
                         const std::vector<std::string>& fw_args, std::vector<std::string>& argv,
                         std::string& error, const std::string& summary_file) {
  if (board == kF405Board) return f405_argv(bus, summary_file, fw_args, argv, error);
  if (board != kAarch64Board) {
    error = "--board '" + board + "': expected linux-aarch64 or matekf405 (the default is canopy-fw, the SITL board)";
    return false;
  }
  const std::string qemu = find_in_path(kQemuAarch64);
  if (qemu.empty()) {
    error = std::string("--board linux-aarch64 needs ") + kQemuAarch64 +
            " on $PATH (Debian package qemu-user-static: scripts/deps.sh installs it)";
    return false;
  }
  struct stat st{};
  if (::stat(kAarch64Sysroot, &st) != 0 || !S_ISDIR(st.st_mode)) {
    error = std::string("--board linux-aarch64 needs the aarch64 C/C++ runtime in ") + kAarch64Sysroot +
            " (Debian packages libc6-arm64-cross libstdc++6-arm64-cross, with g++-aarch64-linux-gnu)";
    return false;
  }
  const BinaryLookup env = lookup_binary(kAarch64Image, {});
  std::string image;
  if (const char* e = std::getenv(env.env.c_str()); e != nullptr && *e != '\0') {
    if (!env.error.empty()) {
      error = env.error;
      return false;
    }
    image = env.path;
  } else {
    for (const std::string& d : tree_dirs("build/linux-aarch64/boards/linux-aarch64")) {
      if (is_executable(d + "/" + kAarch64Image)) {
        image = d + "/" + kAarch64Image;
        break;
      }
    }
  }
  if (image.empty()) {
    error = std::string("--board linux-aarch64: the aarch64 image ") + kAarch64Image +
            " is not built (cmake --preset linux-aarch64 && cmake --build --preset linux-aarch64 "
            "--target canopy-linux) or set $" + env.env;
    return false;
  }
  argv = {qemu, "-L", kAarch64Sysroot, image, "--bus", bus, "--console", "none", "--params", params_file};
  for (std::size_t i = 0; i < fw_args.size(); ++i) {
    const bool has_value = i + 1 < fw_args.size();
    if (fw_args[i] == "--camera" && has_value) {
      argv.insert(argv.end(), {"--camera", "slot:" + fw_args[++i]});
    } else {
      argv.push_back(fw_args[i]);
    }
  }
  return true;
}

namespace {
constexpr const char* kForestModel = "f405_forest_int8.mtrl";
constexpr const char* kSyntheticModel = "f405_synthetic_int8.mtrl";

}  // namespace

// canopy-fw's --summary JSON (boards/sitl summary_json) into the launcher's "firmware" object:
// shutdown counters, tasks, deadline, network, failsafes, ulog (when logging), and the rate loop's misses.
bool add_fw_summary(const std::string& summary_path, nlohmann::json& fwj) {
  const nlohmann::json s = nlohmann::json::parse(slurp(summary_path), nullptr, false);
  if (s.is_discarded() || !s.is_object()) return false;
  fwj["summary"] = summary_path;
  if (s.contains("shutdown")) {
    fwj["steps"] = s["shutdown"].value("steps", uint64_t{0});
    fwj["rx_rejected"] = s["shutdown"].value("rx_rejected", uint64_t{0});
  }
  for (const char* key : {"shutdown", "tasks", "deadline", "network", "failsafes", "camera", "ulog", "hil"}) {
    if (s.contains(key)) fwj[key] = s[key];
  }
  if (s.contains("tasks") && s["tasks"].is_object()) {
    const nlohmann::json& tasks = s["tasks"];
    double late = 0, missed = 0, overruns = 0;
    for (const char* n : {"imu", "rate", "motors"}) {   // the gyro-locked chain
      if (!tasks.contains(n)) continue;
      late += tasks[n].value("late", 0.0);
      missed += tasks[n].value("missed", 0.0);
      overruns += tasks[n].value("overruns", 0.0);
    }
    fwj["rate_loop"] = {{"late", late}, {"missed", missed}, {"overruns", overruns}};
  }
  return true;
}

namespace {
}  // namespace

std::string find_default_model(std::string& error) {
  for (const char* name : {kForestModel, kSyntheticModel}) {
    if (std::string p = find_model(name); !p.empty()) return p;
  }
  error = std::string("no default model: neither ") + kForestModel + " nor " + kSyntheticModel +
          " found in nn/models above " + self_dir() + " (or $CANOPY_MODEL_DIR); pass --model FILE";
  return {};
}

bool resolve_autonomy(const AutonomyOptions& a, const std::string& bus, const std::string& network_log,
                      AutonomySetup& out, std::string& error) {
  out = AutonomySetup{};
  if (!a.enabled()) return true;
  const std::string env = a.env.empty() ? "forest" : a.env;
  if (!env::parse_kind(env)) {
    error = "--env '" + env + "': expected " + env::kKindNames;
    return false;
  }
  std::string model = a.model;
  if (model.empty()) {
    model = find_default_model(error);
    if (model.empty()) return false;
  }
  // The preset says the camera size; canopy-fw validates the whole file again.
  std::ifstream f(model, std::ios::binary);
  if (!f) {
    error = "--model " + model + ": cannot open: " + std::strerror(errno);
    return false;
  }
  std::vector<char> head(nn::format::kHeaderBytes + nn::format::kCrcBytes);
  f.read(head.data(), static_cast<std::streamsize>(head.size()));
  const auto pre = nn::format::peek_preset(std::span<const std::byte>(
      reinterpret_cast<const std::byte*>(head.data()), static_cast<std::size_t>(f.gcount())));
  if (!pre) {
    error = "--model " + model + ": not a model file: " + pre.error().what();
    return false;
  }
  const nn::Preset& p = **pre;
  std::string name = bus.rfind("local:", 0) == 0 ? bus.substr(6) : bus;
  std::replace_if(name.begin(), name.end(), [](char c) { return !(std::isalnum(static_cast<unsigned char>(c)) || c == '_' || c == '.' || c == '-'); }, '_');
  const int rate = a.camera_rate_hz > 0 ? a.camera_rate_hz : kCameraRateHz;
  const std::string cam = std::to_string(p.input_w) + "x" + std::to_string(p.input_h) + "@" + std::to_string(rate);
  out.model = model;
  out.camera_slot = name;
  out.sim_args = {"--env", env, "--camera", cam, "--camera-name", name};
  if (!a.env_seed.empty()) out.sim_args.insert(out.sim_args.end(), {"--env-seed", a.env_seed});
  // The firmware's own geofence inside the world's (the size does not depend on the seed); a
  // later --fw-arg --set=auto_fence=R overrides it (0: off).
  const double fence_m = env::Environment::generate(*env::parse_kind(env), 0).fence_half_size_m() - env::kFirmwareFenceMarginM;
  char fence[32];
  std::snprintf(fence, sizeof fence, "%g", fence_m);
  out.fw_args = {"--camera", name, "--model", model, "--set", std::string("auto_fence=") + fence};
  if (!network_log.empty()) out.fw_args.insert(out.fw_args.end(), {"--network-log", network_log});
  out.summary = "autonomy: env " + env + (a.env_seed.empty() ? "" : " (seed " + a.env_seed + ")") + ", camera " + cam +
                " on slot " + name + ", model " + model + " (preset " + std::string(p.name) + "), firmware geofence " +
                fence + " m round the arming point";
  return true;
}

int exec_tool(const std::string& name, const std::string& what, const std::vector<std::string>& args) {
  std::string err;
  const std::string bin = find_binary(name, err);
  if (bin.empty()) {
    std::fprintf(stderr, "canopy: error: %s is not built (%s; cmake --build BUILD_DIR --target %s): %s\n",
                 name.c_str(), what.c_str(), name.c_str(), err.c_str());
    return 2;
  }
  std::vector<char*> argv;
  argv.push_back(const_cast<char*>(bin.c_str()));
  for (const std::string& a : args) argv.push_back(const_cast<char*>(a.c_str()));
  argv.push_back(nullptr);
  ::execv(bin.c_str(), argv.data());
  std::fprintf(stderr, "canopy: error: cannot run %s: %s\n", bin.c_str(), std::strerror(errno));
  return 1;
}

ProcessGroup::~ProcessGroup() { terminate_all(); }

pid_t ProcessGroup::spawn(const std::vector<std::string>& argv, const std::string& log_path, std::string& error) {
  std::vector<char*> args;
  for (const std::string& a : argv) args.push_back(const_cast<char*>(a.c_str()));
  args.push_back(nullptr);
  int log_fd = -1;
  if (!log_path.empty()) {
    log_fd = ::open(log_path.c_str(), O_WRONLY | O_CREAT | O_APPEND | O_CLOEXEC, 0644);
    if (log_fd < 0) {
      error = "cannot write log " + log_path + ": " + std::strerror(errno);
      return -1;
    }
  }
  const pid_t parent = ::getpid();
  const pid_t pid = ::fork();
  if (pid < 0) {
    error = std::string("fork: ") + std::strerror(errno);
    if (log_fd >= 0) ::close(log_fd);
    return -1;
  }
  if (pid == 0) {
    // Child: join (or found) the group, die with the launcher, redirect output, exec.
    ::setpgid(0, pgid_);
    ::prctl(PR_SET_PDEATHSIG, SIGTERM);
    if (::getppid() != parent) ::_exit(127);
    signal(SIGPIPE, SIG_DFL);
    if (log_fd >= 0) {
      ::dup2(log_fd, STDOUT_FILENO);
      ::dup2(log_fd, STDERR_FILENO);
    }
    const int devnull = ::open("/dev/null", O_RDONLY);
    if (devnull >= 0) ::dup2(devnull, STDIN_FILENO);
    ::execv(args[0], args.data());
    std::fprintf(stderr, "canopy: cannot start %s: %s\n", args[0], std::strerror(errno));
    ::_exit(127);
  }
  ::setpgid(pid, pgid_);   // both sides, so the group exists before either continues
  if (pgid_ == 0) pgid_ = pid;
  if (log_fd >= 0) ::close(log_fd);
  alive_.push_back(pid);
  return pid;
}

int ProcessGroup::wait(pid_t pid) {
  int st = 0;
  for (;;) {
    const pid_t r = ::waitpid(pid, &st, 0);
    if (r == pid) break;
    if (r < 0 && errno == EINTR) {
      if (g_stop) terminate_all();
      continue;
    }
    return -1;
  }
  alive_.erase(std::remove(alive_.begin(), alive_.end(), pid), alive_.end());
  return WIFEXITED(st) ? WEXITSTATUS(st) : 128 + WTERMSIG(st);
}

bool ProcessGroup::poll(pid_t pid, int& status) {
  int st = 0;
  const pid_t r = ::waitpid(pid, &st, WNOHANG);
  if (r != pid) return false;
  alive_.erase(std::remove(alive_.begin(), alive_.end(), pid), alive_.end());
  status = WIFEXITED(st) ? WEXITSTATUS(st) : 128 + WTERMSIG(st);
  return true;
}

void ProcessGroup::terminate_all(int grace_ms) {
  if (alive_.empty()) return;
  if (pgid_ > 0) ::kill(-pgid_, SIGTERM);
  constexpr int kPollMs = 20;
  for (int waited = 0; waited < grace_ms && !alive_.empty(); waited += kPollMs) {
    for (std::size_t i = 0; i < alive_.size();) {
      int st = 0;
      if (::waitpid(alive_[i], &st, WNOHANG) == alive_[i]) {
        alive_.erase(alive_.begin() + static_cast<long>(i));
      } else {
        ++i;
      }
    }
    if (!alive_.empty()) sleep_ms(kPollMs);
  }
  if (!alive_.empty()) {
    if (pgid_ > 0) ::kill(-pgid_, SIGKILL);
    for (pid_t p : alive_) {
      ::kill(p, SIGKILL);
      int st = 0;
      ::waitpid(p, &st, 0);
    }
    alive_.clear();
  }
}

int run_command(const RunOptions& o) {
  install_signals();
  // 1. The script first: a bad line is an error before anything starts.
  {
    std::ifstream f(o.script);
    if (!f) {
      std::fprintf(stderr, "canopy: error: cannot open --script %s\n", o.script.c_str());
      return kExitBadInput;
    }
    const MissionParse p = parse_mission(slurp(o.script));
    if (!p.ok()) {
      std::fprintf(stderr, "canopy: error: %s: %s\n", o.script.c_str(), p.error.c_str());
      return kExitBadInput;
    }
  }
  // The summary must be writable before anything is created (the logs sit beside it).
  {
    const int fd = ::open(o.json.c_str(), O_WRONLY | O_CREAT | O_CLOEXEC, 0644);
    if (fd < 0) {
      std::fprintf(stderr, "canopy: error: cannot write --json %s: %s\n", o.json.c_str(), std::strerror(errno));
      return kExitBadInput;
    }
    ::close(fd);
    ::unlink(o.json.c_str());   // a summary left from an earlier run must not be read as this one's
  }
  // The flight log's path: one that cannot be created is an error before anything flies.
  if (!o.ulog.empty()) {
    std::FILE* f = std::fopen(o.ulog.c_str(), "w");
    if (f == nullptr) {
      std::fprintf(stderr, "canopy: error: --ulog %s: cannot create: %s\n", o.ulog.c_str(), std::strerror(errno));
      return kExitBadInput;
    }
    std::fclose(f);
  }
  std::string err;
  const std::string sim = find_binary("canopy-sim", err);
  // --board: the board's image replaces canopy-fw (board_firmware_argv() below finds it).
  const std::string fw = sim.empty() ? std::string() : o.board.empty() ? find_binary("canopy-fw", err) : o.board;
  if (sim.empty() || fw.empty()) {
    std::fprintf(stderr, "canopy: error: %s\n", err.c_str());
    return kExitBadInput;
  }
  // 2. The bus: a local ring (ours, or the one --bus local:NAME names) is removed at the end,
  // with the camera slot, on every path out of here.
  const bool own_bus = o.bus.empty();
  const std::string bus = own_bus ? "local:canopy-" + std::to_string(::getpid()) : o.bus;
  socketcan::BusHandle keep;
  {
    auto b = socketcan::open_bus(bus);
    if (!b) {
      std::fprintf(stderr, "canopy: error: %s\n", b.error().what());
      return kExitBadInput;
    }
    keep = *b;
    if (!o.quiet) std::fprintf(stderr, "canopy: bus %s\n", keep->describe());
  }
  ShmCleanup cleanup(bus);
  const std::string fw_log = o.json + ".fw.log";
  const std::string sim_log = o.json + ".sim.log";
  const std::string net_log = o.json + ".network.csv";
  const std::string fw_summary = o.json + ".fw.json";
  ::unlink(fw_log.c_str());
  ::unlink(fw_summary.c_str());
  ::unlink(sim_log.c_str());
  AutonomySetup autonomy;
  if (!resolve_autonomy(o.autonomy, bus, net_log, autonomy, err)) {
    std::fprintf(stderr, "canopy: error: %s\n", err.c_str());
    return kExitBadInput;
  }
  if (!autonomy.camera_slot.empty()) cleanup.add_camera_slot(autonomy.camera_slot);
  if (!o.quiet && !autonomy.summary.empty()) std::fprintf(stderr, "canopy: %s\n", autonomy.summary.c_str());
  GcsPort gcs;
  if (!gcs.resolve(o.mavlink, err)) {
    std::fprintf(stderr, "canopy: error: %s\n", err.c_str());
    return 2;
  }
  if (!o.quiet) std::fprintf(stderr, "canopy: %s\n", gcs.describe().c_str());
  ProcessGroup group;
  std::vector<std::string> fw_argv = {fw, "--bus", bus, "--console", "none", "--summary", fw_summary};
  fw_argv.insert(fw_argv.end(), gcs.fw_args().begin(), gcs.fw_args().end());
  if (!o.ulog.empty()) fw_argv.insert(fw_argv.end(), {"--ulog", o.ulog});
  fw_argv.insert(fw_argv.end(), autonomy.fw_args.begin(), autonomy.fw_args.end());
  fw_argv.insert(fw_argv.end(), o.fw_args.begin(), o.fw_args.end());
  const std::string board_params = o.json + ".params.bin";   // --board: a fresh parameter file
  struct RemoveFile {
    std::string path;
    ~RemoveFile() {
      if (!path.empty()) ::unlink(path.c_str());
    }
  } remove_params{o.board.empty() ? std::string() : board_params};
  if (!o.board.empty()) {
    if (!o.ulog.empty() && o.board != "linux-aarch64") {
      std::fprintf(stderr, "canopy: error: --ulog: --board %s writes no flight log\n", o.board.c_str());
      return kExitBadInput;
    }
    std::vector<std::string> args = autonomy.fw_args;
    if (!o.ulog.empty()) args.insert(args.end(), {"--ulog", o.ulog});   // canopy-linux writes it as canopy-fw does
    args.insert(args.end(), o.fw_args.begin(), o.fw_args.end());
    ::unlink(board_params.c_str());
    if (!board_firmware_argv(o.board, bus, board_params, args, fw_argv, err, fw_summary)) {
      std::fprintf(stderr, "canopy: error: %s\n", err.c_str());
      return kExitBadInput;
    }
    if (!o.quiet) std::fprintf(stderr, "canopy: firmware %s under %s\n", fw_argv[o.board == kF405Board ? 6 : 3].c_str(),
                               fw_argv[o.board == kF405Board ? 4 : 0].c_str());
  }
  const pid_t fw_pid = group.spawn(fw_argv, fw_log, err);
  if (fw_pid < 0) {
    std::fprintf(stderr, "canopy: error: %s\n", err.c_str());
    return kExitRunError;
  }
  std::vector<std::string> sim_argv = {sim, "--bus", bus, "--mission", o.script, "--json", o.json, "--speed", o.speed, "--seed", o.seed};
  if (!o.csv.empty()) sim_argv.insert(sim_argv.end(), {"--csv", o.csv});
  if (!o.airframe.empty()) sim_argv.insert(sim_argv.end(), {"--airframe", o.airframe});
  if (!o.candump.empty()) sim_argv.insert(sim_argv.end(), {"--log-candump", o.candump});
  sim_argv.insert(sim_argv.end(), autonomy.sim_args.begin(), autonomy.sim_args.end());
  sim_argv.insert(sim_argv.end(), o.sim_args.begin(), o.sim_args.end());
  const pid_t sim_pid = group.spawn(sim_argv, sim_log, err);
  if (sim_pid < 0) {
    std::fprintf(stderr, "canopy: error: %s\n", err.c_str());
    return kExitRunError;
  }
  // 3. Until the simulator ends (mission done, error), the firmware dies, or a signal.
  int sim_rc = -1, fw_rc = -1;
  bool fw_died = false;
  int stop_signal = 0;
  constexpr int kPollMs = 10;
  while (true) {
    if (group.poll(sim_pid, sim_rc)) break;
    if (!fw_died && group.poll(fw_pid, fw_rc)) {
      // Without the firmware the simulator can only time out waiting for it: stop it now
      // and report why the firmware stopped.
      fw_died = true;
      ::kill(sim_pid, SIGTERM);
    }
    if (g_stop) {
      stop_signal = g_stop;
      std::fprintf(stderr, "canopy: interrupted by %s, stopping canopy-sim and canopy-fw\n", signal_name(stop_signal).c_str());
      ::kill(sim_pid, SIGTERM);   // it writes its summary on the way out
      for (int i = 0; i < 200 && !group.poll(sim_pid, sim_rc); ++i) sleep_ms(kPollMs);
      break;
    }
    sleep_ms(kPollMs);
  }
  if (!fw_died) {
    ::kill(fw_pid, SIGTERM);
    for (int i = 0; i < 200 && !group.poll(fw_pid, fw_rc); ++i) sleep_ms(kPollMs);
  }
  group.terminate_all();
  keep.reset();

  // 4. One summary: the simulator's, plus what the firmware said, and one verdict.
  const std::string sim_text = slurp(sim_log);
  nlohmann::json j = nlohmann::json::parse(slurp(o.json), nullptr, false);
  const bool have_summary = j.is_object();
  if (!have_summary) {
    j = nlohmann::json::object();
    j["ok"] = false;
  }
  const std::string fw_text = slurp(fw_log);
  nlohmann::json fwj = {{"exit_status", fw_rc}, {"died_early", fw_died}, {"log", fw_log}, {"log_tail", tail_lines(fw_text, 8)}};
  add_fw_summary(fw_summary, fwj);   // absent when canopy-fw died before writing it
  if (!autonomy.model.empty()) {
    fwj["model"] = autonomy.model;
    fwj["network_log"] = net_log;
  }
  j["firmware"] = fwj;
  j["launcher"] = {{"script", o.script}, {"bus", bus}, {"sim_exit_status", sim_rc}, {"sim_log", sim_log}};
  int rc = 0;
  std::string verdict;
  if (stop_signal != 0) {
    rc = kExitSignalBase + stop_signal;
    verdict = "interrupted by " + signal_name(stop_signal) + ": mission not completed";
  } else if (fw_died) {
    const std::string why = last_error_line(fw_text);
    rc = kExitRunError;
    verdict = killed(fw_rc) ? "canopy-fw " + describe_exit(fw_rc) + " (status " + std::to_string(fw_rc) + ")"
                            : "canopy-fw exited early (status " + std::to_string(fw_rc) + ")";
    verdict += (why.empty() ? "" : ": " + why) + " (log " + fw_log + ")";
  } else if (sim_rc != 0) {
    rc = sim_rc == kExitBadInput ? kExitBadInput : kExitRunError;
    // The simulator's own words: its summary's error, else the last error line of its log.
    const std::string why = have_summary ? j.value("error", std::string()) : last_error_line(sim_text);
    verdict = "canopy-sim " + describe_exit(sim_rc) + (have_summary ? "" : " without a summary") +
              (why.empty() ? "" : ": " + why) + " (log " + sim_log + ")";
  } else if (!have_summary) {
    rc = kExitRunError;
    verdict = "canopy-sim exited with status 0 but wrote no summary (log " + sim_log + ")";
  } else if (!j.value("ok", false)) {
    rc = kExitRunError;
    verdict = j.value("error", std::string("canopy-sim reported a failed run"));
  } else if (!j.contains("mission") || !j["mission"].value("ok", false)) {
    rc = kExitMissionFailed;
    verdict = "mission failed: " + (j.contains("mission") ? j["mission"].value("reason", std::string("no reason given"))
                                                            : std::string("canopy-sim wrote no mission verdict"));
  }
  if (rc != 0) {
    j["ok"] = false;
    j["error"] = verdict;
  }
  j["exit_status"] = rc;
  {
    std::ofstream out(o.json);
    out << j.dump(2) << "\n";
    if (!out) {
      std::fprintf(stderr, "canopy: error: cannot write the summary %s\n", o.json.c_str());
      if (rc == 0) rc = kExitRunError;
    }
  }
  if (!o.quiet || rc != 0) {
    std::fprintf(stderr, "canopy: %s: %s (summary %s, exit %d)\n", o.script.c_str(), rc == 0 ? "mission flown" : verdict.c_str(),
                 o.json.c_str(), rc);
  }
  return rc;
}

}  // namespace canopy::sitl::launcher

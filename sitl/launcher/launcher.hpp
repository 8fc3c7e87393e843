// sitl/launcher: the `canopy` command. `canopy run` flies a mission script headless (bus +
// canopy-sim + canopy-fw, JSON summary + CSV); `canopy fly` does the same with the ncurses
// TUI as the pilot. Owns its child processes: they run in one process group that is sent
// SIGTERM, then SIGKILL, on every exit path, so quitting leaves nothing behind. Also owns the
// binary and model lookup that canopy-evaluate shares (library canopy::sitl_launcher_lookup).
// Host-only (POSIX).
#pragma once

#include <sys/types.h>

#include <string>
#include <vector>

#include <nlohmann/json_fwd.hpp>

namespace canopy::sitl::launcher {

// ---- Lookup (lookup.cpp, library canopy::sitl_launcher_lookup: no processes, no curses) ------
// A regular file / a regular file this process may execute.
bool is_file(const std::string& path);
bool is_executable(const std::string& path);
// The running executable's directory (/proc/self/exe), "." when unknown.
std::string self_dir();
// `rel` (a repo-relative folder) under <self_dir()>/../share/canopy (an installed tree), under
// self_dir() and the four directories above it (bin/ -> build/<preset>/ -> build/ -> repo), then
// under the source tree it was built from.
std::vector<std::string> tree_dirs(const std::string& rel);
// Model folders in search order: $CANOPY_MODEL_DIR (when set), then tree_dirs("nn/models").
std::vector<std::string> model_dirs();
// The first model_dirs() entry holding the regular file `file`, as that path; empty when none.
std::string find_model(const std::string& file);
// The variable that overrides a binary's lookup: canopy-fw -> CANOPY_FW,
// mtrl-constant-model -> CANOPY_MTRL_CONSTANT_MODEL.
std::string binary_env_var(const std::string& name);
struct BinaryLookup {
  std::string path;    // the executable found; empty when none
  std::string env;     // binary_env_var(name)
  std::string error;   // set (path empty) when $env names something that is not an executable
};
// $env when set (and then only it), else the first executable of self_dir()/name,
// self_dir()/../SUB/name for each SUB of build_dirs in order, self_dir()/../bin/name. The caller
// words the not-found error (it knows what it is called and how to build the binary).
BinaryLookup lookup_binary(const std::string& name, const std::vector<std::string>& build_dirs);

// Finds a sibling binary of canopy: lookup_binary() with boards/sitl, sitl/sim, sitl/collect,
// sitl/evaluate. Empty string with `error` set if absent.
std::string find_binary(const std::string& name, std::string& error);

// The children of one launcher run, in one process group.
class ProcessGroup {
 public:
  ProcessGroup() = default;
  ~ProcessGroup();   // terminate_all()
  ProcessGroup(const ProcessGroup&) = delete;
  ProcessGroup& operator=(const ProcessGroup&) = delete;
  // Starts argv[0] with argv; stdout/stderr go to log_path when given (appended), else are
  // inherited (or /dev/null when quiet). Returns the pid or -1 with `error`.
  pid_t spawn(const std::vector<std::string>& argv, const std::string& log_path, std::string& error);
  // Waits for one child; returns its exit status (128+signal when killed), -1 if it is not ours.
  int wait(pid_t pid);
  // Non-blocking: true and sets status if pid has exited.
  bool poll(pid_t pid, int& status);
  // SIGTERM to the group, up to grace_ms for everyone to exit, then SIGKILL; reaps all.
  void terminate_all(int grace_ms = 2000);
  pid_t group() const { return pgid_; }

 private:
  pid_t pgid_ = 0;
  std::vector<pid_t> alive_;
};

// Autonomous flight setup shared by `run` and `fly`: any of these turns it on. canopy-sim then
// gets --env KIND [--env-seed S] --camera WxH@20 --camera-name NAME (WxH: the model preset's
// input; rate --camera-rate, default 20; NAME: the bus name without "local:") and canopy-fw --camera NAME --model FILE
// --network-log FILE.
struct AutonomyOptions {
  bool autonomous = false;      // --autonomous
  std::string env;              // --env forest|hill-forest|understorey|mountain|plain (default forest)
  std::string env_seed;         // --env-seed S
  std::string model;            // --model FILE (default: find_default_model())
  int camera_rate_hz = 0;       // --camera-rate HZ (0: kCameraRateHz)
  bool enabled() const { return autonomous || !env.empty() || !model.empty() || !env_seed.empty(); }
};

struct AutonomySetup {
  std::vector<std::string> sim_args;
  std::vector<std::string> fw_args;
  std::string model;            // resolved path
  std::string camera_slot;      // the camera slot name canopy-sim creates (removed at the end)
  std::string summary;          // one line for the user
};
inline constexpr int kCameraRateHz = 20;
inline constexpr int kMaxCameraRateHz = 1000;

// nn/models/f405_forest_int8.mtrl if present, else f405_synthetic_int8.mtrl: looked up under
// $CANOPY_MODEL_DIR, then nn/models in the directories above the canopy binary, then the source
// tree it was built from. Empty with `error` when neither exists.
std::string find_default_model(std::string& error);
// False with `error` (a bad env, a missing / unreadable / non-model file).
bool resolve_autonomy(const AutonomyOptions& a, const std::string& bus, const std::string& network_log,
                      AutonomySetup& out, std::string& error);
// `canopy collect|evaluate ARGS`: exec the tool binary with ARGS; says clearly if it is not built.
int exec_tool(const std::string& name, const std::string& what, const std::vector<std::string>& args);

// The ground-station port canopy-fw opens: --mavlink off, udp:SPEC (the user's), or by default
// bind 127.0.0.1:14580, send to 127.0.0.1:14550 (QGroundControl's port). The default is taken by
// one launcher at a time (a lock file in $TMPDIR, held while this object lives); when it is taken
// the run goes on without MAVLink and describe() says why.
inline constexpr int kDefaultBindPort = 14580;
inline constexpr int kDefaultGcsPort = 14550;
class GcsPort {
 public:
  GcsPort() = default;
  ~GcsPort();
  GcsPort(const GcsPort&) = delete;
  GcsPort& operator=(const GcsPort&) = delete;
  // `flag`: the --mavlink value ("" when not given). False with `error` for a malformed one.
  bool resolve(const std::string& flag, std::string& error);
  const std::vector<std::string>& fw_args() const { return fw_args_; }
  const std::string& describe() const { return describe_; }

 private:
  int lock_fd_ = -1;
  std::vector<std::string> fw_args_;
  std::string describe_;
};

struct RunOptions {
  std::string script;
  std::string json;
  std::string csv;
  std::string bus;              // empty: local:canopy-<pid>
  std::string speed = "max";
  std::string seed = "1";
  std::string airframe;
  std::string candump;
  std::vector<std::string> sim_args;   // after `--`: passed to canopy-sim verbatim
  bool quiet = false;
  AutonomyOptions autonomy;
  std::vector<std::string> fw_args;    // --fw-arg ARG (repeatable): passed to canopy-fw
  std::string mavlink;                 // --mavlink off|udp:... ("": the default port)
  std::string ulog;                    // --ulog FILE: canopy-fw's flight log (empty: none)
  std::string board;                   // --board linux-aarch64|matekf405 (empty: canopy-fw, the SITL board)
};

// --board linux-aarch64: the firmware is the aarch64 image canopy-linux ($CANOPY_LINUX, else
// build/linux-aarch64/boards/linux-aarch64/canopy-linux in the trees above canopy) run under
// qemu-aarch64-static (from $PATH) with the cross sysroot /usr/aarch64-linux-gnu, on the same
// local bus and camera slot. `fw_args` are canopy-fw's autonomy flags, translated (--camera NAME
// -> --camera slot:NAME; its --network-log CSV has canopy-linux's columns). Returns false with `error` naming
// what is missing and how to get it (the caller exits 2); argv is the command line to spawn.
// --board matekf405: the F405 image ($CANOPY_F405_IMAGE, else
// build/matekf405/boards/matekf405/canopy_matekf405.elf in the trees above canopy) in
// qemu-system-arm (from $PATH) behind canopy-hil (sitl/hil_bridge), which writes the board's
// summary to `summary_file`; no canopy-fw flags (and so no autonomy) are accepted yet.
bool board_firmware_argv(const std::string& board, const std::string& bus, const std::string& params_file,
                         const std::vector<std::string>& fw_args, std::vector<std::string>& argv,
                         std::string& error, const std::string& summary_file = "");

struct FlyOptions {
  std::string bus;
  std::string speed = "realtime";
  std::string seed = "1";
  std::string airframe;
  std::vector<std::string> sim_args;
  AutonomyOptions autonomy;
  std::vector<std::string> fw_args;
  std::string mavlink;
  bool ulog = true;                    // --no-ulog: no flight log
  std::string board;                   // --board linux-aarch64|matekf405, as canopy run's (no ULog; CLI pane: matekf405 only)
};

// canopy fly's default flight log: logs/YYYY-MM-DD_HH-MM-SS.ulg (local time) under the current
// directory; creates logs/. Empty with `error` when logs/ cannot be created.
std::string default_ulog_path(std::string& error);

// `canopy sitl`: canopy-sim (no mission, no pilot) and canopy-fw with its CLI on a Unix socket
// and the ground-station port open, until SIGINT/SIGTERM; prints the endpoints. 0 when stopped
// by a signal, 1 when a child exits by itself, 2 for bad flags or missing binaries.
inline constexpr int kSitlMaxSeconds = 86400;   // canopy-sim's longest --duration
struct SitlOptions {
  std::string bus;
  std::string speed = "realtime";
  std::string seed = "1";
  std::string airframe;
  std::string mavlink;
  std::vector<std::string> sim_args;
  std::vector<std::string> fw_args;
};
int sitl_command(const SitlOptions& o);

// The last line of a child's log that reports an error ("error:" in it), without its newline;
// empty when there is none. What the launcher quotes when canopy-fw or canopy-sim stops early.
std::string last_error_line(const std::string& log_text);

// `canopy run` exit status (docs/reliability.md): 0 every mission step completed with no
// collision and no failsafe the faults did not ask for; 1 a run error (a child failed, died or
// was killed, a summary could not be written); 2 bad flags or input files; 3 the mission failed
// (the summary's mission.reason says why); 128 + N stopped by signal N (130 SIGINT, 143 SIGTERM).
inline constexpr int kExitRunError = 1;
inline constexpr int kExitBadInput = 2;
inline constexpr int kExitMissionFailed = 3;
inline constexpr int kExitSignalBase = 128;

// How a child ended, from ProcessGroup's status (exit code, or 128 + signal when killed):
// "exited with status 1" / "was killed by SIGKILL".
std::string describe_exit(int status);

// What one run leaves in /dev/shm: the local bus (local:NAME; nothing for a kernel bus) and the
// camera slot. The destructor removes both names, on every return path of the run.
class ShmCleanup {
 public:
  explicit ShmCleanup(const std::string& bus);
  ~ShmCleanup();
  ShmCleanup(const ShmCleanup&) = delete;
  ShmCleanup& operator=(const ShmCleanup&) = delete;
  void add_camera_slot(const std::string& name) { camera_slot_ = name; }

 private:
  std::string local_bus_;
  std::string camera_slot_;
};

// canopy-fw's --summary JSON file into `firmware` (steps, rx_rejected, shutdown, tasks,
// deadline, network, camera, ulog, rate_loop). False when the file is missing or not JSON.
bool add_fw_summary(const std::string& summary_path, nlohmann::json& firmware);

int run_command(const RunOptions& options);
int fly_command(const FlyOptions& options);
// network_log: canopy-fw's --network-log CSV (empty: no network); the HUD tails it.
int tui_main(const std::string& pilot_socket, const std::string& console_socket, const std::string& bus,
             ProcessGroup& group, pid_t sim, pid_t fw, const std::string& network_log = "");

}  // namespace canopy::sitl::launcher

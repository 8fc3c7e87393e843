// sitl/launcher: the `canopy` command. `canopy run` flies a mission script headless (bus +
// canopy-sim + canopy-fw, JSON summary + CSV); `canopy fly` does the same with the ncurses
// TUI as the pilot. Owns its child processes: they run in one process group that is sent
// SIGTERM, then SIGKILL, on every exit path, so quitting leaves nothing behind.
// Host-only (POSIX).
#pragma once

#include <sys/types.h>

#include <string>
#include <vector>

namespace canopy::sitl::launcher {

// Finds a sibling binary: $CANOPY_FW / $CANOPY_SIM for canopy-fw / canopy-sim, the launcher's own
// directory, then the build tree's usual places. Empty string with `error` set if absent.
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
  std::string env;              // --env forest|mountain|plain (default forest)
  std::string env_seed;         // --env-seed S
  std::string model;            // --model FILE (default: find_default_model())
  int camera_rate_hz = 0;       // --camera-rate HZ (0: kCameraRateHz)
  bool enabled() const { return autonomous || !env.empty() || !model.empty() || !env_seed.empty(); }
};

struct AutonomySetup {
  std::vector<std::string> sim_args;
  std::vector<std::string> fw_args;
  std::string model;            // resolved path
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
};

struct FlyOptions {
  std::string bus;
  std::string speed = "realtime";
  std::string seed = "1";
  std::string airframe;
  std::vector<std::string> sim_args;
  AutonomyOptions autonomy;
  std::vector<std::string> fw_args;
};

int run_command(const RunOptions& options);
int fly_command(const FlyOptions& options);
// network_log: canopy-fw's --network-log CSV (empty: no network); the HUD tails it.
int tui_main(const std::string& pilot_socket, const std::string& console_socket, const std::string& bus,
             ProcessGroup& group, pid_t sim, pid_t fw, const std::string& network_log = "");

}  // namespace canopy::sitl::launcher

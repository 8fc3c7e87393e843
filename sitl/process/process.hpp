// sitl/process: child processes of the host tools (canopy-evaluate; meant for `canopy run`/`fly`
// too): start a program with its output in a log file, poll or wait for it, stop it (SIGTERM,
// then SIGKILL after a grace), run one to completion capturing its output with a time limit,
// and read the tail of a log. A child dies with its parent (PR_SET_PDEATHSIG), reads /dev/null
// and gets the default SIGPIPE. Host-only (POSIX); blocking calls say so; not thread-safe
// (waitpid on pids this process started).
#pragma once

#include <sys/types.h>

#include <string>
#include <vector>

namespace canopy::sitl::process {

// Exit status as the shell writes it: the exit code, or 128 + the signal that killed it.
inline constexpr int kSignalBase = 128;
// What a child writes when exec fails (the shell's "command not found" is 127 too).
inline constexpr int kExecFailed = 127;

struct SpawnOptions {
  bool append = false;   // append to the log (else truncate it)
  // Process group: -1 a new group led by the child, 0 stay in ours, > 0 join that group.
  pid_t group = -1;
};

// Starts argv[0] (a path, not searched on $PATH) with argv; stdout and stderr go to `log`
// (stdout and stderr inherited when empty). Returns the pid, or -1 with `error` naming the
// log or the fork that failed; an exec failure shows as exit kExecFailed with the reason in the log.
pid_t spawn(const std::vector<std::string>& argv, const std::string& log, std::string& error,
            const SpawnOptions& how = {});
// Non-blocking: true (status set) once pid has exited; false while it runs.
bool poll(pid_t pid, int& status);
// Blocks until pid exits (retries on EINTR); its status, -1 when it is not our child.
int wait(pid_t pid);
// SIGTERM, up to grace_s for it to exit, then SIGKILL; reaps it. Blocks at most grace_s + a poll.
void stop(pid_t pid, double grace_s);

struct Captured {
  int status = -1;        // exit status; -1 when it could not start or ran past the limit
  bool timed_out = false;
  std::string out;        // stdout and stderr together
  std::string error;      // why status is -1
};
// Runs argv to completion (argv[0] looked up on $PATH when it has no '/'), stdin /dev/null,
// capturing its output; kills it after limit_s. Blocks up to limit_s.
Captured capture(const std::vector<std::string>& argv, double limit_s);
// The executable `name` on $PATH, empty when there is none.
std::string which(const std::string& name);

// A whole file ("" when it cannot be read) / its last n lines without the final newline.
std::string read_file(const std::string& path);
std::string last_lines(const std::string& path, int n);

}  // namespace canopy::sitl::process

// sitl/process: see process.hpp.
#include "sitl/process/process.hpp"

#include <fcntl.h>
#include <poll.h>
#include <signal.h>
#include <sys/prctl.h>
#include <sys/stat.h>
#include <sys/wait.h>
#include <unistd.h>

#include <cerrno>
#include <chrono>
#include <cstdio>
#include <cstdlib>
#include <cstring>
#include <fstream>
#include <sstream>
#include <thread>

namespace canopy::sitl::process {
namespace {

constexpr int kStopPollMs = 20;
constexpr std::size_t kReadChunk = 4096;

double now_s() {
  return std::chrono::duration<double>(std::chrono::steady_clock::now().time_since_epoch()).count();
}

int decode(int st) { return WIFEXITED(st) ? WEXITSTATUS(st) : kSignalBase + (WIFSIGNALED(st) ? WTERMSIG(st) : 0); }

std::vector<char*> c_args(const std::vector<std::string>& argv) {
  std::vector<char*> args;
  for (const std::string& a : argv) args.push_back(const_cast<char*>(a.c_str()));
  args.push_back(nullptr);
  return args;
}

// In the child, before exec: die with the parent (and not start at all if it already died),
// read /dev/null, default SIGPIPE.
void child_setup(pid_t parent) {
  ::prctl(PR_SET_PDEATHSIG, SIGTERM);
  if (::getppid() != parent) ::_exit(kExecFailed);
  signal(SIGPIPE, SIG_DFL);
  const int devnull = ::open("/dev/null", O_RDONLY);
  if (devnull >= 0) ::dup2(devnull, STDIN_FILENO);
}

}  // namespace

pid_t spawn(const std::vector<std::string>& argv, const std::string& log, std::string& error, const SpawnOptions& how) {
  if (argv.empty()) {
    error = "spawn: no program";
    return -1;
  }
  std::vector<char*> args = c_args(argv);
  int fd = -1;
  if (!log.empty()) {
    fd = ::open(log.c_str(), O_WRONLY | O_CREAT | O_CLOEXEC | (how.append ? O_APPEND : O_TRUNC), 0644);
    if (fd < 0) {
      error = "cannot write " + log + ": " + std::strerror(errno);
      return -1;
    }
  }
  const pid_t parent = ::getpid();
  const pid_t pid = ::fork();
  if (pid < 0) {
    error = std::string("fork: ") + std::strerror(errno);
    if (fd >= 0) ::close(fd);
    return -1;
  }
  if (pid == 0) {
    if (how.group >= 0 && how.group != 0) ::setpgid(0, how.group);
    if (how.group < 0) ::setpgid(0, 0);
    child_setup(parent);
    if (fd >= 0) {
      ::dup2(fd, STDOUT_FILENO);
      ::dup2(fd, STDERR_FILENO);
    }
    ::execv(args[0], args.data());
    std::fprintf(stderr, "cannot start %s: %s\n", args[0], std::strerror(errno));
    ::_exit(kExecFailed);
  }
  // Both sides set the group, so it exists before either goes on.
  if (how.group < 0) ::setpgid(pid, pid);
  if (how.group > 0) ::setpgid(pid, how.group);
  if (fd >= 0) ::close(fd);
  return pid;
}

bool poll(pid_t pid, int& status) {
  int st = 0;
  if (::waitpid(pid, &st, WNOHANG) != pid) return false;
  status = decode(st);
  return true;
}

int wait(pid_t pid) {
  int st = 0;
  for (;;) {
    const pid_t r = ::waitpid(pid, &st, 0);
    if (r == pid) return decode(st);
    if (r < 0 && errno == EINTR) continue;
    return -1;
  }
}

void stop(pid_t pid, double grace_s) {
  int rc = 0;
  if (pid <= 0 || poll(pid, rc)) return;
  ::kill(pid, SIGTERM);
  const double until = now_s() + grace_s;
  while (now_s() < until) {
    if (poll(pid, rc)) return;
    std::this_thread::sleep_for(std::chrono::milliseconds(kStopPollMs));
  }
  ::kill(pid, SIGKILL);
  wait(pid);
}

Captured capture(const std::vector<std::string>& argv, double limit_s) {
  Captured c;
  if (argv.empty()) {
    c.error = "capture: no program";
    return c;
  }
  int fds[2];
  if (::pipe2(fds, O_CLOEXEC) != 0) {
    c.error = std::string("pipe: ") + std::strerror(errno);
    return c;
  }
  std::vector<char*> args = c_args(argv);
  const pid_t parent = ::getpid();
  const pid_t pid = ::fork();
  if (pid < 0) {
    c.error = std::string("fork: ") + std::strerror(errno);
    ::close(fds[0]);
    ::close(fds[1]);
    return c;
  }
  if (pid == 0) {
    ::setpgid(0, 0);
    child_setup(parent);
    ::dup2(fds[1], STDOUT_FILENO);
    ::dup2(fds[1], STDERR_FILENO);
    ::execvp(args[0], args.data());
    std::fprintf(stderr, "cannot start %s: %s\n", args[0], std::strerror(errno));
    ::_exit(kExecFailed);
  }
  ::setpgid(pid, pid);
  ::close(fds[1]);
  const double until = now_s() + limit_s;
  char buf[kReadChunk];
  for (;;) {
    const double left = until - now_s();
    if (left <= 0) {
      c.timed_out = true;
      break;
    }
    pollfd p{fds[0], POLLIN, 0};
    const int n = ::poll(&p, 1, static_cast<int>(left * 1000.0) + 1);
    if (n < 0 && errno == EINTR) continue;
    if (n <= 0) continue;
    const ssize_t got = ::read(fds[0], buf, sizeof buf);
    if (got < 0 && errno == EINTR) continue;
    if (got <= 0) break;   // EOF: every writer closed
    c.out.append(buf, static_cast<std::size_t>(got));
  }
  ::close(fds[0]);
  if (c.timed_out) {
    ::kill(-pid, SIGKILL);
    wait(pid);
    c.error = argv[0] + " did not finish within " + std::to_string(static_cast<int>(limit_s)) + " s";
    return c;
  }
  c.status = wait(pid);
  return c;
}

std::string which(const std::string& name) {
  if (name.find('/') != std::string::npos) return ::access(name.c_str(), X_OK) == 0 ? name : std::string();
  const char* path = std::getenv("PATH");
  std::stringstream ss(path != nullptr ? path : "");
  std::string dir;
  while (std::getline(ss, dir, ':')) {
    if (dir.empty()) continue;
    const std::string p = dir + "/" + name;
    struct stat st{};
    if (::stat(p.c_str(), &st) == 0 && S_ISREG(st.st_mode) && ::access(p.c_str(), X_OK) == 0) return p;
  }
  return {};
}

std::string read_file(const std::string& path) {
  std::ifstream f(path, std::ios::binary);
  std::stringstream ss;
  ss << f.rdbuf();
  return ss.str();
}

std::string last_lines(const std::string& path, int n) {
  std::string t = read_file(path);
  while (!t.empty() && t.back() == '\n') t.pop_back();
  std::size_t pos = t.size();
  for (int i = 0; i < n; ++i) {
    pos = pos == 0 ? std::string::npos : t.rfind('\n', pos - 1);
    if (pos == std::string::npos) return t;
  }
  return t.substr(pos + 1);
}

}  // namespace canopy::sitl::process

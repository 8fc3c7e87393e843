// The launcher's MAVLink side: the default ground-station port of `run`, `fly` and `sitl`, and
// `canopy sitl` (a headless vehicle for ground stations). See launcher.hpp.
#include <arpa/inet.h>
#include <fcntl.h>
#include <netinet/in.h>
#include <signal.h>
#include <sys/file.h>
#include <sys/socket.h>
#include <sys/stat.h>
#include <unistd.h>

#include <cerrno>
#include <cstdio>
#include <cstdlib>
#include <cstring>
#include <ctime>
#include <string>
#include <vector>

#include "drivers/socketcan/socketcan.hpp"
#include "sitl/launcher/launcher.hpp"

namespace canopy::sitl::launcher {
namespace {

volatile sig_atomic_t g_sitl_stop = 0;
void on_sitl_signal(int) { g_sitl_stop = 1; }

std::string tmp_dir() {
  const char* t = std::getenv("TMPDIR");
  return t != nullptr && *t != '\0' ? t : "/tmp";
}

// True when nothing has 127.0.0.1:port bound (a bind succeeds).
bool udp_port_free(int port) {
  const int fd = ::socket(AF_INET, SOCK_DGRAM | SOCK_CLOEXEC, 0);
  if (fd < 0) return false;
  sockaddr_in a{};
  a.sin_family = AF_INET;
  a.sin_port = htons(static_cast<uint16_t>(port));
  a.sin_addr.s_addr = htonl(INADDR_LOOPBACK);
  const bool ok = ::bind(fd, reinterpret_cast<const sockaddr*>(&a), sizeof a) == 0;
  ::close(fd);
  return ok;
}

}  // namespace

GcsPort::~GcsPort() {
  if (lock_fd_ >= 0) ::close(lock_fd_);
}

bool GcsPort::resolve(const std::string& flag, std::string& error) {
  fw_args_.clear();
  if (flag == "off") {
    describe_ = "mavlink off";
    return true;
  }
  if (!flag.empty()) {   // the user's spec: canopy-fw checks it and refuses a busy port
    if (flag.rfind("udp:", 0) != 0) {
      error = "--mavlink '" + flag + "': expected off or udp:BIND_PORT[:REMOTE_HOST:REMOTE_PORT]";
      return false;
    }
    fw_args_ = {"--mavlink", flag};
    describe_ = "mavlink " + flag;
    return true;
  }
  // The default port: one launcher at a time holds it (a lock beside the port number, so two
  // launchers starting together cannot both pass the check), and it must be free of others.
  const std::string lock = tmp_dir() + "/canopy-mavlink-" + std::to_string(kDefaultBindPort) + ".lock";
  lock_fd_ = ::open(lock.c_str(), O_RDWR | O_CREAT | O_CLOEXEC, 0600);
  if (lock_fd_ < 0 || ::flock(lock_fd_, LOCK_EX | LOCK_NB) != 0 || !udp_port_free(kDefaultBindPort)) {
    if (lock_fd_ >= 0) ::close(lock_fd_);
    lock_fd_ = -1;
    describe_ = "mavlink off: 127.0.0.1:" + std::to_string(kDefaultBindPort) +
                " is taken by another vehicle (--mavlink udp:PORT for another port)";
    return true;
  }
  const std::string spec = "udp:" + std::to_string(kDefaultBindPort) + ":127.0.0.1:" + std::to_string(kDefaultGcsPort);
  fw_args_ = {"--mavlink", spec};
  describe_ = "mavlink udp 127.0.0.1:" + std::to_string(kDefaultBindPort) + " -> ground station 127.0.0.1:" +
              std::to_string(kDefaultGcsPort);
  return true;
}

int sitl_command(const SitlOptions& o) {
  std::string err;
  const std::string sim = find_binary("canopy-sim", err);
  const std::string fw = sim.empty() ? std::string() : find_binary("canopy-fw", err);
  if (sim.empty() || fw.empty()) {
    std::fprintf(stderr, "canopy: error: %s\n", err.c_str());
    return 2;
  }
  GcsPort gcs;
  if (!gcs.resolve(o.mavlink, err)) {
    std::fprintf(stderr, "canopy: error: %s\n", err.c_str());
    return 2;
  }
  const std::string dir = tmp_dir() + "/canopy-sitl-" + std::to_string(::getpid());
  ::mkdir(dir.c_str(), 0700);
  const std::string console = dir + "/fw-cli.sock";
  const bool own_bus = o.bus.empty();
  const std::string local_name = "canopy-sitl-" + std::to_string(::getpid());
  const std::string bus = own_bus ? "local:" + local_name : o.bus;
  socketcan::BusHandle keep;
  {
    auto b = socketcan::open_bus(bus);
    if (!b) {
      std::fprintf(stderr, "canopy: error: %s\n", b.error().what());
      return 2;
    }
    keep = *b;
  }
  struct sigaction sa{};
  sa.sa_handler = on_sitl_signal;
  sigemptyset(&sa.sa_mask);
  sigaction(SIGINT, &sa, nullptr);
  sigaction(SIGTERM, &sa, nullptr);
  sigaction(SIGHUP, &sa, nullptr);
  signal(SIGPIPE, SIG_IGN);

  int rc = 0;
  {
    ProcessGroup group;
    std::vector<std::string> fargs = {fw, "--bus", bus, "--console", "unix:" + console};
    fargs.insert(fargs.end(), gcs.fw_args().begin(), gcs.fw_args().end());
    fargs.insert(fargs.end(), o.fw_args.begin(), o.fw_args.end());
    const pid_t fw_pid = group.spawn(fargs, dir + "/canopy-fw.log", err);
    // No mission and no pilot: the simulator steps until it is stopped (its longest run).
    std::vector<std::string> sargs = {sim, "--bus", bus, "--speed", o.speed, "--seed", o.seed, "--duration",
                                      std::to_string(kSitlMaxSeconds), "--quiet"};
    if (!o.airframe.empty()) sargs.insert(sargs.end(), {"--airframe", o.airframe});
    sargs.insert(sargs.end(), o.sim_args.begin(), o.sim_args.end());
    const pid_t sim_pid = fw_pid < 0 ? -1 : group.spawn(sargs, dir + "/canopy-sim.log", err);
    if (fw_pid < 0 || sim_pid < 0) {
      std::fprintf(stderr, "canopy: error: %s\n", err.c_str());
      rc = 1;
    } else {
      std::printf("canopy sitl: %s\n", gcs.describe().c_str());
      std::printf("canopy sitl: CLI: socat - UNIX-CONNECT:%s   (logs in %s)\n", console.c_str(), dir.c_str());
      std::printf("canopy sitl: bus %s; Ctrl-C stops\n", bus.c_str());
      std::fflush(stdout);
      constexpr int kPollMs = 50;
      int st = 0;
      while (g_sitl_stop == 0) {
        if (group.poll(fw_pid, st)) {
          std::fprintf(stderr, "canopy: canopy-fw exited (status %d); see %s/canopy-fw.log\n", st, dir.c_str());
          rc = 1;
          break;
        }
        if (group.poll(sim_pid, st)) {
          std::fprintf(stderr, "canopy: canopy-sim exited (status %d); see %s/canopy-sim.log\n", st, dir.c_str());
          rc = 1;
          break;
        }
        timespec ts{0, kPollMs * 1'000'000L};
        nanosleep(&ts, nullptr);
      }
      if (g_sitl_stop != 0) std::fprintf(stderr, "canopy: stopping canopy-sim and canopy-fw\n");
    }
    group.terminate_all();
  }
  keep.reset();
  if (own_bus) socketcan::unlink_local_bus(local_name);
  return rc;
}

}  // namespace canopy::sitl::launcher

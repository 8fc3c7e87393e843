// canopy-hil: see hil_bridge.hpp.
#include <fcntl.h>
#include <poll.h>
#include <signal.h>
#include <sys/prctl.h>
#include <sys/wait.h>
#include <unistd.h>

#include <array>
#include <chrono>
#include <cstdio>
#include <cstdlib>
#include <cstring>
#include <fstream>
#include <string>
#include <vector>

#include <nlohmann/json.hpp>

#include <sys/socket.h>
#include <sys/stat.h>
#include <sys/un.h>

#include "drivers/dronecan_node/dronecan_node.hpp"
#include "drivers/frame_link/frame_link.hpp"
#include "drivers/hil/hil.hpp"
#include "drivers/socketcan/socketcan.hpp"
#include "boards/sitl/sitl.hpp"
#include "sitl/camera_link/camera_link.hpp"
#include "sitl/hil_bridge/hil_bridge.hpp"

namespace {
using namespace canopy;
using namespace canopy::sitl::hil_bridge;

constexpr int kBusWaitUs = 100'000;
constexpr double kSimulatorSilentS = 1.0;     // after the first step: the simulator ended
constexpr double kAnnouncePeriodS = 0.5;      // NodeStatus until the simulator starts stepping
constexpr std::size_t kMaxBannerChars = 1 << 16;
constexpr char kBanner[] = "Canopy flight stack";
constexpr char kHilModeLine[] = "HIL mode:";
constexpr std::size_t kMaxSetChars = 80;   // the board's setup line holds 95

volatile sig_atomic_t g_stop = 0;
void on_signal(int) { g_stop = 1; }

const char* kUsage =
    "usage: canopy-hil --bus local:NAME|vcan0 --qemu PATH --image ELF [--summary FILE] [--icount N]\n"
    "                  [--camera NAME --network-log FILE.csv [--frames-dir DIR]] [--set NAME=VALUE]...\n"
    "                  [--console unix:PATH]\n"
    "  runs the MatekF405 image in qemu-system-arm -M netduinoplus2 in HIL mode as the firmware\n"
    "  on the bus (docs/boards.md); --icount N: QEMU's -icount shift=N,sleep=off; --camera: the\n"
    "  simulator's camera slot NAME, sent to the board as camera-link frames by semihosting\n"
    "  (needs --icount); the board's network outputs go to the CSV, its frames to DIR/<us>.ppm;\n"
    "  --console: the board's CLI on a Unix stream socket (one client), over HIL Cli/Text frames\n";

double wall_s() {
  return std::chrono::duration<double>(std::chrono::steady_clock::now().time_since_epoch()).count();
}

class Qemu {
 public:
  ~Qemu() { stop(); }
  bool start(const std::vector<std::string>& argv) {
    int in[2], out[2];
    if (::pipe2(in, O_CLOEXEC) != 0 || ::pipe2(out, O_CLOEXEC) != 0) return false;
    const pid_t parent = ::getpid();
    pid_ = ::fork();
    if (pid_ == 0) {
      // Its own process group, so the launcher's SIGTERM to its group reaches only canopy-hil,
      // which still asks the board for its summary; and it dies with canopy-hil, however that ends.
      ::setpgid(0, 0);
      ::prctl(PR_SET_PDEATHSIG, SIGKILL);
      if (::getppid() != parent) ::_exit(127);
      ::dup2(in[0], 0);
      ::dup2(out[1], 1);
      std::vector<char*> args;
      for (const std::string& a : argv) args.push_back(const_cast<char*>(a.c_str()));
      args.push_back(nullptr);
      ::execv(args[0], args.data());
      std::fprintf(stderr, "canopy-hil: error: cannot run %s: %s\n", args[0], std::strerror(errno));
      ::_exit(127);
    }
    ::close(in[0]);
    ::close(out[1]);
    to_ = in[1];
    from_ = out[0];
    return pid_ > 0;
  }
  void stop() {
    if (pid_ > 0) {
      ::kill(pid_, SIGKILL);
      ::waitpid(pid_, nullptr, 0);
      pid_ = -1;
    }
    if (to_ >= 0) ::close(to_);
    if (from_ >= 0) ::close(from_);
    to_ = from_ = -1;
  }
  bool send(const uint8_t* p, std::size_t n) {
    while (n > 0) {
      const ssize_t w = ::write(to_, p, n);
      if (w < 0 && errno == EINTR) continue;
      if (w <= 0) return false;
      p += w;
      n -= static_cast<std::size_t>(w);
    }
    return true;
  }
  // One byte within timeout_ms (false: timeout, or QEMU closed its output).
  bool get(uint8_t& b, int timeout_ms) {
    if (have_ < fill_) {
      b = buf_[have_++];
      return true;
    }
    pollfd pfd{from_, POLLIN, 0};
    const int r = ::poll(&pfd, 1, timeout_ms);
    if (r <= 0) return false;
    const ssize_t n = ::read(from_, buf_.data(), buf_.size());
    if (n <= 0) return false;
    fill_ = static_cast<std::size_t>(n);
    have_ = 1;
    b = buf_[0];
    return true;
  }
  // Text until `marker` (echoed to stderr line by line); false after timeout_ms.
  bool wait_for(const char* marker, int timeout_ms, std::string& seen) {
    const double end = wall_s() + timeout_ms * 1e-3;
    while (wall_s() < end && seen.size() < kMaxBannerChars) {
      uint8_t b = 0;
      if (!get(b, 100)) continue;
      seen.push_back(static_cast<char>(b));
      if (seen.find(marker) != std::string::npos) return true;
    }
    return false;
  }
  // The step's Motors frame; a Network frame before it goes to `net` (net_new set), Text frames
  // (the board's CLI output) are appended to `text`.
  bool read_motors(hil::Motors& m, int timeout_ms, hil::NetworkOutput& net, bool& net_new, std::string& text) {
    std::array<uint8_t, hil::kTextMaxBytes> f{};
    static_assert(hil::kTextMaxBytes >= hil::kNetworkBytes && hil::kNetworkBytes >= hil::kMotorsBytes);
    std::size_t n = 0, want = 0;
    for (int guard = 0; guard < 4096; ++guard) {   // bytes before a sync are skipped
      uint8_t b = 0;
      if (!get(b, timeout_ms)) return false;
      if (n == 0 && b != hil::kSync) continue;
      f[n++] = b;
      if (n == 2) {
        want = b == hil::kMotorsTag ? hil::kMotorsBytes : b == hil::kNetworkTag ? hil::kNetworkBytes
             : b == hil::kTextTag ? 3 : 0;
        if (want == 0) n = 0;
        continue;
      }
      if (n == 3 && f[1] == hil::kTextTag) {
        want = hil::text_frame_bytes(b);
        if (want == 0) n = 0;   // a length out of range: resynchronise
        continue;
      }
      if (n < 2 || n < want) continue;
      n = 0;
      if (f[1] == hil::kTextTag) {
        std::string_view t;
        if (hil::decode_text(std::span<const uint8_t>(f.data(), want), t)) text.append(t);
        continue;
      }
      if (want == hil::kNetworkBytes) {
        if (hil::decode(std::span<const uint8_t, hil::kNetworkBytes>(f.data(), hil::kNetworkBytes), net)) net_new = true;
        continue;
      }
      return hil::decode(std::span<const uint8_t, hil::kMotorsBytes>(f.data(), hil::kMotorsBytes), m);
    }
    return false;
  }
  bool exited() {
    int st = 0;
    return pid_ > 0 && ::waitpid(pid_, &st, WNOHANG) == pid_ ? (pid_ = -1, true) : false;
  }

 private:
  pid_t pid_ = -1;
  int to_ = -1, from_ = -1;
  std::array<uint8_t, 4096> buf_{};
  std::size_t have_ = 0, fill_ = 0;
};

// The board's CLI for one client on a Unix stream socket (the TUI's pane, a test): each line
// the client sends goes to the board as a Cli frame; the board's Text frames come back here.
// Non-blocking; a client that leaves is replaced by the next one.
class CliSocket {
 public:
  ~CliSocket() {
    drop();
    if (listen_ >= 0) {
      ::close(listen_);
      ::unlink(path_.c_str());
    }
  }
  bool open(const std::string& path, std::string& error) {
    sockaddr_un a{};
    if (path.empty() || path.size() >= sizeof a.sun_path) {
      error = "--console unix:" + path + ": path empty or longer than " + std::to_string(sizeof a.sun_path - 1);
      return false;
    }
    a.sun_family = AF_UNIX;
    std::memcpy(a.sun_path, path.c_str(), path.size() + 1);
    struct stat st{};
    if (::stat(path.c_str(), &st) == 0 && S_ISSOCK(st.st_mode)) ::unlink(path.c_str());
    listen_ = ::socket(AF_UNIX, SOCK_STREAM | SOCK_NONBLOCK | SOCK_CLOEXEC, 0);
    if (listen_ < 0 || ::bind(listen_, reinterpret_cast<sockaddr*>(&a), sizeof a) != 0 || ::listen(listen_, 1) != 0) {
      error = "--console unix:" + path + ": " + std::strerror(errno);
      if (listen_ >= 0) ::close(listen_);
      listen_ = -1;
      return false;
    }
    path_ = path;
    return true;
  }
  bool is_open() const { return listen_ >= 0; }
  // The next complete line the client sent (without its end of line); false when none.
  bool next_line(std::string& line) {
    if (client_ < 0) accept_client();
    if (client_ < 0) return false;
    char buf[512];
    const ssize_t n = ::recv(client_, buf, sizeof buf, MSG_DONTWAIT);
    if (n == 0 || (n < 0 && errno != EAGAIN && errno != EWOULDBLOCK && errno != EINTR)) {
      drop();
      return false;
    }
    if (n > 0) pending_.append(buf, static_cast<std::size_t>(n));
    const std::size_t eol = pending_.find_first_of("\r\n");
    if (eol == std::string::npos) {
      if (pending_.size() > kMaxPendingChars) {   // no end of line in sight: refuse, start over
        write("error: CLI line longer than " + std::to_string(hil::kCliMaxChars) + " characters, dropped\r\n# ");
        pending_.clear();
      }
      return false;
    }
    line = pending_.substr(0, eol);
    std::size_t next = eol + 1;
    if (pending_[eol] == '\r' && next < pending_.size() && pending_[next] == '\n') ++next;
    pending_.erase(0, next);
    return true;
  }
  void write(const std::string& text) {
    if (client_ < 0) return;
    if (::send(client_, text.data(), text.size(), MSG_NOSIGNAL | MSG_DONTWAIT) < 0 && errno != EAGAIN) drop();
  }

 private:
  static constexpr std::size_t kMaxPendingChars = 4096;
  void accept_client() {
    if (listen_ < 0) return;
    client_ = ::accept4(listen_, nullptr, nullptr, SOCK_NONBLOCK | SOCK_CLOEXEC);
    if (client_ >= 0) write("canopy-hil: the board's CLI (MatekF405 in QEMU, over HIL Cli frames; type help)\r\n# ");
  }
  void drop() {
    if (client_ >= 0) ::close(client_);
    client_ = -1;
    pending_.clear();
  }
  int listen_ = -1;
  int client_ = -1;
  std::string path_;
  std::string pending_;
};

void print_board_text(const std::string& text) {
  for (char c : text) {
    if (c != '\r') std::fputc(c, stderr);
  }
  if (!text.empty() && text.back() != '\n') std::fputc('\n', stderr);
}
}  // namespace

int main(int argc, char** argv) {
  std::string bus_name, qemu_path, image, summary_path, camera_name, network_log, frames_dir, console_path;
  std::vector<std::string> sets;
  int icount = -1;
  for (int i = 1; i < argc; ++i) {
    const std::string a = argv[i];
    if (a == "--help" || a == "-h") {
      std::fputs(kUsage, stdout);
      return kExitOk;
    }
    if (i + 1 >= argc) {
      std::fprintf(stderr, "canopy-hil: error: %s needs a value\n%s", a.c_str(), kUsage);
      return kExitBadFlags;
    }
    const std::string v = argv[++i];
    if (a == "--bus") {
      bus_name = v;
    } else if (a == "--qemu") {
      qemu_path = v;
    } else if (a == "--image") {
      image = v;
    } else if (a == "--summary") {
      summary_path = v;
    } else if (a == "--camera") {
      camera_name = v;
    } else if (a == "--network-log") {
      network_log = v;
    } else if (a == "--frames-dir") {
      frames_dir = v;
    } else if (a == "--set") {
      const std::size_t eq = v.find('=');
      if (eq == std::string::npos || eq == 0 || v.size() > kMaxSetChars || v.find_first_of("\r\n") != std::string::npos) {
        std::fprintf(stderr, "canopy-hil: error: --set '%s': expected NAME=VALUE (at most %zu characters)\n", v.c_str(),
                     kMaxSetChars);
        return kExitBadFlags;
      }
      sets.push_back("set " + v.substr(0, eq) + " = " + v.substr(eq + 1));
    } else if (a == "--console") {
      if (v.rfind("unix:", 0) != 0) {
        std::fprintf(stderr, "canopy-hil: error: --console '%s': expected unix:PATH\n", v.c_str());
        return kExitBadFlags;
      }
      console_path = v.substr(5);
    } else if (a == "--icount") {
      char* end = nullptr;
      const long n = std::strtol(v.c_str(), &end, 10);
      if (end == v.c_str() || *end != '\0' || n < 0 || n > 10) {
        std::fprintf(stderr, "canopy-hil: error: --icount '%s': expected a shift 0..10\n", v.c_str());
        return kExitBadFlags;
      }
      icount = static_cast<int>(n);
    } else {
      std::fprintf(stderr, "canopy-hil: error: unknown flag %s\n%s", a.c_str(), kUsage);
      return kExitBadFlags;
    }
  }
  if (bus_name.empty() || qemu_path.empty() || image.empty()) {
    std::fprintf(stderr, "canopy-hil: error: --bus, --qemu and --image are required\n%s", kUsage);
    return kExitBadFlags;
  }
  if (!camera_name.empty() && (icount < 0 || network_log.empty())) {
    std::fprintf(stderr, "canopy-hil: error: --camera needs --icount and --network-log\n");
    return kExitBadFlags;
  }
  if (::access(image.c_str(), R_OK) != 0) {
    std::fprintf(stderr, "canopy-hil: error: --image %s: %s\n", image.c_str(), std::strerror(errno));
    return kExitBadFlags;
  }
  CliSocket cli;
  if (!console_path.empty()) {
    std::string err;
    if (!cli.open(console_path, err)) {
      std::fprintf(stderr, "canopy-hil: error: %s\n", err.c_str());
      return kExitBadFlags;
    }
  }
  auto bus = socketcan::open_bus(bus_name);
  if (!bus) {
    std::fprintf(stderr, "canopy-hil: error: %s\n", bus.error().what());
    return kExitBadFlags;
  }
  struct sigaction sa{};
  sa.sa_handler = on_signal;
  sigemptyset(&sa.sa_mask);
  sigaction(SIGINT, &sa, nullptr);
  sigaction(SIGTERM, &sa, nullptr);
  signal(SIGPIPE, SIG_IGN);

  // The frame channel: a FIFO the board reads by semihosting, held open read-write here so
  // neither side's open blocks; removed at the end.
  const bool camera = !camera_name.empty();
  const std::string fifo = camera ? network_log + ".frames.fifo" : std::string();
  int fifo_fd = -1;
  std::FILE* netlog = nullptr;
  if (camera) {
    ::unlink(fifo.c_str());
    if (::mkfifo(fifo.c_str(), 0600) != 0 || (fifo_fd = ::open(fifo.c_str(), O_RDWR | O_CLOEXEC)) < 0) {
      std::fprintf(stderr, "canopy-hil: error: frame channel %s: %s\n", fifo.c_str(), std::strerror(errno));
      return kExitRuntime;
    }
    netlog = std::fopen(network_log.c_str(), "w");
    if (netlog == nullptr) {
      std::fprintf(stderr, "canopy-hil: error: --network-log %s: %s\n", network_log.c_str(), std::strerror(errno));
      ::unlink(fifo.c_str());
      return kExitBadFlags;
    }
    std::fprintf(netlog, "time_us,frame_us,x,y,z,qw,qx,qy,qz,result\n");   // canopy-fw's first columns
  }
  struct Cleanup {
    std::string path;
    ~Cleanup() {
      if (!path.empty()) ::unlink(path.c_str());
    }
  } remove_fifo{fifo};
  std::vector<std::string> qargv = {qemu_path, "-M", "netduinoplus2", "-nographic", "-monitor", "none"};
  if (icount >= 0) qargv.insert(qargv.end(), {"-icount", "shift=" + std::to_string(icount) + ",sleep=off"});
  if (camera) qargv.insert(qargv.end(), {"-semihosting-config", "enable=on,target=native", "-append", fifo});
  qargv.insert(qargv.end(), {"-kernel", image});
  std::string cmdline;
  for (const std::string& a : qargv) cmdline += (cmdline.empty() ? "" : " ") + a;
  std::fprintf(stderr, "canopy-hil: %s\n", cmdline.c_str());
  Qemu q;
  if (!q.start(qargv)) {
    std::fprintf(stderr, "canopy-hil: error: cannot start %s: %s\n", qemu_path.c_str(), std::strerror(errno));
    return kExitRuntime;
  }
  std::string boot;
  if (!q.wait_for(kBanner, kBootTimeoutMs, boot)) {
    print_board_text(boot);
    std::fprintf(stderr, "canopy-hil: error: the image printed no banner within %d s\n", kBootTimeoutMs / 1000);
    return kExitRuntime;
  }
  // Under -icount the board's SysTick is the emulated M4's time: deadlines then mean something.
  const std::string request = camera ? hil::kRequestFrames : icount >= 0 ? hil::kRequestDeadline : hil::kRequest;
  q.send(reinterpret_cast<const uint8_t*>(request.data()), request.size());
  if (!q.wait_for(kHilModeLine, kBootTimeoutMs, boot) || !q.wait_for("\n", kBootTimeoutMs, boot)) {
    print_board_text(boot);
    std::fprintf(stderr, "canopy-hil: error: the image did not enter HIL mode within %d s\n", kBootTimeoutMs / 1000);
    return kExitRuntime;
  }
  // Parameters (--set) as CLI lines, then the empty line; the board echoes each.
  for (const std::string& line : sets) {
    const std::string l = line + "\r";
    q.send(reinterpret_cast<const uint8_t*>(l.data()), l.size());
  }
  q.send(reinterpret_cast<const uint8_t*>("\r"), 1);
  if (!q.wait_for("HIL lockstep\r\n", kBootTimeoutMs, boot)) {
    print_board_text(boot);
    std::fprintf(stderr, "canopy-hil: error: the image did not start lockstep within %d s\n", kBootTimeoutMs / 1000);
    return kExitRuntime;
  }
  print_board_text(boot);
  // A --set the board's CLI refused ("HIL setup: LINE -> error: ..."): bad input, as canopy-fw's.
  for (std::size_t at = boot.find("HIL setup: "); at != std::string::npos; at = boot.find("HIL setup: ", at + 1)) {
    const std::string line = boot.substr(at, boot.find('\r', at) - at);
    if (line.find(" -> error: ") != std::string::npos) {
      std::fprintf(stderr, "canopy-hil: error: --set refused by the board: %s\n", line.c_str() + 11);
      return kExitBadFlags;
    }
  }

  dronecan_node::DroneCanNode node(**bus);
  node.publish_node_status();
  std::fprintf(stderr, "canopy-hil: node %u up on %s, waiting for RawIMU (lockstep)\n", node.config().node_id,
               bus_name.c_str());
  hil::Sample sample;
  hil::Aux aux;
  std::array<uint8_t, hil::kSampleBytes> sbuf{};
  std::array<uint8_t, hil::kAuxBytes> abuf{};
  uint64_t steps = 0, aux_frames = 0, last_t = 0, first_t = 0;
  sitl::camera_link::FrameReader slot;
  std::vector<uint8_t> encoded(frame_link::frame_bytes(frame_link::kMaxWidth, frame_link::kMaxHeight));
  std::array<uint8_t, hil::kFrameBytes> fbuf{};
  uint32_t frame_seq = 0, frames_sent = 0, outputs = 0, cli_lines = 0;
  uint64_t cli_text_bytes = 0;
  std::vector<uint8_t> rgb;
  double last_frame_wall = wall_s(), last_announce = 0.0, first_step_wall = 0.0;
  int exit_code = kExitOk;
  std::string failure;
  while (g_stop == 0) {
    if (q.exited()) {
      failure = "QEMU exited";
      exit_code = kExitRuntime;
      break;
    }
    if (!(*bus)->wait_readable(kBusWaitUs)) {
      if (steps > 0 && wall_s() - last_frame_wall > kSimulatorSilentS) break;   // the simulator ended
      if (steps == 0 && wall_s() - last_announce > kAnnouncePeriodS) {
        node.publish_node_status();
        last_announce = wall_s();
      }
      continue;
    }
    last_frame_wall = wall_s();
    for (int guard = 0; guard < 64 && g_stop == 0; ++guard) {
      const dronecan_node::PollResult r = node.poll(last_t);
      if (r.frames == 0) break;
      hal::PilotSticks sticks;
      if (node.pilot_input().read(sticks) == hal::ReadStatus::kNew) sample.sticks = sticks;
      aux.has_mag = node.magnetometer().read(aux.mag) == hal::ReadStatus::kNew || aux.has_mag;
      aux.has_range = node.rangefinder().read(aux.range) == hal::ReadStatus::kNew || aux.has_range;
      aux.has_flow = node.optical_flow().read(aux.flow) == hal::ReadStatus::kNew || aux.has_flow;
      if (!r.imu_received) continue;
      hal::ImuSample imu;
      if (node.imu().read(imu) != hal::ReadStatus::kNew) continue;
      if (aux.has_mag || aux.has_range || aux.has_flow) {
        hil::encode(aux, abuf);
        q.send(abuf.data(), abuf.size());
        aux = hil::Aux{};
        ++aux_frames;
      }
      if (camera && !slot.is_open()) (void)slot.open(camera_name.c_str());   // retried each step until it exists
      hal::CameraFrame cf;
      if (camera && slot.is_open() && slot.grab_at(r.imu_timestamp_us, cf) == hal::ReadStatus::kNew) {
        frame_link::FrameInfo info;
        info.sequence = ++frame_seq;
        info.capture_us = cf.timestamp_us;
        info.width = cf.width;
        info.height = cf.height;
        const auto n = frame_link::encode(
            info, std::span<const uint8_t>(cf.bgr, static_cast<std::size_t>(cf.width) * cf.height * 3), encoded);
        if (!n) {
          failure = std::string("camera frame not encodable: ") + frame_link::to_string(n.error());
          exit_code = kExitRuntime;
          break;
        }
        if (::write(fifo_fd, encoded.data(), *n) != static_cast<ssize_t>(*n)) {
          failure = std::string("frame channel write: ") + std::strerror(errno);
          exit_code = kExitRuntime;
          break;
        }
        hil::encode_frame(static_cast<uint32_t>(*n), fbuf);
        q.send(fbuf.data(), fbuf.size());
        ++frames_sent;
        if (!frames_dir.empty()) {   // the frame as the board got it, for the host comparison
          const std::string path = frames_dir + "/" + std::to_string(cf.timestamp_us) + ".ppm";
          if (std::FILE* pf = std::fopen(path.c_str(), "wb"); pf != nullptr) {
            std::fprintf(pf, "P6\n%u %u\n255\n", cf.width, cf.height);
            rgb.resize(static_cast<std::size_t>(cf.width) * cf.height * 3);
            for (std::size_t k = 0; k < rgb.size(); k += 3) {
              rgb[k] = cf.bgr[k + 2];
              rgb[k + 1] = cf.bgr[k + 1];
              rgb[k + 2] = cf.bgr[k];
            }
            std::fwrite(rgb.data(), 1, rgb.size(), pf);
            std::fclose(pf);
          }
        }
      }
      // The client's lines for the board's CLI, one Cli frame each (its job reads them).
      for (std::string line; cli.is_open() && cli.next_line(line);) {
        std::array<uint8_t, hil::kCliMaxBytes> cbuf{};
        const std::size_t cn = hil::encode_cli(line, cbuf);
        if (cn > 0) {
          q.send(cbuf.data(), cn);
          ++cli_lines;
        } else if (line.empty()) {
          cli.write("# ");
        } else {
          cli.write("error: CLI line longer than " + std::to_string(hil::kCliMaxChars) + " characters, dropped\r\n# ");
        }
      }
      sample.t_us = r.imu_timestamp_us;
      sample.gyro_rad_s = imu.gyro_rad_s;
      sample.accel_m_s2 = imu.accel_m_s2;
      hil::encode(sample, sbuf);
      if (!q.send(sbuf.data(), sbuf.size())) {
        failure = "QEMU closed its input";
        exit_code = kExitRuntime;
        break;
      }
      hil::Motors m;
      hil::NetworkOutput net;
      bool net_new = false;
      std::string text;
      const bool got = q.read_motors(m, kReplyTimeoutMs, net, net_new, text);
      if (!text.empty()) {
        cli_text_bytes += text.size();
        cli.write(text);
      }
      if (net_new && netlog != nullptr) {
        ++outputs;
        std::fprintf(netlog, "%llu,%llu", static_cast<unsigned long long>(r.imu_timestamp_us),
                     static_cast<unsigned long long>(net.frame_us));
        for (float v : net.v) std::fprintf(netlog, ",%.9g", static_cast<double>(v));
        std::fprintf(netlog, ",%s\n", boards::sitl::result_token(net.result));
        std::fflush(netlog);   // the TUI's HUD tails it
      }
      if (!got) {
        failure = "no Motors frame from the board within " + std::to_string(kReplyTimeoutMs / 1000) + " s";
        exit_code = kExitRuntime;
        break;
      }
      hal::MotorCommand cmd;
      cmd.timestamp_us = r.imu_timestamp_us;
      cmd.count = static_cast<uint8_t>(hil::kHilMotors);
      for (std::size_t i = 0; i < hil::kHilMotors; ++i) cmd.output[i] = m.output[i];
      cmd.armed = m.armed;
      node.esc_output().write(cmd);
      node.publish_node_status_if_due(r.imu_timestamp_us);
      if (steps == 0) {
        first_t = r.imu_timestamp_us;
        first_step_wall = wall_s();
      }
      last_t = r.imu_timestamp_us;
      ++steps;
    }
    if (exit_code != kExitOk) break;
  }
  const double run_wall = steps > 0 ? wall_s() - first_step_wall : 0.0;
  const double sim_s = static_cast<double>(last_t - first_t) * 1e-6;
  std::fprintf(stderr, "canopy-hil: %llu steps (sim %.3f s, wall %.1f s, real-time factor %.3f), %llu aux frames\n",
               static_cast<unsigned long long>(steps), sim_s, run_wall, run_wall > 0 ? sim_s / run_wall : 0.0,
               static_cast<unsigned long long>(aux_frames));
  if (camera) {
    std::fprintf(stderr, "canopy-hil: camera %s: %u frames sent by semihosting, %u network outputs logged to %s\n",
                 camera_name.c_str(), frames_sent, outputs, network_log.c_str());
    std::fclose(netlog);
    ::close(fifo_fd);
  }
  if (exit_code != kExitOk) std::fprintf(stderr, "canopy-hil: error: %s\n", failure.c_str());

  // The board's own summary (its scheduler's counters), when it still answers.
  nlohmann::json j = nlohmann::json::object();
  std::array<uint8_t, hil::kQueryBytes> query{};
  hil::encode_query(query);
  std::string text;
  std::string line;
  if (q.send(query.data(), query.size()) && q.wait_for(hil::kSummaryPrefix, kReplyTimeoutMs, text) &&
      q.wait_for("\n", kReplyTimeoutMs, line)) {   // the rest of the summary's line
    text += line;
    const std::size_t at = text.rfind(hil::kSummaryPrefix) + std::strlen(hil::kSummaryPrefix);
    j = nlohmann::json::parse(text.substr(at), nullptr, false);
    if (j.is_discarded() || !j.is_object()) {
      std::fprintf(stderr, "canopy-hil: error: the board's summary is not JSON: %s\n", text.substr(at).c_str());
      j = nlohmann::json::object();
      if (exit_code == kExitOk) exit_code = kExitRuntime;
    } else {
      std::fprintf(stderr, "canopy-hil: board summary: %s", text.substr(at).c_str());
    }
  } else {
    std::fprintf(stderr, "canopy-hil: error: the board sent no summary\n");
    if (exit_code == kExitOk) exit_code = kExitRuntime;
  }
  q.stop();
  j["exit_code"] = exit_code;
  j["hil"] = {{"qemu", cmdline}, {"steps", steps}, {"aux_frames", aux_frames}, {"frames_sent", frames_sent},
              {"network_outputs", outputs}, {"cli_lines", cli_lines}, {"cli_text_bytes", cli_text_bytes}, {"sim_s", sim_s},
              {"wall_s", run_wall}, {"real_time_factor", run_wall > 0 ? sim_s / run_wall : 0.0}};
  if (!summary_path.empty()) {
    std::ofstream out(summary_path);
    out << j.dump(2) << "\n";
    if (!out) {
      std::fprintf(stderr, "canopy-hil: error: cannot write --summary %s\n", summary_path.c_str());
      if (exit_code == kExitOk) exit_code = kExitRuntime;
    }
  }
  return exit_code;
}

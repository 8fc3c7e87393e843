#include <fcntl.h>
#include <poll.h>
#include <sys/socket.h>
#include <sys/stat.h>
#include <sys/un.h>
#include <unistd.h>

#include <cerrno>
#include <cstdio>
#include <cstdlib>
#include <cstring>

#include "boards/sitl/sitl.hpp"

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
}  // namespace

const char* usage() {
  return "usage: canopy-fw --bus vcan0|local:NAME [--console stdio|unix:PATH|none]\n"
         "                 [--params FILE] [--loop-rate HZ] [--help]\n"
         "  --bus        CAN bus to join as DroneCAN node 1 (kernel SocketCAN interface or\n"
         "               the userspace shared-memory bus local:NAME); required, printed at start\n"
         "  --console    where the CLI lives: stdio (default), unix:PATH (a Unix stream\n"
         "               socket the TUI connects to), none\n"
         "  --params     file that persists parameters (`save` writes it); default: in memory\n"
         "  --loop-rate  gyro loop rate in Hz, 100..8000 (default 1000, the RawIMU rate)\n"
         "Lockstep: the clock is the latest RawIMU timestamp; after each RawIMU the firmware\n"
         "runs everything due and publishes one esc.RawCommand.\n";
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
                       name == "--loop-rate";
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
    }
  }
  if (!have_bus) {
    r.error = "missing --bus (vcan0 or local:NAME)";
    return r;
  }
  r.ok = true;
  return r;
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

// udp: spec parsing and the POSIX socket. See udp.hpp.
#include "drivers/udp/udp.hpp"

#include <arpa/inet.h>
#include <fcntl.h>
#include <netinet/in.h>
#include <sys/socket.h>
#include <unistd.h>

#include <cerrno>
#include <cstdio>
#include <cstring>

namespace canopy::udp {
namespace {

constexpr std::string_view kScheme = "udp:";
constexpr uint32_t kMaxPort = 65535;
constexpr std::size_t kMaxPortDigits = 5;
static_assert(sizeof(sockaddr_in) <= sizeof(std::array<uint8_t, 16>));

bool parse_port(std::string_view s, uint16_t& port) {
  if (s.empty() || s.size() > kMaxPortDigits) return false;
  uint32_t v = 0;
  for (char c : s) {
    if (c < '0' || c > '9') return false;
    v = v * 10 + static_cast<uint32_t>(c - '0');
  }
  if (v == 0 || v > kMaxPort) return false;
  port = static_cast<uint16_t>(v);
  return true;
}

bool parse_ipv4(std::string_view s, std::array<char, kHostLen>& out) {
  if (s.empty() || s.size() >= out.size()) return false;
  out.fill('\0');
  std::memcpy(out.data(), s.data(), s.size());
  in_addr a{};
  return ::inet_pton(AF_INET, out.data(), &a) == 1;
}

void copy_host(std::array<char, kHostLen>& out, const char* s) {
  out.fill('\0');
  std::strncpy(out.data(), s, out.size() - 1);
}

sockaddr_in make_addr(const std::array<char, kHostLen>& host, uint16_t port) {
  sockaddr_in a{};
  a.sin_family = AF_INET;
  a.sin_port = htons(port);
  ::inet_pton(AF_INET, host.data(), &a.sin_addr);
  return a;
}

}  // namespace

std::optional<Spec> parse_spec(std::string_view text, ErrorText& why) {
  auto fail = [&](const char* what) {
    std::snprintf(why.data(), why.size(), "'%.*s': %s (expected udp:BIND_PORT[:REMOTE_HOST:REMOTE_PORT])",
                  static_cast<int>(text.size() > 64 ? 64 : text.size()), text.data(), what);
    return std::nullopt;
  };
  if (text.substr(0, kScheme.size()) != kScheme) return fail("not a udp: link");
  std::string_view rest = text.substr(kScheme.size());
  Spec s;
  copy_host(s.remote_host, "127.0.0.1");
  const auto colon = rest.find(':');
  if (!parse_port(rest.substr(0, colon), s.bind_port)) return fail("bind port is not a number in 1..65535");
  if (colon != std::string_view::npos) {
    rest = rest.substr(colon + 1);
    const auto c2 = rest.rfind(':');
    if (c2 == std::string_view::npos) return fail("remote needs HOST:PORT");
    if (!parse_ipv4(rest.substr(0, c2), s.remote_host)) return fail("remote host is not an IPv4 address");
    if (!parse_port(rest.substr(c2 + 1), s.remote_port)) return fail("remote port is not a number in 1..65535");
  }
  const bool loopback = std::strncmp(s.remote_host.data(), "127.", 4) == 0;
  copy_host(s.bind_host, loopback ? "127.0.0.1" : "0.0.0.0");
  return s;
}

Endpoint::~Endpoint() { close(); }

void Endpoint::close() {
  if (fd_ >= 0) ::close(fd_);
  fd_ = -1;
}

bool Endpoint::open(const Spec& spec, ErrorText& why) {
  close();
  const int fd = ::socket(AF_INET, SOCK_DGRAM | SOCK_NONBLOCK | SOCK_CLOEXEC, 0);
  if (fd < 0) {
    std::snprintf(why.data(), why.size(), "udp socket: %s", std::strerror(errno));
    return false;
  }
  const sockaddr_in local = make_addr(spec.bind_host, spec.bind_port);
  if (::bind(fd, reinterpret_cast<const sockaddr*>(&local), sizeof local) != 0) {
    std::snprintf(why.data(), why.size(), "udp bind %s:%u: %s", spec.bind_host.data(), unsigned{spec.bind_port},
                  std::strerror(errno));
    ::close(fd);
    return false;
  }
  const sockaddr_in remote = make_addr(spec.remote_host, spec.remote_port);
  std::memcpy(remote_.data(), &remote, sizeof remote);
  fd_ = fd;
  return true;
}

std::size_t Endpoint::receive(std::span<uint8_t> out) {
  if (fd_ < 0) return 0;
  const ssize_t n = ::recv(fd_, out.data(), out.size(), MSG_TRUNC);
  if (n <= 0) return 0;   // EAGAIN (nothing waiting) or an error: nothing to hand out
  if (static_cast<std::size_t>(n) > out.size()) {
    ++cut_datagrams_;
    return out.size();
  }
  return static_cast<std::size_t>(n);
}

bool Endpoint::send(std::span<const uint8_t> bytes) {
  if (fd_ < 0) return false;
  sockaddr_in remote{};
  std::memcpy(&remote, remote_.data(), sizeof remote);
  const ssize_t n = ::sendto(fd_, bytes.data(), bytes.size(), 0, reinterpret_cast<const sockaddr*>(&remote),
                             sizeof remote);
  if (n != static_cast<ssize_t>(bytes.size())) {
    ++send_errors_;   // e.g. ECONNREFUSED while no ground station listens: not a fault
    return false;
  }
  return true;
}

}  // namespace canopy::udp

// udp: one UDP endpoint for a MAVLink link on Linux (SITL and linux-* boards): binds a local port,
// sends every datagram to one remote address, receives without blocking. IPv4 literals only (no
// name lookup); loopback unless the spec names another address. Never allocates after open().
//
//   auto spec = udp::parse_spec("udp:14580:127.0.0.1:14550", why);   // or "udp:14580"
//   udp::Endpoint ep;  if (!ep.open(*spec, why)) ...;
//   ep.send(frame);  std::size_t n = ep.receive(buf);                // 0: nothing waiting
#pragma once

#include <array>
#include <cstddef>
#include <cstdint>
#include <optional>
#include <span>
#include <string_view>

namespace canopy::udp {

inline constexpr uint16_t kDefaultBindPort = 14580;     // PX4 SITL's vehicle side
inline constexpr uint16_t kDefaultRemotePort = 14550;   // where ground stations listen
inline constexpr std::size_t kHostLen = 16;             // "255.255.255.255" + NUL
inline constexpr std::size_t kErrorLen = 160;
inline constexpr std::size_t kMaxDatagram = 2048;       // larger datagrams are cut and counted

struct Spec {
  std::array<char, kHostLen> bind_host{};     // 127.0.0.1, or 0.0.0.0 when the remote is not loopback
  uint16_t bind_port = kDefaultBindPort;
  std::array<char, kHostLen> remote_host{};
  uint16_t remote_port = kDefaultRemotePort;
};

using ErrorText = std::array<char, kErrorLen>;

// "udp:BIND_PORT[:REMOTE_HOST:REMOTE_PORT]". nullopt with `why` naming the bad part.
std::optional<Spec> parse_spec(std::string_view text, ErrorText& why);

class Endpoint {
 public:
  Endpoint() = default;
  Endpoint(const Endpoint&) = delete;
  Endpoint& operator=(const Endpoint&) = delete;
  ~Endpoint();
  bool open(const Spec& spec, ErrorText& why);
  void close();
  bool is_open() const { return fd_ >= 0; }
  int fd() const { return fd_; }
  // One waiting datagram into `out` (its length), 0 when none. Never blocks.
  std::size_t receive(std::span<uint8_t> out);
  // One datagram to the remote; false when the socket refused it (counted).
  bool send(std::span<const uint8_t> bytes);
  uint32_t send_errors() const { return send_errors_; }
  uint32_t cut_datagrams() const { return cut_datagrams_; }

 private:
  int fd_ = -1;
  std::array<uint8_t, 16> remote_{};   // struct sockaddr_in, kept opaque here
  uint32_t send_errors_ = 0;
  uint32_t cut_datagrams_ = 0;
};

}  // namespace canopy::udp

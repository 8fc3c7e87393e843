// serial_mux: one serial port shared by the CLI and a MAVLink link, the way Betaflight and INAV
// share MSP and the CLI. The port starts as the CLI's; a MAVLink start byte (0xFD v2, 0xFE v1),
// which no CLI line contains, hands it to the link, and it stays the link's while frames keep
// coming: after kIdleToCliUs without an accepted frame it is the CLI's again. While the link owns
// the port the CLI's output is dropped (counted) and the link's frames go out paced at the
// line's byte rate, a few bytes per poll(), so a blocking UART write never waits for more than
// one byte. Never allocates, never blocks longer than that, reads no clock (now_us comes in).
// Not interrupt safe: poll() and the CLI's read()/write() run in the main loop.
//
//   serial_mux::SerialMux mux(usart, link, 115200);   // usart: the port's hal::Console
//   dev.console = &mux;                               // the CLI reads and writes through it
//   for (;;) { mux.poll({armed, mode, status}, now_us); core.run_once(); ... }
#pragma once

#include <array>
#include <cstddef>
#include <cstdint>
#include <span>

#include "firmware/base/base.hpp"
#include "firmware/gcs/gcs.hpp"
#include "firmware/hal/hal.hpp"

namespace canopy::serial_mux {

inline constexpr uint64_t kIdleToCliUs = 3'000'000;     // 3 ground-station heartbeats missed
inline constexpr std::size_t kCliRxBytes = 64;          // CLI bytes waiting for the CLI task
inline constexpr std::size_t kReadChunk = 16;           // port bytes read per read() call
inline constexpr std::size_t kMaxReadsPerPoll = 1;      // bounded work per poll(): about one frame
inline constexpr uint32_t kBitsPerByte = 10;            // 8N1: start + 8 data + stop
inline constexpr uint32_t kTxSlackBytes = 2;            // the UART's data + shift registers

enum class Owner : uint8_t { kCli, kMavlink };
const char* to_string(Owner o);

struct Stats {
  SaturatingCounter to_mavlink;        // CLI -> MAVLink hand-overs (a start byte seen)
  SaturatingCounter to_cli;            // MAVLink -> CLI (kIdleToCliUs without a frame)
  SaturatingCounter cli_bytes_dropped; // CLI output while the link owned the port
  SaturatingCounter cli_rx_full;       // polls that left port bytes waiting (CLI slow to read)
  SaturatingCounter frames_sent;
};

class SerialMux final : public hal::Console {
 public:
  // `port` and `link` outlive the mux. baud paces the link's output (> 0).
  SerialMux(hal::Console& port, gcs::Link& link, uint32_t baud);
  SerialMux(const SerialMux&) = delete;
  SerialMux& operator=(const SerialMux&) = delete;

  // The CLI's side (hal::Console): CLI bytes only; output dropped while the link owns the port.
  std::size_t read(std::span<char> out) override;
  void write(std::span<const char> text) override;

  // Reads the port (bounded), routes the bytes, and while the link owns the port updates it and
  // writes its frames, at most the bytes the line carried since the last poll.
  void poll(const gcs::VehicleState& v, uint64_t now_us);

  Owner owner() const { return owner_; }
  const Stats& stats() const { return stats_; }

 private:
  std::size_t route(std::span<const char> bytes, uint64_t now_us);   // -> bytes consumed
  void send_pending(uint64_t now_us);

  hal::Console& port_;
  gcs::Link& link_;
  uint32_t bytes_per_s_;
  Owner owner_ = Owner::kCli;
  uint64_t last_frame_us_ = 0;        // an accepted frame (or the hand-over)
  uint32_t frames_seen_ = 0;          // the link's parser count at the last poll
  std::array<char, kCliRxBytes> cli_rx_{};
  std::size_t cli_head_ = 0, cli_len_ = 0;
  std::array<char, kReadChunk> in_{};   // port bytes read but not yet routed: [in_at_, in_len_)
  std::size_t in_at_ = 0, in_len_ = 0;
  std::array<uint8_t, mavlink::kMaxFrameLen> tx_{};   // the frame going out: [tx_sent_, tx_len_)
  std::size_t tx_len_ = 0, tx_sent_ = 0;
  uint64_t byte_ns_;                  // one byte's time on the line (rounded up)
  uint64_t line_busy_until_ns_ = 0;   // when the bytes written so far have left
  Stats stats_{};
};

}  // namespace canopy::serial_mux

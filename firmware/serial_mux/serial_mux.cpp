// serial_mux: the CLI and a MAVLink link on one port. See serial_mux.hpp.
#include "firmware/serial_mux/serial_mux.hpp"

#include <cstring>

namespace canopy::serial_mux {
namespace {

constexpr uint64_t kNsPerS = 1'000'000'000;
constexpr uint64_t kNsPerUs = 1'000;

bool mavlink_start(char c) {
  const auto b = static_cast<uint8_t>(c);
  return b == mavlink::kStxV2 || b == mavlink::kStxV1;
}

}  // namespace

const char* to_string(Owner o) { return o == Owner::kCli ? "cli" : "mavlink"; }

SerialMux::SerialMux(hal::Console& port, gcs::Link& link, uint32_t baud)
    : port_(port), link_(link), bytes_per_s_(baud / kBitsPerByte) {
  CANOPY_ASSERT(bytes_per_s_ > 0);
  byte_ns_ = (kNsPerS + bytes_per_s_ - 1) / bytes_per_s_;
}

std::size_t SerialMux::read(std::span<char> out) {
  std::size_t n = 0;
  for (; n < out.size() && cli_len_ > 0; ++n) {
    out[n] = cli_rx_[cli_head_];
    cli_head_ = (cli_head_ + 1) % cli_rx_.size();
    --cli_len_;
  }
  return n;
}

void SerialMux::write(std::span<const char> text) {
  if (owner_ == Owner::kCli) {
    port_.write(text);
    return;
  }
  for (std::size_t i = 0; i < text.size(); ++i) stats_.cli_bytes_dropped.bump();
}

std::size_t SerialMux::route(std::span<const char> bytes, uint64_t now_us) {
  std::size_t i = 0;
  for (; i < bytes.size() && owner_ == Owner::kCli; ++i) {
    if (mavlink_start(bytes[i])) {   // the link's from here on
      owner_ = Owner::kMavlink;
      last_frame_us_ = now_us;
      stats_.to_mavlink.bump();
      break;
    }
    if (cli_len_ == cli_rx_.size()) return i;   // the CLI has not read yet: keep the rest
    cli_rx_[(cli_head_ + cli_len_) % cli_rx_.size()] = bytes[i];
    ++cli_len_;
  }
  if (i < bytes.size()) {
    const auto* p = reinterpret_cast<const uint8_t*>(bytes.data() + i);
    link_.receive(std::span<const uint8_t>(p, bytes.size() - i), now_us);
  }
  return bytes.size();
}

void SerialMux::poll(const gcs::VehicleState& v, uint64_t now_us) {
  for (std::size_t k = 0; k < kMaxReadsPerPoll; ++k) {
    if (in_at_ == in_len_) {
      in_at_ = 0;
      in_len_ = port_.read(in_);
      if (in_len_ == 0) break;
    }
    in_at_ += route(std::span<const char>(in_.data() + in_at_, in_len_ - in_at_), now_us);
    if (in_at_ < in_len_) {   // the CLI's buffer is full: the rest waits in the port
      stats_.cli_rx_full.bump();
      break;
    }
  }
  const uint32_t frames = link_.parser_stats().frames.value;
  if (frames != frames_seen_) {
    frames_seen_ = frames;
    last_frame_us_ = now_us;
  }
  if (owner_ == Owner::kMavlink && now_us - last_frame_us_ > kIdleToCliUs) {
    owner_ = Owner::kCli;   // the ground station went away: the port is the CLI's again
    link_.end_of_input();
    for (auto f = link_.next_frame(); !f.empty(); f = link_.next_frame()) {}   // stale replies
    tx_len_ = tx_sent_ = 0;
    stats_.to_cli.bump();
    return;
  }
  if (owner_ != Owner::kMavlink) return;
  link_.update(v, now_us);
  send_pending(now_us);
}

void SerialMux::send_pending(uint64_t now_us) {
  const uint64_t now_ns = now_us * kNsPerUs;
  if (line_busy_until_ns_ < now_ns) line_busy_until_ns_ = now_ns;
  for (;;) {
    if (tx_sent_ == tx_len_) {
      const auto f = link_.next_frame();
      if (f.empty()) return;
      std::memcpy(tx_.data(), f.data(), f.size());   // the span lives until the next Link call
      tx_len_ = f.size();
      tx_sent_ = 0;
      stats_.frames_sent.bump();
    }
    // Bytes the line takes now: what has left since, plus the UART's own registers.
    const uint64_t horizon = now_ns + kTxSlackBytes * byte_ns_;
    if (line_busy_until_ns_ + byte_ns_ > horizon) return;
    std::size_t n = static_cast<std::size_t>((horizon - line_busy_until_ns_) / byte_ns_);
    if (n > tx_len_ - tx_sent_) n = tx_len_ - tx_sent_;
    port_.write(std::span<const char>(reinterpret_cast<const char*>(tx_.data() + tx_sent_), n));
    tx_sent_ += n;
    line_busy_until_ns_ += n * byte_ns_;
  }
}

}  // namespace canopy::serial_mux

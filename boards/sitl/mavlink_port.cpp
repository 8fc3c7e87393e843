// canopy-fw's MAVLink port. See mavlink_port.hpp.
#include "boards/sitl/mavlink_port.hpp"

#include <array>
#include <cstdio>

namespace canopy::boards::sitl {

bool MavlinkPort::open(const std::string& spec, std::string& msg) {
  udp::ErrorText why{};
  const auto s = udp::parse_spec(spec, why);
  if (!s || !ep_.open(*s, why)) {
    msg = std::string("--mavlink ") + why.data();
    return false;
  }
  char text[128];
  std::snprintf(text, sizeof text, "mavlink udp %s:%u -> %s:%u (system 1, component 1)", s->bind_host.data(),
                unsigned{s->bind_port}, s->remote_host.data(), unsigned{s->remote_port});
  describe_ = text;
  msg = describe_;
  return true;
}

void MavlinkPort::pump(const gcs::VehicleState& v, uint64_t now_us) {
  if (!ep_.is_open() || !link_ || (pumped_ && now_us - last_pump_us_ < kPumpPeriodUs)) return;
  pumped_ = true;
  last_pump_us_ = now_us;
  std::array<uint8_t, udp::kMaxDatagram> buf{};
  for (int i = 0; i < kMaxDatagramsPerPump; ++i) {
    const std::size_t n = ep_.receive(buf);
    if (n == 0) break;
    link_->receive(std::span<const uint8_t>(buf.data(), n), now_us);
    link_->end_of_input();
    // Each datagram's replies go out before the next is read: a burst never fills the queue.
    for (auto f = link_->next_frame(); !f.empty(); f = link_->next_frame()) ep_.send(f);
  }
  const int updates = v.armed ? 1 : kLogUpdatesPerPumpDisarmed;
  for (int i = 0; i < updates && (i == 0 || link_->log_transfer_active()); ++i) {
    link_->update(v, now_us);
    for (auto f = link_->next_frame(); !f.empty(); f = link_->next_frame()) ep_.send(f);
  }
}

void MavlinkPort::print_summary() const {
  if (!ep_.is_open() || !link_) return;
  const gcs::Stats& s = link_->stats();
  const mavlink::ParserStats& p = link_->parser_stats();
  std::fprintf(stderr,
               "canopy-fw: mavlink frames_in=%u heartbeats=%u param_values=%u sets_accepted=%u "
               "sets_refused=%u unknown_params=%u not_for_us=%u ignored=%u queue_full=%u "
               "stream_frames=%u commands_accepted=%u commands_refused=%u commands_unsupported=%u "
               "manual_accepted=%u manual_refused=%u unsupported=%u log_entries=%u log_data=%u log_refused=%u "
               "send_errors=%u garbage_bytes=%u",
               p.frames.value, s.heartbeats_sent.value, s.param_values_sent.value, s.param_sets_accepted.value,
               s.param_sets_refused.value, s.unknown_params.value, s.not_for_us.value, s.ignored.value,
               s.queue_full.value, s.stream_frames.value, s.commands_accepted.value, s.commands_refused.value,
               s.commands_unsupported.value, s.manual_accepted.value, s.manual_refused.value, s.unsupported.value, s.log_entries_sent.value, s.log_data_sent.value,
               s.log_refused.value, ep_.send_errors(), p.garbage_bytes.value);
  for (std::size_t i = 0; i < static_cast<std::size_t>(mavlink::Drop::kCount); ++i) {
    std::fprintf(stderr, " %s=%u", mavlink::drop_name(static_cast<mavlink::Drop>(i)), p.dropped[i].value);
  }
  std::fprintf(stderr, "\n");
  std::fprintf(stderr,
               "canopy-fw: mavlink offboard_accepted=%u offboard_refused=%u offboard_losses=%u "
               "mission_items_in=%u mission_refused=%u mission_items_reached=%u\n",
               s.offboard_accepted.value, s.offboard_refused.value, s.offboard_losses.value, s.mission_items_in.value,
               s.mission_refused.value, s.mission_items_reached.value);
}

}  // namespace canopy::boards::sitl

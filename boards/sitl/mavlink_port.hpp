// canopy-fw's MAVLink port: a gcs::Link (heartbeat, parameter protocol) over a udp::Endpoint,
// pumped from the main loop on the host's wall clock (ground stations time links in wall time,
// also while the simulator stands still). Off unless --mavlink udp:... is given.
#pragma once

#include <cstdint>
#include <optional>
#include <string>

#include "drivers/udp/udp.hpp"
#include "firmware/gcs/gcs.hpp"

namespace canopy::boards::sitl {

class MavlinkPort {
 public:
  static constexpr uint64_t kPumpPeriodUs = 5'000;        // wall time between socket polls
  static constexpr int kMaxDatagramsPerPump = 32;

  // "udp:BIND_PORT[:REMOTE_HOST:REMOTE_PORT]"; `msg` says what was opened or why not. Called
  // before the bus is joined, so a bad spec or a busy port leaves nothing behind.
  bool open(const std::string& spec, std::string& msg);
  bool is_open() const { return ep_.is_open(); }
  // The parameter store the link serves (the flight core's, once it exists).
  gcs::Link& attach(params::ParamStore& store) { return link_.emplace(store, gcs::Config{}); }
  // Receives what waits (bounded), updates the link and sends its frames; at most once per
  // kPumpPeriodUs of `now_us` (wall clock), so calling it every step costs nothing extra.
  void pump(const gcs::VehicleState& v, uint64_t now_us);
  // "canopy-fw: mavlink ..." end-of-run line (counters).
  void print_summary() const;

 private:
  udp::Endpoint ep_;
  std::optional<gcs::Link> link_;
  bool pumped_ = false;
  uint64_t last_pump_us_ = 0;
  std::string describe_;
};

}  // namespace canopy::boards::sitl

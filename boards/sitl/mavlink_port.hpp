// canopy-fw's MAVLink port: a gcs::Link (heartbeat, parameters, streams, commands) over a udp::Endpoint,
// pumped from the main loop on the host's wall clock (ground stations time links in wall time,
// also while the simulator stands still). Off unless --mavlink udp:... is given.
#pragma once

#include <cstdint>
#include <optional>
#include <string>

#include "canopy_version.hpp"
#include "drivers/udp/udp.hpp"
#include "firmware/gcs/gcs.hpp"

namespace canopy::boards::sitl {

// The flight core's pilot input with MAVLink open: the bus pilot's (the simulator's RC) until
// the first MANUAL_CONTROL arrives, then MANUAL_CONTROL only, for the rest of the run. When
// those stop, the flight core sees a silent pilot link and its RC-loss failsafe lands; falling
// back to the bus RC instead would hand the vehicle to sticks nobody holds (and an "off" arm
// switch on a regained link disarms in the air).
class PilotMux final : public hal::PilotInput {
 public:
  explicit PilotMux(hal::PilotInput& bus) : bus_(bus) {}
  void set_manual(gcs::ManualControlInput* m) { manual_ = m; }
  hal::ReadStatus read(hal::PilotSticks& out) override {
    if (manual_ != nullptr && manual_->last_us() != UINT64_MAX) return manual_->read(out);
    return bus_.read(out);
  }

 private:
  hal::PilotInput& bus_;
  gcs::ManualControlInput* manual_ = nullptr;
};

class MavlinkPort {
 public:
  static constexpr uint64_t kPumpPeriodUs = 5'000;        // wall time between socket polls
  static constexpr int kMaxDatagramsPerPump = 32;
  // While disarmed, a log download gets this many link updates per pump (each queues up to
  // gcs::kLogDataPerUpdate LOG_DATAs); armed, one, so the flight loop pays no more for it.
  static constexpr int kLogUpdatesPerPumpDisarmed = 8;

  // "udp:BIND_PORT[:REMOTE_HOST:REMOTE_PORT]"; `msg` says what was opened or why not. Called
  // before the bus is joined, so a bad spec or a busy port leaves nothing behind.
  bool open(const std::string& spec, std::string& msg);
  bool is_open() const { return ep_.is_open(); }
  // The parameter store the link serves (the flight core's, once it exists). SITL cannot
  // reboot the process it runs in: MAV_CMD_PREFLIGHT_REBOOT_SHUTDOWN answers UNSUPPORTED.
  gcs::Link& attach(params::ParamStore& store) {
    gcs::Config cfg{};
    cfg.version = CANOPY_VERSION;
    cfg.can_reboot = false;
    return link_.emplace(store, cfg);
  }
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

// gcs: the vehicle's end of a MAVLink link to a ground station: HEARTBEAT at 1 Hz and the
// parameter protocol (PARAM_REQUEST_LIST / PARAM_REQUEST_READ / PARAM_SET -> PARAM_VALUE) over
// the same params::ParamStore the CLI edits, refusals answered with the old value and a
// STATUSTEXT naming the reason. Bytes in, frames out: the board moves them to a transport
// (UDP in SITL, a UART on a board). Never allocates (fixed frame queue), never blocks, never
// reads a clock (now_us is an argument). Not interrupt safe.
//
//   gcs::Link link(core.params(), {});                  // system 1, component 1
//   link.set_write_guard(refuse_while_armed, &core);     // same guard as the CLI's `set`
//   link.receive(datagram, now_us); link.end_of_input(); // per datagram
//   link.update({armed, mode, status}, now_us);          // every loop: heartbeat, paced lists
//   while (auto f = link.next_frame(); !f.empty()) udp.send(f);
#pragma once

#include <array>
#include <cstddef>
#include <cstdint>
#include <span>

#include "firmware/base/base.hpp"
#include "firmware/mavlink/mavlink.hpp"
#include "firmware/params/params.hpp"

namespace canopy::gcs {

inline constexpr uint64_t kHeartbeatPeriodUs = 1'000'000;   // MAVLink's 1 Hz heartbeat
inline constexpr std::size_t kQueueFrames = 16;             // frames waiting for the transport
inline constexpr std::size_t kParamsPerUpdate = 4;          // PARAM_VALUEs queued per update()
inline constexpr uint8_t kCompIdAll = 0;                     // MAV_COMP_ID_ALL
inline constexpr uint8_t kSysIdBroadcast = 0;

struct Config {
  uint8_t sysid = 1;
  uint8_t compid = 1;          // MAV_COMP_ID_AUTOPILOT1
};

// What the HEARTBEAT says, given by the board each update().
struct VehicleState {
  bool armed = false;
  uint32_t custom_mode = 0;    // Canopy's vehicle::Mode as a number
  uint8_t system_status = mavlink::kMavStateStandby;
};

// Returns why parameter writes are refused now (e.g. "vehicle is armed"), nullptr to allow.
using WriteGuard = const char* (*)(void* ctx);

struct Stats {
  SaturatingCounter heartbeats_sent;
  SaturatingCounter param_values_sent;
  SaturatingCounter param_sets_accepted;
  SaturatingCounter param_sets_refused;
  SaturatingCounter unknown_params;      // READ/SET naming no parameter (answered by STATUSTEXT)
  SaturatingCounter not_for_us;          // addressed to another system or component
  SaturatingCounter ignored;             // a known message this link does not handle
  SaturatingCounter queue_full;          // a frame dropped because the transport fell behind
};

class Link {
 public:
  Link(params::ParamStore& store, const Config& cfg);
  void set_write_guard(WriteGuard guard, void* ctx) { guard_ = guard; guard_ctx_ = ctx; }
  void set_verifier(mavlink::Verifier* v) { parser_.set_verifier(v); }

  // Bytes from the transport, in order. Frames are handled at once (replies queued).
  void receive(std::span<const uint8_t> bytes, uint64_t now_us);
  // The transport's unit ended (a datagram): a partial frame is counted as truncated.
  void end_of_input();
  // Queues the heartbeat when due and the next PARAM_VALUEs of a running list.
  void update(const VehicleState& v, uint64_t now_us);
  // Pops the oldest queued frame (empty when none). The span stays valid until the next call
  // to any method of this Link.
  std::span<const uint8_t> next_frame();

  // Queues a STATUSTEXT (text cut at 50 characters).
  void status_text(uint8_t severity, const char* text);

  const Stats& stats() const { return stats_; }
  const mavlink::ParserStats& parser_stats() const { return parser_.stats(); }
  std::size_t queued() const { return count_; }

 private:
  void handle(const mavlink::Frame& f);
  bool for_us(uint8_t target_system, uint8_t target_component) const;
  void send_param(std::size_t index);
  void on_param_set(const mavlink::ParamSet& m);
  template <typename M>
  void send(const M& m);

  params::ParamStore& store_;
  Config cfg_;
  mavlink::Parser parser_;
  WriteGuard guard_ = nullptr;
  void* guard_ctx_ = nullptr;
  uint8_t seq_ = 0;
  bool heartbeat_sent_ = false;
  uint64_t next_heartbeat_us_ = 0;
  std::size_t list_next_ = 0;            // next index of a running PARAM_REQUEST_LIST
  bool listing_ = false;
  struct Slot {
    std::array<uint8_t, mavlink::kMaxFrameLen> bytes{};
    std::size_t len = 0;
  };
  std::array<Slot, kQueueFrames> queue_{};
  std::size_t head_ = 0;                 // oldest
  std::size_t count_ = 0;
  Stats stats_{};
};

// MAV_PARAM_TYPE a Canopy parameter is reported as (int32 -> INT32, float -> REAL32, bool and
// enum -> UINT8). Values travel as the number itself in the float ("C cast" encoding).
uint8_t mav_param_type(params::Type t);

}  // namespace canopy::gcs

// gcs: the vehicle's end of a MAVLink link to a ground station. Owns HEARTBEAT (1 Hz), the
// parameter protocol (PARAM_REQUEST_LIST / PARAM_REQUEST_READ / PARAM_SET -> PARAM_VALUE) over
// the same params::ParamStore the CLI edits (refusals answered with the old value and a
// STATUSTEXT naming the reason), and, once attach()ed to the flight core's topics and vehicle:
// the telemetry streams read from the topics (rates set with MAV_CMD_SET_MESSAGE_INTERVAL),
// STATUSTEXT on arming / mode / failsafe changes, and COMMAND_LONG / COMMAND_INT answered with
// COMMAND_ACK (arm/disarm and set mode through the vehicle calls the CLI's `arm`, `disarm` and
// `mode` make, NAV_LAND through Vehicle::land(), refusals with the vehicle's named reasons). Bytes in, frames out: the board moves
// them to a transport (UDP in SITL, a UART on a board). Never allocates (fixed frame queue),
// never blocks, never reads a clock (now_us is an argument). Not interrupt safe.
//
//   gcs::Link link(core.params(), {});                  // system 1, component 1
//   link.set_write_guard(refuse_while_armed, &core);     // same guard as the CLI's `set`
//   link.attach(core.topics(), core.vehicle());          // streams and commands
//   link.receive(datagram, now_us); link.end_of_input(); // per datagram
//   link.update({armed, mode, status}, now_us);          // every loop: heartbeat, streams, lists
//   while (auto f = link.next_frame(); !f.empty()) udp.send(f);
#pragma once

#include <array>
#include <cstddef>
#include <cstdint>
#include <span>

#include "firmware/base/base.hpp"
#include "firmware/hal/hal.hpp"
#include "firmware/mavlink/mavlink.hpp"
#include "firmware/params/params.hpp"
#include "firmware/topics/topics.hpp"
#include "firmware/vehicle/vehicle.hpp"

namespace canopy::gcs {

inline constexpr uint64_t kHeartbeatPeriodUs = 1'000'000;   // MAVLink's 1 Hz heartbeat
inline constexpr std::size_t kQueueFrames = 16;             // frames waiting for the transport
inline constexpr std::size_t kParamsPerUpdate = 4;          // PARAM_VALUEs queued per update()
inline constexpr uint8_t kCompIdAll = 0;                     // MAV_COMP_ID_ALL
inline constexpr uint8_t kSysIdBroadcast = 0;
inline constexpr std::size_t kStreamsPerUpdate = 4;         // stream messages queued per update()

// The telemetry streams, with the interval each has until SET_MESSAGE_INTERVAL changes it
// (0: off). The defaults are PX4's MAVLINK_MODE_NORMAL rates where PX4 has the stream and fit a
// 57600-baud radio (bench/mavlink/mavlink_budget reads this table; docs/performance.md).
// BATTERY_STATUS (PX4's 0.5 Hz) only once a battery_status was published; until then
// SYS_STATUS says "unknown".
struct StreamDef {
  uint32_t msgid;
  uint32_t default_interval_us;
};
inline constexpr std::array<StreamDef, 9> kStreams{{
    {mavlink::SysStatus::kId, 1'000'000},
    {mavlink::ExtendedSysState::kId, 1'000'000},
    {mavlink::Attitude::kId, 66'667},              // 15 Hz
    {mavlink::AttitudeQuaternion::kId, 0},         // on request (REQUEST_MESSAGE / an interval)
    {mavlink::LocalPositionNed::kId, 200'000},
    {mavlink::HighresImu::kId, 1'000'000},
    {mavlink::RcChannels::kId, 200'000},
    {mavlink::ServoOutputRaw::kId, 1'000'000},
    {mavlink::BatteryStatus::kId, 2'000'000},
}};
inline constexpr std::size_t kMaxTextChunks = 4;
inline constexpr std::size_t kMaxTextLen = kMaxTextChunks * mavlink::kStatusTextLen;
inline constexpr uint32_t kMinIntervalUs = 10'000;          // 100 Hz: faster requests are refused

struct Config {
  uint8_t sysid = 1;
  uint8_t compid = 1;          // MAV_COMP_ID_AUTOPILOT1
  const char* version = "0.0.0";   // MAJOR.MINOR.PATCH for AUTOPILOT_VERSION
  bool can_reboot = false;     // MAV_CMD_PREFLIGHT_REBOOT_SHUTDOWN: UNSUPPORTED when false
};

// What the HEARTBEAT says, given by the board each update().
struct VehicleState {
  bool armed = false;
  uint32_t custom_mode = 0;    // Canopy's vehicle::Mode as a number
  uint8_t system_status = mavlink::kMavStateStandby;
};

// MANUAL_CONTROL as the pilot's sticks: x pitch (forward +), y roll (right +), z thrust
// (0..1000), r yaw (clockwise +), each in [-1000, 1000]; INT16_MAX marks an axis the sender
// lacks (read as centred; thrust must be given). The arm and mode switches follow the vehicle
// (arming and modes go by command), so the sticks never arm, disarm or switch by themselves.
// read() gives each accepted message once (kNew), then kNoData: when the messages stop, the
// flight core's RC-loss failsafe applies as for any pilot link.
class ManualControlInput final : public hal::PilotInput {
 public:
  hal::ReadStatus read(hal::PilotSticks& out) override;
  // Board wall time of the last accepted message (UINT64_MAX: none yet).
  uint64_t last_us() const { return last_us_; }

 private:
  friend class Link;
  hal::PilotSticks sticks_{};
  bool pending_ = false;
  uint64_t last_us_ = UINT64_MAX;
};
inline constexpr int16_t kManualAxisMax = 1000;
inline constexpr int16_t kManualAxisInvalid = INT16_MAX;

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
  SaturatingCounter stream_frames;       // telemetry stream messages queued
  SaturatingCounter commands_accepted;   // COMMAND_ACK MAV_RESULT_ACCEPTED
  SaturatingCounter commands_refused;    // COMMAND_ACK DENIED / TEMPORARILY_REJECTED / FAILED
  SaturatingCounter commands_unsupported;  // COMMAND_ACK MAV_RESULT_UNSUPPORTED
  SaturatingCounter manual_accepted;     // MANUAL_CONTROL taken as sticks
  SaturatingCounter manual_refused;      // MANUAL_CONTROL with an axis out of range / no thrust
  SaturatingCounter unsupported;         // mission upload, offboard setpoint, log list: not offered yet
};

// COMMAND_ACK results beyond mavlink.hpp's.
inline constexpr uint8_t kResultTemporarilyRejected = 1;   // MAV_RESULT_TEMPORARILY_REJECTED
inline constexpr uint8_t kMissionUnsupported = 3;          // MAV_MISSION_UNSUPPORTED

class Link {
 public:
  Link(params::ParamStore& store, const Config& cfg);
  Link(const Link&) = delete;              // feeds_ points into the object itself
  Link& operator=(const Link&) = delete;
  void set_write_guard(WriteGuard guard, void* ctx) { guard_ = guard; guard_ctx_ = ctx; }
  void set_verifier(mavlink::Verifier* v) { parser_.set_verifier(v); }
  // The flight core's topics (streams, heartbeat, STATUSTEXT on changes) and the vehicle the
  // commands act on; both outlive the link. Without it: heartbeat and parameters only.
  void attach(const topics::Hub& hub, vehicle::Vehicle& vehicle);

  // Bytes from the transport, in order. Frames are handled at once (replies queued).
  void receive(std::span<const uint8_t> bytes, uint64_t now_us);
  // The transport's unit ended (a datagram): a partial frame is counted as truncated.
  void end_of_input();
  // Queues the heartbeat when due and the next PARAM_VALUEs of a running list.
  void update(const VehicleState& v, uint64_t now_us);
  // Pops the oldest queued frame (empty when none). The span stays valid until the next call
  // to any method of this Link.
  std::span<const uint8_t> next_frame();

  // Queues a STATUSTEXT. Longer than 50 characters: up to kMaxTextChunks chunks sharing one
  // non-zero id (chunk_seq 0, 1, ...), as MAVLink 2 reassembles them; the rest is cut.
  void status_text(uint8_t severity, const char* text);

  const Stats& stats() const { return stats_; }
  const mavlink::ParserStats& parser_stats() const { return parser_.stats(); }
  std::size_t queued() const { return count_; }
  // The pilot input MANUAL_CONTROL feeds (the board hands it to the flight core).
  ManualControlInput& manual_input() { return manual_; }
  // A stream's interval (0: off); -1 when msgid is not a stream.
  int64_t interval_us(uint32_t msgid) const;

 private:
  void handle(const mavlink::Frame& f);
  bool for_us(uint8_t target_system, uint8_t target_component) const;
  void send_param(std::size_t index);
  void on_param_set(const mavlink::ParamSet& m);
  template <typename M>
  void send(const M& m) { send_frame(mavlink::Traits<M>::info, &m); }
  void send_frame(const mavlink::MessageInfo& info, const void* msg);
  struct Command {       // COMMAND_LONG and COMMAND_INT, the parameters as floats
    uint16_t command;
    float param[7];
    uint8_t sysid, compid;   // who asked (the ACK's target)
  };
  void on_command(const Command& c);
  void ack(const Command& c, uint8_t result);
  uint8_t command_result(const Command& c);
  bool send_stream(uint32_t msgid);   // false: msgid is not a message this link can send
  void send_heartbeat(const VehicleState& v);
  void watch_status();
  void on_manual_control(const mavlink::ManualControl& m, uint64_t now_us);

  params::ParamStore& store_;
  Config cfg_;
  mavlink::Parser parser_;
  WriteGuard guard_ = nullptr;
  void* guard_ctx_ = nullptr;
  uint8_t seq_ = 0;
  uint16_t text_id_ = 0;                 // last id of a chunked STATUSTEXT
  bool heartbeat_sent_ = false;
  uint64_t next_heartbeat_us_ = 0;
  std::size_t list_next_ = 0;            // next index of a running PARAM_REQUEST_LIST
  bool listing_ = false;
  struct Slot {
    std::array<uint8_t, mavlink::kMaxFrameLen> bytes{};
    std::size_t len = 0;
  };
  std::array<Slot, kQueueFrames> queue_{};
  struct Feeds;                          // the topic subscriptions (gcs_streams.cpp)
  Feeds* feeds_ = nullptr;               // points into feeds_storage_ once attached
  alignas(8) std::array<std::byte, 1024> feeds_storage_{};
  vehicle::Vehicle* vehicle_ = nullptr;
  ManualControlInput manual_;
  bool offboard_said_ = false;           // one STATUSTEXT for unsupported offboard setpoints
  bool manual_refusal_said_ = false;     // one STATUSTEXT per run of refused MANUAL_CONTROLs
  uint64_t now_us_ = 0;                  // of the bytes being handled
  std::array<uint32_t, kStreams.size()> interval_us_{};
  std::array<uint64_t, kStreams.size()> next_due_us_{};
  std::size_t stream_next_ = 0;          // round robin start
  std::size_t head_ = 0;                 // oldest
  std::size_t count_ = 0;
  Stats stats_{};
};

// MAV_PARAM_TYPE a Canopy parameter is reported as (int32 -> INT32, float -> REAL32, bool and
// enum -> UINT8). Values travel as the number itself in the float ("C cast" encoding).
uint8_t mav_param_type(params::Type t);

}  // namespace canopy::gcs

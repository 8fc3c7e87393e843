// gcs: the vehicle's end of a MAVLink link to a ground station. Owns HEARTBEAT (1 Hz), the
// parameter protocol (PARAM_REQUEST_LIST / PARAM_REQUEST_READ / PARAM_SET -> PARAM_VALUE) over
// the same params::ParamStore the CLI edits (refusals answered with the old value and a
// STATUSTEXT naming the reason), and, once attach()ed to the flight core's topics and vehicle:
// the telemetry streams read from the topics (rates set with MAV_CMD_SET_MESSAGE_INTERVAL),
// STATUSTEXT on arming / mode / failsafe changes, and COMMAND_LONG / COMMAND_INT answered with
// COMMAND_ACK (arm/disarm and set mode through the vehicle calls the CLI's `arm`, `disarm` and
// `mode` make, NAV_LAND through Vehicle::land(), refusals with the vehicle's named reasons).
// Given the core's trajectory_input(): NAV_TAKEOFF, offboard setpoints (SET_POSITION_TARGET_LOCAL_NED,
// the loss failsafe: hold after of_loss_t, land of_land_t later) and local missions (upload /
// download over a fixed store, MISSION_ACK results, mission mode flying them with
// MISSION_ITEM_REACHED), all published as topics::TrajectorySetpoint. With set_log_store(), log
// download (LOG_REQUEST_LIST / LOG_REQUEST_DATA / LOG_REQUEST_END / LOG_ERASE over a board's
// LogStore, gcs_logs.cpp). Bytes in, frames out: the board moves
// them to a transport (UDP in SITL, a UART on a board). Never allocates (fixed frame queue),
// never blocks, never reads a clock (now_us is an argument). Not interrupt safe.
//
//   gcs::Link link(core.params(), {});                  // system 1, component 1
//   link.set_write_guard(refuse_while_armed, &core);     // same guard as the CLI's `set`
//   link.attach(core.topics(), core.vehicle(), &core.trajectory_input());   // + takeoff, offboard, missions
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

// The link's parameters (a board registers the table with the flight core's store; absent
// ones read as their defaults). Offboard loss follows PX4's COM_OF_LOSS_T: no setpoint for
// of_loss_t -> hold where the vehicle is; still none of_land_t later -> land.
struct LinkParams {
  float of_loss_t = 1.0f;
  float of_land_t = 5.0f;
  float mis_acc_rad = 0.5f;
};
inline constexpr auto kLinkParams = params::table<LinkParams>({
    params::field(&LinkParams::of_loss_t, "of_loss_t", 1.0f, 0.1f, 10.0f, "s",
                  "offboard: no setpoint this long -> hold"),
    params::field(&LinkParams::of_land_t, "of_land_t", 5.0f, 0.0f, 60.0f, "s",
                  "offboard: holding this long -> land"),
    params::field(&LinkParams::mis_acc_rad, "mis_acc_rad", 0.5f, 0.1f, 10.0f, "m",
                  "mission: waypoint acceptance radius"),
});
static_assert(params::check_table(kLinkParams));

inline constexpr std::size_t kMissionMaxItems = 32;     // the fixed item store
inline constexpr float kLocalRangeMaxM = 1000.0f;       // |x|, |y|, |z| of a local target
inline constexpr float kTakeoffAltMaxM = 50.0f;          // NAV_TAKEOFF's param7
inline constexpr uint64_t kMissionRetryUs = 500'000;     // re-request an item not received
inline constexpr uint32_t kMissionRetries = 5;           // then the upload is cancelled
inline constexpr uint64_t kMissionCurrentPeriodUs = 1'000'000;   // MISSION_CURRENT at 1 Hz

// One stored mission item (MAV_FRAME_LOCAL_NED; MISSION_ITEM_INT's x, y are metres x 1e4).
struct MissionItem {
  uint16_t command = 0;        // MAV_CMD_NAV_WAYPOINT / NAV_TAKEOFF / NAV_LAND
  float x = 0.0f, y = 0.0f, z = 0.0f;   // m, NED
  float hold_s = 0.0f;         // WAYPOINT param1
  float radius_m = 0.0f;       // WAYPOINT param2 (0: mis_acc_rad)
  float yaw = 0.0f;            // param4, rad (NaN: keep the heading)
};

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

// The logs a link serves (LOG_REQUEST_LIST / LOG_REQUEST_DATA / LOG_ERASE), ids 0..count()-1
// in the store's order (PX4 numbers from 0). The board implements it over its log storage and
// never lists a log still being written. Called only from Link::receive() and Link::update().
class LogStore {
 public:
  struct Entry {
    uint32_t size = 0;       // bytes
    uint32_t time_utc = 0;   // s since 1970 (0: unknown)
  };
  // A fresh listing (on each LOG_REQUEST_LIST); ids index it until the next refresh().
  virtual uint16_t refresh() = 0;
  virtual uint16_t count() const = 0;
  virtual bool entry(uint16_t id, Entry& out) const = 0;   // false: no such id
  // Up to out.size() bytes of log `id` from `ofs`: the count (0 at or after the end), -1 when
  // the read failed. Bounded: one read of at most out.size() bytes.
  virtual int32_t read(uint16_t id, uint32_t ofs, std::span<uint8_t> out) = 0;
  // Deletes every listed log: nullptr when done, else why not (the listing is refreshed).
  virtual const char* erase_all() = 0;
  virtual void end() {}      // LOG_REQUEST_END: the transfer is over (close what read() opened)

 protected:
  ~LogStore() = default;
};
inline constexpr std::size_t kLogEntriesPerUpdate = 4;   // LOG_ENTRYs queued per update()
inline constexpr std::size_t kLogDataPerUpdate = 8;      // LOG_DATAs queued per update()
inline constexpr uint32_t kLogDataToEnd = UINT32_MAX;    // LOG_REQUEST_DATA.count: to the end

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
  SaturatingCounter unsupported;         // requests this link does not offer
  SaturatingCounter log_entries_sent;    // LOG_ENTRY
  SaturatingCounter log_data_sent;       // LOG_DATA with bytes
  SaturatingCounter log_refused;         // bad id, offset past a log, failed read, refused erase
  SaturatingCounter offboard_accepted;   // SET_POSITION_TARGET_LOCAL_NED taken
  SaturatingCounter offboard_refused;    // frame, mask, NaN or range refused
  SaturatingCounter offboard_losses;     // offboard setpoints stopped: hold (then land)
  SaturatingCounter mission_items_in;    // MISSION_ITEM_INT stored
  SaturatingCounter mission_refused;     // MISSION_ACK other than ACCEPTED sent
  SaturatingCounter mission_items_reached;
};

// COMMAND_ACK results beyond mavlink.hpp's.
inline constexpr uint8_t kResultTemporarilyRejected = 1;   // MAV_RESULT_TEMPORARILY_REJECTED
// MAV_MISSION_RESULT.
inline constexpr uint8_t kMissionAccepted = 0;
inline constexpr uint8_t kMissionError = 1;
inline constexpr uint8_t kMissionUnsupportedFrame = 2;
inline constexpr uint8_t kMissionUnsupported = 3;
inline constexpr uint8_t kMissionNoSpace = 4;
inline constexpr uint8_t kMissionInvalidParam1 = 6;
inline constexpr uint8_t kMissionInvalidParam2 = 7;
inline constexpr uint8_t kMissionInvalidParam4 = 9;
inline constexpr uint8_t kMissionInvalidX = 10;
inline constexpr uint8_t kMissionInvalidY = 11;
inline constexpr uint8_t kMissionInvalidZ = 12;           // MAV_MISSION_INVALID_PARAM7
inline constexpr uint8_t kMissionInvalidSequence = 13;
inline constexpr uint8_t kMissionDenied = 14;
inline constexpr uint8_t kMissionCancelled = 15;          // MAV_MISSION_OPERATION_CANCELLED

class Link {
 public:
  Link(params::ParamStore& store, const Config& cfg);
  Link(const Link&) = delete;              // feeds_ points into the object itself
  Link& operator=(const Link&) = delete;
  void set_write_guard(WriteGuard guard, void* ctx) { guard_ = guard; guard_ctx_ = ctx; }
  void set_verifier(mavlink::Verifier* v) { parser_.set_verifier(v); }
  // The logs LOG_REQUEST_* serve (outlives the link; nullptr: "no logs"). LOG_ERASE is refused
  // while the write guard refuses parameter writes (armed), with its reason.
  void set_log_store(LogStore* logs) { logs_ = logs; }
  // A LOG_REQUEST_LIST or LOG_REQUEST_DATA is still being answered (more update()s send more).
  bool log_transfer_active() const { return log_.listing || log_.sending; }
  // The flight core's topics (streams, heartbeat, STATUSTEXT on changes) and the vehicle the
  // commands act on; both outlive the link. Without it: heartbeat and parameters only.
  // trajectory: where offboard setpoints, the mission and takeoff targets are published (the
  // core's trajectory_input()); without it those are refused.
  void attach(const topics::Hub& hub, vehicle::Vehicle& vehicle,
              topics::Topic<topics::TrajectorySetpoint>* trajectory = nullptr);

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
  // The stored mission (MISSION_COUNT / MISSION_ITEM_INT upload) and the item being flown.
  std::span<const MissionItem> mission() const { return {mission_.items.data(), mission_.count}; }
  uint16_t mission_current() const { return mission_.current; }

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
  bool handle_log(const mavlink::Frame& f);   // gcs_logs.cpp; false: not for us
  void on_log_data_request(const mavlink::LogRequestData& m);
  void on_log_erase();
  void pump_logs();
  // Offboard setpoints and takeoff (gcs_offboard.cpp), missions (gcs_mission.cpp).
  float link_param(const char* name, float fallback) const;
  bool handle_offboard(const mavlink::Frame& f);   // false: not its message
  bool handle_mission(const mavlink::Frame& f);
  uint8_t takeoff_command(const Command& c);
  const char* mode_entry_refusal(vehicle::Mode m);   // nullptr: the mode may be entered
  void update_offboard(uint64_t now_us);
  void update_mission(uint64_t now_us);
  void publish_target(const float (&pos)[3], const float (&vel)[3], float yaw);
  bool position_now(float (&pos)[3], float& yaw, float& height) const;   // false: no estimate
  void mission_ack(uint8_t sysid, uint8_t compid, uint8_t type);
  void mission_request(uint16_t seq);
  void mission_current_send();
  void start_item();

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
  topics::Topic<topics::TrajectorySetpoint>* trajectory_ = nullptr;
  struct Offboard {
    float pos[3]{}, vel[3]{};            // NaN position axis: velocity only
    float yaw = 0.0f, yaw_rate = 0.0f;
    uint64_t last_us = UINT64_MAX;       // the last accepted setpoint (UINT64_MAX: none)
    bool active = false;                 // offboard mode was flying at the last update
    bool holding = false;                // setpoints lost: holding at hold_pos
    bool landing = false;                // held of_land_t: landing asked
    float hold_pos[3]{};
    float hold_yaw = 0.0f;
    bool refusal_said = false;           // one STATUSTEXT per run of refusals
  } offboard_;
  struct Takeoff {
    float pos[3]{};
    float yaw = 0.0f;
    uint32_t arm_count = 0;              // the arming it was commanded in (later ones: no target)
  } takeoff_;
  struct Mission {
    std::array<MissionItem, kMissionMaxItems> items{};
    std::array<MissionItem, kMissionMaxItems> staged{};   // the upload in progress
    uint16_t count = 0;
    uint16_t current = 0;
    // Upload state.
    bool uploading = false;
    uint16_t upload_count = 0;
    uint16_t expected = 0;
    uint8_t peer_sys = 0, peer_comp = 0;
    uint64_t requested_us = 0;
    uint32_t retries = 0;
    // Flight state.
    bool flying = false;                 // mission mode was flying at the last update
    bool item_started = false;
    bool at_target = false;
    uint64_t at_target_us = 0;           // reached the item's target (its hold starts)
    float start_pos[3]{};                // where the item began (takeoff: its x, y)
    float start_yaw = 0.0f;
    bool land_asked = false;
    bool done = false;                   // past the last item: holding there
    uint64_t next_current_us = 0;
  } mission_;
  bool manual_refusal_said_ = false;     // one STATUSTEXT per run of refused MANUAL_CONTROLs
  uint64_t now_us_ = 0;                  // of the bytes being handled
  LogStore* logs_ = nullptr;
  struct LogTransfer {                   // the running list and data transfer (one of each)
    bool listing = false;
    uint16_t list_next = 0, list_last = 0;
    bool sending = false;
    uint16_t id = 0;
    uint32_t ofs = 0, end = 0;           // bytes [ofs, end) still to send
  };
  LogTransfer log_{};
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

// dronecan_node: the flight controller's DroneCAN node on one hal::CanBus. Receives RawIMU,
// MagneticFieldStrength2, range, flow, RCInput, ESC Status and BatteryInfo and exposes them as the hal sensor
// interfaces (with staleness and per-reason rejection counters); sends esc.RawCommand as the
// hal::EscOutput, and NodeStatus. Owns no thread, never blocks, never allocates: the board
// calls poll() (from one thread) with its clock's time.
#pragma once

#include <array>
#include <cstddef>
#include <cstdint>

#include "firmware/base/base.hpp"
#include "firmware/dronecan/dronecan.hpp"
#include "firmware/hal/hal.hpp"

namespace canopy::dronecan_node {

// ---- the bus contract (TEAM.md) ------------------------------------------------------------
inline constexpr uint8_t kFlightControllerNodeId = 1;
inline constexpr uint8_t kImuNodeId = 10;
inline constexpr uint8_t kMagNodeId = 11;
inline constexpr uint8_t kRangeNodeId = 12;
inline constexpr uint8_t kFlowNodeId = 13;
inline constexpr uint8_t kRcNodeId = 14;
inline constexpr uint8_t kFirstEscNodeId = 20;
inline constexpr std::size_t kMaxEsc = 8;

// RC channel map (1-based channel numbers as in TEAM.md; PWM microseconds).
inline constexpr std::size_t kRcRoll = 0, kRcPitch = 1, kRcThrottle = 2, kRcYaw = 3, kRcArm = 4,
                             kRcMode = 5;
inline constexpr std::size_t kRcMinChannels = 4;      // roll, pitch, throttle, yaw
inline constexpr float kRcCenterUs = 1500.0f;
inline constexpr float kRcHalfRangeUs = 500.0f;
inline constexpr float kRcMinUs = 1000.0f;
inline constexpr float kRcFullRangeUs = 1000.0f;
inline constexpr uint16_t kRcArmThresholdUs = 1500;   // > armed
inline constexpr uint16_t kRcValidMinUs = 800;        // outside -> rejected as out of range
inline constexpr uint16_t kRcValidMaxUs = 2200;
// Mode switch: 1000 rate, 1250 angle, 1500 alt hold, 1750 pos hold, 2000 autonomous;
// decided at the midpoints.
inline constexpr std::array<uint16_t, 4> kRcModeThresholdsUs{1125, 1375, 1625, 1875};

// Plausibility limits: a value beyond these is a broken sensor, dropped and counted.
inline constexpr float kMaxGyroRadS = 35.0f;          // ~2000 deg/s
inline constexpr float kMaxAccelMs2 = 160.0f;         // ~16 g
inline constexpr float kMaxFieldGauss = 16.0f;
inline constexpr float kMaxRangeM = 100.0f;
inline constexpr float kMaxFlowIntervalS = 1.0f;
inline constexpr float kMaxFlowIntegralRad = 10.0f;

// A sensor whose latest sample is older than this reads kFault.
inline constexpr uint64_t kImuStaleUs = 20'000;
inline constexpr uint64_t kMagStaleUs = 100'000;
inline constexpr uint64_t kRangeStaleUs = 200'000;
inline constexpr uint64_t kFlowStaleUs = 200'000;
inline constexpr uint64_t kRcStaleUs = 200'000;
inline constexpr uint64_t kEscStatusStaleUs = 200'000;
inline constexpr uint64_t kBatteryStaleUs = 5'000'000;   // the DSDL's slowest rate is 0.2 Hz
inline constexpr float kMaxBatteryV = 100.0f;             // 14S full is 61 V
inline constexpr uint8_t kMaxStateOfChargePct = 100;

inline constexpr uint64_t kNodeStatusPeriodUs = 1'000'000;   // 1 Hz
inline constexpr std::size_t kMaxFramesPerPoll = 64;
inline constexpr int16_t kRawCommandFull = 8191;             // int14 command for output 1.0
inline constexpr uint64_t kNeverUs = UINT64_MAX;

// Inputs the node decodes.
enum class Input : uint8_t { kImu, kMag, kRange, kFlow, kRc, kEscStatus, kBattery };
inline constexpr std::size_t kInputCount = 7;

// Why a decoded sample was dropped.
enum class Reject : uint8_t {
  kBadFrame,      // payload did not decode (length, array length, padding)
  kOutOfRange,    // a value outside its plausible range (or an ESC index we do not drive)
  kNotFinite,     // NaN or infinity
  kRxFailsafe,    // RC receiver flagged its own failsafe (or invalid quality)
};
inline constexpr std::size_t kRejectCount = 4;

enum class TxError : uint8_t { kBusy, kBadFrame, kFault, kEncode };
inline constexpr std::size_t kTxErrorCount = 4;

const char* to_string(Input i);
const char* to_string(Reject r);
const char* to_string(TxError e);

struct EscTelemetry {
  uint64_t received_us = kNeverUs;
  uint32_t error_count = 0;
  float voltage = 0.0f;
  float current = 0.0f;
  float temperature_k = 0.0f;
  int32_t rpm = 0;
  uint8_t power_rating_pct = 0;
};

struct RemoteNode {
  uint64_t last_seen_us = kNeverUs;
  uint32_t uptime_sec = 0;
  uint8_t health = 0;
  uint8_t mode = 0;
};

struct NodeStats {
  std::array<std::array<SaturatingCounter, kRejectCount>, kInputCount> rejected{};
  std::array<SaturatingCounter, kInputCount> accepted{};
  std::array<SaturatingCounter, kTxErrorCount> tx_errors{};
  SaturatingCounter ignored;         // known type we do not consume (e.g. another RawCommand)
  SaturatingCounter raw_commands_sent;
  SaturatingCounter node_status_sent;
  uint32_t rejected_count(Input i, Reject r) const {
    return rejected[static_cast<std::size_t>(i)][static_cast<std::size_t>(r)].value;
  }
  uint32_t accepted_count(Input i) const { return accepted[static_cast<std::size_t>(i)].value; }
};

// What one poll() saw.
struct PollResult {
  std::size_t frames = 0;          // frames taken off the bus
  bool imu_received = false;       // a RawIMU was accepted (poll stops right after it)
  uint64_t imu_timestamp_us = 0;   // its timestamp (board clock for lockstep)
  // Latest message timestamp seen in this poll (RawIMU or range Measurement; 0 if none): lets
  // a lockstep board keep time when RawIMU stops.
  uint64_t latest_timestamp_us = 0;
  // A RawIMU arrived and decoded but its sample was rejected (not finite / out of range): it
  // still closes the step under lockstep (poll stops after it), with this timestamp.
  bool imu_rejected = false;
  uint64_t rejected_imu_timestamp_us = 0;
};

struct NodeConfig {
  uint8_t node_id = kFlightControllerNodeId;
  uint8_t esc_count = 4;
  uint8_t priority_esc = dronecan::kPriorityHigh;
  uint8_t priority_status = dronecan::kPriorityLow;
};

class DroneCanNode {
 public:
  // The bus must outlive the node. Frames go out as CAN FD when bus.fd_enabled().
  explicit DroneCanNode(hal::CanBus& bus, const NodeConfig& config = NodeConfig{});
  DroneCanNode(const DroneCanNode&) = delete;
  DroneCanNode& operator=(const DroneCanNode&) = delete;

  // Takes up to kMaxFramesPerPoll frames off the bus and decodes them; stops right after a
  // RawIMU is accepted when stop_after_imu (lockstep: RawIMU closes a step). now_us is the
  // board clock; it stamps samples that carry no timestamp and drives staleness.
  PollResult poll(uint64_t now_us, bool stop_after_imu = true);
  // Offers one frame directly (what poll() does per frame). Returns true when it was a RawIMU.
  bool handle_frame(const hal::CanFrame& frame, uint64_t now_us);

  // Publishes NodeStatus when a period has passed since the last one (1 Hz), or at once when
  // health or mode changed since the last one (so peers see a failsafe without a 1 s delay).
  void publish_node_status_if_due(uint64_t now_us);
  // Publishes NodeStatus now (e.g. at start-up, so peers can wait for this node to appear).
  void publish_node_status();
  void set_health(uint8_t health, uint8_t mode) { health_ = health; mode_ = mode; }
  // Advances the time used for staleness and RawCommand stamps without polling.
  void set_time(uint64_t now_us) { now_us_ = now_us; }

  hal::Imu& imu() { return imu_; }
  hal::Magnetometer& magnetometer() { return mag_; }
  hal::RangeFinder& rangefinder() { return range_; }
  hal::OpticalFlow& optical_flow() { return flow_; }
  hal::PilotInput& pilot_input() { return rc_; }
  hal::BatteryMonitor& battery() { return battery_; }
  hal::EscOutput& esc_output() { return esc_; }

  const NodeStats& stats() const { return stats_; }
  const dronecan::RxStats& rx_stats() const { return rx_.stats(); }
  const EscTelemetry& esc_telemetry(std::size_t index) const;
  const RemoteNode& remote(uint8_t node_id) const;
  // Microseconds since an input last delivered an accepted sample (kNeverUs: never).
  uint64_t age_us(Input i) const;
  const NodeConfig& config() const { return config_; }
  // The last RawCommand values sent (for tests and the CLI).
  const dronecan::EscRawCommand& last_command() const { return last_cmd_; }

 private:
  template <typename S>
  struct Latest {
    S sample{};
    bool fresh = false;
    uint64_t received_us = kNeverUs;
  };
  template <typename S, typename Base, uint64_t kStaleUs>
  class Reader final : public Base {
   public:
    explicit Reader(DroneCanNode& node, Latest<S>& slot) : node_(node), slot_(slot) {}
    hal::ReadStatus read(S& out) override;

   private:
    DroneCanNode& node_;
    Latest<S>& slot_;
  };
  class Esc final : public hal::EscOutput {
   public:
    explicit Esc(DroneCanNode& node) : node_(node) {}
    void write(const hal::MotorCommand& cmd) override;

   private:
    DroneCanNode& node_;
  };

  void reject(Input i, Reject r);
  void accept(Input i) { stats_.accepted[static_cast<std::size_t>(i)].bump(); }
  bool on_raw_imu(const dronecan::Transfer& t);
  void on_mag(const dronecan::Transfer& t);
  void on_range(const dronecan::Transfer& t);
  void on_flow(const dronecan::Transfer& t);
  void on_rc(const dronecan::Transfer& t);
  void on_esc_status(const dronecan::Transfer& t);
  void on_battery_info(const dronecan::Transfer& t);
  void on_node_status(const dronecan::Transfer& t);
  void send_raw_command(const hal::MotorCommand& cmd);
  template <typename M>
  void send(const M& msg, uint8_t priority, dronecan::TransferIdCounter& tid);

  hal::CanBus& bus_;
  NodeConfig config_;
  dronecan::Wire wire_;
  dronecan::Reassembler rx_;
  uint64_t now_us_ = 0;

  Latest<hal::ImuSample> imu_slot_;
  Latest<hal::MagSample> mag_slot_;
  Latest<hal::RangeSample> range_slot_;
  Latest<hal::FlowSample> flow_slot_;
  Latest<hal::PilotSticks> rc_slot_;
  Latest<hal::BatterySample> battery_slot_;
  std::array<EscTelemetry, kMaxEsc> esc_telemetry_{};
  std::array<RemoteNode, dronecan::kMaxNodeId + 1> remotes_{};

  Reader<hal::ImuSample, hal::Imu, kImuStaleUs> imu_{*this, imu_slot_};
  Reader<hal::MagSample, hal::Magnetometer, kMagStaleUs> mag_{*this, mag_slot_};
  Reader<hal::RangeSample, hal::RangeFinder, kRangeStaleUs> range_{*this, range_slot_};
  Reader<hal::FlowSample, hal::OpticalFlow, kFlowStaleUs> flow_{*this, flow_slot_};
  Reader<hal::PilotSticks, hal::PilotInput, kRcStaleUs> rc_{*this, rc_slot_};
  Reader<hal::BatterySample, hal::BatteryMonitor, kBatteryStaleUs> battery_{*this, battery_slot_};
  Esc esc_{*this};

  dronecan::TransferIdCounter tid_raw_command_;
  dronecan::TransferIdCounter tid_node_status_;
  dronecan::EscRawCommand last_cmd_{};
  uint64_t last_status_us_ = kNeverUs;
  uint64_t latest_msg_timestamp_us_ = 0;
  uint64_t rejected_imu_timestamp_us_ = 0;   // set by on_raw_imu when it rejects a sample
  uint8_t health_ = dronecan::NodeStatus::kHealthOk;
  uint8_t published_health_ = dronecan::NodeStatus::kHealthOk;
  uint8_t published_mode_ = dronecan::NodeStatus::kModeOperational;
  uint8_t mode_ = dronecan::NodeStatus::kModeOperational;
  NodeStats stats_{};
};

// RC helpers (pure, exposed for tests): PWM us -> stick values; mode switch position.
float rc_centered(uint16_t us);      // 1000..2000 -> -1..1
float rc_throttle(uint16_t us);      // 1000..2000 -> 0..1
hal::ModeSwitch rc_mode(uint16_t us);
// Motor output 0..1 -> int14 RawCommand value (0..8191); NaN -> 0.
int16_t output_to_raw(float output);

}  // namespace canopy::dronecan_node

// dronecan: DroneCAN (UAVCAN v0) codec: CAN IDs, tail bytes, transfer CRC, float16, v0 bit
// packing, transfer encoding to classic / CAN FD frames, reassembly with per-reason fault
// counters, and typed encode/decode for the messages the Canopy bus carries.
// Never allocates, blocks, reads a clock or touches a bus: frames and time come in as arguments.
// Not interrupt safe (one Reassembler per receiving thread).
//
// Typical use (a node publishing and receiving; all storage fixed-size, caller-owned):
//   dc::TransferIdCounter imu_tid;                      // one per published type
//   std::array<hal::CanFrame, dc::kMaxFramesPerTransfer> frames;
//   auto n = dc::encode_message(imu, dc::kPriorityHigh, /*node*/ 10, imu_tid.next(),
//                               dc::Wire::kFd, now_us, frames);      // -> *n frames to send
//   dc::Reassembler rx;                                 // default table: kKnownTypes
//   dc::Transfer t;
//   if (rx.accept(frame, now_us, t) == dc::RxResult::kComplete &&
//       t.data_type_id == dc::RawImu::kDataTypeId) {
//     dc::RawImu m;
//     if (auto st = dc::decode_transfer(t, m); !st) { /* st.error(): code + type name */ }
//   }
//   rx.expire(now_us);  dc::format_stats(rx.stats(), line);   // CLI: per-reason counters
#pragma once

#include <array>
#include <cstddef>
#include <cstdint>
#include <span>
#include <variant>

#include "firmware/base/base.hpp"
#include "firmware/hal/hal.hpp"

namespace canopy::dronecan {

// ---- CAN identifier (29-bit extended) --------------------------------------------------------
inline constexpr uint8_t kMaxNodeId = 127;
inline constexpr uint8_t kMaxPriority = 31;
inline constexpr uint8_t kPriorityHigh = 8;     // libcanard's CANARD_TRANSFER_PRIORITY_HIGH
inline constexpr uint8_t kPriorityMedium = 16;
inline constexpr uint8_t kPriorityLow = 24;
inline constexpr uint8_t kTransferIdMask = 0x1F;  // 5-bit transfer ID, wraps 31 -> 0

struct CanId {
  uint8_t priority = kPriorityMedium;   // 0 (highest) .. 31
  uint16_t data_type_id = 0;            // message: 16 bits; service: 8 bits
  bool service = false;                 // bit 7
  bool request = false;                 // service only: bit 15
  uint8_t destination_node = 0;         // service only: bits 14..8
  uint8_t source_node = 0;              // bits 6..0 (0 = anonymous)
};

// Message frame ID. Preconditions (asserted): priority <= 31, source_node <= 127.
uint32_t make_message_id(uint8_t priority, uint16_t data_type_id, uint8_t source_node);
// Service frame ID (8-bit service type ID, request/response, destination).
uint32_t make_service_id(uint8_t priority, uint8_t service_type_id, bool request,
                         uint8_t destination_node, uint8_t source_node);
CanId parse_id(uint32_t id);

// ---- tail byte -----------------------------------------------------------------------------
struct Tail {
  bool start = false;       // bit 7
  bool end = false;         // bit 6
  bool toggle = false;      // bit 5
  uint8_t transfer_id = 0;  // bits 4..0
};
constexpr uint8_t make_tail(bool start, bool end, bool toggle, uint8_t transfer_id) {
  return static_cast<uint8_t>((start ? 0x80u : 0u) | (end ? 0x40u : 0u) | (toggle ? 0x20u : 0u) |
                              (transfer_id & kTransferIdMask));
}
constexpr Tail parse_tail(uint8_t b) {
  return Tail{(b & 0x80u) != 0, (b & 0x40u) != 0, (b & 0x20u) != 0,
              static_cast<uint8_t>(b & kTransferIdMask)};
}

// ---- CRC-16-CCITT (poly 0x1021, init 0xFFFF, not reflected) -------------------------------
inline constexpr uint16_t kCrcInit = 0xFFFF;
uint16_t crc16_add(uint16_t crc, std::span<const uint8_t> bytes);
uint16_t crc16_add_byte(uint16_t crc, uint8_t byte);
// Seeds with the 8 signature bytes, little-endian (what multi-frame transfers start from).
uint16_t crc16_add_signature(uint16_t crc, uint64_t data_type_signature);

// ---- float16 (IEEE 754 binary16) -----------------------------------------------------------
// Round to nearest, ties to even; overflow -> +-inf; NaN stays NaN (quiet); subnormals kept.
uint16_t float_to_half(float value);
float half_to_float(uint16_t half);
// DSDL "saturated float16": finite values beyond +-65504 become +-65504; inf/NaN pass through.
uint16_t float_to_half_saturated(float value);

// ---- CAN FD lengths ------------------------------------------------------------------------
// Valid CAN FD data lengths: 0..8, 12, 16, 20, 24, 32, 48, 64.
bool is_valid_fd_length(std::size_t len);
// Smallest valid FD length >= len (len <= 64; asserted).
std::size_t fd_round_up(std::size_t len);

// ---- v0 bit packing ------------------------------------------------------------------------
// UAVCAN v0 serialisation: fields back to back with no alignment; a value of n bits is split
// into little-endian bytes, each byte (the last one holding the n % 8 low bits) is written
// most-significant-bit first into the stream. So NodeStatus' uint2 health lands in bits 7..6 of
// byte 4. Writer/Reader check capacity; they never write or read outside their span.
class BitWriter {
 public:
  explicit BitWriter(std::span<uint8_t> out) : buf_(out) {}
  void put_uint(uint64_t value, unsigned bits);   // low `bits` bits of value (bits <= 64)
  void put_int(int64_t value, unsigned bits) { put_uint(static_cast<uint64_t>(value), bits); }
  void put_f16(float value) { put_uint(float_to_half_saturated(value), 16); }
  void put_f32(float value);
  void put_bool(bool b) { put_uint(b ? 1u : 0u, 1); }
  std::size_t bit_count() const { return bits_; }
  std::size_t byte_count() const { return (bits_ + 7) / 8; }
  bool overflow() const { return overflow_; }   // a put ran past the span (nothing written)

 private:
  void put8(uint8_t value, unsigned bits);
  std::span<uint8_t> buf_;
  std::size_t bits_ = 0;
  bool overflow_ = false;
};

class BitReader {
 public:
  explicit BitReader(std::span<const uint8_t> in) : buf_(in) {}
  uint64_t get_uint(unsigned bits);
  int64_t get_int(unsigned bits);                // sign-extended
  float get_f16() { return half_to_float(static_cast<uint16_t>(get_uint(16))); }
  float get_f32();
  bool get_bool() { return get_uint(1) != 0; }
  std::size_t bit_count() const { return bits_; }
  std::size_t bits_left() const { return buf_.size() * 8 - bits_; }
  bool underflow() const { return underflow_; }  // a get ran past the span (returned 0)

 private:
  uint8_t get8(unsigned bits);
  std::span<const uint8_t> buf_;
  std::size_t bits_ = 0;
  bool underflow_ = false;
};

// ---- transfers -----------------------------------------------------------------------------
// Classic CAN carries 7 payload bytes + tail per frame; CAN FD 63 + tail. In FD mode the tail
// array optimisation is off (dynamic arrays keep their length prefix) and short frames are
// zero-padded up to the next valid FD length with the tail byte last, as DroneCAN FD does;
// a multi-frame FD transfer's CRC covers that padding too.
enum class Wire : uint8_t { kClassic, kFd };

inline constexpr std::size_t kMaxPayload = 256;        // bytes, largest transfer we send/receive
inline constexpr std::size_t kClassicFramePayload = 7;
inline constexpr std::size_t kFdFramePayload = 63;
inline constexpr std::size_t kCrcBytes = 2;
inline constexpr std::size_t kMaxFdPadding = 15;       // 49 -> 64 is the widest DLC gap

// Frames needed to carry `payload_len` bytes.
std::size_t frames_needed(std::size_t payload_len, Wire wire);
inline constexpr std::size_t kMaxFramesPerTransfer =
    (kMaxPayload + kCrcBytes + kClassicFramePayload - 1) / kClassicFramePayload;

struct TransferHeader {
  uint8_t priority = kPriorityMedium;
  uint16_t data_type_id = 0;
  uint64_t data_type_signature = 0;
  uint8_t source_node = 0;
  uint8_t transfer_id = 0;     // low 5 bits used
};

enum class EncodeError : uint8_t {
  kPayloadTooLong,      // > kMaxPayload
  kOutputTooSmall,      // out has fewer than frames_needed() frames
  kBadHeader,           // priority > 31 or node id > 127
};
const char* encode_error_name(EncodeError e);

// Splits a payload into frames (timestamp_us copied into each). Returns the frame count.
Expected<std::size_t, EncodeError> encode_transfer(const TransferHeader& header,
                                                   std::span<const uint8_t> payload, Wire wire,
                                                   uint64_t timestamp_us,
                                                   std::span<hal::CanFrame> out);

// A per-(type) transfer ID that wraps 31 -> 0, as each publisher needs.
struct TransferIdCounter {
  uint8_t value = 0;
  uint8_t next() {
    const uint8_t v = value;
    value = static_cast<uint8_t>((value + 1u) & kTransferIdMask);
    return v;
  }
};

// ---- reassembly ----------------------------------------------------------------------------
// Why a frame was rejected. Each has a saturating counter in RxStats.
enum class RxError : uint8_t {
  kBadTail,             // empty frame, or a frame continuing a transfer that never started
  kToggleError,         // toggle bit did not alternate
  kTransferIdMismatch,  // continuation frame carries another transfer ID
  kCrcMismatch,
  kWrongLength,         // classic > 8 bytes, invalid FD length, short middle frame, too long
  kUnknownType,         // data type ID not in the table (or a service frame)
  kTimeout,             // transfer abandoned: next frame came too late
  kNoFreeSlot,          // multi-frame start with every slot busy
  kInterrupted,         // a new start frame arrived before the previous transfer ended
  kCount
};
const char* rx_error_name(RxError e);

struct RxStats {
  SaturatingCounter frames;                  // every frame offered
  SaturatingCounter transfers;               // completed transfers
  SaturatingCounter multi_frame_transfers;   // of which multi-frame
  std::array<SaturatingCounter, static_cast<std::size_t>(RxError::kCount)> rejected{};
  uint32_t count(RxError e) const { return rejected[static_cast<std::size_t>(e)].value; }
  uint32_t total_rejected() const;
};
// Writes "frames N transfers N multi N | bad_tail N toggle N ..." into out (NUL-terminated,
// truncated to fit); returns the characters written, without the NUL.
std::size_t format_stats(const RxStats& stats, std::span<char> out);

struct TypeInfo {
  uint16_t data_type_id;
  uint64_t signature;
  const char* name;
};

struct Transfer {
  uint64_t timestamp_us = 0;      // of the first frame
  uint16_t data_type_id = 0;
  uint8_t source_node = 0;
  uint8_t priority = 0;
  uint8_t transfer_id = 0;
  bool fd = false;                // arrived in CAN FD frames (decode with Wire::kFd)
  std::span<const uint8_t> payload;  // valid until the next accept()
  Wire wire() const { return fd ? Wire::kFd : Wire::kClassic; }
};

enum class RxResult : uint8_t { kComplete, kInProgress, kRejected };

inline constexpr std::size_t kReassemblySlots = 16;
inline constexpr uint64_t kDefaultTransferTimeoutUs = 100'000;  // 100 ms

class Reassembler {
 public:
  // types must outlive the reassembler. Default: every type this header knows (kKnownTypes).
  Reassembler();
  explicit Reassembler(std::span<const TypeInfo> types);

  void set_transfer_timeout_us(uint64_t timeout_us) { timeout_us_ = timeout_us; }
  // Offers one frame received at now_us. kComplete: `out` holds the transfer.
  // kRejected: last_error() says why (and the counter was bumped).
  RxResult accept(const hal::CanFrame& frame, uint64_t now_us, Transfer& out);
  // Frees slots whose transfer has gone quiet for longer than the timeout (counted as kTimeout).
  void expire(uint64_t now_us);
  void reset();

  RxError last_error() const { return last_error_; }
  const RxStats& stats() const { return stats_; }
  std::size_t busy_slots() const;

 private:
  struct Slot {
    bool busy = false;
    uint8_t source_node = 0;
    uint16_t data_type_id = 0;
    uint8_t transfer_id = 0;
    uint8_t priority = 0;
    bool next_toggle = false;
    bool fd = false;
    uint16_t crc_expected = 0;
    uint16_t crc_running = 0;
    uint64_t first_frame_us = 0;
    uint64_t last_frame_us = 0;
    std::size_t len = 0;
    std::array<uint8_t, kMaxPayload> data{};
  };
  RxResult reject(RxError e);
  const TypeInfo* find_type(uint16_t dtid) const;

  std::span<const TypeInfo> types_;
  uint64_t timeout_us_ = kDefaultTransferTimeoutUs;
  std::array<Slot, kReassemblySlots> slots_{};
  std::array<uint8_t, kFdFramePayload> single_{};
  RxStats stats_{};
  RxError last_error_ = RxError::kBadTail;
};

// ---- typed messages ------------------------------------------------------------------------
// Field names and bit widths follow the DSDL in github.com/dronecan/DSDL (commit b4653c7):
// uavcan/equipment/ahrs/1003.RawIMU.uavcan, .../1002.MagneticFieldStrength2.uavcan,
// uavcan/equipment/esc/1030.RawCommand.uavcan, .../1034.Status.uavcan,
// uavcan/protocol/341.NodeStatus.uavcan, uavcan/equipment/range_sensor/1050.Measurement.uavcan,
// com/hex/equipment/flow/20200.Measurement.uavcan, dronecan/sensors/rc/1140.RCInput.uavcan,
// uavcan/equipment/power/1092.BatteryInfo.uavcan.
// Signatures are the UAVCAN v0 data type signatures (CRC-64-WE of the normalised definition,
// extended with nested types); tests/unit/dronecan recomputes every one from those DSDL files.
// RCInput's 0x771555E596AAB4CF also appears in libcanard-generated dronecan headers.

enum class DecodeErrorCode : uint8_t {
  kTooShort,         // fewer bytes than the fields need
  kTooLong,          // bytes left over (beyond FD padding)
  kArrayTooLong,     // dynamic array length prefix beyond its DSDL maximum
  kNonZeroPadding,   // FD padding bytes not zero
  kUnknownType,      // decode_any: data type ID not in kKnownTypes
};
struct DecodeError {
  DecodeErrorCode code = DecodeErrorCode::kTooShort;
  const char* type_name = "";      // e.g. "uavcan.equipment.ahrs.RawIMU"
  std::size_t got_bytes = 0;
};
const char* decode_error_name(DecodeErrorCode c);

struct RawImu {
  static constexpr uint16_t kDataTypeId = 1003;
  static constexpr uint64_t kSignature = 0x8280632C40E574B5ULL;
  static constexpr const char* kName = "uavcan.equipment.ahrs.RawIMU";
  static constexpr std::size_t kMaxCovariance = 36;
  static constexpr std::size_t kMaxBytes = 120;
  uint64_t timestamp_us = 0;                 // uavcan.Timestamp, truncated uint56
  float integration_interval_s = 0.0f;
  std::array<float, 3> rate_gyro_latest{};   // rad/s, f16
  std::array<float, 3> rate_gyro_integral{}; // rad, f32
  std::array<float, 3> accelerometer_latest{};   // m/s^2, f16
  std::array<float, 3> accelerometer_integral{}; // m/s, f32
  uint8_t covariance_len = 0;
  std::array<float, kMaxCovariance> covariance{};
};

struct MagneticFieldStrength2 {
  static constexpr uint16_t kDataTypeId = 1002;
  static constexpr uint64_t kSignature = 0xB6AC0C442430297EULL;
  static constexpr const char* kName = "uavcan.equipment.ahrs.MagneticFieldStrength2";
  static constexpr std::size_t kMaxCovariance = 9;
  static constexpr std::size_t kMaxBytes = 26;
  uint8_t sensor_id = 0;
  std::array<float, 3> magnetic_field_ga{};
  uint8_t covariance_len = 0;
  std::array<float, kMaxCovariance> covariance{};
};

struct EscRawCommand {
  static constexpr uint16_t kDataTypeId = 1030;
  static constexpr uint64_t kSignature = 0x217F5C87D7EC951DULL;
  static constexpr const char* kName = "uavcan.equipment.esc.RawCommand";
  static constexpr std::size_t kMaxEsc = 20;
  static constexpr int16_t kMin = -8192;
  static constexpr int16_t kMax = 8191;
  static constexpr std::size_t kMaxBytes = 36;
  uint8_t count = 0;
  std::array<int16_t, kMaxEsc> cmd{};        // int14, saturated on encode (DSDL cast mode)
};

struct EscStatus {
  static constexpr uint16_t kDataTypeId = 1034;
  static constexpr uint64_t kSignature = 0xA9AF28AEA2FBB254ULL;
  static constexpr const char* kName = "uavcan.equipment.esc.Status";
  static constexpr std::size_t kMaxBytes = 14;
  uint32_t error_count = 0;
  float voltage = 0.0f;          // V
  float current = 0.0f;          // A
  float temperature = 0.0f;      // K
  int32_t rpm = 0;               // int18
  uint8_t power_rating_pct = 0;  // uint7
  uint8_t esc_index = 0;         // uint5
};

struct NodeStatus {
  static constexpr uint16_t kDataTypeId = 341;
  static constexpr uint64_t kSignature = 0x0F0868D0C1A7C6F1ULL;
  static constexpr const char* kName = "uavcan.protocol.NodeStatus";
  static constexpr std::size_t kMaxBytes = 7;
  static constexpr uint8_t kHealthOk = 0, kHealthWarning = 1, kHealthError = 2,
                           kHealthCritical = 3;
  static constexpr uint8_t kModeOperational = 0, kModeInitialization = 1, kModeMaintenance = 2,
                           kModeSoftwareUpdate = 3, kModeOffline = 7;
  uint32_t uptime_sec = 0;
  uint8_t health = kHealthOk;      // uint2
  uint8_t mode = kModeOperational; // uint3
  uint8_t sub_mode = 0;            // uint3
  uint16_t vendor_specific_status_code = 0;
};

struct RangeMeasurement {
  static constexpr uint16_t kDataTypeId = 1050;
  static constexpr uint64_t kSignature = 0x68FFFE70FC771952ULL;
  static constexpr const char* kName = "uavcan.equipment.range_sensor.Measurement";
  static constexpr std::size_t kMaxBytes = 15;
  static constexpr uint8_t kSensorUndefined = 0, kSensorSonar = 1, kSensorLidar = 2,
                           kSensorRadar = 3;
  static constexpr uint8_t kReadingUndefined = 0, kReadingValid = 1, kReadingTooClose = 2,
                           kReadingTooFar = 3;
  uint64_t timestamp_us = 0;
  uint8_t sensor_id = 0;
  std::array<int8_t, 3> fixed_axis_roll_pitch_yaw{};  // int5, units of pi/12 (CoarseOrientation)
  bool orientation_defined = false;
  float field_of_view = 0.0f;  // rad
  uint8_t sensor_type = kSensorUndefined;   // uint5
  uint8_t reading_type = kReadingUndefined; // uint3
  float range = 0.0f;          // m
};

struct FlowMeasurement {
  static constexpr uint16_t kDataTypeId = 20200;
  static constexpr uint64_t kSignature = 0x6A908866BCB49C18ULL;
  static constexpr const char* kName = "com.hex.equipment.flow.Measurement";
  static constexpr std::size_t kMaxBytes = 21;
  float integration_interval = 0.0f;     // s
  std::array<float, 2> rate_gyro_integral{};   // rad
  std::array<float, 2> flow_integral{};        // rad
  uint8_t quality = 0;
};

struct RcInput {
  static constexpr uint16_t kDataTypeId = 1140;
  static constexpr uint64_t kSignature = 0x771555E596AAB4CFULL;
  static constexpr const char* kName = "dronecan.sensors.rc.RCInput";
  static constexpr std::size_t kMaxChannels = 32;
  static constexpr std::size_t kMaxBytes = 53;
  static constexpr uint16_t kStatusQualityValid = 1, kStatusFailsafe = 2;
  uint16_t status = 0;
  uint8_t quality = 0;
  uint8_t id = 0;                  // uint4
  uint8_t count = 0;
  std::array<uint16_t, kMaxChannels> rcin{};   // uint12, PWM microseconds
};

// A battery monitor's report (the DSDL suggests 0.2-1 Hz; the SITL pack publishes at 10 Hz).
// NaN is allowed in the float16 fields the sender does not know.
struct BatteryInfo {
  static constexpr uint16_t kDataTypeId = 1092;
  static constexpr uint64_t kSignature = 0x249C26548A711966ULL;
  static constexpr const char* kName = "uavcan.equipment.power.BatteryInfo";
  static constexpr std::size_t kMaxModelName = 31;   // uint8[<32]
  static constexpr std::size_t kMaxBytes = 55;       // 23 fixed + 5-bit FD prefix + 31 name bytes
  static constexpr uint16_t kFlagInUse = 1, kFlagCharging = 2, kFlagCharged = 4, kFlagTempHot = 8,
                            kFlagTempCold = 16, kFlagOverload = 32, kFlagBadBattery = 64,
                            kFlagNeedService = 128, kFlagBmsError = 256;
  static constexpr uint8_t kStateOfHealthUnknown = 127;
  float temperature = 0.0f;               // K
  float voltage = 0.0f;                   // V
  float current = 0.0f;                   // A
  float average_power_10sec = 0.0f;       // W
  float remaining_capacity_wh = 0.0f;     // Wh
  float full_charge_capacity_wh = 0.0f;   // Wh
  float hours_to_full_charge = 0.0f;      // h
  uint16_t status_flags = 0;              // uint11
  uint8_t state_of_health_pct = kStateOfHealthUnknown;   // uint7
  uint8_t state_of_charge_pct = 0;        // uint7, 0..100
  uint8_t state_of_charge_pct_stdev = 0;  // uint7
  uint8_t battery_id = 0;
  uint32_t model_instance_id = 0;
  uint8_t model_name_len = 0;
  std::array<uint8_t, kMaxModelName> model_name{};
};

// Every type above, for the Reassembler's table and tools.
extern const std::array<TypeInfo, 9> kKnownTypes;
const TypeInfo* find_known_type(uint16_t data_type_id);

// encode(msg, out, wire) -> bytes written (out must hold M::kMaxBytes; asserted).
// decode(bytes, wire, msg) -> Status naming the type and the fault.
std::size_t encode(const RawImu& m, std::span<uint8_t> out, Wire wire);
std::size_t encode(const MagneticFieldStrength2& m, std::span<uint8_t> out, Wire wire);
std::size_t encode(const EscRawCommand& m, std::span<uint8_t> out, Wire wire);
std::size_t encode(const EscStatus& m, std::span<uint8_t> out, Wire wire);
std::size_t encode(const NodeStatus& m, std::span<uint8_t> out, Wire wire);
std::size_t encode(const RangeMeasurement& m, std::span<uint8_t> out, Wire wire);
std::size_t encode(const FlowMeasurement& m, std::span<uint8_t> out, Wire wire);
std::size_t encode(const RcInput& m, std::span<uint8_t> out, Wire wire);
std::size_t encode(const BatteryInfo& m, std::span<uint8_t> out, Wire wire);

Status<DecodeError> decode(std::span<const uint8_t> in, Wire wire, RawImu& m);
Status<DecodeError> decode(std::span<const uint8_t> in, Wire wire, MagneticFieldStrength2& m);
Status<DecodeError> decode(std::span<const uint8_t> in, Wire wire, EscRawCommand& m);
Status<DecodeError> decode(std::span<const uint8_t> in, Wire wire, EscStatus& m);
Status<DecodeError> decode(std::span<const uint8_t> in, Wire wire, NodeStatus& m);
Status<DecodeError> decode(std::span<const uint8_t> in, Wire wire, RangeMeasurement& m);
Status<DecodeError> decode(std::span<const uint8_t> in, Wire wire, FlowMeasurement& m);
Status<DecodeError> decode(std::span<const uint8_t> in, Wire wire, RcInput& m);
Status<DecodeError> decode(std::span<const uint8_t> in, Wire wire, BatteryInfo& m);

// Serialise a message and split it into frames in one call.
template <typename M>
Expected<std::size_t, EncodeError> encode_message(const M& msg, uint8_t priority,
                                                  uint8_t source_node, uint8_t transfer_id,
                                                  Wire wire, uint64_t timestamp_us,
                                                  std::span<hal::CanFrame> out) {
  std::array<uint8_t, M::kMaxBytes> buf{};
  const std::size_t n = encode(msg, buf, wire);
  const TransferHeader h{priority, M::kDataTypeId, M::kSignature, source_node, transfer_id};
  return encode_transfer(h, std::span<const uint8_t>(buf.data(), n), wire, timestamp_us, out);
}

// Any known message, for code that handles whatever arrives (tools, the simulator's ESC node,
// the firmware's sensor side). std::monostate only before a successful decode.
using AnyMessage = std::variant<std::monostate, RawImu, MagneticFieldStrength2, EscRawCommand, EscStatus,
                                NodeStatus, RangeMeasurement, FlowMeasurement, RcInput, BatteryInfo>;
// Decodes a completed transfer by its data type ID; kUnknownType for others.
Status<DecodeError> decode_any(const Transfer& t, AnyMessage& out);

// Decode a completed transfer as M (the caller checked transfer.data_type_id == M::kDataTypeId).
template <typename M>
Status<DecodeError> decode_transfer(const Transfer& t, M& msg) {
  return decode(t.payload, t.wire(), msg);
}

}  // namespace canopy::dronecan

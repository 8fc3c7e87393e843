// mavlink: MAVLink v2 codec: framing (v2 send, v1 and v2 receive), CRC-16/MCRF4XX with each
// message's CRC_EXTRA, payload truncation on send and zero-extension on receive, a byte-at-a-time
// parser that resynchronises after garbage and counts every drop by reason, optional v2 signing
// (SHA-256, written here), and table-driven packers for the common.xml messages Canopy speaks.
// Never allocates, blocks, reads a clock or touches a port: bytes and time come in as arguments.
// Not interrupt safe (one Parser per receiving link, one Signer per sending link).
//
// Typical use (all storage fixed-size and caller-owned):
//   mav::Heartbeat hb{};  hb.type = mav::kMavTypeQuadrotor;  ...
//   std::array<uint8_t, mav::kMaxFrameLen> out;
//   auto n = mav::encode(hb, {seq++, /*sysid*/ 1, /*compid*/ 1}, out);     // -> *n bytes to send
//   mav::Parser rx;                        // rx.set_signing(&key_state) to require signatures
//   rx.feed(bytes, [](const mav::Frame& f) {
//     mav::CommandLong cmd;
//     if (f.msgid == mav::CommandLong::kId && mav::decode(f, cmd)) { /* ... */ }
//   });
//   rx.flush();                            // end of a datagram: a partial frame is "truncated"
//   rx.stats().dropped[size_t(mav::Drop::kBadCrc)]  // per-reason counters for the CLI
#pragma once

#include <array>
#include <bit>
#include <cstddef>
#include <cstdint>
#include <span>
#include <type_traits>

#include "firmware/base/base.hpp"

namespace canopy::mavlink {

static_assert(std::endian::native == std::endian::little,
              "packers copy fields as they lie in memory: MAVLink is little-endian on the wire");

// ---- frame layout ----------------------------------------------------------------------------
inline constexpr uint8_t kStxV2 = 0xFD;
inline constexpr uint8_t kStxV1 = 0xFE;
inline constexpr std::size_t kHeaderLenV2 = 10;        // STX len incompat compat seq sys comp id[3]
inline constexpr std::size_t kHeaderLenV1 = 6;         // STX len seq sys comp id
inline constexpr std::size_t kChecksumLen = 2;
inline constexpr std::size_t kSignatureLen = 13;       // link id, 48-bit timestamp, 48-bit signature
inline constexpr std::size_t kMaxPayloadLen = 255;
inline constexpr std::size_t kMaxFrameLen = kHeaderLenV2 + kMaxPayloadLen + kChecksumLen + kSignatureLen;
inline constexpr uint8_t kIncompatSigned = 0x01;      // MAVLINK_IFLAG_SIGNED: the only flag defined
inline constexpr uint32_t kMaxMessageId = 0xFFFFFF;   // 24 bits on the wire (v1: 8 bits)

// ---- CRC-16/MCRF4XX (the "X.25" CRC of the MAVLink spec): poly 0x1021 reflected, init 0xFFFF --
inline constexpr uint16_t kCrcInit = 0xFFFF;
constexpr uint16_t crc_accumulate(uint16_t crc, uint8_t byte) {
  uint8_t t = static_cast<uint8_t>(byte ^ static_cast<uint8_t>(crc & 0xFFu));
  t = static_cast<uint8_t>(t ^ static_cast<uint8_t>(t << 4));
  return static_cast<uint16_t>((crc >> 8) ^ (static_cast<uint16_t>(t) << 8) ^
                               (static_cast<uint16_t>(t) << 3) ^ (t >> 4));
}
constexpr uint16_t crc_accumulate(uint16_t crc, std::span<const uint8_t> bytes) {
  for (uint8_t b : bytes) crc = crc_accumulate(crc, b);
  return crc;
}
constexpr uint16_t crc_accumulate(uint16_t crc, const char* text) {  // NUL-terminated, bounded
  for (std::size_t i = 0; i < kMaxPayloadLen && text[i] != '\0'; ++i)
    crc = crc_accumulate(crc, static_cast<uint8_t>(text[i]));
  return crc;
}

// ---- message descriptors ---------------------------------------------------------------------
// A message is a plain struct whose members carry the common.xml field names in the XML's order,
// plus a Traits<> specialisation listing them (CANOPY_MAVLINK_FIELD). The wire order (fields
// sorted by element size, largest first, stable; extension fields after, unsorted), the offsets,
// the minimum/maximum payload length and CRC_EXTRA are all computed from that list at compile time.
enum class WireType : uint8_t { kU8, kI8, kU16, kI16, kU32, kI32, kU64, kI64, kFloat, kDouble, kChar };

constexpr uint8_t wire_size(WireType t) {
  switch (t) {
    case WireType::kU8: case WireType::kI8: case WireType::kChar: return 1;
    case WireType::kU16: case WireType::kI16: return 2;
    case WireType::kU32: case WireType::kI32: case WireType::kFloat: return 4;
    case WireType::kU64: case WireType::kI64: case WireType::kDouble: return 8;
  }
  return 0;
}
// The C type names the CRC_EXTRA algorithm hashes (mavlink_version's uint8_t_mavlink_version
// hashes as "uint8_t").
constexpr const char* wire_type_name(WireType t) {
  switch (t) {
    case WireType::kU8: return "uint8_t";
    case WireType::kI8: return "int8_t";
    case WireType::kU16: return "uint16_t";
    case WireType::kI16: return "int16_t";
    case WireType::kU32: return "uint32_t";
    case WireType::kI32: return "int32_t";
    case WireType::kU64: return "uint64_t";
    case WireType::kI64: return "int64_t";
    case WireType::kFloat: return "float";
    case WireType::kDouble: return "double";
    case WireType::kChar: return "char";
  }
  return "";
}

template <typename T>
constexpr WireType wire_type_of() {
  using E = std::remove_all_extents_t<T>;
  if constexpr (std::is_same_v<E, uint8_t>) return WireType::kU8;
  else if constexpr (std::is_same_v<E, int8_t>) return WireType::kI8;
  else if constexpr (std::is_same_v<E, uint16_t>) return WireType::kU16;
  else if constexpr (std::is_same_v<E, int16_t>) return WireType::kI16;
  else if constexpr (std::is_same_v<E, uint32_t>) return WireType::kU32;
  else if constexpr (std::is_same_v<E, int32_t>) return WireType::kI32;
  else if constexpr (std::is_same_v<E, uint64_t>) return WireType::kU64;
  else if constexpr (std::is_same_v<E, int64_t>) return WireType::kI64;
  else if constexpr (std::is_same_v<E, float>) return WireType::kFloat;
  else if constexpr (std::is_same_v<E, double>) return WireType::kDouble;
  else {
    static_assert(std::is_same_v<E, char>, "MAVLink fields are fixed-width integers, float, double or char");
    return WireType::kChar;
  }
}

struct FieldDef {
  const char* name;       // the common.xml field name
  WireType type;
  uint8_t count;          // array length; 1 for a scalar
  bool extension;         // after <extensions/>: not reordered, not in CRC_EXTRA
  uint16_t offset;        // offsetof(Struct, member)
};

// One member of a message struct: name, type and array length taken from the member itself.
#define CANOPY_MAVLINK_FIELD_(Struct, member, ext)                                          \
  ::canopy::mavlink::FieldDef {                                                            \
    #member, ::canopy::mavlink::wire_type_of<decltype(Struct::member)>(),                  \
        static_cast<uint8_t>(sizeof(Struct::member) /                                      \
                             sizeof(std::remove_all_extents_t<decltype(Struct::member)>)), \
        ext, static_cast<uint16_t>(offsetof(Struct, member))                               \
  }
#define CANOPY_MAVLINK_FIELD(Struct, member) CANOPY_MAVLINK_FIELD_(Struct, member, false)
#define CANOPY_MAVLINK_EXT(Struct, member) CANOPY_MAVLINK_FIELD_(Struct, member, true)

inline constexpr std::size_t kMaxFields = 24;   // RC_CHANNELS has the most here (21)

struct MessageInfo {
  uint32_t id = 0;
  const char* name = "";
  const FieldDef* fields = nullptr;            // in XML order
  uint8_t field_count = 0;
  uint8_t min_len = 0;                         // payload length without extensions (v1 length)
  uint8_t max_len = 0;                         // with every extension field
  uint8_t crc_extra = 0;
  uint16_t struct_size = 0;
  std::array<uint8_t, kMaxFields> wire_order{};    // wire position -> index into fields
  std::array<uint8_t, kMaxFields> wire_offset{};   // by field index: offset in the payload
};

// The spec's algorithm (mavgen's mavparse): CRC over "NAME " then, for each base field in wire
// order, "type name " and, for arrays, the array length as one byte; CRC_EXTRA = low ^ high byte.
constexpr MessageInfo make_message_info(uint32_t id, const char* name, const FieldDef* fields,
                                        std::size_t count, std::size_t struct_size) {
  MessageInfo m{};
  m.id = id;
  m.name = name;
  m.fields = fields;
  m.field_count = static_cast<uint8_t>(count);
  m.struct_size = static_cast<uint16_t>(struct_size);
  std::size_t pos = 0;
  for (uint8_t size : {uint8_t{8}, uint8_t{4}, uint8_t{2}, uint8_t{1}}) {
    for (std::size_t i = 0; i < count; ++i) {
      if (!fields[i].extension && wire_size(fields[i].type) == size) m.wire_order[pos++] = static_cast<uint8_t>(i);
    }
  }
  for (std::size_t i = 0; i < count; ++i) {
    if (fields[i].extension) m.wire_order[pos++] = static_cast<uint8_t>(i);
  }
  std::size_t offset = 0;
  uint16_t crc = crc_accumulate(kCrcInit, name);
  crc = crc_accumulate(crc, static_cast<uint8_t>(' '));
  for (std::size_t p = 0; p < count; ++p) {
    const FieldDef& f = fields[m.wire_order[p]];
    m.wire_offset[m.wire_order[p]] = static_cast<uint8_t>(offset);
    offset += static_cast<std::size_t>(wire_size(f.type)) * f.count;
    if (f.extension) continue;
    m.min_len = static_cast<uint8_t>(offset);
    crc = crc_accumulate(crc, wire_type_name(f.type));
    crc = crc_accumulate(crc, static_cast<uint8_t>(' '));
    crc = crc_accumulate(crc, f.name);
    crc = crc_accumulate(crc, static_cast<uint8_t>(' '));
    if (f.count > 1) crc = crc_accumulate(crc, f.count);
  }
  m.max_len = static_cast<uint8_t>(offset);
  m.crc_extra = static_cast<uint8_t>((crc & 0xFFu) ^ (crc >> 8));
  return m;
}

// Specialised once per message struct (below): Traits<M>::info is its MessageInfo.
template <typename M>
struct Traits;

#define CANOPY_MAVLINK_MESSAGE(Struct, NAME, ...)                                               \
  template <>                                                                                  \
  struct Traits<Struct> {                                                                      \
    static constexpr FieldDef fields[] = {__VA_ARGS__};                                        \
    static constexpr MessageInfo info = make_message_info(                                     \
        Struct::kId, NAME, fields, sizeof fields / sizeof fields[0], sizeof(Struct));          \
    static_assert(sizeof fields / sizeof fields[0] <= kMaxFields, "raise kMaxFields");         \
    static_assert(info.max_len <= kMaxPayloadLen, "payload longer than a frame can carry");     \
  }

// ---- enums and flags Canopy uses (values from common.xml / minimal.xml) ----------------------
inline constexpr uint8_t kMavTypeGcs = 6;               // MAV_TYPE_GCS
inline constexpr uint8_t kMavTypeQuadrotor = 2;         // MAV_TYPE_QUADROTOR
inline constexpr uint8_t kMavAutopilotGeneric = 0;      // MAV_AUTOPILOT_GENERIC
inline constexpr uint8_t kMavAutopilotInvalid = 8;      // MAV_AUTOPILOT_INVALID (ground stations)
inline constexpr uint8_t kMavlinkVersion = 3;           // HEARTBEAT.mavlink_version (minimal.xml)
inline constexpr uint8_t kModeFlagCustomModeEnabled = 1;   // MAV_MODE_FLAG_CUSTOM_MODE_ENABLED
inline constexpr uint8_t kModeFlagSafetyArmed = 128;       // MAV_MODE_FLAG_SAFETY_ARMED
inline constexpr uint8_t kMavStateStandby = 3;          // MAV_STATE_STANDBY
inline constexpr uint8_t kMavStateActive = 4;           // MAV_STATE_ACTIVE
inline constexpr uint8_t kParamTypeUint8 = 1, kParamTypeInt32 = 6, kParamTypeReal32 = 9;  // MAV_PARAM_TYPE
inline constexpr uint8_t kResultAccepted = 0, kResultDenied = 2, kResultUnsupported = 3,
                         kResultFailed = 4;             // MAV_RESULT
inline constexpr uint8_t kSeverityError = 3, kSeverityWarning = 4, kSeverityInfo = 6;  // MAV_SEVERITY
inline constexpr uint8_t kLandedOnGround = 1, kLandedInAir = 2;  // MAV_LANDED_STATE
inline constexpr uint8_t kFrameLocalNed = 1;            // MAV_FRAME_LOCAL_NED
inline constexpr std::size_t kParamIdLen = 16;          // PARAM_*.param_id, not NUL-terminated at 16
inline constexpr std::size_t kStatusTextLen = 50;

// ---- the messages (fields in common.xml order; units as the XML says) -------------------------
struct Heartbeat {
  static constexpr uint32_t kId = 0;
  uint8_t type;             // MAV_TYPE
  uint8_t autopilot;        // MAV_AUTOPILOT
  uint8_t base_mode;        // MAV_MODE_FLAG bits
  uint32_t custom_mode;
  uint8_t system_status;    // MAV_STATE
  uint8_t mavlink_version;
};
CANOPY_MAVLINK_MESSAGE(Heartbeat, "HEARTBEAT", CANOPY_MAVLINK_FIELD(Heartbeat, type),
                       CANOPY_MAVLINK_FIELD(Heartbeat, autopilot), CANOPY_MAVLINK_FIELD(Heartbeat, base_mode),
                       CANOPY_MAVLINK_FIELD(Heartbeat, custom_mode), CANOPY_MAVLINK_FIELD(Heartbeat, system_status),
                       CANOPY_MAVLINK_FIELD(Heartbeat, mavlink_version));

struct SysStatus {
  static constexpr uint32_t kId = 1;
  uint32_t onboard_control_sensors_present, onboard_control_sensors_enabled, onboard_control_sensors_health;
  uint16_t load;              // d%
  uint16_t voltage_battery;   // mV
  int16_t current_battery;    // cA, -1: unknown
  int8_t battery_remaining;   // %, -1: unknown
  uint16_t drop_rate_comm, errors_comm, errors_count1, errors_count2, errors_count3, errors_count4;
  uint32_t onboard_control_sensors_present_extended, onboard_control_sensors_enabled_extended,
      onboard_control_sensors_health_extended;
};
#define F_(m) CANOPY_MAVLINK_FIELD(SysStatus, m)
#define E_(m) CANOPY_MAVLINK_EXT(SysStatus, m)
CANOPY_MAVLINK_MESSAGE(SysStatus, "SYS_STATUS", F_(onboard_control_sensors_present),
                       F_(onboard_control_sensors_enabled), F_(onboard_control_sensors_health), F_(load),
                       F_(voltage_battery), F_(current_battery), F_(battery_remaining), F_(drop_rate_comm),
                       F_(errors_comm), F_(errors_count1), F_(errors_count2), F_(errors_count3), F_(errors_count4),
                       E_(onboard_control_sensors_present_extended), E_(onboard_control_sensors_enabled_extended),
                       E_(onboard_control_sensors_health_extended));
#undef F_
#undef E_

struct Attitude {
  static constexpr uint32_t kId = 30;
  uint32_t time_boot_ms;
  float roll, pitch, yaw;                    // rad
  float rollspeed, pitchspeed, yawspeed;     // rad/s
};
#define F_(m) CANOPY_MAVLINK_FIELD(Attitude, m)
CANOPY_MAVLINK_MESSAGE(Attitude, "ATTITUDE", F_(time_boot_ms), F_(roll), F_(pitch), F_(yaw), F_(rollspeed),
                       F_(pitchspeed), F_(yawspeed));
#undef F_

struct AttitudeQuaternion {
  static constexpr uint32_t kId = 31;
  uint32_t time_boot_ms;
  float q1, q2, q3, q4;                      // w, x, y, z
  float rollspeed, pitchspeed, yawspeed;     // rad/s
  float repr_offset_q[4];
};
#define F_(m) CANOPY_MAVLINK_FIELD(AttitudeQuaternion, m)
CANOPY_MAVLINK_MESSAGE(AttitudeQuaternion, "ATTITUDE_QUATERNION", F_(time_boot_ms), F_(q1), F_(q2), F_(q3),
                       F_(q4), F_(rollspeed), F_(pitchspeed), F_(yawspeed),
                       CANOPY_MAVLINK_EXT(AttitudeQuaternion, repr_offset_q));
#undef F_

struct LocalPositionNed {
  static constexpr uint32_t kId = 32;
  uint32_t time_boot_ms;
  float x, y, z;       // m
  float vx, vy, vz;    // m/s
};
#define F_(m) CANOPY_MAVLINK_FIELD(LocalPositionNed, m)
CANOPY_MAVLINK_MESSAGE(LocalPositionNed, "LOCAL_POSITION_NED", F_(time_boot_ms), F_(x), F_(y), F_(z), F_(vx),
                       F_(vy), F_(vz));
#undef F_

struct HighresImu {
  static constexpr uint32_t kId = 105;
  uint64_t time_usec;
  float xacc, yacc, zacc;          // m/s^2
  float xgyro, ygyro, zgyro;       // rad/s
  float xmag, ymag, zmag;          // gauss
  float abs_pressure, diff_pressure;   // hPa
  float pressure_alt;
  float temperature;               // degC
  uint16_t fields_updated;         // HIGHRES_IMU_UPDATED_FLAGS
  uint8_t id;
};
#define F_(m) CANOPY_MAVLINK_FIELD(HighresImu, m)
CANOPY_MAVLINK_MESSAGE(HighresImu, "HIGHRES_IMU", F_(time_usec), F_(xacc), F_(yacc), F_(zacc), F_(xgyro),
                       F_(ygyro), F_(zgyro), F_(xmag), F_(ymag), F_(zmag), F_(abs_pressure), F_(diff_pressure),
                       F_(pressure_alt), F_(temperature), F_(fields_updated), CANOPY_MAVLINK_EXT(HighresImu, id));
#undef F_

struct RcChannels {
  static constexpr uint32_t kId = 65;
  uint32_t time_boot_ms;
  uint8_t chancount;
  uint16_t chan1_raw, chan2_raw, chan3_raw, chan4_raw, chan5_raw, chan6_raw, chan7_raw, chan8_raw, chan9_raw,
      chan10_raw, chan11_raw, chan12_raw, chan13_raw, chan14_raw, chan15_raw, chan16_raw, chan17_raw, chan18_raw;
  uint8_t rssi;
};
#define F_(m) CANOPY_MAVLINK_FIELD(RcChannels, m)
CANOPY_MAVLINK_MESSAGE(RcChannels, "RC_CHANNELS", F_(time_boot_ms), F_(chancount), F_(chan1_raw), F_(chan2_raw),
                       F_(chan3_raw), F_(chan4_raw), F_(chan5_raw), F_(chan6_raw), F_(chan7_raw), F_(chan8_raw),
                       F_(chan9_raw), F_(chan10_raw), F_(chan11_raw), F_(chan12_raw), F_(chan13_raw),
                       F_(chan14_raw), F_(chan15_raw), F_(chan16_raw), F_(chan17_raw), F_(chan18_raw), F_(rssi));
#undef F_

struct ServoOutputRaw {
  static constexpr uint32_t kId = 36;
  uint32_t time_usec;
  uint8_t port;
  uint16_t servo1_raw, servo2_raw, servo3_raw, servo4_raw, servo5_raw, servo6_raw, servo7_raw, servo8_raw;
  uint16_t servo9_raw, servo10_raw, servo11_raw, servo12_raw, servo13_raw, servo14_raw, servo15_raw, servo16_raw;
};
#define F_(m) CANOPY_MAVLINK_FIELD(ServoOutputRaw, m)
#define E_(m) CANOPY_MAVLINK_EXT(ServoOutputRaw, m)
CANOPY_MAVLINK_MESSAGE(ServoOutputRaw, "SERVO_OUTPUT_RAW", F_(time_usec), F_(port), F_(servo1_raw),
                       F_(servo2_raw), F_(servo3_raw), F_(servo4_raw), F_(servo5_raw), F_(servo6_raw),
                       F_(servo7_raw), F_(servo8_raw), E_(servo9_raw), E_(servo10_raw), E_(servo11_raw),
                       E_(servo12_raw), E_(servo13_raw), E_(servo14_raw), E_(servo15_raw), E_(servo16_raw));
#undef F_
#undef E_

struct BatteryStatus {
  static constexpr uint32_t kId = 147;
  uint8_t id;
  uint8_t battery_function;     // MAV_BATTERY_FUNCTION
  uint8_t type;                 // MAV_BATTERY_TYPE
  int16_t temperature;          // cdegC, INT16_MAX: unknown
  uint16_t voltages[10];        // mV, UINT16_MAX: cell absent
  int16_t current_battery;      // cA
  int32_t current_consumed;     // mAh
  int32_t energy_consumed;      // hJ
  int8_t battery_remaining;     // %
  int32_t time_remaining;       // s
  uint8_t charge_state;
  uint16_t voltages_ext[4];
  uint8_t mode;
  uint32_t fault_bitmask;
};
#define F_(m) CANOPY_MAVLINK_FIELD(BatteryStatus, m)
#define E_(m) CANOPY_MAVLINK_EXT(BatteryStatus, m)
CANOPY_MAVLINK_MESSAGE(BatteryStatus, "BATTERY_STATUS", F_(id), F_(battery_function), F_(type), F_(temperature),
                       F_(voltages), F_(current_battery), F_(current_consumed), F_(energy_consumed),
                       F_(battery_remaining), E_(time_remaining), E_(charge_state), E_(voltages_ext), E_(mode),
                       E_(fault_bitmask));
#undef F_
#undef E_

struct ExtendedSysState {
  static constexpr uint32_t kId = 245;
  uint8_t vtol_state;      // MAV_VTOL_STATE
  uint8_t landed_state;    // MAV_LANDED_STATE
};
CANOPY_MAVLINK_MESSAGE(ExtendedSysState, "EXTENDED_SYS_STATE", CANOPY_MAVLINK_FIELD(ExtendedSysState, vtol_state),
                       CANOPY_MAVLINK_FIELD(ExtendedSysState, landed_state));

struct StatusText {
  static constexpr uint32_t kId = 253;
  uint8_t severity;              // MAV_SEVERITY
  char text[kStatusTextLen];     // NUL-terminated unless all 50 are used
  uint16_t id;
  uint8_t chunk_seq;
};
CANOPY_MAVLINK_MESSAGE(StatusText, "STATUSTEXT", CANOPY_MAVLINK_FIELD(StatusText, severity),
                       CANOPY_MAVLINK_FIELD(StatusText, text), CANOPY_MAVLINK_EXT(StatusText, id),
                       CANOPY_MAVLINK_EXT(StatusText, chunk_seq));

struct ParamRequestList {
  static constexpr uint32_t kId = 21;
  uint8_t target_system, target_component;
};
CANOPY_MAVLINK_MESSAGE(ParamRequestList, "PARAM_REQUEST_LIST",
                       CANOPY_MAVLINK_FIELD(ParamRequestList, target_system),
                       CANOPY_MAVLINK_FIELD(ParamRequestList, target_component));

struct ParamRequestRead {
  static constexpr uint32_t kId = 20;
  uint8_t target_system, target_component;
  char param_id[kParamIdLen];
  int16_t param_index;           // -1: use param_id
};
#define F_(m) CANOPY_MAVLINK_FIELD(ParamRequestRead, m)
CANOPY_MAVLINK_MESSAGE(ParamRequestRead, "PARAM_REQUEST_READ", F_(target_system), F_(target_component),
                       F_(param_id), F_(param_index));
#undef F_

struct ParamSet {
  static constexpr uint32_t kId = 23;
  uint8_t target_system, target_component;
  char param_id[kParamIdLen];
  float param_value;
  uint8_t param_type;            // MAV_PARAM_TYPE
};
#define F_(m) CANOPY_MAVLINK_FIELD(ParamSet, m)
CANOPY_MAVLINK_MESSAGE(ParamSet, "PARAM_SET", F_(target_system), F_(target_component), F_(param_id),
                       F_(param_value), F_(param_type));
#undef F_

struct ParamValue {
  static constexpr uint32_t kId = 22;
  char param_id[kParamIdLen];
  float param_value;
  uint8_t param_type;
  uint16_t param_count, param_index;
};
#define F_(m) CANOPY_MAVLINK_FIELD(ParamValue, m)
CANOPY_MAVLINK_MESSAGE(ParamValue, "PARAM_VALUE", F_(param_id), F_(param_value), F_(param_type),
                       F_(param_count), F_(param_index));
#undef F_

struct CommandLong {
  static constexpr uint32_t kId = 76;
  uint8_t target_system, target_component;
  uint16_t command;              // MAV_CMD
  uint8_t confirmation;
  float param1, param2, param3, param4, param5, param6, param7;
};
#define F_(m) CANOPY_MAVLINK_FIELD(CommandLong, m)
CANOPY_MAVLINK_MESSAGE(CommandLong, "COMMAND_LONG", F_(target_system), F_(target_component), F_(command),
                       F_(confirmation), F_(param1), F_(param2), F_(param3), F_(param4), F_(param5), F_(param6),
                       F_(param7));
#undef F_

struct CommandInt {
  static constexpr uint32_t kId = 75;
  uint8_t target_system, target_component;
  uint8_t frame;                 // MAV_FRAME
  uint16_t command;
  uint8_t current, autocontinue;
  float param1, param2, param3, param4;
  int32_t x, y;
  float z;
};
#define F_(m) CANOPY_MAVLINK_FIELD(CommandInt, m)
CANOPY_MAVLINK_MESSAGE(CommandInt, "COMMAND_INT", F_(target_system), F_(target_component), F_(frame),
                       F_(command), F_(current), F_(autocontinue), F_(param1), F_(param2), F_(param3), F_(param4),
                       F_(x), F_(y), F_(z));
#undef F_

struct CommandAck {
  static constexpr uint32_t kId = 77;
  uint16_t command;
  uint8_t result;                // MAV_RESULT
  uint8_t progress;
  int32_t result_param2;
  uint8_t target_system, target_component;
};
#define F_(m) CANOPY_MAVLINK_FIELD(CommandAck, m)
#define E_(m) CANOPY_MAVLINK_EXT(CommandAck, m)
CANOPY_MAVLINK_MESSAGE(CommandAck, "COMMAND_ACK", F_(command), F_(result), E_(progress), E_(result_param2),
                       E_(target_system), E_(target_component));
#undef F_
#undef E_

struct AutopilotVersion {
  static constexpr uint32_t kId = 148;
  uint64_t capabilities;         // MAV_PROTOCOL_CAPABILITY bits
  uint32_t flight_sw_version, middleware_sw_version, os_sw_version, board_version;
  uint8_t flight_custom_version[8], middleware_custom_version[8], os_custom_version[8];
  uint16_t vendor_id, product_id;
  uint64_t uid;
  uint8_t uid2[18];
};
#define F_(m) CANOPY_MAVLINK_FIELD(AutopilotVersion, m)
CANOPY_MAVLINK_MESSAGE(AutopilotVersion, "AUTOPILOT_VERSION", F_(capabilities), F_(flight_sw_version),
                       F_(middleware_sw_version), F_(os_sw_version), F_(board_version), F_(flight_custom_version),
                       F_(middleware_custom_version), F_(os_custom_version), F_(vendor_id), F_(product_id), F_(uid),
                       CANOPY_MAVLINK_EXT(AutopilotVersion, uid2));
#undef F_

struct ManualControl {
  static constexpr uint32_t kId = 69;
  uint8_t target;
  int16_t x, y, z, r;            // -1000..1000 (z: 0..1000 on most sticks); INT16_MAX: invalid
  uint16_t buttons;
  uint16_t buttons2;
  uint8_t enabled_extensions;
  int16_t s, t, aux1, aux2, aux3, aux4, aux5, aux6;
};
#define F_(m) CANOPY_MAVLINK_FIELD(ManualControl, m)
#define E_(m) CANOPY_MAVLINK_EXT(ManualControl, m)
CANOPY_MAVLINK_MESSAGE(ManualControl, "MANUAL_CONTROL", F_(target), F_(x), F_(y), F_(z), F_(r), F_(buttons),
                       E_(buttons2), E_(enabled_extensions), E_(s), E_(t), E_(aux1), E_(aux2), E_(aux3), E_(aux4),
                       E_(aux5), E_(aux6));
#undef F_
#undef E_

struct SetPositionTargetLocalNed {
  static constexpr uint32_t kId = 84;
  uint32_t time_boot_ms;
  uint8_t target_system, target_component;
  uint8_t coordinate_frame;      // MAV_FRAME
  uint16_t type_mask;            // POSITION_TARGET_TYPEMASK: set bits are ignored fields
  float x, y, z, vx, vy, vz, afx, afy, afz, yaw, yaw_rate;
};
#define F_(m) CANOPY_MAVLINK_FIELD(SetPositionTargetLocalNed, m)
CANOPY_MAVLINK_MESSAGE(SetPositionTargetLocalNed, "SET_POSITION_TARGET_LOCAL_NED", F_(time_boot_ms),
                       F_(target_system), F_(target_component), F_(coordinate_frame), F_(type_mask), F_(x), F_(y),
                       F_(z), F_(vx), F_(vy), F_(vz), F_(afx), F_(afy), F_(afz), F_(yaw), F_(yaw_rate));
#undef F_

struct PositionTargetLocalNed {
  static constexpr uint32_t kId = 85;
  uint32_t time_boot_ms;
  uint8_t coordinate_frame;
  uint16_t type_mask;
  float x, y, z, vx, vy, vz, afx, afy, afz, yaw, yaw_rate;
};
#define F_(m) CANOPY_MAVLINK_FIELD(PositionTargetLocalNed, m)
CANOPY_MAVLINK_MESSAGE(PositionTargetLocalNed, "POSITION_TARGET_LOCAL_NED", F_(time_boot_ms),
                       F_(coordinate_frame), F_(type_mask), F_(x), F_(y), F_(z), F_(vx), F_(vy), F_(vz), F_(afx),
                       F_(afy), F_(afz), F_(yaw), F_(yaw_rate));
#undef F_

struct MissionSetCurrent {
  static constexpr uint32_t kId = 41;
  uint8_t target_system, target_component;
  uint16_t seq;
};
CANOPY_MAVLINK_MESSAGE(MissionSetCurrent, "MISSION_SET_CURRENT", CANOPY_MAVLINK_FIELD(MissionSetCurrent, target_system),
                       CANOPY_MAVLINK_FIELD(MissionSetCurrent, target_component),
                       CANOPY_MAVLINK_FIELD(MissionSetCurrent, seq));

struct MissionRequestList {
  static constexpr uint32_t kId = 43;
  uint8_t target_system, target_component;
  uint8_t mission_type;
};
CANOPY_MAVLINK_MESSAGE(MissionRequestList, "MISSION_REQUEST_LIST",
                       CANOPY_MAVLINK_FIELD(MissionRequestList, target_system),
                       CANOPY_MAVLINK_FIELD(MissionRequestList, target_component),
                       CANOPY_MAVLINK_EXT(MissionRequestList, mission_type));

struct MissionClearAll {
  static constexpr uint32_t kId = 45;
  uint8_t target_system, target_component;
  uint8_t mission_type;
};
CANOPY_MAVLINK_MESSAGE(MissionClearAll, "MISSION_CLEAR_ALL", CANOPY_MAVLINK_FIELD(MissionClearAll, target_system),
                       CANOPY_MAVLINK_FIELD(MissionClearAll, target_component),
                       CANOPY_MAVLINK_EXT(MissionClearAll, mission_type));

struct MissionCount {
  static constexpr uint32_t kId = 44;
  uint8_t target_system, target_component;
  uint16_t count;
  uint8_t mission_type;          // MAV_MISSION_TYPE
  uint32_t opaque_id;
};
#define F_(m) CANOPY_MAVLINK_FIELD(MissionCount, m)
CANOPY_MAVLINK_MESSAGE(MissionCount, "MISSION_COUNT", F_(target_system), F_(target_component), F_(count),
                       CANOPY_MAVLINK_EXT(MissionCount, mission_type), CANOPY_MAVLINK_EXT(MissionCount, opaque_id));
#undef F_

struct MissionRequestInt {
  static constexpr uint32_t kId = 51;
  uint8_t target_system, target_component;
  uint16_t seq;
  uint8_t mission_type;
};
#define F_(m) CANOPY_MAVLINK_FIELD(MissionRequestInt, m)
CANOPY_MAVLINK_MESSAGE(MissionRequestInt, "MISSION_REQUEST_INT", F_(target_system), F_(target_component), F_(seq),
                       CANOPY_MAVLINK_EXT(MissionRequestInt, mission_type));
#undef F_

struct MissionItemInt {
  static constexpr uint32_t kId = 73;
  uint8_t target_system, target_component;
  uint16_t seq;
  uint8_t frame;
  uint16_t command;
  uint8_t current, autocontinue;
  float param1, param2, param3, param4;
  int32_t x, y;                  // local frames: metres x 1e4
  float z;
  uint8_t mission_type;
};
#define F_(m) CANOPY_MAVLINK_FIELD(MissionItemInt, m)
CANOPY_MAVLINK_MESSAGE(MissionItemInt, "MISSION_ITEM_INT", F_(target_system), F_(target_component), F_(seq),
                       F_(frame), F_(command), F_(current), F_(autocontinue), F_(param1), F_(param2), F_(param3),
                       F_(param4), F_(x), F_(y), F_(z), CANOPY_MAVLINK_EXT(MissionItemInt, mission_type));
#undef F_

struct MissionAck {
  static constexpr uint32_t kId = 47;
  uint8_t target_system, target_component;
  uint8_t type;                  // MAV_MISSION_RESULT
  uint8_t mission_type;
  uint32_t opaque_id;
};
#define F_(m) CANOPY_MAVLINK_FIELD(MissionAck, m)
CANOPY_MAVLINK_MESSAGE(MissionAck, "MISSION_ACK", F_(target_system), F_(target_component), F_(type),
                       CANOPY_MAVLINK_EXT(MissionAck, mission_type), CANOPY_MAVLINK_EXT(MissionAck, opaque_id));
#undef F_

struct MissionCurrent {
  static constexpr uint32_t kId = 42;
  uint16_t seq;
  uint16_t total;
  uint8_t mission_state, mission_mode;
  uint32_t mission_id, fence_id, rally_points_id;
};
#define E_(m) CANOPY_MAVLINK_EXT(MissionCurrent, m)
CANOPY_MAVLINK_MESSAGE(MissionCurrent, "MISSION_CURRENT", CANOPY_MAVLINK_FIELD(MissionCurrent, seq), E_(total),
                       E_(mission_state), E_(mission_mode), E_(mission_id), E_(fence_id), E_(rally_points_id));
#undef E_

struct MissionItemReached {
  static constexpr uint32_t kId = 46;
  uint16_t seq;
};
CANOPY_MAVLINK_MESSAGE(MissionItemReached, "MISSION_ITEM_REACHED", CANOPY_MAVLINK_FIELD(MissionItemReached, seq));

struct LogRequestList {
  static constexpr uint32_t kId = 117;
  uint8_t target_system, target_component;
  uint16_t start, end;
};
#define F_(m) CANOPY_MAVLINK_FIELD(LogRequestList, m)
CANOPY_MAVLINK_MESSAGE(LogRequestList, "LOG_REQUEST_LIST", F_(target_system), F_(target_component), F_(start),
                       F_(end));
#undef F_

struct LogEntry {
  static constexpr uint32_t kId = 118;
  uint16_t id, num_logs, last_log_num;
  uint32_t time_utc;             // s since 1970, 0: unknown
  uint32_t size;                 // bytes
};
#define F_(m) CANOPY_MAVLINK_FIELD(LogEntry, m)
CANOPY_MAVLINK_MESSAGE(LogEntry, "LOG_ENTRY", F_(id), F_(num_logs), F_(last_log_num), F_(time_utc), F_(size));
#undef F_

struct LogRequestData {
  static constexpr uint32_t kId = 119;
  uint8_t target_system, target_component;
  uint16_t id;
  uint32_t ofs, count;
};
#define F_(m) CANOPY_MAVLINK_FIELD(LogRequestData, m)
CANOPY_MAVLINK_MESSAGE(LogRequestData, "LOG_REQUEST_DATA", F_(target_system), F_(target_component), F_(id),
                       F_(ofs), F_(count));
#undef F_

inline constexpr std::size_t kLogDataLen = 90;
struct LogData {
  static constexpr uint32_t kId = 120;
  uint16_t id;
  uint32_t ofs;
  uint8_t count;
  uint8_t data[kLogDataLen];
};
#define F_(m) CANOPY_MAVLINK_FIELD(LogData, m)
CANOPY_MAVLINK_MESSAGE(LogData, "LOG_DATA", F_(id), F_(ofs), F_(count), F_(data));
#undef F_

struct LogErase {
  static constexpr uint32_t kId = 121;
  uint8_t target_system, target_component;
};
CANOPY_MAVLINK_MESSAGE(LogErase, "LOG_ERASE", CANOPY_MAVLINK_FIELD(LogErase, target_system),
                       CANOPY_MAVLINK_FIELD(LogErase, target_component));

struct LogRequestEnd {
  static constexpr uint32_t kId = 122;
  uint8_t target_system, target_component;
};
CANOPY_MAVLINK_MESSAGE(LogRequestEnd, "LOG_REQUEST_END", CANOPY_MAVLINK_FIELD(LogRequestEnd, target_system),
                       CANOPY_MAVLINK_FIELD(LogRequestEnd, target_component));

struct MessageInterval {
  static constexpr uint32_t kId = 244;
  uint16_t message_id;
  int32_t interval_us;           // -1: off, 0: default rate
};
CANOPY_MAVLINK_MESSAGE(MessageInterval, "MESSAGE_INTERVAL", CANOPY_MAVLINK_FIELD(MessageInterval, message_id),
                       CANOPY_MAVLINK_FIELD(MessageInterval, interval_us));

// Every message above, sorted by id (what the parser knows: CRC_EXTRA and lengths).
std::span<const MessageInfo* const> known_messages();
// nullptr for an id not in known_messages(). O(log n).
const MessageInfo* find_message(uint32_t id);
const MessageInfo* find_message(const char* name);   // by common.xml name; linear

// ---- SHA-256 (FIPS 180-4), for v2 signing ----------------------------------------------------
class Sha256 {
 public:
  static constexpr std::size_t kDigestLen = 32;
  Sha256();
  void update(std::span<const uint8_t> bytes);
  std::array<uint8_t, kDigestLen> finish();   // the object is spent afterwards (reset() to reuse)
  void reset();

 private:
  void block(const uint8_t* p);
  std::array<uint32_t, 8> h_{};
  std::array<uint8_t, 64> buf_{};
  std::size_t buf_len_ = 0;
  uint64_t total_len_ = 0;
};

// ---- signing ---------------------------------------------------------------------------------
inline constexpr std::size_t kSecretKeyLen = 32;
inline constexpr std::size_t kSignatureBytes = 6;                 // first 48 bits of the SHA-256
inline constexpr uint64_t kTimestampMask = (uint64_t{1} << 48) - 1;
inline constexpr uint64_t kTimestampUnitsPerSecond = 100000;      // 10 us units since 2015-01-01
inline constexpr uint64_t kMaxTimestampLagUnits = 60 * kTimestampUnitsPerSecond;  // new-stream window
inline constexpr std::size_t kMaxSigningStreams = 8;

// sha256_48(key + header + payload + crc + link_id + timestamp): `frame` is the whole frame up to
// and including the timestamp (everything but the 6 signature bytes).
std::array<uint8_t, kSignatureBytes> signature_of(std::span<const uint8_t, kSecretKeyLen> key,
                                                  std::span<const uint8_t> frame);

// Sending side of a signed link. timestamp is the link's clock (10 us units since 2015-01-01); it
// goes up by one per frame so no two frames share one (advance() with the board time first).
struct Signer {
  std::array<uint8_t, kSecretKeyLen> key{};
  uint8_t link_id = 0;
  uint64_t timestamp = 0;
  void advance(uint64_t now_units) { if (now_units > timestamp) timestamp = now_units & kTimestampMask; }
};

// Receiving side: the key, whether unsigned frames pass, and the last timestamp per
// (sysid, compid, link id) stream (the replay check).
struct Verifier {
  std::array<uint8_t, kSecretKeyLen> key{};
  bool accept_unsigned = false;
  uint64_t timestamp = 0;                 // newest accepted timestamp on any stream
  struct Stream { uint8_t sysid, compid, link_id; uint64_t timestamp; };
  std::array<Stream, kMaxSigningStreams> streams{};
  std::size_t stream_count = 0;
};

// ---- encoding --------------------------------------------------------------------------------
struct Address {
  uint8_t seq = 0;
  uint8_t sysid = 0;
  uint8_t compid = 0;
};

enum class EncodeError : uint8_t { kBufferTooSmall };

// Packs `msg` (a struct laid out as `info` says) into a v2 frame in `out`: payload in wire order,
// trailing zero bytes truncated (at least one byte kept, as mavgen does), CRC with CRC_EXTRA, and,
// with a signer, the 13 signature bytes (signer->timestamp used, then incremented).
// Returns the frame length. kMaxFrameLen bytes of `out` always suffice.
Expected<std::size_t, EncodeError> encode_frame(const MessageInfo& info, const void* msg, const Address& addr,
                                                std::span<uint8_t> out, Signer* signer = nullptr);
template <typename M>
Expected<std::size_t, EncodeError> encode(const M& msg, const Address& addr, std::span<uint8_t> out,
                                          Signer* signer = nullptr) {
  return encode_frame(Traits<M>::info, &msg, addr, out, signer);
}
// The payload alone (wire order, untruncated: info.max_len bytes into `out`, which must hold them).
void pack_payload(const MessageInfo& info, const void* msg, std::span<uint8_t> out);
// The inverse: `payload` holds at least info.max_len bytes (zero-extended by the parser).
void unpack_payload(const MessageInfo& info, std::span<const uint8_t> payload, void* msg);

// ---- decoding --------------------------------------------------------------------------------
// A frame the parser accepted: CRC checked, length valid for its id, signature checked when the
// parser has a Verifier. payload is zero-extended to the message's max_len.
struct Frame {
  uint8_t version = 2;                    // 1 (0xFE) or 2 (0xFD)
  uint8_t incompat_flags = 0, compat_flags = 0;
  uint8_t seq = 0, sysid = 0, compid = 0;
  uint32_t msgid = 0;
  uint8_t len = 0;                        // payload bytes on the wire (before zero-extension)
  bool is_signed = false;
  uint8_t link_id = 0;                    // signed frames only
  uint64_t timestamp = 0;                 // signed frames only
  const MessageInfo* info = nullptr;
  std::array<uint8_t, kMaxPayloadLen> payload{};
};

enum class DecodeError : uint8_t { kWrongMessage };
template <typename M>
Status<DecodeError> decode(const Frame& f, M& out) {
  if (f.info != &Traits<M>::info) return unexpected(DecodeError::kWrongMessage);
  unpack_payload(Traits<M>::info, f.payload, &out);
  return {};
}

// Why a candidate frame was dropped. Every drop gives up only the candidate's first byte, and the
// parser rescans the bytes after it, so a real frame hidden behind a stray STX is still found.
enum class Drop : uint8_t {
  kBadCrc,           // checksum does not match (with that id's CRC_EXTRA)
  kUnknownId,        // message id not in known_messages(): no CRC_EXTRA to check it with
  kBadLength,        // payload longer than the id's max_len (v1: shorter than its min_len too)
  kTruncated,        // input ended (flush()) inside a frame
  kBadFlags,         // incompat_flags with bits this codec does not know
  kUnsigned,         // unsigned frame while a Verifier requires signatures
  kBadSignature,     // signature does not match the key
  kReplay,           // timestamp not newer than the stream's last (or too old for a new stream)
  kStreamsFull,      // a new signed stream but kMaxSigningStreams are tracked already
  kCount
};
const char* drop_name(Drop d);

struct ParserStats {
  SaturatingCounter frames;           // accepted
  SaturatingCounter garbage_bytes;    // bytes skipped while looking for STX
  std::array<SaturatingCounter, static_cast<std::size_t>(Drop::kCount)> dropped{};
  uint32_t drops(Drop d) const { return dropped[static_cast<std::size_t>(d)].value; }
};

class Parser {
 public:
  // Without a verifier, signed frames are accepted and their signature is not checked.
  // The verifier is caller-owned and must outlive the parser (or be cleared with nullptr).
  void set_verifier(Verifier* v) { verifier_ = v; }

  // Feeds one byte. True when a frame is ready in frame() (valid until the next push/poll/flush).
  // After a true push, buffered bytes may already hold the next frame: call poll() until false.
  bool push(uint8_t byte);
  bool poll();
  const Frame& frame() const { return frame_; }
  // The input ended (end of a datagram, idle serial line): a partial frame is dropped as
  // kTruncated after any complete frames still buffered are handed to `sink`.
  template <typename Sink>
  void flush(Sink&& sink) {
    while (poll()) sink(frame_);
    if (len_ > 0) drop_all(Drop::kTruncated);
  }
  void flush() { flush([](const Frame&) {}); }
  // Every frame in `bytes` goes to sink(const Frame&), in order.
  template <typename Sink>
  void feed(std::span<const uint8_t> bytes, Sink&& sink) {
    for (uint8_t b : bytes) {
      if (push(b)) {
        sink(frame_);
        while (poll()) sink(frame_);
      }
    }
  }
  const ParserStats& stats() const { return stats_; }

 private:
  bool scan();                          // consume buf_ until a frame is out or more bytes needed
  void drop_first(Drop why);            // count, give up the STX, keep the rest for rescanning
  void drop_all(Drop why);
  bool check_signature(std::size_t total);

  std::array<uint8_t, kMaxFrameLen> buf_{};
  std::size_t len_ = 0;
  Frame frame_{};
  ParserStats stats_{};
  Verifier* verifier_ = nullptr;
};

}  // namespace canopy::mavlink

// mavlink_budget: the default telemetry stream set packed by firmware/mavlink from values a
// hovering vehicle sends (so truncation removes what it would remove in flight), and the bytes
// per second each stream costs against a 57600-baud radio (8N1: 10 bits a byte, 5760 B/s).
//   build/<dir>/bench/mavlink/mavlink_budget
// Rates follow PX4's MAVLINK_MODE_NORMAL (its default for a telemetry radio) where PX4 has the
// stream; LOCAL_POSITION_NED takes the 5 Hz PX4 gives GLOBAL_POSITION_INT (Canopy has no GPS, so
// the local position is its position stream). Exit 1 when the set does not fit the radio.
#include <cmath>
#include <cstdio>

#include "firmware/gcs/gcs.hpp"
#include "firmware/mavlink/mavlink.hpp"

namespace mav = canopy::mavlink;

namespace {

constexpr double kBaud = 57600.0;
constexpr double kBitsPerByte8N1 = 10.0;           // start + 8 data + stop
constexpr double kRadioBytesPerSecond = kBaud / kBitsPerByte8N1;
constexpr double kPx4DefaultShare = 0.5;           // PX4 budgets half the radio (baud / 20 B/s)

struct Row {
  const char* name;
  double rate_hz;
  std::size_t bytes;          // unsigned frame
};

// The rate firmware/gcs streams M at by default (its kStreams table).
template <typename M>
double hz(const M&) {
  for (const auto& s : canopy::gcs::kStreams) {
    if (s.msgid == M::kId) return s.default_interval_us == 0 ? 0.0 : std::round(1e8 / s.default_interval_us) / 100;
  }
  return 0.0;
}

template <typename M>
Row row(double rate_hz, const M& m) {
  std::array<uint8_t, mav::kMaxFrameLen> out{};
  auto n = mav::encode(m, {0, 1, 1}, out);
  return Row{mav::Traits<M>::info.name, rate_hz, n ? *n : 0};
}

}  // namespace

int main() {
  mav::Heartbeat hb{};
  hb.type = mav::kMavTypeQuadrotor;
  hb.base_mode = mav::kModeFlagCustomModeEnabled | mav::kModeFlagSafetyArmed;
  hb.custom_mode = 3;
  hb.system_status = mav::kMavStateActive;
  hb.mavlink_version = mav::kMavlinkVersion;

  mav::SysStatus sys{};
  sys.onboard_control_sensors_present = sys.onboard_control_sensors_enabled =
      sys.onboard_control_sensors_health = 0x0020'802Fu;
  sys.load = 420;
  sys.voltage_battery = 15800;
  sys.current_battery = 1250;
  sys.battery_remaining = 81;

  mav::Attitude att{123456, 0.01f, -0.02f, 1.57f, 0.001f, 0.002f, -0.003f};
  mav::AttitudeQuaternion attq{123456, 0.707f, 0.001f, -0.002f, 0.707f, 0.001f, 0.002f, -0.003f, {}};
  mav::LocalPositionNed pos{123456, 12.5f, -3.25f, -4.0f, 0.6f, -0.1f, 0.02f};
  mav::HighresImu imu{};
  imu.time_usec = 123456789;
  imu.xacc = 0.05f; imu.yacc = -0.03f; imu.zacc = -9.81f;
  imu.xgyro = 0.001f; imu.ygyro = -0.002f; imu.zgyro = 0.003f;
  imu.xmag = 0.21f; imu.ymag = 0.02f; imu.zmag = 0.43f;
  imu.abs_pressure = 1013.2f; imu.pressure_alt = 4.0f; imu.temperature = 31.5f;
  imu.fields_updated = 0x1FFF;
  mav::RcChannels rc{};
  rc.time_boot_ms = 123456;
  rc.chancount = 6;
  rc.chan1_raw = rc.chan2_raw = rc.chan4_raw = 1500; rc.chan3_raw = 1420; rc.chan5_raw = 1900; rc.chan6_raw = 1100;
  rc.rssi = 200;
  mav::ServoOutputRaw servo{};
  servo.time_usec = 123456789;
  servo.servo1_raw = 1480; servo.servo2_raw = 1510; servo.servo3_raw = 1495; servo.servo4_raw = 1502;
  mav::BatteryStatus bat{};
  bat.temperature = INT16_MAX;
  for (auto& v : bat.voltages) v = UINT16_MAX;
  bat.voltages[0] = 15800;
  bat.current_battery = 1250;
  bat.current_consumed = 410;
  bat.energy_consumed = -1;
  bat.battery_remaining = 81;
  mav::ExtendedSysState ext{0, mav::kLandedInAir};
  mav::StatusText text{};
  text.severity = mav::kSeverityWarning;
  std::snprintf(text.text, sizeof text.text, "%s", "arming refused: imu not healthy");

  const Row rows[] = {
      row(1.0, hb), row(hz(sys), sys), row(hz(att), att), row(hz(attq), attq), row(hz(pos), pos),
      row(hz(imu), imu), row(hz(rc), rc), row(hz(servo), servo),
      row(0.5, bat),   // streamed once a battery monitor reports (firmware/gcs kStreams)
      row(hz(ext), ext),
      row(1.0, text),   // event-driven; budgeted as one refusal a second
  };
  std::printf("| message | rate Hz | frame B (unsigned) | B/s | B/s signed (+13 B) |\n|---|---:|---:|---:|---:|\n");
  double total = 0, total_signed = 0;
  for (const Row& r : rows) {
    const double bps = r.rate_hz * static_cast<double>(r.bytes);
    const double bps_signed = r.rate_hz * static_cast<double>(r.bytes + mav::kSignatureLen);
    total += bps;
    total_signed += bps_signed;
    std::printf("| %s | %g | %zu | %.1f | %.1f |\n", r.name, r.rate_hz, r.bytes, bps, bps_signed);
  }
  std::printf("| **total** | | | **%.1f** | **%.1f** |\n", total, total_signed);
  std::printf("\n57600 baud 8N1 = %.0f B/s: default set %.1f %% of the radio (signed %.1f %%); "
              "PX4's default share (half the radio, %.0f B/s): %.1f %% of it\n",
              kRadioBytesPerSecond, 100.0 * total / kRadioBytesPerSecond,
              100.0 * total_signed / kRadioBytesPerSecond, kPx4DefaultShare * kRadioBytesPerSecond,
              100.0 * total / (kPx4DefaultShare * kRadioBytesPerSecond));
  return total_signed <= kRadioBytesPerSecond ? 0 : 1;
}

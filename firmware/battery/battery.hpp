// battery: the flight pack's state from its monitor's samples (hal::BatterySample, on the SITL
// bus a DroneCAN BatteryInfo): the cell count (bat_n_cells, or detected from the first sample
// as Betaflight does), the voltage per cell, the warning level and whether the telemetry is
// fresh. A level is entered when the voltage per cell has stayed below its threshold for
// kBelowForUs (a throttle punch's sag does not warn) and, as in PX4, never falls back until
// reset() (a loaded pack recovers its voltage when the load goes). The vehicle's failsafe table
// (firmware/vehicle) turns low into a warning, critical into a land and a telemetry timeout
// into a warning. Pure logic: time comes in as an argument; no heap, no clock, no I/O.
#pragma once

#include <cstdint>

#include "firmware/hal/hal.hpp"
#include "firmware/params/params.hpp"
#include "firmware/topics/topics.hpp"

namespace canopy::battery {

// PX4's battery_status.warning values.
enum class Warning : uint8_t { kNone = 0, kLow = 1, kCritical = 2 };
const char* to_string(Warning w);

inline constexpr float kDefaultLowVCell = 3.5f;        // PX4 BAT_V_EMPTY-like, ArduPilot 10.5 V on 3S
inline constexpr float kDefaultCriticalVCell = 3.3f;
inline constexpr int32_t kDefaultTimeoutMs = 2000;
inline constexpr uint64_t kBelowForUs = 500'000;       // below a threshold this long -> that level
inline constexpr float kDetectMaxCellV = 4.3f;         // cells = floor(V / 4.3) + 1 (a full LiHV is 4.35)
inline constexpr float kMinPlausibleV = 0.5f;          // below: no pack connected, nothing detected
inline constexpr uint8_t kMaxCells = 14;

struct BatteryParams {
  int32_t n_cells = 0;                   // 0: detect from the first sample
  float v_low = kDefaultLowVCell;
  float v_crit = kDefaultCriticalVCell;
  int32_t timeout_ms = kDefaultTimeoutMs;
};
inline constexpr auto kBatteryParams = params::table<BatteryParams>({
    params::field(&BatteryParams::n_cells, "bat_n_cells", 0, 0, kMaxCells, "",
                  "cells in series (0: detect from the first sample)"),
    params::field(&BatteryParams::v_low, "bat_v_low", kDefaultLowVCell, 2.5f, 4.2f, "V",
                  "per cell: below it -> low-battery warning"),
    params::field(&BatteryParams::v_crit, "bat_v_crit", kDefaultCriticalVCell, 2.5f, 4.2f, "V",
                  "per cell: below it -> critical, land failsafe"),
    params::field(&BatteryParams::timeout_ms, "bat_timeout_ms", kDefaultTimeoutMs, 200, 60000, "ms",
                  "battery telemetry older -> warning"),
});
static_assert(params::check_table(kBatteryParams));

class Monitor {
 public:
  void configure(const BatteryParams& p) { params_ = p; }
  const BatteryParams& params() const { return params_; }

  // A new sample received at now_us. Returns false (and keeps nothing) for a non-finite or
  // negative voltage.
  bool update(const hal::BatterySample& sample, uint64_t now_us);
  // The topic for now_us (connected: a sample within bat_timeout_ms).
  topics::BatteryStatus status(uint64_t now_us) const;
  bool connected(uint64_t now_us) const;

  Warning warning() const { return warning_; }
  uint8_t cell_count() const { return cells_; }
  uint64_t last_sample_us() const { return last_us_; }   // UINT64_MAX: never
  // Forgets the pack (latched level, detected cell count, last sample).
  void reset();

 private:
  BatteryParams params_{};
  hal::BatterySample last_{};
  uint64_t last_us_ = UINT64_MAX;
  uint64_t low_since_us_ = UINT64_MAX;
  uint64_t critical_since_us_ = UINT64_MAX;
  uint8_t cells_ = 0;
  Warning warning_ = Warning::kNone;
};

}  // namespace canopy::battery

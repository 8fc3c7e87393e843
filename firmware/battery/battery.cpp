// battery implementation. See battery.hpp for the contract.
#include "firmware/battery/battery.hpp"

#include <cmath>
#include <limits>

namespace canopy::battery {
namespace {
constexpr uint64_t kNever = UINT64_MAX;
constexpr float kKelvinToCelsius = 273.15f;
constexpr uint64_t kUsPerMs = 1000;

// Latched below-threshold timer: since when v has been below thr (kNever: not below).
bool held_below(float v, float thr, uint64_t now_us, uint64_t& since_us) {
  if (!(v < thr)) {
    since_us = kNever;
    return false;
  }
  if (since_us == kNever) since_us = now_us;
  return now_us - since_us >= kBelowForUs;
}
}  // namespace

const char* to_string(Warning w) {
  switch (w) {
    case Warning::kNone: return "none";
    case Warning::kLow: return "low";
    case Warning::kCritical: return "critical";
  }
  return "?";
}

void Monitor::reset() {
  last_ = hal::BatterySample{};
  last_us_ = kNever;
  low_since_us_ = kNever;
  critical_since_us_ = kNever;
  cells_ = 0;
  warning_ = Warning::kNone;
}

bool Monitor::update(const hal::BatterySample& s, uint64_t now_us) {
  if (!std::isfinite(s.voltage_v) || s.voltage_v < 0.0f) return false;
  last_ = s;
  last_us_ = now_us;
  if (params_.n_cells > 0) {
    cells_ = static_cast<uint8_t>(params_.n_cells);
  } else if (cells_ == 0 && s.voltage_v >= kMinPlausibleV) {
    const float full_cells = s.voltage_v / kDetectMaxCellV;   // finite, >= 0
    cells_ = full_cells >= static_cast<float>(kMaxCells) ? kMaxCells
                                                         : static_cast<uint8_t>(static_cast<uint32_t>(full_cells) + 1u);
  }
  if (cells_ == 0) return true;
  const float per_cell = s.voltage_v / static_cast<float>(cells_);
  const bool low = held_below(per_cell, params_.v_low, now_us, low_since_us_);
  const bool critical = held_below(per_cell, params_.v_crit, now_us, critical_since_us_);
  const Warning now = critical ? Warning::kCritical : low ? Warning::kLow : Warning::kNone;
  if (now > warning_) warning_ = now;   // latched
  return true;
}

bool Monitor::connected(uint64_t now_us) const {
  return last_us_ != kNever &&
         (now_us <= last_us_ || now_us - last_us_ <= static_cast<uint64_t>(params_.timeout_ms) * kUsPerMs);
}

topics::BatteryStatus Monitor::status(uint64_t now_us) const {
  topics::BatteryStatus b{};
  b.timestamp = now_us;
  b.voltage_v = last_.voltage_v;
  b.voltage_cell_v = cells_ > 0 ? last_.voltage_v / static_cast<float>(cells_) : 0.0f;
  b.current_a = last_.current_a;
  b.remaining = last_.remaining;
  b.temperature = last_.temperature_k >= 0.0f ? last_.temperature_k - kKelvinToCelsius
                                              : std::numeric_limits<float>::quiet_NaN();
  b.cell_count = cells_;
  b.warning = static_cast<uint8_t>(warning_);
  b.connected = connected(now_us);
  b.id = last_.id;
  return b;
}

}  // namespace canopy::battery

// esc: ESC output encoders as pure logic for board drivers: PWM and OneShot125 pulse timing,
// DShot150/300/600 frames and per-bit timer compare values, and normalised-output mapping.
// Never touches timers, DMA or pins, never allocates; every function is reentrant (ISR-safe).
//
// Driver use (a board timer feeding DMA for DShot, or a compare register for PWM):
//   auto t = esc::plan_dshot({esc::Protocol::kDshot600, timer_clk_hz, 0xFFFF, loop_hz});
//   // at init: PSC = t->prescaler - 1, ARR = t->bit_ticks - 1 (reject the config if !t)
//   uint16_t v = esc::dshot_value(cmd.output[i], cmd.armed, range);     // per motor, per tick
//   esc::dshot_encode(esc::dshot_frame(v, false), *t, dma_buffer);     // 17 CCR values
//   auto p = esc::plan_pulse({esc::Protocol::kPwm, 400, timer_clk_hz, 0xFFFF});
//   CCR = esc::pulse_ticks(*p, esc::pulse_ns(cmd.output[i], cmd.armed, range));
#pragma once

#include <array>
#include <cstddef>
#include <cstdint>
#include <span>

#include "firmware/base/base.hpp"

namespace canopy::esc {

enum class Protocol : uint8_t { kPwm, kOneShot125, kDshot150, kDshot300, kDshot600 };
const char* to_string(Protocol p);
constexpr bool is_dshot(Protocol p) {
  return p == Protocol::kDshot150 || p == Protocol::kDshot300 || p == Protocol::kDshot600;
}

inline constexpr uint64_t kNsPerSecond = 1'000'000'000;
inline constexpr uint32_t kNsPerUs = 1000;

// ---- pulse protocols (PWM, OneShot125) -----------------------------------------------------
inline constexpr uint32_t kPwmMinPulseNs = 1000 * kNsPerUs;
inline constexpr uint32_t kPwmMaxPulseNs = 2000 * kNsPerUs;
inline constexpr uint32_t kPwmMinRateHz = 50;
inline constexpr uint32_t kPwmMaxRateHz = 490;
inline constexpr uint32_t kOneShot125MinPulseNs = 125 * kNsPerUs;
inline constexpr uint32_t kOneShot125MaxPulseNs = 250 * kNsPerUs;
inline constexpr uint32_t kOneShot125MinRateHz = 50;
inline constexpr uint32_t kOneShot125MaxRateHz = 4000;   // the period must still exceed 250 us
inline constexpr uint32_t kMinPulseSteps = 100;          // timer ticks between min and max pulse
inline constexpr uint32_t kMaxPrescaler = 65536;         // 16-bit PSC register + 1

// ---- DShot ---------------------------------------------------------------------------------
inline constexpr uint16_t kDshotDisarmed = 0;            // motor stop
inline constexpr uint16_t kDshotMaxCommand = 47;         // 1..47 are commands
inline constexpr uint16_t kDshotMinThrottle = 48;
inline constexpr uint16_t kDshotMaxThrottle = 2047;
inline constexpr std::size_t kDshotFrameBits = 16;
inline constexpr std::size_t kDshotBufferLength = kDshotFrameBits + 1;  // + trailing zero (line low)
// High time of a bit as a fraction of the bit period: "1" 3/4 (75 %), "0" 3/8 (37.5 %).
inline constexpr uint32_t kDshotOneHighNum = 3, kDshotOneHighDen = 4;
inline constexpr uint32_t kDshotZeroHighNum = 3, kDshotZeroHighDen = 8;
inline constexpr uint32_t kDshotMinBitTicks = 8;           // below this "0"/"1" blur together
inline constexpr uint32_t kDshotMaxBitrateErrorPermille = 20;  // 2 % bit-rate tolerance
inline constexpr uint32_t kDshotMinGapBits = 2;            // line low between frames (our margin)

constexpr uint32_t dshot_bitrate(Protocol p) {
  switch (p) {
    case Protocol::kDshot150: return 150'000;
    case Protocol::kDshot300: return 300'000;
    case Protocol::kDshot600: return 600'000;
    default: return 0;
  }
}

// Commands (value 1..47, sent while disarmed or at zero throttle; most need repeating, see the
// ESC firmware's DShot command spec).
enum class DshotCommand : uint16_t {
  kMotorStop = 0,
  kBeep1 = 1,
  kBeep2 = 2,
  kBeep3 = 3,
  kBeep4 = 4,
  kBeep5 = 5,
  kEscInfo = 6,
  kSpinDirection1 = 7,
  kSpinDirection2 = 8,
  k3dModeOff = 9,
  k3dModeOn = 10,
  kSettingsRequest = 11,
  kSaveSettings = 12,
  kSpinDirectionNormal = 20,
  kSpinDirectionReversed = 21,
};

enum class Error : uint8_t {
  kNotThisProtocol,       // a pulse planner given DShot or the reverse
  kRateOutOfRange,        // outside the protocol's update-rate range
  kRateTooHighForPulse,   // the period would not fit the longest pulse (or a DShot frame + gap)
  kTimerClockTooLow,      // too few ticks for the pulse range or a DShot bit
  kTimerClockTooHigh,     // the period does not fit the counter even at the largest prescaler
  kBitrateInexact,        // the timer clock cannot make the DShot bit rate within tolerance
  kBadTickRate,           // requested tick rate does not divide the timer clock
  kValueOutOfRange,       // DShot value > 2047
  kBadChecksum,           // decoding: CRC nibble wrong
  kBadRange,              // an OutputRange outside the protocol's limits
};
const char* to_string(Error e);

// ---- frames --------------------------------------------------------------------------------
// 4-bit checksum over the 12-bit (value << 1 | telemetry) word.
constexpr uint16_t dshot_checksum(uint16_t word12) {
  return static_cast<uint16_t>((word12 ^ (word12 >> 4) ^ (word12 >> 8)) & 0xFu);
}
// 16-bit frame: value (11 bits) | telemetry request (1 bit) | checksum (4 bits), MSB first on the
// wire. value must be <= 2047 (debug-asserted; use dshot_frame_checked for untrusted input).
constexpr uint16_t dshot_frame(uint16_t value, bool telemetry) {
  const uint16_t word = static_cast<uint16_t>((value & kDshotMaxThrottle) << 1 | (telemetry ? 1u : 0u));
  return static_cast<uint16_t>(word << 4 | dshot_checksum(word));
}
constexpr Expected<uint16_t, Error> dshot_frame_checked(uint32_t value, bool telemetry) {
  if (value > kDshotMaxThrottle) return unexpected(Error::kValueOutOfRange);
  return dshot_frame(static_cast<uint16_t>(value), telemetry);
}
constexpr uint16_t dshot_command_frame(DshotCommand c) {
  // Commands are sent with the telemetry bit set (the ESCs act on them only then).
  return dshot_frame(static_cast<uint16_t>(c), c != DshotCommand::kMotorStop);
}

struct DshotDecoded {
  uint16_t value = 0;
  bool telemetry = false;
};
constexpr Expected<DshotDecoded, Error> dshot_decode(uint16_t frame) {
  const uint16_t word = static_cast<uint16_t>(frame >> 4);
  if (dshot_checksum(word) != (frame & 0xFu)) return unexpected(Error::kBadChecksum);
  return DshotDecoded{static_cast<uint16_t>(word >> 1), (word & 1u) != 0};
}

// ---- timer planning ------------------------------------------------------------------------
struct PulseConfig {
  Protocol protocol = Protocol::kPwm;
  uint32_t rate_hz = 0;            // output update rate
  uint32_t timer_clock_hz = 0;     // clock into the timer's prescaler
  uint32_t counter_max = 0xFFFF;   // largest counter value (0xFFFF: 16-bit, 0xFFFFFFFF: 32-bit)
  uint32_t tick_hz = 0;            // 0: choose; else the counter tick wanted (must divide clock)
};
struct PulseTiming {
  uint32_t prescaler = 1;          // divider (PSC register = prescaler - 1)
  uint32_t tick_hz = 0;            // timer_clock_hz / prescaler
  uint32_t period_ticks = 0;       // ARR = period_ticks - 1
  uint32_t min_pulse_ticks = 0;
  uint32_t max_pulse_ticks = 0;
};
// Picks the smallest exact divider of the timer clock whose period fits the counter (most
// resolution), unless tick_hz is given. Rejects rates outside the protocol's range, a period
// that does not exceed the longest pulse, and fewer than kMinPulseSteps ticks of throttle range.
Expected<PulseTiming, Error> plan_pulse(const PulseConfig& config);
// Compare value for a pulse width (rounded to the nearest tick).
constexpr uint32_t pulse_ticks(const PulseTiming& t, uint32_t pulse_ns) {
  return static_cast<uint32_t>((static_cast<uint64_t>(pulse_ns) * t.tick_hz + kNsPerSecond / 2) /
                               kNsPerSecond);
}

struct DshotConfig {
  Protocol protocol = Protocol::kDshot600;
  uint32_t timer_clock_hz = 0;
  uint32_t counter_max = 0xFFFF;
  uint32_t rate_hz = 0;            // frames per second (0: not checked)
};
struct DshotTiming {
  uint32_t prescaler = 1;          // PSC = prescaler - 1
  uint32_t bit_ticks = 0;          // ARR = bit_ticks - 1 (one bit period)
  uint32_t one_high_ticks = 0;     // compare value for a "1"
  uint32_t zero_high_ticks = 0;    // compare value for a "0"
  uint32_t actual_bitrate = 0;     // tick rate / bit_ticks (rounded)
  uint32_t frame_ns = 0;           // 16 bit periods
};
Expected<DshotTiming, Error> plan_dshot(const DshotConfig& config);

// Per-bit compare values, MSB first, then one 0 (the line stays low after the frame).
template <typename T>
constexpr void dshot_encode(uint16_t frame, const DshotTiming& t,
                            std::span<T, kDshotBufferLength> out) {
  for (std::size_t i = 0; i < kDshotFrameBits; ++i) {
    const bool one = ((frame >> (kDshotFrameBits - 1 - i)) & 1u) != 0;
    out[i] = static_cast<T>(one ? t.one_high_ticks : t.zero_high_ticks);
  }
  out[kDshotFrameBits] = 0;
}

// ---- normalised output -> protocol value ---------------------------------------------------
// Units: pulse protocols nanoseconds of pulse, DShot the 11-bit value.
struct OutputRange {
  uint32_t disarmed = 0;   // sent while disarmed
  uint32_t min = 0;        // armed, output 0 (idle)
  uint32_t max = 0;        // armed, output 1
};
OutputRange default_range(Protocol p);
// disarmed <= min < max, all within the protocol's limits (DShot: disarmed 0, 48 <= min).
Status<Error> validate_range(Protocol p, const OutputRange& r);

// The default range with the armed minimum raised by an idle share of the throttle span
// (Betaflight's dshot_idle_value 5.5 % -> idle 0.055: DShot min 48 + 0.055 * 1999 = 158).
// idle must be finite and in [0, 0.5); otherwise kBadRange.
Expected<OutputRange, Error> range_with_idle(Protocol p, float idle);
inline constexpr float kMaxIdleFraction = 0.5f;

// Armed: min + x * (max - min), x clamped to [0, 1] (the mixer already normalises; a non-finite
// x gives min, i.e. idle, never a full-power pulse). Disarmed: the disarmed value.
uint32_t output_value(float x, bool armed, const OutputRange& r);
inline uint32_t pulse_ns(float x, bool armed, const OutputRange& r) { return output_value(x, armed, r); }
inline uint16_t dshot_value(float x, bool armed, const OutputRange& r) {
  return static_cast<uint16_t>(output_value(x, armed, r) & kDshotMaxThrottle);
}

}  // namespace canopy::esc

#include "firmware/esc/esc.hpp"

namespace canopy::esc {
namespace {

constexpr uint32_t kPermille = 1000;

struct PulseLimits {
  uint32_t min_pulse_ns;
  uint32_t max_pulse_ns;
  uint32_t min_rate_hz;
  uint32_t max_rate_hz;
};

constexpr PulseLimits pulse_limits(Protocol p) {
  if (p == Protocol::kOneShot125) {
    return {kOneShot125MinPulseNs, kOneShot125MaxPulseNs, kOneShot125MinRateHz, kOneShot125MaxRateHz};
  }
  return {kPwmMinPulseNs, kPwmMaxPulseNs, kPwmMinRateHz, kPwmMaxRateHz};
}

constexpr uint32_t div_round(uint64_t num, uint64_t den) {
  return static_cast<uint32_t>((num + den / 2) / den);
}

constexpr bool fits_counter(uint64_t period_ticks, uint32_t counter_max) {
  return period_ticks >= 1 && period_ticks - 1 <= counter_max;
}

}  // namespace

const char* to_string(Protocol p) {
  switch (p) {
    case Protocol::kPwm: return "PWM";
    case Protocol::kOneShot125: return "ONESHOT125";
    case Protocol::kDshot150: return "DSHOT150";
    case Protocol::kDshot300: return "DSHOT300";
    case Protocol::kDshot600: return "DSHOT600";
  }
  return "?";
}

const char* to_string(Error e) {
  switch (e) {
    case Error::kNotThisProtocol: return "wrong protocol for this encoder";
    case Error::kRateOutOfRange: return "update rate outside the protocol's range";
    case Error::kRateTooHighForPulse: return "update rate too high for the pulse/frame length";
    case Error::kTimerClockTooLow: return "timer clock too low for the required resolution";
    case Error::kTimerClockTooHigh: return "period does not fit the timer counter";
    case Error::kBitrateInexact: return "timer clock cannot make the DShot bit rate";
    case Error::kBadTickRate: return "tick rate does not divide the timer clock";
    case Error::kValueOutOfRange: return "DShot value above 2047";
    case Error::kBadChecksum: return "DShot checksum mismatch";
    case Error::kBadRange: return "output range outside the protocol's limits";
  }
  return "?";
}

Expected<PulseTiming, Error> plan_pulse(const PulseConfig& c) {
  if (c.protocol != Protocol::kPwm && c.protocol != Protocol::kOneShot125) {
    return unexpected(Error::kNotThisProtocol);
  }
  const PulseLimits lim = pulse_limits(c.protocol);
  if (c.rate_hz < lim.min_rate_hz || c.rate_hz > lim.max_rate_hz) {
    return unexpected(Error::kRateOutOfRange);
  }
  const uint64_t period_ns = kNsPerSecond / c.rate_hz;
  if (period_ns <= lim.max_pulse_ns) return unexpected(Error::kRateTooHighForPulse);
  if (c.timer_clock_hz == 0) return unexpected(Error::kTimerClockTooLow);

  PulseTiming t;
  if (c.tick_hz != 0) {
    if (c.tick_hz > c.timer_clock_hz || c.timer_clock_hz % c.tick_hz != 0 ||
        c.timer_clock_hz / c.tick_hz > kMaxPrescaler) {
      return unexpected(Error::kBadTickRate);
    }
    t.prescaler = c.timer_clock_hz / c.tick_hz;
    t.tick_hz = c.tick_hz;
    const uint64_t period = div_round(t.tick_hz, c.rate_hz);
    if (!fits_counter(period, c.counter_max)) return unexpected(Error::kTimerClockTooHigh);
    t.period_ticks = static_cast<uint32_t>(period);
  } else {
    bool found = false;
    for (uint32_t p = 1; p <= kMaxPrescaler && !found; ++p) {  // init-time search, bounded
      if (c.timer_clock_hz % p != 0) continue;
      const uint32_t tick = c.timer_clock_hz / p;
      const uint64_t period = div_round(tick, c.rate_hz);
      if (fits_counter(period, c.counter_max)) {
        t.prescaler = p;
        t.tick_hz = tick;
        t.period_ticks = static_cast<uint32_t>(period);
        found = true;
      }
    }
    if (!found) return unexpected(Error::kTimerClockTooHigh);
  }
  t.min_pulse_ticks = pulse_ticks(t, lim.min_pulse_ns);
  t.max_pulse_ticks = pulse_ticks(t, lim.max_pulse_ns);
  if (t.max_pulse_ticks - t.min_pulse_ticks < kMinPulseSteps) {
    return unexpected(Error::kTimerClockTooLow);
  }
  return t;
}

Expected<DshotTiming, Error> plan_dshot(const DshotConfig& c) {
  if (!is_dshot(c.protocol)) return unexpected(Error::kNotThisProtocol);
  const uint32_t bitrate = dshot_bitrate(c.protocol);
  if (c.timer_clock_hz / bitrate < kDshotMinBitTicks) return unexpected(Error::kTimerClockTooLow);
  DshotTiming t;
  bool found = false;
  uint32_t tick = 0;
  for (uint32_t p = 1; p <= kMaxPrescaler && !found; ++p) {  // init-time search, bounded
    if (c.timer_clock_hz % p != 0) continue;
    tick = c.timer_clock_hz / p;
    const uint32_t bit = div_round(tick, bitrate);
    if (bit < kDshotMinBitTicks) break;  // larger prescalers only get coarser
    if (fits_counter(bit, c.counter_max)) {
      t.prescaler = p;
      t.bit_ticks = bit;
      found = true;
    }
  }
  if (!found) return unexpected(Error::kTimerClockTooHigh);
  t.actual_bitrate = div_round(tick, t.bit_ticks);
  const uint32_t err = t.actual_bitrate > bitrate ? t.actual_bitrate - bitrate : bitrate - t.actual_bitrate;
  if (static_cast<uint64_t>(err) * kPermille > static_cast<uint64_t>(bitrate) * kDshotMaxBitrateErrorPermille) {
    return unexpected(Error::kBitrateInexact);
  }
  t.one_high_ticks = div_round(static_cast<uint64_t>(t.bit_ticks) * kDshotOneHighNum, kDshotOneHighDen);
  t.zero_high_ticks = div_round(static_cast<uint64_t>(t.bit_ticks) * kDshotZeroHighNum, kDshotZeroHighDen);
  const uint64_t tick_ns_scaled = static_cast<uint64_t>(t.bit_ticks) * kNsPerSecond;  // / tick = bit ns
  t.frame_ns = div_round(tick_ns_scaled * kDshotFrameBits, tick);
  if (c.rate_hz != 0) {
    const uint64_t period_ns = kNsPerSecond / c.rate_hz;
    if (period_ns < div_round(tick_ns_scaled * (kDshotFrameBits + kDshotMinGapBits), tick)) {
      return unexpected(Error::kRateTooHighForPulse);
    }
  }
  return t;
}

OutputRange default_range(Protocol p) {
  if (is_dshot(p)) return {kDshotDisarmed, kDshotMinThrottle, kDshotMaxThrottle};
  const PulseLimits lim = pulse_limits(p);
  return {lim.min_pulse_ns, lim.min_pulse_ns, lim.max_pulse_ns};
}

Status<Error> validate_range(Protocol p, const OutputRange& r) {
  if (is_dshot(p)) {
    if (r.disarmed != kDshotDisarmed || r.min < kDshotMinThrottle || r.max > kDshotMaxThrottle ||
        r.min >= r.max) {
      return unexpected(Error::kBadRange);
    }
    return {};
  }
  const PulseLimits lim = pulse_limits(p);
  if (r.disarmed < lim.min_pulse_ns || r.disarmed > r.min || r.min >= r.max ||
      r.max > lim.max_pulse_ns) {
    return unexpected(Error::kBadRange);
  }
  return {};
}

Expected<OutputRange, Error> range_with_idle(Protocol p, float idle) {
  if (!(idle >= 0.0f && idle < kMaxIdleFraction)) return unexpected(Error::kBadRange);  // NaN too
  OutputRange r = default_range(p);
  const float span = static_cast<float>(r.max - r.min);
  r.min += static_cast<uint32_t>(idle * span + 0.5f);
  if (auto v = validate_range(p, r); !v) return unexpected(v.error());
  return r;
}

uint32_t output_value(float x, bool armed, const OutputRange& r) {
  if (!armed) return r.disarmed;
  if (!(x > 0.0f)) return r.min;  // also catches NaN: idle, never full power
  if (x >= 1.0f) return r.max;
  const float span = static_cast<float>(r.max - r.min);
  return r.min + static_cast<uint32_t>(x * span + 0.5f);
}

}  // namespace canopy::esc

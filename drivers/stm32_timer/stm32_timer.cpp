#include "drivers/stm32_timer/stm32_timer.hpp"

namespace canopy::stm32 {
namespace {
constexpr uint32_t kMaxDmaStream = 7, kMaxDmaChannel = 7;
// Stream flag bit offsets within LISR/HISR (streams 0..3 / 4..7).
constexpr uint32_t kFlagShift[4] = {0, 6, 16, 22};
constexpr uint32_t kDcrDbaShift = 0, kDcrDblShift = 8;
}  // namespace

const char* to_string(MotorError e) {
  switch (e) {
    case MotorError::kBadConfig: return "motor timer: bad channel, count or DMA configuration";
    case MotorError::kTiming: return "motor timer: protocol timing not reachable from the timer clock";
    case MotorError::kDmaBusy: return "motor timer: DMA stream did not stop";
  }
  return "unknown";
}

uintptr_t MotorTimer::dma_stream_base() const {
  return cfg_.dma_base + dma::kStream0 + dma::kStreamStride * cfg_.dma_stream;
}

Status<MotorError> MotorTimer::init(const MotorTimerConfig& c) {
  started_ = false;
  if (c.motor_count == 0 || c.motor_count > kMaxChannels || c.timer_base == 0) {
    return unexpected(MotorError::kBadConfig);
  }
  uint8_t lo = 4, hi = 1;
  for (uint8_t i = 0; i < c.motor_count; ++i) {
    const uint8_t ch = c.channels[i];
    if (ch < 1 || ch > 4) return unexpected(MotorError::kBadConfig);
    for (uint8_t j = 0; j < i; ++j) {
      if (c.channels[j] == ch) return unexpected(MotorError::kBadConfig);
    }
    lo = ch < lo ? ch : lo;
    hi = ch > hi ? ch : hi;
  }
  const bool dshot = esc::is_dshot(c.protocol);
  if (dshot && (c.dma_base == 0 || c.dma_stream > kMaxDmaStream || c.dma_channel > kMaxDmaChannel)) {
    return unexpected(MotorError::kBadConfig);
  }
  range_ = (c.range.max == 0) ? esc::default_range(c.protocol) : c.range;
  if (const auto v = esc::validate_range(c.protocol, range_); !v) {
    timing_error_ = v.error();
    return unexpected(MotorError::kTiming);
  }

  uint32_t prescaler = 1, period = 0;
  if (dshot) {
    const auto t = esc::plan_dshot({c.protocol, c.timer_clock_hz, 0xFFFF, c.rate_hz});
    if (!t) {
      timing_error_ = t.error();
      return unexpected(MotorError::kTiming);
    }
    dshot_ = *t;
    prescaler = dshot_.prescaler;
    period = dshot_.bit_ticks;
  } else {
    const auto t = esc::plan_pulse({c.protocol, c.rate_hz, c.timer_clock_hz, 0xFFFF, 0});
    if (!t) {
      timing_error_ = t.error();
      return unexpected(MotorError::kTiming);
    }
    pulse_ = *t;
    prescaler = pulse_.prescaler;
    period = pulse_.period_ticks;
  }
  cfg_ = c;
  first_channel_ = lo;
  burst_channels_ = static_cast<uint8_t>(hi - lo + 1);

  const uintptr_t t = c.timer_base;
  mmio_.write32(t + tim::kCr1, 0);
  mmio_.write32(t + tim::kPsc, prescaler - 1);
  mmio_.write32(t + tim::kArr, period - 1);
  for (uint8_t i = 0; i < c.motor_count; ++i) {
    const uint32_t ch = c.channels[i] - 1u;           // 0..3
    const uintptr_t ccmr = t + (ch < 2 ? tim::kCcmr1 : tim::kCcmr2);
    const uint32_t shift = (ch % 2) * 8;
    mmio_.modify32(ccmr, 0xFFu << shift, ((tim::kOcModePwm1 << 4) | tim::kOcPreload) << shift);
    mmio_.modify32(t + tim::kCcer, 0xFu << (4 * ch), 1u << (4 * ch));   // CCxE, active high
    mmio_.write32(t + tim::kCcr1 + 4 * ch, 0);
  }
  if (c.advanced_timer) mmio_.modify32(t + tim::kBdtr, 0, tim::kBdtrMoe);
  if (dshot) {
    // Burst: DBA = CCR(first) offset in words, DBL = channels - 1.
    const uint32_t dba = static_cast<uint32_t>(tim::kCcr1 / 4) + (first_channel_ - 1u);
    mmio_.write32(t + tim::kDcr, (dba << kDcrDbaShift) | ((burst_channels_ - 1u) << kDcrDblShift));
    mmio_.modify32(t + tim::kDier, 0, tim::kDierUde);
    const uintptr_t s = dma_stream_base();
    mmio_.write32(s + dma::kSxCr, 0);
    mmio_.write32(s + dma::kSxPar, static_cast<uint32_t>(t + tim::kDmar));
    mmio_.write32(s + dma::kSxFcr, 0);   // direct mode
  }
  mmio_.write32(t + tim::kEgr, tim::kEgrUg);           // load PSC/ARR now
  mmio_.write32(t + tim::kCr1, tim::kCr1Arpe | tim::kCr1Cen);
  started_ = true;

  hal::MotorCommand idle;
  idle.count = c.motor_count;
  idle.armed = false;
  write(idle);
  return {};
}

void MotorTimer::start_dma() {
  const uintptr_t s = dma_stream_base();
  mmio_.modify32(s + dma::kSxCr, dma::kCrEn, 0);
  if (!mmio_.wait_for(s + dma::kSxCr, dma::kCrEn, 0, kDmaStopPolls)) {
    dma_busy_.bump();   // previous frame still going: skip this one (next tick retries)
    return;
  }
  const uint32_t stream = cfg_.dma_stream;
  const uintptr_t ifcr = cfg_.dma_base + (stream < 4 ? dma::kLifcr : dma::kHifcr);
  mmio_.write32(ifcr, dma::kStreamFlags << kFlagShift[stream % 4]);
  mmio_.write32(s + dma::kSxM0ar, static_cast<uint32_t>(reinterpret_cast<uintptr_t>(buffer_.data())));
  mmio_.write32(s + dma::kSxNdtr, static_cast<uint32_t>(esc::kDshotBufferLength * burst_channels_));
  mmio_.write32(s + dma::kSxCr, (uint32_t{cfg_.dma_channel} << dma::kCrChselShift) |
                                    dma::kCrPlHigh | dma::kCrMsize32 | dma::kCrPsize32 |
                                    dma::kCrMinc | dma::kCrDirMemToPeriph | dma::kCrEn);
}

void MotorTimer::write(const hal::MotorCommand& cmd) {
  if (!started_) return;
  const bool dshot = esc::is_dshot(cfg_.protocol);
  std::array<uint32_t, esc::kDshotBufferLength> bits{};
  for (uint8_t i = 0; i < cfg_.motor_count; ++i) {
    // Motors the command does not cover get the disarmed value (never a stale throttle).
    const bool covered = i < cmd.count && i < hal::kMaxMotors;
    const float x = covered ? cmd.output[i] : 0.0f;
    const bool armed = covered && cmd.armed;
    const uint32_t ch = cfg_.channels[i] - 1u;
    if (dshot) {
      const uint16_t frame = esc::dshot_frame(esc::dshot_value(x, armed, range_), false);
      esc::dshot_encode<uint32_t>(frame, dshot_, std::span<uint32_t, esc::kDshotBufferLength>(bits));
      const uint32_t k = cfg_.channels[i] - first_channel_;
      for (std::size_t b = 0; b < esc::kDshotBufferLength; ++b) {
        buffer_[b * burst_channels_ + k] = bits[b];
      }
    } else {
      mmio_.write32(cfg_.timer_base + tim::kCcr1 + 4 * ch,
                    esc::pulse_ticks(pulse_, esc::pulse_ns(x, armed, range_)));
    }
  }
  if (dshot) start_dma();
}

}  // namespace canopy::stm32

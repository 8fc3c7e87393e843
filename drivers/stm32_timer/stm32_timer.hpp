// stm32_timer: motor outputs on one STM32 timer (up to 4 channels) as hal::EscOutput:
// PWM, OneShot125 (compare registers) or DShot150/300/600 (DMA burst: the timer's update
// request makes one DMA stream write CCR1..CCRn through DMAR once per bit). Timing and frames
// come from firmware/esc; this module only programs registers. write() never blocks longer
// than kDmaStopPolls polls. Never allocates; the DShot buffer is a member (place the object
// in DMA-capable SRAM, never in CCM). Not for interrupts.
#pragma once

#include <array>
#include <cstddef>
#include <cstdint>

#include "drivers/stm32/stm32.hpp"
#include "firmware/base/base.hpp"
#include "firmware/esc/esc.hpp"
#include "firmware/hal/hal.hpp"

namespace canopy::stm32 {

namespace tim {
inline constexpr uintptr_t kCr1 = 0x00, kDier = 0x0C, kSr = 0x10, kEgr = 0x14, kCcmr1 = 0x18,
                           kCcmr2 = 0x1C, kCcer = 0x20, kCnt = 0x24, kPsc = 0x28, kArr = 0x2C,
                           kCcr1 = 0x34, kBdtr = 0x44, kDcr = 0x48, kDmar = 0x4C;
inline constexpr uint32_t kCr1Cen = 1u << 0, kCr1Arpe = 1u << 7;
inline constexpr uint32_t kDierUde = 1u << 8;
inline constexpr uint32_t kEgrUg = 1u << 0;
inline constexpr uint32_t kBdtrMoe = 1u << 15;
inline constexpr uint32_t kOcModePwm1 = 6, kOcPreload = 1u << 3;
}  // namespace tim

namespace dma {
inline constexpr uintptr_t kLisr = 0x00, kHisr = 0x04, kLifcr = 0x08, kHifcr = 0x0C;
inline constexpr uintptr_t kStream0 = 0x10, kStreamStride = 0x18;
inline constexpr uintptr_t kSxCr = 0x00, kSxNdtr = 0x04, kSxPar = 0x08, kSxM0ar = 0x0C,
                           kSxFcr = 0x14;
inline constexpr uint32_t kCrEn = 1u << 0, kCrDirMemToPeriph = 1u << 6, kCrMinc = 1u << 10,
                          kCrPsize32 = 2u << 11, kCrMsize32 = 2u << 13, kCrPlHigh = 2u << 16,
                          kCrChselShift = 25;
inline constexpr uint32_t kStreamFlags = 0x3Du;   // FEIF DMEIF TEIF HTIF TCIF
}  // namespace dma

struct MotorTimerConfig {
  esc::Protocol protocol = esc::Protocol::kDshot600;
  uint32_t rate_hz = 1000;            // update rate (pulse protocols) / frame rate (DShot)
  uintptr_t timer_base = 0;
  uint32_t timer_clock_hz = 0;        // clock into the timer (2 x pclk when APB prescaled)
  bool advanced_timer = false;        // TIM1/TIM8: main output enable (BDTR.MOE) needed
  uint8_t motor_count = 4;            // 1..4; motor i drives channel channels[i]
  std::array<uint8_t, 4> channels{1, 2, 3, 4};
  uintptr_t dma_base = 0;             // DShot only: DMA controller and stream/channel of
  uint8_t dma_stream = 0;             // this timer's UP request
  uint8_t dma_channel = 0;
  esc::OutputRange range{};           // zero: esc::default_range(protocol)
};

enum class MotorError : uint8_t { kBadConfig, kTiming, kDmaBusy };
const char* to_string(MotorError e);

class MotorTimer final : public hal::EscOutput {
 public:
  static constexpr std::size_t kMaxChannels = 4;
  static constexpr uint32_t kDmaStopPolls = 1000;
  static constexpr std::size_t kDshotWords = esc::kDshotBufferLength * kMaxChannels;

  explicit MotorTimer(Mmio& mmio) : mmio_(mmio) {}

  // Validates the configuration and the timing (esc::plan_*), then programs timer (and DMA).
  // Outputs start at the disarmed value. On error nothing is started; timing_error() says why.
  Status<MotorError> init(const MotorTimerConfig& config);
  void write(const hal::MotorCommand& cmd) override;

  esc::Error timing_error() const { return timing_error_; }
  const esc::DshotTiming& dshot_timing() const { return dshot_; }
  const esc::PulseTiming& pulse_timing() const { return pulse_; }
  // DShot burst buffer: word [bit * channels_in_burst + k] goes to CCR(first + k).
  const std::array<uint32_t, kDshotWords>& dma_buffer() const { return buffer_; }
  uint32_t dma_busy_skips() const { return dma_busy_.value; }
  bool started() const { return started_; }

 private:
  uintptr_t dma_stream_base() const;
  void start_dma();

  Mmio& mmio_;
  MotorTimerConfig cfg_{};
  esc::OutputRange range_{};
  esc::DshotTiming dshot_{};
  esc::PulseTiming pulse_{};
  esc::Error timing_error_ = esc::Error::kBadRange;
  uint8_t first_channel_ = 1;      // burst starts at CCR(first_channel_)
  uint8_t burst_channels_ = 0;     // CCR registers written per update
  bool started_ = false;
  alignas(4) std::array<uint32_t, kDshotWords> buffer_{};
  SaturatingCounter dma_busy_;
};

}  // namespace canopy::stm32

// MatekF405 board definition: pins, buses, timers, DMA streams and sensor orientation as
// data (like a Betaflight target / ArduPilot hwdef). Facts from the MATEKF405 (STD) target:
// 8 MHz HSE, MPU6000 on SPI1 (CS PC2, INT PC3) rotated 180 deg about Z, motors S1..S4 on
// PC6..PC9; USART3 RX (PC11) takes the camera co-processor. Only this file changes for a board
// with the same MCU and a different layout.
#pragma once

#include <array>
#include <cstdint>

#include "drivers/stm32/stm32.hpp"

namespace canopy::boards::matekf405 {

using stm32::Pin;
using stm32::Port;

struct UartDef {
  uintptr_t base;
  stm32::rcc::Enable clock;
  Pin tx, rx;
  uint8_t af;
  uint32_t irq;
  uint32_t baud;
};
struct SpiDef {
  uintptr_t base;
  stm32::rcc::Enable clock;
  Pin sck, miso, mosi, cs;
  uint8_t af;
  uint32_t max_hz;          // device limit for register access (MPU6000: 1 MHz config)
  uint32_t data_hz;         // sensor-read clock (MPU6000: 20 MHz data registers)
};
struct MotorDef {
  Pin pin;
  uint8_t af;
  uint8_t channel;          // timer channel 1..4
};
struct MotorTimerDef {
  uintptr_t timer_base;
  stm32::rcc::Enable timer_clock;
  bool on_apb2;             // timer clock domain (TIM1/8/9..11: APB2)
  uintptr_t dma_base;       // DShot burst: TIMx_UP request drives DMAR
  stm32::rcc::Enable dma_clock;
  uint8_t dma_stream;
  uint8_t dma_channel;
  std::array<MotorDef, 4> motors;
};
struct CanDef {
  uintptr_t base;
  stm32::rcc::Enable clock;
  Pin tx, rx;
  uint8_t af;
  uint32_t bitrate;
};
// Sensor rotation as a signed axis permutation: body[i] = sign[i] * sensor[axis[i]].
struct Orientation {
  std::array<uint8_t, 3> axis;
  std::array<int8_t, 3> sign;
};
struct FlashParamsDef {
  uintptr_t address;        // must match FLASH_PARAMS in stm32f405.ld
  uint32_t size;
  uint8_t sector;
};

struct BoardDef {
  const char* name;
  stm32::ClockConfig clocks;
  UartDef console;
  UartDef camera_link;      // camera co-processor frames (drivers/stm32_frame_uart), RX only
  SpiDef imu_spi;
  SpiDef log_flash;         // SPI NOR flash for flight logs (drivers/spi_nor)
  Orientation imu_orientation;
  MotorTimerDef motor_timer;
  CanDef can;
  FlashParamsDef params;
  Pin status_led;
  bool status_led_active_low;
  uint32_t watchdog_ms;
};

inline constexpr BoardDef kBoard{
    .name = "MatekF405",
    .clocks = {},   // HSE 8 MHz -> PLL 168 MHz, APB1 42 MHz, APB2 84 MHz (defaults)
    .console = {stm32::addr::kUsart1, stm32::rcc::kUsart1, {Port::kA, 9}, {Port::kA, 10}, 7, 37,
                115'200},
    // RX3 pad (PC11, AF7) at 2 Mbaud: BRR 21 from APB1's 42 MHz (docs/boards.md section 7).
    .camera_link = {stm32::addr::kUsart3, stm32::rcc::kUsart3, {Port::kC, 10}, {Port::kC, 11}, 7,
                    39, 2'000'000},
    .imu_spi = {stm32::addr::kSpi1, stm32::rcc::kSpi1, {Port::kA, 5}, {Port::kA, 6},
                {Port::kA, 7}, {Port::kC, 2}, 5, 1'000'000, 20'000'000},
    // Flight-log flash: SPI3 SCK PB3, MISO PB4, MOSI PB5 (AF6), CS PC0 (Betaflight,
    // src/main/target/MATEKF405/target.h: FLASH_SPI_INSTANCE SPI3, FLASH_CS_PIN PC0). The
    // MATEKF405 STD modelled above has an SD card on that bus (CS PC1) instead; the
    // MATEKF405-CTR and -AIO variants of the same target carry a 16 MiB W25Q128 at PC0, the
    // chip modelled here (the boot probe finds no chip on an STD board and logs to RAM).
    // SPI3 sits on APB1 (42 MHz): 21 MHz, the fastest divider, for reads and programs.
    .log_flash = {stm32::addr::kSpi3, stm32::rcc::kSpi3, {Port::kB, 3}, {Port::kB, 4},
                  {Port::kB, 5}, {Port::kC, 0}, 6, 21'000'000, 21'000'000},
    .imu_orientation = {{0, 1, 2}, {-1, -1, 1}},   // CW180: x -> -x, y -> -y
    .motor_timer = {stm32::addr::kTim8, stm32::rcc::kTim8, true, stm32::addr::kDma2,
                    stm32::rcc::kDma2, 1, 7,
                    {{{{Port::kC, 6}, 3, 1}, {{Port::kC, 7}, 3, 2}, {{Port::kC, 8}, 3, 3},
                      {{Port::kC, 9}, 3, 4}}}},
    .can = {stm32::addr::kCan1, stm32::rcc::kCan1, {Port::kB, 9}, {Port::kB, 8}, 9, 1'000'000},
    .params = {0x08004000, 16 * 1024, 1},
    .status_led = {Port::kA, 14},
    .status_led_active_low = true,
    .watchdog_ms = 1000,   // > a worst-case 16 KB sector erase (0.5 s) even with a fast LSI
};

}  // namespace canopy::boards::matekf405

// The FlightCore step on a Cortex-M4 (QEMU netduinoplus2 = STM32F405), built by
// bench/flight/m4_qemu.sh against one tree's matekf405 libraries (this tree's, or the core
// before issue 21 for the comparison). The same flight as flight_steps (tests/unit/flight/
// rig.hpp: the host board's scripted fakes around the QuadModel plant, no heap): settle, arm,
// take off in altitude hold, then kSteps 1 ms steps timed with SysTick, plant included.
// Under `-icount shift=0` QEMU runs one instruction per virtual ns, so ticks / (calibration
// ticks / 4e6) = instructions. Prints over USART1:
//   FLIGHTM4 spin4M <ticks> steps <ticks> plant <ticks> altitude_mm <n>   (hex)
#include <cstdint>

#include "boards/host/host.hpp"
#include "firmware/flight/flight.hpp"

namespace canopy {
[[noreturn]] void assert_failed(const char*, int, const char*) {
  while (true) {
  }
}
}  // namespace canopy

namespace {
using namespace canopy;
using boards::host::FakeClock;
using boards::host::QuadModel;
using boards::host::RecordingEsc;

constexpr uint32_t kSteps = 1000;
constexpr uint32_t kStepUs = 1000;
constexpr uint32_t kSettleMs = 3300;   // = rig.hpp: AHRS convergence + gyro calibration
constexpr float kFlowIntervalS = 0.02f;
constexpr uintptr_t kUsart1 = 0x40011000;
constexpr uintptr_t kSysTick = 0xE000E010;
constexpr uint32_t kSysTickMax = 0x00FFFFFF;
volatile uint32_t& reg(uintptr_t a) { return *reinterpret_cast<volatile uint32_t*>(a); }
void putc_(char c) {
  while (!(reg(kUsart1) & (1u << 7))) {
  }
  reg(kUsart1 + 4) = static_cast<uint8_t>(c);
}
void puts_(const char* s) {
  while (*s) putc_(*s++);
}
void hex(uint32_t v) {
  const char* d = "0123456789abcdef";
  for (int i = 7; i >= 0; --i) putc_(d[(v >> (4 * i)) & 15]);
}
__attribute__((noinline)) void spin(uint32_t n) {  // subs + bne: 2 instructions per iteration
  __asm volatile("1: subs %0, %0, #1\n bne 1b" : "+r"(n) : : "cc");
}
uint32_t elapsed() { return kSysTickMax - reg(kSysTick + 8); }
void restart() { reg(kSysTick + 8) = 0; }

// rig.hpp's devices, statically allocated.
FakeClock g_clock;
QuadModel g_quad;
boards::host::ScriptedImu g_imu{g_clock, 1000};
boards::host::ScriptedMag g_mag{g_clock, 100};
boards::host::ScriptedRange g_range{g_clock, 50};
boards::host::ScriptedFlow g_flow{g_clock, 50};
boards::host::ScriptedPilot g_pilot{g_clock, 50};
RecordingEsc g_esc;
hal::PilotSticks g_sticks{};

flight::FlightCore* make_core() {
  g_imu.set_generator([](uint64_t, hal::ImuSample& s) { g_quad.imu(s); });
  g_mag.set_generator([](uint64_t, hal::MagSample& s) { g_quad.mag(s); });
  g_range.set_generator([](uint64_t, hal::RangeSample& s) { g_quad.range(s); });
  g_flow.set_generator([](uint64_t, hal::FlowSample& s) { g_quad.flow(kFlowIntervalS, s); });
  g_pilot.set_generator([](uint64_t, hal::PilotSticks& s) {
    const uint64_t t = s.timestamp_us;
    s = g_sticks;
    s.timestamp_us = t;
  });
  g_clock.set(1000);
  flight::Devices d;
  d.clock = &g_clock;
  d.imu = &g_imu;
  d.mag = &g_mag;
  d.range = &g_range;
  d.flow = &g_flow;
  d.pilot = &g_pilot;
  d.esc = &g_esc;
  flight::Options o;
  o.board_name = "m4";
  alignas(flight::FlightCore) static unsigned char storage[sizeof(flight::FlightCore)];
  return new (storage) flight::FlightCore(d, o);
}

void step(flight::FlightCore& core) {
  g_quad.step(g_esc.last(), static_cast<float>(kStepUs) * 1e-6f);
  g_clock.advance(kStepUs);
  core.run_until(g_clock.now_us());
}
void run_ms(flight::FlightCore& core, uint32_t ms) {
  for (uint32_t i = 0; i < ms; ++i) step(core);
}
}  // namespace

extern "C" int canopy_board_main() {
  reg(0x40023844) |= (1u << 4);                   // RCC APB2ENR USART1EN
  reg(kUsart1 + 0x0C) = (1u << 13) | (1u << 3);   // UE | TE
  flight::FlightCore& core = *make_core();
  if (!core.init()) {
    puts_("FLIGHTM4 FAIL init\n");
    while (true) {
    }
  }
  // rig.hpp's take_off_althold(2.0f).
  g_sticks.mode = static_cast<hal::ModeSwitch>(vehicle::Mode::kAltitudeHold);
  run_ms(core, kSettleMs);
  g_sticks.arm = true;
  run_ms(core, 100);
  g_sticks.throttle = 0.9f;
  for (uint32_t i = 0; i < 6000 && g_quad.altitude_m() <= 1.9f; ++i) step(core);
  g_sticks.throttle = 0.5f;
  run_ms(core, 3000);

  reg(kSysTick + 4) = kSysTickMax;
  reg(kSysTick) = 5;   // CPU clock, no interrupt
  restart();
  spin(2000000);
  const uint32_t cal = elapsed();
  restart();
  for (uint32_t k = 0; k < kSteps; ++k) step(core);
  const uint32_t steps = elapsed();
  // The plant alone, the same number of times (its cost is the same for any core).
  hal::MotorCommand hover = g_esc.last();
  QuadModel plant = g_quad;
  restart();
  for (uint32_t k = 0; k < kSteps; ++k) plant.step(hover, static_cast<float>(kStepUs) * 1e-6f);
  const uint32_t plant_ticks = elapsed();
  const float alt = g_quad.altitude_m();
  puts_("FLIGHTM4 spin4M ");
  hex(cal);
  puts_(" steps ");
  hex(steps);
  puts_(" plant ");
  hex(plant_ticks);
  puts_(" altitude_mm ");
  hex(static_cast<uint32_t>(alt > 0.0f ? alt * 1000.0f : 0.0f));
  puts_("\n");
  while (true) {
  }
}

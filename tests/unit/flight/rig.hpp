// Test rig: FlightCore on the host board's scripted fakes, closed around the QuadModel plant.
#pragma once

#include <cmath>
#include <memory>
#include <string>

#include "boards/host/host.hpp"
#include "firmware/flight/flight.hpp"

namespace canopy::flight::test {

using boards::host::BufferConsole;
using boards::host::FakeClock;
using boards::host::MemoryStorage;
using boards::host::QuadModel;
using boards::host::RecordingEsc;
using boards::host::ScriptedFlow;
using boards::host::ScriptedImu;
using boards::host::ScriptedMag;
using boards::host::ScriptedPilot;
using boards::host::ScriptedRange;

inline constexpr uint32_t kPhysicsStepUs = 1000;
inline constexpr float kFlowIntervalS = 0.02f;
// AHRS fast convergence (3 s) plus gyro calibration: the vehicle can arm after this.
inline constexpr uint32_t kSettleMs = 3300;

// A battery monitor at 10 Hz whose voltage the test sets (silent: no samples).
class FakeBattery final : public hal::BatteryMonitor {
 public:
  explicit FakeBattery(const FakeClock& clock) : clock_(clock) {}
  hal::ReadStatus read(hal::BatterySample& out) override {
    if (silent || clock_.now_us() < next_us_) return hal::ReadStatus::kNoData;
    next_us_ = clock_.now_us() + kPeriodUs;
    out.timestamp_us = clock_.now_us();
    out.voltage_v = voltage_v;
    out.current_a = 6.0f;
    out.remaining = 0.8f;
    return hal::ReadStatus::kNew;
  }
  float voltage_v = 16.4f;   // 4S at 4.1 V a cell
  bool silent = false;

 private:
  static constexpr uint64_t kPeriodUs = 100'000;
  const FakeClock& clock_;
  uint64_t next_us_ = 0;
};

struct RigOptions {
  bool with_battery = false;
  bool with_flow = true;
  bool with_range = true;
  bool with_pilot = true;
  MemoryStorage* storage = nullptr;   // null: the rig's own
};

class Rig {
 public:
  explicit Rig(const RigOptions& o = RigOptions{}) : opt_(o) {
    imu.set_generator([this](uint64_t, hal::ImuSample& s) { quad.imu(s); });
    mag.set_generator([this](uint64_t, hal::MagSample& s) { quad.mag(s); });
    range.set_generator([this](uint64_t, hal::RangeSample& s) { quad.range(s); });
    flow.set_generator([this](uint64_t, hal::FlowSample& s) { quad.flow(kFlowIntervalS, s); });
    pilot.set_generator([this](uint64_t, hal::PilotSticks& s) {
      const uint64_t t = s.timestamp_us;
      s = sticks;
      s.timestamp_us = t;
    });
    clock.set(1000);
    Devices d;
    d.clock = &clock;
    d.imu = &imu;
    d.mag = &mag;
    d.range = o.with_range ? &range : nullptr;
    d.flow = o.with_flow ? &flow : nullptr;
    d.pilot = o.with_pilot ? &pilot : nullptr;
    d.battery = o.with_battery ? &battery : nullptr;
    d.esc = &esc;
    d.console = &console;
    d.storage = o.storage != nullptr ? o.storage : &own_storage;
    Options fo;
    fo.board_name = "test";
    core = std::make_unique<FlightCore>(d, fo);
  }

  bool init() { return static_cast<bool>(core->init()); }

  // One millisecond: plant integrates the last command, clock advances, core runs.
  void step() {
    quad.step(esc.last(), static_cast<float>(kPhysicsStepUs) * 1e-6f);
    clock.advance(kPhysicsStepUs);
    core->run_until(clock.now_us());
  }
  void run_ms(uint32_t ms) {
    for (uint32_t i = 0; i < ms; ++i) step();
  }
  // Runs until pred() holds or ms elapse; returns the milliseconds it took (ms+1 if never).
  template <class Pred>
  uint32_t run_until(uint32_t ms, Pred pred) {
    for (uint32_t i = 0; i < ms; ++i) {
      step();
      if (pred()) return i + 1;
    }
    return ms + 1;
  }

  std::string cli(const std::string& line) {
    console.take_output();
    core->execute_line(line);
    return console.take_output();
  }

  // Settles on the ground, arms with the switch, selects a mode.
  void settle_and_arm(vehicle::Mode mode) {
    sticks.mode = static_cast<hal::ModeSwitch>(mode);
    sticks.throttle = 0.0f;
    run_ms(kSettleMs);
    sticks.arm = true;
    run_ms(100);
  }

  // Takes off in altitude hold to about `height` metres and lets it settle.
  void take_off_althold(float height) {
    settle_and_arm(vehicle::Mode::kAltitudeHold);
    sticks.throttle = 0.9f;   // climb
    run_until(6000, [&] { return quad.altitude_m() > height - 0.1f; });
    sticks.throttle = 0.5f;   // centre: hold
    run_ms(3000);
  }

  RigOptions opt_;
  FakeClock clock;
  QuadModel quad;
  ScriptedImu imu{clock, 1000};
  ScriptedMag mag{clock, 100};
  ScriptedRange range{clock, 50};
  ScriptedFlow flow{clock, 50};
  ScriptedPilot pilot{clock, 50};
  FakeBattery battery{clock};
  RecordingEsc esc;
  MemoryStorage own_storage;
  BufferConsole console;
  hal::PilotSticks sticks{};
  std::unique_ptr<FlightCore> core;
};

}  // namespace canopy::flight::test

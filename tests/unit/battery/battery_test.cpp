// firmware/battery: cell detection, the warning levels with their hold time and latch, the
// telemetry timeout, and the parameter table's ranges.
#include <gtest/gtest.h>

#include <cmath>

#include "firmware/battery/battery.hpp"

namespace canopy::battery {
namespace {

hal::BatterySample pack(float volts, float current = 5.0f) {
  hal::BatterySample s;
  s.voltage_v = volts;
  s.current_a = current;
  s.remaining = 0.8f;
  s.temperature_k = 298.15f;
  return s;
}

constexpr uint64_t kTick = 100'000;   // 10 Hz, as the SITL pack publishes

TEST(Battery, DetectsTheCellCountFromTheFirstSample) {
  const std::pair<float, int> cases[] = {{4.2f, 1}, {12.6f, 3}, {16.8f, 4}, {13.2f, 4}, {22.8f, 6}, {25.2f, 6}};
  for (const auto& [v, n] : cases) {
    Monitor m;
    ASSERT_TRUE(m.update(pack(v), 1));
    EXPECT_EQ(m.cell_count(), n) << v << " V";
    m.update(pack(v * 0.8f), 2);
    EXPECT_EQ(m.cell_count(), n) << "detected once, not on every sample";
  }
  Monitor set;
  set.configure({3, kDefaultLowVCell, kDefaultCriticalVCell, kDefaultTimeoutMs});
  set.update(pack(16.8f), 1);
  EXPECT_EQ(set.cell_count(), 3) << "bat_n_cells wins over detection";
}

TEST(Battery, ANonFiniteOrNegativeVoltageIsRefused) {
  Monitor m;
  EXPECT_FALSE(m.update(pack(std::nanf("")), 1));
  EXPECT_FALSE(m.update(pack(-1.0f), 1));
  EXPECT_EQ(m.last_sample_us(), UINT64_MAX);
  EXPECT_FALSE(m.connected(1));
}

TEST(Battery, LowAfterTheHoldTimeThenCriticalAndLatched) {
  Monitor m;
  uint64_t t = 0;
  m.update(pack(16.0f), t);   // 4S, 4.0 V per cell
  EXPECT_EQ(m.warning(), Warning::kNone);
  // A 0.3 s sag to 3.4 V per cell (a throttle punch) does not warn.
  for (int i = 0; i < 3; ++i) m.update(pack(13.6f), t += kTick);
  m.update(pack(16.0f), t += kTick);
  EXPECT_EQ(m.warning(), Warning::kNone);
  // Held below 3.5 V for 0.5 s: low.
  for (int i = 0; i < 5; ++i) m.update(pack(13.6f), t += kTick);
  EXPECT_EQ(m.warning(), Warning::kNone) << "0.4 s below";
  m.update(pack(13.6f), t += kTick);
  EXPECT_EQ(m.warning(), Warning::kLow);
  // Back up (the load went): the level stays.
  m.update(pack(16.0f), t += kTick);
  EXPECT_EQ(m.warning(), Warning::kLow);
  // Below 3.3 V for 0.5 s: critical.
  for (int i = 0; i <= 5; ++i) m.update(pack(12.8f), t += kTick);
  EXPECT_EQ(m.warning(), Warning::kCritical);
  const topics::BatteryStatus b = m.status(t);
  EXPECT_EQ(b.warning, 2);
  EXPECT_EQ(b.cell_count, 4);
  EXPECT_FLOAT_EQ(b.voltage_cell_v, 3.2f);
  EXPECT_NEAR(b.temperature, 25.0f, 1e-3);
  EXPECT_TRUE(b.connected);
  m.reset();
  EXPECT_EQ(m.warning(), Warning::kNone);
}

TEST(Battery, TelemetryTimesOutAfterTheParameter) {
  Monitor m;
  m.update(pack(16.0f), 1'000'000);
  EXPECT_TRUE(m.connected(1'000'000 + 2'000'000));
  EXPECT_FALSE(m.connected(1'000'000 + 2'000'001));
  EXPECT_FALSE(m.status(4'000'000).connected);
  m.configure({0, kDefaultLowVCell, kDefaultCriticalVCell, 5000});
  EXPECT_TRUE(m.connected(4'000'000));
}

TEST(Battery, ParametersAreRangeChecked) {
  EXPECT_TRUE(params::check_table(kBatteryParams));
  params::ParamStore store;
  ASSERT_TRUE(store.add_group(kBatteryParams.defs));
  EXPECT_FALSE(store.set_int("bat_n_cells", 15));
  EXPECT_FALSE(store.set_float("bat_v_low", 5.0f));
  EXPECT_FALSE(store.set_int("bat_timeout_ms", 10));
  EXPECT_TRUE(store.set_float("bat_v_crit", 3.2f));
  BatteryParams p;
  params::read(store, kBatteryParams, p);
  EXPECT_FLOAT_EQ(p.v_crit, 3.2f);
  EXPECT_FLOAT_EQ(p.v_low, 3.5f);
  EXPECT_EQ(p.n_cells, 0);
}

}  // namespace
}  // namespace canopy::battery

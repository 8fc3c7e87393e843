// SITL speed, three ways in one run:
//   Physics_*   one simulator step without a bus (airframe + sensor models + DroneCAN encode
//               of the frames due), lean path and Simbody realize path: us/step, RTF ceiling.
//   Lockstep_LocalBus   `canopy run` of a hover mission: canopy-sim + canopy-fw processes in
//               lockstep over the userspace shared-memory bus, 1 kHz physics + 1 kHz control.
//   Lockstep_LocalBus_Forest / _Camera / _CameraNetwork   the same over the local bus in the
//               forest world, + the 64x64 20 Hz camera, + the int8 network in canopy-fw (issue 6).
//   Lockstep_VcanUml    the same flight over real kernel vcan inside User-Mode Linux.
// RTF = simulated seconds / wall seconds (counter "rtf").
#include <benchmark/benchmark.h>
#include <unistd.h>

#include <nlohmann/json.hpp>

#include <array>
#include <cstdio>
#include <fstream>
#include <sstream>
#include <string>

#include "firmware/dronecan/dronecan.hpp"
#include "sitl/airframe/airframe.hpp"
#include "sitl/sensors/sensors.hpp"

namespace {

using namespace canopy;

template <bool kLean>
void Physics(benchmark::State& state) {
  sitl::Airframe air(sitl::AirframeConfig{}, 1);
  sitl::SensorSuite sensors(sitl::SensorNoise{}, 2);
  const double h = 1.0 * 9.80665 / (4 * air.rotors().thrust_max);
  air.set_motor_commands({h + 0.01, h + 0.01, h + 0.01, h + 0.01});
  std::array<hal::CanFrame, 4> frames{};
  dronecan::TransferIdCounter tid;
  uint64_t k = 0;
  for (auto _ : state) {
    if constexpr (kLean) {
      air.step();
    } else {
      air.step_simbody();
    }
    const sitl::RigidState& s = air.state();
    sensors.accumulate(s, sitl::Airframe::kStepS);
    if (++k % 10 == 0) benchmark::DoNotOptimize(dronecan::encode_message(sensors.mag(s), 16, 11, tid.next(), dronecan::Wire::kFd, s.time_us, frames));
    const auto n = dronecan::encode_message(sensors.imu(s), 8, 10, tid.next(), dronecan::Wire::kFd, s.time_us, frames);
    benchmark::DoNotOptimize(n);
    if (k % 20000 == 0) air.reset(0, 0, 0);
  }
  // Wall-clock ceiling: 1 ms simulated per iteration (divide 1e6 ns by the CPU column for the
  // ceiling on an idle core).
  state.counters["rtf_ceiling"] = benchmark::Counter(static_cast<double>(state.iterations()) * 1e-3, benchmark::Counter::kIsRate);
}
BENCHMARK(Physics<true>)->Name("Physics_Lean");
BENCHMARK(Physics<false>)->Name("Physics_SimbodyRealize");

std::string slurp(const std::string& path) {
  std::ifstream f(path);
  std::stringstream ss;
  ss << f.rdbuf();
  return ss.str();
}

int shell(const std::string& cmd) {
  const int st = std::system(cmd.c_str());
  return WIFEXITED(st) ? WEXITSTATUS(st) : -1;
}

const std::string kMission = std::string(CANOPY_SOURCE_DIR) + "/tests/integration/missions/";

void report(benchmark::State& state, const std::string& json_path) {
  const nlohmann::json j = nlohmann::json::parse(slurp(json_path), nullptr, false);
  if (j.is_discarded() || !j.value("ok", false)) {
    state.SkipWithError(("flight failed; see " + json_path).c_str());
    return;
  }
  state.counters["rtf"] = j["real_time_factor"].get<double>();
  state.counters["sim_s"] = j["sim_time_s"].get<double>();
  state.counters["us_per_step"] = 1e6 * j["wall_time_s"].get<double>() / static_cast<double>(j["steps"].get<uint64_t>());
  state.counters["bus_load_pct"] = j["bus_load"]["total_pct"].get<double>();
  if (j.contains("camera")) state.counters["camera_frames"] = j["camera"].value("frames", 0.0);
  if (j.contains("firmware") && j["firmware"].contains("network")) {
    state.counters["inferences"] = j["firmware"]["network"].value("inferences", 0.0);
  }
}

// `canopy run` of a mission over a fresh local bus; `extra` goes to the launcher (its own flags,
// then `-- CANOPY-SIM FLAGS`).
void lockstep_local(benchmark::State& state, const std::string& tag, const std::string& extra,
                    const std::string& mission = "hover.mission") {
  const std::string json = "/tmp/canopy-sitl-bench-" + std::to_string(::getpid()) + "-" + tag + ".json";
  for (auto _ : state) {
    const int rc = shell(std::string("CANOPY_FW=") + CANOPY_FW_PATH + " " + CANOPY_LAUNCHER + " run --quiet --speed max --script " +
                         kMission + mission + " --json " + json + extra + " >/dev/null 2>&1");
    if (rc != 0) state.SkipWithError("canopy run failed");
  }
  report(state, json);
}

void Lockstep_LocalBus(benchmark::State& state) { lockstep_local(state, "local", ""); }
BENCHMARK(Lockstep_LocalBus)->Iterations(1)->Unit(benchmark::kSecond)->UseRealTime();

// Issue 6: the 20 Hz camera (and the network) must not pull headless SITL below 50x.
// World only: the forest's obstacles (collision checks, height field), no camera.
void Lockstep_LocalBus_Forest(benchmark::State& state) { lockstep_local(state, "forest", " -- --env forest"); }
BENCHMARK(Lockstep_LocalBus_Forest)->Iterations(1)->Unit(benchmark::kSecond)->UseRealTime();
// + canopy-sim renders the 64x64 camera at 20 Hz simulated (nobody reads it).
void Lockstep_LocalBus_Camera(benchmark::State& state) {
  lockstep_local(state, "camera", " -- --env forest --camera 64x64@20");
}
BENCHMARK(Lockstep_LocalBus_Camera)->Iterations(1)->Unit(benchmark::kSecond)->UseRealTime();
// + canopy-fw reads the camera slot and runs the int8 network (launcher --env: default model),
// flying auto_forest.mission (60 s in autonomous mode, where the network runs; 10 Hz).
void Lockstep_LocalBus_CameraNetwork(benchmark::State& state) {
  lockstep_local(state, "network", " --env forest", "auto_forest.mission");
}
BENCHMARK(Lockstep_LocalBus_CameraNetwork)->Iterations(1)->Unit(benchmark::kSecond)->UseRealTime();

void Lockstep_VcanUml(benchmark::State& state) {
  const std::string uml = std::string(CANOPY_SOURCE_DIR) + "/scripts/uml-vcan";
  if (shell(uml + " --check >/dev/null 2>&1") != 0) {
    state.SkipWithError("User-Mode Linux unavailable (scripts/uml-vcan --check)");
    for (auto _ : state) {
    }
    return;
  }
  const std::string json = "/tmp/canopy-sitl-bench-" + std::to_string(::getpid()) + "-vcan.json";
  for (auto _ : state) {
    const int rc = shell(uml + " --mem 512M --timeout 300 -- sh -c 'CANOPY_FW=" + CANOPY_FW_PATH + " " + CANOPY_LAUNCHER +
                         " run --quiet --bus vcan0 --speed max --script " + kMission + "vcan.mission --json " + json + " -- --lockstep-timeout 20000" +
                         "' >/dev/null 2>&1");
    if (rc != 0) state.SkipWithError("canopy run over vcan in UML failed");
  }
  report(state, json);
}
BENCHMARK(Lockstep_VcanUml)->Iterations(1)->Unit(benchmark::kSecond)->UseRealTime();

}  // namespace

BENCHMARK_MAIN();

// sitl/evaluate: the paper's evaluation (`canopy-evaluate`, `canopy evaluate`): flies methods x
// environments x seeds, each flight a real canopy-sim + canopy-fw pair on its own local bus
// with the camera, the method's model and the simulator's intervention pilot, then writes the
// paper's Table 1 (Markdown + JSON), per-flight files and PNG plots. Flights run on this machine
// (a pool of --jobs) or as a Slurm array job whose flights a merge turns into the same tables.
// Host-only; never changes the firmware or the simulator, only runs them.
#pragma once

#include <cstddef>
#include <cstdint>
#include <optional>
#include <string>
#include <vector>

#include "sitl/environments/environments.hpp"

namespace canopy::sitl::evaluate {

// A method: a name and the model file the firmware flies with.
struct Method {
  std::string name;
  std::string model;   // empty until resolved (default file name per known method)
};

struct EvalOptions {
  std::vector<Method> methods;               // --methods a,b,c   (--model NAME=FILE overrides)
  std::vector<std::string> envs;             // --envs forest,mountain,plain
  std::vector<uint64_t> seeds;               // --seeds 1,2  (environment and noise seed)
  double flight_s = 600.0;                   // --minutes M | --seconds S: autonomous time per flight
  int jobs = 1;                              // --jobs N: flights in parallel
  std::string out;                           // --out DIR (required)
  double takeoff_m = 4.0;                    // --takeoff H (the middle of the default band)
  std::string camera = "64x64@20";           // --camera WxH@HZ (the model's input size)
  bool plots = true;                         // --no-plots
  bool reuse = false;                        // --reuse: keep finished flights found in --out
  double fw_fence_margin_m = env::kFirmwareFenceMarginM;          // --fw-fence M|off: firmware auto_fence = world fence - M; < 0: off
  std::vector<std::string> fw_sets;          // --fw-set NAME=VALUE (repeatable): canopy-fw --set, after the fence
  std::string backend = "local";             // --backend local|slurm
  std::string partition;                     // --partition P (slurm; empty: the cluster's default)
  int array_limit = 0;                       // --array-limit N (slurm; 0: no limit)
  bool wait = false;                         // --wait (slurm): until the merge job ends
  std::string merge;                         // --merge DIR: tables from a campaign's flights
  std::string task_dir, task_index;          // --task DIR K: fly one flight of a campaign
  bool help = false;
};

struct EvalParse {
  bool ok = false;
  EvalOptions options;
  std::string error;   // names the flag and the bad value
};
EvalParse parse_eval_options(int argc, const char* const* argv);
const char* eval_usage();

// Default model file (in nn/models) of a known method, nullptr for an unknown name.
const char* default_model_file(const std::string& method);

// ---- the paper's metrics (DESIGN §8) ---------------------------------------------------------
// Mean speed over the autonomous time at or above this is "flying", below it "hovering".
inline constexpr double kFlyingMinSpeedMS = 0.2;
// Reliability = 100 (1 - NI * 1 m / distance); nullopt when nothing was flown.
std::optional<double> reliability_pct(int interventions, double distance_m);
const char* behaviour(double distance_m, double duration_s);

struct FlightResult {
  std::string method, env;
  uint64_t seed = 0;
  std::string dir;            // relative to --out
  bool ok = false;
  std::string error;
  int interventions = 0;
  int collisions = 0, depth_box = 0, geofence = 0;
  double distance_m = 0.0;    // flown (airborne path length), from the simulator
  double duration_s = 0.0;    // autonomous time
  double wall_s = 0.0;
  uint64_t network_outputs = 0;
  int fence_turns = 0;        // the firmware's own geofence turned the vehicle back (fw.log)
  std::string model;          // the file flown
  std::string model_fnv1a;    // its contents' FNV-1a 64 (hex): --reuse refuses another file at the same path
  // Exploration (not in the paper's table): 2 m x 2 m cells visited in mode auto, and the
  // farthest horizontal distance from the spawn, from track.csv.
  double area_m2 = 0.0;
  double reach_m = 0.0;
};

// How far a row's reliability moves with the seeds: a percentile bootstrap over its flights
// (resampled with replacement, NI and distance summed per resample, as the row is), with a
// fixed generator seed so a table is reproducible. nullopt with fewer than kMinBootstrapFlights
// flights (a bootstrap of two or three flights has almost no resamples to draw and would look
// precise) or when no resample flew any distance.
inline constexpr int kBootstrapResamples = 2000;
inline constexpr std::size_t kMinBootstrapFlights = 5;
inline constexpr uint64_t kBootstrapSeed = 20261218;
inline constexpr double kIntervalLevel = 0.95;
struct Interval {
  double lo = 0.0, hi = 0.0;
};
std::optional<Interval> reliability_interval(const std::vector<int>& interventions, const std::vector<double>& distance_m);

// The first method against another in one environment, paired by seed: the seeds (both
// flights ok) are resampled with replacement, each method's reliability pooled over the same
// resample, and the difference (first minus other, percentage points) summarised.
struct PairedDifference {
  std::string env, first, other;
  int seeds = 0;               // seeds where both flights are ok (at least kMinBootstrapFlights)
  double difference = 0.0;     // over all those seeds
  Interval interval;           // middle kIntervalLevel of the resamples
  double first_ahead = 0.0;    // share of resamples in which the first method is ahead
};
std::optional<PairedDifference> paired_difference(const std::vector<FlightResult>& flights, const std::string& first,
                                                  const std::string& other, const std::string& env);

struct TableRow {
  std::string method, env;
  int flights = 0, failed = 0;
  int interventions = 0;
  double distance_m = 0.0, duration_s = 0.0;
  std::optional<double> reliability;
  std::optional<Interval> reliability_interval;   // over the seeds (ok flights only)
  std::string behaviour;
};
// One row per (method, env) in the order of the options; sums over seeds (failed flights are
// counted, not summed).
std::vector<TableRow> aggregate(const std::vector<FlightResult>& flights, const std::vector<Method>& methods,
                                const std::vector<std::string>& envs);
std::string table_markdown(const std::vector<TableRow>& rows, const EvalOptions& o);
// The first method against each other one, per environment (empty with a single method).
std::string paired_markdown(const std::vector<FlightResult>& flights, const EvalOptions& o);

// Runs what the options ask (fly here, submit to Slurm, fly one task, merge); returns the exit
// status (0 all flights ok / submitted, 1 a flight failed to start, died or is missing, 2 bad
// setup, 128 + N stopped by signal N).
int run_evaluation(const EvalOptions& options);

}  // namespace canopy::sitl::evaluate

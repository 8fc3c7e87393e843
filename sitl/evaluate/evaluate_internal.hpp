// sitl/evaluate internals shared by its files (not a public header): text helpers, one flight
// (flight.cpp), a campaign's setup and its local pool (evaluate.cpp), the output tables
// (table.cpp) and the Slurm backend (slurm.cpp).
#pragma once

#include <sys/types.h>

#include <nlohmann/json.hpp>

#include <cmath>
#include <cstdio>
#include <cstdlib>
#include <map>
#include <sstream>
#include <string>
#include <vector>

#include "drivers/socketcan/socketcan.hpp"
#include "sitl/evaluate/evaluate.hpp"

namespace canopy::sitl::evaluate::detail {

using nlohmann::json;

inline std::vector<std::string> split(const std::string& s, char sep) {
  std::vector<std::string> out;
  std::string cur;
  std::stringstream ss(s);
  while (std::getline(ss, cur, sep)) out.push_back(cur);
  if (!s.empty() && s.back() == sep) out.emplace_back();
  return out;
}

inline bool to_double(const std::string& s, double& out) {
  char* end = nullptr;
  out = std::strtod(s.c_str(), &end);
  return !s.empty() && end != s.c_str() && *end == '\0' && std::isfinite(out);
}

inline std::string fmt(const char* f, double v) {
  char b[64];
  std::snprintf(b, sizeof b, f, v);
  return b;
}

double wall_now();
// mkdir -p; false with `err` naming the folder.
bool make_dirs(const std::string& path, std::string& err);
// SHA-256 of a file's bytes as 64 hex digits ("" when it cannot be read).
std::string file_sha256(const std::string& path);

// ---- a campaign: the resolved settings and the flights to fly (evaluate.cpp) ------------------
struct Campaign {
  EvalOptions o;                          // methods' models resolved
  std::map<std::string, double> fw_fence;   // env -> the firmware's auto_fence (0: off)
  std::vector<FlightResult> plan;         // method, env, seed, dir, model, model_sha256 per flight
  std::string sim_bin, fw_bin;
};
// Finds the binaries, resolves the models (generating the forward one when missing), writes
// the maps and computes the firmware fences. Exit status 0, or 2 with the message printed.
int prepare_campaign(const EvalOptions& o, Campaign& c);
// The campaign's settings as JSON (what two campaigns must share to be merged).
json settings_json(const Campaign& c);
// Flies plan[i] for every i in `todo`, `jobs` at a time (--reuse: finished flights are kept),
// writing each flight's flight.json; results[i] is set for every i in todo. Returns 0 (all ok),
// 1 (a flight failed), 2 (canopy-fw refused its flags), 128 + N (stopped by signal N).
int fly(const Campaign& c, const std::vector<std::size_t>& todo, int jobs, bool reuse, std::vector<FlightResult>& results);

// SIGINT or SIGTERM arrived during fly() (which then stopped its flights and wrote no results).
bool interrupted();

// ---- one flight (flight.cpp) -------------------------------------------------------------------
std::string mission_text(const EvalOptions& o);
// Exploration from DIR/track.csv (samples in mode auto): 2 m cells visited (area), the farthest
// horizontal distance from the spawn (reach), path length and the part of it in cells entered
// before (repetition).
void explore(const std::string& abs_dir, FlightResult& r);
json flight_json(const FlightResult& r);
// A flight.json in abs_dir flown with this mission and model (fingerprint): true with r filled
// (ok or failed as recorded). `why` says what is missing or different otherwise.
bool load_flight(const std::string& abs_dir, const std::string& mission, const std::string& model,
                 const std::string& model_sha256, FlightResult& r, std::string& why);
// canopy-sim / canopy-fw / tools as the launcher finds them; empty with `err`.
std::string find_binary(const std::string& name, const std::string& sub, std::string& err);
std::string find_model(const std::string& file);   // launcher::find_model(), canonical
bool write_map(const std::string& env_name, uint64_t seed, const std::string& path, std::string& err);
std::string plot_script();

struct Flight {
  FlightResult r;
  std::string abs_dir, bus_name;
  socketcan::BusHandle bus;
  double fw_fence_m = 0.0;   // the firmware's auto_fence (0: off)
  pid_t sim = -1, fw = -1;
  int sim_rc = -1, fw_rc = -1;
  bool fw_gone = false;
  double start = 0;
};
bool start_flight(Flight& f, const EvalOptions& o, const std::string& sim_bin, const std::string& fw_bin, int index,
                  std::string& err);
void read_results(Flight& f);
// Removes the flight's local bus and camera slot (both named after Flight::bus_name), whatever
// its processes left: call after they have stopped.
void remove_flight_shm(const std::string& name);
// Simulated time of the last CSV row (progress), -1 if none.
double csv_time(const std::string& path);

// ---- outputs (table.cpp) -------------------------------------------------------------------------
// table.json, table.md (also printed) and, with o.plots, the PNG plots, from the flights in
// plan order; wall_s goes into table.json.
// With o.publish, also the published table (false: refused, the reason printed).
bool write_outputs(const Campaign& c, const std::vector<FlightResult>& results, double wall_s);

// ---- Slurm (slurm.cpp) ---------------------------------------------------------------------------
int run_slurm(const EvalOptions& o);
int run_task(const std::string& dir, const std::string& index);
// publish, table: --publish DIR and --table NAME given with --merge (empty: none).
int run_merge(const std::string& dir, const std::string& publish = {}, const std::string& table = "table1");

}  // namespace canopy::sitl::evaluate::detail

// sitl/evaluate: Table 1 as Markdown and JSON, the paired differences, the per-flight table and
// the plots, written the same by every backend from the same flights.
#include <sys/types.h>

#include <algorithm>
#include <fstream>

#include "sitl/evaluate/evaluate_internal.hpp"
#include "sitl/process/process.hpp"
#include "sitl/splits/splits.hpp"

namespace canopy::sitl::evaluate {

using detail::fmt;

namespace {
const char* split_name(const EvalOptions& o) {
  std::string err;
  const auto s = splits::common_split(o.seeds, err);
  return s ? splits::name(*s) : "mixed";   // parse_eval_options and the merge refuse mixed seeds
}

// Which worlds the table was flown on (sitl/splits).
std::string worlds_markdown(const EvalOptions& o) {
  std::string seeds;
  for (uint64_t s : o.seeds) seeds += (seeds.empty() ? "" : ", ") + std::to_string(s);
  std::string err;
  const auto split = splits::common_split(o.seeds, err);
  if (!split) return "\nWorlds: seeds " + seeds + " span several splits (" + err + ").\n";
  std::string md = "\nWorlds: seeds " + seeds + ", the " + splits::name(*split) + " split (" + splits::range_text(*split) +
                   "; sitl/splits/splits.json)";
  if (*split != splits::Split::kTest)
    md += std::string(", not the test split Table 1 is flown on (") + splits::range_text(splits::Split::kTest) + ")";
  return md + ".\n";
}

std::string one_line(std::string s) {
  std::replace_if(s.begin(), s.end(), [](char c) { return c == '\n' || c == '|'; }, ' ');
  return s;
}
}  // namespace

std::string table_markdown(const std::vector<TableRow>& rows, const EvalOptions& o) {
  std::ostringstream m;
  m << "| Environment | Method | NI | Reliability | 95 % over seeds | Duration | Distance | Behaviour | Flights |\n"
    << "|---|---|---:|---:|---:|---:|---:|---|---:|\n";
  for (const TableRow& r : rows) {
    m << "| " << r.env << " | " << r.method << " | " << r.interventions << " | "
      << (r.reliability ? fmt("%.2f %%", *r.reliability) : std::string("n/a (0 m)")) << " | "
      << (r.reliability_interval ? fmt("%.2f", r.reliability_interval->lo) + fmt("-%.2f %%", r.reliability_interval->hi)
                                 : std::string("-"))
      << " | "
      << fmt("%.1f min", r.duration_s / 60.0) << " | " << fmt("%.2f m", r.distance_m) << " | " << r.behaviour << " | "
      << (r.flights - r.failed) << (r.failed > 0 ? " (+" + std::to_string(r.failed) + " failed)" : std::string()) << " |\n";
  }
  m << "\nNI: interventions (collision, forward depth box closer than 1 m, or geofence exit; the\n"
       "simulator's safety pilot then flies the vehicle back along its track to a safe earlier point, or\n"
       "carries it there after a collision). Reliability = 100 (1 - NI x 1 m / distance). Distance: the\n"
       "network's true path length (airborne in mode auto, not during the pilot's takeovers). "
       "Duration: autonomous time (mode auto), summed over the seeds ("
    << o.seeds.size() << " per row, " << fmt("%g", o.flight_s) << " s each). Behaviour: flying when distance / duration >= "
    << fmt("%.1f", kFlyingMinSpeedMS) << " m/s, else hovering. 95 % over seeds: the middle 95 % of the row's\n"
       "reliability over " << kBootstrapResamples << " resamples of its flights with replacement (a percentile bootstrap;\n"
       "'-' with fewer than " << kMinBootstrapFlights << " flights): how far another set of seeds could move it.\n";
  return m.str();
}

std::string paired_markdown(const std::vector<FlightResult>& flights, const EvalOptions& o) {
  if (o.methods.size() < 2) return {};
  std::string md = "\nPaired by seed (" + o.methods.front().name +
                   " against each other method, the same seeds resampled for both; percentage points of reliability;\n"
                   "'-' with fewer than " + std::to_string(kMinBootstrapFlights) + " seeds flown by both):\n\n"
                   "| Environment | Methods | Difference (95 % over seeds) | " + o.methods.front().name + " ahead in | Seeds |\n"
                   "|---|---|---:|---:|---:|\n";
  for (const std::string& e : o.envs) {
    for (std::size_t k = 1; k < o.methods.size(); ++k) {
      const auto p = paired_difference(flights, o.methods.front().name, o.methods[k].name, e);
      md += "| " + e + " | " + o.methods.front().name + " - " + o.methods[k].name + " | ";
      md += p ? fmt("%+.2f", p->difference) + " (" + fmt("%+.2f", p->interval.lo) + fmt(" to %+.2f)", p->interval.hi) +
                    " | " + fmt("%.0f %%", 100.0 * p->first_ahead) + " of resamples | " + std::to_string(p->seeds) + " |\n"
              : std::string("- | - | - |\n");
    }
  }
  return md;
}

namespace detail {

void write_outputs(const Campaign& c, const std::vector<FlightResult>& results, double wall_s) {
  const EvalOptions& o = c.o;
  const std::vector<TableRow> rows = aggregate(results, o.methods, o.envs);
  json table = json::array();
  for (const TableRow& r : rows)
    table.push_back({{"method", r.method}, {"env", r.env}, {"ni", r.interventions},
                     {"reliability_pct", r.reliability ? json(*r.reliability) : json(nullptr)},
                     {"reliability_95_pct", r.reliability_interval
                                                ? json::array({r.reliability_interval->lo, r.reliability_interval->hi})
                                                : json(nullptr)},
                     {"duration_s", r.duration_s}, {"distance_m", r.distance_m}, {"behaviour", r.behaviour},
                     {"flights", r.flights}, {"failed", r.failed}});
  json fl = json::array();
  for (const FlightResult& r : results) fl.push_back(flight_json(r));
  json methods = json::array();
  for (const Method& m : o.methods) methods.push_back({{"name", m.name}, {"model", m.model}});
  const json out = {{"table", table}, {"flights", fl}, {"methods", methods}, {"envs", o.envs}, {"seeds", o.seeds},
                    {"flight_s", o.flight_s}, {"camera", o.camera}, {"takeoff_m", o.takeoff_m},
                    {"fw_fence_m", c.fw_fence},
                    {"rules", {{"reliability", "100 * (1 - NI * 1 m / distance_m)"},
                               {"reliability_95", "percentile bootstrap over the row's flights, " + std::to_string(kBootstrapResamples) +
                                                      " resamples, generator seed " + std::to_string(kBootstrapSeed)},
                               {"behaviour", "flying if distance_m / duration_s >= " + fmt("%.1f", kFlyingMinSpeedMS) + " m/s, else hovering"},
                               {"intervention", "collision, forward depth box < 1 m, or geofence exit (canopy-sim --interventions)"},
                               {"distance", "sim.json autonomous_distance_m: airborne in mode auto, outside the safety pilot's takeovers"}}},
                    {"split", split_name(o)}, {"wall_s", wall_s}};
  std::ofstream(o.out + "/table.json") << out.dump(2) << "\n";
  std::string md = table_markdown(rows, o) + worlds_markdown(o) + paired_markdown(results, o);
  md += "\nPer flight (area: 2 m cells visited in mode auto; reach: farthest point from the spawn;\n"
        "fw fence: turns back by the firmware's own geofence, --fw-fence):\n\n"
        "| method | env | seed | NI | collision | depth box | geofence | distance | area | reach | fw fence |\n"
        "|---|---|---:|---:|---:|---:|---:|---:|---:|---:|---:|\n";
  for (const FlightResult& r : results) {
    md += "| " + r.method + " | " + r.env + " | " + std::to_string(r.seed) + " | " +
          (r.ok ? std::to_string(r.interventions) + " | " + std::to_string(r.collisions) + " | " + std::to_string(r.depth_box) +
                      " | " + std::to_string(r.geofence) + " | " + fmt("%.1f m", r.distance_m) + " | " + fmt("%.0f m2", r.area_m2) +
                      " | " + fmt("%.1f m", r.reach_m) + " | " + std::to_string(r.fence_turns)
                : "failed: " + one_line(r.error) + " | | | | | | |") +
          " |\n";
  }
  std::ofstream(o.out + "/table.md") << md;
  std::fprintf(stderr, "canopy-evaluate: table %s/table.md (%.0f s wall)\n%s", o.out.c_str(), wall_s, md.c_str());
  if (!o.plots) return;
  const std::string script = plot_script();
  if (script.empty()) {
    std::fprintf(stderr, "canopy-evaluate: warning: sitl/evaluate/plot_evaluation.py not found, no plots\n");
    return;
  }
  std::string err;
  const pid_t pid = process::spawn({"/usr/bin/python3", script, o.out}, o.out + "/plots.log", err);
  const int st = pid > 0 ? process::wait(pid) : -1;
  if (st != 0)
    std::fprintf(stderr, "canopy-evaluate: warning: plotting failed (see %s/plots.log): %s\n", o.out.c_str(),
                 process::last_lines(o.out + "/plots.log", 2).c_str());
  else
    std::fprintf(stderr, "canopy-evaluate: plots in %s (%s)\n", o.out.c_str(), process::last_lines(o.out + "/plots.log", 1).c_str());
}

}  // namespace detail
}  // namespace canopy::sitl::evaluate

// sitl/evaluate: Table 1 as Markdown and JSON, the paired differences, the per-flight table and
// the plots, written the same by every backend from the same flights.
#include <sys/types.h>

#include <algorithm>
#include <fstream>

#include "firmware/autonomy/autonomy.hpp"
#include "sitl/evaluate/evaluate_internal.hpp"
#include "sitl/process/process.hpp"
#include "sitl/splits/splits.hpp"

namespace canopy::sitl::evaluate {

using detail::fmt;
using detail::json;
using detail::make_dirs;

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

Protocol protocol_of(const EvalOptions& o) {
  Protocol p;
  p.fw_fence = o.fw_fence_margin_m >= 0;
  p.name = p.fw_fence ? "canopy" : "paper";
  p.fw_fence_margin_m = p.fw_fence ? o.fw_fence_margin_m : -1.0;
  p.speed_limit_m_s = autonomy::kDefaultSpeedMaxMS;
  p.h_min_m = autonomy::kDefaultHeightMinM;
  p.h_max_m = autonomy::kDefaultHeightMaxM;
  for (const std::string& kv : o.fw_sets) {   // the last setting of a name wins, as in canopy-fw
    const std::string name = kv.substr(0, kv.find('=')), value = kv.substr(kv.find('=') + 1);
    double v = 0;
    if (!detail::to_double(value, v)) continue;
    if (name == "auto_speed") p.speed_limit_m_s = v;
    if (name == "auto_h_min") p.h_min_m = v;
    if (name == "auto_h_max") p.h_max_m = v;
  }
  return p;
}

namespace {
json protocol_json(const Protocol& p) {
  return {{"name", p.name}, {"fw_fence", p.fw_fence},
          {"fw_fence_margin_m", p.fw_fence ? json(p.fw_fence_margin_m) : json(nullptr)},
          {"speed_limit_m_s", p.speed_limit_m_s}, {"height_band_m", json::array({p.h_min_m, p.h_max_m})}};
}

std::string protocol_markdown(const Protocol& p) {
  std::string md = p.fw_fence ? "Protocol: **Canopy's safety features** - the firmware's own geofence (auto_fence, the world's fence less " +
                                    fmt("%g m", p.fw_fence_margin_m) + ") turns the vehicle back before the safety pilot's fence; its\n"
                                    "turn-backs are not interventions and are counted in the fw fence column"
                              : std::string("Protocol: **the paper's** - no firmware fence; every collision, depth-box trip and exit\n"
                                            "from the world's fence is an intervention");
  return md + fmt(". Speed limit %g m/s", p.speed_limit_m_s) + fmt(", height band %g", p.h_min_m) +
         fmt("-%g m", p.h_max_m) +
         " above the ground (the firmware's guidance, in every protocol).\n";
}

// The command that flies these options again (models by file name, as nn/models holds them).
std::string command_of(const EvalOptions& o) {
  auto join = [](const auto& list, auto text) {
    std::string out;
    for (const auto& x : list) out += (out.empty() ? "" : ",") + text(x);
    return out;
  };
  std::string cmd = "canopy evaluate --methods " + join(o.methods, [](const Method& m) { return m.name; }) + " --envs " +
                    join(o.envs, [](const std::string& e) { return e; }) + " --seeds " +
                    join(o.seeds, [](uint64_t s) { return std::to_string(s); });
  cmd += std::fmod(o.flight_s, 60.0) == 0.0 ? fmt(" --minutes %g", o.flight_s / 60.0) : fmt(" --seconds %g", o.flight_s);
  for (const Method& m : o.methods) {
    const std::string base = m.model.substr(m.model.find_last_of('/') + 1);
    const char* def = default_model_file(m.name);
    if (def == nullptr || base != def) cmd += " --model " + m.name + "=" + base;
  }
  if (o.fw_fence_margin_m >= 0) cmd += fmt(" --fw-fence %g", o.fw_fence_margin_m);
  for (const std::string& kv : o.fw_sets) cmd += " --fw-set " + kv;
  if (o.takeoff_m != 4.0) cmd += fmt(" --takeoff %g", o.takeoff_m);
  if (o.camera != "64x64@20") cmd += " --camera " + o.camera;
  cmd += " --jobs 2 --out OUT --publish docs/results";
  if (o.table != "table1") cmd += " --table " + o.table;
  return cmd;
}

std::string opt(const json& v, const char* f) { return v.is_number() ? fmt(f, v.get<double>()) : std::string("-"); }
}  // namespace

std::string table_markdown(const std::vector<TableRow>& rows, const EvalOptions& o) {
  const Protocol p = protocol_of(o);
  std::ostringstream m;
  m << protocol_markdown(p) << "\n"
    << "| Environment | Method | NI | Reliability | 95 % over seeds | Duration | Distance | Area | Reach | Repetition | fw fence | Behaviour | Flights |\n"
    << "|---|---|---:|---:|---:|---:|---:|---:|---:|---:|---:|---|---:|\n";
  for (const TableRow& r : rows) {
    m << "| " << r.env << " | " << r.method << " | " << r.interventions << " | "
      << (r.reliability ? fmt("%.2f %%", *r.reliability) : std::string("n/a (0 m)")) << " | "
      << (r.reliability_interval ? fmt("%.2f", r.reliability_interval->lo) + fmt("-%.2f %%", r.reliability_interval->hi)
                                 : std::string("-"))
      << " | " << fmt("%.1f min", r.duration_s / 60.0) << " | " << fmt("%.2f m", r.distance_m) << " | "
      << fmt("%.0f m2", r.area_m2) << " | " << fmt("%.1f m", r.reach_m) << " | "
      << (r.repetition_pct ? fmt("%.1f %%", *r.repetition_pct) : std::string("-")) << " | "
      << (p.fw_fence ? std::to_string(r.fence_turns) : std::string("off")) << " | " << r.behaviour << " | "
      << (r.flights - r.failed) << (r.failed > 0 ? " (+" + std::to_string(r.failed) + " failed)" : std::string()) << " |\n";
  }
  m << "\nNI: interventions (collision with an obstacle or with the ground faster than the landing\n"
       "speed, forward depth box closer than 1 m, or geofence exit, in mode auto; the simulator's safety\n"
       "pilot then flies the vehicle back along its track to a safe earlier point, or carries it there\n"
       "after a collision). Reliability = 100 (1 - NI x 1 m / distance). Distance: the network's true\n"
       "path length (airborne in mode auto, not during the pilot's takeovers). "
       "Duration: autonomous time (mode auto), summed over the seeds ("
    << o.seeds.size() << " per row, " << fmt("%g", o.flight_s) << " s each). Area: distinct 2 m x 2 m cells visited in\n"
       "mode auto (mean per flight); reach: the farthest horizontal distance from the spawn (median per\n"
       "flight); repetition: the share of the path flown in cells entered before (the row's flights\n"
       "pooled); fw fence: the firmware geofence's turn-backs (summed; off in the paper's protocol).\n"
       "Behaviour: flying when distance / duration >= "
    << fmt("%.1f", kFlyingMinSpeedMS) << " m/s, else hovering. 95 % over seeds: the middle 95 % of the row's\n"
       "reliability over " << kBootstrapResamples << " resamples of its flights with replacement (a percentile bootstrap;\n"
       "'-' with fewer than " << kMinBootstrapFlights << " flights): how far another set of seeds could move it.\n";
  return m.str();
}

json published_json(const std::vector<TableRow>& rows, const EvalOptions& o) {
  const Protocol p = protocol_of(o);
  const char* split = split_name(o);
  json out_rows = json::array();
  for (const TableRow& r : rows) {
    std::string model;
    for (const Method& m : o.methods)
      if (m.name == r.method) model = m.model.substr(m.model.find_last_of('/') + 1);
    out_rows.push_back({{"env", r.env}, {"method", r.method}, {"model", model}, {"model_sha256", r.model_sha256},
                        {"split", split}, {"seeds", o.seeds}, {"flights", r.flights - r.failed}, {"failed", r.failed},
                        {"minutes", o.flight_s / 60.0}, {"ni", r.interventions},
                        {"reliability_pct", r.reliability ? json(*r.reliability) : json(nullptr)},
                        {"reliability_95_pct", r.reliability_interval
                                                   ? json::array({r.reliability_interval->lo, r.reliability_interval->hi})
                                                   : json(nullptr)},
                        {"distance_m", r.distance_m}, {"duration_s", r.duration_s}, {"area_m2", r.area_m2},
                        {"reach_m", r.reach_m},
                        {"repetition_pct", r.repetition_pct ? json(*r.repetition_pct) : json(nullptr)},
                        {"fence_turns", r.fence_turns}, {"behaviour", r.behaviour},
                        {"protocol", {{"fw_fence", p.fw_fence}, {"speed_limit_m_s", p.speed_limit_m_s}}}});
  }
  return {{"table", o.table}, {"commands", json::array({command_of(o)})}, {"split", split}, {"seeds", o.seeds},
          {"minutes", o.flight_s / 60.0}, {"camera", o.camera}, {"takeoff_m", o.takeoff_m},
          {"protocol", protocol_json(p)}, {"rows", out_rows}};
}

bool merge_published(const json& old, json& table, std::string& why) {
  if (!old.is_object() || !old.contains("rows") || !old["rows"].is_array()) {
    why = "it is not a published table (no rows)";
    return false;
  }
  for (const char* k : {"split", "seeds", "minutes", "camera", "takeoff_m", "protocol"}) {
    if (old.value(k, json()) == table[k]) continue;
    why = std::string("its ") + k + " is " + old.value(k, json()).dump() + ", this run's " + table[k].dump() +
          (std::string(k) == "split" ? ": a table is not merged from mixed splits"
                                     : std::string(k) == "protocol" ? ": a table is not merged from mixed protocols" : "");
    return false;
  }
  json kept = json::array();
  for (const json& r : old["rows"]) {
    bool flown = false;
    for (const json& n : table["rows"]) {
      if (n.value("method", "") == r.value("method", "") && n.value("model_sha256", "") != r.value("model_sha256", "")) {
        why = "it names " + r.value("method", std::string("?")) + "'s model " + r.value("model", std::string("?")) + " with SHA-256 " +
              r.value("model_sha256", std::string("?")) + ", this run flew " + n.value("model", std::string("?")) + " with " +
              n.value("model_sha256", std::string("?"));
        return false;
      }
      flown = flown || (n.value("method", "") == r.value("method", "") && n.value("env", "") == r.value("env", ""));
    }
    if (!flown) kept.push_back(r);
  }
  for (const json& n : table["rows"]) kept.push_back(n);
  table["rows"] = kept;
  json commands = old.value("commands", json::array());
  for (const json& c : table["commands"])
    if (std::find(commands.begin(), commands.end(), c) == commands.end()) commands.push_back(c);
  table["commands"] = commands;
  return true;
}

namespace {
std::string published_markdown(const json& t) {
  const json& p = t["protocol"];
  std::string md = "# " + t.value("table", std::string("table1")) + ": written by canopy evaluate --publish (do not edit)\n\n"
                   "Reproduce (from a clean clone, after the build in README.md; OUT is any empty folder):\n\n";
  for (const json& c : t["commands"]) md += "    " + c.get<std::string>() + "\n";
  std::string seeds;
  for (const json& s : t["seeds"]) seeds += (seeds.empty() ? "" : ", ") + std::to_string(s.get<uint64_t>());
  md += "\nSplit: **" + t.value("split", std::string("?")) + "** (seeds " + seeds + "), " + (std::fmod(t.value("minutes", 0.0), 1.0) == 0.0 ? fmt("%g min", t.value("minutes", 0.0))
                                                            : fmt("%g s", 60.0 * t.value("minutes", 0.0))) +
        " per flight. Protocol: **" + p.value("name", std::string("?")) + "** (" +
        (p.value("fw_fence", false) ? "firmware fence at the world's fence less " + opt(p["fw_fence_margin_m"], "%g m")
                                    : std::string("no firmware fence; fence exits are interventions")) +
        ", speed limit " + opt(p["speed_limit_m_s"], "%g m/s") + ", height band " + opt(p["height_band_m"][0], "%g") + "-" +
        opt(p["height_band_m"][1], "%g m") + "). Definitions: docs/evaluation.md.\n\n"
        "| Environment | Method | NI | Reliability | 95 % over seeds | Distance | Area | Reach | Repetition | fw fence | Flights | Model SHA-256 |\n"
        "|---|---|---:|---:|---:|---:|---:|---:|---:|---:|---:|---|\n";
  for (const json& r : t["rows"]) {
    const json& ci = r["reliability_95_pct"];
    md += "| " + r.value("env", std::string()) + " | " + r.value("method", std::string()) + " | " + std::to_string(r.value("ni", 0)) +
          " | " + opt(r["reliability_pct"], "%.2f %%") + " | " +
          (ci.is_array() ? opt(ci[0], "%.2f") + "-" + opt(ci[1], "%.2f %%") : std::string("-")) + " | " +
          opt(r["distance_m"], "%.1f m") + " | " + opt(r["area_m2"], "%.0f m2") + " | " + opt(r["reach_m"], "%.1f m") + " | " +
          opt(r["repetition_pct"], "%.1f %%") + " | " +
          (p.value("fw_fence", false) ? std::to_string(r.value("fence_turns", 0)) : std::string("off")) + " | " +
          std::to_string(r.value("flights", 0)) + (r.value("failed", 0) > 0 ? " (+" + std::to_string(r.value("failed", 0)) + " failed)" : std::string()) +
          " | `" + r.value("model_sha256", std::string()).substr(0, 12) + "` |\n";
  }
  md += "\nArea: distinct 2 m x 2 m cells visited in mode auto (mean per flight); reach: farthest distance\n"
        "from the spawn (median per flight); repetition: share of the path in cells entered before.\n"
        "Full SHA-256 of each model, per-row seeds and the protocol: " + t.value("table", std::string("table1")) + ".json.\n";
  return md;
}
}  // namespace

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
namespace {
// DIR/<table>.json and .md, merged with the rows already there (merge_published); false with
// the refusal printed.
bool publish(const std::vector<TableRow>& rows, const EvalOptions& o) {
  std::string err;
  if (!make_dirs(o.publish, err)) {
    std::fprintf(stderr, "canopy-evaluate: error: --publish: %s\n", err.c_str());
    return false;
  }
  const std::string base = o.publish + "/" + o.table;
  json t = published_json(rows, o);
  const std::string before = process::read_file(base + ".json");
  if (!before.empty()) {
    const json old = json::parse(before, nullptr, false);
    std::string why;
    if (old.is_discarded() || !merge_published(old, t, why)) {
      std::fprintf(stderr, "canopy-evaluate: error: --publish: refused to add to %s.json: %s (publish under another --table NAME, or remove it to start the table again)\n",
                   base.c_str(), old.is_discarded() ? "it is not JSON" : why.c_str());
      return false;
    }
  }
  std::ofstream(base + ".json") << t.dump(2) << "\n";
  std::ofstream(base + ".md") << published_markdown(t);
  std::fprintf(stderr, "canopy-evaluate: published %s.md and %s.json\n", base.c_str(), base.c_str());
  return true;
}

// The run's PNG plots next to the published table, prefixed with its name.
void copy_plots(const EvalOptions& o) {
  for (const std::string& e : o.envs) {
    const std::string from = o.out + "/routes_" + e + ".png";
    const std::string png = process::read_file(from);
    if (!png.empty()) std::ofstream(o.publish + "/" + o.table + "_routes_" + e + ".png", std::ios::binary) << png;
  }
  const std::string sweep = process::read_file(o.out + "/density.png");
  if (!sweep.empty()) std::ofstream(o.publish + "/" + o.table + "_density.png", std::ios::binary) << sweep;
}
}  // namespace

bool write_outputs(const Campaign& c, const std::vector<FlightResult>& results, double wall_s) {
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
                     {"flights", r.flights}, {"failed", r.failed}, {"model_sha256", r.model_sha256},
                     {"area_m2", r.area_m2}, {"reach_m", r.reach_m},
                     {"repetition_pct", r.repetition_pct ? json(*r.repetition_pct) : json(nullptr)},
                     {"fence_turns", r.fence_turns}});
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
                    {"split", split_name(o)}, {"protocol", protocol_json(protocol_of(o))}, {"wall_s", wall_s}};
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
  if (!o.publish.empty() && !publish(rows, o)) return false;
  if (!o.plots) return true;
  const std::string script = plot_script();
  if (script.empty()) {
    std::fprintf(stderr, "canopy-evaluate: warning: sitl/evaluate/plot_evaluation.py not found, no plots\n");
    return true;
  }
  std::string err;
  const pid_t pid = process::spawn({"/usr/bin/python3", script, o.out}, o.out + "/plots.log", err);
  const int st = pid > 0 ? process::wait(pid) : -1;
  if (st != 0)
    std::fprintf(stderr, "canopy-evaluate: warning: plotting failed (see %s/plots.log): %s\n", o.out.c_str(),
                 process::last_lines(o.out + "/plots.log", 2).c_str());
  else
    std::fprintf(stderr, "canopy-evaluate: plots in %s (%s)\n", o.out.c_str(), process::last_lines(o.out + "/plots.log", 1).c_str());
  if (!o.publish.empty()) copy_plots(o);
  return true;
}

}  // namespace detail
}  // namespace canopy::sitl::evaluate

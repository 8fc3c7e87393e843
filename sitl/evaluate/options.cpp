// sitl/evaluate: the command line (see evaluate.hpp).
#include <algorithm>
#include <map>
#include <set>

#include "sitl/environments/environments.hpp"
#include "sitl/evaluate/evaluate_internal.hpp"
#include "sitl/splits/splits.hpp"

namespace canopy::sitl::evaluate {

using detail::fmt;
using detail::split;
using detail::to_double;

namespace {
constexpr double kMaxFlightS = 3600.0;
constexpr int kMaxJobs = 64;
constexpr double kMaxFenceMarginM = 1000.0;   // --fw-fence: checked against each world's fence
constexpr int kMaxArrayLimit = 100000;
constexpr double kMinSpeedLimitMS = 0.1;   // canopy-fw's auto_speed range
constexpr double kMaxSpeedLimitMS = 5.0;
}  // namespace

const char* eval_usage() {
  return "usage: canopy-evaluate --out DIR [options]\n"
         "  --methods LIST     comma-separated: mtrl, pilotnet, forward (default all three)\n"
         "  --model NAME=FILE  model of a method (repeatable; needed for a name other than the three)\n"
         "  --envs LIST        forest, mountain, plain, hill-forest, understorey (default the first three);\n"
         "                     a forest at D x the training stem density: forest@D (the sweep: forest@0.5,forest,forest@2)\n"
         "  --seeds LIST       environment + noise seeds, all of one split (default 1,2; Table 1:\n"
         "                     the test split, 1000 and up; sitl/splits/splits.json)\n"
         "  --minutes M        autonomous simulated minutes per flight (default 10)\n"
         "  --seconds S        the same in seconds\n"
         "  --jobs N           flights in parallel (default 1; each flight is two processes)\n"
         "  --takeoff H        take-off height before the network flies (m, default 4)\n"
         "  --camera WxH@HZ    camera (default 64x64@20: the f405 input at 20 Hz)\n"
         "  --no-plots         skip the PNG plots\n"
         "  --reuse            keep flights already finished in DIR (same mission and model)\n"
         "  --fw-fence M|off   the firmware's own geofence (auto_fence) at the world's fence less\n"
         "                     M metres, on the vehicle's estimate (default off: the paper's protocol;\n"
         "                     10: the table with Canopy's safety features)\n"
         "  --speed-limit V    the autonomous speed limit (m/s; --fw-set auto_speed=V; default the firmware's 1)\n"
         "  --publish DIR      also write DIR/table1.md and DIR/table1.json (--table NAME: DIR/NAME.*);\n"
         "                     rows of other worlds or methods already there are kept if split, seeds,\n"
         "                     minutes, protocol and every named model's SHA-256 agree, else refused\n"
         "  --table NAME       the published table's name (default table1)\n"
         "  --fw-set NAME=VALUE  a firmware parameter for every flight (repeatable; canopy-fw --set;\n"
         "                     a bad name or value stops the evaluation at the first flight)\n"
         "  --backend local|slurm  local (default): --jobs flights at a time on this machine; slurm:\n"
         "                     write the campaign to DIR, submit one sbatch --array job (a task per\n"
         "                     flight) and a merge job after it, and return (docs/scale.md)\n"
         "  --partition P      slurm: the partition (default: the cluster's default)\n"
         "  --array-limit N    slurm: at most N array tasks at a time (default: as the cluster allows)\n"
         "  --wait             slurm: block until the merge job has ended (exit 0: merged)\n"
         "  --merge DIR        Table 1 and plots from the flights of the campaign in DIR (the merge\n"
         "                     job runs this); names every missing or failed flight; --publish P\n"
         "                     [--table NAME] may follow\n"
         "  --task DIR K       fly flight K of the campaign in DIR (what an array task runs)\n"
         "Writes DIR/table.md, DIR/table.json, DIR/flights/METHOD-ENV-sSEED/ (sim.json, track.csv,\n"
         "network.csv, logs), DIR/maps/ and DIR/*.png. Exit 0: every flight ran; 1: a flight failed;\n"
         "2: bad flags or setup.\n";
}

const char* default_model_file(const std::string& method) {
  if (method == "mtrl") return "f405_forest_int8.mtrl";
  if (method == "pilotnet") return "f405_pilotnet_forest_int8.mtrl";
  if (method == "forward") return "f405_forward_int8.mtrl";
  return nullptr;
}

EvalParse parse_eval_options(int argc, const char* const* argv) {
  EvalParse r;
  EvalOptions& o = r.options;
  auto fail = [&](const std::string& e) {
    r.ok = false;
    r.error = e;
    return r;
  };
  std::map<std::string, std::string> models;
  std::vector<std::string> methods = {"mtrl", "pilotnet", "forward"};
  o.envs = {"forest", "mountain", "plain"};
  o.seeds = {1, 2};
  bool duration_given = false;
  int publish_args = 0;   // --publish DIR, --table NAME: what a merge may be given
  for (int i = 1; i < argc; ++i) {
    const std::string a = argv[i];
    if (a == "--help" || a == "-h") {
      o.help = true;
      continue;
    }
    if (a == "--no-plots") {
      o.plots = false;
      continue;
    }
    if (a == "--reuse") {
      o.reuse = true;
      continue;
    }
    if (a == "--wait") {
      o.wait = true;
      continue;
    }
    if (a == "--task") {
      if (i + 2 >= argc) return fail("--task needs a campaign folder and a flight index");
      o.task_dir = argv[++i];
      o.task_index = argv[++i];
      continue;
    }
    const bool takes = a == "--methods" || a == "--model" || a == "--envs" || a == "--seeds" || a == "--minutes" ||
                       a == "--seconds" || a == "--jobs" || a == "--out" || a == "--takeoff" || a == "--camera" ||
                       a == "--fw-fence" || a == "--fw-set" || a == "--backend" || a == "--partition" ||
                       a == "--array-limit" || a == "--merge" || a == "--speed-limit" || a == "--publish" ||
                       a == "--table";
    if (!takes) return fail("unknown flag '" + a + "'");
    if (i + 1 >= argc) return fail(a + " needs a value");
    const std::string v = argv[++i];
    double d = 0;
    if (a == "--methods") {
      methods = split(v, ',');
      std::set<std::string> seen;
      for (const std::string& m : methods) {
        if (m.empty()) return fail("--methods '" + v + "': empty name");
        if (!seen.insert(m).second) return fail("--methods '" + v + "': '" + m + "' twice");
      }
    } else if (a == "--model") {
      const auto eq = v.find('=');
      if (eq == std::string::npos || eq == 0 || eq + 1 == v.size()) return fail("--model '" + v + "': expected NAME=FILE");
      models[v.substr(0, eq)] = v.substr(eq + 1);
    } else if (a == "--envs") {
      o.envs = split(v, ',');
      std::set<std::string> seen;
      for (const std::string& e : o.envs) {
        std::string why;
        if (!env::parse_spec(e, &why)) return fail("--envs: " + why);
        if (!seen.insert(e).second) return fail("--envs '" + v + "': '" + e + "' twice");
      }
    } else if (a == "--seeds") {
      o.seeds.clear();
      for (const std::string& s : split(v, ',')) {
        char* end = nullptr;
        const unsigned long long n = std::strtoull(s.c_str(), &end, 10);
        if (s.empty() || *end != '\0' || s[0] == '-' || s[0] == '+') return fail("--seeds '" + v + "': '" + s + "' is not a non-negative integer");
        if (std::find(o.seeds.begin(), o.seeds.end(), n) != o.seeds.end()) return fail("--seeds '" + v + "': " + s + " twice");
        o.seeds.push_back(n);
      }
    } else if (a == "--minutes" || a == "--seconds") {
      if (duration_given) return fail(a + ": give --minutes or --seconds once");
      const double scale = a == "--minutes" ? 60.0 : 1.0;
      if (!to_double(v, d) || d <= 0 || d * scale > kMaxFlightS)
        return fail(a + " '" + v + "': expected a duration in (0, " + fmt("%g", kMaxFlightS / scale) + "]");
      o.flight_s = d * scale;
      duration_given = true;
    } else if (a == "--jobs") {
      char* end = nullptr;
      const long n = std::strtol(v.c_str(), &end, 10);
      if (v.empty() || *end != '\0' || n < 1 || n > kMaxJobs) return fail("--jobs '" + v + "': expected an integer in [1, 64]");
      o.jobs = static_cast<int>(n);
    } else if (a == "--backend") {
      if (v != "local" && v != "slurm") return fail("--backend '" + v + "': expected local or slurm");
      o.backend = v;
    } else if (a == "--partition") {
      if (v.empty() || v.find_first_of(" \t\n,") != std::string::npos) return fail("--partition '" + v + "': expected one partition name");
      o.partition = v;
    } else if (a == "--array-limit") {
      char* end = nullptr;
      const long n = std::strtol(v.c_str(), &end, 10);
      if (v.empty() || *end != '\0' || n < 1 || n > kMaxArrayLimit)
        return fail("--array-limit '" + v + "': expected an integer in [1, " + std::to_string(kMaxArrayLimit) + "]");
      o.array_limit = static_cast<int>(n);
    } else if (a == "--speed-limit") {
      if (!to_double(v, d) || d < kMinSpeedLimitMS || d > kMaxSpeedLimitMS)
        return fail("--speed-limit '" + v + "': expected a speed in [" + fmt("%g", kMinSpeedLimitMS) + ", " + fmt("%g", kMaxSpeedLimitMS) + "] m/s");
      o.fw_sets.push_back("auto_speed=" + fmt("%g", d));
    } else if (a == "--publish") {
      o.publish = v;
      publish_args += 2;
    } else if (a == "--table") {
      if (v.empty() || v.find_first_not_of("abcdefghijklmnopqrstuvwxyz0123456789-_") != std::string::npos)
        return fail("--table '" + v + "': expected a name of a-z, 0-9, '-' and '_'");
      o.table = v;
      publish_args += 2;
    } else if (a == "--merge") {
      o.merge = v;
    } else if (a == "--out") {
      o.out = v;
    } else if (a == "--fw-set") {
      const auto eq = v.find('=');
      if (eq == std::string::npos || eq == 0 || eq + 1 == v.size()) return fail("--fw-set '" + v + "': expected NAME=VALUE");
      o.fw_sets.push_back(v);
    } else if (a == "--fw-fence") {
      if (v == "off") {
        o.fw_fence_margin_m = -1.0;
      } else if (!to_double(v, d) || d < 0 || d > kMaxFenceMarginM) {
        return fail("--fw-fence '" + v + "': expected off or a margin in [0, " + fmt("%g", kMaxFenceMarginM) + "] m");
      } else {
        o.fw_fence_margin_m = d;
      }
    } else if (a == "--takeoff") {
      if (!to_double(v, d) || d < 0.5 || d > 10) return fail("--takeoff '" + v + "': expected a height in [0.5, 10] m");
      o.takeoff_m = d;
    } else if (a == "--camera") {
      const auto x = v.find('x'), at = v.find('@');
      if (x == std::string::npos || at == std::string::npos || at < x || x == 0 || at == x + 1 || at + 1 == v.size())
        return fail("--camera '" + v + "': expected WxH@HZ, e.g. 64x64@20");
      o.camera = v;
    }
  }
  if (o.help) {
    r.ok = true;
    return r;
  }
  if (o.table != "table1" && o.publish.empty()) return fail("--table is for --publish");
  if (!o.merge.empty() || !o.task_dir.empty()) {
    // The campaign folder holds every setting: nothing else may be given.
    // A merge may publish its table.
    if (argc != 3 + (o.task_dir.empty() ? publish_args : 1))
      return fail(std::string(o.merge.empty() ? "--task DIR K" : "--merge DIR") +
                  " takes no other flags but --publish/--table after a merge (the campaign in DIR has the settings)");
    r.ok = true;
    return r;
  }
  if (o.out.empty()) return fail("--out DIR is required");
  std::string mixed;
  if (!splits::common_split(o.seeds, mixed))
    return fail("--seeds: " + mixed + "; a table is flown on one split of worlds (sitl/splits/splits.json)");
  if (o.backend == "local" && (!o.partition.empty() || o.array_limit > 0 || o.wait))
    return fail("--partition, --array-limit and --wait are for --backend slurm");
  if (o.backend == "slurm" && !o.publish.empty())
    return fail("--publish with --backend slurm: publish after the merge (canopy evaluate --merge DIR --publish P)");
  if (o.backend == "slurm" && o.jobs != 1)
    return fail("--jobs is for --backend local; with slurm, --array-limit N caps the flights at a time");
  for (const auto& [name, file] : models)
    if (std::find(methods.begin(), methods.end(), name) == methods.end())
      return fail("--model " + name + "=" + file + ": '" + name + "' is not in --methods");
  for (const std::string& m : methods) {
    Method me{m, models.count(m) ? models[m] : std::string()};
    if (me.model.empty() && default_model_file(m) == nullptr)
      return fail("--methods: '" + m + "' is not mtrl, pilotnet or forward; give its model with --model " + m + "=FILE");
    o.methods.push_back(me);
  }
  r.ok = true;
  return r;
}

}  // namespace canopy::sitl::evaluate

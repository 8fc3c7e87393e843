// canopy-evaluate: flights, Table 1, plots (see evaluate.hpp).
#include "sitl/evaluate/evaluate.hpp"

#include <fcntl.h>
#include <limits.h>
#include <signal.h>
#include <sys/prctl.h>
#include <sys/stat.h>
#include <sys/wait.h>
#include <unistd.h>

#include <nlohmann/json.hpp>

#include <algorithm>
#include <chrono>
#include <cmath>
#include <cstdio>
#include <cstdlib>
#include <cstring>
#include <fstream>
#include <iterator>
#include <map>
#include <random>
#include <set>
#include <sstream>
#include <thread>

#include "drivers/socketcan/socketcan.hpp"
#include "sitl/environments/environments.hpp"
#include "sitl/launcher/launcher.hpp"

namespace canopy::sitl::evaluate {
namespace {

using nlohmann::json;

constexpr double kMaxFlightS = 3600.0;
constexpr int kMaxJobs = 64;
constexpr double kProgressPeriodS = 15.0;
constexpr int kPollMs = 50;
constexpr double kFwStopGraceS = 2.0;
constexpr double kMapGridM = 4.0;              // height samples for the route plots
constexpr double kMapMarginM = 10.0;           // obstacles shown beyond the fence
constexpr double kMaxFenceMarginM = 1000.0;    // --fw-fence: checked against each world's fence
constexpr double kMinFwFenceM = 2.0;           // smallest firmware fence radius --fw-fence may leave
constexpr double kCsvRateHz = 10.0;
// canopy-fw charges host CPU time against its 1 ms step (boards/sitl DeadlineClock). On a busy
// virtual machine a step is now and then charged over 1 ms of time the host took, the next
// step starts late and the flight goes another way (docs/evaluation.md). An evaluation measures
// the pilot, not the host: at 1 % a step is late only after 100 ms of CPU, so two runs of a
// flight are byte-identical however many run beside it. Deadlines are measured elsewhere
// (sitl_bench, SitlAutonomy.* at --cpu-scale 1 and 10).
constexpr const char* kFirmwareCpuScale = "0.01";
constexpr int kFirmwareBadFlagsExit = 2;       // canopy-fw: a flag it refused (--set, camera size)
constexpr double kCellM = 2.0;                 // exploration grid

volatile sig_atomic_t g_stop = 0;   // the signal that stopped the run (0: none)
void on_signal(int sig) { g_stop = sig; }

double wall_now() {
  return std::chrono::duration<double>(std::chrono::steady_clock::now().time_since_epoch()).count();
}

std::vector<std::string> split(const std::string& s, char sep) {
  std::vector<std::string> out;
  std::string cur;
  std::stringstream ss(s);
  while (std::getline(ss, cur, sep)) out.push_back(cur);
  if (!s.empty() && s.back() == sep) out.emplace_back();
  return out;
}

bool to_double(const std::string& s, double& out) {
  char* end = nullptr;
  out = std::strtod(s.c_str(), &end);
  return !s.empty() && end != s.c_str() && *end == '\0' && std::isfinite(out);
}

bool make_dirs(const std::string& path, std::string& err) {
  std::string cur;
  for (const std::string& part : split(path, '/')) {
    cur += part;
    if (!cur.empty() && ::mkdir(cur.c_str(), 0755) != 0 && errno != EEXIST) {
      err = "cannot create " + cur + ": " + std::strerror(errno);
      return false;
    }
    cur += "/";
  }
  return true;
}

using launcher::is_file;
using launcher::self_dir;

// canopy-sim / canopy-fw / tools: $CANOPY_SIM etc., next to this binary, or in the build tree
// (sub/), as the launcher finds them (launcher::lookup_binary).
std::string find_binary(const std::string& name, const std::string& sub, std::string& err) {
  const launcher::BinaryLookup b = launcher::lookup_binary(name, {sub});
  if (!b.path.empty() || !b.error.empty()) {
    err = b.error;
    return b.path;
  }
  err = "cannot find " + name + " next to canopy-evaluate (" + self_dir() + ") or in the build tree (" + sub +
        "/); build it or set $" + b.env;
  return {};
}

// launcher::find_model(), canonical (table.json names the real file).
std::string find_model(const std::string& file) {
  const std::string p = launcher::find_model(file);
  if (p.empty()) return p;
  char buf[PATH_MAX];
  return ::realpath(p.c_str(), buf) != nullptr ? std::string(buf) : p;
}

std::string one_line(std::string s) {
  std::replace_if(s.begin(), s.end(), [](char c) { return c == '\n' || c == '|'; }, ' ');
  return s;
}

std::string fmt(const char* f, double v) {
  char b[64];
  std::snprintf(b, sizeof b, f, v);
  return b;
}

// ---- child processes ---------------------------------------------------------------------------
pid_t spawn(const std::vector<std::string>& argv, const std::string& log, std::string& err) {
  std::vector<char*> args;
  for (const std::string& a : argv) args.push_back(const_cast<char*>(a.c_str()));
  args.push_back(nullptr);
  const int fd = ::open(log.c_str(), O_WRONLY | O_CREAT | O_TRUNC | O_CLOEXEC, 0644);
  if (fd < 0) {
    err = "cannot write " + log + ": " + std::strerror(errno);
    return -1;
  }
  const pid_t parent = ::getpid();
  const pid_t pid = ::fork();
  if (pid < 0) {
    err = std::string("fork: ") + std::strerror(errno);
    ::close(fd);
    return -1;
  }
  if (pid == 0) {
    ::prctl(PR_SET_PDEATHSIG, SIGTERM);
    if (::getppid() != parent) ::_exit(127);
    ::setpgid(0, 0);
    ::dup2(fd, STDOUT_FILENO);
    ::dup2(fd, STDERR_FILENO);
    const int devnull = ::open("/dev/null", O_RDONLY);
    if (devnull >= 0) ::dup2(devnull, STDIN_FILENO);
    ::execv(args[0], args.data());
    std::fprintf(stderr, "canopy-evaluate: cannot start %s: %s\n", args[0], std::strerror(errno));
    ::_exit(127);
  }
  ::close(fd);
  return pid;
}

// Non-blocking: true when pid has exited (status in rc: exit code, or 128 + signal).
bool reaped(pid_t pid, int& rc) {
  int st = 0;
  const pid_t r = ::waitpid(pid, &st, WNOHANG);
  if (r != pid) return false;
  rc = WIFEXITED(st) ? WEXITSTATUS(st) : 128 + (WIFSIGNALED(st) ? WTERMSIG(st) : 0);
  return true;
}

void stop_process(pid_t pid) {
  int rc = 0;
  if (reaped(pid, rc)) return;
  ::kill(pid, SIGTERM);
  const double until = wall_now() + kFwStopGraceS;
  while (wall_now() < until) {
    if (reaped(pid, rc)) return;
    std::this_thread::sleep_for(std::chrono::milliseconds(20));
  }
  ::kill(pid, SIGKILL);
  ::waitpid(pid, nullptr, 0);
}

std::string slurp(const std::string& path) {
  std::ifstream f(path);
  std::stringstream ss;
  ss << f.rdbuf();
  return ss.str();
}

// FNV-1a (64-bit) of a file's bytes as 16 hex digits ("" when it cannot be read). Not CRC-32:
// a model file ends with the CRC-32 of what precedes it, so every model file's CRC-32 is the
// same constant.
constexpr uint64_t kFnvOffsetBasis = 0xcbf29ce484222325ull;
constexpr uint64_t kFnvPrime = 0x100000001b3ull;
std::string file_fingerprint(const std::string& path) {
  std::ifstream f(path, std::ios::binary);
  if (!f) return "";
  uint64_t h = kFnvOffsetBasis;
  for (std::istreambuf_iterator<char> it(f), end; it != end; ++it) {
    h ^= static_cast<uint8_t>(*it);
    h *= kFnvPrime;
  }
  char hex[17];
  std::snprintf(hex, sizeof hex, "%016llx", static_cast<unsigned long long>(h));
  return hex;
}

// The last n lines of a file, without the final newline.
std::string last_lines(const std::string& path, int n) {
  std::string t = slurp(path);
  while (!t.empty() && t.back() == '\n') t.pop_back();
  std::size_t pos = t.size();
  for (int i = 0; i < n; ++i) {
    pos = pos == 0 ? std::string::npos : t.rfind('\n', pos - 1);
    if (pos == std::string::npos) return t;
  }
  return t.substr(pos + 1);
}

// Simulated time of the last CSV row (progress), -1 if none.
double csv_time(const std::string& path) {
  std::ifstream f(path, std::ios::ate);
  if (!f) return -1;
  const std::streamoff size = f.tellg();
  const std::streamoff back = std::min<std::streamoff>(size, 400);
  f.seekg(size - back);
  std::string chunk(static_cast<std::size_t>(back), '\0');
  f.read(chunk.data(), back);
  const auto end = chunk.find_last_of('\n');
  if (end == std::string::npos || end == 0) return -1;
  const auto start = chunk.find_last_of('\n', end - 1);
  if (start == std::string::npos) return -1;
  double t = -1;
  to_double(chunk.substr(start + 1, chunk.find(',', start + 1) - start - 1), t);
  return t;
}

struct Flight {
  FlightResult r;
  std::string model, abs_dir, bus_name;
  socketcan::BusHandle bus;
  double fw_fence_m = 0.0;   // the firmware's auto_fence (0: off)
  pid_t sim = -1, fw = -1;
  int sim_rc = -1, fw_rc = -1;
  bool fw_gone = false;
  double start = 0;
};

std::string mission_text(const EvalOptions& o) {
  std::ostringstream m;
  m << "# canopy-evaluate: take off in position hold, then the network flies for the duration.\n"
    << "mode poshold\narm\ntakeoff " << o.takeoff_m << "\nmode auto\nwait " << o.flight_s << "\n";
  // Not a mission command: names the firmware's geofence so --reuse tells the settings apart.
  if (o.fw_fence_margin_m >= 0) m << "# canopy-fw --set auto_fence=<world fence - " << o.fw_fence_margin_m << " m>\n";
  for (const std::string& kv : o.fw_sets) m << "# canopy-fw --set " << kv << "\n";
  return m.str();
}

bool start_flight(Flight& f, const EvalOptions& o, const std::string& sim_bin, const std::string& fw_bin,
                  int index, std::string& err) {
  if (!make_dirs(f.abs_dir, err)) return false;
  const std::string mission = f.abs_dir + "/flight.mission";
  {
    std::ofstream m(mission);
    m << mission_text(o);
    if (!m) {
      err = "cannot write " + mission;
      return false;
    }
  }
  f.bus_name = "canopy-eval-" + std::to_string(::getpid()) + "-" + std::to_string(index);
  const std::string bus = "local:" + f.bus_name;
  auto b = socketcan::open_bus(bus);
  if (!b) {
    err = b.error().what();
    return false;
  }
  f.bus = *b;
  const std::string seed = std::to_string(f.r.seed);
  std::vector<std::string> fw_args = {fw_bin, "--bus", bus, "--console", "none", "--camera", f.bus_name, "--model", f.model,
                                      "--network-log", f.abs_dir + "/network.csv", "--cpu-scale", kFirmwareCpuScale};
  if (f.fw_fence_m > 0) fw_args.insert(fw_args.end(), {"--set", "auto_fence=" + fmt("%g", f.fw_fence_m)});
  for (const std::string& kv : o.fw_sets) fw_args.insert(fw_args.end(), {"--set", kv});
  f.fw = spawn(fw_args, f.abs_dir + "/fw.log", err);
  if (f.fw < 0) return false;
  f.sim = spawn({sim_bin, "--bus", bus, "--env", f.r.env, "--env-seed", seed, "--seed", seed, "--camera", o.camera,
                 "--camera-name", f.bus_name, "--interventions", "--mission", mission, "--json", f.abs_dir + "/sim.json",
                 "--csv", f.abs_dir + "/track.csv", "--csv-rate", fmt("%g", kCsvRateHz), "--speed", "max"},
                f.abs_dir + "/sim.log", err);
  if (f.sim < 0) {
    stop_process(f.fw);
    return false;
  }
  f.start = wall_now();
  return true;
}

// Exploration from the track: cells visited and reach, in mode auto.
void explore(const std::string& abs_dir, FlightResult& r) {
  {
    std::ifstream tr(abs_dir + "/track.csv");
    std::string row;
    std::set<std::pair<long, long>> cells;
    std::getline(tr, row);   // header: t_s,n_m,e_m,...,mode (column 24),...
    while (std::getline(tr, row)) {
      const std::vector<std::string> c = split(row, ',');
      double n = 0, e = 0;
      if (c.size() < 24 || c[23] != "auto" || !to_double(c[1], n) || !to_double(c[2], e)) continue;
      cells.insert({static_cast<long>(std::floor(n / kCellM)), static_cast<long>(std::floor(e / kCellM))});
      r.reach_m = std::max(r.reach_m, std::hypot(n, e));
    }
    r.area_m2 = static_cast<double>(cells.size()) * kCellM * kCellM;
  }
}

void read_results(Flight& f) {
  FlightResult& r = f.r;
  r.wall_s = wall_now() - f.start;
  const std::string text = slurp(f.abs_dir + "/sim.json");
  const json j = json::parse(text, nullptr, false);
  if (j.is_discarded() || !j.is_object()) {
    r.ok = false;
    r.error = "no simulator summary (exit " + std::to_string(f.sim_rc) + "): " + last_lines(f.abs_dir + "/sim.log", 3);
    return;
  }
  r.ok = j.value("ok", false) && f.sim_rc == 0;
  if (!r.ok) r.error = j.value("error", "canopy-sim exit " + std::to_string(f.sim_rc));
  if (f.fw_gone && f.fw_rc != 0 && f.fw_rc != 128 + SIGTERM) {
    r.ok = false;
    r.error = "canopy-fw exited early (status " + std::to_string(f.fw_rc) + "): " + last_lines(f.abs_dir + "/fw.log", 3);
  }
  r.distance_m = j.value("autonomous_distance_m", 0.0);
  r.duration_s = j.value("autonomous_time_s", 0.0);
  if (j.contains("interventions")) {
    const json& iv = j["interventions"];
    r.interventions = iv.value("count", 0);
    r.collisions = iv["by_kind"].value("collision", 0);
    r.depth_box = iv["by_kind"].value("depth_box", 0);
    r.geofence = iv["by_kind"].value("geofence", 0);
  }
  if (j.contains("mission") && !j["mission"].value("done", false) && r.ok) {
    r.ok = false;
    r.error = "mission did not finish";
  }
  explore(f.abs_dir, r);
  std::ifstream net(f.abs_dir + "/network.csv");
  std::string line;
  uint64_t rows = 0;
  while (std::getline(net, line)) ++rows;
  r.network_outputs = rows > 0 ? rows - 1 : 0;
  // The firmware's end-of-run summary: "canopy-fw: network ... fence_turns=N ...".
  std::ifstream fw(f.abs_dir + "/fw.log");
  while (std::getline(fw, line)) {
    const std::size_t at = line.find(" fence_turns=");
    if (line.rfind("canopy-fw: network ", 0) == 0 && at != std::string::npos)
      r.fence_turns = std::atoi(line.c_str() + at + std::strlen(" fence_turns="));
  }
}

json flight_json(const FlightResult& r) {
  const auto rel = reliability_pct(r.interventions, r.distance_m);
  return {{"method", r.method}, {"env", r.env}, {"seed", r.seed}, {"dir", r.dir}, {"ok", r.ok}, {"error", r.error},
          {"ni", r.interventions},
          {"ni_by_kind", {{"collision", r.collisions}, {"depth_box", r.depth_box}, {"geofence", r.geofence}}},
          {"distance_m", r.distance_m}, {"duration_s", r.duration_s},
          {"reliability_pct", rel ? json(*rel) : json(nullptr)}, {"behaviour", behaviour(r.distance_m, r.duration_s)},
          {"network_outputs", r.network_outputs}, {"fence_turns", r.fence_turns}, {"wall_s", r.wall_s}, {"model", r.model}, {"model_fnv1a", r.model_fnv1a},
          {"area_m2", r.area_m2}, {"reach_m", r.reach_m}};
}

// --reuse: a finished flight in the output folder flown with the same mission and model.
bool load_reusable(const std::string& abs_dir, const std::string& mission, const std::string& model,
                   const std::string& model_fnv1a, FlightResult& r) {
  if (slurp(abs_dir + "/flight.mission") != mission) return false;
  const json j = json::parse(slurp(abs_dir + "/flight.json"), nullptr, false);
  if (j.is_discarded() || !j.is_object() || !j.value("ok", false)) return false;
  if (j.contains("model") && !j["model"].get<std::string>().empty() && j["model"].get<std::string>() != model) return false;
  // Same path is not same model: a retrained file copied over the old one must be flown again.
  if (!j.contains("model_fnv1a") || !j["model_fnv1a"].is_string() || j["model_fnv1a"].get<std::string>() != model_fnv1a)
    return false;
  r.ok = true;
  r.interventions = j.value("ni", 0);
  r.collisions = j["ni_by_kind"].value("collision", 0);
  r.depth_box = j["ni_by_kind"].value("depth_box", 0);
  r.geofence = j["ni_by_kind"].value("geofence", 0);
  r.distance_m = j.value("distance_m", 0.0);
  r.duration_s = j.value("duration_s", 0.0);
  r.wall_s = j.value("wall_s", 0.0);
  r.network_outputs = j.value("network_outputs", uint64_t{0});
  r.fence_turns = j.value("fence_turns", 0);
  explore(abs_dir, r);
  return true;
}

// Obstacle map of one world for the route plots: fence, collision circles near the fence,
// coarse terrain heights.
bool write_map(const std::string& env_name, uint64_t seed, const std::string& path, std::string& err) {
  const auto kind = env::parse_kind(env_name);
  const env::Environment e = env::Environment::generate(*kind, seed);
  const double fence = e.fence_half_size_m();
  const double lim = fence + kMapMarginM;
  json circles = json::array();
  for (const Cylinder& c : e.collision_cylinders())
    if (std::abs(c.north_m) <= lim && std::abs(c.east_m) <= lim) circles.push_back({c.north_m, c.east_m, c.radius_m});
  json heights = json::array();
  const int n = static_cast<int>(std::floor(2.0 * lim / kMapGridM)) + 1;
  for (int i = 0; i < n; ++i) {
    json row = json::array();
    for (int k = 0; k < n; ++k) row.push_back(e.ground_height(-lim + i * kMapGridM, -lim + k * kMapGridM));
    heights.push_back(row);
  }
  const double datum = e.ground_height(0.0, 0.0);
  const json j = {{"env", env_name}, {"seed", seed}, {"fence_half_size_m", fence}, {"obstacles_ne_r", circles},
                  {"ground", {{"origin_m", -lim}, {"step_m", kMapGridM}, {"n", n}, {"height_m", heights}}},
                  {"spawn_ground_m", datum}};
  std::ofstream f(path);
  f << j.dump() << "\n";
  if (!f) {
    err = "cannot write " + path;
    return false;
  }
  return true;
}

std::string plot_script() {
  for (const std::string& d : launcher::tree_dirs("sitl/evaluate"))
    if (is_file(d + "/plot_evaluation.py")) return d + "/plot_evaluation.py";
  return {};
}

}  // namespace

// ---- options --------------------------------------------------------------------------------
const char* eval_usage() {
  return "usage: canopy-evaluate --out DIR [options]\n"
         "  --methods LIST     comma-separated: mtrl, pilotnet, forward (default all three)\n"
         "  --model NAME=FILE  model of a method (repeatable; needed for a name other than the three)\n"
         "  --envs LIST        forest, mountain, plain, hill-forest, understorey (default the first three)\n"
         "  --seeds LIST       environment + noise seeds (default 1,2)\n"
         "  --minutes M        autonomous simulated minutes per flight (default 10)\n"
         "  --seconds S        the same in seconds\n"
         "  --jobs N           flights in parallel (default 1; each flight is two processes)\n"
         "  --takeoff H        take-off height before the network flies (m, default 4)\n"
         "  --camera WxH@HZ    camera (default 64x64@20: the f405 input at 20 Hz)\n"
         "  --no-plots         skip the PNG plots\n"
         "  --reuse            keep flights already finished in DIR (same mission and model)\n"
         "  --fw-fence M|off   the firmware's own geofence (auto_fence) at the world's fence less\n"
         "                     M metres, on the vehicle's estimate (default 10; off: none)\n"
         "  --fw-set NAME=VALUE  a firmware parameter for every flight (repeatable; canopy-fw --set;\n"
         "                     a bad name or value stops the evaluation at the first flight)\n"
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
    const bool takes = a == "--methods" || a == "--model" || a == "--envs" || a == "--seeds" || a == "--minutes" ||
                       a == "--seconds" || a == "--jobs" || a == "--out" || a == "--takeoff" || a == "--camera" ||
                       a == "--fw-fence" || a == "--fw-set";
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
        if (!env::parse_kind(e)) return fail("--envs '" + v + "': '" + e + "' is not " + env::kKindNames);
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
  if (o.out.empty()) return fail("--out DIR is required");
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

// ---- metrics --------------------------------------------------------------------------------
std::optional<double> reliability_pct(int interventions, double distance_m) {
  if (!(distance_m > 0.0)) return std::nullopt;
  return 100.0 * (1.0 - static_cast<double>(interventions) * 1.0 / distance_m);
}

namespace {
// The statistic over kBootstrapResamples resamples (with replacement) of n items, sorted;
// resamples where it is undefined are dropped. One fixed mt19937_64 seed: the standard fixes
// its sequence, so a table is the same everywhere.
template <typename Statistic>
std::vector<double> bootstrap(std::size_t n, Statistic statistic) {
  std::mt19937_64 rng(kBootstrapSeed);
  std::vector<double> values;
  values.reserve(kBootstrapResamples);
  std::vector<std::size_t> idx(n);
  for (int b = 0; b < kBootstrapResamples; ++b) {
    for (std::size_t k = 0; k < n; ++k) idx[k] = static_cast<std::size_t>(rng() % n);
    if (const std::optional<double> v = statistic(idx)) values.push_back(*v);
  }
  std::sort(values.begin(), values.end());
  return values;
}

// Middle kIntervalLevel of sorted values (not empty).
Interval percentile_interval(const std::vector<double>& sorted) {
  const double tail = 0.5 * (1.0 - kIntervalLevel);
  const double last = static_cast<double>(sorted.size() - 1);
  return Interval{sorted[static_cast<std::size_t>(std::floor(tail * last))],
                  sorted[static_cast<std::size_t>(std::ceil((1.0 - tail) * last))]};
}
}  // namespace

std::optional<Interval> reliability_interval(const std::vector<int>& interventions, const std::vector<double>& distance_m) {
  const std::size_t n = std::min(interventions.size(), distance_m.size());
  if (n < kMinBootstrapFlights) return std::nullopt;
  const std::vector<double> values = bootstrap(n, [&](const std::vector<std::size_t>& idx) {
    int ni = 0;
    double dist = 0.0;
    for (std::size_t i : idx) {
      ni += interventions[i];
      dist += distance_m[i];
    }
    return reliability_pct(ni, dist);
  });
  if (values.empty()) return std::nullopt;
  return percentile_interval(values);
}

std::optional<PairedDifference> paired_difference(const std::vector<FlightResult>& flights, const std::string& first,
                                                  const std::string& other, const std::string& env) {
  std::map<uint64_t, const FlightResult*> a, b;
  for (const FlightResult& f : flights) {
    if (f.env != env || !f.ok) continue;
    if (f.method == first) a[f.seed] = &f;
    if (f.method == other) b[f.seed] = &f;
  }
  std::vector<std::pair<const FlightResult*, const FlightResult*>> pairs;
  for (const auto& [seed, fa] : a) {
    const auto it = b.find(seed);
    if (it != b.end()) pairs.emplace_back(fa, it->second);
  }
  if (pairs.size() < kMinBootstrapFlights) return std::nullopt;
  auto diff_of = [&](const std::vector<std::size_t>& idx) -> std::optional<double> {
    int na = 0, nb = 0;
    double da = 0.0, db = 0.0;
    for (std::size_t i : idx) {
      na += pairs[i].first->interventions;
      da += pairs[i].first->distance_m;
      nb += pairs[i].second->interventions;
      db += pairs[i].second->distance_m;
    }
    const auto ra = reliability_pct(na, da), rb = reliability_pct(nb, db);
    if (!ra || !rb) return std::nullopt;
    return *ra - *rb;
  };
  const std::size_t n = pairs.size();
  std::vector<std::size_t> all(n);
  for (std::size_t i = 0; i < n; ++i) all[i] = i;
  const auto whole = diff_of(all);
  if (!whole) return std::nullopt;
  const std::vector<double> values = bootstrap(n, diff_of);
  if (values.empty()) return std::nullopt;
  const auto ahead = std::count_if(values.begin(), values.end(), [](double d) { return d > 0.0; });
  PairedDifference p;
  p.env = env;
  p.first = first;
  p.other = other;
  p.seeds = static_cast<int>(n);
  p.difference = *whole;
  p.interval = percentile_interval(values);
  p.first_ahead = static_cast<double>(ahead) / static_cast<double>(values.size());
  return p;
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

const char* behaviour(double distance_m, double duration_s) {
  if (!(duration_s > 0.0)) return "hovering";
  return distance_m / duration_s >= kFlyingMinSpeedMS ? "flying" : "hovering";
}

std::vector<TableRow> aggregate(const std::vector<FlightResult>& flights, const std::vector<Method>& methods,
                                const std::vector<std::string>& envs) {
  std::vector<TableRow> rows;
  for (const std::string& e : envs) {
    for (const Method& m : methods) {
      TableRow row;
      row.method = m.name;
      row.env = e;
      std::vector<int> ni;
      std::vector<double> dist;
      for (const FlightResult& f : flights) {
        if (f.method != m.name || f.env != e) continue;
        ++row.flights;
        if (!f.ok) {
          ++row.failed;
          continue;
        }
        row.interventions += f.interventions;
        row.distance_m += f.distance_m;
        row.duration_s += f.duration_s;
        ni.push_back(f.interventions);
        dist.push_back(f.distance_m);
      }
      row.reliability = reliability_pct(row.interventions, row.distance_m);
      row.reliability_interval = reliability_interval(ni, dist);
      row.behaviour = behaviour(row.distance_m, row.duration_s);
      rows.push_back(row);
    }
  }
  return rows;
}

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

// ---- the run ----------------------------------------------------------------------------------
int run_evaluation(const EvalOptions& o_in) {
  EvalOptions o = o_in;
  std::string err;
  const std::string sim_bin = find_binary("canopy-sim", "sitl/sim", err);
  const std::string fw_bin = sim_bin.empty() ? std::string() : find_binary("canopy-fw", "boards/sitl", err);
  if (sim_bin.empty() || fw_bin.empty()) {
    std::fprintf(stderr, "canopy-evaluate: error: %s\n", err.c_str());
    return 2;
  }
  if (!make_dirs(o.out + "/flights", err) || !make_dirs(o.out + "/maps", err)) {
    std::fprintf(stderr, "canopy-evaluate: error: %s\n", err.c_str());
    return 2;
  }
  // Models: --model, else nn/models/<default>; the forward baseline is generated when missing.
  for (Method& m : o.methods) {
    if (!m.model.empty()) {
      if (!is_file(m.model)) {
        std::fprintf(stderr, "canopy-evaluate: error: --model %s=%s: no such file\n", m.name.c_str(), m.model.c_str());
        return 2;
      }
      continue;
    }
    const char* file = default_model_file(m.name);
    m.model = find_model(file);
    if (m.model.empty() && m.name == "forward") {
      std::string terr;
      const std::string tool = find_binary("mtrl-constant-model", "nn/tools", terr);
      const std::string out = o.out + "/forward_int8.mtrl";
      if (!tool.empty()) {
        const std::string log = o.out + "/forward_model.log";
        const pid_t pid = spawn({tool, "--preset", "f405", "--out", out}, log, terr);
        int rc = -1;
        if (pid > 0) {
          ::waitpid(pid, &rc, 0);
          if (WIFEXITED(rc) && WEXITSTATUS(rc) == 0 && is_file(out)) m.model = out;
        }
      }
      if (m.model.empty()) {
        std::fprintf(stderr, "canopy-evaluate: error: no %s in nn/models and mtrl-constant-model (nn/tools) could not make it (%s); give --model forward=FILE\n",
                     file, terr.c_str());
        return 2;
      }
      std::fprintf(stderr, "canopy-evaluate: forward: generated %s with %s\n", out.c_str(), tool.c_str());
    }
    if (m.model.empty()) {
      std::fprintf(stderr, "canopy-evaluate: error: method %s: model %s not found in nn/models (or $CANOPY_MODEL_DIR); give --model %s=FILE\n",
                   m.name.c_str(), file, m.name.c_str());
      return 2;
    }
  }
  for (const Method& m : o.methods) std::fprintf(stderr, "canopy-evaluate: %s: %s\n", m.name.c_str(), m.model.c_str());
  for (const std::string& e : o.envs)
    for (uint64_t s : o.seeds)
      if (!write_map(e, s, o.out + "/maps/" + e + "-s" + std::to_string(s) + ".json", err)) {
        std::fprintf(stderr, "canopy-evaluate: error: %s\n", err.c_str());
        return 2;
      }
  // The firmware's geofence per world: the harness's square fence (half size) less the margin,
  // so the firmware turns back before the safety pilot's fence while its own estimate has
  // drifted by less than the margin.
  std::map<std::string, double> fw_fence;
  for (const std::string& e : o.envs) {
    if (o.fw_fence_margin_m < 0) {
      fw_fence[e] = 0.0;
      continue;
    }
    const double half = env::Environment::generate(*env::parse_kind(e), 0).fence_half_size_m();
    fw_fence[e] = half - o.fw_fence_margin_m;
    if (fw_fence[e] < kMinFwFenceM) {
      std::fprintf(stderr, "canopy-evaluate: error: --fw-fence %g: the %s fence is %g m (half size), which leaves %g m (at least %g)\n",
                   o.fw_fence_margin_m, e.c_str(), half, fw_fence[e], kMinFwFenceM);
      return 2;
    }
  }

  std::map<std::string, std::string> fingerprints;   // model file -> FNV-1a, read once
  for (const Method& m : o.methods) fingerprints.emplace(m.model, file_fingerprint(m.model));
  std::vector<Flight> flights;
  for (const std::string& e : o.envs)
    for (const Method& m : o.methods)
      for (uint64_t s : o.seeds) {
        Flight f;
        f.r.method = m.name;
        f.r.env = e;
        f.r.seed = s;
        f.fw_fence_m = fw_fence[e];
        f.r.dir = "flights/" + m.name + "-" + e + "-s" + std::to_string(s);
        f.abs_dir = o.out + "/" + f.r.dir;
        f.model = m.model;
        f.r.model = m.model;
        f.r.model_fnv1a = fingerprints.at(m.model);
        flights.push_back(std::move(f));
      }
  struct sigaction sa{};
  sa.sa_handler = on_signal;
  sigemptyset(&sa.sa_mask);
  sigaction(SIGINT, &sa, nullptr);
  sigaction(SIGTERM, &sa, nullptr);
  signal(SIGPIPE, SIG_IGN);

  const double t0 = wall_now();
  std::fprintf(stderr, "canopy-evaluate: %zu flights (%zu methods x %zu envs x %zu seeds), %g s autonomous each, %d in parallel, out %s\n",
               flights.size(), o.methods.size(), o.envs.size(), o.seeds.size(), o.flight_s, o.jobs, o.out.c_str());
  std::size_t next = 0, done = 0;
  std::vector<std::size_t> running;
  double last_progress = wall_now();
  int rc_all = 0;
  std::string refused;   // canopy-fw refused its flags: every flight would, so stop
  while ((next < flights.size() || !running.empty()) && !g_stop && refused.empty()) {
    while (next < flights.size() && static_cast<int>(running.size()) < o.jobs) {
      Flight& f = flights[next];
      if (o.reuse && load_reusable(f.abs_dir, mission_text(o), f.model, f.r.model_fnv1a, f.r)) {
        ++done;
        ++next;
        std::fprintf(stderr, "canopy-evaluate: [%zu/%zu] %s: reused (%.1f m in %.0f s, NI %d)\n", done, flights.size(),
                     f.r.dir.c_str(), f.r.distance_m, f.r.duration_s, f.r.interventions);
        continue;
      }
      if (!start_flight(f, o, sim_bin, fw_bin, static_cast<int>(next), err)) {
        f.r.ok = false;
        f.r.error = err;
        ++done;
        std::fprintf(stderr, "canopy-evaluate: [%zu/%zu] %s: cannot start: %s\n", done, flights.size(), f.r.dir.c_str(), err.c_str());
        rc_all = 1;
      } else {
        running.push_back(next);
      }
      ++next;
    }
    for (std::size_t k = 0; k < running.size();) {
      Flight& f = flights[running[k]];
      if (!f.fw_gone && reaped(f.fw, f.fw_rc)) {
        f.fw_gone = true;   // the simulator then times out
        if (f.fw_rc == kFirmwareBadFlagsExit) {
          refused = f.r.dir + ": " + last_lines(f.abs_dir + "/fw.log", 1);
          break;
        }
      }
      if (!reaped(f.sim, f.sim_rc)) {
        ++k;
        continue;
      }
      if (!f.fw_gone) stop_process(f.fw);
      read_results(f);
      f.bus.reset();
      socketcan::unlink_local_bus(f.bus_name);
      ++done;
      const FlightResult& r = f.r;
      if (r.ok) {
        std::fprintf(stderr, "canopy-evaluate: [%zu/%zu] %s: %.1f m in %.0f s, NI %d (%d collision, %d depth box, %d fence), %llu network outputs, %.0f s wall\n",
                     done, flights.size(), r.dir.c_str(), r.distance_m, r.duration_s, r.interventions, r.collisions, r.depth_box,
                     r.geofence, static_cast<unsigned long long>(r.network_outputs), r.wall_s);
      } else {
        rc_all = 1;
        std::fprintf(stderr, "canopy-evaluate: [%zu/%zu] %s: FAILED: %s\n", done, flights.size(), r.dir.c_str(), r.error.c_str());
      }
      std::ofstream(f.abs_dir + "/flight.json") << flight_json(r).dump(2) << "\n";
      running.erase(running.begin() + static_cast<std::ptrdiff_t>(k));
    }
    if (wall_now() - last_progress > kProgressPeriodS && !running.empty()) {
      last_progress = wall_now();
      std::string line;
      for (std::size_t i : running) {
        const double t = csv_time(flights[i].abs_dir + "/track.csv");
        line += " " + flights[i].r.dir.substr(8) + (t >= 0 ? fmt(" t=%.0fs", t) : std::string(" starting"));
      }
      std::fprintf(stderr, "canopy-evaluate: %zu/%zu done, %.0f s wall; running:%s\n", done, flights.size(), wall_now() - t0, line.c_str());
    }
    std::this_thread::sleep_for(std::chrono::milliseconds(kPollMs));
  }
  if (g_stop || !refused.empty()) {
    if (refused.empty()) {
      std::fprintf(stderr, "canopy-evaluate: interrupted by signal %d (%s), stopping the running flights; no table written\n",
                   static_cast<int>(g_stop), strsignal(g_stop));
    } else {
      std::fprintf(stderr, "canopy-evaluate: error: canopy-fw refused its flags in %s\n", refused.c_str());
    }
    for (std::size_t i : running) {
      stop_process(flights[i].sim);
      if (!flights[i].fw_gone) stop_process(flights[i].fw);
      socketcan::unlink_local_bus(flights[i].bus_name);
    }
    return refused.empty() ? launcher::kExitSignalBase + static_cast<int>(g_stop) : 2;
  }

  std::vector<FlightResult> results;
  for (const Flight& f : flights) results.push_back(f.r);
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
                    {"fw_fence_m", fw_fence},
                    {"rules", {{"reliability", "100 * (1 - NI * 1 m / distance_m)"},
                               {"reliability_95", "percentile bootstrap over the row's flights, " + std::to_string(kBootstrapResamples) +
                                                      " resamples, generator seed " + std::to_string(kBootstrapSeed)},
                               {"behaviour", "flying if distance_m / duration_s >= " + fmt("%.1f", kFlyingMinSpeedMS) + " m/s, else hovering"},
                               {"intervention", "collision, forward depth box < 1 m, or geofence exit (canopy-sim --interventions)"},
                               {"distance", "sim.json autonomous_distance_m: airborne in mode auto, outside the safety pilot's takeovers"}}},
                    {"wall_s", wall_now() - t0}};
  std::ofstream(o.out + "/table.json") << out.dump(2) << "\n";
  std::string md = table_markdown(rows, o) + paired_markdown(results, o);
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
  std::fprintf(stderr, "canopy-evaluate: table %s/table.md (%.0f s wall)\n%s", o.out.c_str(), wall_now() - t0, md.c_str());
  if (o.plots) {
    const std::string script = plot_script();
    if (script.empty()) {
      std::fprintf(stderr, "canopy-evaluate: warning: sitl/evaluate/plot_evaluation.py not found, no plots\n");
    } else {
      const pid_t pid = spawn({"/usr/bin/python3", script, o.out}, o.out + "/plots.log", err);
      int st = -1;
      if (pid > 0) ::waitpid(pid, &st, 0);
      if (pid <= 0 || !WIFEXITED(st) || WEXITSTATUS(st) != 0)
        std::fprintf(stderr, "canopy-evaluate: warning: plotting failed (see %s/plots.log): %s\n", o.out.c_str(),
                     last_lines(o.out + "/plots.log", 2).c_str());
      else
        std::fprintf(stderr, "canopy-evaluate: plots in %s (%s)\n", o.out.c_str(), last_lines(o.out + "/plots.log", 1).c_str());
    }
  }
  if (rc_all != 0) {
    // The last line says what failed: a flight that did not start or died is not in the table.
    std::size_t failed = 0;
    const FlightResult* first = nullptr;
    for (const Flight& f : flights) {
      if (f.r.ok) continue;
      ++failed;
      if (first == nullptr) first = &f.r;
    }
    std::fprintf(stderr, "canopy-evaluate: %zu of %zu flights FAILED (first %s: %s); exit %d\n", failed, flights.size(),
                 first ? first->dir.c_str() : "?", first ? first->error.c_str() : "?", rc_all);
  }
  return rc_all;
}

}  // namespace canopy::sitl::evaluate

// sitl/evaluate: one flight (a canopy-sim + canopy-fw pair on its own local bus), its results
// and its files; the route plots' maps.
#include <limits.h>
#include <signal.h>
#include <stdlib.h>
#include <sys/mman.h>
#include <sys/stat.h>
#include <unistd.h>

#include <algorithm>
#include <array>
#include <cerrno>
#include <chrono>
#include <cstring>
#include <fstream>
#include <iterator>
#include <set>

#include "firmware/mavlink/mavlink.hpp"
#include "sitl/environments/environments.hpp"
#include "sitl/camera_link/camera_link.hpp"
#include "sitl/evaluate/evaluate_internal.hpp"
#include "sitl/launcher/launcher.hpp"
#include "sitl/process/process.hpp"

namespace canopy::sitl::evaluate::detail {
namespace {

constexpr double kMapGridM = 4.0;       // height samples for the route plots
constexpr double kMapMarginM = 10.0;    // obstacles shown beyond the fence
constexpr double kCsvRateHz = 10.0;
constexpr double kFwStopGraceS = 2.0;
// canopy-fw charges host CPU time against its 1 ms step (boards/sitl DeadlineClock). On a busy
// virtual machine a step is now and then charged over 1 ms of time the host took, the next
// step starts late and the flight goes another way (docs/evaluation.md). An evaluation measures
// the pilot, not the host: at 1 % a step is late only after 100 ms of CPU, so two runs of a
// flight are byte-identical however many run beside it. Deadlines are measured elsewhere
// (sitl_bench, SitlAutonomy.* at --cpu-scale 1 and 10).
constexpr const char* kFirmwareCpuScale = "0.01";
constexpr double kCellM = 2.0;          // exploration grid

using launcher::is_file;
using launcher::self_dir;

}  // namespace

void explore(const std::string& abs_dir, FlightResult& r) {
  std::ifstream tr(abs_dir + "/track.csv");
  std::string row;
  std::set<std::pair<long, long>> cells;
  std::pair<long, long> here{0, 0};
  bool have = false, again = false;   // a previous auto sample; its cell was entered before
  double last_n = 0, last_e = 0;
  r.area_m2 = r.reach_m = r.path_m = r.repeated_m = 0.0;
  std::getline(tr, row);   // header: t_s,n_m,e_m,...,mode (column 24),...
  while (std::getline(tr, row)) {
    const std::vector<std::string> c = split(row, ',');
    double n = 0, e = 0;
    if (c.size() < 24 || !to_double(c[1], n) || !to_double(c[2], e)) continue;
    if (c[23] != "auto") {
      have = false;   // the pilot's takeovers and the take-off are not the network's path
      continue;
    }
    const std::pair<long, long> cell{static_cast<long>(std::floor(n / kCellM)), static_cast<long>(std::floor(e / kCellM))};
    if (!have || cell != here) {
      again = !cells.insert(cell).second;
      here = cell;
    }
    if (have) {
      const double step = std::hypot(n - last_n, e - last_e);
      r.path_m += step;
      if (again) r.repeated_m += step;
    }
    have = true;
    last_n = n;
    last_e = e;
    r.reach_m = std::max(r.reach_m, std::hypot(n, e));
  }
  r.area_m2 = static_cast<double>(cells.size()) * kCellM * kCellM;
}

double wall_now() {
  return std::chrono::duration<double>(std::chrono::steady_clock::now().time_since_epoch()).count();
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

std::string file_sha256(const std::string& path) {
  // Not the CRC-32 a model file ends with: that CRC covers what precedes it, so every model
  // file's CRC-32 is the same constant.
  std::ifstream f(path, std::ios::binary);
  if (!f) return "";
  mavlink::Sha256 h;
  std::array<char, 65536> buf;
  while (f.read(buf.data(), buf.size()) || f.gcount() > 0)
    h.update({reinterpret_cast<const uint8_t*>(buf.data()), static_cast<std::size_t>(f.gcount())});
  static constexpr char kHex[] = "0123456789abcdef";
  std::string hex;
  for (uint8_t b : h.finish()) {
    hex += kHex[b >> 4];
    hex += kHex[b & 0xf];
  }
  return hex;
}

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

std::string find_model(const std::string& file) {
  const std::string p = launcher::find_model(file);
  if (p.empty()) return p;
  char buf[PATH_MAX];
  return ::realpath(p.c_str(), buf) != nullptr ? std::string(buf) : p;
}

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

std::string mission_text(const EvalOptions& o) {
  std::ostringstream m;
  m << "# canopy-evaluate: take off in position hold, then the network flies for the duration.\n"
    << "mode poshold\narm\ntakeoff " << o.takeoff_m << "\nmode auto\nwait " << o.flight_s << "\n";
  // Not a mission command: names the firmware's geofence so --reuse tells the settings apart.
  if (o.fw_fence_margin_m >= 0) m << "# canopy-fw --set auto_fence=<world fence - " << o.fw_fence_margin_m << " m>\n";
  for (const std::string& kv : o.fw_sets) m << "# canopy-fw --set " << kv << "\n";
  return m.str();
}

// The flight's bus and its camera slot (named after the bus): canopy-sim removes the slot at
// its end, but a killed one cannot, so the harness removes both after the flight's processes.
void remove_flight_shm(const std::string& name) {
  socketcan::unlink_local_bus(name);
  char path[camera_link::kMaxNameChars + 16];
  if (camera_link::slot_path(name.c_str(), path)) ::shm_unlink(path);
}

bool start_flight(Flight& f, const EvalOptions& o, const std::string& sim_bin, const std::string& fw_bin, int index,
                  std::string& err) {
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
  std::vector<std::string> fw_args = {fw_bin, "--bus", bus, "--console", "none", "--camera", f.bus_name, "--model", f.r.model,
                                      "--network-log", f.abs_dir + "/network.csv", "--cpu-scale", kFirmwareCpuScale,
                                      "--summary", f.abs_dir + "/fw.json"};
  if (f.fw_fence_m > 0) fw_args.insert(fw_args.end(), {"--set", "auto_fence=" + fmt("%g", f.fw_fence_m)});
  for (const std::string& kv : o.fw_sets) fw_args.insert(fw_args.end(), {"--set", kv});
  f.fw = process::spawn(fw_args, f.abs_dir + "/fw.log", err);
  if (f.fw < 0) return false;
  f.sim = process::spawn({sim_bin, "--bus", bus, "--env", f.r.env, "--env-seed", seed, "--seed", seed, "--camera", o.camera,
                          "--camera-name", f.bus_name, "--interventions", "--mission", mission, "--json", f.abs_dir + "/sim.json",
                          "--csv", f.abs_dir + "/track.csv", "--csv-rate", fmt("%g", kCsvRateHz), "--speed", "max"},
                         f.abs_dir + "/sim.log", err);
  if (f.sim < 0) {
    process::stop(f.fw, kFwStopGraceS);
    return false;
  }
  f.start = wall_now();
  return true;
}

void read_results(Flight& f) {
  FlightResult& r = f.r;
  r.wall_s = wall_now() - f.start;
  const json j = json::parse(process::read_file(f.abs_dir + "/sim.json"), nullptr, false);
  if (j.is_discarded() || !j.is_object()) {
    r.ok = false;
    r.error = "no simulator summary (exit " + std::to_string(f.sim_rc) + "): " + process::last_lines(f.abs_dir + "/sim.log", 3);
    return;
  }
  r.ok = j.value("ok", false) && f.sim_rc == 0;
  if (!r.ok) r.error = j.value("error", "canopy-sim exit " + std::to_string(f.sim_rc));
  if (f.fw_gone && f.fw_rc != 0 && f.fw_rc != process::kSignalBase + SIGTERM) {
    r.ok = false;
    r.error = "canopy-fw exited early (status " + std::to_string(f.fw_rc) + "): " + process::last_lines(f.abs_dir + "/fw.log", 3);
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
  // The firmware's end-of-run summary (canopy-fw --summary).
  std::ifstream fw(f.abs_dir + "/fw.json");
  const json fj = json::parse(fw, nullptr, false);
  if (!fj.is_discarded() && fj.is_object() && fj.contains("network"))
    r.fence_turns = fj["network"].value("fence_turns", 0);
}

json flight_json(const FlightResult& r) {
  const auto rel = reliability_pct(r.interventions, r.distance_m);
  return {{"method", r.method}, {"env", r.env}, {"seed", r.seed}, {"dir", r.dir}, {"ok", r.ok}, {"error", r.error},
          {"ni", r.interventions},
          {"ni_by_kind", {{"collision", r.collisions}, {"depth_box", r.depth_box}, {"geofence", r.geofence}}},
          {"distance_m", r.distance_m}, {"duration_s", r.duration_s},
          {"reliability_pct", rel ? json(*rel) : json(nullptr)}, {"behaviour", behaviour(r.distance_m, r.duration_s)},
          {"network_outputs", r.network_outputs}, {"fence_turns", r.fence_turns}, {"wall_s", r.wall_s}, {"model", r.model}, {"model_sha256", r.model_sha256},
          {"area_m2", r.area_m2}, {"reach_m", r.reach_m}, {"path_m", r.path_m}, {"repeated_m", r.repeated_m}};
}

bool load_flight(const std::string& abs_dir, const std::string& mission, const std::string& model,
                 const std::string& model_sha256, FlightResult& out, std::string& why) {
  const std::string path = abs_dir + "/flight.json";
  if (!is_file(path)) {
    why = "no flight.json";
    return false;
  }
  if (process::read_file(abs_dir + "/flight.mission") != mission) {
    why = "flight.mission differs from this campaign's mission (flown with other settings)";
    return false;
  }
  const json j = json::parse(process::read_file(path), nullptr, false);
  if (j.is_discarded() || !j.is_object()) {
    why = "flight.json is truncated or not JSON";
    return false;
  }
  auto number = [&](const char* k) { return j.contains(k) && j[k].is_number(); };
  const bool by_kind = j.contains("ni_by_kind") && j["ni_by_kind"].is_object();
  if (!j.contains("ok") || !j["ok"].is_boolean() || !number("ni") || !by_kind || !number("distance_m") ||
      !number("duration_s") || !j.contains("error") || !j["error"].is_string()) {
    why = "flight.json lacks ok, error, ni, ni_by_kind, distance_m or duration_s";
    return false;
  }
  if (j.value("method", out.method) != out.method || j.value("env", out.env) != out.env ||
      !j.contains("seed") || !j["seed"].is_number_unsigned() || j["seed"].get<uint64_t>() != out.seed) {
    why = "flight.json is another flight's (" + j.value("method", std::string("?")) + " " + j.value("env", std::string("?")) + ")";
    return false;
  }
  if (j.contains("model") && j["model"].is_string() && !j["model"].get<std::string>().empty() && j["model"].get<std::string>() != model) {
    why = "flown with model " + j["model"].get<std::string>() + ", this campaign names " + model;
    return false;
  }
  // Same path is not same model: a retrained file copied over the old one must be flown again.
  if (!j.contains("model_sha256") || !j["model_sha256"].is_string() || j["model_sha256"].get<std::string>() != model_sha256) {
    why = "flown with another model file (SHA-256 differs from " + model + "'s)";
    return false;
  }
  FlightResult r = out;
  r.ok = j["ok"].get<bool>();
  r.error = j["error"].get<std::string>();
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
  out = r;
  return true;
}

// Obstacle map of one world for the route plots: fence, collision circles near the fence,
// coarse terrain heights.
bool write_map(const std::string& env_name, uint64_t seed, const std::string& path, std::string& err) {
  const std::optional<env::Spec> spec = env::parse_spec(env_name);
  if (!spec) {
    err = "--envs: '" + env_name + "' is not a world";
    return false;
  }
  const env::Environment e = env::Environment::generate(*spec, seed);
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

}  // namespace canopy::sitl::evaluate::detail

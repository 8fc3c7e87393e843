// sitl/evaluate: a campaign's setup (binaries, models, maps, fences, the flights) and the local
// backend, a pool of --jobs flights on this machine (see evaluate.hpp).
#include <signal.h>
#include <unistd.h>

#include <chrono>
#include <cstring>
#include <fstream>
#include <thread>

#include "sitl/environments/environments.hpp"
#include "sitl/evaluate/evaluate_internal.hpp"
#include "sitl/launcher/launcher.hpp"
#include "sitl/process/process.hpp"

namespace canopy::sitl::evaluate {
namespace detail {
namespace {

constexpr double kProgressPeriodS = 15.0;
constexpr int kPollMs = 50;
constexpr double kFwStopGraceS = 2.0;
constexpr double kMinFwFenceM = 2.0;           // smallest firmware fence radius --fw-fence may leave
constexpr int kFirmwareBadFlagsExit = 2;       // canopy-fw: a flag it refused (--set, camera size)

volatile sig_atomic_t g_stop = 0;   // the signal that stopped the run (0: none)
void on_signal(int sig) { g_stop = sig; }

void install_signals() {
  struct sigaction sa{};
  sa.sa_handler = on_signal;
  sigemptyset(&sa.sa_mask);
  sigaction(SIGINT, &sa, nullptr);
  sigaction(SIGTERM, &sa, nullptr);
  signal(SIGPIPE, SIG_IGN);
}

// --model, else nn/models/<default>; the forward baseline is generated into out when missing.
// Exit status 0, or 2 with the message printed.
int resolve_models(EvalOptions& o) {
  for (Method& m : o.methods) {
    if (!m.model.empty()) {
      if (!launcher::is_file(m.model)) {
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
        const pid_t pid = process::spawn({tool, "--preset", "f405", "--out", out}, o.out + "/forward_model.log", terr);
        if (pid > 0 && process::wait(pid) == 0 && launcher::is_file(out)) m.model = out;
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
  return 0;
}

}  // namespace

bool interrupted() { return g_stop != 0; }

int prepare_campaign(const EvalOptions& o_in, Campaign& c) {
  c.o = o_in;
  EvalOptions& o = c.o;
  std::string err;
  c.sim_bin = find_binary("canopy-sim", "sitl/sim", err);
  c.fw_bin = c.sim_bin.empty() ? std::string() : find_binary("canopy-fw", "boards/sitl", err);
  if (c.sim_bin.empty() || c.fw_bin.empty()) {
    std::fprintf(stderr, "canopy-evaluate: error: %s\n", err.c_str());
    return 2;
  }
  if (!make_dirs(o.out + "/flights", err) || !make_dirs(o.out + "/maps", err)) {
    std::fprintf(stderr, "canopy-evaluate: error: %s\n", err.c_str());
    return 2;
  }
  if (const int rc = resolve_models(o); rc != 0) return rc;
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
  for (const std::string& e : o.envs) {
    if (o.fw_fence_margin_m < 0) {
      c.fw_fence[e] = 0.0;
      continue;
    }
    const double half = env::Environment::generate(*env::parse_spec(e), 0).fence_half_size_m();
    c.fw_fence[e] = half - o.fw_fence_margin_m;
    if (c.fw_fence[e] < kMinFwFenceM) {
      std::fprintf(stderr, "canopy-evaluate: error: --fw-fence %g: the %s fence is %g m (half size), which leaves %g m (at least %g)\n",
                   o.fw_fence_margin_m, e.c_str(), half, c.fw_fence[e], kMinFwFenceM);
      return 2;
    }
  }
  std::map<std::string, std::string> fingerprints;   // model file -> SHA-256, read once
  for (const Method& m : o.methods) fingerprints.emplace(m.model, file_sha256(m.model));
  c.plan.clear();
  for (const std::string& e : o.envs)
    for (const Method& m : o.methods)
      for (uint64_t s : o.seeds) {
        FlightResult r;
        r.method = m.name;
        r.env = e;
        r.seed = s;
        r.dir = "flights/" + m.name + "-" + e + "-s" + std::to_string(s);
        r.model = m.model;
        r.model_sha256 = fingerprints.at(m.model);
        c.plan.push_back(std::move(r));
      }
  return 0;
}

json settings_json(const Campaign& c) {
  const EvalOptions& o = c.o;
  json methods = json::array();
  for (const Method& m : o.methods) {
    std::string sha;
    for (const FlightResult& r : c.plan)
      if (r.method == m.name) sha = r.model_sha256;
    methods.push_back({{"name", m.name}, {"model", m.model}, {"model_sha256", sha}});
  }
  return {{"methods", methods}, {"envs", o.envs}, {"seeds", o.seeds}, {"flight_s", o.flight_s},
          {"takeoff_m", o.takeoff_m}, {"camera", o.camera}, {"plots", o.plots},
          {"fw_fence_margin_m", o.fw_fence_margin_m}, {"fw_sets", o.fw_sets}, {"fw_fence_m", c.fw_fence}};
}

int fly(const Campaign& c, const std::vector<std::size_t>& todo, int jobs, bool reuse, std::vector<FlightResult>& results) {
  const EvalOptions& o = c.o;
  install_signals();
  std::vector<Flight> flights(todo.size());
  for (std::size_t k = 0; k < todo.size(); ++k) {
    Flight& f = flights[k];
    f.r = c.plan[todo[k]];
    f.fw_fence_m = c.fw_fence.at(f.r.env);
    f.abs_dir = o.out + "/" + f.r.dir;
  }
  const double t0 = wall_now();
  std::size_t next = 0, done = 0;
  std::vector<std::size_t> running;
  double last_progress = wall_now();
  int rc_all = 0;
  std::string err;
  std::string refused;   // canopy-fw refused its flags: every flight would, so stop
  while ((next < flights.size() || !running.empty()) && !g_stop && refused.empty()) {
    while (next < flights.size() && static_cast<int>(running.size()) < jobs) {
      Flight& f = flights[next];
      std::string why;
      if (reuse && load_flight(f.abs_dir, mission_text(o), f.r.model, f.r.model_sha256, f.r, why) && f.r.ok) {
        ++done;
        ++next;
        std::fprintf(stderr, "canopy-evaluate: [%zu/%zu] %s: reused (%.1f m in %.0f s, NI %d)\n", done, flights.size(),
                     f.r.dir.c_str(), f.r.distance_m, f.r.duration_s, f.r.interventions);
        continue;
      }
      f.r = c.plan[todo[next]];   // nothing from a failed flight's record
      if (!start_flight(f, o, c.sim_bin, c.fw_bin, static_cast<int>(todo[next]), err)) {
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
      if (!f.fw_gone && process::poll(f.fw, f.fw_rc)) {
        f.fw_gone = true;   // the simulator then times out
        if (f.fw_rc == kFirmwareBadFlagsExit) {
          refused = f.r.dir + ": " + process::last_lines(f.abs_dir + "/fw.log", 1);
          break;
        }
      }
      if (!process::poll(f.sim, f.sim_rc)) {
        ++k;
        continue;
      }
      if (!f.fw_gone) process::stop(f.fw, kFwStopGraceS);
      read_results(f);
      f.bus.reset();
      remove_flight_shm(f.bus_name);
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
      process::stop(flights[i].sim, kFwStopGraceS);
      if (!flights[i].fw_gone) process::stop(flights[i].fw, kFwStopGraceS);
      remove_flight_shm(flights[i].bus_name);
    }
    return refused.empty() ? launcher::kExitSignalBase + static_cast<int>(g_stop) : 2;
  }
  for (std::size_t k = 0; k < todo.size(); ++k) results[todo[k]] = flights[k].r;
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

}  // namespace detail

int run_evaluation(const EvalOptions& o) {
  using namespace detail;
  if (!o.merge.empty()) return run_merge(o.merge, o.publish, o.table);
  if (!o.task_dir.empty()) return run_task(o.task_dir, o.task_index);
  if (o.backend == "slurm") return run_slurm(o);
  Campaign c;
  if (const int rc = prepare_campaign(o, c); rc != 0) return rc;
  const double t0 = wall_now();
  std::fprintf(stderr, "canopy-evaluate: %zu flights (%zu methods x %zu envs x %zu seeds), %g s autonomous each, %d in parallel, out %s\n",
               c.plan.size(), o.methods.size(), o.envs.size(), o.seeds.size(), o.flight_s, o.jobs, o.out.c_str());
  std::vector<std::size_t> all(c.plan.size());
  for (std::size_t i = 0; i < all.size(); ++i) all[i] = i;
  std::vector<FlightResult> results(c.plan.size());
  const int rc = fly(c, all, o.jobs, o.reuse, results);
  if (rc == 2 || interrupted()) return rc;
  if (!write_outputs(c, results, wall_now() - t0)) return 2;
  return rc;
}

}  // namespace canopy::sitl::evaluate

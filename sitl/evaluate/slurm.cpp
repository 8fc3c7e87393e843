// sitl/evaluate: the Slurm backend. `--backend slurm` writes the campaign into --out
// (campaign.json: settings, mission and the manifest of flights; slurm/flights.sbatch and
// slurm/merge.sbatch), submits one array job with a task per flight still to fly (task K runs
// `canopy-evaluate --task DIR K`, which flies manifest entry K into flights/M-E-sS/, its log in
// slurm/logs/task-K.out) and a merge job after it (--dependency=afterok, `--merge DIR`), which
// writes the same table.md/table.json/plots as the local backend from the same flights.
#include <limits.h>
#include <stdlib.h>
#include <sys/stat.h>
#include <time.h>
#include <unistd.h>

#include <algorithm>
#include <cstring>
#include <fstream>
#include <set>

#include "sitl/evaluate/evaluate_internal.hpp"
#include "sitl/launcher/launcher.hpp"
#include "sitl/process/process.hpp"
#include "sitl/splits/splits.hpp"

namespace canopy::sitl::evaluate::detail {
namespace {

constexpr const char* kCampaignFile = "campaign.json";
constexpr const char* kCampaignFormat = "canopy-evaluate campaign 2";   // 2: models by SHA-256
constexpr double kClientLimitS = 30.0;          // sinfo / squeue / sbatch against a slow controller
constexpr int kWaitPollMs = 1000;               // --wait: the merge job's state this often
constexpr int kWaitLostPolls = 60;              // --wait: consecutive failed polls: the controller is gone
constexpr int kLogLines = 3;                    // of a failed task's log in the report

void error(const std::string& m) { std::fprintf(stderr, "canopy-evaluate: error: %s\n", m.c_str()); }
void note(const std::string& m) { std::fprintf(stderr, "canopy-evaluate: %s\n", m.c_str()); }

std::string real_path(const std::string& p) {
  char buf[PATH_MAX];
  return ::realpath(p.c_str(), buf) != nullptr ? std::string(buf) : p;
}

std::string shell_quote(const std::string& s) {
  std::string q = "'";
  for (char ch : s) q += ch == '\'' ? std::string("'\\''") : std::string(1, ch);
  return q + "'";
}

std::string last_line(const std::string& s) {
  std::string t = s;
  while (!t.empty() && (t.back() == '\n' || t.back() == ' ')) t.pop_back();
  const auto nl = t.rfind('\n');
  return nl == std::string::npos ? t : t.substr(nl + 1);   // the last line says why
}

std::string task_log(const std::string& dir, std::size_t k) { return dir + "/slurm/logs/task-" + std::to_string(k) + ".out"; }

// "0-3,5,8-9" (sorted indices).
std::string array_spec(const std::vector<std::size_t>& idx) {
  std::string s;
  for (std::size_t i = 0; i < idx.size();) {
    std::size_t j = i;
    while (j + 1 < idx.size() && idx[j + 1] == idx[j] + 1) ++j;
    if (!s.empty()) s += ",";
    s += std::to_string(idx[i]) + (j > i ? "-" + std::to_string(idx[j]) : std::string());
    i = j + 1;
  }
  return s;
}

// A short name for the campaign folder's jobs (the queue check before a re-submission).
std::string job_tag(const std::string& dir) {
  uint64_t h = 0xcbf29ce484222325ull;
  for (char ch : dir) {
    h ^= static_cast<uint8_t>(ch);
    h *= 0x100000001b3ull;
  }
  char hex[9];
  std::snprintf(hex, sizeof hex, "%08llx", static_cast<unsigned long long>(h & 0xffffffffull));
  return hex;
}

// The keys in which two settings objects differ, comma-separated ("" when equal).
std::string differing_keys(const json& a, const json& b) {
  std::set<std::string> keys;
  for (auto it = a.begin(); it != a.end(); ++it) keys.insert(it.key());
  for (auto it = b.begin(); it != b.end(); ++it) keys.insert(it.key());
  std::string d;
  for (const std::string& k : keys)
    if (!a.contains(k) || !b.contains(k) || a[k] != b[k]) d += (d.empty() ? "" : ", ") + k;
  return d;
}

json campaign_json(const Campaign& c) {
  json flights = json::array();
  for (std::size_t i = 0; i < c.plan.size(); ++i) {
    const FlightResult& r = c.plan[i];
    flights.push_back({{"index", i}, {"method", r.method}, {"env", r.env}, {"seed", r.seed}, {"dir", r.dir},
                       {"model", r.model}, {"model_sha256", r.model_sha256}});
  }
  return {{"format", kCampaignFormat}, {"settings", settings_json(c)}, {"mission", mission_text(c.o)},
          {"flights", flights}, {"submitted_unix", static_cast<int64_t>(::time(nullptr))}};
}

// Reads DIR/campaign.json into c (options, fences, plan; binaries only when `binaries`).
// False with the message printed.
bool load_campaign(const std::string& dir_in, Campaign& c, json& raw, bool binaries) {
  const std::string dir = real_path(dir_in);
  const std::string path = dir + "/" + kCampaignFile;
  if (!launcher::is_file(path)) {
    error(path + ": no campaign here (canopy evaluate --backend slurm --out " + dir_in + " ... writes one)");
    return false;
  }
  raw = json::parse(process::read_file(path), nullptr, false);
  if (raw.is_discarded() || !raw.is_object() || raw.value("format", std::string()) != kCampaignFormat) {
    error(path + ": truncated or not a campaign file (" + kCampaignFormat + "); submit the campaign again");
    return false;
  }
  try {
    const json& s = raw.at("settings");
    EvalOptions& o = c.o;
    o = EvalOptions{};
    o.backend = "slurm";
    o.out = dir;
    o.methods.clear();
    for (const json& m : s.at("methods")) o.methods.push_back({m.at("name").get<std::string>(), m.at("model").get<std::string>()});
    o.envs = s.at("envs").get<std::vector<std::string>>();
    o.seeds = s.at("seeds").get<std::vector<uint64_t>>();
    o.flight_s = s.at("flight_s").get<double>();
    o.takeoff_m = s.at("takeoff_m").get<double>();
    o.camera = s.at("camera").get<std::string>();
    o.plots = s.at("plots").get<bool>();
    o.fw_fence_margin_m = s.at("fw_fence_margin_m").get<double>();
    o.fw_sets = s.at("fw_sets").get<std::vector<std::string>>();
    c.fw_fence = s.at("fw_fence_m").get<std::map<std::string, double>>();
    c.plan.clear();
    for (const json& f : raw.at("flights")) {
      FlightResult r;
      r.method = f.at("method").get<std::string>();
      r.env = f.at("env").get<std::string>();
      r.seed = f.at("seed").get<uint64_t>();
      r.dir = f.at("dir").get<std::string>();
      r.model = f.at("model").get<std::string>();
      r.model_sha256 = f.at("model_sha256").get<std::string>();
      if (!c.fw_fence.count(r.env)) throw std::runtime_error("flight " + r.dir + ": no fence for " + r.env);
      c.plan.push_back(r);
    }
    if (raw.at("mission").get<std::string>() != mission_text(o)) throw std::runtime_error("its mission does not follow from its settings");
    std::string mixed;
    if (!splits::common_split(o.seeds, mixed)) throw std::runtime_error("its seeds span several splits: " + mixed);
  } catch (const std::exception& e) {
    error(path + ": damaged campaign file (" + e.what() + "); submit the campaign again");
    return false;
  }
  if (binaries) {
    std::string err;
    c.sim_bin = find_binary("canopy-sim", "sitl/sim", err);
    c.fw_bin = c.sim_bin.empty() ? std::string() : find_binary("canopy-fw", "boards/sitl", err);
    if (c.sim_bin.empty() || c.fw_bin.empty()) {
      error(err + " (on this node: the build must be on a filesystem every node sees)");
      return false;
    }
  }
  return true;
}

// Every flight of the plan with a matching flight.json: results[i] set, done[i] true.
// `why[i]` names what is missing otherwise.
void scan_flights(const Campaign& c, std::vector<FlightResult>& results, std::vector<bool>& done, std::vector<std::string>& why) {
  const std::string mission = mission_text(c.o);
  results = c.plan;
  done.assign(c.plan.size(), false);
  why.assign(c.plan.size(), "");
  for (std::size_t i = 0; i < c.plan.size(); ++i)
    done[i] = load_flight(c.o.out + "/" + c.plan[i].dir, mission, c.plan[i].model, c.plan[i].model_sha256, results[i], why[i]);
}

// The cluster's partitions (sinfo), the default marked; false with the message printed.
bool partitions(std::vector<std::string>& names, std::string& default_name) {
  const char* conf = std::getenv("SLURM_CONF");
  if (conf != nullptr && *conf != '\0' && !launcher::is_file(conf)) {
    error(std::string("$SLURM_CONF names ") + conf + ", which does not exist; start the cluster on this machine with " +
          "scripts/slurm-local up (and run the export it prints), or unset it to use the system's slurm.conf");
    return false;
  }
  if (process::which("sinfo").empty()) {
    error("sinfo is not on $PATH: install the Slurm client tools (Debian slurm-wlm: scripts/deps.sh) or load them (module load slurm)");
    return false;
  }
  const process::Captured s = process::capture({"sinfo", "-h", "-o", "%P"}, kClientLimitS);
  if (s.status != 0) {
    error("cannot reach the Slurm controller (sinfo: " + (s.timed_out ? s.error : last_line(s.out)) + "); start one with " +
          "scripts/slurm-local up and run the export SLURM_CONF=... it prints, or check $SLURM_CONF (" +
          (conf != nullptr ? conf : "unset") + ")");
    return false;
  }
  for (std::string p : split(s.out, '\n')) {
    if (p.empty()) continue;
    if (p.back() == '*') {
      p.pop_back();
      default_name = p;
    }
    names.push_back(p);
  }
  if (names.empty()) {
    error("the Slurm controller lists no partition (sinfo -o %P is empty); add one to slurm.conf");
    return false;
  }
  return true;
}

bool write_script(const std::string& path, const std::string& text) {
  std::ofstream f(path);
  f << text;
  f.close();
  if (!f || ::chmod(path.c_str(), 0755) != 0) {
    error("cannot write " + path);
    return false;
  }
  return true;
}

// The submit's and merge's report of flights without a good result: by name, task and log.
int report_missing(const Campaign& c, const std::vector<bool>& done, const std::vector<std::string>& why) {
  int missing = 0;
  for (std::size_t i = 0; i < c.plan.size(); ++i) {
    if (done[i]) continue;
    ++missing;
    const std::string log = task_log(c.o.out, i);
    const std::string tail = process::last_lines(log, kLogLines);
    error(c.plan[i].dir + " (array task " + std::to_string(i) + "): " + why[i] + "; log " + log +
          (launcher::is_file(log) ? (tail.empty() ? " (empty)" : ":\n" + tail) : " (none: the task has not run)"));
  }
  return missing;
}

}  // namespace

int run_task(const std::string& dir, const std::string& index) {
  Campaign c;
  json raw;
  if (!load_campaign(dir, c, raw, true)) return 2;
  char* end = nullptr;
  const unsigned long long k = std::strtoull(index.c_str(), &end, 10);
  if (index.empty() || *end != '\0' || index[0] == '-' || k >= c.plan.size()) {
    error("--task " + dir + " " + index + ": expected a flight index in [0, " + std::to_string(c.plan.size()) + ")");
    return 2;
  }
  const FlightResult& f = c.plan[static_cast<std::size_t>(k)];
  if (const std::string sha = file_sha256(f.model); sha != f.model_sha256) {
    error("--task " + dir + " " + index + ": model " + f.model + " has SHA-256 " + (sha.empty() ? "(unreadable)" : sha) +
          ", the campaign names " + f.model_sha256 + ": the file changed since the campaign was written; submit it again");
    return 2;
  }
  std::vector<FlightResult> results(c.plan.size());
  return fly(c, {static_cast<std::size_t>(k)}, 1, false, results);
}

int run_merge(const std::string& dir, const std::string& publish, const std::string& table) {
  Campaign c;
  json raw;
  if (!load_campaign(dir, c, raw, false)) return 2;
  c.o.publish = publish;
  c.o.table = table;
  std::vector<FlightResult> results;
  std::vector<bool> done;
  std::vector<std::string> why;
  scan_flights(c, results, done, why);
  if (const int missing = report_missing(c, done, why); missing > 0) {
    error(std::to_string(missing) + " of " + std::to_string(c.plan.size()) + " flights have no usable result: nothing merged. " +
          "Submit the campaign again with the same flags (canopy evaluate --backend slurm --out " + c.o.out +
          " ...): it flies only those");
    return 1;
  }
  int rc = 0;
  for (const FlightResult& r : results)
    if (!r.ok) {
      rc = 1;
      const std::size_t i = static_cast<std::size_t>(&r - results.data());
      error(r.dir + " (array task " + std::to_string(i) + ") FAILED: " + r.error + "; log " + task_log(c.o.out, i));
    }
  const int64_t submitted = raw.value("submitted_unix", int64_t{0});
  if (!write_outputs(c, results, submitted > 0 ? static_cast<double>(::time(nullptr) - submitted) : 0.0)) return 2;
  if (rc != 0) note("failed flights are in the table as failed; submit again with the same flags to fly them again");
  return rc;
}

int run_slurm(const EvalOptions& o_in) {
  if (process::which("sbatch").empty()) {
    error("sbatch is not on $PATH: --backend slurm needs the Slurm client tools (Debian slurm-wlm: scripts/deps.sh; "
          "on a cluster: module load slurm); for a cluster on this machine run scripts/slurm-local up; or fly here "
          "with --backend local");
    return 2;
  }
  std::vector<std::string> parts;
  std::string default_part;
  if (!partitions(parts, default_part)) return 2;
  if (!o_in.partition.empty() && std::find(parts.begin(), parts.end(), o_in.partition) == parts.end()) {
    std::string list;
    for (const std::string& p : parts) list += (list.empty() ? "" : ", ") + p + (p == default_part ? " (default)" : "");
    error("--partition " + o_in.partition + ": the cluster has no such partition (sinfo lists: " + list + ")");
    return 2;
  }
  EvalOptions o = o_in;
  std::string err;
  if (!make_dirs(o.out, err)) {
    error(err);
    return 2;
  }
  o.out = real_path(o.out);   // the jobs may start in another folder, on another node
  const std::string tag = job_tag(o.out);
  const process::Captured queued =
      process::capture({"squeue", "-h", "-o", "%i", "--name=canopy-eval-" + tag + ",canopy-merge-" + tag}, kClientLimitS);
  if (queued.status == 0 && !last_line(queued.out).empty()) {
    std::string ids = queued.out;
    std::replace(ids.begin(), ids.end(), '\n', ' ');
    error(o.out + " still has jobs in the queue (" + ids + "): wait for them (squeue) or cancel them (scancel) before submitting again");
    return 2;
  }
  Campaign c;
  if (const int rc = prepare_campaign(o, c); rc != 0) return rc;
  const std::string campaign_path = o.out + "/" + kCampaignFile;
  if (launcher::is_file(campaign_path)) {
    Campaign old;
    json raw;
    if (!load_campaign(o.out, old, raw, false)) return 2;
    const std::string diff = differing_keys(raw["settings"], settings_json(c));
    if (!diff.empty()) {
      error(o.out + " holds a campaign with other settings (they differ in: " + diff + "); submit it with its own flags, " +
            "merge it (canopy evaluate --merge " + o.out + "), or give another --out");
      return 2;
    }
  }
  {
    std::ofstream f(campaign_path);
    f << campaign_json(c).dump(2) << "\n";
    if (!f) {
      error("cannot write " + campaign_path);
      return 2;
    }
  }
  std::vector<FlightResult> results;
  std::vector<bool> done;
  std::vector<std::string> why;
  scan_flights(c, results, done, why);
  std::vector<std::size_t> todo;
  for (std::size_t i = 0; i < c.plan.size(); ++i)
    if (!done[i] || !results[i].ok) todo.push_back(i);
  if (todo.empty()) {
    note("all " + std::to_string(c.plan.size()) + " flights of " + o.out + " have results; merging");
    return run_merge(o.out);
  }
  if (!make_dirs(o.out + "/slurm/logs", err)) {
    error(err);
    return 2;
  }
  const std::string self = real_path("/proc/self/exe");
  const std::string flights_sh = o.out + "/slurm/flights.sbatch", merge_sh = o.out + "/slurm/merge.sbatch";
  const std::string header = "#!/bin/sh\n# Written by canopy evaluate --backend slurm for the campaign in " + o.out +
                             " (campaign.json);\n# submitting the same command again flies only the flights without a result.\n";
  if (!write_script(flights_sh, header + "# Array task K flies flight K of the manifest into its folder under flights/.\nexec " +
                                    shell_quote(self) + " --task " + shell_quote(o.out) + " \"$SLURM_ARRAY_TASK_ID\"\n") ||
      !write_script(merge_sh, header + "# Table 1, plots and paired statistics from the flights (canopy evaluate --merge).\nexec " +
                                  shell_quote(self) + " --merge " + shell_quote(o.out) + "\n"))
    return 2;
  std::vector<std::string> common = {"sbatch", "--parsable"};
  if (!o.partition.empty()) common.push_back("--partition=" + o.partition);
  std::vector<std::string> array = common;
  array.insert(array.end(), {"--job-name=canopy-eval-" + tag, "--cpus-per-task=1", "--output=" + o.out + "/slurm/logs/task-%a.out",
                             "--array=" + array_spec(todo) + (o.array_limit > 0 ? "%" + std::to_string(o.array_limit) : ""),
                             flights_sh});
  const process::Captured a = process::capture(array, kClientLimitS);
  const std::string array_id = split(last_line(a.out), ';').empty() ? "" : split(last_line(a.out), ';')[0];
  if (a.status != 0 || array_id.empty() || array_id.find_first_not_of("0123456789") != std::string::npos) {
    error("sbatch refused the array job: " + (a.timed_out ? a.error : last_line(a.out)) + " (script " + flights_sh + ")");
    return 2;
  }
  std::vector<std::string> merge = common;
  merge.insert(merge.end(), {"--job-name=canopy-merge-" + tag, "--dependency=afterok:" + array_id, "--kill-on-invalid-dep=yes",
                             "--output=" + o.out + "/slurm/logs/merge.out"});
  merge.push_back(merge_sh);
  note("submitted " + std::to_string(todo.size()) + " of " + std::to_string(c.plan.size()) + " flights as array job " + array_id +
       " (tasks " + array_spec(todo) + (o.array_limit > 0 ? ", at most " + std::to_string(o.array_limit) + " at a time" : "") +
       "); logs in " + o.out + "/slurm/logs/");
  const process::Captured m = process::capture(merge, kClientLimitS);
  const std::string merge_id = split(last_line(m.out), ';').empty() ? "" : split(last_line(m.out), ';')[0];
  if (m.status != 0 || merge_id.empty() || merge_id.find_first_not_of("0123456789") != std::string::npos) {
    error("sbatch refused the merge job: " + last_line(m.out) + "; the flights still run (job " + array_id +
          "): merge them afterwards with canopy evaluate --merge " + o.out);
    return 2;
  }
  if (!o.wait) {
    note("merge job " + merge_id + " runs after every task succeeds (afterok) and writes " + o.out + "/table.md; watch with squeue -j " +
         array_id + "," + merge_id + ". If a task fails the merge is cancelled: canopy evaluate --merge " + o.out +
         " names the failed flights, and this command again flies only them");
    return 0;
  }
  // Our own poll, not sbatch --wait: that one sleeps 2, 8, 32 s ... between looks, and exits 0
  // for a merge job cancelled because a task failed.
  note("waiting for merge job " + merge_id + " (scontrol show job, every " + std::to_string(kWaitPollMs) + " ms)");
  std::string job_state;
  for (int lost = 0; lost < kWaitLostPolls;) {
    const process::Captured st = process::capture({"scontrol", "-o", "show", "job", merge_id}, kClientLimitS);
    const auto at = st.out.find("JobState=");
    if (st.status != 0 || at == std::string::npos) {
      ++lost;
    } else {
      lost = 0;
      job_state = st.out.substr(at + std::strlen("JobState="), st.out.find(' ', at) - at - std::strlen("JobState="));
      if (job_state == "COMPLETED" && st.out.find("ExitCode=0:0") == std::string::npos) job_state = "COMPLETED with an exit code";
      static const std::set<std::string> kRunning = {"PENDING", "RUNNING", "CONFIGURING", "COMPLETING", "SUSPENDED", "REQUEUED", "RESIZING"};
      if (!kRunning.count(job_state)) break;
    }
    ::usleep(kWaitPollMs * 1000);
  }
  if (job_state.empty() || job_state == "PENDING" || job_state == "RUNNING") {
    error("lost the Slurm controller while waiting for merge job " + merge_id + " (scontrol failed " + std::to_string(kWaitLostPolls) +
          " times in a row); the jobs may still run: canopy evaluate --merge " + o.out + " once they are done");
    return 2;
  }
  if (job_state == "COMPLETED") {
    note("merged: " + o.out + "/table.md (merge log " + o.out + "/slurm/logs/merge.out)");
    std::fputs(process::read_file(o.out + "/table.md").c_str(), stderr);
    return 0;
  }
  error("merge job " + merge_id + " ended " + job_state + " (a task failed, or the merge itself: " + o.out +
        "/slurm/logs/merge.out); merging here to name the flights");
  return std::max(1, run_merge(o.out));
}

}  // namespace canopy::sitl::evaluate::detail

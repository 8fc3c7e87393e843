// canopy-evaluate: flags, the paper's metrics and Table 1 aggregation, and one real short
// evaluation (canopy-sim + canopy-fw) whose table files must agree with its flights.
#include <gtest/gtest.h>
#include <dirent.h>
#include <signal.h>
#include <sys/stat.h>
#include <sys/wait.h>
#include <unistd.h>

#include <nlohmann/json.hpp>

#include <cmath>
#include <cstdlib>
#include <fstream>
#include <iterator>
#include <sstream>
#include <string>

#include "sitl/evaluate/evaluate.hpp"
#include "sitl/evaluate/evaluate_internal.hpp"

namespace canopy::sitl::evaluate {
namespace {

using nlohmann::json;

EvalParse parse(std::vector<const char*> args) {
  args.insert(args.begin(), "canopy-evaluate");
  return parse_eval_options(static_cast<int>(args.size()), args.data());
}

TEST(EvaluateOptions, DefaultsAreThePapersThreeMethodsAndEnvironments) {
  const EvalParse p = parse({"--out", "x"});
  ASSERT_TRUE(p.ok) << p.error;
  ASSERT_EQ(p.options.methods.size(), 3u);
  EXPECT_EQ(p.options.methods[0].name, "mtrl");
  EXPECT_EQ(p.options.methods[1].name, "pilotnet");
  EXPECT_EQ(p.options.methods[2].name, "forward");
  EXPECT_EQ(p.options.envs, (std::vector<std::string>{"forest", "mountain", "plain"}));
  EXPECT_EQ(p.options.seeds, (std::vector<uint64_t>{1, 2}));
  EXPECT_DOUBLE_EQ(p.options.flight_s, 600.0);
}

TEST(EvaluateOptions, ListsDurationsJobsAndModelsParse) {
  const EvalParse p = parse({"--methods", "mtrl,forward", "--envs", "plain", "--seeds", "3,5,8", "--minutes", "0.5",
                             "--jobs", "4", "--out", "d", "--model", "mtrl=m.mtrl"});
  ASSERT_TRUE(p.ok) << p.error;
  ASSERT_EQ(p.options.methods.size(), 2u);
  EXPECT_EQ(p.options.methods[0].model, "m.mtrl");
  EXPECT_EQ(p.options.methods[1].model, "");
  EXPECT_EQ(p.options.seeds, (std::vector<uint64_t>{3, 5, 8}));
  EXPECT_DOUBLE_EQ(p.options.flight_s, 30.0);
  EXPECT_EQ(p.options.jobs, 4);
  EXPECT_LT(p.options.fw_fence_margin_m, 0.0) << "the paper's protocol: no firmware fence";
  EXPECT_EQ(protocol_of(p.options).name, "paper");
  EXPECT_DOUBLE_EQ(protocol_of(p.options).speed_limit_m_s, 1.0) << "the firmware's auto_speed";
  const EvalParse fenced = parse({"--out", "d", "--fw-fence", "10", "--speed-limit", "2", "--envs", "forest@0.5,forest,forest@2"});
  ASSERT_TRUE(fenced.ok) << fenced.error;
  EXPECT_EQ(protocol_of(fenced.options).name, "canopy");
  EXPECT_DOUBLE_EQ(protocol_of(fenced.options).speed_limit_m_s, 2.0);
  EXPECT_EQ(fenced.options.fw_sets, (std::vector<std::string>{"auto_speed=2"})) << "--speed-limit is auto_speed";
  EXPECT_EQ(fenced.options.envs.size(), 3u);
  EXPECT_DOUBLE_EQ(parse({"--out", "d", "--fw-fence", "4.5"}).options.fw_fence_margin_m, 4.5);
  EXPECT_LT(parse({"--out", "d", "--fw-fence", "4.5", "--fw-fence", "off"}).options.fw_fence_margin_m, 0.0);
  EXPECT_EQ(parse({"--out", "d", "--fw-set", "auto_h_min=2", "--fw-set", "auto_speed=0.5"}).options.fw_sets,
            (std::vector<std::string>{"auto_h_min=2", "auto_speed=0.5"}));
}

TEST(EvaluateOptions, BadFlagsAreNamed) {
  struct Case {
    std::vector<const char*> args;
    const char* expect;
  } cases[] = {
      {{"--envs", "forest,jungle", "--out", "d"}, "'jungle': expected forest, hill-forest, understorey, mountain or plain"},
      {{"--seeds", "1,x", "--out", "d"}, "--seeds '1,x'"},
      {{"--seeds", "1,1", "--out", "d"}, "twice"},
      {{"--minutes", "0", "--out", "d"}, "--minutes '0'"},
      {{"--minutes", "1", "--seconds", "5", "--out", "d"}, "once"},
      {{"--jobs", "0", "--out", "d"}, "--jobs '0'"},
      {{"--methods", "mtrl,dqn", "--out", "d"}, "'dqn' is not mtrl, pilotnet or forward"},
      {{"--model", "pilotnet=p.mtrl", "--methods", "mtrl", "--out", "d"}, "'pilotnet' is not in --methods"},
      {{"--model", "mtrl", "--out", "d"}, "expected NAME=FILE"},
      {{"--seeds", "1"}, "--out DIR is required"},
      {{"--out"}, "--out needs a value"},
      {{"--speed", "max", "--out", "d"}, "unknown flag '--speed'"},
      {{"--camera", "64x@20", "--out", "d"}, "--camera '64x@20'"},
      {{"--fw-fence", "-1", "--out", "d"}, "--fw-fence '-1': expected off or a margin in [0, 1000] m"},
      {{"--fw-fence", "on", "--out", "d"}, "--fw-fence 'on'"},
      {{"--fw-set", "auto_h_min", "--out", "d"}, "--fw-set 'auto_h_min': expected NAME=VALUE"},
      {{"--envs", "plain@2", "--out", "d"}, "plain has no trunks to scale"},
      {{"--envs", "forest@5", "--out", "d"}, "density scale '5'"},
      {{"--speed-limit", "9", "--out", "d"}, "--speed-limit '9'"},
      {{"--table", "t1", "--out", "d"}, "--table is for --publish"},
      {{"--table", "../x", "--publish", "p", "--out", "d"}, "--table '../x'"},
      {{"--backend", "slurm", "--publish", "p", "--out", "d"}, "publish after the merge"},
      {{"--merge", "d", "--seeds", "1"}, "takes no other flags"},
  };
  for (const Case& c : cases) {
    const EvalParse p = parse(c.args);
    EXPECT_FALSE(p.ok) << c.expect;
    EXPECT_NE(p.error.find(c.expect), std::string::npos) << "got: " << p.error;
  }
}

// Area, reach and repetition from a track: out 6 m east and back along the same line, in mode
// auto; the take-off rows (poshold) are not the network's path.
TEST(EvaluateMetrics, ExplorationCountsCellsReachAndTheRepeatedPath) {
  const std::string dir = ::testing::TempDir() + "eval_explore_" + std::to_string(::getpid());
  ASSERT_EQ(::mkdir(dir.c_str(), 0755), 0);
  std::ofstream t(dir + "/track.csv");
  std::string header = "t_s,n_m,e_m";
  for (int c = 3; c < 23; ++c) header += ",c" + std::to_string(c);
  t << header << ",mode\n";
  auto row = [&](double s, double n, double e, const char* mode) {
    t << s << "," << n << "," << e;
    for (int c = 3; c < 23; ++c) t << ",0";
    t << "," << mode << "\n";
  };
  row(0.0, 30.0, 30.0, "poshold");   // far away, not in auto: no reach, no cell
  for (int i = 0; i <= 60; ++i) row(1.0 + 0.1 * i, 1.0, 0.1 * i + 0.05, "auto");      // out: 0.05 .. 6.05 m east
  for (int i = 59; i >= 0; --i) row(8.0 + 0.1 * (59 - i), 1.0, 0.1 * i + 0.05, "auto"); // and back
  t.close();
  FlightResult r;
  detail::explore(dir, r);
  EXPECT_DOUBLE_EQ(r.area_m2, 4 * 4.0) << "cells e 0-2, 2-4, 4-6, 6-8 at n 0-2";
  EXPECT_NEAR(r.reach_m, std::hypot(1.0, 6.05), 1e-9);
  EXPECT_NEAR(r.path_m, 12.0, 1e-6);
  // Back from 6.05 m: the cell 6-8 is the same visit; every step landing at 5.95 m or nearer
  // home lands in a cell entered before: 60 steps of 0.1 m.
  EXPECT_NEAR(r.repeated_m, 6.0, 1e-6);
  std::vector<FlightResult> flights(1, r);
  flights[0].method = "m";
  flights[0].env = "plain";
  flights[0].ok = true;
  const auto rows = aggregate(flights, {{"m", ""}}, {"plain"});
  ASSERT_TRUE(rows[0].repetition_pct);
  EXPECT_NEAR(*rows[0].repetition_pct, 50.0, 1e-6);
  EXPECT_DOUBLE_EQ(rows[0].reach_m, r.reach_m);
}

// A published table takes rows of other worlds and methods flown under the same rules, and
// refuses, by name, mixed splits, mixed protocols and another model under a method's name.
TEST(EvaluatePublish, MergesOnlyTablesOfOneSplitProtocolAndModel) {
  EvalOptions o = parse({"--out", "d", "--methods", "mtrl", "--envs", "forest", "--seeds", "500,501"}).options;
  o.methods[0].model = "/some/where/f405_forest_int8.mtrl";
  TableRow row;
  row.method = "mtrl";
  row.env = "forest";
  row.flights = 2;
  row.model_sha256 = std::string(64, 'a');
  const json forest = published_json({row}, o);
  ASSERT_EQ(forest["rows"].size(), 1u);
  EXPECT_EQ(forest["rows"][0]["split"], "validation");
  EXPECT_EQ(forest["rows"][0]["model"], "f405_forest_int8.mtrl") << "no machine paths in a published table";
  EXPECT_EQ(forest["rows"][0]["protocol"]["fw_fence"], false);
  for (const char* k : {"env", "method", "model_sha256", "split", "seeds", "flights", "minutes", "ni", "reliability_pct",
                        "reliability_95_pct", "distance_m", "area_m2", "reach_m", "repetition_pct", "fence_turns", "protocol"})
    EXPECT_TRUE(forest["rows"][0].contains(k)) << k;
  EXPECT_NE(forest["commands"][0].get<std::string>().find("--seeds 500,501 --minutes 10"), std::string::npos) << forest["commands"];
  // Another world, same rules: both rows.
  EvalOptions o2 = o;
  o2.envs = {"plain"};
  row.env = "plain";
  json plain = published_json({row}, o2);
  std::string why;
  ASSERT_TRUE(merge_published(forest, plain, why)) << why;
  EXPECT_EQ(plain["rows"].size(), 2u);
  // The same world again replaces its row.
  json again = published_json({row}, o2);
  ASSERT_TRUE(merge_published(plain, again, why)) << why;
  EXPECT_EQ(again["rows"].size(), 2u);
  // Test seeds into a validation table.
  EvalOptions test = o2;
  test.seeds = {1000, 1001};
  json t = published_json({row}, test);
  EXPECT_FALSE(merge_published(forest, t, why));
  EXPECT_NE(why.find("mixed splits"), std::string::npos) << why;
  // The firmware fence on.
  EvalOptions fenced = o2;
  fenced.fw_fence_margin_m = 10.0;
  json f = published_json({row}, fenced);
  EXPECT_FALSE(merge_published(forest, f, why));
  EXPECT_NE(why.find("mixed protocols"), std::string::npos) << why;
  // Another model file under the name mtrl.
  row.model_sha256 = std::string(64, 'b');
  json m = published_json({row}, o2);
  EXPECT_FALSE(merge_published(forest, m, why));
  EXPECT_NE(why.find("SHA-256 " + std::string(64, 'a')), std::string::npos) << why;
  EXPECT_FALSE(merge_published(json::object(), m, why));
}

TEST(EvaluateMetrics, ReliabilityIsThePapersFormula) {
  // DESIGN §8, the paper's MTRL rows: forest 31 NI in 631.55 m -> 95.09 %.
  EXPECT_NEAR(*reliability_pct(31, 631.55), 95.09, 0.005);
  EXPECT_NEAR(*reliability_pct(27, 982.64), 97.25, 0.005);
  EXPECT_NEAR(*reliability_pct(7, 867.45), 99.19, 0.005);
  EXPECT_DOUBLE_EQ(*reliability_pct(0, 10.0), 100.0);
  EXPECT_FALSE(reliability_pct(0, 0.0).has_value()) << "nothing flown: no reliability";
}

TEST(EvaluateMetrics, BehaviourIsFlyingAboveTheSpeedRule) {
  EXPECT_STREQ(behaviour(600.0, 600.0), "flying");
  EXPECT_STREQ(behaviour(kFlyingMinSpeedMS * 600.0 - 1.0, 600.0), "hovering");
  EXPECT_STREQ(behaviour(0.0, 600.0), "hovering");
  EXPECT_STREQ(behaviour(0.0, 0.0), "hovering");
}

std::string fmt_interval(const Interval& iv) {
  char b[64];
  std::snprintf(b, sizeof b, "%.2f-%.2f %%", iv.lo, iv.hi);
  return b;
}

FlightResult flight_in(const char* env, const char* method, uint64_t seed, bool ok, int ni, double dist, double dur) {
  FlightResult r;
  r.method = method;
  r.env = env;
  r.seed = seed;
  r.ok = ok;
  r.interventions = ni;
  r.distance_m = dist;
  r.duration_s = dur;
  return r;
}

TEST(EvaluateMetrics, TableSumsSeedsPerMethodAndEnvironmentAndSkipsFailedFlights) {
  auto flight = [](const char* method, uint64_t seed, bool ok, int ni, double dist, double dur) {
    return flight_in("forest", method, seed, ok, ni, dist, dur);
  };
  const std::vector<FlightResult> f = {flight("mtrl", 1, true, 3, 400.0, 600.0), flight("mtrl", 2, true, 2, 350.0, 600.0),
                                       flight("mtrl", 3, false, 9, 5.0, 5.0), flight("forward", 1, true, 40, 90.0, 600.0)};
  const auto rows = aggregate(f, {{"mtrl", ""}, {"forward", ""}}, {"forest"});
  ASSERT_EQ(rows.size(), 2u);
  EXPECT_EQ(rows[0].interventions, 5);
  EXPECT_DOUBLE_EQ(rows[0].distance_m, 750.0);
  EXPECT_DOUBLE_EQ(rows[0].duration_s, 1200.0);
  EXPECT_EQ(rows[0].flights, 3);
  EXPECT_EQ(rows[0].failed, 1);
  EXPECT_NEAR(*rows[0].reliability, 100.0 * (1.0 - 5.0 / 750.0), 1e-12);
  EXPECT_EQ(rows[0].behaviour, "flying");
  EXPECT_EQ(rows[1].behaviour, "hovering");   // 0.15 m/s
  EXPECT_FALSE(rows[0].reliability_interval);   // two good flights: too few to show a spread
  EXPECT_FALSE(rows[1].reliability_interval);
  const std::string md = table_markdown(rows, EvalOptions{});
  EXPECT_NE(md.find("| forest | mtrl | 5 | 99.33 % | - | 20.0 min | 750.00 m | 0 m2 | 0.0 m | - | off | flying | 2 (+1 failed) |"), std::string::npos)
      << md;
  EXPECT_NE(md.find("| forest | forward | 40 | 55.56 % | - |"), std::string::npos) << md;
  // Five good flights (the failed one still left out): an interval, in the table.
  std::vector<FlightResult> more = f;
  for (uint64_t s = 4; s <= 6; ++s) more.push_back(flight("mtrl", s, true, 1, 300.0, 600.0));
  const auto rows5 = aggregate(more, {{"mtrl", ""}}, {"forest"});
  ASSERT_TRUE(rows5[0].reliability_interval);
  char rel[32];
  std::snprintf(rel, sizeof rel, "%.2f %%", *rows5[0].reliability);
  const std::string md5 = table_markdown(rows5, EvalOptions{});
  EXPECT_NE(md5.find("| forest | mtrl | 8 | " + std::string(rel) + " | " + fmt_interval(*rows5[0].reliability_interval) + " | "),
            std::string::npos)
      << md5;
}

TEST(EvaluateMetrics, SeedIntervalBracketsTheRowAndStaysWithinItsFlights) {
  // Ten flights, one with a streak: the row's reliability lies inside the interval, which
  // lies within the worst and best single flights (a resample's pooled value is a
  // distance-weighted mean of its flights'), and the same input gives the same interval.
  const std::vector<int> ni = {0, 1, 0, 2, 0, 0, 15, 1, 0, 1};
  const std::vector<double> dist = {400, 350, 420, 380, 300, 410, 280, 390, 450, 360};
  int sum_ni = 0;
  double sum_d = 0.0;
  for (std::size_t i = 0; i < ni.size(); ++i) {
    sum_ni += ni[i];
    sum_d += dist[i];
  }
  const double row = *reliability_pct(sum_ni, sum_d);
  const auto iv = reliability_interval(ni, dist);
  ASSERT_TRUE(iv);
  EXPECT_LT(iv->lo, row);
  EXPECT_GT(iv->hi, row);
  EXPECT_GE(iv->lo, *reliability_pct(15, 280));
  EXPECT_LE(iv->hi, 100.0);
  EXPECT_GT(iv->hi - iv->lo, 1.0) << "one streak of 15 should move a ten-seed row by more than a point";
  const auto again = reliability_interval(ni, dist);
  EXPECT_EQ(again->lo, iv->lo);
  EXPECT_EQ(again->hi, iv->hi);
  // Identical flights: nothing to move.
  const auto same = reliability_interval({2, 2, 2, 2, 2}, {400, 400, 400, 400, 400});
  ASSERT_TRUE(same);
  EXPECT_DOUBLE_EQ(same->lo, *reliability_pct(2, 400));
  EXPECT_DOUBLE_EQ(same->hi, *reliability_pct(2, 400));
  // Fewer than kMinBootstrapFlights flights, or nothing flown in any resample: no interval.
  EXPECT_FALSE(reliability_interval({3}, {100}));
  EXPECT_FALSE(reliability_interval({0, 1, 0, 2}, {400, 350, 420, 380}));
  EXPECT_FALSE(reliability_interval({}, {}));
  EXPECT_FALSE(reliability_interval({0, 0, 0, 0, 0}, {0.0, 0.0, 0.0, 0.0, 0.0}));
}

FlightResult mountain_flight(const char* method, uint64_t seed, int ni, double dist, bool ok = true) {
  return flight_in("mountain", method, seed, ok, ni, dist, 600.0);
}

TEST(EvaluateMetrics, PairedDifferenceIsBySeedAndNamesWhoIsAhead) {
  std::vector<FlightResult> f;
  // a beats b on every seed by 2-4 interventions over similar distances.
  const int a_ni[] = {1, 0, 2, 1, 0, 3};
  const int b_ni[] = {4, 3, 5, 3, 4, 6};
  for (uint64_t s = 0; s < 6; ++s) {
    f.push_back(mountain_flight("a", s + 1, a_ni[s], 400.0 + 10.0 * static_cast<double>(s)));
    f.push_back(mountain_flight("b", s + 1, b_ni[s], 420.0));
  }
  // A seed only one of them flew (the other failed) is left out of the pairing.
  f.push_back(mountain_flight("a", 7, 30, 100.0));
  f.push_back(mountain_flight("b", 7, 0, 0.0, false));
  const auto p = paired_difference(f, "a", "b", "mountain");
  ASSERT_TRUE(p);
  EXPECT_EQ(p->seeds, 6);
  double da = 0, db = 0;
  for (uint64_t s = 0; s < 6; ++s) {
    da += 400.0 + 10.0 * static_cast<double>(s);
    db += 420.0;
  }
  EXPECT_NEAR(p->difference, *reliability_pct(7, da) - *reliability_pct(25, db), 1e-9);
  EXPECT_GT(p->interval.lo, 0.0);
  EXPECT_LE(p->interval.lo, p->difference);
  EXPECT_GE(p->interval.hi, p->difference);
  EXPECT_DOUBLE_EQ(p->first_ahead, 1.0);
  // The other way round: the same interval, negated, and never ahead.
  const auto q = paired_difference(f, "b", "a", "mountain");
  ASSERT_TRUE(q);
  EXPECT_NEAR(q->interval.hi, -p->interval.lo, 1e-9);
  EXPECT_DOUBLE_EQ(q->first_ahead, 0.0);
  // Against itself: no difference.
  const auto z = paired_difference(f, "a", "a", "mountain");
  ASSERT_TRUE(z);
  EXPECT_DOUBLE_EQ(z->interval.lo, 0.0);
  EXPECT_DOUBLE_EQ(z->interval.hi, 0.0);
  // Another environment or an unknown method: nothing to pair.
  EXPECT_FALSE(paired_difference(f, "a", "b", "forest"));
  EXPECT_FALSE(paired_difference(f, "a", "c", "mountain"));
  // The table's section: the first method against the other.
  EvalOptions o;
  o.methods = {{"a", ""}, {"b", ""}};
  o.envs = {"mountain", "plain"};
  const std::string md = paired_markdown(f, o);
  EXPECT_NE(md.find("| mountain | a - b | "), std::string::npos) << md;
  EXPECT_NE(md.find("| 100 % of resamples | 6 |"), std::string::npos) << md;
  EXPECT_NE(md.find("| plain | a - b | - | - | - |"), std::string::npos) << md;
  o.methods = {{"a", ""}};
  EXPECT_EQ(paired_markdown(f, o), "");
}

// ---- one real evaluation ---------------------------------------------------------------------
std::string slurp(const std::string& p) {
  std::ifstream f(p);
  std::stringstream ss;
  ss << f.rdbuf();
  return ss.str();
}

bool exists(const std::string& p) {
  struct stat st{};
  return ::stat(p.c_str(), &st) == 0;
}

int run(const std::string& cmd) {
  const int st = std::system(cmd.c_str());
  return WIFEXITED(st) ? WEXITSTATUS(st) : -1;
}

TEST(EvaluateRun, BadFlagExitsTwoWithTheFlagNamed) {
  const std::string log = ::testing::TempDir() + "eval_bad.log";
  EXPECT_EQ(run(std::string(CANOPY_EVALUATE_BIN) + " --envs jungle --out x 2> " + log), 2);
  EXPECT_NE(slurp(log).find("'jungle': expected forest, hill-forest, understorey, mountain or plain"), std::string::npos) << slurp(log);
}

// Sanitized (Debug + ASan) builds of canopy-sim and canopy-fw run many times slower: a shorter
// autonomous phase keeps the test within its budget; the checks are the same.
#if defined(__SANITIZE_ADDRESS__)
constexpr int kFlightSeconds = 6;
#else
constexpr int kFlightSeconds = 25;
#endif

TEST(EvaluateRun, ShortForwardFlightInThePlainWritesAConsistentTable) {
  const std::string bin = CANOPY_EVALUATE_BIN;
  const std::string dir = std::string(CANOPY_EVALUATE_BIN).substr(0, bin.rfind('/'));
  const char* fw_env = std::getenv("CANOPY_FW");
  const std::string fw = fw_env != nullptr ? fw_env : dir + "/../boards/sitl/canopy-fw";
  if (!exists(fw)) GTEST_SKIP() << "canopy-fw is not built (boards/sitl)";
  const std::string help = ::testing::TempDir() + "eval_fw_help.txt";
  run(fw + " --help > " + help + " 2>&1");
  if (slurp(help).find("--network-log") == std::string::npos)
    GTEST_SKIP() << "this canopy-fw has no --camera/--model/--network-log (autonomy in SITL)";
  const std::string shipped = std::string(CANOPY_SOURCE_DIR) + "/nn/models/f405_forward_int8.mtrl";
  if (!exists(shipped)) GTEST_SKIP() << "nn/models/f405_forward_int8.mtrl is missing";
  const std::string out = ::testing::TempDir() + "eval_run_" + std::to_string(::getpid());
  const std::string model = out + "_model.mtrl";   // a copy: overwritten below to test --reuse
  ASSERT_EQ(run("cp " + shipped + " " + model), 0);
  const std::string log = out + ".log";
  const bool plots = run("/usr/bin/python3 -c 'import matplotlib' 2>/dev/null") == 0;
  const std::string pub = out + "_published";
  const int rc = run(bin + " --methods forward --model forward=" + model + " --envs plain --seeds 1 --seconds " + std::to_string(kFlightSeconds) + " --out " +
                     out + (plots ? "" : " --no-plots") + " --publish " + pub + " 2> " + log);
  ASSERT_EQ(rc, 0) << slurp(log);
  const std::string err = slurp(log);
  EXPECT_NE(err.find("[1/1] flights/forward-plain-s1"), std::string::npos) << "progress on stderr: " << err;
  const json t = json::parse(slurp(out + "/table.json"), nullptr, false);
  ASSERT_FALSE(t.is_discarded()) << "table.json is not JSON";
  ASSERT_EQ(t["table"].size(), 1u);
  const json& row = t["table"][0];
  EXPECT_EQ(row["method"], "forward");
  EXPECT_EQ(row["env"], "plain");
  // The row is the flight's numbers; reliability follows from NI and distance.
  ASSERT_EQ(t["flights"].size(), 1u);
  const json& f = t["flights"][0];
  ASSERT_TRUE(f["ok"].get<bool>()) << f["error"];
  const json sim = json::parse(slurp(out + "/" + f["dir"].get<std::string>() + "/sim.json"), nullptr, false);
  ASSERT_FALSE(sim.is_discarded());
  EXPECT_EQ(row["ni"].get<int>(), sim["interventions"]["count"].get<int>());
  EXPECT_DOUBLE_EQ(row["distance_m"].get<double>(), sim["autonomous_distance_m"].get<double>());
  EXPECT_LT(sim["autonomous_distance_m"].get<double>(), sim["distance_flown_m"].get<double>())
      << "the take-off climb is not the network's";
  EXPECT_NEAR(row["duration_s"].get<double>(), kFlightSeconds, 0.2) << "the autonomous phase lasts --seconds";
  const double dist = row["distance_m"].get<double>();
  EXPECT_GT(dist, 0.2 * kFlightSeconds) << "the fly-forward model moves the vehicle";
  ASSERT_FALSE(row["reliability_pct"].is_null());
  EXPECT_NEAR(row["reliability_pct"].get<double>(), 100.0 * (1.0 - row["ni"].get<double>() / dist), 1e-9);
  EXPECT_EQ(row["behaviour"], dist / row["duration_s"].get<double>() >= kFlyingMinSpeedMS ? "flying" : "hovering");
  EXPECT_GT(f["network_outputs"].get<int>(), 4 * kFlightSeconds) << "the firmware logged its network outputs";
  // Exploration: the forward flight leaves the spawn.
  EXPECT_GT(f["reach_m"].get<double>(), 0.15 * kFlightSeconds);
  EXPECT_GE(f["area_m2"].get<double>(), 4.0 * 2);
  const std::string md = slurp(out + "/table.md");
  EXPECT_NE(md.find("| forward | plain | 1 | " + std::to_string(row["ni"].get<int>()) + " |"), std::string::npos)
      << "per-flight rows: " << md;
  EXPECT_NE(md.find("| plain | forward | " + std::to_string(row["ni"].get<int>()) + " |"), std::string::npos) << md;
  EXPECT_TRUE(exists(out + "/maps/plain-s1.json"));
  EXPECT_TRUE(exists(out + "/flights/forward-plain-s1/track.csv"));
  // The published table: the row, the model's SHA-256 (as sha256sum has it), the command on top.
  const json p = json::parse(slurp(pub + "/table1.json"), nullptr, false);
  ASSERT_FALSE(p.is_discarded()) << slurp(log);
  ASSERT_EQ(p["rows"].size(), 1u);
  EXPECT_EQ(p["rows"][0]["ni"], row["ni"]);
  EXPECT_EQ(p["rows"][0]["distance_m"], row["distance_m"]);
  ASSERT_EQ(run("sha256sum " + model + " | cut -c1-64 > " + out + "_sha"), 0);
  EXPECT_EQ(p["rows"][0]["model_sha256"].get<std::string>() + "\n", slurp(out + "_sha"));
  EXPECT_EQ(slurp(pub + "/table1.md").rfind("# table1", 0), 0u);
  EXPECT_NE(slurp(pub + "/table1.md").find("    canopy evaluate --methods forward --envs plain --seeds 1 --seconds"), std::string::npos)
      << slurp(pub + "/table1.md");
  // --reuse keeps the finished flight: same table, no new flight.
  ASSERT_EQ(run(bin + " --methods forward --model forward=" + model + " --envs plain --seeds 1 --seconds " + std::to_string(kFlightSeconds) + " --no-plots --reuse --out " +
                out + " 2> " + log),
            0)
      << slurp(log);
  EXPECT_NE(slurp(log).find("[1/1] flights/forward-plain-s1: reused"), std::string::npos) << slurp(log);
  const json t2 = json::parse(slurp(out + "/table.json"), nullptr, false);
  ASSERT_FALSE(t2.is_discarded());
  EXPECT_EQ(t2["table"][0]["ni"], row["ni"]);
  EXPECT_EQ(t2["table"][0]["distance_m"], row["distance_m"]);
  // Another file at the same path is another model: --reuse flies the flight again.
  const std::string other = std::string(CANOPY_SOURCE_DIR) + "/nn/models/f405_synthetic_int8.mtrl";
  if (exists(other)) {
    ASSERT_EQ(run("cp " + other + " " + model), 0);
    EXPECT_EQ(run(bin + " --methods forward --model forward=" + model + " --envs plain --seeds 1 --seconds " + std::to_string(kFlightSeconds) + " --no-plots --reuse --out " +
                  out + " --publish " + pub + " 2> " + log),
              2)
        << "the published table names the old model: " << slurp(log);
    EXPECT_NE(slurp(log).find("refused to add to " + pub + "/table1.json"), std::string::npos) << slurp(log);
    EXPECT_EQ(slurp(log).find("reused"), std::string::npos) << "a changed model file was reused: " << slurp(log);
    const json t3 = json::parse(slurp(out + "/table.json"), nullptr, false);
    ASSERT_FALSE(t3.is_discarded());
    EXPECT_NE(t3["flights"][0]["model_sha256"], f["model_sha256"]) << "flight.json records the model's fingerprint";
  }
  if (plots) {
    EXPECT_TRUE(exists(out + "/routes_plain.png")) << slurp(out + "/plots.log");
    EXPECT_TRUE(exists(out + "/predictions_forward.png")) << slurp(out + "/plots.log");
  }
}

// The firmware's own geofence on a model that only flies straight: the plain's fence is 100 m
// (half size), so --fw-fence 97 gives the firmware a 3 m circle (its band: the outer 1.5 m).
// The forward model would leave it within seconds; the firmware turns it back (fence_turns)
// and it stays near the circle. A margin that leaves no circle is refused.
TEST(EvaluateRun, FirmwareFenceTurnsTheForwardFlightBack) {
  const std::string bin = CANOPY_EVALUATE_BIN;
  const std::string dir = bin.substr(0, bin.rfind('/'));
  const std::string fw = dir + "/../boards/sitl/canopy-fw";
  if (!exists(fw)) GTEST_SKIP() << "canopy-fw is not built (boards/sitl)";
  const std::string model = std::string(CANOPY_SOURCE_DIR) + "/nn/models/f405_forward_int8.mtrl";
  if (!exists(model)) GTEST_SKIP() << "nn/models/f405_forward_int8.mtrl is missing";
  const std::string out = ::testing::TempDir() + "eval_fence_" + std::to_string(::getpid());
  const std::string log = out + ".log";
  ASSERT_EQ(run(bin + " --methods forward --envs plain --seeds 1 --seconds " + std::to_string(kFlightSeconds) +
                " --no-plots --fw-fence 97 --fw-set auto_wp_max=2.5 --out " + out + " 2> " + log),
            0)
      << slurp(log);
  const json t = json::parse(slurp(out + "/table.json"), nullptr, false);
  ASSERT_FALSE(t.is_discarded());
  const json& f = t["flights"][0];
  ASSERT_TRUE(f["ok"].get<bool>()) << f["error"];
  EXPECT_DOUBLE_EQ(t["fw_fence_m"]["plain"].get<double>(), 3.0) << "the plots draw this circle";
  EXPECT_GE(f["fence_turns"].get<int>(), 1) << "the firmware turned back at its fence";
  EXPECT_LT(f["reach_m"].get<double>(), 3.0 + 1.5) << "the vehicle stayed near the 3 m circle";
  const std::string fw_log = slurp(out + "/" + f["dir"].get<std::string>() + "/fw.log");
  EXPECT_NE(fw_log.find("--set auto_fence=3"), std::string::npos) << fw_log;
  EXPECT_NE(fw_log.find("--set auto_wp_max=2.5"), std::string::npos) << "--fw-set reaches canopy-fw: " << fw_log;
  EXPECT_EQ(run(bin + " --methods forward --envs plain,forest --seeds 1 --seconds 1 --no-plots --fw-fence 49 --out " +
                out + "_small 2> " + log),
            2);
  EXPECT_NE(slurp(log).find("the forest fence is 50 m (half size), which leaves 1 m"), std::string::npos) << slurp(log);
}

}  // namespace
// A firmware parameter canopy-fw refuses stops the evaluation at the first flight (exit 2,
// canopy-fw's message), instead of failing every flight after the simulator's wait.
// An array task flies the model its campaign names: a file changed since (another SHA-256)
// is refused by name before anything flies.
TEST(EvaluateRun, ATaskRefusesAModelWhoseShaDiffersFromTheCampaigns) {
  const std::string bin = CANOPY_EVALUATE_BIN;
  const std::string dir = bin.substr(0, bin.rfind('/'));
  if (!exists(dir + "/../boards/sitl/canopy-fw")) GTEST_SKIP() << "canopy-fw is not built (boards/sitl)";
  const std::string out = ::testing::TempDir() + "eval_task_" + std::to_string(::getpid());
  ASSERT_EQ(::mkdir(out.c_str(), 0755), 0);
  const std::string model = out + "/m.mtrl";
  { std::ofstream(model) << "the model the campaign was written for"; }
  EvalOptions o;
  o.methods = {{"forward", model}};
  o.envs = {"plain"};
  o.seeds = {500};
  o.flight_s = 1;
  o.out = out;
  const json settings = {{"methods", json::array({{{"name", "forward"}, {"model", model}, {"model_sha256", detail::file_sha256(model)}}})},
                         {"envs", o.envs}, {"seeds", o.seeds}, {"flight_s", o.flight_s}, {"takeoff_m", o.takeoff_m},
                         {"camera", o.camera}, {"plots", false}, {"fw_fence_margin_m", o.fw_fence_margin_m},
                         {"fw_sets", json::array()}, {"fw_fence_m", {{"plain", 0.0}}}};
  const json flight = {{"index", 0}, {"method", "forward"}, {"env", "plain"}, {"seed", 500}, {"dir", "flights/forward-plain-s500"},
                       {"model", model}, {"model_sha256", detail::file_sha256(model)}};
  std::ofstream(out + "/campaign.json") << json{{"format", "canopy-evaluate campaign 2"}, {"settings", settings},
                                                {"mission", detail::mission_text(o)}, {"flights", json::array({flight})},
                                                {"submitted_unix", 0}}.dump(2);
  { std::ofstream(model) << "retrained and copied over it"; }
  const std::string log = out + ".log";
  EXPECT_EQ(run(bin + " --task " + out + " 0 2> " + log), 2) << slurp(log);
  EXPECT_NE(slurp(log).find("model " + model + " has SHA-256 " + detail::file_sha256(model) + ", the campaign names " +
                            flight["model_sha256"].get<std::string>()),
            std::string::npos)
      << slurp(log);
  EXPECT_FALSE(exists(out + "/flights/forward-plain-s500/sim.json")) << "nothing flew";
}

TEST(EvaluateRun, AParameterTheFirmwareRefusesStopsTheEvaluation) {
  const std::string bin = CANOPY_EVALUATE_BIN;
  const std::string dir = bin.substr(0, bin.rfind('/'));
  if (!exists(dir + "/../boards/sitl/canopy-fw")) GTEST_SKIP() << "canopy-fw is not built (boards/sitl)";
  const std::string model = std::string(CANOPY_SOURCE_DIR) + "/nn/models/f405_forward_int8.mtrl";
  if (!exists(model)) GTEST_SKIP() << "nn/models/f405_forward_int8.mtrl is missing";
  const std::string out = ::testing::TempDir() + "eval_refused_" + std::to_string(::getpid());
  const std::string log = out + ".log";
  for (const char* bad : {"no_such_param=1", "auto_speed=9"}) {
    EXPECT_EQ(run(bin + " --methods forward --envs plain --seeds 1,2,3 --seconds 5 --no-plots --fw-set " + bad +
                  " --out " + out + " 2> " + log),
              2)
        << slurp(log);
    const std::string text = slurp(log);
    EXPECT_NE(text.find("canopy-fw refused its flags in flights/forward-plain-s1"), std::string::npos) << text;
    EXPECT_NE(text.find(std::string("--set ") + bad), std::string::npos) << "names the parameter: " << text;
    EXPECT_FALSE(exists(out + "/flights/forward-plain-s2/fw.log")) << "flew on after the refusal";
    EXPECT_FALSE(exists(out + "/table.json"));
  }
}

}  // namespace canopy::sitl::evaluate

namespace canopy::sitl::evaluate {
namespace {

// ---- shared memory after a killed simulator ---------------------------------------------------
// canopy-sim removes its camera slot at its end; one killed with SIGKILL cannot, so the harness
// removes the flight's bus and slot after the flight's processes (issue 25, process hygiene).
TEST(EvaluateShm, TheFlightsBusAndCameraSlotAreRemoved) {
  const std::string name = "canopy-eval-test-" + std::to_string(::getpid());
  for (const std::string& f : {"/dev/shm/canopy-cam-" + name, "/dev/shm/canopy-bus-" + name}) {
    std::ofstream(f) << "x";
    ASSERT_TRUE(exists(f)) << f;
  }
  detail::remove_flight_shm(name);
  EXPECT_FALSE(exists("/dev/shm/canopy-cam-" + name));
  EXPECT_FALSE(exists("/dev/shm/canopy-bus-" + name));
}

// The pid of this evaluation's canopy-sim for flight 0 (its --camera-name is the flight's
// bus name, canopy-eval-EVALPID-0), or -1.
pid_t find_flight_sim(pid_t eval_pid) {
  const std::string want = "canopy-eval-" + std::to_string(eval_pid) + "-0";
  DIR* proc = ::opendir("/proc");
  if (proc == nullptr) return -1;
  pid_t found = -1;
  while (const dirent* e = ::readdir(proc)) {
    const pid_t pid = static_cast<pid_t>(std::atoi(e->d_name));
    if (pid <= 0) continue;
    std::ifstream f(std::string("/proc/") + e->d_name + "/cmdline", std::ios::binary);
    const std::string cmd((std::istreambuf_iterator<char>(f)), std::istreambuf_iterator<char>());
    if (cmd.find("canopy-sim") != std::string::npos &&
        cmd.find(std::string("--camera-name") + '\0' + want) != std::string::npos) {
      found = pid;
      break;
    }
  }
  ::closedir(proc);
  return found;
}

TEST(EvaluateShm, ACanopySimKilledMidFlightLeavesNoCameraSlot) {
  const std::string bin = CANOPY_EVALUATE_BIN;
  const std::string dir = bin.substr(0, bin.rfind('/'));
  if (!exists(dir + "/../boards/sitl/canopy-fw")) GTEST_SKIP() << "canopy-fw is not built (boards/sitl)";
  const std::string model = std::string(CANOPY_SOURCE_DIR) + "/nn/models/f405_forward_int8.mtrl";
  if (!exists(model)) GTEST_SKIP() << "nn/models/f405_forward_int8.mtrl is missing";
  const std::string out = ::testing::TempDir() + "eval_kill_" + std::to_string(::getpid());
  const std::string log = out + ".log";
  const pid_t eval = ::fork();
  ASSERT_GE(eval, 0);
  if (eval == 0) {
    const std::string cmd = bin + " --methods forward --model forward=" + model +
                            " --envs plain --seeds 1 --seconds 600 --no-plots --out " + out + " 2> " + log;
    ::execl("/bin/sh", "sh", "-c", ("exec " + cmd).c_str(), static_cast<char*>(nullptr));
    ::_exit(127);
  }
  const std::string slot = "/dev/shm/canopy-cam-canopy-eval-" + std::to_string(eval) + "-0";
  pid_t sim = -1;
  for (int i = 0; i < 600 && sim < 0; ++i) {   // up to 60 s for the flight to start its camera
    ::usleep(100'000);
    if (exists(slot)) sim = find_flight_sim(eval);
  }
  if (sim < 0) {
    ::kill(eval, SIGTERM);
    ::waitpid(eval, nullptr, 0);
    FAIL() << "the flight's canopy-sim and camera slot " << slot << " never appeared: " << slurp(log);
  }
  ASSERT_EQ(::kill(sim, SIGKILL), 0);
  int st = 0;
  ASSERT_EQ(::waitpid(eval, &st, 0), eval);
  EXPECT_TRUE(WIFEXITED(st) && WEXITSTATUS(st) == 1) << "a flight that died: exit 1; " << slurp(log);
  EXPECT_NE(slurp(log).find("FAILED"), std::string::npos) << slurp(log);
  EXPECT_FALSE(exists(slot)) << "the killed simulator's camera slot was left";
  EXPECT_FALSE(exists("/dev/shm/canopy-bus-canopy-eval-" + std::to_string(eval) + "-0"));
}

}  // namespace
}  // namespace canopy::sitl::evaluate

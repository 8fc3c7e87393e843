// sitl/evaluate: the paper's metrics (DESIGN §8), the seed bootstrap and the paired
// differences, and Table 1's rows (see evaluate.hpp).
#include <algorithm>
#include <cmath>
#include <map>
#include <random>

#include "sitl/evaluate/evaluate.hpp"

namespace canopy::sitl::evaluate {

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
      std::vector<double> dist, reach;
      double path = 0.0, repeated = 0.0;
      for (const FlightResult& f : flights) {
        if (f.method != m.name || f.env != e) continue;
        if (row.model_sha256.empty()) row.model_sha256 = f.model_sha256;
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
        reach.push_back(f.reach_m);
        row.fence_turns += f.fence_turns;
        row.area_m2 += f.area_m2;
        path += f.path_m;
        repeated += f.repeated_m;
      }
      if (!reach.empty()) {
        row.area_m2 /= static_cast<double>(reach.size());
        std::sort(reach.begin(), reach.end());
        const std::size_t h = reach.size() / 2;
        row.reach_m = reach.size() % 2 == 1 ? reach[h] : 0.5 * (reach[h - 1] + reach[h]);
      }
      if (path > 0.0) row.repetition_pct = 100.0 * repeated / path;
      row.reliability = reliability_pct(row.interventions, row.distance_m);
      row.reliability_interval = reliability_interval(ni, dist);
      row.behaviour = behaviour(row.distance_m, row.duration_s);
      rows.push_back(row);
    }
  }
  return rows;
}

}  // namespace canopy::sitl::evaluate

// Expert pilot and dataset collector (see collect.hpp).
#include "sitl/collect/collect.hpp"

#include "sitl/splits/splits.hpp"

#include <algorithm>
#include <chrono>
#include <cmath>
#include <cstdio>
#include <cstdlib>
#include <ctime>
#include <filesystem>
#include <memory>

namespace canopy::sitl::collect {

namespace {

constexpr double kPi = 3.14159265358979323846;
constexpr double kDegToRad = kPi / 180.0;
constexpr double kGravity = 9.80665;              // m/s^2
constexpr double kPlanPeriodS = 0.1;              // the pilot re-plans at 10 Hz
constexpr double kMaxStepS = 0.01;                // kinematic integration step
constexpr double kVelocityTauS = 0.7;             // velocity tracking time constant
constexpr double kMaxJerk = 3.0;                  // m/s^3, keeps attitude changes smooth
constexpr double kMaxYawAccel = 1.5;              // rad/s^2
constexpr double kYawGain = 1.5;                  // 1/s, heading error -> yaw rate
constexpr double kClimbGain = 0.8;                // 1/s, altitude error -> climb rate
constexpr double kSafetyMarginM = 0.10;           // a move closer than this is refused
constexpr double kMinGroundM = 0.4;               // ... and so is one closer to the ground
constexpr double kFenceMarginM = 2.0;             // the pilot stays this far inside the fence
constexpr double kFenceTurnM = 10.0;              // within this of the fence it heads inwards
constexpr double kCanopyGapM = 1.5;               // stays this far under the canopy base
constexpr double kAdviceBandInsetM = 0.4;         // advise(): climbs back this far inside the band
constexpr int kMaxSide = 4096;

double wrap_pi(double a) {
  while (a > kPi) a -= 2 * kPi;
  while (a < -kPi) a += 2 * kPi;
  return a;
}

// splitmix64 step -> uniform [0, 1).
double next_uniform(uint64_t& s) {
  uint64_t z = (s += 0x9E3779B97F4A7C15ull);
  z = (z ^ (z >> 30)) * 0xBF58476D1CE4E5B9ull;
  z = (z ^ (z >> 27)) * 0x94D049BB133111EBull;
  z ^= z >> 31;
  return static_cast<double>(z >> 11) * 0x1.0p-53;
}

Eigen::Vector3d clamp_norm(const Eigen::Vector3d& v, double max) {
  const double n = v.norm();
  return n > max ? Eigen::Vector3d(v * (max / n)) : v;
}

}  // namespace

std::optional<std::string> validate(const PilotConfig& c) {
  auto bad = [](const char* what, double v) {
    char buf[120];
    std::snprintf(buf, sizeof buf, "pilot %s = %g is out of range", what, v);
    return std::optional<std::string>(buf);
  };
  if (!(c.speed_m_s > 0 && c.speed_m_s <= 5)) return bad("speed_m_s", c.speed_m_s);
  if (!(c.agl_min_m >= 0.5 && c.agl_min_m < c.agl_max_m)) return bad("agl_min_m", c.agl_min_m);
  if (!(c.agl_max_m <= 50)) return bad("agl_max_m", c.agl_max_m);
  if (!(c.max_yaw_rate_deg_s > 0 && c.max_yaw_rate_deg_s <= 180)) return bad("max_yaw_rate_deg_s", c.max_yaw_rate_deg_s);
  if (!(c.max_accel_m_s2 > 0 && c.max_accel_m_s2 <= 10)) return bad("max_accel_m_s2", c.max_accel_m_s2);
  if (!(c.max_climb_m_s > 0 && c.max_climb_m_s <= 5)) return bad("max_climb_m_s", c.max_climb_m_s);
  if (!(c.look_ahead_m >= 1 && c.look_ahead_m <= 30)) return bad("look_ahead_m", c.look_ahead_m);
  if (!(c.margin_m >= 0 && c.margin_m <= 3)) return bad("margin_m", c.margin_m);
  if (!(c.vehicle_radius_m > 0 && c.vehicle_radius_m <= 2)) return bad("vehicle_radius_m", c.vehicle_radius_m);
  return std::nullopt;
}

Eigen::Quaterniond attitude_from_acceleration(const Eigen::Vector3d& a, double yaw) {
  Eigen::Vector3d thrust_dir = Eigen::Vector3d(0, 0, kGravity) - a;   // body +Z (down) points along g - a
  if (thrust_dir.norm() < 1e-6) thrust_dir = Eigen::Vector3d(0, 0, 1);
  const Eigen::Vector3d z_b = thrust_dir.normalized();
  const Eigen::Vector3d heading(std::cos(yaw), std::sin(yaw), 0.0);
  const Eigen::Vector3d y_b = z_b.cross(heading).normalized();
  const Eigen::Vector3d x_b = y_b.cross(z_b);
  Eigen::Matrix3d r;
  r.col(0) = x_b;
  r.col(1) = y_b;
  r.col(2) = z_b;
  return Eigen::Quaterniond(r).normalized();
}

// ---------------------------------------------------------------------------------------------
// Expert pilot

ExpertPilot::ExpertPilot(const env::Environment& world, const PilotConfig& config, uint64_t seed)
    : world_(world), cfg_(config), rng_(seed * 0x2545F4914F6CDD1Dull + 99) {
  agl_max_ = cfg_.agl_max_m;
  if (std::isfinite(world.canopy_base_agl_m()) && world.canopy_base_agl_m() < 1e29) {
    agl_max_ = std::min(agl_max_, world.canopy_base_agl_m() - kCanopyGapM);
  }
  agl_max_ = std::max(agl_max_, cfg_.agl_min_m + 0.1);
  pose_.p = world.spawn_ned() - Eigen::Vector3d(0, 0, cfg_.agl_min_m);
  pose_.yaw = wrap_pi(2 * kPi * next_uniform(rng_));
  pose_.q = attitude_from_acceleration(pose_.a, pose_.yaw);
  yaw_target_ = pose_.yaw;
  wander_yaw_ = pose_.yaw;
  agl_target_ = cfg_.agl_min_m + (agl_max_ - cfg_.agl_min_m) * next_uniform(rng_);
}

double ExpertPilot::clearance_m() const {
  return world_.clearance(pose_.p, 10.0) - cfg_.vehicle_radius_m;
}

void ExpertPilot::plan() {
  const Pose& s = pose_;
  const double t = s.t_s;
  if (t >= next_wander_s_) {
    // A new exploratory goal heading, up to ~100 deg either side, every 3-8 s.
    wander_yaw_ = wrap_pi(s.yaw + (next_uniform(rng_) - 0.5) * 3.4);
    next_wander_s_ = t + 3.0 + 5.0 * next_uniform(rng_);
  }
  const double fence = world_.fence_half_size_m();
  if (std::fabs(s.p.x()) > fence - kFenceTurnM || std::fabs(s.p.y()) > fence - kFenceTurnM) {
    wander_yaw_ = std::atan2(-s.p.y(), -s.p.x());   // back towards the middle
  }
  if (t >= next_agl_s_) {
    agl_target_ = cfg_.agl_min_m + (agl_max_ - cfg_.agl_min_m) * next_uniform(rng_);
    next_agl_s_ = t + 4.0 + 6.0 * next_uniform(rng_);
  }
  const Choice c = choose(s.p, s.yaw, wander_yaw_);
  yaw_target_ = c.yaw_target;
  speed_target_ = c.speed_m_s;
}

ExpertPilot::Choice ExpertPilot::choose(const Eigen::Vector3d& p, double yaw, double wander_yaw) const {
  const double fence = world_.fence_half_size_m();
  // Free distance along a horizontal heading at the current altitude.
  auto free_along = [&](double psi) {
    const Eigen::Vector3d dir(std::cos(psi), std::sin(psi), 0.0);
    constexpr double kStep = 0.5;
    for (double d = kStep; d <= cfg_.look_ahead_m + 1e-9; d += kStep) {
      const Eigen::Vector3d q = p + d * dir;
      const bool inside = std::fabs(q.x()) <= fence - kFenceMarginM && std::fabs(q.y()) <= fence - kFenceMarginM;
      const double agl = -q.z() - world_.ground_height(q.x(), q.y());
      if (!inside || agl < kMinGroundM + 0.2 ||
          world_.clearance(q, cfg_.vehicle_radius_m + cfg_.margin_m + 0.5) - cfg_.vehicle_radius_m < cfg_.margin_m) {
        return d - kStep;
      }
    }
    return cfg_.look_ahead_m;
  };
  constexpr int kCandidates = 9;                   // each side, 10 deg apart
  double best_score = -1e9, best_yaw = yaw, best_free = 0;
  for (int k = -kCandidates; k <= kCandidates; ++k) {
    const double psi = wrap_pi(yaw + k * 10.0 * kDegToRad);
    const double free = free_along(psi);
    const double score = free / cfg_.look_ahead_m + 0.35 * std::cos(wrap_pi(psi - wander_yaw)) -
                         0.12 * std::abs(k) / kCandidates;
    if (score > best_score) {
      best_score = score;
      best_yaw = psi;
      best_free = free;
    }
  }
  const double free_ahead = free_along(yaw);
  const double turn = std::fabs(wrap_pi(best_yaw - yaw));
  double v = cfg_.speed_m_s * std::clamp((std::min(free_ahead, best_free) - 1.0) / 2.5, 0.0, 1.0);
  v *= std::clamp(1.0 - turn / (0.5 * kPi), 0.25, 1.0);
  if (free_ahead < 1.2) v = 0.0;   // turn on the spot
  return Choice{best_yaw, v};
}

ExpertPilot::Advice ExpertPilot::advise(const Eigen::Vector3d& p, double yaw, double dt) const {
  // The exploration goal: straight on, or back towards the middle near the fence (as plan()).
  const double fence = world_.fence_half_size_m();
  double wander = yaw;
  if (std::fabs(p.x()) > fence - kFenceTurnM || std::fabs(p.y()) > fence - kFenceTurnM) {
    wander = std::atan2(-p.y(), -p.x());
  }
  const Choice c = choose(p, yaw, wander);
  // Height: back inside the band (with kAdviceBandInsetM to spare) when outside it, else kept.
  const double ground = world_.ground_height(p.x(), p.y());
  const double agl = -p.z() - ground;
  double lo = cfg_.agl_min_m + kAdviceBandInsetM, hi = agl_max_ - kAdviceBandInsetM;
  if (lo > hi) lo = hi = 0.5 * (cfg_.agl_min_m + agl_max_);
  const double depth_target = -(ground + std::clamp(agl, lo, hi));
  const double climb = std::clamp(kClimbGain * (depth_target - p.z()), -cfg_.max_climb_m_s, cfg_.max_climb_m_s);
  const double max_rate = cfg_.max_yaw_rate_deg_s * kDegToRad;
  // Stopped: turn clockwise at the full rate, whichever side the planner found freer (see
  // collect.hpp); moving: towards the planner's heading.
  const double rate = c.speed_m_s <= 0.0 ? max_rate : std::clamp(kYawGain * wrap_pi(c.yaw_target - yaw), -max_rate, max_rate);
  Advice a;
  a.yaw_next = wrap_pi(yaw + rate * dt);
  a.speed_m_s = c.speed_m_s;
  a.step_ned = Eigen::Vector3d(c.speed_m_s * std::cos(a.yaw_next), c.speed_m_s * std::sin(a.yaw_next), climb) * dt;
  a.q_next = attitude_from_acceleration(Eigen::Vector3d::Zero(), a.yaw_next);
  return a;
}

const Pose& ExpertPilot::step(double dt) {
  dt = std::clamp(dt, 1e-6, 0.05);
  if (pose_.t_s >= next_plan_s_ - 1e-9) {
    plan();
    next_plan_s_ = pose_.t_s + kPlanPeriodS;
  }
  Pose& s = pose_;
  // Heading: rate-limited and acceleration-limited turn towards the plan.
  const double max_rate = cfg_.max_yaw_rate_deg_s * kDegToRad;
  const double rate_cmd = std::clamp(kYawGain * wrap_pi(yaw_target_ - s.yaw), -max_rate, max_rate);
  yaw_rate_ += std::clamp(rate_cmd - yaw_rate_, -kMaxYawAccel * dt, kMaxYawAccel * dt);
  const double yaw = wrap_pi(s.yaw + yaw_rate_ * dt);
  // Velocity: forward along the heading, climb towards the altitude band's target.
  const double ground = world_.ground_height(s.p.x(), s.p.y());
  const double depth_target = -(ground + agl_target_);
  const double climb = std::clamp(kClimbGain * (depth_target - s.p.z()), -cfg_.max_climb_m_s, cfg_.max_climb_m_s);
  const Eigen::Vector3d v_des(speed_target_ * std::cos(yaw), speed_target_ * std::sin(yaw), climb);
  const Eigen::Vector3d a_cmd = clamp_norm((v_des - s.v) / kVelocityTauS, cfg_.max_accel_m_s2);
  Eigen::Vector3d a = s.a + clamp_norm(a_cmd - s.a, kMaxJerk * dt);
  Eigen::Vector3d v = s.v + a * dt;
  Eigen::Vector3d p = s.p + v * dt;
  // Safety (privileged): never enter the margin around an obstacle, the ground or the fence.
  auto safe = [&](const Eigen::Vector3d& q) {
    const double fence = world_.fence_half_size_m();
    return std::fabs(q.x()) <= fence && std::fabs(q.y()) <= fence &&
           -q.z() - world_.ground_height(q.x(), q.y()) > kMinGroundM &&
           world_.clearance(q, cfg_.vehicle_radius_m + 1.0) - cfg_.vehicle_radius_m > kSafetyMarginM;
  };
  if (!safe(p)) {
    // Keep going level when only the climb/descent is blocked (an overhang, a rising slope).
    const Eigen::Vector3d v_level(v.x(), v.y(), 0.0);
    const Eigen::Vector3d p_level = s.p + v_level * dt;
    if (safe(p_level)) {
      v = v_level;
      a.z() = 0.0;
      p = p_level;
      agl_target_ = -s.p.z() - ground;   // hold this height until the next altitude choice
    }
  }
  if (!safe(p)) {
    ++refused_;
    a.setZero();
    v.setZero();
    p = s.p;
    speed_target_ = 0.0;
    next_plan_s_ = s.t_s;   // re-plan on the next step
  }
  distance_ += (p - s.p).norm();
  s.t_s += dt;
  s.p = p;
  s.v = v;
  s.a = a;
  s.yaw = yaw;
  s.q = attitude_from_acceleration(a, yaw);
  return s;
}

// ---------------------------------------------------------------------------------------------
// Command line

const char* usage() {
  return "usage: canopy-collect --out DIR [--env forest|hill-forest|understorey|mountain|plain] [--seed S] [--minutes M]\n"
         "                      [--flights N] [--size WxH] [--fps F] [--speed V]\n"
         "                      [--layout packed|ppm] [--hfov DEG] [--pitch DEG] [--quiet]\n"
         "  Flies the expert pilot through procedural worlds (seeds S..S+N-1), renders the body\n"
         "  camera at F frames/s and writes an MTRL dataset (docs/dataset.md) into DIR.\n"
         "  Defaults: forest, seed 1, 1 minute, 1 flight, 64x64, 20 fps, 1.0 m/s, packed,\n"
         "  90 deg FOV, pitch 0.\n"
         "       canopy-collect --relabel RUN_OR_FLIGHT_DIR [--relabel ...] --out DIR [--size WxH]\n"
         "                      [--fps F] [--speed V] [--layout packed|ppm] [--hfov DEG] [--pitch DEG]\n"
         "  DAgger: renders the camera at every pose a network flew in `canopy evaluate` flights\n"
         "  (mode auto, no safety pilot) and labels it with what the expert would do from there.\n";
}

ParseResult parse_args(const std::vector<std::string>& args) {
  ParseResult r;
  Options o;
  auto fail = [&](const std::string& msg) {
    r.error = msg;
    return r;
  };
  auto number = [](const std::string& s, double& out) {
    if (s.empty()) return false;
    char* end = nullptr;
    out = std::strtod(s.c_str(), &end);
    return end && *end == '\0' && std::isfinite(out);
  };
  auto integer = [](const std::string& s, uint64_t& out) {
    if (s.empty() || s.size() > 19 || s.find_first_not_of("0123456789") != std::string::npos) return false;
    out = std::strtoull(s.c_str(), nullptr, 10);
    return true;
  };
  o.command_line = "canopy-collect";
  std::string world_flags;   // a flag that chooses the pilot's flights (not with --relabel)
  for (std::size_t i = 0; i < args.size(); ++i) {
    const std::string& a = args[i];
    if (a == "--help" || a == "-h") {
      r.help = true;
      return r;
    }
    if (a == "--quiet") {
      o.quiet = true;
      continue;
    }
    static const char* kValued[] = {"--env", "--seed", "--minutes", "--flights", "--size", "--fps",
                                    "--speed", "--layout", "--hfov", "--pitch", "--out", "--relabel"};
    if (std::find_if(std::begin(kValued), std::end(kValued), [&](const char* k) { return a == k; }) == std::end(kValued)) {
      return fail("unknown option '" + a + "'");
    }
    if (i + 1 >= args.size()) return fail(a + " needs a value");
    const std::string& v = args[++i];
    if (a != "--out") o.command_line += " " + a + " " + v;
    if (a == "--env" || a == "--seed" || a == "--minutes" || a == "--flights") world_flags = a;
    double x = 0;
    uint64_t n = 0;
    if (a == "--env") {
      const auto k = env::parse_kind(v);
      if (!k) return fail("--env '" + v + "' is not one of forest, mountain, plain");
      o.kind = *k;
    } else if (a == "--seed") {
      if (!integer(v, n)) return fail("--seed '" + v + "' is not a non-negative integer");
      o.seed = n;
    } else if (a == "--minutes") {
      if (!number(v, x) || !(x > 0) || x > 10000) return fail("--minutes '" + v + "' must be a number > 0 and <= 10000");
      o.minutes = x;
    } else if (a == "--flights") {
      if (!integer(v, n) || n < 1 || n > 1000) return fail("--flights '" + v + "' must be an integer 1..1000");
      o.flights = static_cast<int>(n);
    } else if (a == "--size") {
      const auto xpos = v.find('x');
      uint64_t w = 0, h = 0;
      if (xpos == std::string::npos || !integer(v.substr(0, xpos), w) || !integer(v.substr(xpos + 1), h) ||
          w < 1 || h < 1 || w > kMaxSide || h > kMaxSide) {
        return fail("--size '" + v + "' must be WxH with 1 <= W, H <= 4096 (e.g. 64x64)");
      }
      o.width = static_cast<int>(w);
      o.height = static_cast<int>(h);
    } else if (a == "--fps") {
      if (!number(v, x) || !(x > 0) || x > 200) return fail("--fps '" + v + "' must be a number in (0, 200]");
      o.fps = x;
    } else if (a == "--speed") {
      if (!number(v, x) || !(x > 0) || x > 5) return fail("--speed '" + v + "' must be a number in (0, 5] m/s");
      o.speed_m_s = x;
    } else if (a == "--layout") {
      if (v == "packed") o.layout = Layout::kPacked;
      else if (v == "ppm") o.layout = Layout::kPpm;
      else return fail("--layout '" + v + "' is not packed or ppm");
    } else if (a == "--hfov") {
      if (!number(v, x) || !(x > 0) || x > 170) return fail("--hfov '" + v + "' must be a number in (0, 170] degrees");
      o.hfov_deg = x;
    } else if (a == "--pitch") {
      if (!number(v, x) || x < -90 || x > 90) return fail("--pitch '" + v + "' must be a number in [-90, 90] degrees");
      o.pitch_deg = x;
    } else if (a == "--out") {
      if (v.empty()) return fail("--out needs a directory");
      o.out = v;
    } else if (a == "--relabel") {
      if (v.empty()) return fail("--relabel needs a flight or run folder");
      o.relabel.push_back(v);
    }
  }
  if (o.out.empty()) return fail("--out DIR is required");
  if (!o.relabel.empty()) {
    if (!world_flags.empty()) return fail(world_flags + " does not go with --relabel: the worlds and poses come from the flights");
    r.options = o;
    return r;
  }
  // Test worlds are for Table 1 only (sitl/splits): no data is collected in them.
  const uint64_t last_seed = o.seed + static_cast<uint64_t>(o.flights) - 1;
  if (last_seed < o.seed || splits::split_of(last_seed) == splits::Split::kTest)
    return fail("--seed " + std::to_string(o.seed) + " --flights " + std::to_string(o.flights) + ": world " + std::to_string(last_seed) +
                " is a test world (" + splits::range_text(splits::Split::kTest) +
                ", sitl/splits/splits.json); collect on train (" + splits::range_text(splits::Split::kTrain) +
                ") or validation (" + splits::range_text(splits::Split::kValidation) + ") worlds");
  const double frames = o.minutes * 60.0 * o.fps / o.flights;
  if (frames < 2) return fail("--minutes/--flights/--fps give fewer than 2 frames per flight");
  if (frames > 1e8) return fail("--minutes too large: more than 1e8 frames per flight");
  r.options = o;
  return r;
}

// ---------------------------------------------------------------------------------------------
// Collector

namespace {

struct FileCloser {
  void operator()(std::FILE* f) const {
    if (f) std::fclose(f);
  }
};
using File = std::unique_ptr<std::FILE, FileCloser>;

double wall_now_s() {
  return std::chrono::duration<double>(std::chrono::steady_clock::now().time_since_epoch()).count();
}

// CPU time of this thread: render cost without the other processes sharing the machine.
double cpu_now_s() {
  timespec ts{};
  clock_gettime(CLOCK_THREAD_CPUTIME_ID, &ts);
  return static_cast<double>(ts.tv_sec) + 1e-9 * static_cast<double>(ts.tv_nsec);
}

// One labelled row: the frame's pose and what happens next.
struct Row {
  Eigen::Vector3d step{0, 0, 0};                           // p(k+1) - p(k), NED, m
  Eigen::Quaterniond q_next = Eigen::Quaterniond::Identity();   // attitude at k+1
  int flight = 0;
  double t_s = 0;
  Eigen::Vector3d p{0, 0, 0};                              // pose at k (environment NED)
  double yaw = 0;
  double clearance_m = 0;
};

// The dataset folder (docs/dataset.md): frames (packed or PPM), labels.csv, dataset.json.
class DatasetOut {
 public:
  std::optional<std::string> open(const Options& o) {
    namespace fs = std::filesystem;
    o_ = &o;
    std::error_code ec;
    root_ = fs::path(o.out);
    if (fs::exists(root_, ec) && !fs::is_directory(root_, ec)) return "--out " + o.out + " exists and is not a directory";
    fs::create_directories(root_, ec);
    if (ec) return "cannot create " + o.out + ": " + ec.message();
    frames_rel_ = o.layout == Layout::kPacked ? "frames.bgr" : "frames";
    if (o.layout == Layout::kPacked) {
      packed_.reset(std::fopen((root_ / frames_rel_).string().c_str(), "wb"));
      if (!packed_) return "cannot open " + (root_ / frames_rel_).string() + " for writing";
    } else {
      fs::create_directories(root_ / frames_rel_, ec);
      if (ec) return "cannot create " + (root_ / frames_rel_).string() + ": " + ec.message();
    }
    labels_path_ = (root_ / "labels.csv").string();
    labels_.reset(std::fopen(labels_path_.c_str(), "w"));
    if (!labels_) return "cannot open " + labels_path_ + " for writing";
    std::fprintf(labels_.get(), "frame,file,x,y,z,qw,qx,qy,qz,flight,t,north,east,down,yaw_deg,clearance\n");
    return std::nullopt;
  }

  std::optional<std::string> add(const std::vector<uint8_t>& bgr, const Row& r) {
    char name[32] = "";
    if (o_->layout == Layout::kPacked) {
      if (std::fwrite(bgr.data(), 1, bgr.size(), packed_.get()) != bgr.size()) {
        return "write error on " + (root_ / frames_rel_).string();
      }
    } else {
      std::snprintf(name, sizeof name, "%06d.ppm", rows_);
      if (auto err = camera::write_ppm((root_ / frames_rel_ / name).string(), o_->width, o_->height, bgr)) return *err;
    }
    Eigen::Quaterniond q = r.q_next.normalized();
    if (q.w() < 0) q.coeffs() = -q.coeffs();
    std::fprintf(labels_.get(), "%d,%s,%.9g,%.9g,%.9g,%.9g,%.9g,%.9g,%.9g,%d,%.3f,%.6f,%.6f,%.6f,%.3f,%.4f\n", rows_, name,
                 r.step.x(), r.step.y(), r.step.z(), q.w(), q.x(), q.y(), q.z(), r.flight, r.t_s, r.p.x(), r.p.y(),
                 r.p.z(), r.yaw / kDegToRad, r.clearance_m);
    ++rows_;
    return std::nullopt;
  }
  int rows() const { return rows_; }

  // Closes the frames and labels and writes the manifest; `extra` is more JSON members, each
  // line starting with two spaces and ending with ",\n".
  std::optional<std::string> finish(const std::string& extra, const Summary& summary) {
    if (packed_ && std::fflush(packed_.get()) != 0) return "write error on " + (root_ / frames_rel_).string();
    if (std::fflush(labels_.get()) != 0 || std::ferror(labels_.get())) return "write error on " + labels_path_;
    packed_.reset();
    labels_.reset();
    const std::string manifest = (root_ / "dataset.json").string();
    File m(std::fopen(manifest.c_str(), "w"));
    if (!m) return "cannot open " + manifest + " for writing";
    std::fprintf(m.get(),
                 "{\n"
                 "  \"format\": \"canopy-mtrl-dataset\",\n"
                 "  \"version\": 1,\n"
                 "  \"width\": %d,\n"
                 "  \"height\": %d,\n"
                 "  \"channels\": 3,\n"
                 "  \"frames\": {\"kind\": \"%s\", \"path\": \"%s\"},\n"
                 "  \"labels\": \"labels.csv\",\n"
                 "  \"fps\": %g,\n"
                 "  \"source\": \"%s\",\n"
                 "%s"
                 "  \"speed_m_s\": %g,\n"
                 "  \"camera\": {\"hfov_deg\": %g, \"pitch_deg\": %g},\n"
                 "  \"frame_count\": %d,\n"
                 "  \"distance_m\": %.2f,\n"
                 "  \"min_clearance_m\": %.3f\n"
                 "}\n",
                 o_->width, o_->height, o_->layout == Layout::kPacked ? "packed" : "ppm", frames_rel_, o_->fps,
                 o_->command_line.c_str(), extra.c_str(), o_->speed_m_s, o_->hfov_deg, o_->pitch_deg, rows_,
                 summary.distance_m, summary.min_clearance_m);
    if (std::fflush(m.get()) != 0 || std::ferror(m.get())) return "write error on " + manifest;
    return std::nullopt;
  }

 private:
  const Options* o_ = nullptr;
  std::filesystem::path root_;
  const char* frames_rel_ = "";
  std::string labels_path_;
  File packed_, labels_;
  int rows_ = 0;
};

// The camera and pilot configurations the options ask for, validated.
std::optional<std::string> configs(const Options& o, camera::CameraConfig& cam, PilotConfig& pilot) {
  cam = camera::CameraConfig{o.width, o.height, o.hfov_deg, o.pitch_deg};
  if (auto err = camera::validate(cam)) return err;
  pilot = PilotConfig{};
  pilot.speed_m_s = o.speed_m_s;
  return validate(pilot);
}

std::string json_escape(const std::string& s) {
  std::string out;
  for (char c : s) {
    if (c == '"' || c == '\\') out += '\\';
    if (static_cast<unsigned char>(c) < 0x20) continue;
    out += c;
  }
  return out;
}

}  // namespace

std::optional<std::string> collect(const Options& o, Summary& summary,
                                   const std::function<void(double, int)>& progress, FlightLog* log) {
  if (!o.relabel.empty()) return relabel(o, summary, progress);
  summary = Summary{};
  const double wall0 = wall_now_s();
  const double cpu0 = cpu_now_s();
  camera::CameraConfig cam_cfg;
  PilotConfig pilot_cfg;
  if (auto err = configs(o, cam_cfg, pilot_cfg)) return err;
  DatasetOut out;
  if (auto err = out.open(o)) return err;

  const camera::Camera cam(cam_cfg);
  std::vector<uint8_t> prev(cam.frame_bytes()), cur(cam.frame_bytes());
  const int frames_per_flight = static_cast<int>(std::lround(o.minutes * 60.0 * o.fps / o.flights));
  const int total_frames = frames_per_flight * o.flights;
  const double frame_dt = 1.0 / o.fps;
  const int substeps = std::max(1, static_cast<int>(std::ceil(frame_dt / kMaxStepS - 1e-9)));
  const double dt = frame_dt / substeps;
  for (int f = 0; f < o.flights; ++f) {
    const env::Environment world = env::Environment::generate(o.kind, o.seed + static_cast<uint64_t>(f));
    ExpertPilot pilot(world, pilot_cfg, o.seed * 1000003ull + static_cast<uint64_t>(f));
    if (log) log->emplace_back();
    Pose last;
    double last_clearance = 0;
    for (int k = 0; k < frames_per_flight; ++k) {
      if (k > 0) {
        for (int i = 0; i < substeps; ++i) {
          pilot.step(dt);
          summary.min_clearance_m = std::min(summary.min_clearance_m, pilot.clearance_m());
        }
      } else {
        summary.min_clearance_m = std::min(summary.min_clearance_m, pilot.clearance_m());
      }
      const Pose& now = pilot.pose();
      const double r0 = cpu_now_s();
      cam.render(world, now.p, now.q, cur);
      summary.render_s += cpu_now_s() - r0;
      ++summary.frames;
      if (log) log->back().push_back(now);
      if (k > 0) {
        // Row for the previous frame: where the vehicle went next (NED delta) and its attitude.
        const Row r{now.p - last.p, now.q, f, last.t_s, last.p, last.yaw, last_clearance};
        if (auto err = out.add(prev, r)) return err;
      }
      last = now;
      last_clearance = pilot.clearance_m();
      std::swap(prev, cur);
      if (progress) progress(static_cast<double>(f * frames_per_flight + k + 1) / total_frames, summary.frames);
    }
    summary.distance_m += pilot.distance_m();
    summary.refused_moves += pilot.refused_moves();
  }
  summary.labelled = out.rows();
  char extra[256];
  std::snprintf(extra, sizeof extra,
                "  \"environment\": \"%s\",\n  \"world_seeds\": [%llu, %llu],\n  \"flights\": %d,\n",
                env::kind_name(o.kind), static_cast<unsigned long long>(o.seed),
                static_cast<unsigned long long>(o.seed + static_cast<uint64_t>(o.flights) - 1), o.flights);
  if (auto err = out.finish(extra, summary)) return err;
  summary.wall_s = wall_now_s() - wall0;
  summary.cpu_s = cpu_now_s() - cpu0;
  return std::nullopt;
}

// ---------------------------------------------------------------------------------------------
// Relabelling (DAgger)

namespace {

// A track.csv row the network flew (mode auto, no safety pilot), sim frame.
struct TrackPose {
  double t_s = 0;
  Eigen::Vector3d p_sim{0, 0, 0};
  double roll = 0, pitch = 0, yaw = 0;   // rad
};

struct FlightSource {
  std::string dir;
  env::Kind kind = env::Kind::kForest;
  uint64_t seed = 0;
  std::vector<TrackPose> poses;
};

std::vector<std::string> split_csv(const std::string& line) {
  std::vector<std::string> out;
  std::size_t start = 0;
  while (true) {
    const std::size_t comma = line.find(',', start);
    out.push_back(line.substr(start, comma == std::string::npos ? std::string::npos : comma - start));
    if (comma == std::string::npos) break;
    start = comma + 1;
  }
  if (!out.empty() && !out.back().empty() && out.back().back() == '\r') out.back().pop_back();
  return out;
}

bool to_number(const std::string& s, double& v) {
  if (s.empty()) return false;
  char* end = nullptr;
  v = std::strtod(s.c_str(), &end);
  return end && *end == '\0' && std::isfinite(v);
}

// Reads `key` ("env" or "seed") from flight.json without a JSON library: the file is the
// evaluation harness's own, one "key": value member per line.
std::optional<std::string> json_member(const std::string& text, const std::string& key) {
  const std::string tag = "\"" + key + "\":";
  const std::size_t at = text.find(tag);
  if (at == std::string::npos) return std::nullopt;
  std::size_t b = at + tag.size();
  while (b < text.size() && text[b] == ' ') ++b;
  std::size_t e = b;
  if (e < text.size() && text[e] == '"') {
    const std::size_t close = text.find('"', e + 1);
    if (close == std::string::npos) return std::nullopt;
    return text.substr(e + 1, close - e - 1);
  }
  while (e < text.size() && text[e] != ',' && text[e] != '\n' && text[e] != '}') ++e;
  return text.substr(b, e - b);
}

std::optional<std::string> read_text(const std::string& path, std::string& text) {
  File f(std::fopen(path.c_str(), "rb"));
  if (!f) return "cannot open " + path;
  char buf[65536];
  std::size_t n = 0;
  text.clear();
  while ((n = std::fread(buf, 1, sizeof buf, f.get())) > 0) text.append(buf, n);
  if (std::ferror(f.get())) return "read error on " + path;
  return std::nullopt;
}

std::optional<std::string> load_flight(const std::string& dir, FlightSource& src) {
  src.dir = dir;
  std::string meta;
  if (auto err = read_text(dir + "/flight.json", meta)) return "--relabel " + dir + ": " + *err + " (a canopy evaluate flight folder)";
  const auto env_name = json_member(meta, "env");
  const auto seed = json_member(meta, "seed");
  const auto kind = env_name ? env::parse_kind(*env_name) : std::nullopt;
  if (!kind) return "--relabel " + dir + "/flight.json: no \"env\" naming " + env::kKindNames;
  double sv = 0;
  if (!seed || !to_number(*seed, sv) || sv < 0 || sv != std::floor(sv)) return "--relabel " + dir + "/flight.json: no integer \"seed\"";
  src.kind = *kind;
  src.seed = static_cast<uint64_t>(sv);
  if (splits::split_of(src.seed) == splits::Split::kTest)
    return "--relabel " + dir + ": flown in test world " + std::to_string(src.seed) + " (" + splits::range_text(splits::Split::kTest) +
           ", sitl/splits/splits.json): test worlds are for Table 1 only, never for training data";
  std::string track;
  const std::string track_path = dir + "/track.csv";
  if (auto err = read_text(track_path, track)) return "--relabel " + dir + ": " + *err;
  std::size_t pos = 0;
  int line_no = 0;
  std::vector<std::string> header;
  int c_t = -1, c_n = -1, c_e = -1, c_d = -1, c_roll = -1, c_pitch = -1, c_yaw = -1, c_mode = -1, c_iv = -1;
  while (pos < track.size()) {
    std::size_t nl = track.find('\n', pos);
    if (nl == std::string::npos) nl = track.size();
    const std::string line = track.substr(pos, nl - pos);
    pos = nl + 1;
    ++line_no;
    if (line.empty()) continue;
    const std::vector<std::string> f = split_csv(line);
    if (header.empty()) {
      header = f;
      auto col = [&](const char* name) {
        const auto it = std::find(header.begin(), header.end(), name);
        return it == header.end() ? -1 : static_cast<int>(it - header.begin());
      };
      c_t = col("t_s"), c_n = col("n_m"), c_e = col("e_m"), c_d = col("d_m");
      c_roll = col("roll_deg"), c_pitch = col("pitch_deg"), c_yaw = col("yaw_deg");
      c_mode = col("mode"), c_iv = col("intervening");
      for (const auto& [c, name] : {std::pair{c_t, "t_s"}, {c_n, "n_m"}, {c_e, "e_m"}, {c_d, "d_m"}, {c_roll, "roll_deg"},
                                     {c_pitch, "pitch_deg"}, {c_yaw, "yaw_deg"}, {c_mode, "mode"}, {c_iv, "intervening"}}) {
        if (c < 0) return track_path + ": header has no '" + name + "' column (canopy-sim --csv with --interventions)";
      }
      continue;
    }
    if (f.size() != header.size()) {
      return track_path + ": line " + std::to_string(line_no) + " has " + std::to_string(f.size()) + " fields, the header " +
             std::to_string(header.size());
    }
    if (f[static_cast<std::size_t>(c_mode)] != "auto" || f[static_cast<std::size_t>(c_iv)] != "0") continue;
    TrackPose tp;
    double v[7];
    const int cols[7] = {c_t, c_n, c_e, c_d, c_roll, c_pitch, c_yaw};
    for (int k = 0; k < 7; ++k) {
      if (!to_number(f[static_cast<std::size_t>(cols[k])], v[k])) {
        return track_path + ": line " + std::to_string(line_no) + ": '" + header[static_cast<std::size_t>(cols[k])] +
               "' is not a number";
      }
    }
    tp.t_s = v[0];
    tp.p_sim = {v[1], v[2], v[3]};
    tp.roll = v[4] * kDegToRad, tp.pitch = v[5] * kDegToRad, tp.yaw = v[6] * kDegToRad;
    src.poses.push_back(tp);
  }
  if (header.empty()) return track_path + ": empty";
  return std::nullopt;
}

// --relabel DIR: a flight folder (flight.json + track.csv) or an evaluation run (DIR/flights/*).
std::optional<std::string> expand_sources(const std::vector<std::string>& dirs, std::vector<std::string>& out) {
  namespace fs = std::filesystem;
  for (const std::string& d : dirs) {
    std::error_code ec;
    if (fs::is_regular_file(fs::path(d) / "flight.json", ec)) {
      out.push_back(d);
      continue;
    }
    const fs::path flights = fs::path(d) / "flights";
    if (!fs::is_directory(flights, ec)) return "--relabel " + d + ": neither a flight folder (flight.json) nor an evaluation run (flights/)";
    std::vector<std::string> found;
    for (const auto& e : fs::directory_iterator(flights, ec)) {
      if (fs::is_regular_file(e.path() / "flight.json", ec)) found.push_back(e.path().string());
    }
    if (found.empty()) return "--relabel " + d + ": flights/ holds no flight folder";
    std::sort(found.begin(), found.end());
    out.insert(out.end(), found.begin(), found.end());
  }
  return std::nullopt;
}

}  // namespace

std::optional<std::string> relabel(const Options& o, Summary& summary, const std::function<void(double, int)>& progress) {
  summary = Summary{};
  const double wall0 = wall_now_s();
  const double cpu0 = cpu_now_s();
  camera::CameraConfig cam_cfg;
  PilotConfig pilot_cfg;
  if (auto err = configs(o, cam_cfg, pilot_cfg)) return err;
  std::vector<std::string> dirs;
  if (auto err = expand_sources(o.relabel, dirs)) return err;
  std::vector<FlightSource> sources(dirs.size());
  std::size_t total = 0;
  for (std::size_t i = 0; i < dirs.size(); ++i) {
    if (auto err = load_flight(dirs[i], sources[i])) return err;
    total += sources[i].poses.size();
  }
  if (total == 0) return "--relabel: no autonomous, unassisted pose in the tracks (mode auto, intervening 0)";
  DatasetOut out;
  if (auto err = out.open(o)) return err;
  const camera::Camera cam(cam_cfg);
  std::vector<uint8_t> frame(cam.frame_bytes());
  const double dt = 1.0 / o.fps;
  std::string kinds, list;
  std::size_t done = 0;
  for (std::size_t i = 0; i < sources.size(); ++i) {
    const FlightSource& src = sources[i];
    const env::Environment world = env::Environment::generate(src.kind, src.seed);
    const ExpertPilot pilot(world, pilot_cfg, src.seed);
    // canopy-sim's frame is the environment's shifted so the spawn point's ground is D = 0.
    const double datum_up = -world.spawn_ned().z();
    for (const TrackPose& tp : src.poses) {
      const Eigen::Vector3d p = tp.p_sim - Eigen::Vector3d(0, 0, datum_up);
      const Eigen::Quaterniond q = Eigen::AngleAxisd(tp.yaw, Eigen::Vector3d::UnitZ()) *
                                   Eigen::AngleAxisd(tp.pitch, Eigen::Vector3d::UnitY()) *
                                   Eigen::AngleAxisd(tp.roll, Eigen::Vector3d::UnitX());
      const double r0 = cpu_now_s();
      cam.render(world, p, q, frame);
      summary.render_s += cpu_now_s() - r0;
      ++summary.frames;
      const ExpertPilot::Advice a = pilot.advise(p, tp.yaw, dt);
      const double clearance = world.clearance(p, 10.0) - pilot_cfg.vehicle_radius_m;
      summary.min_clearance_m = std::min(summary.min_clearance_m, clearance);
      if (a.speed_m_s <= 0) ++summary.turn_on_spot;
      const Row r{a.step_ned, a.q_next, static_cast<int>(i), tp.t_s, p, tp.yaw, clearance};
      if (auto err = out.add(frame, r)) return err;
      ++done;
      if (progress) progress(static_cast<double>(done) / static_cast<double>(total), summary.frames);
    }
    list += (i ? ", \"" : "\"") + json_escape(src.dir) + "\"";
    kinds += (i ? ", \"" : "\"") + std::string(env::kind_name(src.kind)) + ":" + std::to_string(src.seed) + "\"";
  }
  summary.labelled = out.rows();
  const std::string extra = "  \"relabelled\": \"expert advice at the poses of the network's own flights (DAgger)\",\n"
                            "  \"relabelled_from\": [" + list + "],\n  \"worlds\": [" + kinds + "],\n  \"flights\": " +
                            std::to_string(sources.size()) + ",\n";
  if (auto err = out.finish(extra, summary)) return err;
  summary.wall_s = wall_now_s() - wall0;
  summary.cpu_s = cpu_now_s() - cpu0;
  return std::nullopt;
}

}  // namespace canopy::sitl::collect

// Expert pilot and dataset collector (see collect.hpp).
#include "sitl/collect/collect.hpp"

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
  // Free distance along a horizontal heading at the current altitude.
  auto free_along = [&](double psi) {
    const Eigen::Vector3d dir(std::cos(psi), std::sin(psi), 0.0);
    constexpr double kStep = 0.5;
    for (double d = kStep; d <= cfg_.look_ahead_m + 1e-9; d += kStep) {
      const Eigen::Vector3d q = s.p + d * dir;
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
  double best_score = -1e9, best_yaw = s.yaw, best_free = 0;
  for (int k = -kCandidates; k <= kCandidates; ++k) {
    const double psi = wrap_pi(s.yaw + k * 10.0 * kDegToRad);
    const double free = free_along(psi);
    const double score = free / cfg_.look_ahead_m + 0.35 * std::cos(wrap_pi(psi - wander_yaw_)) -
                         0.12 * std::abs(k) / kCandidates;
    if (score > best_score) {
      best_score = score;
      best_yaw = psi;
      best_free = free;
    }
  }
  const double free_ahead = free_along(s.yaw);
  yaw_target_ = best_yaw;
  const double turn = std::fabs(wrap_pi(best_yaw - s.yaw));
  double v = cfg_.speed_m_s * std::clamp((std::min(free_ahead, best_free) - 1.0) / 2.5, 0.0, 1.0);
  v *= std::clamp(1.0 - turn / (0.5 * kPi), 0.25, 1.0);
  if (free_ahead < 1.2) v = 0.0;   // turn on the spot
  speed_target_ = v;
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
  return "usage: canopy-collect --out DIR [--env forest|mountain|plain] [--seed S] [--minutes M]\n"
         "                      [--flights N] [--size WxH] [--fps F] [--speed V]\n"
         "                      [--layout packed|ppm] [--hfov DEG] [--pitch DEG] [--quiet]\n"
         "  Flies the expert pilot through procedural worlds (seeds S..S+N-1), renders the body\n"
         "  camera at F frames/s and writes an MTRL dataset (docs/dataset.md) into DIR.\n"
         "  Defaults: forest, seed 1, 1 minute, 1 flight, 64x64, 20 fps, 1.0 m/s, packed,\n"
         "  90 deg FOV, pitch 0.\n";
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
                                    "--speed", "--layout", "--hfov", "--pitch", "--out"};
    if (std::find_if(std::begin(kValued), std::end(kValued), [&](const char* k) { return a == k; }) == std::end(kValued)) {
      return fail("unknown option '" + a + "'");
    }
    if (i + 1 >= args.size()) return fail(a + " needs a value");
    const std::string& v = args[++i];
    if (a != "--out") o.command_line += " " + a + " " + v;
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
    }
  }
  if (o.out.empty()) return fail("--out DIR is required");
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

}  // namespace

std::optional<std::string> collect(const Options& o, Summary& summary,
                                   const std::function<void(double, int)>& progress, FlightLog* log) {
  namespace fs = std::filesystem;
  summary = Summary{};
  const double wall0 = wall_now_s();
  const double cpu0 = cpu_now_s();
  camera::CameraConfig cam_cfg{o.width, o.height, o.hfov_deg, o.pitch_deg};
  if (auto err = camera::validate(cam_cfg)) return *err;
  PilotConfig pilot_cfg;
  pilot_cfg.speed_m_s = o.speed_m_s;
  if (auto err = validate(pilot_cfg)) return *err;

  std::error_code ec;
  const fs::path root(o.out);
  if (fs::exists(root, ec) && !fs::is_directory(root, ec)) return "--out " + o.out + " exists and is not a directory";
  fs::create_directories(root, ec);
  if (ec) return "cannot create " + o.out + ": " + ec.message();
  const char* frames_rel = o.layout == Layout::kPacked ? "frames.bgr" : "frames";
  File packed;
  if (o.layout == Layout::kPacked) {
    packed.reset(std::fopen((root / frames_rel).string().c_str(), "wb"));
    if (!packed) return "cannot open " + (root / frames_rel).string() + " for writing";
  } else {
    fs::create_directories(root / frames_rel, ec);
    if (ec) return "cannot create " + (root / frames_rel).string() + ": " + ec.message();
  }
  const std::string labels_path = (root / "labels.csv").string();
  File labels(std::fopen(labels_path.c_str(), "w"));
  if (!labels) return "cannot open " + labels_path + " for writing";
  std::fprintf(labels.get(), "frame,file,x,y,z,qw,qx,qy,qz,flight,t,north,east,down,yaw_deg,clearance\n");

  const camera::Camera cam(cam_cfg);
  std::vector<uint8_t> prev(cam.frame_bytes()), cur(cam.frame_bytes());
  const int frames_per_flight = static_cast<int>(std::lround(o.minutes * 60.0 * o.fps / o.flights));
  const int total_frames = frames_per_flight * o.flights;
  const double frame_dt = 1.0 / o.fps;
  const int substeps = std::max(1, static_cast<int>(std::ceil(frame_dt / kMaxStepS - 1e-9)));
  const double dt = frame_dt / substeps;
  int row = 0;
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
        char name[32] = "";
        if (o.layout == Layout::kPacked) {
          if (std::fwrite(prev.data(), 1, prev.size(), packed.get()) != prev.size()) {
            return "write error on " + (root / frames_rel).string();
          }
        } else {
          std::snprintf(name, sizeof name, "%06d.ppm", row);
          if (auto err = camera::write_ppm((root / frames_rel / name).string(), o.width, o.height, prev)) return *err;
        }
        const Eigen::Vector3d dp = now.p - last.p;
        Eigen::Quaterniond q = now.q.normalized();
        if (q.w() < 0) q.coeffs() = -q.coeffs();
        std::fprintf(labels.get(), "%d,%s,%.9g,%.9g,%.9g,%.9g,%.9g,%.9g,%.9g,%d,%.3f,%.6f,%.6f,%.6f,%.3f,%.4f\n", row, name,
                     dp.x(), dp.y(), dp.z(), q.w(), q.x(), q.y(), q.z(), f, last.t_s, last.p.x(), last.p.y(),
                     last.p.z(), last.yaw / kDegToRad, last_clearance);
        ++row;
      }
      last = now;
      last_clearance = pilot.clearance_m();
      std::swap(prev, cur);
      if (progress) progress(static_cast<double>(f * frames_per_flight + k + 1) / total_frames, summary.frames);
    }
    summary.distance_m += pilot.distance_m();
    summary.refused_moves += pilot.refused_moves();
  }
  summary.labelled = row;
  if (packed && std::fflush(packed.get()) != 0) return "write error on " + (root / frames_rel).string();
  if (std::fflush(labels.get()) != 0 || std::ferror(labels.get())) return "write error on " + labels_path;
  packed.reset();
  labels.reset();

  const std::string manifest = (root / "dataset.json").string();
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
               "  \"environment\": \"%s\",\n"
               "  \"world_seeds\": [%llu, %llu],\n"
               "  \"flights\": %d,\n"
               "  \"speed_m_s\": %g,\n"
               "  \"camera\": {\"hfov_deg\": %g, \"pitch_deg\": %g},\n"
               "  \"frame_count\": %d,\n"
               "  \"distance_m\": %.2f,\n"
               "  \"min_clearance_m\": %.3f\n"
               "}\n",
               o.width, o.height, o.layout == Layout::kPacked ? "packed" : "ppm", frames_rel, o.fps,
               o.command_line.c_str(), env::kind_name(o.kind), static_cast<unsigned long long>(o.seed),
               static_cast<unsigned long long>(o.seed + static_cast<uint64_t>(o.flights) - 1), o.flights, o.speed_m_s,
               o.hfov_deg, o.pitch_deg, row, summary.distance_m, summary.min_clearance_m);
  if (std::fflush(m.get()) != 0 || std::ferror(m.get())) return "write error on " + manifest;
  summary.wall_s = wall_now_s() - wall0;
  summary.cpu_s = cpu_now_s() - cpu0;
  return std::nullopt;
}

}  // namespace canopy::sitl::collect

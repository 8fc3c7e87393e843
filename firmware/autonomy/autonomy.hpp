// autonomy: turns the MTRL network's seven outputs (next-waypoint offset x, y, z and attitude
// quaternion qw..qz) into a position/velocity setpoint for the position controller, after
// validating them. Pure logic: time and vehicle state are passed in; it never reads a clock,
// never touches hardware, never allocates. Rejected or stale outputs give "hold position".
//
// Waypoint convention (docs/dataset.md): (x, y, z) is the position at frame k+1 minus the
// position at frame k, in metres, world NED axes; the vehicle adds it to its own estimate.
// WaypointFrame::kHeading instead reads (x, y) as forward/right of the heading at capture
// (z down) and the quaternion as the attitude at k+1 with the capture yaw removed: its yaw is
// a heading change, added to the yaw at capture. YawSource::kBearing points the nose along the
// predicted step (in world axes after the frame rotation); a step shorter than kMinBearingStepM
// (the expert stopping to turn on the spot) has no bearing, and the quaternion's yaw is used.
// The quaternion's turn, like the step, is read as a rate: the turn over one label period, so
// the yaw target ramps from the yaw at capture at turn / period (with that rate as a
// feed-forward) for as long as the output is fresh, and the vehicle turns as fast as the
// expert did. (Aiming at the capture yaw plus one label's turn, 1.75 degrees, made a P-only yaw
// loop turn at 3.5 deg/s where the expert turned at 35.) The rate is capped at yaw_rate_max_rad_s
// (PX4's MPC_YAWRAUTO_MAX), as the step's velocity is capped at speed_max_m_s; the setpoint says
// when it was (yaw_rate_limited), and the ramp follows the capped rate.
//
// Geofence (fence_radius_m > 0; ArduPilot's FENCE_RADIUS, PX4's GF_MAX_HOR_DIST): a circle around
// the home position (set_home(), the arming point) on the vehicle's own estimate. In the last
// kFenceBandM inside it (half the radius, for a fence under 10 m) no setpoint moves the vehicle
// further out; a network step that points out (within kFenceTurnConeRad of straight out) starts a
// turn back: the vehicle stops and yaws towards home until it faces within kFenceTurnDoneRad of it,
// so the camera sees the inside and the network flies on from there. A step more along the fence
// than out of it only loses its outward part: the vehicle slides along the fence, its nose (and the
// camera) along the slide. (Turning such steps back too let a network that wanted to go 80 degrees
// off straight out lock with the fence for minutes, 68 turns in one forest flight: turned back, it
// turned right again, stepped, and was turned back.) A step shorter than kMinBearingStepM (the
// network stopping to turn on the spot) has no direction and starts no turn; its outward part is
// still cut, and the vehicle yaws as the network says. (Counting such steps let the fence and a
// network turning on the spot lock each other at 30 degrees off home, a turn a second.) Outside the
// circle (the estimate drifted, or a gust) any outward step starts the turn, and the turn also
// flies inwards at the speed limit.
#pragma once

#include <array>
#include <cmath>
#include <cstddef>
#include <cstdint>

#include "firmware/base/base.hpp"
#include "firmware/math/math.hpp"

namespace canopy::autonomy {

using math::Vec3;

inline constexpr std::size_t kNetworkOutputs = 7;   // x, y, z, qw, qx, qy, qz
using NetworkValues = std::array<float, kNetworkOutputs>;

// Why an output was not used (or why the vehicle holds). Counted per kind.
enum class Reason : uint8_t {
  kNone = 0,
  kNoOutput,        // nothing accepted yet (or reset)
  kNotFinite,       // a NaN or Inf among the seven values
  kWaypointRange,   // |(x, y, z)| beyond waypoint_max_m
  kQuatNorm,        // | |q| - 1 | beyond quat_norm_tolerance
  kStale,           // the last accepted output is older than max_age_us
  kFromFuture,      // timestamp after "now": a clock mix-up, never trusted
  kNoEstimate,      // the vehicle's own position/height estimate is not valid
};
inline constexpr std::size_t kReasonCount = 8;
inline const char* to_string(Reason r) {
  switch (r) {
    case Reason::kNone: return "ok";
    case Reason::kNoOutput: return "no network output yet";
    case Reason::kNotFinite: return "output not finite (NaN/Inf)";
    case Reason::kWaypointRange: return "waypoint beyond range limit";
    case Reason::kQuatNorm: return "quaternion norm far from 1";
    case Reason::kStale: return "output stale";
    case Reason::kFromFuture: return "output timestamp in the future";
    case Reason::kNoEstimate: return "no position estimate";
  }
  return "?";
}

// Where the altitude band changed the commanded height.
enum class BandLimit : uint8_t { kNone, kFloor, kCeiling };
inline const char* to_string(BandLimit b) {
  switch (b) {
    case BandLimit::kNone: return "none";
    case BandLimit::kFloor: return "floor";
    case BandLimit::kCeiling: return "ceiling";
  }
  return "?";
}

// What the geofence did to the setpoint.
enum class FenceAction : uint8_t { kNone, kLimited, kTurning };
inline const char* to_string(FenceAction f) {
  switch (f) {
    case FenceAction::kNone: return "none";
    case FenceAction::kLimited: return "limited";   // outward velocity removed
    case FenceAction::kTurning: return "turning";   // stopped, yawing towards home
  }
  return "?";
}

enum class WaypointFrame : uint8_t { kWorldNed, kHeading };
enum class YawSource : uint8_t { kQuaternion, kBearing };

// Defaults: the paper flies at about 1 m/s under the canopy; labels are one frame (20 fps) apart.
inline constexpr float kDefaultSpeedMaxMS = 1.0f;
inline constexpr float kDefaultWaypointMaxM = 3.0f;     // one frame step is centimetres
inline constexpr float kDefaultQuatNormTolerance = 0.2f;
inline constexpr uint64_t kDefaultMaxAgeUs = 300'000;   // 3 network periods at 10 Hz
inline constexpr float kDefaultStepPeriodS = 0.05f;     // label step (k -> k+1) at 20 fps
// Height band above ground: over the undergrowth and rocks, under the pines' lowest branches
// (docs/evaluation.md section 6). The firmware's auto_h_min / auto_h_max default to these.
inline constexpr float kDefaultHeightMinM = 3.0f;
inline constexpr float kDefaultHeightMaxM = 5.0f;
inline constexpr float kMinBearingStepM = 0.01f;        // below this the bearing is noise
inline constexpr float kMaxSpeedLimitMS = 10.0f;
// Turn-rate cap: PX4's auto-mode default (MPC_YAWRAUTO_MAX 45 deg/s), above the expert's 35 deg/s
// turn on the spot, so at the labels' pace only the network's own overshoots are cut.
inline constexpr float kDefaultYawRateMaxDegS = 45.0f;
inline constexpr float kMaxYawRateLimitDegS = 360.0f;
inline constexpr float kDefaultYawRateMaxRadS =
    static_cast<float>(kDefaultYawRateMaxDegS * math::kPi / 180.0);
inline constexpr float kMaxYawRateLimitRadS = static_cast<float>(kMaxYawRateLimitDegS * math::kPi / 180.0);
inline constexpr float kMaxWaypointLimitM = 100.0f;
inline constexpr float kFenceBandM = 5.0f;               // the band inside the fence that acts
inline constexpr float kMaxFenceRadiusM = 10'000.0f;
inline constexpr float kFenceTurnDoneRad = static_cast<float>(30.0 * math::kPi / 180.0);
inline constexpr float kFenceTurnConeRad = static_cast<float>(45.0 * math::kPi / 180.0);

struct GuidanceConfig {
  float speed_max_m_s = kDefaultSpeedMaxMS;       // |velocity setpoint| never exceeds this
  float yaw_rate_max_rad_s = kDefaultYawRateMaxRadS;   // |turn-rate feed-forward| never exceeds this
  float waypoint_max_m = kDefaultWaypointMaxM;    // reject |(x,y,z)| above this
  float quat_norm_tolerance = kDefaultQuatNormTolerance;
  uint64_t max_age_us = kDefaultMaxAgeUs;         // hold once the last output is older
  float step_period_s = kDefaultStepPeriodS;      // offset / period = velocity before limiting
  float height_min_m = kDefaultHeightMinM;        // altitude band, height above ground
  float height_max_m = kDefaultHeightMaxM;
  WaypointFrame frame = WaypointFrame::kWorldNed;
  YawSource yaw_source = YawSource::kQuaternion;
  float fence_radius_m = 0.0f;                    // 0: no geofence
};

enum class ConfigError : uint8_t {
  kNone,
  kNonFinite,
  kSpeedLimit,      // speed_max_m_s outside (0, kMaxSpeedLimitMS]
  kYawRateLimit,    // yaw_rate_max_rad_s outside (0, kMaxYawRateLimitRadS]
  kWaypointLimit,   // waypoint_max_m outside (0, kMaxWaypointLimitM]
  kQuatTolerance,   // outside (0, 1)
  kMaxAge,          // 0
  kStepPeriod,      // <= 0
  kHeightBand,      // min < 0 or max <= min
  kFenceRadius,     // outside [0, kMaxFenceRadiusM] (0: off)
};
inline const char* to_string(ConfigError e) {
  switch (e) {
    case ConfigError::kNone: return "ok";
    case ConfigError::kNonFinite: return "non-finite value";
    case ConfigError::kSpeedLimit: return "speed limit outside (0, 10] m/s";
    case ConfigError::kYawRateLimit: return "turn-rate limit outside (0, 360] deg/s";
    case ConfigError::kWaypointLimit: return "waypoint limit outside (0, 100] m";
    case ConfigError::kQuatTolerance: return "quaternion norm tolerance outside (0, 1)";
    case ConfigError::kMaxAge: return "max output age is zero";
    case ConfigError::kStepPeriod: return "step period not positive";
    case ConfigError::kHeightBand: return "height band empty or below ground";
    case ConfigError::kFenceRadius: return "fence radius outside [0, 10000] m (0: off)";
  }
  return "?";
}

// The vehicle's own estimate (never simulator truth).
struct VehicleState {
  Vec3<float> position_ned_m = Vec3<float>::Zero();
  float height_agl_m = 0.0f;
  float yaw_rad = 0.0f;
  bool valid = false;   // xy position and height both valid
};

struct Setpoint {
  bool hold = true;                 // true: keep position_ned_m, zero velocity
  Reason reason = Reason::kNoOutput;   // why holding (kNone when following)
  Vec3<float> position_ned_m = Vec3<float>::Zero();
  Vec3<float> velocity_ned_m_s = Vec3<float>::Zero();   // feed-forward, |v| <= speed_max
  float yaw_rad = 0.0f;
  float yaw_rate_rad_s = 0.0f;      // feed-forward: the network's turn rate (0 when holding)
  float height_sp_m = 0.0f;         // commanded height above ground, inside the band
  BandLimit band = BandLimit::kNone;   // the band changed the commanded height
  bool speed_limited = false;       // the speed limit shortened the velocity
  bool yaw_rate_limited = false;    // the turn-rate limit cut the network's turn
  FenceAction fence = FenceAction::kNone;
  float home_distance_m = 0.0f;     // horizontal, from home, on the estimate
};

struct GuidanceCounters {
  std::array<SaturatingCounter, kReasonCount> rejected{};   // indexed by Reason
  SaturatingCounter accepted;
  SaturatingCounter band_limited;   // updates whose height the band changed
  SaturatingCounter fence_turns;    // turns back from the geofence started
  uint32_t count(Reason r) const { return rejected[static_cast<std::size_t>(r)].value; }
};

class Guidance {
 public:
  Guidance() { (void)configure(GuidanceConfig{}); }

  Status<ConfigError> configure(const GuidanceConfig& c) {
    const float f[] = {c.speed_max_m_s, c.yaw_rate_max_rad_s, c.waypoint_max_m, c.quat_norm_tolerance,
                       c.step_period_s, c.height_min_m, c.height_max_m, c.fence_radius_m};
    for (float v : f) {
      if (!std::isfinite(v)) return unexpected(ConfigError::kNonFinite);
    }
    if (!(c.speed_max_m_s > 0.0f) || c.speed_max_m_s > kMaxSpeedLimitMS)
      return unexpected(ConfigError::kSpeedLimit);
    if (!(c.yaw_rate_max_rad_s > 0.0f) || c.yaw_rate_max_rad_s > kMaxYawRateLimitRadS)
      return unexpected(ConfigError::kYawRateLimit);
    if (!(c.waypoint_max_m > 0.0f) || c.waypoint_max_m > kMaxWaypointLimitM)
      return unexpected(ConfigError::kWaypointLimit);
    if (!(c.quat_norm_tolerance > 0.0f) || !(c.quat_norm_tolerance < 1.0f))
      return unexpected(ConfigError::kQuatTolerance);
    if (c.max_age_us == 0) return unexpected(ConfigError::kMaxAge);
    if (!(c.step_period_s > 0.0f)) return unexpected(ConfigError::kStepPeriod);
    if (c.height_min_m < 0.0f || !(c.height_max_m > c.height_min_m))
      return unexpected(ConfigError::kHeightBand);
    if (c.fence_radius_m < 0.0f || c.fence_radius_m > kMaxFenceRadiusM)
      return unexpected(ConfigError::kFenceRadius);
    cfg_ = c;
    return {};
  }
  const GuidanceConfig& config() const { return cfg_; }

  // Forgets the last output (the next update holds with kNoOutput). Counters are kept.
  void reset() {
    have_output_ = false;
    holding_ = false;
    stale_counted_ = false;
    fence_turning_ = false;
  }

  // The geofence's centre (horizontal NED; the boards set it at arming). Default: the origin.
  void set_home(float north_m, float east_m) { home_ = {north_m, east_m}; }

  // One network result: the values and the capture time of the frame they came from, with the
  // vehicle's state at capture (the offset is relative to that pose). Returns kNone if accepted,
  // otherwise the reason it was rejected (counted); a rejection drops the previous output too,
  // so the vehicle holds instead of flying on an old waypoint.
  Reason submit(const NetworkValues& v, uint64_t timestamp_us, const VehicleState& at_capture) {
    const Reason r = validate(v, at_capture);
    if (r != Reason::kNone) {
      bump(r);
      have_output_ = false;
      last_reject_ = r;
      return r;
    }
    float dx = v[0], dy = v[1];
    if (cfg_.frame == WaypointFrame::kHeading) {
      const float cy = std::cos(at_capture.yaw_rad), sy = std::sin(at_capture.yaw_rad);
      dx = cy * v[0] - sy * v[1];
      dy = sy * v[0] + cy * v[1];
    }
    step_ned_ = Vec3<float>(dx, dy, v[2]);
    waypoint_ned_ = at_capture.position_ned_m + step_ned_;
    // Height at the waypoint: NED z is down, so height falls by the z offset.
    waypoint_height_m_ = at_capture.height_agl_m - v[2];
    // Relative attitude (heading frame: capture yaw removed): its yaw is the turn since the
    // capture.
    const float quat_yaw = cfg_.frame == WaypointFrame::kHeading ? math::wrap_pi(at_capture.yaw_rad + yaw_of(v))
                                                                  : yaw_of(v);
    // A step too short to give a bearing (stopping, turning on the spot) turns by the quaternion.
    const bool bearing = cfg_.yaw_source == YawSource::kBearing && step_ned_.head<2>().norm() >= kMinBearingStepM;
    capture_yaw_rad_ = at_capture.yaw_rad;
    yaw_rad_ = bearing ? std::atan2(step_ned_.y(), step_ned_.x()) : quat_yaw;
    // The quaternion's turn over one label period, as a rate (a bearing has none: it is a direction).
    const float rate = bearing ? 0.0f : math::wrap_pi(quat_yaw - at_capture.yaw_rad) / cfg_.step_period_s;
    turn_rate_rad_s_ = math::constrain(rate, -cfg_.yaw_rate_max_rad_s, cfg_.yaw_rate_max_rad_s);
    turn_limited_ = turn_rate_rad_s_ != rate;
    stamp_us_ = timestamp_us;
    have_output_ = true;
    stale_counted_ = false;
    counters_.accepted.bump();
    return Reason::kNone;
  }

  // Setpoint for now_us from the vehicle's current estimate.
  Setpoint update(uint64_t now_us, const VehicleState& now) {
    const float home_distance = (now.position_ned_m.head<2>() - home_).norm();
    Reason r = Reason::kNone;
    if (!now.valid) {
      r = Reason::kNoEstimate;
    } else if (!have_output_) {
      r = last_reject_;
    } else if (stamp_us_ > now_us) {
      r = Reason::kFromFuture;
    } else if (now_us - stamp_us_ > cfg_.max_age_us) {
      r = Reason::kStale;
    }
    if (r != Reason::kNone) {
      if ((r == Reason::kStale || r == Reason::kFromFuture) && !stale_counted_) {
        bump(r);   // once per output that went bad, not once per update
        stale_counted_ = true;
      }
      if (r == Reason::kNoEstimate && !holding_) bump(r);
      Setpoint held = hold(r, now);
      held.home_distance_m = home_distance;
      return held;
    }
    holding_ = false;
    Setpoint sp;
    sp.hold = false;
    sp.reason = Reason::kNone;
    sp.yaw_rad = yaw_rad_;
    if (turn_rate_rad_s_ != 0.0f) {
      // Where the turn has got to by now (fresh: the age is at most max_age_us).
      const float age_s = static_cast<float>(now_us - stamp_us_) * 1e-6f;
      sp.yaw_rad = math::wrap_pi(capture_yaw_rad_ + turn_rate_rad_s_ * age_s);
      sp.yaw_rate_rad_s = turn_rate_rad_s_;
      sp.yaw_rate_limited = turn_limited_;
    }

    // Velocity along the predicted step (offset per label period), limited to speed_max.
    Vec3<float> vel = step_ned_ / cfg_.step_period_s;

    // Altitude band (height above ground): the commanded height is the waypoint's, clamped.
    float h = waypoint_height_m_;
    sp.band = BandLimit::kNone;
    if (h < cfg_.height_min_m) {
      h = cfg_.height_min_m;
      sp.band = BandLimit::kFloor;
    } else if (h > cfg_.height_max_m) {
      h = cfg_.height_max_m;
      sp.band = BandLimit::kCeiling;
    }
    // The vehicle itself outside the band also counts as the band acting.
    if (now.height_agl_m < cfg_.height_min_m) sp.band = BandLimit::kFloor;
    if (now.height_agl_m > cfg_.height_max_m) sp.band = BandLimit::kCeiling;
    if (sp.band != BandLimit::kNone) {
      counters_.band_limited.bump();
      // No vertical feed-forward that pushes further out of the band (down is +z).
      if (sp.band == BandLimit::kFloor && vel.z() > 0.0f) vel.z() = 0.0f;
      if (sp.band == BandLimit::kCeiling && vel.z() < 0.0f) vel.z() = 0.0f;
    }
    sp.height_sp_m = h;

    const float speed = vel.norm();
    if (speed > cfg_.speed_max_m_s) {
      vel *= cfg_.speed_max_m_s / speed;
      sp.speed_limited = true;
    }
    sp.home_distance_m = home_distance;
    apply_fence(now, home_distance, vel, sp);
    sp.velocity_ned_m_s = vel;
    // Horizontal target moves with the vehicle (velocity-driven); vertical target is the
    // clamped height expressed in NED z.
    sp.position_ned_m = now.position_ned_m;
    sp.position_ned_m.z() = now.position_ned_m.z() + (now.height_agl_m - h);
    return sp;
  }

  const GuidanceCounters& counters() const { return counters_; }
  bool has_output() const { return have_output_; }
  const Vec3<float>& waypoint_ned() const { return waypoint_ned_; }

  // Yaw (ZYX) of a quaternion given as qw, qx, qy, qz in v[3..6]; sign-invariant.
  static float yaw_of(const NetworkValues& v) {
    const float w = v[3], x = v[4], y = v[5], z = v[6];
    // w^2 + x^2 - y^2 - z^2 == |q|^2 (1 - 2(y^2 + z^2)) for a unit q: scale-invariant form.
    return std::atan2(2.0f * (w * z + x * y), w * w + x * x - y * y - z * z);
  }

 private:
  Reason validate(const NetworkValues& v, const VehicleState& at) const {
    for (float f : v) {
      if (!std::isfinite(f)) return Reason::kNotFinite;
    }
    const float wn = std::sqrt(v[0] * v[0] + v[1] * v[1] + v[2] * v[2]);
    if (wn > cfg_.waypoint_max_m) return Reason::kWaypointRange;
    const float qn = std::sqrt(v[3] * v[3] + v[4] * v[4] + v[5] * v[5] + v[6] * v[6]);
    if (std::fabs(qn - 1.0f) > cfg_.quat_norm_tolerance) return Reason::kQuatNorm;
    if (!at.valid) return Reason::kNoEstimate;
    return Reason::kNone;
  }

  Setpoint hold(Reason r, const VehicleState& now) {
    if (!holding_) {
      holding_ = true;
      hold_pos_ = now.position_ned_m;
      hold_yaw_ = now.yaw_rad;
      hold_height_ = math::constrain(now.height_agl_m, cfg_.height_min_m, cfg_.height_max_m);
      hold_band_ = now.height_agl_m < cfg_.height_min_m   ? BandLimit::kFloor
                   : now.height_agl_m > cfg_.height_max_m ? BandLimit::kCeiling
                                                          : BandLimit::kNone;
      if (hold_band_ != BandLimit::kNone) {
        hold_pos_.z() = now.position_ned_m.z() + (now.height_agl_m - hold_height_);
        counters_.band_limited.bump();
      }
    }
    Setpoint sp;
    sp.hold = true;
    sp.reason = r;
    sp.position_ned_m = hold_pos_;
    sp.velocity_ned_m_s = Vec3<float>::Zero();
    sp.yaw_rad = hold_yaw_;
    sp.height_sp_m = hold_height_;
    sp.band = hold_band_;
    return sp;
  }

  void bump(Reason r) { counters_.rejected[static_cast<std::size_t>(r)].bump(); }

  // The fence chose the yaw: the network's turn (and its feed-forward) no longer applies.
  static void no_turn(Setpoint& sp) {
    sp.yaw_rate_rad_s = 0.0f;
    sp.yaw_rate_limited = false;
  }

  // The geofence on a following setpoint: vel (horizontal part) and sp.yaw_rad, sp.fence.
  void apply_fence(const VehicleState& now, float dist, Vec3<float>& vel, Setpoint& sp) {
    const float r = cfg_.fence_radius_m;
    const float band = std::fmin(kFenceBandM, 0.5f * r);
    if (r == 0.0f || dist < r - band || !(dist > 0.0f)) {
      fence_turning_ = false;
      return;
    }
    const math::Vec2<float> out = (now.position_ned_m.head<2>() - home_) / dist;   // unit, outwards
    const float outward = vel.head<2>().dot(out);
    const float home_bearing = std::atan2(-out.y(), -out.x());
    const bool facing_home = std::fabs(math::wrap_pi(now.yaw_rad - home_bearing)) < kFenceTurnDoneRad;
    const bool stepping = step_ned_.head<2>().norm() >= kMinBearingStepM;
    // In the band only a step pointing out starts a turn; beyond the circle any outward one does.
    const bool points_out = outward > std::cos(kFenceTurnConeRad) * vel.head<2>().norm();
    const bool flies_out = outward > 0.0f && (dist > r || (stepping && points_out));
    if (!fence_turning_ && flies_out && !facing_home) {
      fence_turning_ = true;
      counters_.fence_turns.bump();
    }
    if (fence_turning_) {
      if (facing_home) {
        fence_turning_ = false;   // facing inwards: the network flies on (outward part still cut)
      } else {
        sp.yaw_rad = home_bearing;
        no_turn(sp);
        const math::Vec2<float> in =
            dist > r ? math::Vec2<float>(-out * cfg_.speed_max_m_s) : math::Vec2<float>::Zero();
        vel.x() = in.x();
        vel.y() = in.y();
        sp.fence = FenceAction::kTurning;
        return;
      }
    }
    if (outward > 0.0f) {
      vel.x() -= outward * out.x();
      vel.y() -= outward * out.y();
      sp.fence = FenceAction::kLimited;
      // Sliding along the fence: the nose (and the camera) along the way it now goes.
      if (stepping && vel.head<2>().norm() * cfg_.step_period_s >= kMinBearingStepM) {
        sp.yaw_rad = std::atan2(vel.y(), vel.x());
        no_turn(sp);
      }
    }
  }

  GuidanceConfig cfg_{};
  GuidanceCounters counters_{};
  bool have_output_ = false;
  Reason last_reject_ = Reason::kNoOutput;
  bool stale_counted_ = false;
  Vec3<float> step_ned_ = Vec3<float>::Zero();
  Vec3<float> waypoint_ned_ = Vec3<float>::Zero();
  float waypoint_height_m_ = 0.0f;
  float yaw_rad_ = 0.0f;
  float capture_yaw_rad_ = 0.0f;
  float turn_rate_rad_s_ = 0.0f;
  bool turn_limited_ = false;
  uint64_t stamp_us_ = 0;
  bool holding_ = false;
  Vec3<float> hold_pos_ = Vec3<float>::Zero();
  float hold_yaw_ = 0.0f;
  float hold_height_ = 0.0f;
  BandLimit hold_band_ = BandLimit::kNone;
  math::Vec2<float> home_ = math::Vec2<float>::Zero();
  bool fence_turning_ = false;
};

}  // namespace canopy::autonomy

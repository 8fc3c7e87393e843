// The evaluation's safety pilot: interventions and the return to a safe pose (see sim.hpp).
#include <algorithm>
#include <cmath>

#include "sitl/sim/sim.hpp"

namespace canopy::sitl {
namespace {

constexpr double kPi = 3.14159265358979323846;
constexpr double kDeg = kPi / 180.0;
constexpr uint64_t kTrackPeriodUs = 100'000;     // track sampled at 10 Hz
// How far back the pilot may look: 60 s of the network's flying (not wall-clock age, so a
// streak of trips can walk back along the way in without it aging out under the pilot).
constexpr std::size_t kTrackKeepPoints = 600;
constexpr double kToCentreHalfAngleRad = 60.0 * kDeg;
constexpr double kTurnGainPerRad = 1.0;          // yaw stick per radian of heading error
constexpr double kTurnStickMax = 0.5;
constexpr double kStillRateRadS = 10.0 * kDeg;   // turn complete: within tolerance and this slow
constexpr uint64_t kWithinHoldUs = 500'000;
constexpr double kHeadingTie = 0.05;             // m: free lengths this close rank equal
constexpr double kFallbackAglM = 1.5;            // no safe point kept: the spawn at this height
constexpr double kRepeatRadiusM = 3.0;           // a trip this close to the last one repeats it
constexpr double kTripBearingMinM = 0.5;         // a trip closer than this has no direction

double wrap_pi(double a) {
  while (a > kPi) a -= 2.0 * kPi;
  while (a < -kPi) a += 2.0 * kPi;
  return a;
}

double yaw_of(const Eigen::Quaterniond& q) {
  const Eigen::Vector3d f = q * Eigen::Vector3d(1, 0, 0);
  return std::atan2(f.y(), f.x());
}

// Distance along the horizontal unit direction (dn, de) from (n, e) at altitude alt (m, up)
// until the vehicle's disc touches one of the world's collision cylinders that reach above
// alt; `limit` when none does within it.
double cylinder_free_distance(const World& w, double n, double e, double alt, double dn, double de, double limit) {
  double best = limit;
  for (const Cylinder& c : w.trunks()) {
    if (c.height_m < alt) continue;
    const double r = c.radius_m + World::kVehicleRadiusM;
    const double rn = c.north_m - n, re = c.east_m - e;
    const double along = rn * dn + re * de;
    if (along < -r || along - r > best) continue;
    const double perp2 = rn * rn + re * re - along * along;
    if (perp2 >= r * r) continue;
    best = std::min(best, std::max(0.0, along - std::sqrt(r * r - perp2)));
  }
  return best;
}

}  // namespace

const char* intervention_kind_name(InterventionKind k) {
  switch (k) {
    case InterventionKind::kCollision: return "collision";
    case InterventionKind::kDepthBox: return "depth_box";
    case InterventionKind::kGeofence: return "geofence";
  }
  return "?";
}

InterventionPilot::InterventionPilot(const SimWorld& world, const InterventionConfig& config)
    : world_(world), config_(config) {}

bool InterventionPilot::safe(const Eigen::Vector3d& p_sim) const {
  const env::Environment* e = world_.environment.get();
  if (e == nullptr) return true;
  const Eigen::Vector3d p = world_.to_env(p_sim);
  const double lim = e->fence_half_size_m() - config_.fence_margin_m;
  if (std::abs(p.x()) > lim || std::abs(p.y()) > lim) return false;
  if (-p.z() - e->ground_height(p.x(), p.y()) < config_.min_agl_m) return false;
  if (world_.world.clearance(p_sim) < config_.safe_clearance_m - World::kVehicleRadiusM) return false;
  return e->clearance(p, config_.safe_clearance_m + 1.0) >= config_.safe_clearance_m;
}

std::optional<InterventionKind> InterventionPilot::check(const RigidState& s, double* depth_m,
                                                         const char** seen) const {
  const env::Environment* e = world_.environment.get();
  if (e == nullptr) return std::nullopt;
  const Eigen::Vector3d p = world_.to_env(s.position_ned);
  env::Hit nearest;
  nearest.primitive = -2;   // stays so when the box is free
  const double d = e->depth_box_distance(p, s.attitude, config_.box, &nearest);
  if (depth_m != nullptr) *depth_m = d;
  if (seen != nullptr) *seen = nearest.primitive == -2 ? "none" : e->hit_name(nearest);
  if (!e->inside_fence(p.x(), p.y())) return InterventionKind::kGeofence;
  if (d < config_.depth_box_m) return InterventionKind::kDepthBox;
  return std::nullopt;
}

double InterventionPilot::freest_heading(const Eigen::Vector3d& p_sim, double current_yaw, bool toward_centre,
                                         const Eigen::Vector3d* trip_sim) const {
  const env::Environment* e = world_.environment.get();
  if (e == nullptr) return current_yaw;
  const Eigen::Vector3d p = world_.to_env(p_sim);
  const double centre = std::atan2(-p.y(), -p.x());
  env::DepthBox probe = config_.box;
  probe.length_m = config_.heading_probe_m;
  probe.half_width_m = config_.heading_probe_half_width_m;   // near misses count as blocked
  // Where it tripped, seen from here: after a walk back it can lie well off the old heading.
  const bool avoid_trip = trip_sim != nullptr && (*trip_sim - p_sim).head<2>().norm() > kTripBearingMinM;
  const double trip_bearing = avoid_trip ? std::atan2(trip_sim->y() - p_sim.y(), trip_sim->x() - p_sim.x()) : 0.0;
  double best_yaw = current_yaw, best_free = -1.0, best_turn = 1e9;
  for (int k = 0; k < config_.headings; ++k) {
    const double yaw = wrap_pi(2.0 * kPi * k / config_.headings);
    if (toward_centre && std::abs(wrap_pi(yaw - centre)) > kToCentreHalfAngleRad) continue;
    // What the camera's depth box sees, and the simulator's collision geometry (bounding
    // cylinders of bushes and rocks reach wider than their shapes).
    const double seen = e->depth_box_distance(p, Eigen::Quaterniond(Eigen::AngleAxisd(yaw, Eigen::Vector3d::UnitZ())), probe);
    double free = cylinder_free_distance(world_.world, p_sim.x(), p_sim.y(), -p_sim.z(), std::cos(yaw),
                                               std::sin(yaw), seen);
    const double turn = std::abs(wrap_pi(yaw - current_yaw));
    // A pilot turns away from what made them take over: the old heading and the direction to
    // where it tripped (within the avoid angle) rank as barely free, so they are kept only when
    // nothing else has more room.
    const double avoid = config_.avoid_half_angle_deg * kDeg;
    const bool towards_trip = avoid_trip && std::abs(wrap_pi(yaw - trip_bearing)) < avoid;
    if (!toward_centre && (turn < avoid || towards_trip)) free = std::min(free, config_.depth_box_m);
    if (free > best_free + kHeadingTie || (free > best_free - kHeadingTie && turn < best_turn)) {
      best_yaw = yaw;
      best_free = std::max(best_free, free);
      best_turn = turn;
    }
  }
  return best_yaw;
}

Eigen::Vector3d InterventionPilot::choose_safe_point(uint64_t now_us, const Eigen::Vector3d& from,
                                                     const char** safe_from) {
  const auto backoff_us = static_cast<uint64_t>(config_.backoff_s * 1e6);
  return_path_.clear();
  return_next_ = 0;
  // Takes track point i: the track after it is the way back, and is dropped (the pilot undid
  // that part).
  auto take = [&](std::size_t i) {
    return_path_.push_back(from);
    for (std::size_t j = track_.size(); j-- > i;) return_path_.push_back(track_[j].position_ned);
    const Eigen::Vector3d p = track_[i].position_ned;
    last_safe_time_us_ = track_[i].time_us;
    last_safe_on_track_ = true;
    track_.resize(i + 1);
    return p;
  };
  // Newest first: the first safe point at least backoff_s old; after a trip near the previous
  // one (the network flew back into the same spot) at least backoff_s older than the previous
  // safe point, so each repeat walks a further backoff_s back along the track.
  const bool walk_on = repeats_ > 0 && last_safe_on_track_;
  for (std::size_t i = track_.size(); i-- > 0;) {
    if (track_[i].time_us + backoff_us > (walk_on ? last_safe_time_us_ : now_us)) continue;
    if (!safe(track_[i].position_ned)) continue;
    *safe_from = "track";
    return take(i);
  }
  // None that old (a trip in the first backoff_s, or a streak that has walked back past the
  // track kept): the oldest safe point kept, the farthest back along the way in.
  for (std::size_t i = 0; i < track_.size(); ++i) {
    if (!safe(track_[i].position_ned)) continue;
    *safe_from = "oldest";
    return take(i);
  }
  track_.clear();
  last_safe_on_track_ = false;
  *safe_from = "spawn";
  const Eigen::Vector3d spawn = world_.spawn_ned;
  return {spawn.x(), spawn.y(), spawn.z() - kFallbackAglM};
}

std::optional<InterventionPilot::Placement> InterventionPilot::update(const RigidState& s, bool autonomous,
                                                                      const std::optional<CollisionEvent>& collision) {
  const uint64_t t = s.time_us;
  if (phase_ == Phase::kReturning) {
    Intervention& ev = events_.back();
    const double limit = config_.return_timeout_base_s + config_.return_timeout_per_m_s * ev.return_m;
    if (static_cast<double>(t - phase_start_us_) * 1e-6 <= limit) return std::nullopt;
    ev.flown_back = false;   // stuck on the way: carried the rest
    ev.return_s = static_cast<double>(t - phase_start_us_) * 1e-6;
    phase_ = Phase::kTurning;
    phase_start_us_ = t;
    return Placement{ev.safe_ned, s.attitude};
  }
  if (phase_ != Phase::kIdle || !autonomous) return std::nullopt;
  std::optional<InterventionKind> kind;
  double depth = config_.box.length_m;
  const char* seen = "none";
  if (collision) kind = InterventionKind::kCollision;
  if (!kind && t >= next_check_us_) {
    next_check_us_ = t + config_.check_period_us;
    kind = check(s, &depth, &seen);
  }
  if (!kind) {
    if (t >= next_track_us_) {
      next_track_us_ = t + kTrackPeriodUs;
      track_.push_back({t, s.position_ned});
      while (track_.size() > kTrackKeepPoints) track_.pop_front();
    }
    return std::nullopt;
  }
  if (!events_.empty() && (events_.back().position_ned - s.position_ned).norm() < kRepeatRadiusM) {
    ++repeats_;
  } else {
    repeats_ = 0;
  }
  Intervention ev;
  ev.time_us = t;
  ev.kind = *kind;
  ev.position_ned = s.position_ned;
  ev.depth_m = depth;
  ev.obstacle = collision ? collision->obstacle : -1;
  ev.seen = seen;
  ev.safe_ned = choose_safe_point(t, s.position_ned, &ev.safe_from);
  for (std::size_t i = 1; i < return_path_.size(); ++i) ev.return_m += (return_path_[i] - return_path_[i - 1]).norm();
  ev.heading_rad = freest_heading(ev.safe_ned, yaw_of(s.attitude), *kind == InterventionKind::kGeofence, &ev.position_ned);
  ev.flown_back = *kind != InterventionKind::kCollision && !return_path_.empty();
  events_.push_back(ev);
  phase_start_us_ = t;
  within_ = false;
  next_track_us_ = t;
  if (ev.flown_back) {
    phase_ = Phase::kReturning;
    return std::nullopt;
  }
  phase_ = Phase::kTurning;
  return Placement{ev.safe_ned, s.attitude};
}

void InterventionPilot::fly_back(const RigidState& s, Intervention& ev, Sticks& sticks) {
  const auto xy = [](const Eigen::Vector3d& p) { return Eigen::Vector2d(p.x(), p.y()); };
  const Eigen::Vector2d here = xy(s.position_ned);
  const std::size_t last = return_path_.size() - 1;
  while (return_next_ < last && (xy(return_path_[return_next_]) - here).norm() < config_.return_carrot_m) ++return_next_;
  const Eigen::Vector2d err = xy(return_path_[return_next_]) - here;
  // Sticks in the heading frame (stick forward = nose down = -pitch), as a pilot behind it.
  const double yaw = yaw_of(s.attitude);
  const double c = std::cos(yaw), sn = std::sin(yaw);
  Eigen::Vector2d stick(c * err.x() + sn * err.y(), -sn * err.x() + c * err.y());
  stick *= config_.return_stick_per_m;
  if (stick.norm() > config_.return_stick_max) stick *= config_.return_stick_max / stick.norm();
  sticks.pitch = -stick.x();
  sticks.roll = stick.y();
  sticks.yaw = 0.0;
  const bool still = xy(s.velocity_ned).norm() < config_.return_still_m_s;
  if (return_next_ == last && err.norm() < config_.return_arrived_m && still) {
    ev.return_s = static_cast<double>(s.time_us - phase_start_us_) * 1e-6;
    phase_ = Phase::kTurning;
    phase_start_us_ = s.time_us;
  }
}

bool InterventionPilot::override_sticks(const RigidState& s, Sticks& sticks) {
  if (phase_ == Phase::kIdle) return false;
  const uint64_t t = s.time_us;
  Intervention& ev = events_.back();
  sticks.mode = FlightMode::kPosHold;
  sticks.roll = sticks.pitch = 0.0;
  sticks.throttle = 0.5;   // centre: hold altitude
  if (phase_ == Phase::kReturning) {
    fly_back(s, ev, sticks);
    return true;
  }
  if (phase_ == Phase::kTurning) {
    const double err = wrap_pi(ev.heading_rad - yaw_of(s.attitude));
    sticks.yaw = std::clamp(kTurnGainPerRad * err, -kTurnStickMax, kTurnStickMax);
    const bool in = std::abs(err) < config_.turn_tolerance_deg * kDeg && std::abs(s.angular_velocity_body.z()) < kStillRateRadS;
    if (in && !within_) within_since_us_ = t;
    within_ = in;
    const bool timed_out = static_cast<double>(t - phase_start_us_) * 1e-6 > config_.turn_timeout_s;
    if ((in && t - within_since_us_ >= kWithinHoldUs) || timed_out) {
      phase_ = Phase::kSettling;
      phase_start_us_ = t;
    }
    return true;
  }
  sticks.yaw = 0.0;
  if (static_cast<double>(t - phase_start_us_) * 1e-6 >= config_.settle_s) {
    phase_ = Phase::kIdle;
    ev.turn_s = static_cast<double>(t - ev.time_us) * 1e-6;
    next_check_us_ = t;
    next_track_us_ = t;
    return false;
  }
  return true;
}

}  // namespace canopy::sitl

// Mission script parser and scripted pilot (see mission.hpp).
#include "sitl/mission/mission.hpp"

#include <algorithm>
#include <cmath>
#include <sstream>

namespace canopy::sitl {
namespace {

constexpr double kPi = 3.14159265358979323846;
constexpr double kDeg = kPi / 180.0;
constexpr double kCentre = 0.5;
constexpr double kAltModeClimbStick = 0.35;    // stick above centre at most while climbing
constexpr double kAltGainStickPerM = 0.3;
constexpr double kAltDeadbandEdge = 0.07;       // thr_deadband 0.1 on the -1..1 stick = 0.05
constexpr double kAltToleranceM = 0.04;
constexpr double kArrivedM = 0.3;
constexpr double kModeSettleS = 0.1;
constexpr double kYawStick = 0.6;
constexpr double kRateMaxYawDegS = 200.0;       // firmware defaults (params rate_max_yaw, rate_expo)
constexpr double kRateExpo = 0.3;
constexpr double kSettleBand = 0.05;            // 5 % of the step
constexpr double kMoveGainStickPerM = 0.35;
constexpr double kMoveMaxStick = 0.6;
constexpr double kLandStickAlt = 0.2;
constexpr double kLandTimeoutS = 30.0;
constexpr double kTakeoffBaseTimeoutS = 10.0;     // takeoff gives up after this plus
constexpr double kTakeoffMinClimbMS = 0.25;       // the climb at this rate (at most kStepTimeoutS)
constexpr double kDisarmTimeoutS = 10.0;
constexpr double kLevelSettleS = 1.0;
constexpr double kArmRetryPeriodS = 1.5;
constexpr double kArmSwitchLowS = 0.3;

double sec(uint64_t us) { return static_cast<double>(us) * 1e-6; }
double wrap_pi(double a) {
  while (a > kPi) a -= 2 * kPi;
  while (a < -kPi) a += 2 * kPi;
  return a;
}

struct OpSpec {
  const char* name;
  Op op;
  int args;
};
constexpr OpSpec kOps[] = {
    {"arm", Op::kArm, 0},       {"disarm", Op::kDisarm, 0}, {"mode", Op::kMode, 1},
    {"throttle", Op::kThrottle, 1}, {"sticks", Op::kSticks, 4}, {"takeoff", Op::kTakeoff, 1},
    {"hold", Op::kHold, 1},     {"wait", Op::kWait, 1},     {"roll", Op::kRoll, 1},
    {"pitch", Op::kPitch, 1},   {"yaw", Op::kYaw, 1},       {"move", Op::kMove, 2},
    {"land", Op::kLand, 0},
};

}  // namespace

const char* mode_name(FlightMode m) {
  switch (m) {
    case FlightMode::kRate: return "rate";
    case FlightMode::kAngle: return "angle";
    case FlightMode::kAltHold: return "althold";
    case FlightMode::kPosHold: return "poshold";
    case FlightMode::kAuto: return "auto";
  }
  return "?";
}

std::optional<FlightMode> parse_mode(const std::string& s) {
  for (FlightMode m : {FlightMode::kRate, FlightMode::kAngle, FlightMode::kAltHold,
                       FlightMode::kPosHold, FlightMode::kAuto}) {
    if (s == mode_name(m)) return m;
  }
  return std::nullopt;
}

const char* op_name(Op op) {
  for (const OpSpec& o : kOps)
    if (o.op == op) return o.name;
  return "?";
}

std::array<uint16_t, 6> rc_channels(const Sticks& s) {
  auto centred = [](double v) { return static_cast<uint16_t>(std::lround(1500.0 + 500.0 * std::clamp(v, -1.0, 1.0))); };
  static constexpr uint16_t kModeUs[] = {1000, 1250, 1500, 1750, 2000};
  return {centred(s.roll), centred(s.pitch),
          static_cast<uint16_t>(std::lround(1000.0 + 1000.0 * std::clamp(s.throttle, 0.0, 1.0))),
          centred(s.yaw), static_cast<uint16_t>(s.arm ? 2000 : 1000),
          kModeUs[static_cast<int>(s.mode)]};
}

Eigen::Vector3d euler_zyx(const Eigen::Quaterniond& q) {
  const double w = q.w(), x = q.x(), y = q.y(), z = q.z();
  const double roll = std::atan2(2 * (w * x + y * z), 1 - 2 * (x * x + y * y));
  const double pitch = std::asin(std::clamp(2 * (w * y - z * x), -1.0, 1.0));
  const double yaw = std::atan2(2 * (w * z + x * y), 1 - 2 * (y * y + z * z));
  return {roll, pitch, yaw};
}

MissionParse parse_mission(const std::string& text) {
  MissionParse out;
  std::istringstream in(text);
  std::string raw;
  int line_no = 0;
  while (std::getline(in, raw)) {
    ++line_no;
    std::string line = raw.substr(0, raw.find('#'));
    std::istringstream words(line);
    std::vector<std::string> w;
    for (std::string t; words >> t;) w.push_back(t);
    if (w.empty()) continue;
    std::string trimmed;
    for (const auto& t : w) trimmed += (trimmed.empty() ? "" : " ") + t;
    auto fail = [&](const std::string& why) {
      out.error = "line " + std::to_string(line_no) + ": '" + trimmed + "': " + why;
      out.steps.clear();
      return out;
    };
    const OpSpec* spec = nullptr;
    for (const OpSpec& o : kOps)
      if (w[0] == o.name) spec = &o;
    if (!spec) return fail("unknown command '" + w[0] + "'");
    if (static_cast<int>(w.size()) - 1 != spec->args)
      return fail("takes " + std::to_string(spec->args) + " argument(s), got " + std::to_string(w.size() - 1));
    MissionStep st;
    st.op = spec->op;
    st.line = line_no;
    st.text = trimmed;
    if (spec->op == Op::kMode) {
      const auto m = parse_mode(w[1]);
      if (!m) return fail("unknown mode '" + w[1] + "' (rate, angle, althold, poshold, auto)");
      st.mode = *m;
    } else {
      for (int i = 0; i < spec->args; ++i) {
        char* end = nullptr;
        const double v = std::strtod(w[i + 1].c_str(), &end);
        if (end == w[i + 1].c_str() || *end != '\0' || !std::isfinite(v))
          return fail("argument " + std::to_string(i + 1) + " '" + w[i + 1] + "' is not a number");
        st.arg[i] = v;
      }
      auto range = [&](int i, double lo, double hi, const char* what) -> bool {
        return st.arg[i] >= lo && st.arg[i] <= hi ? true : (fail(std::string(what)), false);
      };
      bool ok = true;
      switch (spec->op) {
        case Op::kThrottle: ok = range(0, 0, 1, "throttle must be in 0..1"); break;
        case Op::kSticks:
          ok = range(0, -1, 1, "roll stick must be in -1..1") && range(1, -1, 1, "pitch stick must be in -1..1") &&
               range(2, -1, 1, "yaw stick must be in -1..1") && range(3, 0, 1, "throttle must be in 0..1");
          break;
        case Op::kTakeoff: ok = range(0, 0.3, 50, "takeoff height must be in 0.3..50 m"); break;
        case Op::kHold:
        case Op::kWait: ok = range(0, 0, 3600, "duration must be in 0..3600 s"); break;
        case Op::kRoll:
        case Op::kPitch: ok = range(0, -MissionRunner::kAngleMaxDeg, MissionRunner::kAngleMaxDeg, "angle must be within +-30 deg (angle_max)"); break;
        case Op::kYaw: ok = range(0, -180, 180, "turn must be within +-180 deg"); break;
        case Op::kMove: ok = range(0, -500, 500, "north offset must be within +-500 m") && range(1, -500, 500, "east offset must be within +-500 m"); break;
        default: break;
      }
      if (!ok) return out;
    }
    out.steps.push_back(st);
  }
  if (out.steps.empty() && out.error.empty()) out.error = "line 0: the script has no commands";
  return out;
}

void MissionRunner::begin(const RigidState& s) {
  cur_ = StepReport{};
  cur_.step = steps_[index_];
  cur_.start_us = s.time_us;
  start_pos_ = s.position_ned;
  const Eigen::Vector3d e = euler_zyx(s.attitude);
  const Op op = cur_.step.op;
  start_angle_ = op == Op::kRoll ? e.x() : op == Op::kPitch ? e.y() : e.z();
  peak_ = 0.0;
  t10_ = t90_ = -1.0;
  last_outside_ = 0.0;
  touchdown_us_ = 0;
  released_ = false;
  yaw_sp_turned_ = 0.0;
  started_ = true;
}

void MissionRunner::finish(const RigidState& s, bool completed) {
  cur_.end_us = s.time_us;
  cur_.completed = completed;
  reports_.push_back(cur_);
  ++index_;
  started_ = false;
}

const Sticks& MissionRunner::update(const RigidState& s, bool motors_running) {
  // Bounded: a step that finishes instantly lets the next begin in the same call.
  for (int guard = 0; guard < 64 && !done(); ++guard) {
    if (!started_) begin(s);
    if (!run_step(s, motors_running)) break;
  }
  return sticks_;
}

bool MissionRunner::run_step(const RigidState& s, bool motors) {
  const MissionStep& st = cur_.step;
  const double t = sec(s.time_us - cur_.start_us);
  const double alt = -s.position_ned.z();
  const double vz = s.velocity_ned.z();
  const Eigen::Vector3d e = euler_zyx(s.attitude);
  auto alt_hold_stick = [&](double target) {
    if (alt_mode()) {
      // Out of the firmware's throttle deadband whenever there is an error worth correcting.
      const double err = target - alt;
      if (std::abs(err) < kAltToleranceM) return kCentre;
      return kCentre + std::copysign(std::min(kAltModeClimbStick, kAltDeadbandEdge + kAltGainStickPerM * std::abs(err)), err);
    }
    // Manual modes: the script pilot closes the altitude loop on throttle.
    hover_throttle_ = std::clamp(hover_throttle_ + 0.0002 * (target - alt), 0.3, 0.8);
    return std::clamp(hover_throttle_ + 0.25 * (target - alt) + 0.15 * vz, 0.0, 1.0);
  };
  auto centre_attitude = [&] { sticks_.roll = sticks_.pitch = sticks_.yaw = 0.0; };
  auto done_if = [&](bool ok, double timeout) {
    if (ok) {
      finish(s, true);
      return true;
    }
    if (t > timeout) {
      finish(s, false);
      return true;
    }
    return false;
  };
  const double target_alt = cur_.step.arg[0];
  switch (st.op) {
    case Op::kArm: {
      // Firmware arms on the switch's rising edge; if a pre-arm check (gyro calibration,
      // ...) refused it, put the switch down briefly and try again, as a pilot would.
      const double phase = std::fmod(t, kArmRetryPeriodS);
      sticks_.arm = motors || phase < kArmRetryPeriodS - kArmSwitchLowS;
      sticks_.throttle = 0.0;
      return done_if(motors && t >= kArmDelayS, 10.0);
    }
    case Op::kDisarm:
      sticks_.arm = false;
      return done_if(!motors && t >= kArmDelayS, 5.0);
    case Op::kMode:
      sticks_.mode = st.mode;
      return done_if(t >= kModeSettleS, 1.0);
    case Op::kThrottle:
      sticks_.throttle = st.arg[0];
      return done_if(true, 0);
    case Op::kSticks:
      sticks_.roll = st.arg[0];
      sticks_.pitch = st.arg[1];
      sticks_.yaw = st.arg[2];
      sticks_.throttle = st.arg[3];
      return done_if(true, 0);
    case Op::kTakeoff: {
      centre_attitude();
      sticks_.throttle = alt_hold_stick(target_alt);
      const bool there = std::abs(target_alt - alt) < 2 * kAltToleranceM && std::abs(vz) < 0.15;
      if (there && alt_mode()) sticks_.throttle = kCentre;
      // A vehicle that cannot climb (a brick) is given up on in proportion to the climb.
      const double timeout = std::min(kStepTimeoutS, kTakeoffBaseTimeoutS + std::abs(target_alt + start_pos_.z()) / kTakeoffMinClimbMS);
      return done_if(there, timeout);
    }
    case Op::kHold: {
      centre_attitude();
      if (alt_mode()) sticks_.throttle = kCentre;
      else sticks_.throttle = alt_hold_stick(-start_pos_.z());
      const Eigen::Vector2d d(s.position_ned.x() - start_pos_.x(), s.position_ned.y() - start_pos_.y());
      cur_.drift_m = std::max(cur_.drift_m, d.norm());
      cur_.alt_error_m = std::max(cur_.alt_error_m, std::abs(alt + start_pos_.z()));
      return done_if(t >= st.arg[0], st.arg[0] + 1.0);
    }
    case Op::kWait:
      return done_if(t >= st.arg[0], st.arg[0] + 1.0);
    case Op::kRoll:
    case Op::kPitch: {
      const double step = st.arg[0] * kDeg;
      const double stick = st.arg[0] / kAngleMaxDeg;
      if (!alt_mode()) sticks_.throttle = alt_hold_stick(-start_pos_.z()) / std::cos(std::abs(step));
      if (t < kStepHoldS) {
        (st.op == Op::kRoll ? sticks_.roll : sticks_.pitch) = stick;
        const double a = ((st.op == Op::kRoll ? e.x() : e.y()) - start_angle_) / step;  // fraction
        if (t10_ < 0 && a >= 0.1) t10_ = t;
        if (t90_ < 0 && a >= 0.9) t90_ = t;
        peak_ = std::max(peak_, a);
        cur_.rise_time_s = (t10_ >= 0 && t90_ >= 0) ? t90_ - t10_ : -1.0;
        cur_.overshoot_pct = std::max(0.0, (peak_ - 1.0) * 100.0);
        return false;
      }
      centre_attitude();
      return done_if(t >= kStepHoldS + kLevelSettleS, kStepHoldS + kLevelSettleS + 1.0);
    }
    case Op::kYaw: {
      const double step = st.arg[0] * kDeg;
      const double err = wrap_pi(start_angle_ + step - e.z());
      if (!alt_mode()) sticks_.throttle = alt_hold_stick(-start_pos_.z());
      // The firmware integrates the yaw stick into its heading setpoint (rate_max_yaw 200 deg/s,
      // rate_expo 0.3 by default): hold the stick until that setpoint has turned by the step,
      // so the firmware is asked for exactly this heading.
      if (!released_) {
        const double stick = step > 0 ? kYawStick : -kYawStick;
        sticks_.yaw = stick;
        yaw_sp_turned_ += kRateMaxYawDegS * kDeg * (kRateExpo * stick * stick * stick + (1 - kRateExpo) * stick) * 1e-3;
        if (std::abs(yaw_sp_turned_) >= std::abs(step)) released_ = true;
      } else {
        sticks_.yaw = 0.0;
      }
      const double frac = 1.0 - err / step;
      peak_ = std::max(peak_, frac);
      cur_.overshoot_pct = std::max(0.0, (peak_ - 1.0) * 100.0);
      if (std::abs(err) > kSettleBand * std::abs(step)) last_outside_ = t;
      cur_.settle_time_s = last_outside_;
      return done_if(t >= kStepHoldS + kLevelSettleS, kStepHoldS + kLevelSettleS + 1.0);
    }
    case Op::kMove: {
      const Eigen::Vector2d target(start_pos_.x() + st.arg[0], start_pos_.y() + st.arg[1]);
      const Eigen::Vector2d err(target.x() - s.position_ned.x(), target.y() - s.position_ned.y());
      const double c = std::cos(e.z()), sn = std::sin(e.z());
      const double fwd = c * err.x() + sn * err.y();
      const double right = -sn * err.x() + c * err.y();
      sticks_.pitch = -std::clamp(kMoveGainStickPerM * fwd, -kMoveMaxStick, kMoveMaxStick);
      sticks_.roll = std::clamp(kMoveGainStickPerM * right, -kMoveMaxStick, kMoveMaxStick);
      sticks_.yaw = 0.0;
      if (alt_mode()) sticks_.throttle = kCentre;
      else sticks_.throttle = alt_hold_stick(-start_pos_.z());
      const bool there = err.norm() < kArrivedM && Eigen::Vector2d(s.velocity_ned.x(), s.velocity_ned.y()).norm() < 0.3;
      if (there) centre_attitude();
      return done_if(there, kStepTimeoutS);
    }
    case Op::kLand: {
      centre_attitude();
      if (touchdown_us_ == 0) {
        if (alt_mode()) sticks_.throttle = kLandStickAlt;
        else sticks_.throttle = alt_hold_stick(std::max(-0.5, alt - 0.6));
        if (s.on_ground && std::abs(vz) < 0.3) touchdown_us_ = s.time_us;
        return done_if(false, kLandTimeoutS);
      }
      sticks_.throttle = 0.0;
      if (!motors) {
        cur_.disarm_time_s = sec(s.time_us - touchdown_us_);
        sticks_.arm = false;   // the pilot puts the switch down after the firmware disarmed
        return done_if(true, 0);
      }
      if (sec(s.time_us - touchdown_us_) > kDisarmTimeoutS) {
        sticks_.arm = false;
        finish(s, false);
        return true;
      }
      return false;
    }
  }
  return false;
}

}  // namespace canopy::sitl

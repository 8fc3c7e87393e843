// gcs: offboard setpoints (SET_POSITION_TARGET_LOCAL_NED) with their loss failsafe, and
// MAV_CMD_NAV_TAKEOFF; both fly through topics::TrajectorySetpoint. See gcs.hpp.
#include <cmath>
#include <cstdio>

#include "firmware/gcs/gcs.hpp"

namespace canopy::gcs {
namespace {

namespace mav = canopy::mavlink;

constexpr uint8_t kFrameLocalNed = 1;                  // MAV_FRAME_LOCAL_NED
// POSITION_TARGET_TYPEMASK: a set bit means "ignore this field".
constexpr uint16_t kIgnorePos[3] = {1u << 0, 1u << 1, 1u << 2};
constexpr uint16_t kIgnoreVel[3] = {1u << 3, 1u << 4, 1u << 5};
constexpr uint16_t kIgnoreAccel = (1u << 6) | (1u << 7) | (1u << 8);
constexpr uint16_t kForceSet = 1u << 9;
constexpr uint16_t kIgnoreYaw = 1u << 10;
constexpr uint16_t kIgnoreYawRate = 1u << 11;
constexpr float kSpeedMaxMS = 10.0f;                    // the vel_max parameter's ceiling
constexpr float kYawRateMaxRadS = 2.0f * 3.14159265f;   // one turn a second
constexpr float kUsPerS = 1e6f;
constexpr const char* kAxis[3] = {"x", "y", "z"};

bool within(float v, float limit) { return std::isfinite(v) && std::fabs(v) <= limit; }

}  // namespace

float Link::link_param(const char* name, float fallback) const {
  const auto v = store_.get_float(name);
  return v ? *v : fallback;
}

void Link::publish_target(const float (&pos)[3], const float (&vel)[3], float yaw) {
  if (trajectory_ == nullptr) return;
  topics::TrajectorySetpoint t{};
  t.timestamp = now_us_;
  for (int i = 0; i < 3; ++i) {
    t.position[i] = pos[i];
    t.velocity[i] = vel[i];
  }
  t.yaw = yaw;
  t.yaw_rate = 0.0f;
  trajectory_->publish(t);
}

const char* Link::mode_entry_refusal(vehicle::Mode m) {
  if (!vehicle::flies_trajectory(m)) return nullptr;
  if (trajectory_ == nullptr) return "no trajectory input on this board";
  switch (m) {
    case vehicle::Mode::kOffboard: {
      const auto loss_us = static_cast<uint64_t>(link_param("of_loss_t", LinkParams{}.of_loss_t) * kUsPerS);
      if (offboard_.last_us == UINT64_MAX || now_us_ - offboard_.last_us > loss_us) {
        return "no recent setpoint (stream SET_POSITION_TARGET_LOCAL_NED first)";
      }
      return nullptr;
    }
    case vehicle::Mode::kMission: return mission_.count == 0 ? "no mission stored" : nullptr;
    case vehicle::Mode::kTakeoff: return "enter it with MAV_CMD_NAV_TAKEOFF";
    default: return nullptr;
  }
}

bool Link::handle_offboard(const mav::Frame& f) {
  if (f.msgid != mav::SetPositionTargetLocalNed::kId) return false;
  mav::SetPositionTargetLocalNed m{};
  (void)mav::decode(f, m);
  if (!for_us(m.target_system, m.target_component)) {
    stats_.not_for_us.bump();
    return true;
  }
  char text[kMaxTextLen + 1];
  text[0] = '\0';
  const float pos[3] = {m.x, m.y, m.z};
  const float vel[3] = {m.vx, m.vy, m.vz};
  if (trajectory_ == nullptr) {
    std::snprintf(text, sizeof text, "offboard: no trajectory input on this board");
  } else if (m.coordinate_frame != kFrameLocalNed) {
    std::snprintf(text, sizeof text, "offboard: frame %u refused (MAV_FRAME_LOCAL_NED only)",
                  unsigned{m.coordinate_frame});
  } else if ((m.type_mask & kIgnoreAccel) != kIgnoreAccel || (m.type_mask & kForceSet) != 0) {
    std::snprintf(text, sizeof text, "offboard: acceleration/force setpoints refused (type_mask 0x%x)",
                  unsigned{m.type_mask});
  } else if ((m.type_mask & kIgnoreYaw) == 0 && !within(m.yaw, 2.0f * 3.14159265f)) {
    std::snprintf(text, sizeof text, "offboard: yaw %g refused", static_cast<double>(m.yaw));
  } else if ((m.type_mask & kIgnoreYawRate) == 0 && !within(m.yaw_rate, kYawRateMaxRadS)) {
    std::snprintf(text, sizeof text, "offboard: yaw_rate %g refused", static_cast<double>(m.yaw_rate));
  } else {
    for (int i = 0; i < 3 && text[0] == '\0'; ++i) {
      const bool has_pos = (m.type_mask & kIgnorePos[i]) == 0;
      const bool has_vel = (m.type_mask & kIgnoreVel[i]) == 0;
      if (!has_pos && !has_vel) {
        std::snprintf(text, sizeof text, "offboard: %s has neither position nor velocity", kAxis[i]);
      } else if (has_pos && !within(pos[i], kLocalRangeMaxM)) {
        std::snprintf(text, sizeof text, "offboard: %s %g refused (|%s| <= %g m)", kAxis[i],
                      static_cast<double>(pos[i]), kAxis[i], static_cast<double>(kLocalRangeMaxM));
      } else if (has_vel && !within(vel[i], kSpeedMaxMS)) {
        std::snprintf(text, sizeof text, "offboard: v%s %g refused (|v| <= %g m/s)", kAxis[i],
                      static_cast<double>(vel[i]), static_cast<double>(kSpeedMaxMS));
      }
    }
  }
  if (text[0] != '\0') {
    stats_.offboard_refused.bump();
    if (!offboard_.refusal_said) status_text(mav::kSeverityWarning, text);
    offboard_.refusal_said = true;
    return true;
  }
  offboard_.refusal_said = false;
  for (int i = 0; i < 3; ++i) {
    offboard_.pos[i] = (m.type_mask & kIgnorePos[i]) == 0 ? pos[i] : NAN;
    offboard_.vel[i] = (m.type_mask & kIgnoreVel[i]) == 0 ? vel[i] : 0.0f;
  }
  offboard_.yaw = (m.type_mask & kIgnoreYaw) == 0 ? m.yaw : NAN;
  offboard_.yaw_rate = (m.type_mask & kIgnoreYawRate) == 0 ? m.yaw_rate : 0.0f;
  offboard_.last_us = now_us_;
  stats_.offboard_accepted.bump();
  return true;
}

void Link::update_offboard(uint64_t now_us) {
  if (vehicle_ == nullptr || trajectory_ == nullptr) return;
  now_us_ = now_us;
  const vehicle::Outputs& o = vehicle_->outputs();
  if (o.armed() && o.mode == vehicle::Mode::kTakeoff && vehicle_->arm_count() == takeoff_.arm_count) {
    const float still[3] = {0.0f, 0.0f, 0.0f};
    publish_target(takeoff_.pos, still, takeoff_.yaw);
  }
  // A land or failsafe action flies now: setpoints stopping is expected, nothing to add.
  if (!o.armed() || o.mode != vehicle::Mode::kOffboard || o.action != vehicle::FailsafeAction::kNone) {
    offboard_.active = false;
    offboard_.holding = false;
    offboard_.landing = false;
    return;
  }
  offboard_.active = true;
  const LinkParams def{};
  const auto loss_us = static_cast<uint64_t>(link_param("of_loss_t", def.of_loss_t) * kUsPerS);
  const auto land_us = static_cast<uint64_t>(link_param("of_land_t", def.of_land_t) * kUsPerS);
  const uint64_t age = offboard_.last_us == UINT64_MAX ? UINT64_MAX : now_us - offboard_.last_us;
  char text[kMaxTextLen + 1];
  if (age <= loss_us) {
    if (offboard_.holding && !offboard_.landing) status_text(mav::kSeverityInfo, "offboard: setpoints back");
    offboard_.holding = false;
    topics::TrajectorySetpoint t{};
    t.timestamp = now_us;
    for (int i = 0; i < 3; ++i) {
      t.position[i] = offboard_.pos[i];
      t.velocity[i] = offboard_.vel[i];
    }
    t.yaw = offboard_.yaw;
    t.yaw_rate = offboard_.yaw_rate;
    trajectory_->publish(t);
    return;
  }
  if (!offboard_.holding) {
    offboard_.holding = true;
    stats_.offboard_losses.bump();
    float h = 0.0f;
    if (!position_now(offboard_.hold_pos, offboard_.hold_yaw, h)) {
      for (float& p : offboard_.hold_pos) p = NAN;   // no estimate: the mode falls back anyway
      offboard_.hold_yaw = NAN;
    }
    std::snprintf(text, sizeof text, "offboard: no setpoint for %.1f s: hold", static_cast<double>(loss_us) / 1e6);
    status_text(mav::kSeverityWarning, text);
  }
  const float still[3] = {0.0f, 0.0f, 0.0f};
  publish_target(offboard_.hold_pos, still, offboard_.hold_yaw);
  if (!offboard_.landing && (age == UINT64_MAX || age > loss_us + land_us)) {
    offboard_.landing = true;
    if (vehicle_->land(vehicle::Source::kCommand)) {
      status_text(mav::kSeverityError, "offboard: setpoints lost: land");
    } else {
      status_text(mav::kSeverityError, "offboard: setpoints lost, cannot land (no altitude estimate): hold");
    }
  }
}

uint8_t Link::takeoff_command(const Command& c) {
  char text[kMaxTextLen + 1];
  auto refuse = [&](uint8_t result, const char* why) {
    status_text(mav::kSeverityWarning, why);
    return result;
  };
  const float alt = c.param[6];
  if (trajectory_ == nullptr) return refuse(mav::kResultUnsupported, "takeoff: no trajectory input on this board");
  if (!vehicle_->outputs().armed()) return refuse(mav::kResultDenied, "takeoff: not armed");
  if (!std::isfinite(alt) || alt <= 0.0f || alt > kTakeoffAltMaxM) {
    std::snprintf(text, sizeof text, "takeoff: altitude (param7) %g m refused (0 < alt <= %g)",
                  static_cast<double>(alt), static_cast<double>(kTakeoffAltMaxM));
    return refuse(mav::kResultDenied, text);
  }
  if (vehicle_->outputs().action != vehicle::FailsafeAction::kNone) {
    std::snprintf(text, sizeof text, "takeoff: %s in progress",
                  vehicle::to_string(vehicle_->outputs().action));
    return refuse(kResultTemporarilyRejected, text);
  }
  float pos[3];
  float yaw = 0.0f, height = 0.0f;
  if (!position_now(pos, yaw, height)) return refuse(kResultTemporarilyRejected, "takeoff: no position estimate");
  const vehicle::ModeRefusal why = vehicle_->request_mode(vehicle::Mode::kTakeoff);
  if (why != vehicle::ModeRefusal::kNone) {
    std::snprintf(text, sizeof text, "takeoff refused: %s", vehicle::to_string(why));
    return refuse(kResultTemporarilyRejected, text);
  }
  // Straight up from here to alt above the ground (the estimate's height), heading kept.
  takeoff_.pos[0] = pos[0];
  takeoff_.pos[1] = pos[1];
  takeoff_.pos[2] = pos[2] - (alt - height);
  takeoff_.yaw = yaw;
  takeoff_.arm_count = vehicle_->arm_count();
  const float still[3] = {0.0f, 0.0f, 0.0f};
  publish_target(takeoff_.pos, still, takeoff_.yaw);
  std::snprintf(text, sizeof text, "takeoff to %.1f m", static_cast<double>(alt));
  status_text(mav::kSeverityInfo, text);
  return mav::kResultAccepted;
}

}  // namespace canopy::gcs

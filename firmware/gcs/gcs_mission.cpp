// gcs: the mission protocol (upload MISSION_COUNT -> MISSION_REQUEST_INT -> MISSION_ITEM_INT
// -> MISSION_ACK, download MISSION_REQUEST_LIST, MISSION_CLEAR_ALL, MISSION_SET_CURRENT) over a
// fixed item store, and mission mode flying it through topics::TrajectorySetpoint
// (MISSION_CURRENT, MISSION_ITEM_REACHED). See gcs.hpp.
#include <cmath>
#include <cstdio>

#include "firmware/gcs/gcs.hpp"

namespace canopy::gcs {
namespace {

namespace mav = canopy::mavlink;

constexpr uint8_t kFrameLocalNed = 1;              // MAV_FRAME_LOCAL_NED
constexpr uint8_t kMissionTypeMission = 0;         // MAV_MISSION_TYPE_MISSION
constexpr uint16_t kCmdNavWaypoint = 16;
constexpr uint16_t kCmdNavLand = 21;
constexpr uint16_t kCmdNavTakeoff = 22;
constexpr float kLocalScale = 1e4f;                // MISSION_ITEM_INT x, y in local frames: m x 1e4
constexpr float kHoldMaxS = 3600.0f;               // WAYPOINT param1
constexpr float kRadiusMaxM = 100.0f;              // WAYPOINT param2
constexpr float kYawMaxDeg = 360.0f;               // param4
constexpr float kDegToRad = 3.14159265f / 180.0f;
constexpr float kUsPerS = 1e6f;
constexpr std::size_t kWhyLen = 128;               // an item's refusal, inside "mission item N: ..."
// MISSION_STATE (MISSION_CURRENT).
constexpr uint8_t kStateNoMission = 1, kStateNotStarted = 2, kStateActive = 3, kStatePaused = 4,
                  kStateComplete = 5;

const char* command_name(uint16_t c) {
  switch (c) {
    case kCmdNavWaypoint: return "waypoint";
    case kCmdNavTakeoff: return "takeoff";
    case kCmdNavLand: return "land";
    default: return "?";
  }
}

// The MAV_MISSION_RESULT an item is refused with (kMissionAccepted: stored as out).
uint8_t check_item(const mav::MissionItemInt& m, MissionItem& out, char (&why)[kWhyLen]) {
  why[0] = '\0';
  if (m.frame != kFrameLocalNed) {
    std::snprintf(why, sizeof why, "frame %u (MAV_FRAME_LOCAL_NED 1 only)", unsigned{m.frame});
    return kMissionUnsupportedFrame;
  }
  if (m.command != kCmdNavWaypoint && m.command != kCmdNavTakeoff && m.command != kCmdNavLand) {
    std::snprintf(why, sizeof why, "command %u (NAV_WAYPOINT 16, NAV_LAND 21, NAV_TAKEOFF 22 only)",
                  unsigned{m.command});
    return kMissionUnsupported;
  }
  const float x = static_cast<float>(m.x) / kLocalScale;
  const float y = static_cast<float>(m.y) / kLocalScale;
  if (!(std::fabs(x) <= kLocalRangeMaxM)) {
    std::snprintf(why, sizeof why, "x %g m out of range", static_cast<double>(x));
    return kMissionInvalidX;
  }
  if (!(std::fabs(y) <= kLocalRangeMaxM)) {
    std::snprintf(why, sizeof why, "y %g m out of range", static_cast<double>(y));
    return kMissionInvalidY;
  }
  if (!std::isfinite(m.z) || std::fabs(m.z) > kLocalRangeMaxM) {
    std::snprintf(why, sizeof why, "z %g m refused", static_cast<double>(m.z));
    return kMissionInvalidZ;
  }
  const bool waypoint = m.command == kCmdNavWaypoint;
  if (waypoint && !(m.param1 >= 0.0f && m.param1 <= kHoldMaxS)) {
    std::snprintf(why, sizeof why, "hold (param1) %g s refused", static_cast<double>(m.param1));
    return kMissionInvalidParam1;
  }
  if (waypoint && !(m.param2 >= 0.0f && m.param2 <= kRadiusMaxM)) {
    std::snprintf(why, sizeof why, "acceptance radius (param2) %g m refused", static_cast<double>(m.param2));
    return kMissionInvalidParam2;
  }
  if (!std::isnan(m.param4) && !(std::fabs(m.param4) <= kYawMaxDeg)) {
    std::snprintf(why, sizeof why, "yaw (param4) %g deg refused", static_cast<double>(m.param4));
    return kMissionInvalidParam4;
  }
  out = MissionItem{};
  out.command = m.command;
  out.x = x;
  out.y = y;
  out.z = m.z;
  out.hold_s = waypoint ? m.param1 : 0.0f;
  out.radius_m = waypoint ? m.param2 : 0.0f;
  out.yaw = std::isnan(m.param4) ? NAN : m.param4 * kDegToRad;
  return kMissionAccepted;
}

}  // namespace

void Link::mission_ack(uint8_t sysid, uint8_t compid, uint8_t type) {
  mav::MissionAck a{};
  a.target_system = sysid;
  a.target_component = compid;
  a.type = type;
  a.mission_type = kMissionTypeMission;
  send(a);
  if (type != kMissionAccepted) stats_.mission_refused.bump();
}

void Link::mission_request(uint16_t seq) {
  mav::MissionRequestInt r{};
  r.target_system = mission_.peer_sys;
  r.target_component = mission_.peer_comp;
  r.seq = seq;
  r.mission_type = kMissionTypeMission;
  send(r);
  mission_.requested_us = now_us_;
}

void Link::mission_current_send() {
  mav::MissionCurrent m{};
  m.seq = mission_.current;
  m.total = mission_.count;
  const bool in_mode = vehicle_ != nullptr && vehicle_->outputs().mode == vehicle::Mode::kMission;
  m.mission_mode = in_mode ? 1 : 0;
  m.mission_state = mission_.count == 0 ? kStateNoMission
                    : mission_.done     ? kStateComplete
                    : mission_.flying   ? kStateActive
                    : mission_.current > 0 ? kStatePaused
                                           : kStateNotStarted;
  send(m);
}

bool Link::handle_mission(const mav::Frame& f) {
  char text[kMaxTextLen + 1];
  char why[kWhyLen];
  const bool flying_it = vehicle_ != nullptr && vehicle_->outputs().armed() &&
                         vehicle_->outputs().mode == vehicle::Mode::kMission;
  // Refused with a MAV_MISSION_RESULT and a STATUSTEXT saying why.
  auto refuse = [&](uint8_t type, const char* reason) {
    mission_ack(f.sysid, f.compid, type);
    status_text(mav::kSeverityWarning, reason);
  };
  switch (f.msgid) {
    case mav::MissionCount::kId: {
      mav::MissionCount m{};
      (void)mav::decode(f, m);
      if (!for_us(m.target_system, m.target_component)) break;
      if (m.mission_type != kMissionTypeMission) {
        std::snprintf(text, sizeof text, "mission upload: type %u not offered (missions only)", unsigned{m.mission_type});
        refuse(kMissionUnsupported, text);
      } else if (trajectory_ == nullptr) {
        refuse(kMissionUnsupported, "mission upload: no trajectory input on this board");
      } else if (flying_it) {
        refuse(kMissionDenied, "mission upload refused: flying the mission");
      } else if (m.count > kMissionMaxItems) {
        std::snprintf(text, sizeof text, "mission upload: %u items, room for %u", unsigned{m.count},
                      static_cast<unsigned>(kMissionMaxItems));
        refuse(kMissionNoSpace, text);
      } else if (m.count == 0) {   // an empty upload clears
        mission_.count = 0;
        mission_.current = 0;
        mission_.uploading = false;
        mission_ack(f.sysid, f.compid, kMissionAccepted);
      } else {
        mission_.uploading = true;
        mission_.upload_count = m.count;
        mission_.expected = 0;
        mission_.peer_sys = f.sysid;
        mission_.peer_comp = f.compid;
        mission_.retries = 0;
        mission_request(0);
      }
      return true;
    }
    case mav::MissionItemInt::kId: {
      mav::MissionItemInt m{};
      (void)mav::decode(f, m);
      if (!for_us(m.target_system, m.target_component)) break;
      if (!mission_.uploading || f.sysid != mission_.peer_sys || f.compid != mission_.peer_comp ||
          m.mission_type != kMissionTypeMission) {
        stats_.ignored.bump();   // no upload of ours asked for it
        return true;
      }
      if (m.seq != mission_.expected) {   // out of sequence: ask again for the one we need
        if (m.seq > mission_.expected) mission_request(mission_.expected);
        stats_.ignored.bump();
        return true;
      }
      MissionItem item;
      const uint8_t result = check_item(m, item, why);
      if (result != kMissionAccepted) {
        mission_.uploading = false;   // the stored mission stays as it was
        std::snprintf(text, sizeof text, "mission item %u: %s", unsigned{m.seq}, why);
        refuse(result, text);
        return true;
      }
      mission_.staged[m.seq] = item;
      stats_.mission_items_in.bump();
      if (++mission_.expected < mission_.upload_count) {
        mission_.retries = 0;
        mission_request(mission_.expected);
        return true;
      }
      mission_.items = mission_.staged;
      mission_.count = mission_.upload_count;
      mission_.current = 0;
      mission_.uploading = false;
      mission_.item_started = false;
      mission_.done = false;
      mission_ack(f.sysid, f.compid, kMissionAccepted);
      std::snprintf(text, sizeof text, "mission: %u items stored", unsigned{mission_.count});
      status_text(mav::kSeverityInfo, text);
      mission_current_send();
      return true;
    }
    case mav::MissionRequestList::kId: {
      mav::MissionRequestList m{};
      (void)mav::decode(f, m);
      if (!for_us(m.target_system, m.target_component)) break;
      if (m.mission_type != kMissionTypeMission) {
        refuse(kMissionUnsupported, "mission download: missions only");
        return true;
      }
      mav::MissionCount c{};
      c.target_system = f.sysid;
      c.target_component = f.compid;
      c.count = mission_.count;
      c.mission_type = kMissionTypeMission;
      send(c);
      return true;
    }
    case mav::MissionRequestInt::kId: {
      mav::MissionRequestInt m{};
      (void)mav::decode(f, m);
      if (!for_us(m.target_system, m.target_component)) break;
      if (m.seq >= mission_.count) {
        std::snprintf(text, sizeof text, "mission download: no item %u (%u stored)", unsigned{m.seq},
                      unsigned{mission_.count});
        refuse(kMissionInvalidSequence, text);
        return true;
      }
      const MissionItem& it = mission_.items[m.seq];
      mav::MissionItemInt o{};
      o.target_system = f.sysid;
      o.target_component = f.compid;
      o.seq = m.seq;
      o.frame = kFrameLocalNed;
      o.command = it.command;
      o.current = m.seq == mission_.current ? 1 : 0;
      o.autocontinue = 1;
      o.param1 = it.hold_s;
      o.param2 = it.radius_m;
      o.param4 = std::isnan(it.yaw) ? NAN : it.yaw / kDegToRad;
      o.x = static_cast<int32_t>(std::lround(it.x * kLocalScale));
      o.y = static_cast<int32_t>(std::lround(it.y * kLocalScale));
      o.z = it.z;
      o.mission_type = kMissionTypeMission;
      send(o);
      return true;
    }
    case mav::MissionAck::kId: {   // the ground station's end of a download: nothing to answer
      mav::MissionAck m{};
      (void)mav::decode(f, m);
      if (!for_us(m.target_system, m.target_component)) break;
      return true;
    }
    case mav::MissionClearAll::kId: {
      mav::MissionClearAll m{};
      (void)mav::decode(f, m);
      if (!for_us(m.target_system, m.target_component)) break;
      if (m.mission_type != kMissionTypeMission) {
        refuse(kMissionUnsupported, "mission clear: missions only");
      } else if (flying_it) {
        refuse(kMissionDenied, "mission clear refused: flying the mission");
      } else {
        mission_.count = 0;
        mission_.current = 0;
        mission_.done = false;
        mission_ack(f.sysid, f.compid, kMissionAccepted);
        mission_current_send();
      }
      return true;
    }
    case mav::MissionSetCurrent::kId: {
      mav::MissionSetCurrent m{};
      (void)mav::decode(f, m);
      if (!for_us(m.target_system, m.target_component)) break;
      if (m.seq >= mission_.count) {   // the protocol's answer is MISSION_CURRENT; say why too
        std::snprintf(text, sizeof text, "mission set current: no item %u (%u stored)", unsigned{m.seq},
                      unsigned{mission_.count});
        status_text(mav::kSeverityWarning, text);
        stats_.mission_refused.bump();
      } else {
        mission_.current = m.seq;
        mission_.item_started = false;
        mission_.done = false;
      }
      mission_current_send();
      return true;
    }
    default: return false;
  }
  stats_.not_for_us.bump();
  return true;
}

void Link::start_item() {
  float h = 0.0f;
  (void)position_now(mission_.start_pos, mission_.start_yaw, h);
  mission_.item_started = true;
  mission_.at_target = false;
  mission_.land_asked = false;
}

void Link::update_mission(uint64_t now_us) {
  now_us_ = now_us;
  if (mission_.uploading && now_us - mission_.requested_us > kMissionRetryUs) {
    if (++mission_.retries <= kMissionRetries) {
      mission_request(mission_.expected);
    } else {
      mission_.uploading = false;
      mission_ack(mission_.peer_sys, mission_.peer_comp, kMissionCancelled);
      char text[kMaxTextLen + 1];
      std::snprintf(text, sizeof text, "mission upload cancelled: item %u never came", unsigned{mission_.expected});
      status_text(mav::kSeverityWarning, text);
    }
  }
  if (vehicle_ == nullptr || trajectory_ == nullptr || mission_.count == 0) return;
  if (now_us >= mission_.next_current_us) {
    mission_.next_current_us = now_us + kMissionCurrentPeriodUs;
    mission_current_send();
  }
  const vehicle::Outputs& o = vehicle_->outputs();
  char text[kMaxTextLen + 1];
  if (!o.armed() || o.mode != vehicle::Mode::kMission) {
    if (mission_.flying && mission_.land_asked && !o.armed()) {   // the land item touched down
      mav::MissionItemReached r{};
      r.seq = mission_.current;
      send(r);
      stats_.mission_items_reached.bump();
      status_text(mav::kSeverityInfo, "mission complete: landed");
      mission_.current = 0;
      mission_.done = false;
      mission_.item_started = false;
      mission_current_send();
    }
    mission_.flying = false;
    mission_.land_asked = false;
    return;
  }
  if (!mission_.flying) {
    mission_.flying = true;
    mission_.item_started = false;   // (re)start the current item from where the vehicle is
  }
  const float still[3] = {0.0f, 0.0f, 0.0f};
  if (mission_.done) {   // past the last item: hold there
    publish_target(mission_.start_pos, still, mission_.start_yaw);
    return;
  }
  float pos[3];
  float yaw = 0.0f, h = 0.0f;
  if (!position_now(pos, yaw, h)) return;   // the vehicle steps down from mission mode
  if (!mission_.item_started) start_item();
  const MissionItem& it = mission_.items[mission_.current];
  float target[3] = {it.x, it.y, it.z};
  if (it.command == kCmdNavTakeoff) {   // straight up from where the item began
    target[0] = mission_.start_pos[0];
    target[1] = mission_.start_pos[1];
  } else if (it.command == kCmdNavLand) {   // there at the height it began, then down
    target[2] = mission_.start_pos[2];
  }
  const float target_yaw = std::isnan(it.yaw) ? mission_.start_yaw : it.yaw;
  if (!mission_.land_asked) publish_target(target, still, target_yaw);
  const float radius = it.radius_m > 0.0f ? it.radius_m : link_param("mis_acc_rad", LinkParams{}.mis_acc_rad);
  const float dx = pos[0] - target[0], dy = pos[1] - target[1], dz = pos[2] - target[2];
  const float horizontal = std::sqrt(dx * dx + dy * dy);
  const bool there = it.command == kCmdNavTakeoff ? std::fabs(dz) <= radius
                     : it.command == kCmdNavLand  ? horizontal <= radius
                                                  : std::sqrt(dx * dx + dy * dy + dz * dz) <= radius;
  if (it.command == kCmdNavLand) {
    if (there && !mission_.land_asked) {
      mission_.land_asked = vehicle_->land(vehicle::Source::kCommand);
      if (mission_.land_asked) {
        std::snprintf(text, sizeof text, "mission item %u: land", unsigned{mission_.current});
        status_text(mav::kSeverityInfo, text);
      }
    }
    return;   // reached at touchdown (disarm), above
  }
  if (!there && !mission_.at_target) return;
  if (!mission_.at_target) {
    mission_.at_target = true;
    mission_.at_target_us = now_us;
  }
  if (static_cast<float>(now_us - mission_.at_target_us) < it.hold_s * kUsPerS) return;
  mav::MissionItemReached r{};
  r.seq = mission_.current;
  send(r);
  stats_.mission_items_reached.bump();
  std::snprintf(text, sizeof text, "mission item %u reached (%s)", unsigned{mission_.current}, command_name(it.command));
  status_text(mav::kSeverityInfo, text);
  if (mission_.current + 1u < mission_.count) {
    ++mission_.current;
    mission_.item_started = false;
  } else {
    mission_.done = true;
    for (int i = 0; i < 3; ++i) mission_.start_pos[i] = target[i];
    mission_.start_yaw = target_yaw;
    status_text(mav::kSeverityInfo, "mission complete: holding");
  }
  mission_current_send();
}

}  // namespace canopy::gcs

#include "firmware/stages/network/network.hpp"

#include "firmware/stages/convert/convert.hpp"
#include "nn/engine/engine.hpp"

namespace canopy::stages {

Status<autonomy::ConfigError> NetworkStage::configure(const NetworkParams& p) {
  autonomy::GuidanceConfig gc = guidance_.config();
  gc.speed_max_m_s = p.speed;
  gc.yaw_rate_max_rad_s = p.yaw_rate_dps * kDegToRad;
  gc.step_period_s = autonomy::kDefaultStepPeriodS / p.pace;
  gc.height_min_m = p.h_min;
  gc.height_max_m = p.h_max;
  gc.waypoint_max_m = p.wp_max;
  gc.max_age_us = static_cast<uint64_t>(p.max_age_ms) * 1000u;
  gc.frame = p.wp_frame == 0 ? autonomy::WaypointFrame::kWorldNed : autonomy::WaypointFrame::kHeading;
  gc.yaw_source = p.yaw_src == 0 ? autonomy::YawSource::kQuaternion : autonomy::YawSource::kBearing;
  gc.fence_radius_m = p.fence;
  return guidance_.configure(gc);
}

void NetworkStage::sync(const topics::HoldCapture& hc) {
  if (hc.arm_count != arms_seen_) {
    arms_seen_ = hc.arm_count;
    guidance_.set_home(hc.home_x, hc.home_y);   // the geofence's centre
  }
  if (hc.mode_count != modes_seen_) {
    modes_seen_ = hc.mode_count;
    // Autonomy starts from nothing: no waypoint from an earlier session, a fresh hold point.
    guidance_.reset();
  }
}

bool NetworkStage::slice(uint64_t now_us, const NetworkDevices& dev, bool wanted,
                         const autonomy::VehicleState& now_state, topics::NetworkOutput& out,
                         bool* inferred) {
  NetworkStatus& ns = status_;
  *inferred = false;
  if (dev.camera == nullptr || dev.engine == nullptr || !wanted) {
    if (active_) ns.aborted.bump();
    active_ = false;
    return true;
  }
  if (!active_) {
    hal::CameraFrame f;
    const hal::ReadStatus st = dev.camera->grab(f);
    if (st != hal::ReadStatus::kNew) {
      if (st == hal::ReadStatus::kFault) {
        ns.camera_faults.bump();
      } else {
        ns.no_frame.bump();
      }
      return true;
    }
    const nn::ImageView img{f.bgr, static_cast<int>(f.height), static_cast<int>(f.width)};
    if (f.bgr == nullptr || !dev.engine->start(img)) {
      ns.engine_errors.bump();   // wrong frame size for the model's preset, or not prepared
      return true;
    }
    ns.frames.bump();
    active_ = true;
    slices_ = 0;
    frame_us_ = f.timestamp_us != 0 ? f.timestamp_us : now_us;
    capture_ = now_state;
  }
  ++slices_;
  const auto r = dev.engine->step(dev.slice_macs);
  if (!r) {
    ns.engine_errors.bump();
    active_ = false;
    return true;
  }
  if (!r->done) return false;
  active_ = false;
  ns.inferences.bump();
  ns.last_job_slices = slices_;
  ns.last_frame_us = frame_us_;
  autonomy::NetworkValues values{};
  const nn::Outputs& o = dev.engine->outputs();
  static_assert(std::tuple_size_v<nn::Outputs> == autonomy::kNetworkOutputs);
  static_assert(autonomy::kNetworkOutputs == topics::kNetworkOutputs);
  for (std::size_t i = 0; i < values.size(); ++i) values[i] = o[i];
  ns.last_outputs = values;
  const autonomy::Reason why = guidance_.submit(values, frame_us_, capture_);
  ns.last_result = static_cast<uint8_t>(why);
  ns.last_result_text = autonomy::to_string(why);
  ns.last_capture_ned_m = {capture_.position_ned_m.x(), capture_.position_ned_m.y(),
                           capture_.position_ned_m.z()};
  ns.last_capture_height_m = capture_.height_agl_m;
  ns.last_capture_yaw_deg = capture_.yaw_rad * kRadToDeg;
  ns.last_capture_valid = capture_.valid;
  if (why == autonomy::Reason::kNone) {
    ns.accepted.bump();
  } else {
    ns.rejected.bump();
  }
  const autonomy::GuidanceCounters& gc = guidance_.counters();
  static_assert(std::tuple_size_v<decltype(ns.rejected_by_reason)> == autonomy::kReasonCount);
  for (std::size_t i = 0; i < autonomy::kReasonCount; ++i) {
    ns.rejected_by_reason[i] = gc.rejected[i].value;
  }
  out = topics::NetworkOutput{};
  out.timestamp = frame_us_;
  for (std::size_t i = 0; i < values.size(); ++i) out.outputs[i] = values[i];
  out.slices = slices_;
  out.result = static_cast<uint8_t>(why);
  *inferred = true;
  return true;
}

autonomy::Setpoint NetworkStage::setpoint(uint64_t now_us, const autonomy::VehicleState& state,
                                          topics::GuidanceSetpoint& out) {
  const autonomy::Setpoint sp = guidance_.update(now_us, state);
  NetworkStatus& ns = status_;
  ns.holding = sp.hold;
  ns.hold_reason = autonomy::to_string(sp.reason);
  ns.band = autonomy::to_string(sp.band);
  ns.speed_limited = sp.speed_limited;
  ns.yaw_rate_limited = sp.yaw_rate_limited;
  ns.velocity_sp_ned_m_s = {sp.velocity_ned_m_s.x(), sp.velocity_ned_m_s.y(),
                            sp.velocity_ned_m_s.z()};
  ns.height_sp_m = sp.height_sp_m;
  ns.yaw_sp_deg = sp.yaw_rad * kRadToDeg;
  ns.yaw_rate_sp_deg_s = sp.yaw_rate_rad_s * kRadToDeg;
  ns.fence = autonomy::to_string(sp.fence);
  ns.home_distance_m = sp.home_distance_m;
  ns.fence_turns = guidance_.counters().fence_turns.value;
  out = topics::GuidanceSetpoint{};
  out.timestamp = now_us;
  out.vx = sp.velocity_ned_m_s.x();
  out.vy = sp.velocity_ned_m_s.y();
  out.vz = sp.velocity_ned_m_s.z();
  out.height = sp.height_sp_m;
  out.yaw = sp.yaw_rad;
  out.yaw_rate = sp.yaw_rate_rad_s;
  out.holding = sp.hold;
  out.speed_limited = sp.speed_limited;
  out.yaw_rate_limited = sp.yaw_rate_limited;
  out.band = static_cast<uint8_t>(sp.band);
  out.fence = static_cast<uint8_t>(sp.fence);
  return sp;
}

}  // namespace canopy::stages

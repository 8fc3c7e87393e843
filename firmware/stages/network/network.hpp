// network: the autonomy/network stage. The sliced network job (grab a camera frame, run the
// int8 network a bounded number of multiply-accumulates per scheduler slice) and the autonomy
// guidance that validates each output and turns it into autonomous mode's setpoint.
// Restarts the guidance on every mode change and centres its geofence where the vehicle armed.
//   in:  the camera frame and engine the board gave, vehicle_status (autonomous mode wanted),
//        vehicle_local_position + vehicle_attitude (the state at capture and now), hold_capture
//   out: network_output (every finished inference), guidance_setpoint (every outer-loop run in
//        autonomous mode), the NetworkStatus counters the CLI prints
// No heap, not for interrupts; a slice costs network_slice_macs multiply-accumulates.
#pragma once

#include <array>
#include <cstdint>

#include "firmware/autonomy/autonomy.hpp"
#include "firmware/base/base.hpp"
#include "firmware/hal/hal.hpp"
#include "firmware/params/params.hpp"
#include "firmware/topics/topics.hpp"

namespace canopy::nn {
class Int8Engine;
}

namespace canopy::stages {

// The network slot and the autonomy guidance (the `network` command prints these).
struct NetworkStatus {
  bool present = false;                    // camera and engine both given
  SaturatingCounter frames;                // frames grabbed (jobs started)
  SaturatingCounter inferences;            // jobs finished, outputs handed to the guidance
  SaturatingCounter accepted;              // outputs the guidance accepted
  SaturatingCounter rejected;              // outputs the guidance rejected (any reason)
  std::array<uint32_t, 8> rejected_by_reason{};   // indexed by autonomy::Reason
  SaturatingCounter no_frame, camera_faults, engine_errors, aborted;
  uint32_t last_job_slices = 0;
  uint64_t last_frame_us = 0;
  std::array<float, 7> last_outputs{};     // x, y, z, qw, qx, qy, qz
  // The last job's verdict and the estimate it was captured with (boards log one row per job).
  uint8_t last_result = 1;                 // autonomy::Reason (0 accepted, 1 none yet)
  const char* last_result_text = "no network output yet";
  std::array<float, 3> last_capture_ned_m{};
  float last_capture_height_m = 0.0f;
  float last_capture_yaw_deg = 0.0f;
  bool last_capture_valid = false;
  // Autonomous-mode setpoint state (refreshed by the position task in autonomous mode).
  bool holding = true;
  const char* hold_reason = "no network output yet";
  const char* band = "none";               // "floor"/"ceiling" when the band limited height
  bool speed_limited = false;
  std::array<float, 3> velocity_sp_ned_m_s{};
  float height_sp_m = 0.0f;
  float yaw_sp_deg = 0.0f;
  float yaw_rate_sp_deg_s = 0.0f;          // the network's turn rate (feed-forward)
  bool yaw_rate_limited = false;           // auto_yaw_rate cut that turn
  const char* fence = "none";              // geofence: "limited" / "turning" (autonomy::FenceAction)
  float home_distance_m = 0.0f;
  uint32_t fence_turns = 0;                // turns back from the geofence started
};

// How the network's outputs are read and limited (defaults: the shipped forest model's labels).
// Index order of the enums matches autonomy::WaypointFrame / autonomy::YawSource.
inline constexpr const char* kWaypointFrameNames[] = {"world", "heading"};
inline constexpr const char* kYawSourceNames[] = {"quat", "bearing"};
struct NetworkParams {
  float speed = autonomy::kDefaultSpeedMaxMS;
  float pace = 1.0f;
  float yaw_rate_dps = autonomy::kDefaultYawRateMaxDegS;
  float h_min = autonomy::kDefaultHeightMinM;
  float h_max = autonomy::kDefaultHeightMaxM;
  float wp_max = autonomy::kDefaultWaypointMaxM;
  int32_t max_age_ms = static_cast<int32_t>(autonomy::kDefaultMaxAgeUs / 1000u);
  int32_t wp_frame = 1;
  int32_t yaw_src = 1;
  float fence = 0.0f;
};
inline constexpr auto kNetworkParams = params::table<NetworkParams>({
    params::field(&NetworkParams::speed, "auto_speed", autonomy::kDefaultSpeedMaxMS, 0.1f, 5.0f,
                  "m/s", "autonomous speed limit"),
    // The network's step is an offset per label period (20 fps): velocity = pace x step / period.
    params::field(&NetworkParams::pace, "auto_pace", 1.0f, 0.25f, 5.0f, "x",
                  "autonomous pace: network step scale (1: the labels' own speed)"),
    params::field(&NetworkParams::yaw_rate_dps, "auto_yaw_rate", autonomy::kDefaultYawRateMaxDegS,
                  5.0f, autonomy::kMaxYawRateLimitDegS, "deg/s",
                  "autonomous turn-rate limit (the network's turn)"),
    params::field(&NetworkParams::h_min, "auto_h_min", autonomy::kDefaultHeightMinM, 0.3f, 10.0f,
                  "m", "autonomous height band: floor (AGL)"),
    params::field(&NetworkParams::h_max, "auto_h_max", autonomy::kDefaultHeightMaxM, 0.5f, 20.0f,
                  "m", "autonomous height band: ceiling (AGL, under the canopy)"),
    params::field(&NetworkParams::wp_max, "auto_wp_max", autonomy::kDefaultWaypointMaxM, 0.1f,
                  20.0f, "m", "network waypoint offset above this is rejected"),
    params::field(&NetworkParams::max_age_ms, "auto_max_age_ms",
                  static_cast<int32_t>(autonomy::kDefaultMaxAgeUs / 1000u), 50, 2000, "ms",
                  "network output older than this -> hold"),
    params::enum_field(&NetworkParams::wp_frame, "auto_wp_frame", 1, kWaypointFrameNames,
                       "waypoint axes: world (NED) or heading (forward/right/down at capture)"),
    params::enum_field(&NetworkParams::yaw_src, "auto_yaw_src", 1, kYawSourceNames,
                       "yaw target: quat (network quaternion) or bearing (along the step)"),
    params::field(&NetworkParams::fence, "auto_fence", 0.0f, 0.0f, autonomy::kMaxFenceRadiusM, "m",
                  "autonomous geofence: radius around home (arming point), own estimate; 0 off"),
});
static_assert(params::check_table(kNetworkParams));

// What one network slice may need from the board (both null: no network).
struct NetworkDevices {
  hal::Camera* camera = nullptr;
  nn::Int8Engine* engine = nullptr;
  uint64_t slice_macs = 0;
};

class NetworkStage {
 public:
  void set_present(bool p) { status_.present = p; }
  // An empty band (floor at or above the ceiling) is refused (the guidance keeps its previous
  // configuration).
  Status<autonomy::ConfigError> configure(const NetworkParams& p);

  // Applies a new hold_capture (mode change: guidance restarts; arming: geofence centre).
  void sync(const topics::HoldCapture& capture);

  // One slice of the network slot. `wanted`: autonomous mode is active; `now_state`: the
  // estimate now (taken as the capture state when a frame is grabbed). Returns true when the
  // job is over (the slot's period is done); *inferred says an inference finished and `out`
  // holds it.
  bool slice(uint64_t now_us, const NetworkDevices& dev, bool wanted,
             const autonomy::VehicleState& now_state, topics::NetworkOutput& out, bool* inferred);

  // Autonomous mode's setpoint now (the outer loop's input); also fills `out`.
  autonomy::Setpoint setpoint(uint64_t now_us, const autonomy::VehicleState& state,
                              topics::GuidanceSetpoint& out);

  const NetworkStatus& status() const { return status_; }

 private:
  autonomy::Guidance guidance_;
  NetworkStatus status_{};
  bool active_ = false;                 // a frame is being inferred
  uint64_t frame_us_ = 0;               // its capture time
  uint32_t slices_ = 0;
  autonomy::VehicleState capture_{};    // the estimate when the frame was captured
  uint32_t arms_seen_ = 0;
  uint32_t modes_seen_ = 0;
};

}  // namespace canopy::stages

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

// What one network slice may need from the board (both null: no network).
struct NetworkDevices {
  hal::Camera* camera = nullptr;
  nn::Int8Engine* engine = nullptr;
  uint64_t slice_macs = 0;
};

class NetworkStage {
 public:
  void set_present(bool p) { status_.present = p; }
  Status<autonomy::ConfigError> configure(const autonomy::GuidanceConfig& c) {
    return guidance_.configure(c);
  }
  const autonomy::GuidanceConfig& config() const { return guidance_.config(); }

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

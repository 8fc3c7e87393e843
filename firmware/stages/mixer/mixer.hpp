// mixer: the mixer/ESC stage. Turns the rate loop's torque and collective into four motor
// demands (quad-X, airmode desaturation), or equal motors / stopped motors as the rate stage
// says, and into the command the ESC driver gets (idle floor while armed, zero disarmed).
//   in:  vehicle_torque_setpoint, vehicle_status (armed)
//   out: the hal::MotorCommand for hal::EscOutput, actuator_motors, control_allocator_status
// No I/O (the wiring writes the command), no heap, not for interrupts.
#pragma once

#include <array>
#include <cstdint>

#include "firmware/control/control.hpp"
#include "firmware/hal/hal.hpp"
#include "firmware/params/params.hpp"
#include "firmware/topics/topics.hpp"

namespace canopy::stages {

static_assert(topics::kMaxMotors == hal::kMaxMotors);

struct MixerParams {
  bool airmode = true;
  float motor_idle = 0.05f;
};
inline constexpr auto kMixerParams = params::table<MixerParams>({
    params::field(&MixerParams::airmode, "airmode", true, "mixer keeps authority at zero throttle"),
    params::field(&MixerParams::motor_idle, "motor_idle", 0.05f, 0.0f, 0.3f, "",
                  "motor output while armed at zero stick"),
});
static_assert(params::check_table(kMixerParams));

class MixerStage {
 public:
  void configure(const MixerParams& p);

  // A new torque setpoint: mix it (or stop / equal motors). Returns whether the mixer
  // saturated (control_allocator_status: allocator_status).
  bool mix(const topics::VehicleTorqueSetpoint& sp);
  topics::ControlAllocatorStatus allocator_status(uint64_t timestamp) const {
    return topics::ControlAllocatorStatus{timestamp, mixer_.saturated()};
  }
  // The ESC command from the latest demands (the stage's own, rewritten in place each call).
  const hal::MotorCommand& command(uint64_t now_us, bool armed);
  // actuator_motors of cmd, every field written (out may be the topic's own copy:
  // topics::Topic::publish_in_place).
  void actuator_motors(const hal::MotorCommand& cmd, topics::ActuatorMotors& out) const;

  bool saturated() const { return mixer_.saturated(); }

 private:
  control::Mixer<float> mixer_;
  std::array<float, control::kMotorCount> motor_{};
  float motor_idle_ = 0.05f;
  hal::MotorCommand cmd_{};   // outputs past kMotorCount stay 0
};

}  // namespace canopy::stages

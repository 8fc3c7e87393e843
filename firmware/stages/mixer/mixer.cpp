#include "firmware/stages/mixer/mixer.hpp"

#include "firmware/stages/convert/convert.hpp"

namespace canopy::stages {

void MixerStage::configure(const MixerParams& p) {
  control::MixerConfig mc;
  mc.airmode = p.airmode;
  mixer_.configure(mc);
  motor_idle_ = p.motor_idle;
}

bool MixerStage::mix(const topics::VehicleTorqueSetpoint& sp) {
  switch (static_cast<topics::TorqueKind>(sp.kind)) {
    case topics::TorqueKind::kStop:
      motor_ = {};
      break;
    case topics::TorqueKind::kEqualMotors:
      motor_.fill(sp.thrust);
      break;
    case topics::TorqueKind::kMix: {
      const float* out = mixer_.mix(sp.thrust, vec3_of(sp.xyz));
      for (std::size_t i = 0; i < control::kMotorCount; ++i) motor_[i] = out[i];
      break;
    }
  }
  return mixer_.saturated();
}

const hal::MotorCommand& MixerStage::command(uint64_t now_us, bool armed) {
  cmd_.timestamp_us = now_us;
  cmd_.count = control::kMotorCount;
  cmd_.armed = armed;
  for (std::size_t i = 0; i < control::kMotorCount; ++i) {
    const float m = motor_[i];
    cmd_.output[i] = armed ? (m > motor_idle_ ? m : motor_idle_) : 0.0f;
  }
  return cmd_;
}

void MixerStage::actuator_motors(const hal::MotorCommand& cmd, topics::ActuatorMotors& out) const {
  out.timestamp = cmd.timestamp_us;
  for (std::size_t i = 0; i < hal::kMaxMotors; ++i) out.control[i] = cmd.output[i];
  out.count = cmd.count;
  out.armed = cmd.armed;
}

}  // namespace canopy::stages

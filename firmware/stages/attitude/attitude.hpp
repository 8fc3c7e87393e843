// attitude: the attitude stage. The quaternion P controller (rate-limited per axis) from the
// mode manager's attitude target to body rates.
//   in:  vehicle_attitude, vehicle_attitude_setpoint (q_d, yaw_sp_move_rate, thrust)
//   out: vehicle_rates_setpoint
// Header-only; no I/O, no heap, not for interrupts.
#pragma once

#include "firmware/control/control.hpp"
#include "firmware/stages/convert/convert.hpp"
#include "firmware/topics/topics.hpp"

namespace canopy::stages {

class AttitudeStage {
 public:
  Status<control::ConfigError> configure(const control::AttitudeControllerConfig& c) {
    return ctl_.configure(c);
  }
  topics::VehicleRatesSetpoint update(uint64_t now_us, const math::Quat<float>& q,
                                      const topics::VehicleAttitudeSetpoint& sp) {
    const math::Vec3<float> r = ctl_.update(q, quat_of(sp.q_d), sp.yaw_sp_move_rate);
    return topics::VehicleRatesSetpoint{now_us, r.x(), r.y(), r.z(), sp.thrust};
  }

 private:
  control::AttitudeController<float> ctl_;
};

}  // namespace canopy::stages

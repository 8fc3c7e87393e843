// attitude: the attitude stage. The quaternion P controller (rate-limited per axis) from the
// mode manager's attitude target to body rates.
//   in:  vehicle_attitude, vehicle_attitude_setpoint (q_d, yaw_sp_move_rate, thrust)
//   out: vehicle_rates_setpoint
// Header-only; no I/O, no heap, not for interrupts.
#pragma once

#include "firmware/control/control.hpp"
#include "firmware/params/params.hpp"
#include "firmware/stages/convert/convert.hpp"
#include "firmware/topics/topics.hpp"

namespace canopy::stages {

struct AttitudeParams {
  float p_rp = 6.5f;
  float p_yaw = 2.8f;
  float rate_max_dps = 220.0f;
};
inline constexpr auto kAttitudeParams = params::table<AttitudeParams>({
    params::field(&AttitudeParams::p_rp, "att_p_rp", 6.5f, 0.0f, 20.0f, "1/s",
                  "attitude P roll/pitch"),
    params::field(&AttitudeParams::p_yaw, "att_p_yaw", 2.8f, 0.0f, 20.0f, "1/s", "attitude P yaw"),
    params::field(&AttitudeParams::rate_max_dps, "att_rate_max", 220.0f, 30.0f, 1000.0f, "deg/s",
                  "attitude loop rate limit"),
});
static_assert(params::check_table(kAttitudeParams));

class AttitudeStage {
 public:
  // Roll/pitch rates are limited to att_rate_max, yaw to the stick's full rate (the mode
  // manager's rate_max_yaw).
  Status<control::ConfigError> configure(const AttitudeParams& p, float rate_max_yaw_dps) {
    control::AttitudeControllerConfig ac;
    const float lim = p.rate_max_dps * kDegToRad;
    ac.kp[0] = p.p_rp;
    ac.kp[1] = p.p_rp;
    ac.kp[2] = p.p_yaw;
    ac.rate_limit[0] = lim;
    ac.rate_limit[1] = lim;
    ac.rate_limit[2] = rate_max_yaw_dps * kDegToRad;
    return ctl_.configure(ac);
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

#include "firmware/flight/flight.hpp"

#include <cmath>
#include <new>

#include "firmware/flight/internals.hpp"
#include "nn/engine/engine.hpp"

namespace canopy::flight {

using stages::apply_deadband;
using stages::cos_tilt_of;
using stages::yaw_of;

static_assert(sizeof(Internals) <= FlightCore::kInternalsBytes,
              "FlightCore::kInternalsBytes too small for Internals");
static_assert(alignof(Internals) <= FlightCore::kInternalsAlign,
              "FlightCore::kInternalsAlign below the alignment Internals needs (Eigen members)");

// ---- helpers -------------------------------------------------------------------------------
const char* to_string(InitError e) {
  switch (e) {
    case InitError::kMissingDevice: return "missing device (clock, imu and esc are required)";
    case InitError::kParams: return "parameter table refused";
    case InitError::kScheduler: return "task table refused";
    case InitError::kConsole: return "CLI command registration failed";
  }
  return "?";
}

// ---- tasks ---------------------------------------------------------------------------------
namespace {

constexpr uint32_t kBudgetImuUs = 60;
constexpr uint32_t kBudgetRateUs = 40;
constexpr uint32_t kBudgetMotorsUs = 20;
constexpr uint32_t kBudgetRxUs = 20;
constexpr uint32_t kBudgetAttitudeUs = 60;
constexpr uint32_t kBudgetPositionUs = 100;
constexpr uint32_t kBudgetTelemetryUs = 50;
constexpr uint32_t kBudgetCliUs = 2000;
constexpr uint32_t kBudgetNetworkSliceUs = 500;
constexpr uint8_t kPrioRx = 8, kPrioAttitude = 7, kPrioPosition = 6, kPrioTelemetry = 3,
                  kPrioCli = 2, kPrioNetwork = 1;
constexpr uint64_t kUsPerSec = 1'000'000;
constexpr float kEarthG = 9.80665f;

uint32_t clamp_dt(uint64_t dt) {
  return static_cast<uint32_t>(dt > control::kMaxDtUs ? control::kMaxDtUs : dt);
}

vehicle::Mode to_vehicle_mode(hal::ModeSwitch m) {
  switch (m) {
    case hal::ModeSwitch::kRate: return vehicle::Mode::kRate;
    case hal::ModeSwitch::kAngle: return vehicle::Mode::kAngle;
    case hal::ModeSwitch::kAltitudeHold: return vehicle::Mode::kAltitudeHold;
    case hal::ModeSwitch::kPositionHold: return vehicle::Mode::kPositionHold;
    case hal::ModeSwitch::kAutonomous: return vehicle::Mode::kAutonomous;
  }
  return vehicle::Mode::kAngle;
}

}  // namespace

// Applies parameter values to every algorithm; called at init and when the store changes.
void apply_params(Internals& s);
bool register_cli(FlightCore& core, Internals& s);

struct Tasks {
  // Chain 1: IMU read, gyro calibration, attitude fusion, position prediction.
  static void imu(void* ctx, const scheduler::TaskTick& t) {
    Internals& s = *static_cast<Internals*>(ctx);
    FlightCore& c = s.core;
    const bool armed = outputs_of(s.hub).armed();
    hal::ImuSample sample;
    const hal::ReadStatus st = c.devices_.imu->read(sample);
    topics::SensorCombined sc{};
    const stages::ImuEvent ev = s.imu_filter.update(st, sample, t.now_us, armed, sc);
    s.hub.publish(s.imu_filter.status(t.now_us));
    if (ev == stages::ImuEvent::kFault) c.counters_.imu_faults.bump();
    if (ev == stages::ImuEvent::kRejected) c.counters_.imu_rejected.bump();
    if (ev != stages::ImuEvent::kNew) return;
    c.counters_.imu_samples.bump();
    s.hub.publish(sc);
    if (!s.estimator.update_imu(sc, armed)) return;
    publish_estimate(s, t.now_us);
  }

  static void publish_estimate(Internals& s, uint64_t now_us) {
    s.hub.publish(s.estimator.attitude(now_us));
    s.hub.publish(s.estimator.angular_velocity(now_us));
    s.hub.publish(s.estimator.local_position(now_us));
  }

  // Chain 2: the rate stage (rate PID, or the open-loop IMU-loss descent).
  static void rate(void* ctx, const scheduler::TaskTick& t) {
    Internals& s = *static_cast<Internals*>(ctx);
    const vehicle::Outputs v = outputs_of(s.hub);
    const topics::VehicleRatesSetpoint sp = latest<topics::VehicleRatesSetpoint>(s.hub);
    const topics::HoverThrustEstimate hover = latest<topics::HoverThrustEstimate>(s.hub);
    topics::RangeHeight rh{};
    const bool have_range = s.hub.get<topics::RangeHeight>().read(rh) != 0;
    stages::RateInput in;
    in.now_us = t.now_us;
    in.arm_count = latest<topics::HoldCapture>(s.hub).arm_count;
    in.armed = v.armed();
    in.flying = v.state == vehicle::ArmState::kFlying;
    in.imu_lost = v.action == vehicle::FailsafeAction::kLevelDescend;
    // A sample with a time step this tick (the estimator integrated it; the first has none).
    topics::SensorCombined sc{};
    in.imu_new = s.sensor_sub.update(&sc) && sc.gyro_integral_dt != 0;
    in.gyro = stages::vec3_of(sc.gyro_rad);
    in.dt_us = sc.gyro_integral_dt;
    in.rate_sp = Vec3<float>(sp.roll, sp.pitch, sp.yaw);
    in.collective = sp.thrust;
    in.mixer_saturated = latest<topics::ControlAllocatorStatus>(s.hub).saturated;
    in.hover_learned = hover.hover_thrust;
    in.range_fresh = have_range && t.now_us - rh.timestamp <= kRangeFreshUs;
    in.range_height_m = rh.height;
    in.range_climb_m_s = rh.climb_rate;
    topics::VehicleTorqueSetpoint out;
    if (s.rate.update(in, out)) s.hub.publish(out);
  }

  // Chain 3: the mixer/ESC stage (a new torque setpoint is mixed; the ESC gets a command).
  static void motors(void* ctx, const scheduler::TaskTick& t) {
    Internals& s = *static_cast<Internals*>(ctx);
    FlightCore& c = s.core;
    topics::VehicleTorqueSetpoint sp;
    if (s.torque_sub.update(&sp)) s.hub.publish(s.mixer.mix(sp));
    const hal::MotorCommand cmd = s.mixer.command(t.now_us, outputs_of(s.hub).armed());
    c.devices_.esc->write(cmd);
    c.counters_.motor_writes.bump();
    for (std::size_t i = 0; i < control::kMotorCount; ++i) c.telemetry_.motors[i] = cmd.output[i];
    s.hub.publish(s.mixer.actuator_motors(cmd));
  }

  static void rx(void* ctx, const scheduler::TaskTick& t) {
    Internals& s = *static_cast<Internals*>(ctx);
    FlightCore& c = s.core;
    if (c.devices_.pilot == nullptr) return;
    hal::PilotSticks p;
    const hal::ReadStatus st = c.devices_.pilot->read(p);
    if (st == hal::ReadStatus::kFault) {
      c.counters_.rc_faults.bump();
      return;
    }
    if (st != hal::ReadStatus::kNew) return;
    const bool finite = std::isfinite(p.roll) && std::isfinite(p.pitch) && std::isfinite(p.yaw) &&
                        std::isfinite(p.throttle);
    if (!finite) return;
    c.counters_.rc_samples.bump();
    topics::ManualControlSetpoint m{};
    m.timestamp = t.now_us;
    m.timestamp_sample = p.timestamp_us;
    m.roll = p.roll;
    m.pitch = p.pitch;
    m.yaw = p.yaw;
    m.throttle = p.throttle;
    m.arm = p.arm;
    m.mode_slot = static_cast<uint8_t>(p.mode);
    s.hub.publish(m);
  }

  // 500 Hz: the vehicle state machine, the mode manager and the attitude stage.
  static void attitude(void* ctx, const scheduler::TaskTick& t) {
    Internals& s = *static_cast<Internals*>(ctx);
    FlightCore& c = s.core;
    const float dt = s.last_att_us == 0 ? 1.0f / kAttitudeRateHz
                                        : static_cast<float>(clamp_dt(t.now_us - s.last_att_us)) * 1e-6f;
    s.last_att_us = t.now_us;

    const topics::VehicleAttitude att = latest<topics::VehicleAttitude>(s.hub);
    const Quat<float> q = stages::quat_of(att.q);
    const stages::LocalPosition pe = stages::local_position_of(latest<topics::VehicleLocalPosition>(s.hub));
    const float cos_tilt = cos_tilt_of(q);
    const hal::PilotSticks sticks = sticks_of(s.hub);
    const topics::SensorsStatusImu imu = imu_status(s.hub);
    vehicle::Inputs in;
    in.now_us = t.now_us;
    in.imu_last_us = imu.last_sample_us;
    in.rc_last_us = rc_last_us(s.hub);
    in.imu_healthy = imu.healthy;
    in.calibrated = imu.calibrated;
    in.params_valid = s.params_valid;
    in.attitude_valid = att.valid;
    in.altitude_valid = pe.z_valid;
    in.position_valid = pe.xy_valid;
    in.tilt_deg = std::acos(math::constrain(cos_tilt, -1.0f, 1.0f)) * kRadToDeg;
    in.throttle_stick = sticks.throttle;
    in.collective = s.mode.collective();
    in.climb_rate_m_s = -pe.velocity_ned_m_s.z();
    in.altitude_m = pe.height_agl_m;
    in.arm_switch = sticks.arm;
    in.mode_switch = to_vehicle_mode(sticks.mode);
    const bool imu_lost = c.vehicle_.outputs().action == vehicle::FailsafeAction::kLevelDescend;
    if (imu_lost) {
      // No IMU: the estimator is frozen, the land detector works from the raw rangefinder.
      topics::RangeHeight rh{};
      const bool have_range = s.hub.get<topics::RangeHeight>().read(rh) != 0;
      in.altitude_valid = have_range && t.now_us - rh.timestamp <= kRangeFreshUs;
      in.altitude_m = rh.height;
      in.climb_rate_m_s = rh.climb_rate;
    }
    const vehicle::Outputs v = c.vehicle_.update(in);
    c.publish_vehicle_status(t.now_us);

    stages::ModeInput mi;
    mi.now_us = t.now_us;
    mi.dt_s = dt;
    mi.vehicle = v;
    mi.q = q;
    mi.position = pe;
    mi.sticks = sticks;
    mi.outer_new = s.outer_sub.update(&mi.outer);
    if (!mi.outer_new) mi.outer = latest<topics::OuterLoopSetpoint>(s.hub);
    stages::ModeOutput mo;
    s.mode.update(mi, mo);
    if (mo.captured) s.hub.publish(mo.capture);
    const topics::VehicleRatesSetpoint rates =
        mo.attitude.rates_direct ? mo.rates : s.attitude.update(t.now_us, q, mo.attitude);
    s.hub.publish(mo.attitude);
    s.hub.publish(rates);
  }

  // 100 Hz: slow sensors into the estimator, then the position stage (and, in autonomous mode,
  // the guidance's setpoint from the network stage).
  static void position(void* ctx, const scheduler::TaskTick& t) {
    Internals& s = *static_cast<Internals*>(ctx);
    FlightCore& c = s.core;
    if (c.params_.generation() != s.param_generation) apply_params(s);
    const uint32_t dt_us = s.last_pos_us == 0 ? kUsPerSec / kPositionRateHz
                                              : clamp_dt(t.now_us - s.last_pos_us);
    s.last_pos_us = t.now_us;
    const float dt = static_cast<float>(dt_us) * 1e-6f;

    if (c.devices_.mag != nullptr) {
      hal::MagSample m;
      const hal::ReadStatus st = c.devices_.mag->read(m);
      if (st == hal::ReadStatus::kNew) {
        c.counters_.mag_samples.bump();
        s.estimator.update_mag(m);
        s.hub.publish(topics::SensorMag{m.timestamp_us != 0 ? m.timestamp_us : t.now_us,
                                        m.field_gauss[0], m.field_gauss[1], m.field_gauss[2]});
      } else if (st == hal::ReadStatus::kFault) {
        c.counters_.mag_faults.bump();
      }
    }
    if (c.devices_.range != nullptr) {
      hal::RangeSample r;
      const hal::ReadStatus st = c.devices_.range->read(r);
      if (st == hal::ReadStatus::kNew) {
        c.counters_.range_samples.bump();
        if (r.timestamp_us == 0) r.timestamp_us = t.now_us;
        if (!s.estimator.update_range(r, t.now_us)) c.counters_.range_rejected.bump();
        s.hub.publish(topics::DistanceSensor{r.timestamp_us, r.range_m, r.valid});
        if (s.estimator.range_valid()) s.hub.publish(s.estimator.range_height());
      } else if (st == hal::ReadStatus::kFault) {
        c.counters_.range_faults.bump();
      }
    }
    if (c.devices_.flow != nullptr) {
      hal::FlowSample f;
      const hal::ReadStatus st = c.devices_.flow->read(f);
      if (st == hal::ReadStatus::kNew) {
        c.counters_.flow_samples.bump();
        if (f.timestamp_us == 0) f.timestamp_us = t.now_us;
        if (!s.estimator.update_flow(f)) c.counters_.flow_rejected.bump();
        topics::SensorOpticalFlow of{};
        of.timestamp = f.timestamp_us;
        of.integration_timespan_s = f.integration_interval_s;
        for (std::size_t i = 0; i < 2; ++i) {
          of.pixel_flow[i] = f.flow_integral_rad[i];
          of.delta_angle[i] = f.gyro_integral_rad[i];
        }
        of.quality = f.quality;
        s.hub.publish(of);
      } else if (st == hal::ReadStatus::kFault) {
        c.counters_.flow_faults.bump();
      }
    }

    const vehicle::Outputs v = outputs_of(s.hub);
    s.estimator.update_slow(dt, v.state == vehicle::ArmState::kFlying);
    publish_estimate(s, t.now_us);

    stages::PositionInput in;
    in.now_us = t.now_us;
    in.dt_us = dt_us;
    in.vehicle = v;
    in.position = stages::local_position_of(latest<topics::VehicleLocalPosition>(s.hub));
    in.q = stages::quat_of(latest<topics::VehicleAttitude>(s.hub).q);
    in.sticks = sticks_of(s.hub);
    in.yaw_sp = latest<topics::VehicleAttitudeSetpoint>(s.hub).yaw_body;
    in.collective = latest<topics::VehicleRatesSetpoint>(s.hub).thrust;
    in.capture_new = s.capture_sub_position.update(&in.capture);
    in.capture_generation = s.capture_sub_position.last_generation();
    autonomy::Setpoint guidance;
    if (stages::PositionStage::wants_guidance(in)) {
      sync_network(s);
      topics::GuidanceSetpoint g;
      guidance = s.network.setpoint(t.now_us, vehicle_state(in.position, yaw_of(in.q)), g);
      s.hub.publish(g);
      in.guidance = &guidance;
    }
    s.hub.publish(s.position.update(in));
    if (s.position.hover_updated()) s.hub.publish(s.position.hover(t.now_us));
  }

  static void sync_network(Internals& s) {
    topics::HoldCapture hc;
    if (s.capture_sub_network.update(&hc)) s.network.sync(hc);
  }

  static autonomy::VehicleState vehicle_state(const stages::LocalPosition& pe, float yaw) {
    autonomy::VehicleState st;
    st.position_ned_m = pe.position_ned_m;
    st.height_agl_m = pe.height_agl_m;
    st.yaw_rad = yaw;
    st.valid = pe.xy_valid && pe.z_valid;
    return st;
  }

  static void telemetry(void* ctx, const scheduler::TaskTick& t) {
    Internals& s = *static_cast<Internals*>(ctx);
    FlightCore& c = s.core;
    Telemetry& tm = c.telemetry_;
    tm.time_us = t.now_us;
    const topics::VehicleAttitude att = latest<topics::VehicleAttitude>(s.hub);
    const math::Euler<float> e = math::euler_from_quat(stages::quat_of(att.q));
    tm.euler_deg = {e.roll * kRadToDeg, e.pitch * kRadToDeg, e.yaw * kRadToDeg};
    const topics::VehicleAngularVelocity r = latest<topics::VehicleAngularVelocity>(s.hub);
    tm.rates_dps = {r.xyz[0] * kRadToDeg, r.xyz[1] * kRadToDeg, r.xyz[2] * kRadToDeg};
    const topics::VehicleRatesSetpoint rsp = latest<topics::VehicleRatesSetpoint>(s.hub);
    tm.rate_sp_dps = {rsp.roll * kRadToDeg, rsp.pitch * kRadToDeg, rsp.yaw * kRadToDeg};
    const math::Euler<float> esp =
        math::euler_from_quat(stages::quat_of(latest<topics::VehicleAttitudeSetpoint>(s.hub).q_d));
    tm.euler_sp_deg = {esp.roll * kRadToDeg, esp.pitch * kRadToDeg, esp.yaw * kRadToDeg};
    const stages::LocalPosition pe = stages::local_position_of(latest<topics::VehicleLocalPosition>(s.hub));
    tm.position_ned_m = {pe.position_ned_m.x(), pe.position_ned_m.y(), pe.position_ned_m.z()};
    tm.velocity_ned_m_s = {pe.velocity_ned_m_s.x(), pe.velocity_ned_m_s.y(), pe.velocity_ned_m_s.z()};
    tm.altitude_m = pe.height_agl_m;
    tm.collective = rsp.thrust;
    tm.motor_count = control::kMotorCount;
    tm.attitude_valid = att.valid;
    tm.altitude_valid = pe.z_valid;
    tm.position_valid = pe.xy_valid;
    const topics::SensorsStatusImu imu = imu_status(s.hub);
    tm.gyro_calibrated = imu.calibrated;
    tm.mixer_saturated = latest<topics::ControlAllocatorStatus>(s.hub).saturated;
    tm.vehicle = outputs_of(s.hub);
    tm.sticks = sticks_of(s.hub);
    const uint64_t rc_us = rc_last_us(s.hub);
    tm.imu_age_us = imu.last_sample_us == vehicle::kNever ? UINT64_MAX : t.now_us - imu.last_sample_us;
    tm.rc_age_us = rc_us == vehicle::kNever ? UINT64_MAX : t.now_us - rc_us;
  }

  static void cli(void* ctx, const scheduler::TaskTick&) {
    static_cast<Internals*>(ctx)->core.poll_cli();
  }

  // Network slot (sliced): while autonomous mode is selected and a camera and engine are
  // given, each job grabs a frame, runs the int8 network options.network_slice_macs per slice
  // and hands the outputs, stamped with the frame's capture time and the estimate at capture,
  // to the guidance. Otherwise a job is one empty slice.
  static bool network(void* ctx, const scheduler::TaskTick& t) {
    Internals& s = *static_cast<Internals*>(ctx);
    FlightCore& c = s.core;
    sync_network(s);
    const stages::NetworkDevices dev{c.devices_.camera, c.devices_.network, c.options_.network_slice_macs};
    const bool wanted = outputs_of(s.hub).mode == vehicle::Mode::kAutonomous;
    const autonomy::VehicleState now_state =
        vehicle_state(stages::local_position_of(latest<topics::VehicleLocalPosition>(s.hub)),
                      yaw_of(stages::quat_of(latest<topics::VehicleAttitude>(s.hub).q)));
    topics::NetworkOutput out;
    bool inferred = false;
    const bool done = s.network.slice(t.now_us, dev, wanted, now_state, out, &inferred);
    if (inferred) s.hub.publish(out);
    return done;
  }
};

void apply_params(Internals& s) {
  params::ParamStore& ps = s.core.params_;
  const ParamHandles& h = s.h;
  s.param_generation = ps.generation();
  s.rate_max_rp = ps.get_float(h.rate_max_rp);
  s.rate_max_yaw = ps.get_float(h.rate_max_yaw);
  s.rate_expo = ps.get_float(h.rate_expo);
  s.angle_max = ps.get_float(h.angle_max);
  s.climb_max = ps.get_float(h.climb_max);
  s.vel_max = ps.get_float(h.vel_max);
  s.thr_deadband = ps.get_float(h.thr_deadband);
  s.hover_thr = ps.get_float(h.hover_thr);
  s.motor_idle = ps.get_float(h.motor_idle);
  s.land_speed = ps.get_float(h.land_speed);
  s.fs_descend = ps.get_float(h.fs_descend);

  bool ok = true;
  const uint32_t loop = static_cast<uint32_t>(ps.get_int(h.loop_rate));
  if (s.core.scheduler_.task_count() > 0 && s.core.scheduler_.loop_rate_hz() != loop) {
    ok = ok && static_cast<bool>(s.core.scheduler_.set_loop_rate_hz(loop));
  }

  control::RateControllerConfig rc;
  for (std::size_t i = 0; i < 3; ++i) {
    rc.kp[i] = ps.get_float(h.rate_p[i]);
    rc.ki[i] = ps.get_float(h.rate_i[i]);
    rc.kd[i] = i < 2 ? ps.get_float(h.rate_d[i]) : 0.0f;
    rc.integrator_limit[i] = ps.get_float(h.rate_i_limit);
  }
  rc.sample_rate_hz = static_cast<float>(loop);
  rc.gyro_lpf_hz = ps.get_float(h.gyro_lpf_hz);
  rc.dterm_lpf_hz = ps.get_float(h.dterm_lpf_hz);
  // A cutoff at or above Nyquist of the loop rate is refused by the controller: the previous
  // configuration stays and params are reported invalid (pre-arm check "params_invalid").
  ok = ok && static_cast<bool>(s.rate.configure(rc));
  s.rate.set_descent(s.hover_thr, s.fs_descend);

  control::AttitudeControllerConfig ac;
  const float rp = ps.get_float(h.att_p_rp);
  const float lim = ps.get_float(h.att_rate_max) * kDegToRad;
  ac.kp[0] = rp;
  ac.kp[1] = rp;
  ac.kp[2] = ps.get_float(h.att_p_yaw);
  ac.rate_limit[0] = lim;
  ac.rate_limit[1] = lim;
  ac.rate_limit[2] = s.rate_max_yaw * kDegToRad;
  ok = ok && static_cast<bool>(s.attitude.configure(ac));
  stages::ModeManagerConfig mmc;
  mmc.rate_max_rp_dps = s.rate_max_rp;
  mmc.rate_max_yaw_dps = s.rate_max_yaw;
  mmc.rate_expo = s.rate_expo;
  mmc.angle_max_deg = s.angle_max;
  mmc.hover_thr = s.hover_thr;
  mmc.fs_descend = s.fs_descend;
  s.mode.configure(mmc);

  stages::MixerStageConfig mc;
  mc.airmode = ps.get_int(h.airmode) != 0;
  mc.motor_idle = s.motor_idle;
  s.mixer.configure(mc);

  stages::EstimatorConfig ec;
  ec.ahrs_kp = ps.get_float(h.ahrs_kp);
  ec.ahrs_ki = ps.get_float(h.ahrs_ki);
  ec.acc_comp = ps.get_int(h.ahrs_acc_comp) != 0;
  s.estimator.configure(ec);

  control::AltitudeControllerConfig alt;
  alt.kp_pos = ps.get_float(h.alt_p);
  alt.kp_vel = ps.get_float(h.alt_vel_p);
  alt.ki_vel = ps.get_float(h.alt_vel_i);
  alt.climb_rate_max = s.climb_max;
  alt.descent_rate_max = s.climb_max > s.land_speed ? s.climb_max : s.land_speed;
  alt.hover_thrust = s.hover_thr;
  ok = ok && static_cast<bool>(s.position.configure_altitude(alt));

  control::PositionControllerConfig pc;
  pc.kp_xy = ps.get_float(h.pos_p);
  pc.kp_z = alt.kp_pos;
  pc.speed_max_xy = s.vel_max;
  pc.speed_max_up = s.climb_max;
  pc.speed_max_down = alt.descent_rate_max;
  ok = ok && static_cast<bool>(s.position.configure_position(pc));
  control::VelocityControllerConfig vc;
  vc.kp_xy = ps.get_float(h.vel_p);
  vc.ki_xy = ps.get_float(h.vel_i);
  vc.kp_z = alt.kp_vel;
  vc.ki_z = alt.ki_vel;
  vc.hover_thrust = s.hover_thr;
  vc.tilt_max_rad = ps.get_float(h.tilt_max_auto) * kDegToRad;
  ok = ok && static_cast<bool>(s.position.configure_velocity(vc));
  s.position.set_limits(stages::PositionLimits{s.thr_deadband, s.climb_max, s.vel_max, s.land_speed});

  vehicle::Config vcfg = s.core.vehicle_.config();
  vcfg.max_arm_tilt_deg = ps.get_float(h.arm_max_tilt);
  vcfg.arm_throttle_max = ps.get_float(h.arm_thr_max);
  vcfg.auto_disarm_ms = static_cast<uint32_t>(ps.get_int(h.auto_disarm_ms));
  vcfg.trigger_ms[static_cast<std::size_t>(vehicle::Failsafe::kSensorTimeout)] =
      static_cast<uint32_t>(ps.get_int(h.imu_timeout_ms));
  vcfg.trigger_ms[static_cast<std::size_t>(vehicle::Failsafe::kPilotLinkLoss)] =
      static_cast<uint32_t>(ps.get_int(h.rc_timeout_ms));
  s.core.vehicle_.set_config(vcfg);

  const uint32_t cal_samples =
      static_cast<uint32_t>(static_cast<uint64_t>(ps.get_int(h.gyro_cal_ms)) * loop / 1000u);
  s.imu_filter.configure(stages::ImuFilterConfig{cal_samples});
  autonomy::GuidanceConfig gc = s.network.config();
  gc.speed_max_m_s = ps.get_float(h.auto_speed);
  gc.yaw_rate_max_rad_s = ps.get_float(h.auto_yaw_rate) * kDegToRad;
  gc.step_period_s = autonomy::kDefaultStepPeriodS / ps.get_float(h.auto_pace);
  gc.height_min_m = ps.get_float(h.auto_h_min);
  gc.height_max_m = ps.get_float(h.auto_h_max);
  gc.waypoint_max_m = ps.get_float(h.auto_wp_max);
  gc.max_age_us = static_cast<uint64_t>(ps.get_int(h.auto_max_age_ms)) * 1000u;
  gc.frame = ps.get_int(h.auto_wp_frame) == 0 ? autonomy::WaypointFrame::kWorldNed
                                               : autonomy::WaypointFrame::kHeading;
  gc.yaw_source = ps.get_int(h.auto_yaw_src) == 0 ? autonomy::YawSource::kQuaternion
                                                   : autonomy::YawSource::kBearing;
  gc.fence_radius_m = ps.get_float(h.auto_fence);
  // An empty band (floor at or above the ceiling) is refused: params invalid, pre-arm says so.
  ok = ok && static_cast<bool>(s.network.configure(gc));

  s.params_valid = ok;
}

namespace {
bool resolve(const params::ParamStore& ps, const char* name, params::Type type, params::Handle& out) {
  const auto r = ps.handle(name, type);
  if (!r) return false;
  out = *r;
  return true;
}
}  // namespace

bool resolve_handles(Internals& s) {
  using params::Type;
  const params::ParamStore& ps = s.core.params_;
  ParamHandles& h = s.h;
  bool ok = true;
  ok &= resolve(ps, "rate_max_rp", Type::kFloat, h.rate_max_rp);
  ok &= resolve(ps, "rate_max_yaw", Type::kFloat, h.rate_max_yaw);
  ok &= resolve(ps, "rate_expo", Type::kFloat, h.rate_expo);
  ok &= resolve(ps, "angle_max", Type::kFloat, h.angle_max);
  ok &= resolve(ps, "climb_max", Type::kFloat, h.climb_max);
  ok &= resolve(ps, "vel_max", Type::kFloat, h.vel_max);
  ok &= resolve(ps, "thr_deadband", Type::kFloat, h.thr_deadband);
  ok &= resolve(ps, "hover_thr", Type::kFloat, h.hover_thr);
  ok &= resolve(ps, "motor_idle", Type::kFloat, h.motor_idle);
  ok &= resolve(ps, "land_speed", Type::kFloat, h.land_speed);
  ok &= resolve(ps, "fs_descend", Type::kFloat, h.fs_descend);
  ok &= resolve(ps, "imu_timeout_ms", Type::kInt32, h.imu_timeout_ms);
  ok &= resolve(ps, "rc_timeout_ms", Type::kInt32, h.rc_timeout_ms);
  ok &= resolve(ps, "arm_max_tilt", Type::kFloat, h.arm_max_tilt);
  ok &= resolve(ps, "arm_thr_max", Type::kFloat, h.arm_thr_max);
  ok &= resolve(ps, "auto_disarm_ms", Type::kInt32, h.auto_disarm_ms);
  ok &= resolve(ps, "gyro_cal_ms", Type::kInt32, h.gyro_cal_ms);
  ok &= resolve(ps, "loop_rate", Type::kInt32, h.loop_rate);
  ok &= resolve(ps, "rate_roll_p", Type::kFloat, h.rate_p[0]);
  ok &= resolve(ps, "rate_roll_i", Type::kFloat, h.rate_i[0]);
  ok &= resolve(ps, "rate_roll_d", Type::kFloat, h.rate_d[0]);
  ok &= resolve(ps, "rate_pitch_p", Type::kFloat, h.rate_p[1]);
  ok &= resolve(ps, "rate_pitch_i", Type::kFloat, h.rate_i[1]);
  ok &= resolve(ps, "rate_pitch_d", Type::kFloat, h.rate_d[1]);
  ok &= resolve(ps, "rate_yaw_p", Type::kFloat, h.rate_p[2]);
  ok &= resolve(ps, "rate_yaw_i", Type::kFloat, h.rate_i[2]);
  h.rate_d[2] = h.rate_d[1];
  ok &= resolve(ps, "rate_i_limit", Type::kFloat, h.rate_i_limit);
  ok &= resolve(ps, "gyro_lpf_hz", Type::kFloat, h.gyro_lpf_hz);
  ok &= resolve(ps, "dterm_lpf_hz", Type::kFloat, h.dterm_lpf_hz);
  ok &= resolve(ps, "att_p_rp", Type::kFloat, h.att_p_rp);
  ok &= resolve(ps, "att_p_yaw", Type::kFloat, h.att_p_yaw);
  ok &= resolve(ps, "att_rate_max", Type::kFloat, h.att_rate_max);
  ok &= resolve(ps, "airmode", Type::kBool, h.airmode);
  ok &= resolve(ps, "ahrs_kp", Type::kFloat, h.ahrs_kp);
  ok &= resolve(ps, "ahrs_ki", Type::kFloat, h.ahrs_ki);
  ok &= resolve(ps, "ahrs_acc_comp", Type::kBool, h.ahrs_acc_comp);
  ok &= resolve(ps, "alt_p", Type::kFloat, h.alt_p);
  ok &= resolve(ps, "alt_vel_p", Type::kFloat, h.alt_vel_p);
  ok &= resolve(ps, "alt_vel_i", Type::kFloat, h.alt_vel_i);
  ok &= resolve(ps, "pos_p", Type::kFloat, h.pos_p);
  ok &= resolve(ps, "vel_p", Type::kFloat, h.vel_p);
  ok &= resolve(ps, "vel_i", Type::kFloat, h.vel_i);
  ok &= resolve(ps, "tilt_max_auto", Type::kFloat, h.tilt_max_auto);
  ok &= resolve(ps, "auto_speed", Type::kFloat, h.auto_speed);
  ok &= resolve(ps, "auto_yaw_rate", Type::kFloat, h.auto_yaw_rate);
  ok &= resolve(ps, "auto_pace", Type::kFloat, h.auto_pace);
  ok &= resolve(ps, "auto_h_min", Type::kFloat, h.auto_h_min);
  ok &= resolve(ps, "auto_h_max", Type::kFloat, h.auto_h_max);
  ok &= resolve(ps, "auto_wp_max", Type::kFloat, h.auto_wp_max);
  ok &= resolve(ps, "auto_max_age_ms", Type::kInt32, h.auto_max_age_ms);
  ok &= resolve(ps, "auto_wp_frame", Type::kEnum, h.auto_wp_frame);
  ok &= resolve(ps, "auto_yaw_src", Type::kEnum, h.auto_yaw_src);
  ok &= resolve(ps, "auto_fence", Type::kFloat, h.auto_fence);
  return ok;
}

// ---- FlightCore ----------------------------------------------------------------------------
namespace {
// Stands in when a board passes no clock; init() then refuses with kMissingDevice.
class NullClock final : public hal::Clock {
 public:
  uint64_t now_us() const override { return 0; }
};
const NullClock kNullClock;
}  // namespace

FlightCore::FlightCore(const Devices& devices, const Options& options)
    : devices_(devices),
      options_(options),
      scheduler_(devices.clock != nullptr ? *devices.clock : kNullClock) {
  console::Cli::Config cli;
  cli.version = "canopy 0.1.0";
  cli.echo = options.cli_echo;
  in_ = new (storage_.data()) Internals(*this, devices.console, cli);
}

FlightCore::~FlightCore() { in_->~Internals(); }

Status<InitError> FlightCore::init() {
  if (devices_.clock == nullptr || devices_.imu == nullptr || devices_.esc == nullptr) {
    return unexpected(InitError::kMissingDevice);
  }
  if (!params_.add_group(kFlightParams)) return unexpected(InitError::kParams);
  if (!params_.add_group(kControlParams)) return unexpected(InitError::kParams);
  if (!params_.add_group(kAutonomyParams)) return unexpected(InitError::kParams);
  if (devices_.storage != nullptr) {
    load_report_ = params_.load(*devices_.storage);
  } else {
    load_report_ = params::LoadReport{};
  }
  if (!resolve_handles(*in_)) return unexpected(InitError::kParams);

  Internals& s = *in_;
  s.network.set_present(devices_.camera != nullptr && devices_.network != nullptr);
  const std::array<scheduler::TaskDef, 9> tasks{
      scheduler::chain_task("imu", kBudgetImuUs, &Tasks::imu, &s),
      scheduler::chain_task("rate", kBudgetRateUs, &Tasks::rate, &s),
      scheduler::chain_task("motors", kBudgetMotorsUs, &Tasks::motors, &s),
      scheduler::periodic_task("rx", kRxRateHz, kPrioRx, kBudgetRxUs, &Tasks::rx, &s),
      scheduler::periodic_task("attitude", kAttitudeRateHz, kPrioAttitude, kBudgetAttitudeUs,
                               &Tasks::attitude, &s),
      scheduler::periodic_task("position", kPositionRateHz, kPrioPosition, kBudgetPositionUs,
                               &Tasks::position, &s),
      scheduler::periodic_task("telemetry", kTelemetryRateHz, kPrioTelemetry, kBudgetTelemetryUs,
                               &Tasks::telemetry, &s),
      scheduler::periodic_task("cli", kCliRateHz, kPrioCli, kBudgetCliUs, &Tasks::cli, &s),
      scheduler::sliced_task("network", kNetworkRateHz, kPrioNetwork, kBudgetNetworkSliceUs,
                             &Tasks::network, &s),
  };
  uint32_t loop = static_cast<uint32_t>(params_.get_int(s.h.loop_rate));
  if (!scheduler_.init(tasks, loop)) return unexpected(InitError::kScheduler);
  scheduler_.set_measurement_clock(devices_.measure_clock);
  scheduler_.set_chain_locked_to_samples(options_.chain_locked_to_imu);
  apply_params(s);
  publish_vehicle_status(devices_.clock->now_us());
  Tasks::publish_estimate(s, devices_.clock->now_us());
  if (!register_cli(*this, s)) return unexpected(InitError::kConsole);
  if (options_.cli_greet && devices_.console != nullptr) s.cli.greet();
  return {};
}

const params::LoadReport& FlightCore::load_report() const { return load_report_; }

const topics::Hub& FlightCore::topics() const { return in_->hub; }

const NetworkStatus& FlightCore::network_status() const { return in_->network.status(); }

void FlightCore::publish_vehicle_status(uint64_t now_us) {
  const vehicle::Outputs& o = vehicle_.outputs();
  topics::VehicleStatus st{};
  st.timestamp = now_us;
  st.arming_state = static_cast<uint8_t>(o.state);
  st.nav_state = static_cast<uint8_t>(o.mode);
  st.failsafe_action = static_cast<uint8_t>(o.action);
  st.failsafe_flags = o.failsafes;
  st.failsafe = o.action != vehicle::FailsafeAction::kNone;
  in_->hub.publish(st);
  topics::FailsafeFlags f{};
  f.timestamp = now_us;
  f.imu_timeout = o.failsafe(vehicle::Failsafe::kSensorTimeout);
  f.manual_control_signal_lost = o.failsafe(vehicle::Failsafe::kPilotLinkLoss);
  f.params_invalid = !in_->params_valid;
  in_->hub.publish(f);
}

std::size_t FlightCore::run_until(uint64_t now_us) { return scheduler_.run_until(now_us); }

bool FlightCore::run_once() { return scheduler_.run_once(); }

void FlightCore::on_gyro_sample(uint64_t t_us) { scheduler_.notify_gyro_sample(t_us); }

}  // namespace canopy::flight

#include "firmware/flight/flight.hpp"

#include <cmath>
#include <new>

#include "firmware/flight/internals.hpp"
#include "nn/engine/engine.hpp"

namespace canopy::flight {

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

bool register_cli(FlightCore& core, Internals& s);

struct Tasks {
  // Reads every stage's parameters into its settings; at init and whenever the store changes.
  // params_valid (pre-arm "params_invalid") is false when a stage refused its settings (a
  // filter cutoff at or above Nyquist, an empty height band, a loop rate the scheduler cannot
  // run); that stage keeps its previous configuration.
  static void configure(Internals& s) {
    FlightCore& c = s.core;
    const params::ParamStore& ps = c.params_;
    s.param_generation = ps.generation();
    CoreParams core;
    stages::ModeManagerParams mode;
    stages::PositionParams position;
    stages::MixerParams mixer;
    stages::RateParams rate;
    vehicle::VehicleParams veh;
    stages::ImuFilterParams imu;
    stages::AttitudeParams att;
    stages::EstimatorParams est;
    stages::NetworkParams net;
    battery::BatteryParams bat;
    params::read(ps, kCoreParams, core);
    params::read(ps, battery::kBatteryParams, bat);
    params::read(ps, stages::kModeManagerParams, mode);
    params::read(ps, stages::kPositionParams, position);
    params::read(ps, stages::kMixerParams, mixer);
    params::read(ps, stages::kRateParams, rate);
    params::read(ps, vehicle::kVehicleParams, veh);
    params::read(ps, stages::kImuFilterParams, imu);
    params::read(ps, stages::kAttitudeParams, att);
    params::read(ps, stages::kEstimatorParams, est);
    params::read(ps, stages::kNetworkParams, net);

    bool ok = true;
    const auto loop = static_cast<uint32_t>(core.loop_rate);
    if (c.scheduler_.task_count() > 0 && c.scheduler_.loop_rate_hz() != loop) {
      ok = static_cast<bool>(c.scheduler_.set_loop_rate_hz(loop)) && ok;
    }
    s.imu_filter.configure(imu, loop);
    s.estimator.configure(est);
    s.mode.configure(mode, position.hover_thr, rate.fs_descend);
    ok = static_cast<bool>(s.attitude.configure(att, mode.rate_max_yaw_dps)) && ok;
    ok = static_cast<bool>(s.rate.configure(rate, loop, position.hover_thr)) && ok;
    s.mixer.configure(mixer);
    ok = static_cast<bool>(s.position.configure(position)) && ok;
    ok = static_cast<bool>(s.network.configure(net)) && ok;
    vehicle::Config vc = vehicle::with_params(c.vehicle_.config(), veh);
    vc.trigger_ms[static_cast<std::size_t>(vehicle::Failsafe::kBatteryTelemetryLoss)] =
        static_cast<uint32_t>(bat.timeout_ms);
    c.vehicle_.set_config(vc);
    s.battery.configure(bat);
    s.params_valid = ok;
  }

  // Registers every table (the order `get` lists them in).
  static bool register_params(params::ParamStore& ps) {
    return ps.add_group(kCoreParams.defs) && ps.add_group(stages::kModeManagerParams.defs) &&
           ps.add_group(stages::kPositionParams.defs) && ps.add_group(stages::kMixerParams.defs) &&
           ps.add_group(stages::kRateParams.defs) && ps.add_group(vehicle::kVehicleParams.defs) &&
           ps.add_group(stages::kImuFilterParams.defs) &&
           ps.add_group(stages::kAttitudeParams.defs) &&
           ps.add_group(stages::kEstimatorParams.defs) && ps.add_group(stages::kNetworkParams.defs) &&
           ps.add_group(battery::kBatteryParams.defs);
  }

  // Chain 1: IMU read, gyro calibration, attitude fusion, position prediction.
  static void imu(void* ctx, const scheduler::TaskTick& t) {
    Internals& s = *static_cast<Internals*>(ctx);
    FlightCore& c = s.core;
    const bool armed = outputs_of(s.imu_in.status.get()).armed();
    hal::ImuSample sample;
    const hal::ReadStatus st = c.devices_.imu->read(sample);
    // Both written straight into the topics (sensor_combined only on a new sample).
    topics::Topic<topics::SensorCombined>& sensor = s.hub.get<topics::SensorCombined>();
    stages::ImuEvent ev = stages::ImuEvent::kNone;
    sensor.publish_in_place_if([&](topics::SensorCombined& m) {
      ev = s.imu_filter.update(st, sample, t.now_us, armed, m);
      return ev == stages::ImuEvent::kNew;
    });
    s.hub.get<topics::SensorsStatusImu>().publish_in_place(
        [&](topics::SensorsStatusImu& m) { s.imu_filter.status(t.now_us, m); });
    if (ev == stages::ImuEvent::kFault) c.counters_.imu_faults.bump();
    if (ev == stages::ImuEvent::kRejected) c.counters_.imu_rejected.bump();
    if (ev != stages::ImuEvent::kNew) return;
    c.counters_.imu_samples.bump();
    const topics::SensorCombined& sc = sensor.latest();
    s.sensor_check.gyro(sample.gyro_rad_s, sc.timestamp);
    // A stuck gyro (vehicle::Failsafe::kGyroStuck) would turn the attitude estimate at the rate
    // it stuck at: the estimate freezes instead, as it does when the IMU is lost.
    if (s.sensor_check.gyro_frozen_us() > gyro_stuck_us(c)) return;
    if (!s.estimator.update_imu(sc, armed)) return;
    publish_estimate(s, t.now_us);
  }

  static uint64_t gyro_stuck_us(const FlightCore& c) {
    return uint64_t{c.vehicle_.config().trigger_ms[static_cast<std::size_t>(vehicle::Failsafe::kGyroStuck)]} * 1000u;
  }

  static void publish_estimate(Internals& s, uint64_t now_us) {
    // Written straight into the topics (every field; see Topic::publish_in_place).
    const stages::Estimator& e = s.estimator;
    s.hub.get<topics::VehicleAttitude>().publish_in_place(
        [&](topics::VehicleAttitude& m) { e.attitude(now_us, m); });
    s.hub.get<topics::VehicleAngularVelocity>().publish_in_place(
        [&](topics::VehicleAngularVelocity& m) { e.angular_velocity(now_us, m); });
    s.hub.get<topics::VehicleLocalPosition>().publish_in_place(
        [&](topics::VehicleLocalPosition& m) { e.local_position(now_us, m); });
  }

  // Chain 2: the rate stage (rate PID, or the open-loop IMU-loss descent).
  static void rate(void* ctx, const scheduler::TaskTick& t) {
    Internals& s = *static_cast<Internals*>(ctx);
    Internals::RateIn& rin = s.rate_in;
    const vehicle::Outputs v = outputs_of(rin.status.get());
    const topics::VehicleRatesSetpoint& sp = rin.rates.get();
    const topics::HoverThrustEstimate& hover = rin.hover.get();
    const topics::RangeHeight& rh = rin.range.get();
    const bool have_range = rin.range.published();
    // A sample with a time step this tick (the estimator integrated it; the first has none).
    topics::SensorCombined sc{};
    const bool imu_new = rin.sensor.update(&sc) && sc.gyro_integral_dt != 0;
    // Built in one initialiser: every member written once.
    const stages::RateInput in{
        .now_us = t.now_us,
        .arm_count = rin.capture.get().arm_count,
        .armed = v.armed(),
        .flying = v.state == vehicle::ArmState::kFlying,
        .imu_lost = v.action == vehicle::FailsafeAction::kLevelDescend,
        .imu_new = imu_new,
        .gyro = stages::vec3_of(sc.gyro_rad),
        .dt_us = sc.gyro_integral_dt,
        .rate_sp = Vec3<float>(sp.roll, sp.pitch, sp.yaw),
        .collective = sp.thrust,
        .mixer_saturated = rin.allocator.get().saturated,
        .hover_learned = hover.hover_thrust,
        .range_fresh = have_range && t.now_us - rh.timestamp <= kRangeFreshUs,
        .range_height_m = rh.height,
        .range_climb_m_s = rh.climb_rate,
    };
    s.hub.get<topics::VehicleTorqueSetpoint>().publish_in_place_if(
        [&](topics::VehicleTorqueSetpoint& m) { return s.rate.update(in, m); });
  }

  // Chain 3: the mixer/ESC stage (a new torque setpoint is mixed; the ESC gets a command).
  static void motors(void* ctx, const scheduler::TaskTick& t) {
    Internals& s = *static_cast<Internals*>(ctx);
    FlightCore& c = s.core;
    topics::VehicleTorqueSetpoint sp;
    if (s.motors_in.torque.update(&sp)) {
      // Published when it changes (the flag is read every tick; a message only on news).
      const bool saturated = s.mixer.mix(sp);
      if (saturated != s.saturated_published) {
        s.saturated_published = saturated;
        s.hub.publish(s.mixer.allocator_status(sp.timestamp));
      }
    }
    const hal::MotorCommand& cmd = s.mixer.command(t.now_us, outputs_of(s.motors_in.status.get()).armed());
    c.devices_.esc->write(cmd);
    c.counters_.motor_writes.bump();
    for (std::size_t i = 0; i < control::kMotorCount; ++i) c.telemetry_.motors[i] = cmd.output[i];
    s.hub.get<topics::ActuatorMotors>().publish_in_place(
        [&](topics::ActuatorMotors& m) { s.mixer.actuator_motors(cmd, m); });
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

    Internals::AttitudeIn& ain = s.attitude_in;
    const topics::VehicleAttitude& att = ain.attitude.get();
    const Quat<float> q = stages::quat_of(att.q);
    const stages::LocalPosition pe = stages::local_position_of(ain.position.get());
    const float cos_tilt = cos_tilt_of(q);
    const topics::ManualControlSetpoint& manual = ain.sticks.get();
    const hal::PilotSticks sticks = sticks_of(manual);
    const topics::SensorsStatusImu& imu = ain.imu.get();
    vehicle::Inputs in;
    in.now_us = t.now_us;
    in.imu_last_us = imu.last_sample_us;
    in.rc_last_us = manual.timestamp;
    in.range_last_us = s.sensor_check.range_live_us();
    in.flow_last_us = s.flow_last_us;
    // The gyro's frozen time is counted in sample time, so an IMU that stops is an IMU timeout,
    // not a stuck gyro.
    const uint64_t frozen = s.sensor_check.gyro_frozen_us();
    in.gyro_moved_us = imu.last_sample_us == vehicle::kNever ? vehicle::kNever
                       : t.now_us > frozen                  ? t.now_us - frozen
                                                            : 0;
    in.battery_last_us = s.battery.last_sample_us();
    in.battery_warning = static_cast<uint8_t>(s.battery.warning());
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
      const topics::RangeHeight& rh = ain.range.get();
      in.altitude_valid = ain.range.published() && t.now_us - rh.timestamp <= kRangeFreshUs;
      in.altitude_m = rh.height;
      in.climb_rate_m_s = rh.climb_rate;
    }
    (void)c.vehicle_.update(in);
    detect_crash(s, t.now_us, in.tilt_deg, pe);
    const vehicle::Outputs v = c.vehicle_.outputs();
    c.publish_vehicle_status(t.now_us);

    const bool outer_new = ain.outer.update();
    const stages::ModeInput mi{
        .now_us = t.now_us,
        .dt_s = dt,
        .vehicle = v,
        .q = q,
        .position = pe,
        .sticks = sticks,
        .outer = ain.outer.get(),
        .outer_new = outer_new,
    };
    stages::ModeOutput& mo = s.mode_out;   // every field rewritten (capture when captured)
    s.mode.update(mi, mo);
    if (mo.captured) s.hub.publish(mo.capture);
    const topics::VehicleRatesSetpoint rates =
        mo.attitude.rates_direct ? mo.rates : s.attitude.update(t.now_us, q, mo.attitude);
    s.hub.publish(mo.attitude);
    s.hub.publish(rates);
  }

  // A crash disarms at once, named (vehicle::DisarmReason::kCrash*).
  static void detect_crash(Internals& s, uint64_t now_us, float tilt_deg, const stages::LocalPosition& pe) {
    const vehicle::Outputs& v = s.core.vehicle_.outputs();
    const topics::SensorCombined& sc = s.attitude_in.sensor.get();
    stages::CrashInput ci;
    ci.now_us = now_us;
    ci.armed = v.armed();
    ci.in_air = v.state == vehicle::ArmState::kFlying;
    ci.tilt_deg = tilt_deg;
    ci.accel_m_s2 = stages::vec3_of(sc.accelerometer_m_s2);
    ci.gyro_rad_s = stages::vec3_of(sc.gyro_rad);
    ci.speed_m_s = pe.z_valid || pe.xy_valid ? pe.velocity_ned_m_s.norm() : 0.0f;
    ci.collective = s.mode.collective();
    switch (s.crash.update(ci)) {
      case stages::Crash::kNone: return;
      case stages::Crash::kFlip: s.core.vehicle_.crash(vehicle::DisarmReason::kCrashFlip); return;
      case stages::Crash::kFreeFall: s.core.vehicle_.crash(vehicle::DisarmReason::kCrashFreeFall); return;
      case stages::Crash::kImpact: s.core.vehicle_.crash(vehicle::DisarmReason::kCrashImpact); return;
    }
  }

  // 100 Hz: slow sensors into the estimator, then the position stage (and, in autonomous mode,
  // the guidance's setpoint from the network stage).
  static void position(void* ctx, const scheduler::TaskTick& t) {
    Internals& s = *static_cast<Internals*>(ctx);
    FlightCore& c = s.core;
    if (c.params_.generation() != s.param_generation) configure(s);
    const uint32_t dt_us = s.last_pos_us == 0 ? kUsPerSec / kPositionRateHz
                                              : clamp_dt(t.now_us - s.last_pos_us);
    s.last_pos_us = t.now_us;
    const float dt = static_cast<float>(dt_us) * 1e-6f;

    if (c.devices_.battery != nullptr) {
      hal::BatterySample b;
      const hal::ReadStatus st = c.devices_.battery->read(b);
      bool publish = false;
      if (st == hal::ReadStatus::kNew) {
        if (s.battery.update(b, t.now_us)) {
          c.counters_.battery_samples.bump();
          publish = true;
        } else {
          c.counters_.battery_rejected.bump();
        }
      }
      const bool connected = s.battery.connected(t.now_us);
      if (publish || connected != s.battery_connected) s.hub.publish(s.battery.status(t.now_us));
      s.battery_connected = connected;
    }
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
        const bool flying = outputs_of(s.position_in.status.get()).state == vehicle::ArmState::kFlying;
        // A frozen reading (vehicle::Failsafe::kRangeLoss) is not fused: the height estimate
        // goes on by dead reckoning.
        if (!s.sensor_check.range(r, t.now_us, flying) || !s.estimator.update_range(r, t.now_us)) {
          c.counters_.range_rejected.bump();
        }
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
        s.flow_last_us = t.now_us;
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

    Internals::PositionIn& pin = s.position_in;
    const vehicle::Outputs v = outputs_of(pin.status.get());
    s.estimator.update_slow(dt, v.state == vehicle::ArmState::kFlying);
    publish_estimate(s, t.now_us);

    stages::PositionInput in;
    in.now_us = t.now_us;
    in.dt_us = dt_us;
    in.vehicle = v;
    in.position = stages::local_position_of(pin.position.get());
    in.q = stages::quat_of(pin.attitude.get().q);
    in.sticks = sticks_of(pin.sticks.get());
    in.yaw_sp = pin.attitude_sp.get().yaw_body;
    in.collective = pin.rates.get().thrust;
    in.capture_new = pin.capture.update(&in.capture);
    in.capture_generation = pin.capture.last_generation();
    const topics::Topic<topics::TrajectorySetpoint>& trajectory = s.hub.get<topics::TrajectorySetpoint>();
    if (in.capture_new) s.trajectory_generation_at_capture = trajectory.generation();
    autonomy::Setpoint guidance;
    if (stages::PositionStage::wants_guidance(in)) {
      sync_network(s);
      topics::GuidanceSetpoint g;
      guidance = s.network.setpoint(t.now_us, vehicle_state(in.position, yaw_of(in.q)), g);
      s.hub.publish(g);
      in.guidance = &guidance;
    } else if (stages::PositionStage::wants_trajectory(in)) {
      const topics::TrajectorySetpoint& ts = pin.trajectory.get();
      if (trajectory.generation() > s.trajectory_generation_at_capture) {
        guidance = trajectory_target(ts, in.position, yaw_of(in.q));
        in.guidance = &guidance;
      }
    }
    s.hub.publish(s.position.update(in));
    if (s.position.hover_updated()) s.hub.publish(s.position.hover(t.now_us));
  }

  // A ground station's target as the position controller's setpoint: an axis without a
  // position (NaN) follows its velocity from where the vehicle is; NaN yaw keeps the heading.
  static autonomy::Setpoint trajectory_target(const topics::TrajectorySetpoint& ts,
                                              const stages::LocalPosition& pe, float yaw) {
    autonomy::Setpoint sp;
    sp.hold = false;
    sp.reason = autonomy::Reason::kNone;
    for (int i = 0; i < 3; ++i) {
      sp.position_ned_m[i] = std::isfinite(ts.position[i]) ? ts.position[i] : pe.position_ned_m[i];
      sp.velocity_ned_m_s[i] = std::isfinite(ts.velocity[i]) ? ts.velocity[i] : 0.0f;
    }
    sp.yaw_rad = std::isfinite(ts.yaw) ? ts.yaw : yaw;
    sp.yaw_rate_rad_s = std::isfinite(ts.yaw_rate) ? ts.yaw_rate : 0.0f;
    return sp;
  }

  static void sync_network(Internals& s) {
    topics::HoldCapture hc;
    if (s.network_in.capture.update(&hc)) s.network.sync(hc);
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
    const topics::SensorsStatusImu imu = latest(s.hub, no_imu_status());
    tm.gyro_calibrated = imu.calibrated;
    tm.mixer_saturated = latest<topics::ControlAllocatorStatus>(s.hub).saturated;
    tm.vehicle = outputs_of(s.hub);
    const topics::ManualControlSetpoint manual = latest(s.hub, no_sticks());
    tm.sticks = sticks_of(manual);
    const uint64_t rc_us = manual.timestamp;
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
    Internals::NetworkIn& nin = s.network_in;
    const bool wanted = outputs_of(nin.status.get()).mode == vehicle::Mode::kAutonomous;
    if (!wanted || dev.camera == nullptr || dev.engine == nullptr) {
      topics::NetworkOutput unused;
      bool inferred = false;
      return s.network.slice(t.now_us, dev, false, autonomy::VehicleState{}, unused, &inferred);
    }
    const autonomy::VehicleState now_state =
        vehicle_state(stages::local_position_of(nin.position.get()),
                      yaw_of(stages::quat_of(nin.attitude.get().q)));
    topics::NetworkOutput out;
    bool inferred = false;
    const bool done = s.network.slice(t.now_us, dev, wanted, now_state, out, &inferred);
    if (inferred) s.hub.publish(out);
    return done;
  }
};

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
  if (!Tasks::register_params(params_)) return unexpected(InitError::kParams);
  if (!options_.board_params.empty() && !params_.add_group(options_.board_params)) {
    return unexpected(InitError::kParams);
  }
  if (devices_.storage != nullptr) {
    load_report_ = params_.load(*devices_.storage);
  } else {
    load_report_ = params::LoadReport{};
  }

  Internals& s = *in_;
  s.network.set_present(devices_.camera != nullptr && devices_.network != nullptr);
  constexpr std::size_t kCoreTasks = 9;
  std::array<scheduler::TaskDef, kCoreTasks + kMaxBoardTasks> tasks{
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
  for (std::size_t i = 0; i < board_task_count_; ++i) tasks[kCoreTasks + i] = board_tasks_[i];
  CoreParams core;
  params::read(params_, kCoreParams, core);
  const auto loop = static_cast<uint32_t>(core.loop_rate);
  if (!scheduler_.init(std::span(tasks).first(kCoreTasks + board_task_count_), loop)) {
    return unexpected(InitError::kScheduler);
  }
  initialised_ = true;
  scheduler_.set_measurement_clock(devices_.measure_clock);
  scheduler_.set_chain_locked_to_samples(options_.chain_locked_to_imu);
  Tasks::configure(s);
  publish_vehicle_status(devices_.clock->now_us());
  Tasks::publish_estimate(s, devices_.clock->now_us());
  if (!register_cli(*this, s)) return unexpected(InitError::kConsole);
  if (options_.cli_greet && devices_.console != nullptr) s.cli.greet();
  return {};
}

Status<TaskError> FlightCore::add_task(const scheduler::TaskDef& task) {
  if (initialised_) return unexpected(TaskError::kTooLate);
  if (board_task_count_ == kMaxBoardTasks) return unexpected(TaskError::kFull);
  board_tasks_[board_task_count_++] = task;
  return {};
}

const char* to_string(TaskError e) {
  switch (e) {
    case TaskError::kTooLate: return "board task added after init";
    case TaskError::kFull: return "no room for another board task";
  }
  return "unknown task error";
}

const params::LoadReport& FlightCore::load_report() const { return load_report_; }

const topics::Hub& FlightCore::topics() const { return in_->hub; }
topics::Topic<topics::TrajectorySetpoint>& FlightCore::trajectory_input() {
  return in_->hub.get<topics::TrajectorySetpoint>();
}

const NetworkStatus& FlightCore::network_status() const { return in_->network.status(); }
const hover_thrust::Status& FlightCore::hover_status() const { return in_->position.hover_status(); }
const stages::SensorCheck& FlightCore::sensor_check() const { return in_->sensor_check; }

// Published when something changed: readers keep the latest copy (topics::SubscriptionData).
void FlightCore::publish_vehicle_status(uint64_t now_us) {
  const vehicle::Outputs& o = vehicle_.outputs();
  Internals& s = *in_;
  const bool changed = !s.status_published || o.state != s.last_status.state ||
                       o.mode != s.last_status.mode || o.action != s.last_status.action ||
                       o.failsafes != s.last_status.failsafes ||
                       s.params_valid != s.last_params_valid;
  if (!changed) return;
  s.status_published = true;
  s.last_status = o;
  s.last_params_valid = s.params_valid;
  in_->hub.publish(status_of(o, now_us));
  topics::FailsafeFlags f{};
  f.timestamp = now_us;
  f.imu_timeout = o.failsafe(vehicle::Failsafe::kSensorTimeout);
  f.manual_control_signal_lost = o.failsafe(vehicle::Failsafe::kPilotLinkLoss);
  f.params_invalid = !in_->params_valid;
  f.battery_warning = static_cast<uint8_t>(in_->battery.warning());
  f.battery_unhealthy = o.failsafe(vehicle::Failsafe::kBatteryTelemetryLoss);
  in_->hub.publish(f);
}

std::size_t FlightCore::run_until(uint64_t now_us) { return scheduler_.run_until(now_us); }

bool FlightCore::run_once() { return scheduler_.run_once(); }

void FlightCore::on_gyro_sample(uint64_t t_us) { scheduler_.notify_gyro_sample(t_us); }

}  // namespace canopy::flight

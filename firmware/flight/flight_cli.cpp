// FlightCore's CLI commands: status, arm, disarm, mode, sensors, calibrate, diff, failsafe,
// rc. The engine (line editing, get/set/save/defaults/tasks/help/version) is firmware/console.
#include <cinttypes>
#include <cmath>
#include <cstdio>
#include <cstring>

#include "firmware/flight/flight.hpp"
#include "firmware/flight/internals.hpp"

namespace canopy::flight {
namespace {

using console::Args;
using console::Output;

constexpr std::size_t kReasonText = 200;

const char* yes_no(bool b) { return b ? "yes" : "no"; }

double age_ms(uint64_t age_us) {
  return age_us == UINT64_MAX ? -1.0 : static_cast<double>(age_us) * 1e-3;
}

// "throttle_not_low, not_calibrated" into out.
void format_reasons(const vehicle::PreArmReport& r, char (&out)[kReasonText]) {
  std::size_t used = 0;
  out[0] = '\0';
  for (std::size_t i = 0; i < vehicle::kPreArmCount; ++i) {
    const auto p = static_cast<vehicle::PreArm>(i);
    if (!r.has(p)) continue;
    const int n = std::snprintf(out + used, kReasonText - used, "%s%s", used == 0 ? "" : ", ",
                                vehicle::to_string(p));
    if (n < 0 || static_cast<std::size_t>(n) >= kReasonText - used) break;
    used += static_cast<std::size_t>(n);
  }
  if (r.mode_refusal != vehicle::ModeRefusal::kNone && used + 1 < kReasonText) {
    std::snprintf(out + used, kReasonText - used, " (%s)", vehicle::to_string(r.mode_refusal));
  }
}

void format_failsafes(uint8_t mask, char (&out)[kReasonText]) {
  std::size_t used = 0;
  out[0] = '\0';
  for (std::size_t i = 0; i < vehicle::kFailsafeCount; ++i) {
    if ((mask & (1u << i)) == 0) continue;
    const auto f = static_cast<vehicle::Failsafe>(i);
    const int n = std::snprintf(out + used, kReasonText - used, "%s%s", used == 0 ? "" : ", ",
                                vehicle::to_string(f));
    if (n < 0 || static_cast<std::size_t>(n) >= kReasonText - used) break;
    used += static_cast<std::size_t>(n);
  }
  if (used == 0) std::snprintf(out, kReasonText, "none");
}

void cmd_status(void* ctx, Args, Output& out) {
  Internals& s = *static_cast<Internals*>(ctx);
  FlightCore& c = s.core;
  const uint64_t now = c.devices().clock->now_us();
  const vehicle::Vehicle& v = c.vehicle();
  const vehicle::Outputs& o = v.outputs();
  const estimation::PositionEstimate& pe = s.estimator.position().estimate();
  const math::Euler<float> e = s.estimator.ahrs().euler();
  const topics::ManualControlSetpoint manual = latest(s.hub, no_sticks());
  const hal::PilotSticks sticks = sticks_of(manual);
  const topics::SensorsStatusImu imu = latest(s.hub, no_imu_status());
  const uint64_t rc_us = manual.timestamp;
  char buf[kReasonText];

  out.println("canopy %s  board %s  uptime %.3f s  cpu load %.1f %%", "0.1.0",
              c.options().board_name, static_cast<double>(now) * 1e-6,
              static_cast<double>(c.scheduler().total_load_permille()) * 0.1);
  out.println("state %s  mode %s (switch %s)  arms %" PRIu32 "  last disarm %s",
              vehicle::to_string(o.state), vehicle::to_string(o.mode),
              vehicle::to_string(static_cast<vehicle::Mode>(sticks.mode)), v.arm_count(),
              vehicle::to_string(v.last_disarm_reason()));
  format_failsafes(o.failsafes, buf);
  out.println("failsafe %s  action %s", buf, vehicle::to_string(o.action));
  if (v.last_mode_refusal() != vehicle::ModeRefusal::kNone) {
    out.println("mode refused: %s", vehicle::to_string(v.last_mode_refusal()));
  }
  out.println("attitude roll %.1f pitch %.1f yaw %.1f deg  valid %s  bias %.4f %.4f %.4f rad/s",
              static_cast<double>(e.roll * kRadToDeg), static_cast<double>(e.pitch * kRadToDeg),
              static_cast<double>(e.yaw * kRadToDeg),
              yes_no(s.estimator.ahrs().initialised() && !s.estimator.ahrs().fast_convergence_active()),
              static_cast<double>(s.estimator.ahrs().gyro_bias().x()), static_cast<double>(s.estimator.ahrs().gyro_bias().y()),
              static_cast<double>(s.estimator.ahrs().gyro_bias().z()));
  out.println("altitude %.2f m (valid %s)  pos N %.2f E %.2f m (valid %s)  vel N %.2f E %.2f D %.2f m/s",
              static_cast<double>(pe.height_agl_m), yes_no(pe.z_valid),
              static_cast<double>(pe.position_ned_m.x()), static_cast<double>(pe.position_ned_m.y()),
              yes_no(pe.xy_valid), static_cast<double>(pe.velocity_ned_m_s.x()),
              static_cast<double>(pe.velocity_ned_m_s.y()), static_cast<double>(pe.velocity_ned_m_s.z()));
  const uint64_t rc_age = rc_us == vehicle::kNever ? UINT64_MAX : now - rc_us;
  const uint64_t imu_age = imu.last_sample_us == vehicle::kNever ? UINT64_MAX : now - imu.last_sample_us;
  out.println("rc thr %.2f roll %.2f pitch %.2f yaw %.2f arm %s  age %.1f ms   imu age %.1f ms  gyro calibrated %s",
              static_cast<double>(sticks.throttle), static_cast<double>(sticks.roll),
              static_cast<double>(sticks.pitch), static_cast<double>(sticks.yaw),
              sticks.arm ? "on" : "off", age_ms(rc_age), age_ms(imu_age), yes_no(imu.calibrated));
  const Telemetry& t = c.telemetry();
  out.println("motors %.3f %.3f %.3f %.3f  collective %.3f  mixer saturated %s", static_cast<double>(t.motors[0]),
              static_cast<double>(t.motors[1]), static_cast<double>(t.motors[2]),
              static_cast<double>(t.motors[3]), static_cast<double>(latest<topics::VehicleRatesSetpoint>(s.hub).thrust),
              yes_no(latest<topics::ControlAllocatorStatus>(s.hub).saturated));
  if (!o.armed()) {
    const vehicle::PreArmReport r = v.prearm_check();
    if (r.ok()) {
      out.println("pre-arm ok");
    } else {
      format_reasons(r, buf);
      out.println("pre-arm refused: %s", buf);
    }
  }
}

void cmd_arm(void* ctx, Args args, Output& out) {
  Internals& s = *static_cast<Internals*>(ctx);
  if (!args.empty()) {
    out.error("arm takes no arguments");
    return;
  }
  if (s.core.vehicle().outputs().armed()) {
    out.println("already armed");
    return;
  }
  const vehicle::PreArmReport r = s.core.vehicle().arm(vehicle::Source::kCommand);
  if (!r.ok()) {
    char buf[kReasonText];
    format_reasons(r, buf);
    out.error("arm refused: %s", buf);
    return;
  }
  out.println("armed (mode %s)", vehicle::to_string(s.core.vehicle().outputs().mode));
}

void cmd_disarm(void* ctx, Args args, Output& out) {
  Internals& s = *static_cast<Internals*>(ctx);
  if (!args.empty()) {
    out.error("disarm takes no arguments");
    return;
  }
  const bool was = s.core.vehicle().outputs().armed();
  s.core.vehicle().disarm(vehicle::Source::kCommand);
  out.println(was ? "disarmed" : "already disarmed");
}

void cmd_mode(void* ctx, Args args, Output& out) {
  Internals& s = *static_cast<Internals*>(ctx);
  vehicle::Vehicle& v = s.core.vehicle();
  if (args.empty()) {
    out.println("mode %s  (rate|acro, angle, althold, poshold, auto)", vehicle::to_string(v.outputs().mode));
    return;
  }
  if (args.size() > 1) {
    out.error("usage: mode [rate|angle|althold|poshold|auto]");
    return;
  }
  char name[16];
  const std::size_t n = args[0].size() < sizeof(name) - 1 ? args[0].size() : sizeof(name) - 1;
  for (std::size_t i = 0; i < n; ++i) {
    const char ch = args[0][i];
    name[i] = (ch >= 'A' && ch <= 'Z') ? static_cast<char>(ch - 'A' + 'a') : ch;
  }
  name[n] = '\0';
  vehicle::Mode m = vehicle::Mode::kAngle;
  if (args[0].size() >= sizeof(name) || !vehicle::mode_from_string(name, m)) {
    out.error("unknown mode '%.*s' (rate, angle, althold, poshold, auto)", static_cast<int>(args[0].size()),
              args[0].data());
    return;
  }
  const vehicle::ModeRefusal why = v.request_mode(m);
  if (why != vehicle::ModeRefusal::kNone) {
    out.error("mode %s refused: %s", vehicle::to_string(m), vehicle::to_string(why));
    return;
  }
  out.println("mode %s", vehicle::to_string(m));
}

void cmd_sensors(void* ctx, Args, Output& out) {
  Internals& s = *static_cast<Internals*>(ctx);
  const SensorCounters& k = s.core.sensor_counters();
  const Devices& d = s.core.devices();
  out.println("imu    samples %" PRIu32 " faults %" PRIu32 " rejected %" PRIu32 "  healthy %s", k.imu_samples.value,
              k.imu_faults.value, k.imu_rejected.value, yes_no(latest(s.hub, no_imu_status()).healthy));
  out.println("mag    %s samples %" PRIu32 " faults %" PRIu32 "", d.mag ? "present" : "absent ", k.mag_samples.value,
              k.mag_faults.value);
  out.println("range  %s samples %" PRIu32 " faults %" PRIu32 " rejected %" PRIu32 "", d.range ? "present" : "absent ",
              k.range_samples.value, k.range_faults.value, k.range_rejected.value);
  out.println("flow   %s samples %" PRIu32 " faults %" PRIu32 " rejected %" PRIu32 "", d.flow ? "present" : "absent ",
              k.flow_samples.value, k.flow_faults.value, k.flow_rejected.value);
  out.println("rc     %s samples %" PRIu32 " faults %" PRIu32 "", d.pilot ? "present" : "absent ", k.rc_samples.value,
              k.rc_faults.value);
  const estimation::AttitudeEstimatorStats& a = s.estimator.ahrs().stats();
  out.println("ahrs   updates %" PRIu32 " accel_gated %" PRIu32 " rejected_dt %" PRIu32 " rejected_non_finite %" PRIu32 " restarts %" PRIu32 "",
              a.updates.value, a.accel_gated.value, a.rejected_dt.value, a.rejected_non_finite.value,
              s.estimator.restarts());
  const estimation::PositionEstimatorStats& p = s.estimator.position().stats();
  out.println("posest rejected_range %" PRIu32 " rejected_flow %" PRIu32 " non_finite %" PRIu32 " time_gaps %" PRIu32 "",
              p.rejected_range.value, p.rejected_flow.value, p.rejected_non_finite.value,
              p.time_gaps.value);
  out.println("motors writes %" PRIu32 "  gyro cal %s (restarts %" PRIu32 ")", k.motor_writes.value,
              s.imu_filter.calibrator().done() ? "done" : "running", s.imu_filter.calibrator().restarts());
}

void cmd_calibrate(void* ctx, Args, Output& out) {
  Internals& s = *static_cast<Internals*>(ctx);
  if (s.core.vehicle().outputs().armed()) {
    out.error("calibrate refused: vehicle is armed");
    return;
  }
  s.imu_filter.restart_calibration();
  out.println("gyro calibration restarted: keep the vehicle still");
}

void cmd_diff(void* ctx, Args, Output& out) {
  Internals& s = *static_cast<Internals*>(ctx);
  params::ParamStore& ps = s.core.params();
  std::size_t changed = 0;
  for (std::size_t i = 0; i < ps.size(); ++i) {
    if (ps.is_default(i)) continue;
    char value[params::kValueTextSize];
    ps.to_string(i, value);
    out.println("set %s = %s", ps.def(i).name, value);
    ++changed;
  }
  out.println("# %zu of %zu parameters differ from defaults", changed, ps.size());
}

const char* watched_name(vehicle::Watched w) {
  switch (w) {
    case vehicle::Watched::kImu: return "imu  ";
    case vehicle::Watched::kPilotLink: return "rc   ";
    case vehicle::Watched::kBatteryLow:
    case vehicle::Watched::kBatteryCritical:
    case vehicle::Watched::kBatteryTelemetry: return "batt ";
    case vehicle::Watched::kRange: return "range";
    case vehicle::Watched::kFlow: return "flow ";
    case vehicle::Watched::kGyro: return "gyro ";
  }
  return "?    ";
}

void cmd_failsafe(void* ctx, Args, Output& out) {
  Internals& s = *static_cast<Internals*>(ctx);
  const vehicle::Vehicle& v = s.core.vehicle();
  for (std::size_t i = 0; i < vehicle::kFailsafeCount; ++i) {
    const vehicle::FailsafeRule& r = vehicle::kFailsafeTable[i];
    out.println("%-16s %s stale > %" PRIu32 " ms -> %s; ends: %s  [%s]", vehicle::to_string(r.id),
                watched_name(r.watched), v.config().trigger_ms[i],
                vehicle::to_string(r.action), r.exit_condition,
                v.outputs().failsafe(r.id) ? "ACTIVE" : "ok");
  }
}

void cmd_network(void* ctx, Args, Output& out) {
  Internals& s = *static_cast<Internals*>(ctx);
  const NetworkStatus& n = s.core.network_status();
  if (!n.present) {
    out.println("network absent (no camera or model): autonomous mode holds position");
  } else {
    out.println("network frames %" PRIu32 " inferences %" PRIu32 " accepted %" PRIu32 " rejected %" PRIu32
                " slices/job %" PRIu32 "",
                n.frames.value, n.inferences.value, n.accepted.value, n.rejected.value, n.last_job_slices);
    out.println("faults  no_frame %" PRIu32 " camera %" PRIu32 " engine %" PRIu32 " aborted %" PRIu32 "",
                n.no_frame.value, n.camera_faults.value, n.engine_errors.value, n.aborted.value);
    const std::array<float, 7>& o = n.last_outputs;
    out.println("last    x %.3f y %.3f z %.3f  q %.3f %.3f %.3f %.3f", static_cast<double>(o[0]),
                static_cast<double>(o[1]), static_cast<double>(o[2]), static_cast<double>(o[3]),
                static_cast<double>(o[4]), static_cast<double>(o[5]), static_cast<double>(o[6]));
  }
  out.print("rejects");
  for (std::size_t i = 1; i < autonomy::kReasonCount; ++i) {
    out.print(" %s=%" PRIu32, autonomy::to_string(static_cast<autonomy::Reason>(i)), n.rejected_by_reason[i]);
  }
  out.println("%s", "");
  out.println("guidance %s (%s)  vel_sp %.2f %.2f %.2f m/s%s  height_sp %.2f m band %s  yaw_sp %.1f deg"
              " turn %.1f deg/s%s",
              n.holding ? "HOLD" : "follow", n.hold_reason, static_cast<double>(n.velocity_sp_ned_m_s[0]),
              static_cast<double>(n.velocity_sp_ned_m_s[1]), static_cast<double>(n.velocity_sp_ned_m_s[2]),
              n.speed_limited ? " (speed-limited)" : "", static_cast<double>(n.height_sp_m), n.band,
              static_cast<double>(n.yaw_sp_deg), static_cast<double>(n.yaw_rate_sp_deg_s),
              n.yaw_rate_limited ? " (rate-limited)" : "");
  out.println("fence   %s  home %.1f m  turns %" PRIu32, n.fence, static_cast<double>(n.home_distance_m),
              n.fence_turns);
}

const char* guard_armed(void* ctx) {
  return static_cast<Internals*>(ctx)->core.vehicle().outputs().armed() ? "vehicle is armed" : nullptr;
}

constexpr console::Handler kHandlers[] = {cmd_status, cmd_arm,  cmd_disarm,  cmd_mode,
                                          cmd_sensors, cmd_calibrate, cmd_diff, cmd_failsafe,
                                          cmd_network};
constexpr const char* kNames[] = {"status", "arm",  "disarm",   "mode",   "sensors",
                                  "calibrate", "diff", "failsafe", "network"};
constexpr const char* kHelp[] = {
    "vehicle state, mode, failsafes, attitude, position, rc, motors, pre-arm result",
    "arm the motors (every failing pre-arm check is named)",
    "stop the motors",
    "show or set the flight mode: mode [rate|angle|althold|poshold|auto]",
    "sample, fault and rejection counters per sensor and estimator",
    "restart gyro calibration (disarmed, keep still)",
    "parameters that differ from their defaults, as set commands",
    "the failsafe table with thresholds and which are active",
    "network slot and autonomy guidance: inferences, rejections per reason, setpoint",
};
static_assert(std::size(kHandlers) == std::size(kNames) && std::size(kNames) == std::size(kHelp));

}  // namespace

bool register_cli(FlightCore& core, Internals& s) {
  bool ok = true;
  for (std::size_t i = 0; i < std::size(kHandlers); ++i) {
    ok = ok && static_cast<bool>(s.cli.register_command({kNames[i], kHelp[i], kHandlers[i], &s}));
  }
  s.cli.attach_params(&core.params(), core.devices().storage);
  s.cli.attach_scheduler(&core.scheduler());
  s.cli.set_write_guard(guard_armed, &s);
  return ok;
}

Status<console::Error> FlightCore::add_command(const char* name, const char* help, console::Handler fn,
                                               void* ctx) {
  return in_->cli.register_command({name, help, fn, ctx});
}

Status<console::Error> FlightCore::add_listing_command(const char* name, const char* help, console::RowHandler rows,
                                                       void* ctx) {
  return in_->cli.register_command({name, help, nullptr, ctx, rows});
}

// A CLI command may arm, disarm or change the mode: every line is followed by vehicle_status.
void FlightCore::execute_line(std::string_view line) {
  in_->cli.execute(line);
  publish_vehicle_status(devices_.clock->now_us());
}

void FlightCore::poll_cli() {
  if (devices_.console == nullptr) return;
  in_->cli.poll();
  publish_vehicle_status(devices_.clock->now_us());
}

}  // namespace canopy::flight

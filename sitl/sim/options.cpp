// canopy-sim flag parsing (see sim.hpp).
#include <cmath>
#include <cstdlib>
#include <string>
#include <vector>

#include "sitl/camera/camera.hpp"
#include "sitl/camera_link/camera_link.hpp"
#include "sitl/environments/environments.hpp"
#include "sitl/sim/sim.hpp"

namespace canopy::sitl {
namespace {


constexpr double kMaxFaultTimeS = 86400.0;   // a fault time beyond a day of simulated flight
constexpr double kMaxGyroNoiseRadS = 10.0;   // gyro-noise sigma beyond any real gyro's failure
bool to_double(const std::string& s, double& out) {
  char* end = nullptr;
  out = std::strtod(s.c_str(), &end);
  return end != s.c_str() && *end == '\0' && std::isfinite(out);
}

}  // namespace

const char* sim_usage() {
  return "usage: canopy-sim --bus vcan0|local:NAME [options]\n"
         "  --speed realtime|N|max     pacing (default realtime; N = N times real time)\n"
         "  --seed N                   noise / wind / fault seed (default 1)\n"
         "  --airframe FILE            airframe JSON (default: AirSim-like 1 kg quad)\n"
         "  --duration S               stop after S simulated seconds (default: mission end)\n"
         "  --mission FILE             fly a mission script (docs/sitl.md)\n"
         "  --pilot unix:PATH          take sticks from the TUI on this datagram socket\n"
         "  --csv FILE [--csv-rate HZ] trajectory (default 100 Hz)\n"
         "  --json FILE                summary\n"
         "  --log-candump FILE         log every frame in candump -L format (sim time)\n"
         "  --replay FILE              replay the sensor frames of a candump -L log instead of\n"
         "                             simulating (lockstep on its RawIMU frames)\n"
         "  --lockstep-timeout MS      wait this long for the firmware's RawCommand (2000)\n"
         "  --start-timeout S          wait this long for the firmware to start (20)\n"
         "  --no-obstacles             empty world (ground only)\n"
         "  --env forest|hill-forest|understorey|mountain|plain[@D]  fly in a procedural environment (sitl/environments;\n"
         "                             @D: a forest at D x the training stem density)\n"
         "  --env-seed N               its seed (default 1; needs --env)\n"
         "  --camera WxH@HZ            render the forward camera at HZ (sim time) into the\n"
         "                             shared-memory slot /dev/shm/canopy-cam-NAME (needs --env)\n"
         "  --camera-name NAME         slot name (default: the bus name, local:NAME -> NAME)\n"
         "  --wind N,E  --gust SIGMA   steady wind (m/s, NED) and gust strength\n"
         "  --fault imu-stop@T | rc-stop@T | mag-stop@T | flow-stop@T | range-stop@T | esc-stop@T\n"
         "        | camera-stop@T | gyro-stuck@T | range-stuck@T | gyro-noise@SIGMA | drop@P | malformed@R | motor-out@T:N | motor-stuck@T:N:LEVEL\n"
         "        | battery-sag@T:V_PER_CELL | battery-stop@T | burst@T:MS | busoff@T:MS\n"
         "                             (repeatable;"
         "                             motor N 1..4 = PWM1..4, LEVEL 0..1 from T s on)\n"
         "  --physics lean|simbody     step path (default lean; simbody = realize(Acceleration))\n"
         "  --interventions            evaluation safety pilot (needs --env): on a collision, an\n"
         "                             obstacle within 1 m ahead (depth box) or a geofence exit,\n"
         "                             record it, put the vehicle back on a safe earlier track\n"
         "                             point, turn it to the freest heading, continue (docs/sitl.md)\n"
         "  --quiet\n";
}

SimParse parse_sim_options(int argc, const char* const* argv) {
  SimParse r;
  SimOptions& o = r.options;
  auto fail = [&](const std::string& e) {
    r.ok = false;
    r.error = e;
    return r;
  };
  bool env_seed_given = false;
  for (int i = 1; i < argc; ++i) {
    const std::string a = argv[i];
    auto value = [&](std::string& out) {
      if (i + 1 >= argc) return false;
      out = argv[++i];
      return true;
    };
    std::string v;
    if (a == "--help" || a == "-h") {
      o.help = true;
    } else if (a == "--quiet") {
      o.quiet = true;
    } else if (a == "--no-obstacles") {
      o.obstacles = false;
    } else if (a == "--interventions") {
      o.interventions = true;
    } else if (a == "--bus" || a == "--speed" || a == "--seed" || a == "--airframe" || a == "--duration" ||
               a == "--log-candump" || a == "--replay" || a == "--csv" || a == "--csv-rate" || a == "--json" ||
               a == "--mission" || a == "--pilot" || a == "--lockstep-timeout" || a == "--start-timeout" ||
               a == "--wind" || a == "--gust" || a == "--fault" || a == "--physics" || a == "--env" ||
               a == "--env-seed" || a == "--camera" || a == "--camera-name") {
      if (!value(v)) return fail(a + " needs a value");
      double d = 0;
      if (a == "--bus") {
        o.bus = v;
      } else if (a == "--speed") {
        if (v == "realtime") {
          o.pacing = Pacing::kRealtime;
          o.speed = 1.0;
        } else if (v == "max") {
          o.pacing = Pacing::kMax;
        } else if (to_double(v, d) && d > 0 && d <= 100000) {
          o.pacing = Pacing::kFactor;
          o.speed = d;
        } else {
          return fail("--speed '" + v + "': expected realtime, max or a factor in (0, 100000]");
        }
      } else if (a == "--seed") {
        char* end = nullptr;
        const unsigned long long s = std::strtoull(v.c_str(), &end, 10);
        if (v.empty() || *end != '\0' || v[0] == '-') return fail("--seed '" + v + "': expected a non-negative integer");
        o.seed = s;
      } else if (a == "--env") {
        std::string why;
        if (!env::parse_spec(v, &why)) return fail("--env " + why);
        o.env = v;
      } else if (a == "--env-seed") {
        char* end = nullptr;
        const unsigned long long s = std::strtoull(v.c_str(), &end, 10);
        if (v.empty() || *end != '\0' || v[0] == '-' || v[0] == '+')
          return fail("--env-seed '" + v + "': expected a non-negative integer");
        o.env_seed = s;
        env_seed_given = true;
      } else if (a == "--camera") {
        const auto x = v.find('x');
        const auto at = v.find('@');
        const std::string bad = "--camera '" + v + "': expected WxH@HZ, e.g. 64x64@30";
        if (x == std::string::npos || at == std::string::npos || at < x) return fail(bad);
        const std::string ws = v.substr(0, x), hs = v.substr(x + 1, at - x - 1);
        char* e1 = nullptr;
        char* e2 = nullptr;
        const unsigned long w = std::strtoul(ws.c_str(), &e1, 10);
        const unsigned long h = std::strtoul(hs.c_str(), &e2, 10);
        if (ws.empty() || hs.empty() || *e1 != '\0' || *e2 != '\0' || ws[0] == '-' || hs[0] == '-' || w > 4096 || h > 4096)
          return fail(bad);
        if (!to_double(v.substr(at + 1), d) || d <= 0 || d > 1000) return fail("--camera '" + v + "': rate HZ must be in (0, 1000]");
        camera::CameraConfig cc;
        cc.width = static_cast<int>(w);
        cc.height = static_cast<int>(h);
        if (auto msg = camera::validate(cc)) return fail("--camera '" + v + "': " + *msg);
        o.camera_width = static_cast<uint32_t>(w);
        o.camera_height = static_cast<uint32_t>(h);
        o.camera_hz = d;
      } else if (a == "--camera-name") {
        o.camera_name = v;
        char path[camera_link::kMaxNameChars + 16];
        if (!camera_link::slot_path(v.c_str(), path))
          return fail("--camera-name '" + v + "': " + camera_link::link_error_name(camera_link::LinkError::kBadName));
      } else if (a == "--airframe") {
        o.airframe_file = v;
      } else if (a == "--duration") {
        if (!to_double(v, d) || d <= 0 || d > 86400) return fail("--duration '" + v + "': expected seconds in (0, 86400]");
        o.duration_s = d;
      } else if (a == "--log-candump") {
        o.candump_file = v;
      } else if (a == "--replay") {
        o.replay_file = v;
      } else if (a == "--csv") {
        o.csv_file = v;
      } else if (a == "--csv-rate") {
        if (!to_double(v, d) || d <= 0 || d > 1000) return fail("--csv-rate '" + v + "': expected Hz in (0, 1000]");
        o.csv_rate_hz = d;
      } else if (a == "--json") {
        o.json_file = v;
      } else if (a == "--mission") {
        o.mission_file = v;
      } else if (a == "--pilot") {
        if (v.rfind("unix:", 0) != 0 || v.size() <= 5) return fail("--pilot '" + v + "': expected unix:PATH");
        o.pilot_socket = v.substr(5);
      } else if (a == "--lockstep-timeout") {
        if (!to_double(v, d) || d < 1 || d > 600000) return fail("--lockstep-timeout '" + v + "': expected ms in [1, 600000]");
        o.lockstep_timeout_ms = static_cast<uint32_t>(d);
      } else if (a == "--start-timeout") {
        if (!to_double(v, d) || d <= 0 || d > 600) return fail("--start-timeout '" + v + "': expected seconds in (0, 600]");
        o.start_timeout_s = d;
      } else if (a == "--wind") {
        const auto comma = v.find(',');
        double n = 0, e = 0;
        if (comma == std::string::npos || !to_double(v.substr(0, comma), n) || !to_double(v.substr(comma + 1), e) ||
            std::abs(n) > kMaxWindMS || std::abs(e) > kMaxWindMS)
          return fail("--wind '" + v + "': expected N,E in m/s (each within +-30)");
        o.wind_n = n;
        o.wind_e = e;
      } else if (a == "--physics") {
        if (v != "lean" && v != "simbody") return fail("--physics '" + v + "': expected lean or simbody");
        o.simbody_step = v == "simbody";
      } else if (a == "--gust") {
        if (!to_double(v, d) || d < 0 || d > kMaxGustStdMS) return fail("--gust '" + v + "': expected m/s in [0, 20]");
        o.gust = d;
      } else if (a == "--fault" && (v.rfind("motor-out@", 0) == 0 || v.rfind("motor-stuck@", 0) == 0)) {
        const bool stuck = v.rfind("motor-stuck@", 0) == 0;
        const std::string rule = stuck ? "motor-stuck@T:N:LEVEL (T seconds 0..86400, motor N 1..4, LEVEL 0..1)"
                                       : "motor-out@T:N (T seconds 0..86400, motor N 1..4)";
        std::vector<std::string> parts;   // T, N[, LEVEL]
        const std::string args = v.substr(v.find('@') + 1);
        for (std::size_t b = 0, e = 0; e != std::string::npos; b = e + 1) {
          e = args.find(':', b);
          parts.push_back(args.substr(b, e == std::string::npos ? std::string::npos : e - b));
        }
        MotorFault mf;
        mf.stuck = stuck;
        double n = 0;
        if (parts.size() != (stuck ? 3u : 2u) || !to_double(parts[0], mf.time_s) || mf.time_s < 0 ||
            mf.time_s > kMaxFaultTimeS || !to_double(parts[1], n) || n != std::floor(n) || n < 1 || n > kRotorCount ||
            (stuck && (!to_double(parts[2], mf.level) || mf.level < 0 || mf.level > 1)))
          return fail("--fault '" + v + "': expected " + rule);
        mf.motor = static_cast<int>(n);
        if (o.faults.motors.size() >= kMaxMotorFaults) return fail("--fault '" + v + "': at most 8 motor faults");
        o.faults.motors.push_back(mf);
      } else if (a == "--fault" && (v.rfind("battery-sag@", 0) == 0 || v.rfind("burst@", 0) == 0 ||
                                    v.rfind("busoff@", 0) == 0)) {
        const std::string kind = v.substr(0, v.find('@'));
        const std::string args = v.substr(v.find('@') + 1);
        const auto colon = args.find(':');
        double t = 0, x = 0;
        const bool sag = kind == "battery-sag";
        const std::string rule = sag ? "battery-sag@T:V (T seconds 0..86400, V volts per cell 0..5)"
                                     : kind + "@T:MS (T seconds 0..86400, MS milliseconds 1..60000)";
        if (colon == std::string::npos || !to_double(args.substr(0, colon), t) || t < 0 || t > kMaxFaultTimeS ||
            !to_double(args.substr(colon + 1), x) || (sag ? (x < 0 || x > 5) : (x < 1 || x > 60000)))
          return fail("--fault '" + v + "': expected " + rule);
        if (sag) {
          o.faults.battery_sag_s = t;
          o.faults.battery_sag_v_per_cell = x;
        } else if (kind == "burst") {
          o.faults.burst_s = t;
          o.faults.burst_ms = x;
        } else {
          o.faults.busoff_s = t;
          o.faults.busoff_ms = x;
        }
      } else if (a == "--fault") {
        const auto at = v.find('@');
        const std::string kind = v.substr(0, at);
        if (at == std::string::npos || !to_double(v.substr(at + 1), d))
          return fail("--fault '" + v + "': expected imu-stop@SECONDS, rc-stop@, mag-stop@, flow-stop@, range-stop@, esc-stop@, camera-stop@, gyro-stuck@SECONDS, range-stuck@SECONDS, gyro-noise@RAD_S, drop@PROBABILITY, malformed@PER_SECOND, "
                      "motor-out@T:N, motor-stuck@T:N:LEVEL, battery-sag@T:V, battery-stop@T, burst@T:MS or busoff@T:MS");
        if (kind == "imu-stop" && d >= 0 && d <= kMaxFaultTimeS) {
          o.faults.imu_stop_s = d;
        } else if (kind == "rc-stop" && d >= 0 && d <= kMaxFaultTimeS) {
          o.faults.rc_stop_s = d;
        } else if (kind == "mag-stop" && d >= 0 && d <= kMaxFaultTimeS) {
          o.faults.mag_stop_s = d;
        } else if (kind == "flow-stop" && d >= 0 && d <= kMaxFaultTimeS) {
          o.faults.flow_stop_s = d;
        } else if (kind == "range-stop" && d >= 0 && d <= kMaxFaultTimeS) {
          o.faults.range_stop_s = d;
        } else if (kind == "esc-stop" && d >= 0 && d <= kMaxFaultTimeS) {
          o.faults.esc_stop_s = d;
        } else if (kind == "battery-stop" && d >= 0 && d <= kMaxFaultTimeS) {
          o.faults.battery_stop_s = d;
        } else if (kind == "camera-stop" && d >= 0 && d <= kMaxFaultTimeS) {
          o.faults.camera_stop_s = d;
        } else if (kind == "gyro-stuck" && d >= 0 && d <= kMaxFaultTimeS) {
          o.faults.gyro_stuck_s = d;
        } else if (kind == "range-stuck" && d >= 0 && d <= kMaxFaultTimeS) {
          o.faults.range_stuck_s = d;
        } else if (kind == "gyro-noise" && d >= 0 && d <= kMaxGyroNoiseRadS) {
          o.faults.gyro_noise_rad_s = d;
        } else if (kind == "drop" && d >= 0 && d < 1) {
          o.faults.drop_probability = d;
        } else if (kind == "malformed" && d >= 0 && d <= 1000) {
          o.faults.malformed_per_s = d;
        } else {
          return fail("--fault '" + v + "': unknown kind or value out of range (imu-, rc-, mag-, flow-, range-, esc-, camera-, battery-stop@0..86400, gyro-stuck@0..86400, range-stuck@0..86400, gyro-noise@0..10, drop@0..1, malformed@0..1000)");
        }
      }
    } else {
      return fail("unknown flag '" + a + "'");
    }
  }
  if (o.help) {
    r.ok = true;
    return r;
  }
  if (o.bus.empty()) return fail("--bus is required (vcan0 or local:NAME)");
  if (env_seed_given && o.env.empty()) return fail("--env-seed needs --env forest|hill-forest|understorey|mountain|plain");
  if (o.camera_width > 0 && o.env.empty()) return fail("--camera needs --env forest|hill-forest|understorey|mountain|plain (the camera renders it)");
  if (!o.camera_name.empty() && o.camera_width == 0) return fail("--camera-name needs --camera");
  if (o.camera_width > 0 && o.camera_name.empty()) {
    o.camera_name = o.bus.rfind("local:", 0) == 0 ? o.bus.substr(6) : o.bus;
    char path[camera_link::kMaxNameChars + 16];
    if (!camera_link::slot_path(o.camera_name.c_str(), path))
      return fail("--camera: the bus name '" + o.camera_name + "' is no valid slot name; give --camera-name NAME");
  }
  if (o.interventions && o.env.empty()) return fail("--interventions needs --env forest|hill-forest|understorey|mountain|plain (the checks use its geometry)");
  if (!o.env.empty() && !o.obstacles) return fail("--env and --no-obstacles exclude each other");
  if (!o.replay_file.empty() && !o.mission_file.empty()) return fail("--replay and --mission exclude each other");
  r.ok = true;
  return r;
}

}  // namespace canopy::sitl

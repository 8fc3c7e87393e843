// sitl/sim: the simulator process (`canopy-sim`). Runs the Simbody airframe, the sensor and
// ESC nodes and the world, and exchanges DroneCAN frames with the firmware in lockstep over
// the bus given by --bus: for step k it publishes every frame due at t_k (RawIMU last), waits
// for node 1's ESC RawCommand (timeout reported, never a silent hang), applies it and
// integrates to t_{k+1}. Pacing (real time, N x, max) is a simulator choice only.
// Pilot input: a mission script (sitl/mission) or the TUI over a Unix datagram socket.
// Writes a CSV trajectory, a JSON summary and optionally a candump -L log; replays such logs.
#pragma once

#include <Eigen/Core>

#include <cstdint>
#include <deque>
#include <memory>
#include <optional>
#include <string>
#include <vector>

#include "sitl/airframe/airframe.hpp"
#include "sitl/environments/environments.hpp"
#include "sitl/mission/mission.hpp"
#include "sitl/world/world.hpp"

namespace canopy::sitl {

enum class Pacing : uint8_t { kRealtime, kFactor, kMax };

// A motor fault from time_s on: motor `motor` (1..4 = PWM1..PWM4 = ESC 20..23, the rotor
// layout in sitl/airframe) gets `level` (0..1) instead of what the firmware commands: 0 for
// motor-out (a cut wire, a burnt ESC), the stuck level for motor-stuck. The rotor still follows
// its first-order lag to the new level, and its ESC Status reports the rpm it really turns.
struct MotorFault {
  double time_s = 0.0;
  int motor = 1;
  double level = 0.0;
  bool stuck = false;              // false: motor-out
};
inline constexpr std::size_t kMaxMotorFaults = 8;

// Bus-off recovery: 128 occurrences of 11 recessive bits at 1 Mbit/s (ISO 11898-1).
inline constexpr double kBusOffRecoveryS = 128.0 * 11.0 / 1e6;

struct FaultPlan {
  double imu_stop_s = -1.0;        // --fault imu-stop@T: RawIMU stops at T (s)
  double drop_probability = 0.0;   // --fault drop@P: every sensor frame dropped with P
  double malformed_per_s = 0.0;    // --fault malformed@R: R malformed frames per second
  double rc_stop_s = -1.0;         // --fault rc-stop@T: RCInput stops at T (s): pilot link lost
  double mag_stop_s = -1.0;        // --fault mag-stop@T: the magnetometer's frames stop at T (s)
  double flow_stop_s = -1.0;       // --fault flow-stop@T: the optical-flow frames stop at T (s)
  double range_stop_s = -1.0;      // --fault range-stop@T: the rangefinder's frames stop at T (s)
  double esc_stop_s = -1.0;        // --fault esc-stop@T: ESC Status telemetry stops at T (s)
  double camera_stop_s = -1.0;     // --fault camera-stop@T: no camera frame is published from T (s)
  double gyro_stuck_s = -1.0;      // --fault gyro-stuck@T: the gyro reads its rate at T from then on
  double range_stuck_s = -1.0;     // --fault range-stuck@T: the rangefinder repeats its reading at T from then on
  double gyro_noise_rad_s = 0.0;   // --fault gyro-noise@SIGMA: white noise (rad/s) on every gyro sample
  std::vector<MotorFault> motors;  // --fault motor-out@T:N, motor-stuck@T:N:LEVEL (at most 8)
  double battery_sag_s = -1.0;     // --fault battery-sag@T:V: every cell's open-circuit voltage is V from T
  double battery_sag_v_per_cell = 0.0;
  double battery_stop_s = -1.0;    // --fault battery-stop@T: no BatteryInfo from T (s)
  // --fault burst@T:MS: every frame on the bus is lost, both directions, for MS milliseconds
  // from T. Under lockstep the firmware's clock still has to run: each step the simulator sends
  // a RawIMU with NaN samples instead of its frames, which the firmware rejects like a lost one
  // (it counts it as not finite); nothing else reaches it, and none of its frames reach the
  // simulated nodes (the ESCs keep their last command until their command timeout).
  double burst_s = -1.0;
  double burst_ms = 0.0;
  // --fault busoff@T:MS: the flight controller's node is bus-off: none of its frames (RawCommand,
  // NodeStatus) reach the bus for MS milliseconds from T plus the recovery of 128 x 11
  // recessive bits (kBusOffRecoveryUs at 1 Mbit/s); it still receives.
  double busoff_s = -1.0;
  double busoff_ms = 0.0;

  // Within the burst (both directions lost) or the bus-off (the FC's frames lost) at t_s.
  bool in_burst(double t_s) const { return burst_s >= 0.0 && t_s >= burst_s && t_s < burst_s + burst_ms * 1e-3; }
  bool in_busoff(double t_s) const {
    return busoff_s >= 0.0 && t_s >= busoff_s && t_s < busoff_s + busoff_ms * 1e-3 + kBusOffRecoveryS;
  }

  // True when a sensor-stop fault (imu, rc, mag, flow, range, esc, camera, gyro-stuck,
  // range-stuck, battery, burst, bus-off) has begun by t_s: from then on a firmware failsafe is
  // the fault's asked-for answer, not a mission failure.
  bool sensor_stopped_by(double t_s) const {
    for (double at : {imu_stop_s, rc_stop_s, mag_stop_s, flow_stop_s, range_stop_s, esc_stop_s, camera_stop_s, gyro_stuck_s,
                      range_stuck_s, battery_sag_s, battery_stop_s, burst_s, busoff_s})
      if (at >= 0.0 && t_s >= at) return true;
    return false;
  }
};

// The motor demands the airframe gets at time t_s: `commanded` with every motor fault whose
// time has come applied in order (a later fault on the same motor wins).
std::array<double, kRotorCount> apply_motor_faults(const std::vector<MotorFault>& faults, double t_s,
                                                   const std::array<double, kRotorCount>& commanded);

struct SimOptions {
  std::string bus;                  // --bus vcan0 | local:NAME (required)
  Pacing pacing = Pacing::kRealtime;
  double speed = 1.0;               // --speed realtime | N | max
  uint64_t seed = 1;                // --seed
  std::string airframe_file;        // --airframe FILE (JSON)
  double duration_s = 0.0;          // --duration S (0: until the mission ends / a signal)
  std::string candump_file;         // --log-candump FILE
  std::string replay_file;          // --replay FILE
  std::string csv_file;             // --csv FILE
  double csv_rate_hz = 100.0;       // --csv-rate HZ
  std::string json_file;            // --json FILE
  std::string mission_file;         // --mission FILE
  std::string pilot_socket;         // --pilot unix:PATH (the TUI)
  uint32_t lockstep_timeout_ms = 2000;  // --lockstep-timeout MS
  double start_timeout_s = 20.0;    // --start-timeout S (firmware boot)
  bool obstacles = true;            // --no-obstacles
  std::string env;                  // --env forest|hill-forest|understorey|mountain|plain (empty: World::default_forest())
  uint64_t env_seed = 1;            // --env-seed S (needs --env)
  uint32_t camera_width = 0;        // --camera WxH@HZ (0: no camera; needs --env)
  uint32_t camera_height = 0;
  double camera_hz = 0.0;           // simulated frame rate
  std::string camera_name;          // --camera-name NAME (default: the bus name)
  double wind_n = 0, wind_e = 0;    // --wind N,E (steady, m/s; overrides the airframe file)
  double gust = -1.0;               // --gust SIGMA (m/s)
  FaultPlan faults;                 // --fault KIND@VALUE (repeatable)
  bool simbody_step = false;        // --physics simbody (default lean; see sitl/airframe)
  bool interventions = false;       // --interventions (needs --env): the evaluation's safety pilot
  bool quiet = false;               // --quiet
  bool help = false;
};

struct SimParse {
  bool ok = false;
  SimOptions options;
  std::string error;                // names the flag and the bad value
};
SimParse parse_sim_options(int argc, const char* const* argv);
const char* sim_usage();

// The world the simulator flies in. With --env the sim frame is the environment's frame
// shifted down by datum_up_m (the environment's ground height at its spawn point), so the
// vehicle rests on D = 0 at the spawn point: D_sim = D_env + datum_up_m. Trunk heights are
// shifted the same way; the airframe's ground contact follows the terrain (ground_d), and the
// rangefinder and optical flow measure height above env.ground_height(n, e).
struct SimWorld {
  World world;
  std::shared_ptr<const env::Environment> environment;   // null without --env
  double datum_up_m = 0.0;
  Eigen::Vector3d spawn_ned{0, 0, 0};                     // sim frame (on the physics ground)
  // The environment position of a sim-frame point.
  Eigen::Vector3d to_env(const Eigen::Vector3d& p_sim) const {
    return p_sim - Eigen::Vector3d(0, 0, datum_up_m);
  }
  // D (sim frame) of the ground at (n, e): the environment's terrain (0 at the spawn point),
  // the plane D = 0 without --env. The airframe's ground contact uses it.
  double ground_d(double north_m, double east_m) const {
    return environment ? datum_up_m - environment->ground_height(north_m, east_m) : 0.0;
  }
  // The state the downward sensors see: position D replaced by minus the height above the
  // environment's ground under the vehicle (unchanged without --env).
  RigidState sensor_state(const RigidState& s) const;
};
// Builds it from the options (--env / --env-seed, --no-obstacles, default: five trunks).
// Precondition: options parsed by parse_sim_options (a valid --env name).
SimWorld make_sim_world(const SimOptions& options);

// ---- interventions (--interventions): the safety pilot of the paper's evaluation ------------
// While the vehicle flies autonomously, a pilot takes over when (a) it collides (sitl/world
// event: a trunk/obstacle contact or a hard ground impact), (b) the forward depth-box safety
// check sees anything (obstacle or ground) closer than depth_box_m ahead along body +X, or (c)
// it leaves the geofence. The pilot then brings the vehicle back to a safe point: the track
// point about backoff_s earlier (further back until it has safe_clearance_m to every obstacle,
// lies fence_margin_m inside the fence and min_agl_m above the ground; a trip within 3 m of the
// previous one goes a further backoff_s back along the track from the previous safe point, so
// a network that keeps flying into the same spot is walked back along its way in; when no kept
// point is that old, the oldest safe one kept, and only with none the spawn). After a
// depth-box or fence trip the pilot flies it there in position hold, back along the track with
// the pitch and roll sticks, so the firmware's estimate follows the motion; after a collision,
// when no kept track point is safe, or when the flight back takes longer than return_timeout_*, it
// is carried: put at the point at rest with the attitude it has (the estimate does not see
// that move). Then it yaws to the freest heading (the longest free, wider depth box and
// collision-cylinder path, away from the heading that tripped, towards the fence centre after a
// geofence exit), holds settle_s and hands back to the mission's sticks (mode auto).
struct InterventionConfig {
  double depth_box_m = 1.0;          // nearest surface ahead (m from the centre) that trips it
  env::DepthBox box{};               // the checked box (2 m long, 0.8 m wide, 0.5 m high)
  uint64_t check_period_us = 20'000; // depth box and fence checked at 50 Hz
  double backoff_s = 3.0;
  double safe_clearance_m = 1.0;
  double fence_margin_m = 2.0;
  double min_agl_m = 0.5;
  double heading_probe_m = 8.0;      // depth box length used to rank headings
  double heading_probe_half_width_m = 0.8;   // and its half width (wider than the check's)
  double avoid_half_angle_deg = 30.0;        // the heading that tripped ranks last within this
  int headings = 24;                 // candidate headings (every 15 deg)
  double turn_tolerance_deg = 5.0;
  double turn_timeout_s = 8.0;
  double settle_s = 1.0;
  double return_carrot_m = 0.6;       // flying back: aims at the track point this far ahead
  double return_stick_per_m = 0.8;    // pitch/roll stick per metre to that point
  double return_stick_max = 0.5;      // 1 m/s at the firmware's default vel_max (2 m/s)
  double return_arrived_m = 0.3;      // at the safe point: this close and
  double return_still_m_s = 0.3;      // this slow
  double return_timeout_base_s = 5.0; // then carried: after this plus
  double return_timeout_per_m_s = 3.0;   // this per metre of the way back
};

enum class InterventionKind : uint8_t { kCollision, kDepthBox, kGeofence };
const char* intervention_kind_name(InterventionKind k);

struct Intervention {
  uint64_t time_us = 0;
  InterventionKind kind = InterventionKind::kDepthBox;
  Eigen::Vector3d position_ned{0, 0, 0};   // sim frame, where it tripped
  double depth_m = 0.0;                    // depth-box distance at the time (m)
  int obstacle = -1;                       // collision: sitl/world obstacle index (-1 ground)
  const char* seen = "none";               // nearest thing in the depth box: "ground", "trunk", ...
  Eigen::Vector3d safe_ned{0, 0, 0};       // the safe point it was brought to (sim frame)
  const char* safe_from = "track";         // "track" (backoff_s or more back), "oldest" (the
                                           // oldest safe point kept: none that old), "spawn"
  double heading_rad = 0.0;                // the heading the pilot turned it to
  bool flown_back = false;                 // flown there (false: carried)
  double return_m = 0.0;                   // length of the way back along the track
  double return_s = 0.0;                   // how long flying back took (filled later)
  double turn_s = 0.0;                     // trip to hand-back: return, turn, settle (filled later)
};

class InterventionPilot {
 public:
  InterventionPilot(const SimWorld& world, const InterventionConfig& config);
  const InterventionConfig& config() const { return config_; }

  struct Placement {
    Eigen::Vector3d position_ned;          // sim frame
    Eigen::Quaterniond attitude;
  };
  // Once per physics step, after the world's collision check (collision: its event this step).
  // autonomous: the vehicle flies in mode auto with the motors running. Returns the pose to
  // put the vehicle at when it is carried (at the trip, or when flying back timed out).
  std::optional<Placement> update(const RigidState& s, bool autonomous,
                                  const std::optional<CollisionEvent>& collision);
  // While an intervention is in progress, replaces the sticks (position hold, yaw towards the
  // chosen heading) and returns true; false once it has handed back.
  bool override_sticks(const RigidState& s, Sticks& sticks);
  bool active() const { return phase_ != Phase::kIdle; }
  // Whether this step is the network's to answer for (update()'s `autonomous`): the mission in
  // mode auto with the motors running, no intervention in progress, and airborne -- or touching
  // something (an obstacle, or the ground faster than World::kHardLandingMS) whatever on_ground
  // says: a crash into the ground in mode auto is an intervention.
  bool answerable(bool mission_auto, bool on_ground, bool collision) const {
    return mission_auto && !active() && (!on_ground || collision);
  }
  const std::vector<Intervention>& events() const { return events_; }

  // The safety checks alone (depth box, fence) for a state; nullopt when nothing trips.
  std::optional<InterventionKind> check(const RigidState& s, double* depth_m = nullptr,
                                        const char** seen = nullptr) const;
  // The freest heading from a sim-frame point (rad, NED yaw); toward_centre restricts it to
  // within 60 deg of the direction to the fence centre, otherwise headings near current_yaw and
  // near the direction to trip_sim (where it tripped, if given) rank as barely free. Ties go to
  // the smallest turn.
  double freest_heading(const Eigen::Vector3d& p_sim, double current_yaw, bool toward_centre,
                        const Eigen::Vector3d* trip_sim = nullptr) const;
  // Whether a sim-frame point is a safe place to put the vehicle.
  bool safe(const Eigen::Vector3d& p_sim) const;

 private:
  enum class Phase : uint8_t { kIdle, kReturning, kTurning, kSettling };
  struct TrackPoint {
    uint64_t time_us;
    Eigen::Vector3d position_ned;
  };
  // Also fills return_path_: the track from the trip back to the point (empty: the spawn), and
  // *safe_from (Intervention::safe_from).
  Eigen::Vector3d choose_safe_point(uint64_t now_us, const Eigen::Vector3d& from, const char** safe_from);
  void fly_back(const RigidState& s, Intervention& ev, Sticks& sticks);

  const SimWorld& world_;
  InterventionConfig config_;
  std::deque<TrackPoint> track_;
  std::vector<Eigen::Vector3d> return_path_;   // newest first, ends at the safe point
  std::size_t return_next_ = 0;               // the point flown to
  std::vector<Intervention> events_;
  Phase phase_ = Phase::kIdle;
  uint64_t phase_start_us_ = 0;
  uint64_t within_since_us_ = 0;
  bool within_ = false;
  uint64_t next_check_us_ = 0;
  uint64_t next_track_us_ = 0;
  int repeats_ = 0;                  // trips in a row near the same place
  uint64_t last_safe_time_us_ = 0;   // track time of the last safe point chosen
  bool last_safe_on_track_ = false;  // false: it was the spawn fallback
};

// Runs the simulator; returns the process exit status (0 ok; 1 runtime error such as a
// lockstep timeout, message on stderr and in the JSON summary; 2 bad flags/files).
int run_simulator(const SimOptions& options);

}  // namespace canopy::sitl

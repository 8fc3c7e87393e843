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
#include <memory>
#include <string>
#include <vector>

#include "sitl/airframe/airframe.hpp"
#include "sitl/environments/environments.hpp"
#include "sitl/world/world.hpp"

namespace canopy::sitl {

enum class Pacing : uint8_t { kRealtime, kFactor, kMax };

struct FaultPlan {
  double imu_stop_s = -1.0;        // --fault imu-stop@T: RawIMU stops at T (s)
  double drop_probability = 0.0;   // --fault drop@P: every sensor frame dropped with P
  double malformed_per_s = 0.0;    // --fault malformed@R: R malformed frames per second
};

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
  std::string env;                  // --env forest|mountain|plain (empty: World::default_forest())
  uint64_t env_seed = 1;            // --env-seed S (needs --env)
  uint32_t camera_width = 0;        // --camera WxH@HZ (0: no camera; needs --env)
  uint32_t camera_height = 0;
  double camera_hz = 0.0;           // simulated frame rate
  std::string camera_name;          // --camera-name NAME (default: the bus name)
  double wind_n = 0, wind_e = 0;    // --wind N,E (steady, m/s; overrides the airframe file)
  double gust = -1.0;               // --gust SIGMA (m/s)
  FaultPlan faults;                 // --fault KIND@VALUE (repeatable)
  bool simbody_step = false;        // --physics simbody (default lean; see sitl/airframe)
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

// The world the simulator flies in. Physics (sitl/airframe ground contact) and sitl/world
// assume flat ground at D = 0; with --env the sim frame is the environment's frame shifted
// down by datum_up_m (the environment's ground height at its spawn point), so the vehicle
// rests on D = 0 at the spawn point: D_sim = D_env + datum_up_m. Trunk heights are shifted
// the same way; the rangefinder and optical flow measure height above env.ground_height(n, e).
struct SimWorld {
  World world;
  std::shared_ptr<const env::Environment> environment;   // null without --env
  double datum_up_m = 0.0;
  Eigen::Vector3d spawn_ned{0, 0, 0};                     // sim frame (on the physics ground)
  // The environment position of a sim-frame point.
  Eigen::Vector3d to_env(const Eigen::Vector3d& p_sim) const {
    return p_sim - Eigen::Vector3d(0, 0, datum_up_m);
  }
  // The state the downward sensors see: position D replaced by minus the height above the
  // environment's ground under the vehicle (unchanged without --env).
  RigidState sensor_state(const RigidState& s) const;
};
// Builds it from the options (--env / --env-seed, --no-obstacles, default: five trunks).
// Precondition: options parsed by parse_sim_options (a valid --env name).
SimWorld make_sim_world(const SimOptions& options);

// Runs the simulator; returns the process exit status (0 ok; 1 runtime error such as a
// lockstep timeout, message on stderr and in the JSON summary; 2 bad flags/files).
int run_simulator(const SimOptions& options);

}  // namespace canopy::sitl

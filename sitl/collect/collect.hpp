// sitl/collect: the expert pilot and the dataset collector behind `canopy-collect`. The pilot
// has privileged knowledge of a sitl/environments world and flies smooth, exploratory,
// collision-free routes under the canopy (kinematic: position/velocity/acceleration, attitude
// from the acceleration); the collector renders the body camera at a fixed frame rate and writes
// frames + labels in the MTRL dataset format (docs/dataset.md). Host-only; deterministic for
// equal options; time is simulated, never read from a clock (except for the progress bar).
#pragma once

#include <Eigen/Core>
#include <Eigen/Geometry>

#include <cstdint>
#include <functional>
#include <optional>
#include <string>
#include <vector>

#include "sitl/camera/camera.hpp"
#include "sitl/environments/environments.hpp"

namespace canopy::sitl::collect {

struct PilotConfig {
  double speed_m_s = 1.0;          // cruise speed (the paper's default mode)
  double agl_min_m = 1.2;          // altitude band above the local ground
  double agl_max_m = 4.0;          //   (lowered to stay 1.5 m under the canopy base)
  double max_yaw_rate_deg_s = 35.0;
  double max_accel_m_s2 = 1.5;
  double max_climb_m_s = 0.5;
  double look_ahead_m = 6.0;       // how far ahead free space is judged
  double margin_m = 0.45;          // wanted gap between the vehicle's disc and any obstacle
  double vehicle_radius_m = 0.34;  // World::kVehicleRadiusM
};

// Empty when usable, else a message naming the bad field.
std::optional<std::string> validate(const PilotConfig& config);

struct Pose {
  double t_s = 0;
  Eigen::Vector3d p{0, 0, 0};     // NED, m
  Eigen::Vector3d v{0, 0, 0};     // NED, m/s
  Eigen::Vector3d a{0, 0, 0};     // NED, m/s^2 (kinematic acceleration)
  double yaw = 0;                 // heading, rad
  Eigen::Quaterniond q = Eigen::Quaterniond::Identity();   // body (FRD) to world (NED)
};

// Attitude of a multirotor that accelerates by `a` (NED) with heading `yaw`: the thrust axis
// (body -Z) points along a - g, body +X is the heading projected onto the plane normal to it.
Eigen::Quaterniond attitude_from_acceleration(const Eigen::Vector3d& a, double yaw);

class ExpertPilot {
 public:
  // Starts at the world's spawn point, at the bottom of the altitude band, heading from `seed`.
  ExpertPilot(const env::Environment& world, const PilotConfig& config, uint64_t seed);

  // Advances the kinematic state by dt seconds (0 < dt <= 0.05) and returns the new pose.
  const Pose& step(double dt);
  const Pose& pose() const { return pose_; }
  // Horizontal + vertical distance flown so far, m.
  double distance_m() const { return distance_; }
  // Steps on which the planned move was refused by the safety check (the pilot held instead).
  int refused_moves() const { return refused_; }
  // Clearance (vehicle disc to nearest obstacle surface) of the current pose, m.
  double clearance_m() const;

  // What the pilot would do next from a pose it did not fly itself (DAgger relabelling of the
  // network's own flights): it plans from (p, yaw) as if cruising there, with the exploration
  // goal straight on (towards the middle near the fence) and the height kept unless it is
  // outside the altitude band, and returns its steady-state move over dt seconds. Where it
  // stops to turn on the spot it always turns clockwise at the full yaw rate: one image often
  // cannot show which side is freer (the best heading lies outside the field of view), and
  // labels that turn either way average to "do not turn" in a regression. Does not change the
  // pilot's own state.
  struct Advice {
    Eigen::Vector3d step_ned{0, 0, 0};   // position change over dt, NED, m
    double yaw_next = 0;                 // heading after dt, rad
    Eigen::Quaterniond q_next = Eigen::Quaterniond::Identity();   // level, at yaw_next
    double speed_m_s = 0;                // planned forward speed (0: turning on the spot)
  };
  Advice advise(const Eigen::Vector3d& p, double yaw, double dt) const;

 private:
  struct Choice {
    double yaw_target = 0;
    double speed_m_s = 0;
  };
  // The free-space plan from (p, yaw): the best heading and the speed it allows.
  Choice choose(const Eigen::Vector3d& p, double yaw, double wander_yaw) const;
  void plan();

  const env::Environment& world_;
  PilotConfig cfg_;
  uint64_t rng_;
  Pose pose_;
  double yaw_rate_ = 0;
  double yaw_target_ = 0;
  double speed_target_ = 0;
  double wander_yaw_ = 0;
  double agl_target_ = 2.0;
  double agl_max_ = 4.0;
  double next_wander_s_ = 0, next_agl_s_ = 0, next_plan_s_ = 0;
  double distance_ = 0;
  int refused_ = 0;
};

enum class Layout : uint8_t { kPacked, kPpm };

struct Options {
  env::Kind kind = env::Kind::kForest;
  uint64_t seed = 1;
  double minutes = 1.0;      // total simulated flight time
  int flights = 1;           // flights over world seeds seed, seed+1, ...; minutes split evenly
  int width = 64, height = 64;
  double fps = 20.0;
  double speed_m_s = 1.0;
  double hfov_deg = 90.0;
  double pitch_deg = 0.0;
  Layout layout = Layout::kPacked;
  std::string out;
  bool quiet = false;
  std::string command_line;  // recorded as the manifest's "source"
  // --relabel DIR (repeatable): instead of flying the pilot, label the poses the network flew
  // in canopy evaluate flights (a flight folder, or a run folder with flights/*) with the
  // pilot's advice (ExpertPilot::advise), rendering the camera at each pose (DAgger).
  std::vector<std::string> relabel;
};

// Parses canopy-collect's arguments (argv[0] excluded). On error returns the message naming
// the bad flag or value; `help` is set for --help.
struct ParseResult {
  std::optional<Options> options;
  std::string error;
  bool help = false;
};
ParseResult parse_args(const std::vector<std::string>& args);
const char* usage();

struct Summary {
  int frames = 0;           // images rendered
  int labelled = 0;         // rows written (frames minus one per flight)
  double distance_m = 0;
  double min_clearance_m = 1e9;
  int refused_moves = 0;
  int turn_on_spot = 0;     // relabel: poses where the advice is to stop and turn
  double render_s = 0;      // CPU time spent rendering (this thread)
  double cpu_s = 0;         // CPU time of the whole collection (this thread)
  double wall_s = 0;
};

// Every pose of a flight at the frame times, for tests (optional output of collect()).
using FlightLog = std::vector<std::vector<Pose>>;

// Runs the flights and writes the dataset into options.out. Progress goes to `progress`
// (fraction done, frames so far) when given. Returns an error message on I/O failure.
std::optional<std::string> collect(const Options& options, Summary& summary,
                                   const std::function<void(double, int)>& progress = {},
                                   FlightLog* log = nullptr);
// The --relabel half of collect() (collect() calls it when options.relabel is not empty): one
// row per track pose flown in auto mode without the safety pilot (10 per second of flight),
// labelled with the advice over one frame period (1 / fps) in world NED like collected rows.
std::optional<std::string> relabel(const Options& options, Summary& summary,
                                   const std::function<void(double, int)>& progress = {});

}  // namespace canopy::sitl::collect

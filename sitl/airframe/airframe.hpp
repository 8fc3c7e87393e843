// sitl/airframe: the quadcopter as a Simbody free rigid body (mass, inertia, four rotors with
// first-order motor lag, drag, wind, gravity, compliant ground contact), stepped at a fixed
// 1 ms with a lean semi-implicit Euler path. Host-only; owns no I/O, never reads a clock.
//
// Frames: Simbody Ground is world NED (gravity +Z), the body frame is FRD, quaternions are
// Hamilton (w, x, y, z) body-to-world. Rotor layout (derived from the mixer in DESIGN §4,
// PWM1 = T - yaw + roll + pitch, ...): with +roll torque about +X needing lift on the left and
// +pitch torque about +Y needing lift at the front,
//   rotor 0 (PWM1, ESC 20) front-left  (+x, -y), spins CW  seen from above (reaction -yaw)
//   rotor 1 (PWM2, ESC 21) front-right (+x, +y), spins CCW seen from above (reaction +yaw)
//   rotor 2 (PWM3, ESC 22) rear-right  (-x, +y), spins CW  seen from above (reaction -yaw)
//   rotor 3 (PWM4, ESC 23) rear-left   (-x, -y), spins CCW seen from above (reaction +yaw)
// Motor command u in [0, 1] sets the steady rotor speed omega = sqrt(u) * omega_max, so steady
// thrust is linear in u (AirSim's convention): T = u * T_max.
#pragma once

#include <Eigen/Core>
#include <Eigen/Geometry>

#include <array>
#include <cstdint>
#include <functional>
#include <memory>
#include <random>
#include <stdexcept>
#include <string>

namespace canopy::sitl {

inline constexpr int kRotorCount = 4;

// Thrown for a bad airframe file: the message names the key and what is wrong with it.
class ConfigError : public std::runtime_error {
 public:
  using std::runtime_error::runtime_error;
};

// Wind bounds (airframe file and canopy-sim --wind/--gust): a steady component beyond 30 m/s
// (a storm) or gusts beyond 20 m/s sigma are refused, not flown.
inline constexpr double kMaxWindMS = 30.0;
inline constexpr double kMaxGustStdMS = 20.0;

struct WindConfig {
  Eigen::Vector3d steady_ned_m_s{0.0, 0.0, 0.0};
  double gust_std_m_s = 0.0;     // standard deviation of each gust component
  double gust_tau_s = 2.0;       // correlation time of the gust process (Ornstein-Uhlenbeck)
};

// The flight pack (sitl/sensors' battery model): its voltage falls with the charge used (open
// circuit linear from cells x 4.2 V full to cells x 3.3 V empty) and with the current drawn
// (internal resistance x current, the current from the rotors' shaft power). Thrust does not
// depend on it. The defaults (4S 5 Ah) leave the default airframe near 4.0 V per cell after a
// 10-minute hover, far above the firmware's low threshold (3.5 V).
struct BatteryConfig {
  double cells = 4;                       // in series, a whole number
  double capacity_mah = 5000.0;
  double internal_resistance_ohm = 0.02;  // the pack's
};

// Defaults: AirSim's generic quad (DESIGN §4).
struct AirframeConfig {
  double mass_kg = 1.0;                         // total, including motors
  double arm_m = 0.2275;                        // centre to rotor axis
  Eigen::Vector3d body_box_m{0.18, 0.11, 0.04}; // x (forward), y (right), z (down) extents
  double motor_mass_kg = 0.055;                 // each, a point mass at the rotor
  double prop_diameter_m = 0.2286;
  double thrust_coefficient = 0.109919;         // C_T: T = C_T rho n^2 D^4, n in rev/s
  double power_coefficient = 0.040164;          // C_P: P = C_P rho n^3 D^5
  double max_rpm = 6396.667;
  double air_density_kg_m3 = 1.225;
  double motor_time_constant_s = 0.02;          // first-order rotor speed lag
  double drag_linear_n_per_m_s = 0.15;          // F = -c1 v_air - c2 |v_air| v_air
  double drag_quadratic_n_per_m2_s2 = 0.08;
  double angular_drag_nm_per_rad_s = 0.003;     // M = -c w
  double gear_height_m = 0.06;                  // landing feet below the body origin
  double contact_stiffness_n_per_m = 3000.0;    // per foot
  double contact_damping_n_s_per_m = 40.0;      // per foot
  double friction_coefficient = 0.8;            // Coulomb limit
  double friction_damping_n_s_per_m = 30.0;     // regularised (viscous) friction below the limit
  double gravity_m_s2 = 9.80665;
  WindConfig wind;
  BatteryConfig battery;
};

// Parses an airframe JSON object. Every key is optional (defaults above); unknown keys, numbers
// beyond a double (1e400) and values outside their physical range (validate()) throw
// ConfigError naming the key, the value and the rule, e.g.
// "airframe: 'mass_kg' 1e+09: must be within 0.05..20 kg".
AirframeConfig parse_airframe_json(const std::string& text);
AirframeConfig load_airframe_file(const std::string& path);
// Range checks shared by the parser and programmatic users (the ranges are in config.cpp and
// docs/sitl.md); throws ConfigError.
void validate(const AirframeConfig& config);

// Derived rotor constants (per rotor) in rad/s units.
struct RotorConstants {
  double k_thrust = 0.0;     // N / (rad/s)^2
  double k_torque = 0.0;     // N m / (rad/s)^2
  double omega_max = 0.0;    // rad/s
  double thrust_max = 0.0;   // N
};
RotorConstants rotor_constants(const AirframeConfig& config);
// Rotor axis position in the body frame (FRD), metres, and spin sign (+1: CW seen from above,
// i.e. spinning about +Z_body; the body feels reaction torque -sign * k_Q w^2 about +Z).
Eigen::Vector3d rotor_position(const AirframeConfig& config, int rotor);
int rotor_spin_sign(int rotor);

// True state at a step boundary.
struct RigidState {
  uint64_t time_us = 0;
  Eigen::Vector3d position_ned{0, 0, 0};
  Eigen::Vector3d velocity_ned{0, 0, 0};
  Eigen::Vector3d acceleration_ned{0, 0, 0};     // at the start of the last step
  Eigen::Quaterniond attitude{1, 0, 0, 0};       // body-to-world
  Eigen::Vector3d angular_velocity_body{0, 0, 0};// FRD, rad/s
  Eigen::Vector3d specific_force_body{0, 0, 0};  // what an ideal accelerometer reads
  Eigen::Vector3d wind_ned{0, 0, 0};
  std::array<double, kRotorCount> rotor_omega{}; // rad/s
  std::array<double, kRotorCount> rotor_thrust{};// N
  bool on_ground = false;                        // a foot is in contact
  double contact_force_n = 0.0;                  // total normal ground force
};

// The ground under the vehicle: the D coordinate (m, NED, down positive) of the ground surface
// at (north, east). Must be continuous and cheap; called a few times per foot in contact.
using GroundFunction = std::function<double(double north_m, double east_m)>;

class Airframe {
 public:
  static constexpr double kStepS = 0.001;
  static constexpr uint64_t kStepUs = 1000;

  // seed drives the wind gusts only (the airframe is otherwise deterministic).
  Airframe(const AirframeConfig& config, uint64_t seed);
  ~Airframe();
  Airframe(const Airframe&) = delete;
  Airframe& operator=(const Airframe&) = delete;

  // Places the vehicle at rest with its feet on the ground at (north, east), heading yaw_rad.
  void reset(double north_m, double east_m, double yaw_rad);
  // Terrain for the ground contact (default: the flat plane D = 0). The contact force acts
  // along the local surface normal (from the function's slope by central differences) and
  // friction in the tangent plane. Call before reset() so the vehicle is placed on it.
  void set_ground(GroundFunction ground);
  // D of the ground at (north, east) (0 without a ground function).
  double ground_d(double north_m, double east_m) const;
  // Moves the vehicle to position_ned with attitude q, at rest (zero linear and angular
  // velocity); time, rotor speeds, motor commands and wind are kept. For the evaluation's
  // interventions (a pilot carrying the vehicle back to a safe pose).
  void place(const Eigen::Vector3d& position_ned, const Eigen::Quaterniond& attitude);
  // Motor demands in [0, 1] (callers validate; values outside are a programmer error).
  void set_motor_commands(const std::array<double, kRotorCount>& u);
  // Advances exactly kStepS on the lean path: the same force model and the free body's
  // Newton-Euler equations (Simbody's mass properties) integrated in place in the SimTK::State
  // by semi-implicit Euler. No realize, no heap allocation; about a microsecond.
  void step();
  // The same step through Simbody's realize(Acceleration) (its own equations of motion).
  void step_simbody();
  // Largest |udot| difference between the lean equations and Simbody's realize(Acceleration)
  // at the current state and inputs (rad/s^2, m/s^2). The simulator samples it while flying.
  double cross_check();
  const RigidState& state() const { return state_; }
  const AirframeConfig& config() const { return config_; }
  const RotorConstants& rotors() const { return rotor_; }


 private:
  struct Impl;
  void update_wind();
  void update_rotors();
  void lean_udot(std::array<double, 6>& udot) const;
  void publish_state();

  AirframeConfig config_;
  RotorConstants rotor_;
  std::unique_ptr<Impl> impl_;
  RigidState state_;
  std::array<double, kRotorCount> command_{};
  std::mt19937_64 rng_;
  std::normal_distribution<double> normal_{0.0, 1.0};
  Eigen::Vector3d gust_{0, 0, 0};
  uint64_t step_count_ = 0;
  GroundFunction ground_;
};

}  // namespace canopy::sitl

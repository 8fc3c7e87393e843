// hover_thrust: learns the collective thrust that holds the vehicle's altitude, in flight, from
// vertical acceleration against collective (in the spirit of PX4's mc_hover_thrust_estimator):
// a one-state Kalman filter on the hover thrust h, with the measurement model
//   a_up = g * (T / h - 1)        (T the collective in 0..1, a_up the vertical acceleration, up +)
// linearised at the estimate each update, a random-walk process noise so h follows a draining
// battery or a picked-up payload, an innovation gate against bumps, and a measurement noise that
// adapts to what the innovations show. The estimate stays within [h_min, h_max]; reset() (call
// it on arming) starts again from the configured guess. firmware/stages/position runs it and
// flies hover_thrust() as its feed-forward from the first fused update after lift-off.
// Owns no I/O, reads no clock (dt comes in), never allocates or throws; not for interrupts
// (a few float divisions per update, O(1)).
#pragma once

#include <cstdint>

namespace canopy::hover_thrust {

struct Config {
  float initial = 0.5f;           // hover thrust guess at reset (the `hover_thr` parameter)
  float initial_std = 0.1f;       // its standard deviation
  float min = 0.1f;               // bounds of the estimate (PX4 MPC_THR_HOVER: 0.1..0.8)
  float max = 0.9f;
  float process_std_per_s = 0.01f;     // random walk of h (1/s^0.5): battery sag, payload
  float accel_noise_std = 0.5f;        // initial measurement noise (m/s^2)
  float accel_noise_min = 0.1f;        // bounds of the adapted measurement noise (m/s^2)
  float accel_noise_max = 4.0f;
  float noise_adapt_tau_s = 2.0f;      // time constant of the measurement-noise adaptation
  float gate_sigmas = 3.0f;            // innovations beyond this many sigmas are not fused
  float valid_std = 0.03f;             // valid() once the estimate's std is below this
  float gravity = 9.80665f;
};

// Why a configuration was refused (set_config keeps the previous one).
enum class ConfigError : uint8_t { kNone, kBounds, kInitial, kNoise, kTime, kGravity };
const char* to_string(ConfigError e);

struct Input {
  float dt_s = 0.0f;               // since the last update (clamped to kMaxDtS)
  float collective = 0.0f;         // thrust command 0..1 sent to the mixer
  float accel_up_m_s2 = 0.0f;      // vertical acceleration (world up +), gravity removed
  bool in_air = false;             // not landed: on the ground the model does not hold
};

struct Status {
  float hover_thrust = 0.5f;
  float std = 0.1f;                // standard deviation of the estimate
  float accel_noise_std = 0.5f;    // the adapted measurement noise
  float innovation = 0.0f;         // last innovation (m/s^2)
  float test_ratio = 0.0f;         // last innovation / its sigma
  uint32_t fused = 0;              // updates that moved the estimate
  uint32_t rejected = 0;           // updates beyond the gate
  uint32_t skipped = 0;            // not in air, bad dt, non-finite or out-of-range input
};

class Estimator {
 public:
  static constexpr float kMaxDtS = 0.1f;
  static constexpr float kMinCollective = 0.02f;   // below: no information on h

  Estimator() { reset(); }
  explicit Estimator(const Config& c);
  ConfigError set_config(const Config& c);   // validates; resets on success
  const Config& config() const { return cfg_; }

  // Arming: back to the configured guess and its uncertainty.
  void reset();
  // One step. Returns true when the measurement was fused.
  bool update(const Input& in);

  float hover_thrust() const { return st_.hover_thrust; }
  bool valid() const { return st_.std < cfg_.valid_std; }
  const Status& status() const { return st_; }

 private:
  Config cfg_{};
  Status st_{};
  float var_ = 0.0f;          // variance of h
  float noise_var_ = 0.0f;    // measurement noise variance (adapted)
};

}  // namespace canopy::hover_thrust

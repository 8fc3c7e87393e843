// Hover-thrust Kalman filter (see hover_thrust.hpp).
#include "firmware/hover_thrust/hover_thrust.hpp"

namespace canopy::hover_thrust {
namespace {

bool finite(float x) { return x == x && x <= 3.4e38f && x >= -3.4e38f; }
float clampf(float x, float lo, float hi) { return x < lo ? lo : (x > hi ? hi : x); }
float sq(float x) { return x * x; }
float abs_f(float x) { return x < 0.0f ? -x : x; }

ConfigError check(const Config& c) {
  if (!(c.min > 0.0f && c.min < c.max && c.max < 1.0f)) return ConfigError::kBounds;
  if (!(c.initial >= c.min && c.initial <= c.max && c.initial_std > 0.0f && c.initial_std < 1.0f))
    return ConfigError::kInitial;
  if (!(c.process_std_per_s >= 0.0f && c.process_std_per_s < 1.0f && c.accel_noise_min > 0.0f &&
        c.accel_noise_min <= c.accel_noise_std && c.accel_noise_std <= c.accel_noise_max &&
        c.accel_noise_max < 100.0f && c.gate_sigmas >= 1.0f && c.gate_sigmas <= 100.0f &&
        c.valid_std > 0.0f && c.valid_std < 1.0f))
    return ConfigError::kNoise;
  if (!(c.noise_adapt_tau_s > 0.0f && c.noise_adapt_tau_s < 1000.0f)) return ConfigError::kTime;
  if (!(c.gravity > 0.0f && c.gravity < 100.0f)) return ConfigError::kGravity;
  return ConfigError::kNone;
}

}  // namespace

const char* to_string(ConfigError e) {
  switch (e) {
    case ConfigError::kNone: return "ok";
    case ConfigError::kBounds: return "bounds must satisfy 0 < min < max < 1";
    case ConfigError::kInitial: return "initial must lie within [min, max] with 0 < initial_std < 1";
    case ConfigError::kNoise: return "noise, gate or valid_std out of range";
    case ConfigError::kTime: return "noise_adapt_tau_s must be in (0, 1000) s";
    case ConfigError::kGravity: return "gravity must be in (0, 100) m/s^2";
  }
  return "?";
}

Estimator::Estimator(const Config& c) {
  if (check(c) == ConfigError::kNone) cfg_ = c;
  reset();
}

ConfigError Estimator::set_config(const Config& c) {
  const ConfigError e = check(c);
  if (e != ConfigError::kNone) return e;
  cfg_ = c;
  reset();
  return e;
}

void Estimator::reset() {
  st_ = Status{};
  st_.hover_thrust = cfg_.initial;
  st_.std = cfg_.initial_std;
  st_.accel_noise_std = cfg_.accel_noise_std;
  var_ = sq(cfg_.initial_std);
  noise_var_ = sq(cfg_.accel_noise_std);
}

bool Estimator::update(const Input& in) {
  if (!in.in_air || !finite(in.dt_s) || !(in.dt_s > 0.0f) || !finite(in.collective) || !finite(in.accel_up_m_s2) ||
      in.collective < kMinCollective || in.collective > 1.0f) {
    ++st_.skipped;
    return false;
  }
  const float dt = in.dt_s < kMaxDtS ? in.dt_s : kMaxDtS;
  // Predict: h is a random walk.
  var_ += sq(cfg_.process_std_per_s) * dt;
  const float h = st_.hover_thrust;
  const float g = cfg_.gravity;
  // Measurement a_up = g (T / h - 1); H = d a_up / d h = -g T / h^2.
  const float predicted = g * (in.collective / h - 1.0f);
  const float innovation = in.accel_up_m_s2 - predicted;
  const float H = -g * in.collective / sq(h);
  const float s = sq(H) * var_ + noise_var_;   // innovation variance, > 0
  const float ratio = abs_f(innovation) / __builtin_sqrtf(s);
  st_.innovation = innovation;
  st_.test_ratio = ratio;
  // Measurement noise follows the innovations it sees (bounded), gated or not, so a vibrating
  // airframe widens it instead of being rejected for good.
  const float alpha = dt / (cfg_.noise_adapt_tau_s + dt);
  const float seen = clampf(sq(innovation) - sq(H) * var_, sq(cfg_.accel_noise_min), sq(cfg_.accel_noise_max));
  noise_var_ += alpha * (seen - noise_var_);
  st_.accel_noise_std = __builtin_sqrtf(noise_var_);
  if (ratio > cfg_.gate_sigmas) {
    ++st_.rejected;
    st_.std = __builtin_sqrtf(var_);
    return false;
  }
  const float k = var_ * H / s;
  st_.hover_thrust = clampf(h + k * innovation, cfg_.min, cfg_.max);
  var_ = clampf((1.0f - k * H) * var_, 1e-8f, sq(cfg_.initial_std));
  st_.std = __builtin_sqrtf(var_);
  ++st_.fused;
  return true;
}

}  // namespace canopy::hover_thrust

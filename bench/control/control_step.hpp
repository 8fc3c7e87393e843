// One full control step as the gyro-locked chain runs it: attitude fusion (Mahony update with a
// mag sample every 10th tick), attitude controller, rate PID (gyro + D-term biquads) and mixer.
// Shared by the Google Benchmark and the callgrind counter so both measure the same code.
#pragma once

#include <array>
#include <cmath>
#include <cstdint>

#include "firmware/control/control.hpp"
#include "firmware/estimation/estimation.hpp"

namespace canopy::bench {

inline constexpr int kSamples = 1024;  // input table cycled by the step loop
inline constexpr uint32_t kDtUs = 1000;

template <class T>
struct Inputs {
  std::array<math::Vec3<T>, kSamples> gyro;
  std::array<math::Vec3<T>, kSamples> accel;
  std::array<math::Vec3<T>, kSamples> mag;
  std::array<math::Quat<T>, kSamples> setpoint;
  std::array<T, kSamples> thrust;
};

// Deterministic, plausible flight data (no RNG: a few incommensurate sines).
template <class T>
Inputs<T> make_inputs() {
  Inputs<T> in;
  for (int i = 0; i < kSamples; ++i) {
    const double t = i * 1e-3;
    const double r = 0.2 * std::sin(3.1 * t), p = 0.15 * std::sin(2.3 * t + 1.0),
                 y = 0.5 * std::sin(0.7 * t);
    const math::Quat<double> q = math::quat_from_euler(r, p, y);
    const math::Vec3<double> a = q.conjugate() * math::Vec3<double>(0.3 * std::sin(5.0 * t), 0.0, -9.80665);
    const math::Vec3<double> m = q.conjugate() * math::Vec3<double>(0.21, 0.0, 0.43);
    in.gyro[i] = math::cast_vec<T>(math::Vec3<double>(0.62 * std::cos(3.1 * t), 0.35 * std::cos(2.3 * t + 1.0),
                                                      0.35 * std::cos(0.7 * t)));
    in.accel[i] = math::cast_vec<T>(a);
    in.mag[i] = math::cast_vec<T>(m);
    in.setpoint[i] = math::cast_quat<T>(math::quat_from_euler(0.8 * r, 0.8 * p, 0.9 * y));
    in.thrust[i] = T(0.6 + 0.1 * std::sin(1.7 * t));
  }
  return in;
}

template <class T>
struct Chain {
  estimation::AttitudeEstimator<T> est;
  control::AttitudeController<T> att;
  control::RateController<T> rate;
  control::Mixer<T> mixer;
  Chain() {
    est.reset();
    est.set_fast_convergence(false);
  }
  // One tick; returns motor 1 so the caller can keep the result alive.
  T step(const Inputs<T>& in, int i) {
    if ((i % 10) == 0) est.set_mag(in.mag[i]);
    est.update(in.gyro[i], in.accel[i], kDtUs);
    const math::Vec3<T> rate_sp = att.update(est.attitude(), in.setpoint[i]);
    rate.set_saturated(mixer.saturated());
    const math::Vec3<T>& torque = rate.update(rate_sp, est.rates(), kDtUs);
    return mixer.mix(in.thrust[i], torque)[0];
  }
};

}  // namespace canopy::bench

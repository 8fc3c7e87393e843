// Deterministic synthetic sensor data for estimator/controller tests: a truth attitude driven
// by a body-rate profile (integrated exactly per step), and the IMU/mag readings it implies
// (plus a fixed gyro bias and seeded Gaussian noise). No translation: accel = R^T (0,0,-g).
#pragma once

#include <cmath>
#include <cstdint>
#include <random>

#include "firmware/math/math.hpp"

namespace canopy::testing {

using Vec3d = math::Vec3<double>;
using Quatd = math::Quat<double>;

struct ImuTruthSample {
  Vec3d gyro;       // measured, rad/s
  Vec3d accel;      // measured, m/s^2
  Vec3d mag;        // measured, gauss
  Quatd truth;      // attitude after this step (body -> world)
  Vec3d true_rate;  // rad/s
  uint32_t dt_us;
};

struct SyntheticImuConfig {
  uint32_t dt_us = 1000;
  Vec3d rate_amplitude{0.0, 0.0, 0.0};   // rad/s per axis
  Vec3d rate_freq_hz{0.31, 0.23, 0.17};
  Vec3d rate_phase{0.0, 1.0, 2.0};
  Vec3d gyro_bias{0.0, 0.0, 0.0};
  double gyro_noise = 0.0;               // rad/s, 1 sigma
  double accel_noise = 0.0;              // m/s^2, 1 sigma
  double mag_noise = 0.0;                // gauss, 1 sigma
  Vec3d mag_world{0.21, 0.0, 0.43};      // NED field, gauss (northern mid latitude)
  Vec3d extra_accel_world{0.0, 0.0, 0.0};  // kinematic acceleration added (m/s^2)
  Quatd initial = Quatd::Identity();
  uint32_t seed = 12345;
};

class SyntheticImu {
 public:
  explicit SyntheticImu(const SyntheticImuConfig& c) : c_(c), q_(c.initial), rng_(c.seed) {}

  ImuTruthSample step() {
    const double dt = c_.dt_us * 1e-6;
    const double t = t_;
    Vec3d w;
    for (int i = 0; i < 3; ++i) {
      w[i] = c_.rate_amplitude[i] * std::sin(2.0 * math::kPi * c_.rate_freq_hz[i] * t + c_.rate_phase[i]);
    }
    // Exact rotation for a rate held over the step.
    const double ang = w.norm() * dt;
    Quatd dq = Quatd::Identity();
    if (ang > 0.0) {
      const Vec3d axis = w.normalized();
      dq = Quatd(std::cos(ang / 2), axis.x() * std::sin(ang / 2), axis.y() * std::sin(ang / 2),
                 axis.z() * std::sin(ang / 2));
    }
    q_ = (q_ * dq).normalized();
    t_ += dt;
    ImuTruthSample s;
    s.truth = q_;
    s.true_rate = w;
    s.dt_us = c_.dt_us;
    s.gyro = w + c_.gyro_bias + noise(c_.gyro_noise);
    const Vec3d f_world = c_.extra_accel_world - Vec3d(0, 0, 9.80665);
    s.accel = q_.conjugate() * f_world + noise(c_.accel_noise);
    s.mag = q_.conjugate() * c_.mag_world + noise(c_.mag_noise);
    return s;
  }
  double time_s() const { return t_; }
  const Quatd& truth() const { return q_; }
  SyntheticImuConfig& config() { return c_; }

 private:
  Vec3d noise(double sigma) {
    if (sigma <= 0.0) return Vec3d::Zero();
    return Vec3d(n_(rng_) * sigma, n_(rng_) * sigma, n_(rng_) * sigma);
  }
  SyntheticImuConfig c_;
  Quatd q_;
  double t_ = 0.0;
  std::mt19937 rng_;
  std::normal_distribution<double> n_{0.0, 1.0};
};

inline double deg(double rad) { return rad * 180.0 / math::kPi; }
inline double rad(double deg) { return deg * math::kPi / 180.0; }

}  // namespace canopy::testing

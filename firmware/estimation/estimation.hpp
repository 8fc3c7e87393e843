// estimation: attitude (Mahony quaternion complementary filter over gyro + accel + mag, with gyro
// bias) and GPS-free position (rangefinder + accelerometer vertically, optical flow
// horizontally). Pure algorithms: inputs and time steps are passed in; never reads a clock or a
// bus, never allocates, never uses simulator truth. Not reentrant per instance; ISR-safe.
//
// Frames: world NED, body FRD, attitude quaternion Hamilton body -> world. Accelerometer is
// specific force (level at rest reads (0, 0, -g)). Magnetometer in any unit (only direction
// is used). Time steps in integer microseconds.
#pragma once

#include <cstdint>

#include "firmware/base/base.hpp"
#include "firmware/hal/hal.hpp"
#include "firmware/math/math.hpp"

namespace canopy::estimation {

using math::Fixed;
using math::Quat;
using math::Vec3;

inline constexpr double kGravity_m_s2 = 9.80665;
// Accelerometer gating: the tilt correction is skipped while |a| is outside this band (the
// vehicle is accelerating, so |a| no longer measures gravity alone).
inline constexpr double kAccelGateMin_g = 0.85;
inline constexpr double kAccelGateMax_g = 1.15;
// A time step outside [kMinDtUs, kMaxDtUs] is rejected (counted), the state is left unchanged.
inline constexpr uint32_t kMinDtUs = 20;       // 50 kHz
inline constexpr uint32_t kMaxDtUs = 100000;   // 100 ms: longer means a missed sensor
// A magnetometer sample is used for this long after set_mag() (mag runs slower than the IMU).
inline constexpr uint32_t kMagHoldUs = 100000;

// All gains in SI. Defaults: Betaflight imu_dcm_kp 2500 -> kp 0.25 1/s.
struct AttitudeEstimatorConfig {
  float kp = 0.25f;               // 1/s: tilt correction gain from the accelerometer
  float mag_kp = 0.25f;           // 1/s: yaw correction gain from the magnetometer
  float ki = 0.02f;               // 1/s^2: gyro-bias integral gain (0 disables bias estimation)
  float max_bias_rad_s = 0.2f;    // bias estimate is clamped to +- this per axis
  // Bias is learned only while the (bias-corrected) rotation rate is below this: at high rates
  // gyro scale errors and accel lag would be mistaken for bias (as Betaflight does).
  float bias_learn_max_rate_rad_s = 0.5f;
  float mag_declination_rad = 0.0f;  // direction of magnetic north, clockwise from true north
  // After reset() or set_fast_convergence(true) the gains are multiplied by fast_gain_scale for
  // fast_duration_us (Betaflight boosts its kp the same way while disarmed).
  float fast_gain_scale = 10.0f;
  uint32_t fast_duration_us = 3000000;
  float accel_gate_min_g = static_cast<float>(kAccelGateMin_g);
  float accel_gate_max_g = static_cast<float>(kAccelGateMax_g);
};

// Counters a CLI can show.
struct AttitudeEstimatorStats {
  SaturatingCounter rejected_non_finite;  // gyro/accel/mag sample with NaN or Inf
  SaturatingCounter rejected_dt;          // dt_us outside [kMinDtUs, kMaxDtUs]
  SaturatingCounter accel_gated;          // updates whose accel was outside the gate
  SaturatingCounter updates;              // accepted updates
};

// AttitudeEstimator<T>, T = float or math::Fixed. Fixed tracks float within 0.02 deg on the
// recorded flight of tests/unit/control/float_fixed_test.cpp (measured 0.0026 deg): the
// quaternion and the bias integrals are kept in math::Integrator (32 fraction bits for Fixed).
// Call order: set_config() (optional), then update() per IMU sample; set_mag() whenever a mag
// sample arrives. The first accepted update with a gated-in accel initialises the attitude from
// accel (+ mag when one was given); set_attitude() initialises it explicitly.
// Cost per update: ~150 multiply-adds, no division for float (no sqrt either except accel norm).
template <class T>
class AttitudeEstimator {
 public:
  AttitudeEstimator() { set_config(AttitudeEstimatorConfig{}); }

  void set_config(const AttitudeEstimatorConfig& c) {
    cfg_ = c;
    kp_ = T(c.kp);
    mag_kp_ = T(c.mag_kp);
    ki_ = T(c.ki);
    fast_scale_ = T(c.fast_gain_scale);
    bias_rate2_ = T(static_cast<double>(c.bias_learn_max_rate_rad_s) *
                    static_cast<double>(c.bias_learn_max_rate_rad_s));
    gate_min2_ = T(static_cast<double>(c.accel_gate_min_g) * c.accel_gate_min_g);
    gate_max2_ = T(static_cast<double>(c.accel_gate_max_g) * c.accel_gate_max_g);
    mag_ref_ = Vec3<T>(T(std::cos(static_cast<double>(c.mag_declination_rad))),
                       T(std::sin(static_cast<double>(c.mag_declination_rad))), T(0));
    integ_limit_ = c.ki > 0.0f ? T(static_cast<double>(c.max_bias_rad_s) / c.ki) : T(0);
  }
  const AttitudeEstimatorConfig& config() const { return cfg_; }

  // Back to identity attitude, zero bias, not initialised, fast convergence armed.
  void reset() {
    store_q(Quat<T>::Identity());
    for (auto& i : integ_) i.reset();
    bias_ = Vec3<T>::Zero();
    rates_ = Vec3<T>::Zero();
    initialised_ = false;
    mag_age_us_ = kMagHoldUs;
    fast_left_us_ = cfg_.fast_duration_us;
  }

  // Set the attitude explicitly (normalised here); marks the estimator initialised.
  void set_attitude(const Quat<T>& q) {
    store_q(math::cast_quat<T>(math::cast_quat<double>(q).normalized()));
    initialised_ = true;
  }
  void set_fast_convergence(bool on) { fast_left_us_ = on ? cfg_.fast_duration_us : 0; }
  bool fast_convergence_active() const { return fast_left_us_ > 0; }

  // Latest magnetometer sample (body FRD). Returns false (counted, ignored) if non-finite or
  // zero. Used by the updates of the next kMagHoldUs.
  bool set_mag(const Vec3<T>& field) {
    if (!math::is_finite(field) || field.squaredNorm() == T(0)) {
      stats_.rejected_non_finite.bump();
      return false;
    }
    mag_ = field;
    mag_age_us_ = 0;
    return true;
  }

  // One IMU sample. gyro in rad/s (body FRD), accel specific force in m/s^2 (body FRD),
  // dt_us since the previous sample. Returns false when the sample was rejected (non-finite or
  // bad dt; counted, state unchanged).
  bool update(const Vec3<T>& gyro, const Vec3<T>& accel, uint32_t dt_us) {
    if (!math::is_finite(gyro) || !math::is_finite(accel)) {
      stats_.rejected_non_finite.bump();
      return false;
    }
    if (dt_us < kMinDtUs || dt_us > kMaxDtUs) {
      stats_.rejected_dt.bump();
      return false;
    }
    stats_.updates.bump();
    const bool mag_fresh = mag_age_us_ < kMagHoldUs;
    mag_age_us_ = mag_age_us_ > kMagHoldUs ? kMagHoldUs : mag_age_us_ + dt_us;

    // Accelerometer in g; gate on |a|^2 (no sqrt when gated out).
    const Vec3<T> a_g = accel * inv_g_;
    const T a2 = a_g.squaredNorm();
    const bool accel_ok = gate_min2_ <= a2 && a2 <= gate_max2_;
    accel_gated_ = !accel_ok;
    if (!accel_ok) stats_.accel_gated.bump();

    if (!initialised_) {
      if (accel_ok) init_from(accel, mag_fresh ? &mag_ : nullptr);
      rates_ = gyro - bias_;
      return true;
    }

    // Third row of R (body -> world): world Down expressed in body.
    const T w = q_.w(), x = q_.x(), y = q_.y(), z = q_.z();
    const Vec3<T> down_b(T(2) * (x * z - w * y), T(2) * (y * z + w * x),
                         w * w - x * x - y * y + z * z);

    Vec3<T> e_acc = Vec3<T>::Zero();
    if (accel_ok) {
      // Measured "up" (specific force direction) x estimated up (= -down_b).
      const Vec3<T> up_meas = a_g / math::sqrt(a2);
      e_acc = up_meas.cross(-down_b);
    }

    Vec3<T> e_mag = Vec3<T>::Zero();
    if (mag_fresh) {
      // Field in world with the estimated attitude, horizontal part only: the error is a
      // rotation about world Down, so the magnetometer can only change yaw.
      const Vec3<T> m_w = q_ * mag_;
      const T h2 = m_w.x() * m_w.x() + m_w.y() * m_w.y();
      if (h2 > T(0)) {
        const T inv_h = T(1) / math::sqrt(h2);
        const T hx = m_w.x() * inv_h, hy = m_w.y() * inv_h;
        const T ez_w = hx * mag_ref_.y() - hy * mag_ref_.x();  // (h x ref).z
        e_mag = down_b * ez_w;                                   // R^T (0, 0, ez_w)
      }
    }

    T kp = kp_, mag_kp = mag_kp_;
    if (fast_left_us_ > 0) {
      kp = kp * fast_scale_;
      mag_kp = mag_kp * fast_scale_;
      fast_left_us_ = fast_left_us_ > dt_us ? fast_left_us_ - dt_us : 0;
    }

    // Gyro bias: bias = -ki * integral(e dt), learned only when slow and corrected.
    const Vec3<T> rate_nb = gyro - bias_;
    if (ki_ > T(0) && fast_left_us_ == 0 && rate_nb.squaredNorm() < bias_rate2_ &&
        (accel_ok || mag_fresh)) {
      const Vec3<T> e = e_acc + e_mag;
      for (int i = 0; i < 3; ++i) {
        integ_[i].add(e[i], dt_us);
        integ_[i].clamp(-integ_limit_, integ_limit_);
        bias_[i] = -(ki_ * integ_[i].value());
      }
    }

    rates_ = gyro - bias_;
    const Vec3<T> omega = rates_ + e_acc * kp + e_mag * mag_kp;

    // q += 0.5 * q (x) (0, omega) * dt. The quaternion is integrated in math::Integrator (for
    // Fixed: 32 fraction bits), because a per-tick increment rounded to Q16.16 would be a rate
    // error of up to 0.015 rad/s at 1 kHz; q_dot itself is rounded once (~1e-5 rad/s).
    const Vec3<T> h = omega * T(0.5);
    const T dw[3] = {x, y, z}, dwv[3] = {-h.x(), -h.y(), -h.z()};
    const T dx[3] = {w, y, z}, dxv[3] = {h.x(), h.z(), -h.y()};
    const T dy[3] = {w, x, z}, dyv[3] = {h.y(), -h.z(), h.x()};
    const T dz[3] = {w, x, y}, dzv[3] = {h.z(), h.y(), -h.x()};
    qi_[0].add(math::dot_n(dw, dwv), dt_us);
    qi_[1].add(math::dot_n(dx, dxv), dt_us);
    qi_[2].add(math::dot_n(dy, dyv), dt_us);
    qi_[3].add(math::dot_n(dz, dzv), dt_us);
    // Renormalise with one Newton step for 1/sqrt (|q| stays within ~1e-6 of 1): no division.
    Quat<T> qn(qi_[0].value(), qi_[1].value(), qi_[2].value(), qi_[3].value());
    const T n2 = qn.coeffs().squaredNorm();
    const T s = (T(3) - n2) * T(0.5);
    if (s != T(1)) {
      for (auto& c : qi_) c.scale(s);
      qn = Quat<T>(qi_[0].value(), qi_[1].value(), qi_[2].value(), qi_[3].value());
    }
    q_ = qn;
    return true;
  }

  bool initialised() const { return initialised_; }
  const Quat<T>& attitude() const { return q_; }           // body -> world
  const Vec3<T>& rates() const { return rates_; }           // gyro - bias, rad/s, body FRD
  const Vec3<T>& gyro_bias() const { return bias_; }        // rad/s, body FRD
  math::Euler<T> euler() const { return math::euler_from_quat(q_); }  // ZYX, rad
  bool accel_gated() const { return accel_gated_; }         // last update ignored the accel
  const AttitudeEstimatorStats& stats() const { return stats_; }

 private:
  void init_from(const Vec3<T>& accel, const Vec3<T>* mag) {
    const double ax = static_cast<double>(accel.x()), ay = static_cast<double>(accel.y()),
                 az = static_cast<double>(accel.z());
    const double roll = std::atan2(-ay, -az);
    const double pitch = std::atan2(ax, std::sqrt(ay * ay + az * az));
    double yaw = 0.0;
    if (mag != nullptr) {
      // Level the field with roll/pitch: m_h = Ry(pitch) Rx(roll) m_b = Rz(yaw)^T m_world.
      const Quat<double> tilt = math::quat_from_euler(roll, pitch, 0.0);
      const Vec3<double> mh = tilt * math::cast_vec<double>(*mag);
      yaw = math::wrap_pi(static_cast<double>(cfg_.mag_declination_rad) - std::atan2(mh.y(), mh.x()));
    }
    store_q(math::quat_from_euler(T(roll), T(pitch), T(yaw)));
    initialised_ = true;
  }
  void store_q(const Quat<T>& q) {
    q_ = q;
    qi_[0].reset(q.w());
    qi_[1].reset(q.x());
    qi_[2].reset(q.y());
    qi_[3].reset(q.z());
  }

  AttitudeEstimatorConfig cfg_{};
  T kp_{}, mag_kp_{}, ki_{}, fast_scale_{}, bias_rate2_{}, gate_min2_{}, gate_max2_{};
  T integ_limit_{};
  T inv_g_ = T(1.0 / kGravity_m_s2);
  Vec3<T> mag_ref_ = Vec3<T>::Zero();
  Quat<T> q_ = Quat<T>::Identity();
  math::Integrator<T> integ_[3]{};
  math::Integrator<T> qi_[4]{};  // quaternion w, x, y, z with extra precision
  Vec3<T> bias_ = Vec3<T>::Zero();
  Vec3<T> rates_ = Vec3<T>::Zero();
  Vec3<T> mag_ = Vec3<T>::Zero();
  uint32_t mag_age_us_ = kMagHoldUs;
  uint32_t fast_left_us_ = 3000000;
  bool initialised_ = false;
  bool accel_gated_ = false;
  AttitudeEstimatorStats stats_{};
};

// ---------------------------------------------------------------------------------------------
// PositionEstimator (float): GPS-free position in a local NED frame whose origin is where the
// estimator was reset (north/east) and the ground under the vehicle (down: -height).
//  - Vertical: third-order complementary filter (ArduPilot's inertial-nav form) of the
//    rangefinder height against world-frame accelerometer, with an accel-bias state;
//    gains k1 = 3/tau, k2 = 3/tau^2, k3 = 1/tau^3.
//  - Horizontal: optical-flow velocity (flow minus gyro, scaled by the range along the camera
//    axis, rotated to NED by yaw), blended with world-frame acceleration, integrated to
//    position. Flow convention (PX4 / HereFlow): integrals are equivalent body rotations about
//    X and Y, so for a pure translation flow_x = +v_body_y / range, flow_y = -v_body_x / range.
//  - Validity: z_valid while a good range arrived within range_timeout_us; xy_valid while good
//    flow arrived within flow_timeout_us and z is valid. Invalid sources are still flagged,
//    never silently used.
// Call order: predict() at IMU rate with the estimated attitude; update_range()/update_flow()
// when samples arrive (their timestamps must come from the same clock as predict's now_us).
// ---------------------------------------------------------------------------------------------
struct PositionEstimatorConfig {
  float z_time_constant_s = 0.6f;     // vertical complementary filter time constant
  float xy_time_constant_s = 0.25f;   // horizontal flow-vs-accel blend time constant
  float range_min_m = 0.02f;          // readings outside [min, max] are rejected
  float range_max_m = 8.0f;
  float max_tilt_rad = 0.7f;          // range/flow ignored beyond this tilt (~40 deg)
  uint8_t flow_min_quality = 25;      // 0..255
  float flow_max_rate_rad_s = 10.0f;  // compensated flow rate beyond this is rejected
  uint32_t range_timeout_us = 500000;  // = vehicle::kRangeTimeoutMs: the estimate stays valid
  uint32_t flow_timeout_us = 500000;   // on dead reckoning until the failsafe takes over
  float max_accel_bias_m_s2 = 1.0f;   // clamp of the vertical accel-bias state
};

struct PositionEstimate {
  Vec3<float> position_ned_m = Vec3<float>::Zero();
  Vec3<float> velocity_ned_m_s = Vec3<float>::Zero();
  float height_agl_m = 0.0f;          // from the filter (= -position_ned_m.z())
  float accel_bias_down_m_s2 = 0.0f;
  bool z_valid = false;
  bool xy_valid = false;
  uint64_t timestamp_us = 0;
};

struct PositionEstimatorStats {
  SaturatingCounter rejected_non_finite;
  SaturatingCounter rejected_range;    // invalid flag, out of range, too tilted
  SaturatingCounter rejected_flow;     // quality, interval, rate, no height, too tilted
  SaturatingCounter time_gaps;         // predict() with dt <= 0 or > kMaxDtUs
};

class PositionEstimator {
 public:
  PositionEstimator() { set_config(PositionEstimatorConfig{}); }
  void set_config(const PositionEstimatorConfig& c) { cfg_ = c; }
  const PositionEstimatorConfig& config() const { return cfg_; }

  void reset() {
    est_ = PositionEstimate{};
    accel_bias_d_ = 0.0f;
    last_imu_us_ = 0;
    have_time_ = false;
    last_range_us_ = 0;
    last_flow_us_ = 0;
    have_range_ = false;
    have_flow_ = false;
    range_along_axis_m_ = 0.0f;
  }

  // IMU-rate prediction. attitude: body -> world (unit); accel: specific force, body FRD.
  // Returns false (counted) for non-finite input or a time gap (state then only re-timed).
  bool predict(uint64_t now_us, const Quat<float>& attitude, const Vec3<float>& accel_body) {
    if (!math::is_finite(attitude) || !math::is_finite(accel_body)) {
      stats_.rejected_non_finite.bump();
      return false;
    }
    att_ = attitude;
    if (!have_time_) {
      have_time_ = true;
      last_imu_us_ = now_us;
      refresh_validity(now_us);
      return true;
    }
    if (now_us <= last_imu_us_ || now_us - last_imu_us_ > kMaxDtUs) {
      stats_.time_gaps.bump();
      last_imu_us_ = now_us > last_imu_us_ ? now_us : last_imu_us_;
      refresh_validity(last_imu_us_);
      return false;
    }
    const float dt = static_cast<float>(now_us - last_imu_us_) * 1e-6f;
    last_imu_us_ = now_us;
    const Vec3<float> a_w =
        attitude * accel_body + Vec3<float>(0.0f, 0.0f, static_cast<float>(kGravity_m_s2));
    Vec3<float>& p = est_.position_ned_m;
    Vec3<float>& v = est_.velocity_ned_m_s;
    const float az = a_w.z() + accel_bias_d_;
    p.z() += v.z() * dt + 0.5f * az * dt * dt;
    v.z() += az * dt;
    for (int i = 0; i < 2; ++i) {
      p[i] += v[i] * dt + 0.5f * a_w[i] * dt * dt;
      v[i] += a_w[i] * dt;
    }
    est_.timestamp_us = now_us;
    refresh_validity(now_us);
    return true;
  }

  // Rangefinder sample (distance along body +Z). Returns true when used.
  bool update_range(const hal::RangeSample& s) {
    if (!std::isfinite(s.range_m)) {
      stats_.rejected_non_finite.bump();
      return false;
    }
    const float cos_tilt = down_component();
    if (!s.valid || s.range_m < cfg_.range_min_m || s.range_m > cfg_.range_max_m ||
        cos_tilt < std::cos(cfg_.max_tilt_rad)) {
      stats_.rejected_range.bump();
      return false;
    }
    const float h = s.range_m * cos_tilt;
    range_along_axis_m_ = s.range_m;
    Vec3<float>& p = est_.position_ned_m;
    Vec3<float>& v = est_.velocity_ned_m_s;
    const bool fresh = have_range_ && s.timestamp_us > last_range_us_ &&
                       s.timestamp_us - last_range_us_ <= cfg_.range_timeout_us;
    if (!fresh) {
      // (Re)acquire: snap height, keep velocity, drop bias.
      p.z() = -h;
      v.z() = 0.0f;
      accel_bias_d_ = 0.0f;
    } else {
      const float dt = static_cast<float>(s.timestamp_us - last_range_us_) * 1e-6f;
      const float tau = cfg_.z_time_constant_s;
      const float k1 = 3.0f / tau, k2 = 3.0f / (tau * tau), k3 = 1.0f / (tau * tau * tau);
      const float err = -h - p.z();
      p.z() += k1 * err * dt;
      v.z() += k2 * err * dt;
      accel_bias_d_ = math::constrain(accel_bias_d_ + k3 * err * dt, -cfg_.max_accel_bias_m_s2,
                                      cfg_.max_accel_bias_m_s2);
    }
    have_range_ = true;
    last_range_us_ = s.timestamp_us;
    refresh_validity(last_imu_us_ > s.timestamp_us ? last_imu_us_ : s.timestamp_us);
    return true;
  }

  // Optical-flow sample. Returns true when used.
  bool update_flow(const hal::FlowSample& s) {
    if (!std::isfinite(s.integration_interval_s) || !std::isfinite(s.flow_integral_rad[0]) ||
        !std::isfinite(s.flow_integral_rad[1]) || !std::isfinite(s.gyro_integral_rad[0]) ||
        !std::isfinite(s.gyro_integral_rad[1])) {
      stats_.rejected_non_finite.bump();
      return false;
    }
    refresh_validity(last_imu_us_ > s.timestamp_us ? last_imu_us_ : s.timestamp_us);
    const float dt = s.integration_interval_s;
    if (dt <= 0.0f || dt > 0.5f || s.quality < cfg_.flow_min_quality || !est_.z_valid ||
        down_component() < std::cos(cfg_.max_tilt_rad) || range_along_axis_m_ <= 0.0f) {
      stats_.rejected_flow.bump();
      return false;
    }
    const float cx = (s.flow_integral_rad[0] - s.gyro_integral_rad[0]) / dt;
    const float cy = (s.flow_integral_rad[1] - s.gyro_integral_rad[1]) / dt;
    if (std::fabs(cx) > cfg_.flow_max_rate_rad_s || std::fabs(cy) > cfg_.flow_max_rate_rad_s) {
      stats_.rejected_flow.bump();
      return false;
    }
    const float vbx = -cy * range_along_axis_m_;
    const float vby = cx * range_along_axis_m_;
    const float yaw = yaw_of(att_);
    const float c = std::cos(yaw), sn = std::sin(yaw);
    const float vn = c * vbx - sn * vby;
    const float ve = sn * vbx + c * vby;
    Vec3<float>& v = est_.velocity_ned_m_s;
    const bool fresh = have_flow_ && s.timestamp_us > last_flow_us_ &&
                       s.timestamp_us - last_flow_us_ <= cfg_.flow_timeout_us;
    if (!fresh) {
      v.x() = vn;
      v.y() = ve;
    } else {
      const float dtf = static_cast<float>(s.timestamp_us - last_flow_us_) * 1e-6f;
      const float alpha = math::constrain(dtf / cfg_.xy_time_constant_s, 0.0f, 1.0f);
      v.x() += alpha * (vn - v.x());
      v.y() += alpha * (ve - v.y());
    }
    have_flow_ = true;
    last_flow_us_ = s.timestamp_us;
    refresh_validity(last_imu_us_ > s.timestamp_us ? last_imu_us_ : s.timestamp_us);
    return true;
  }

  // Move the horizontal origin (e.g. "hold here"): sets north/east position.
  void set_position_ne(float north_m, float east_m) {
    est_.position_ned_m.x() = north_m;
    est_.position_ned_m.y() = east_m;
  }

  const PositionEstimate& estimate() const { return est_; }
  const PositionEstimatorStats& stats() const { return stats_; }

 private:
  // Cosine of tilt: world Down component of body Z.
  float down_component() const {
    const Quat<float>& q = att_;
    return q.w() * q.w() - q.x() * q.x() - q.y() * q.y() + q.z() * q.z();
  }
  static float yaw_of(const Quat<float>& q) {
    return std::atan2(2.0f * (q.w() * q.z() + q.x() * q.y()),
                      1.0f - 2.0f * (q.y() * q.y() + q.z() * q.z()));
  }
  void refresh_validity(uint64_t now_us) {
    est_.z_valid = have_range_ && now_us >= last_range_us_ &&
                   now_us - last_range_us_ <= cfg_.range_timeout_us;
    est_.xy_valid = est_.z_valid && have_flow_ && now_us >= last_flow_us_ &&
                    now_us - last_flow_us_ <= cfg_.flow_timeout_us;
    est_.height_agl_m = -est_.position_ned_m.z();
    est_.accel_bias_down_m_s2 = accel_bias_d_;
  }

  PositionEstimatorConfig cfg_{};
  PositionEstimate est_{};
  PositionEstimatorStats stats_{};
  Quat<float> att_ = Quat<float>::Identity();
  float accel_bias_d_ = 0.0f;
  float range_along_axis_m_ = 0.0f;
  uint64_t last_imu_us_ = 0;
  uint64_t last_range_us_ = 0;
  uint64_t last_flow_us_ = 0;
  bool have_time_ = false;
  bool have_range_ = false;
  bool have_flow_ = false;
};

}  // namespace canopy::estimation

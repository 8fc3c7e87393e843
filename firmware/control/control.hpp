// control: the flight-control algorithms of the paper's Algorithm 1 and the PX4/Betaflight
// practice around them: low-pass filters, rate PID, quaternion attitude P controller, quad-X
// mixer with airmode desaturation, and the outer velocity/position/altitude loops.
// Pure algorithms: time steps are passed in (integer microseconds), never reads a clock, a bus or
// a parameter table, never allocates. Not reentrant per instance; ISR-safe.
//
// Templates over the scalar T (float or math::Fixed): LowPass, RateController,
// AttitudeController, Mixer. Outer loops (Velocity/Position/AltitudeController) are float.
// Float vs Fixed (Q16.16) agreement, asserted in tests/unit/control/float_fixed_test.cpp on one
// recorded synthetic 10 s flight (1 kHz, rates to 1 rad/s, noise, gyro bias): stage by stage,
// attitude estimate within 0.02 deg, attitude-controller rates within 5e-3 rad/s, rate-controller
// torques within 5e-4, mixer outputs within 5e-4; whole chain fed only by the sensors, mixer
// outputs within 5e-3 (normalised units). Measured: 0.0026 deg, 1.1e-3, 1.0e-4, 5.8e-5, 4.8e-4.
//
// Units: rates rad/s (body FRD), angles rad, torques and thrust normalised (the mixer maps them
// to motor outputs in [0, 1]; "1" of roll torque moves a motor by a full output range).
// Plant scale for gains: thrust is normalised 0..1 per motor; a 1 kg quad with 4.2 N per rotor
// hovers near 0.6 (4 * 4.2 N * 0.6 = 10 N ~ m g).
#pragma once

#include <cmath>
#include <cstdint>

#include "firmware/base/base.hpp"
#include "firmware/math/math.hpp"

namespace canopy::control {

using math::Fixed;
using math::Quat;
using math::Vec3;

inline constexpr double kGravity_m_s2 = 9.80665;
// Time steps outside [kMinDtUs, kMaxDtUs] are rejected by every controller (state unchanged).
inline constexpr uint32_t kMinDtUs = 20;
inline constexpr uint32_t kMaxDtUs = 100000;

enum class ConfigError : uint8_t {
  kNone = 0,
  kNonFinite,          // a NaN or Inf parameter
  kNegativeGain,       // a gain or limit below zero
  kCutoffAboveNyquist, // filter cutoff >= sample_rate / 2
  kBadSampleRate,      // sample rate <= 0
  kBadRange,           // min > max (thrust or output limits)
};

inline const char* to_string(ConfigError e) {
  switch (e) {
    case ConfigError::kNone: return "ok";
    case ConfigError::kNonFinite: return "parameter is not finite";
    case ConfigError::kNegativeGain: return "gain or limit is negative";
    case ConfigError::kCutoffAboveNyquist: return "filter cutoff is at or above Nyquist";
    case ConfigError::kBadSampleRate: return "sample rate must be positive";
    case ConfigError::kBadRange: return "minimum is above maximum";
  }
  return "unknown";
}

// ---------------------------------------------------------------------------------------------
// LowPass<T>: first-order (PT1, Betaflight's gain k = w dt / (w dt + 1)) or second-order
// Butterworth biquad (RBJ cookbook, direct form I; Fixed accumulates the five products in int64,
// rounds once and carries the remainder into the next sample, so there is no dead band even at
// 8 kHz with a 40 Hz cutoff; DC gain is exactly 1). cutoff_hz == 0 disables the filter.
// configure() validates; update() is one sample. A non-finite input is ignored (the previous
// output is returned and rejected() counts it).
// ---------------------------------------------------------------------------------------------
enum class FilterType : uint8_t { kFirstOrder, kBiquad };

struct LowPassConfig {
  FilterType type = FilterType::kBiquad;
  float cutoff_hz = 0.0f;       // 0: pass-through
  float sample_rate_hz = 1000.0f;
};

template <class T>
class LowPass {
 public:
  Status<ConfigError> configure(const LowPassConfig& c) {
    if (!std::isfinite(c.cutoff_hz) || !std::isfinite(c.sample_rate_hz)) {
      return unexpected(ConfigError::kNonFinite);
    }
    if (c.sample_rate_hz <= 0.0f) return unexpected(ConfigError::kBadSampleRate);
    if (c.cutoff_hz < 0.0f) return unexpected(ConfigError::kNegativeGain);
    if (c.cutoff_hz >= 0.5f * c.sample_rate_hz) return unexpected(ConfigError::kCutoffAboveNyquist);
    cfg_ = c;
    enabled_ = c.cutoff_hz > 0.0f;
    const double w = 2.0 * math::kPi * static_cast<double>(c.cutoff_hz) / c.sample_rate_hz;
    if (c.type == FilterType::kFirstOrder) {
      k_ = T(w / (w + 1.0));
    } else {
      constexpr double kButterworthQ = 0.70710678118654752;
      const double cw = std::cos(w), alpha = std::sin(w) / (2.0 * kButterworthQ);
      const double a0 = 1.0 + alpha;
      b_[0] = T((1.0 - cw) * 0.5 / a0);
      b_[2] = b_[0];
      a_[0] = T(-(-2.0 * cw) / a0);  // stored negated: y = b.x + a.y_prev
      a_[1] = T(-(1.0 - alpha) / a0);
      // b1 chosen so that the DC gain is exactly 1 with the coefficients as quantised (for
      // Fixed at a low cutoff/sample ratio, rounding b1 alone would cost a few % of DC gain).
      b_[1] = T(1) - a_[0] - a_[1] - b_[0] - b_[2];
    }
    return {};
  }
  const LowPassConfig& config() const { return cfg_; }

  // Set the state as if the input had been v forever (no start-up transient).
  void reset(T v = T(0)) {
    y_ = v;
    x1_ = x2_ = y1_ = y2_ = v;
    residual_ = 0;
  }

  T update(T x) {
    if (!math::is_finite(x)) {
      rejected_.bump();
      return y_;
    }
    if (!enabled_) {
      y_ = x;
      return y_;
    }
    if (cfg_.type == FilterType::kFirstOrder) {
      const T c[2] = {T(1), k_};
      const T s[2] = {y_, x - y_};
      y_ = math::dot_n_feedback(c, s, residual_);
    } else {
      const T c[5] = {b_[0], b_[1], b_[2], a_[0], a_[1]};
      const T s[5] = {x, x1_, x2_, y1_, y2_};
      y_ = math::dot_n_feedback(c, s, residual_);
      x2_ = x1_;
      x1_ = x;
      y2_ = y1_;
      y1_ = y_;
    }
    return y_;
  }
  T value() const { return y_; }
  const SaturatingCounter& rejected() const { return rejected_; }

 private:
  LowPassConfig cfg_{};
  bool enabled_ = false;
  T k_ = T(1);
  T b_[3] = {T(1), T(0), T(0)};
  T a_[2] = {T(0), T(0)};
  T y_ = T(0), x1_ = T(0), x2_ = T(0), y1_ = T(0), y2_ = T(0);
  int64_t residual_ = 0;  // Fixed rounding remainder carried between samples
  SaturatingCounter rejected_{};
};

// ---------------------------------------------------------------------------------------------
// RateController<T>: 3-axis PID on body rates (PX4 rate_control structure).
//   out = kp*e + I + kd*D + ff*sp,  e = sp - gyro_f,  D = -d(gyro_f)/dt low-passed
//   (derivative on measurement: a setpoint step never kicks the D term).
//   I += ki*e*dt (kept in a math::Integrator so Fixed keeps sub-LSB increments), clamped to
//   +-integrator_limit; while the mixer reports saturation the integrator may only shrink in
//   magnitude (unwind), and while landed it does not change at all.
//   Output clamped to +-output_limit per axis (normalised torque for the mixer).
// A non-finite setpoint or gyro sample is ignored: the previous output is returned and
// stats().rejected_non_finite counts it.
// Defaults: PX4 MC_ROLLRATE_P 0.15 I 0.2 D 0.003, MC_YAWRATE_P 0.2 I 0.1 D 0.
// ---------------------------------------------------------------------------------------------
struct RateControllerConfig {
  float kp[3] = {0.15f, 0.15f, 0.2f};        // torque per rad/s
  float ki[3] = {0.2f, 0.2f, 0.1f};          // torque per rad
  float kd[3] = {0.003f, 0.003f, 0.0f};      // torque per rad/s^2
  float ff[3] = {0.0f, 0.0f, 0.0f};          // torque per rad/s of setpoint
  float integrator_limit[3] = {0.3f, 0.3f, 0.3f};  // |I| <= this (torque)
  float output_limit[3] = {1.0f, 1.0f, 1.0f};      // |out| <= this (torque)
  float sample_rate_hz = 1000.0f;            // rate of update() calls, for the filters
  float gyro_lpf_hz = 80.0f;                 // biquad on the gyro (0: off)
  float dterm_lpf_hz = 40.0f;                // biquad on the derivative (0: off)
};

struct RateControllerStats {
  SaturatingCounter rejected_non_finite;
  SaturatingCounter rejected_dt;
};

template <class T>
class RateController {
 public:
  RateController() { (void)configure(RateControllerConfig{}); }

  Status<ConfigError> configure(const RateControllerConfig& c) {
    for (int i = 0; i < 3; ++i) {
      const float v[6] = {c.kp[i], c.ki[i], c.kd[i], c.ff[i], c.integrator_limit[i],
                          c.output_limit[i]};
      for (float f : v) {
        if (!std::isfinite(f)) return unexpected(ConfigError::kNonFinite);
        if (f < 0.0f) return unexpected(ConfigError::kNegativeGain);
      }
    }
    LowPass<T> g, d;
    const LowPassConfig gc{FilterType::kBiquad, c.gyro_lpf_hz, c.sample_rate_hz};
    const LowPassConfig dc{FilterType::kBiquad, c.dterm_lpf_hz, c.sample_rate_hz};
    if (auto s = g.configure(gc); !s) return s;
    if (auto s = d.configure(dc); !s) return s;
    cfg_ = c;
    for (int i = 0; i < 3; ++i) {
      kp_[i] = T(c.kp[i]);
      ki_[i] = T(c.ki[i]);
      kd_[i] = T(c.kd[i]);
      ff_[i] = T(c.ff[i]);
      ilim_[i] = T(c.integrator_limit[i]);
      olim_[i] = T(c.output_limit[i]);
      (void)gyro_lpf_[i].configure(gc);
      (void)dterm_lpf_[i].configure(dc);
    }
    reset();
    return {};
  }
  const RateControllerConfig& config() const { return cfg_; }

  // The sample rate the gyro really arrives at (samples lost upstream), so the filters keep
  // their cutoffs in Hz; integrators and filter state are kept. Refused as configure() would
  // (a cutoff at or above the new Nyquist): the filters stay as they were.
  Status<ConfigError> set_sample_rate(float hz) {
    const LowPassConfig gc{FilterType::kBiquad, cfg_.gyro_lpf_hz, hz};
    const LowPassConfig dc{FilterType::kBiquad, cfg_.dterm_lpf_hz, hz};
    LowPass<T> g, d;
    if (auto s = g.configure(gc); !s) return s;
    if (auto s = d.configure(dc); !s) return s;
    cfg_.sample_rate_hz = hz;
    for (int i = 0; i < 3; ++i) {
      (void)gyro_lpf_[i].configure(gc);
      (void)dterm_lpf_[i].configure(dc);
    }
    return {};
  }

  // Clears integrators, filters and the derivative history (call on arming).
  void reset() {
    for (int i = 0; i < 3; ++i) {
      integ_[i].reset();
      gyro_lpf_[i].reset();
      dterm_lpf_[i].reset();
    }
    prev_ = Vec3<T>::Zero();
    out_ = Vec3<T>::Zero();
    have_prev_ = false;
  }

  // Mixer feedback from the previous tick (Mixer::saturated()).
  void set_saturated(bool s) { saturated_ = s; }
  // Landed / on ground: integrators frozen.
  void set_landed(bool l) { landed_ = l; }

  // One tick: rate setpoint and gyro in rad/s (body FRD). Returns normalised torques.
  const Vec3<T>& update(const Vec3<T>& rate_sp, const Vec3<T>& gyro, uint32_t dt_us) {
    if (!math::is_finite(rate_sp) || !math::is_finite(gyro)) {
      stats_.rejected_non_finite.bump();
      return out_;
    }
    if (dt_us < kMinDtUs || dt_us > kMaxDtUs) {
      stats_.rejected_dt.bump();
      return out_;
    }
    Vec3<T> g;
    for (int i = 0; i < 3; ++i) g[i] = gyro_lpf_[i].update(gyro[i]);
    if (!have_prev_) {
      // First sample: seed the derivative and filters so nothing kicks.
      for (int i = 0; i < 3; ++i) gyro_lpf_[i].reset(gyro[i]);
      g = gyro;
      prev_ = g;
      have_prev_ = true;
    }
    for (int i = 0; i < 3; ++i) {
      const T e = rate_sp[i] - g[i];
      const T d = dterm_lpf_[i].update(-math::div_dt(g[i] - prev_[i], dt_us));
      // Safety-critical anti-windup: integrate only on the ground-free, unsaturated path; when
      // saturated only a step that reduces |I| is taken.
      if (!landed_ && ki_[i] > T(0)) {
        const T before = integ_[i].value();
        math::Integrator<T> trial = integ_[i];
        trial.add(ki_[i] * e, dt_us);
        trial.clamp(-ilim_[i], ilim_[i]);
        if (!saturated_ || math::abs(trial.value()) <= math::abs(before)) integ_[i] = trial;
      }
      const T u = kp_[i] * e + integ_[i].value() + kd_[i] * d + ff_[i] * rate_sp[i];
      out_[i] = math::constrain(u, -olim_[i], olim_[i]);
    }
    prev_ = g;
    return out_;
  }

  const Vec3<T>& output() const { return out_; }
  Vec3<T> integrator() const {
    return Vec3<T>(integ_[0].value(), integ_[1].value(), integ_[2].value());
  }
  const RateControllerStats& stats() const { return stats_; }

 private:
  RateControllerConfig cfg_{};
  T kp_[3]{}, ki_[3]{}, kd_[3]{}, ff_[3]{}, ilim_[3]{}, olim_[3]{};
  math::Integrator<T> integ_[3]{};
  LowPass<T> gyro_lpf_[3]{};
  LowPass<T> dterm_lpf_[3]{};
  Vec3<T> prev_ = Vec3<T>::Zero();
  Vec3<T> out_ = Vec3<T>::Zero();
  bool have_prev_ = false;
  bool saturated_ = false;
  bool landed_ = false;
  RateControllerStats stats_{};
};

// ---------------------------------------------------------------------------------------------
// AttitudeController<T>: quaternion attitude error -> body rate setpoints (PX4's
// AttitudeControl): the tilt part of the error is corrected first (reduced attitude: shortest
// rotation of the body z axis onto the desired one), the yaw part is then added with weight
// yaw_weight = clamp(kp_yaw / kp_roll, 0, 1) (interpolated with a normalised lerp instead of
// slerp: no trigonometry, exact at 0 and 1, within 0.5 deg of slerp at 90 deg). Rates are then
// kp * 2 * vec(q^-1 * q_sp) per axis, plus an optional world-yaw-rate feed-forward, limited per
// axis (the yaw axis uses kp_roll after the yaw weighting, as PX4 does, so a small yaw error
// sees kp_yaw). Defaults: PX4 MC_ROLL_P/MC_PITCH_P 6.5, MC_YAW_P 2.8, rate limits 220/220/200 deg/s.
// ---------------------------------------------------------------------------------------------
struct AttitudeControllerConfig {
  float kp[3] = {6.5f, 6.5f, 2.8f};                 // rad/s per rad
  float rate_limit[3] = {3.8397f, 3.8397f, 3.4907f};  // rad/s (220, 220, 200 deg/s)
};

template <class T>
class AttitudeController {
 public:
  AttitudeController() { (void)configure(AttitudeControllerConfig{}); }

  Status<ConfigError> configure(const AttitudeControllerConfig& c) {
    for (int i = 0; i < 3; ++i) {
      if (!std::isfinite(c.kp[i]) || !std::isfinite(c.rate_limit[i])) {
        return unexpected(ConfigError::kNonFinite);
      }
      if (c.kp[i] < 0.0f || c.rate_limit[i] < 0.0f) return unexpected(ConfigError::kNegativeGain);
      kp_[i] = T(c.kp[i]);
      lim_[i] = T(c.rate_limit[i]);
    }
    // PX4: the yaw part of the setpoint is scaled by yaw_w = kp_yaw / kp_roll and the yaw axis
    // then uses the roll gain, so small yaw errors still see kp_yaw overall.
    if (c.kp[0] > 0.0f) {
      yaw_w_ = T(math::constrain(c.kp[2] / c.kp[0], 0.0f, 1.0f));
      kp_[2] = kp_[0];
    } else {
      yaw_w_ = T(1);
    }
    cfg_ = c;
    return {};
  }
  const AttitudeControllerConfig& config() const { return cfg_; }

  // q: estimated attitude, q_sp: desired attitude (both body -> world, unit).
  // yaw_rate_ff: desired world yaw rate (rad/s) added as feed-forward.
  // Non-finite input returns zero rates and counts.
  Vec3<T> update(const Quat<T>& q, const Quat<T>& q_sp, T yaw_rate_ff = T(0)) {
    if (!math::is_finite(q) || !math::is_finite(q_sp) || !math::is_finite(yaw_rate_ff)) {
      rejected_.bump();
      return Vec3<T>::Zero();
    }
    const Vec3<T> ez = body_z(q), ez_sp = body_z(q_sp);
    // Shortest rotation (world frame) taking ez onto ez_sp.
    Quat<T> qd_red;
    const T d = ez.dot(ez_sp);
    const Vec3<T> cr = ez.cross(ez_sp);
    constexpr double kOppositeLimit = -0.999;  // tilt error ~177 deg: axis undefined
    if (d < T(kOppositeLimit)) {
      qd_red = q_sp;  // fall back to the full attitude
    } else {
      Quat<T> r(T(1) + d, cr.x(), cr.y(), cr.z());
      r = normalized(r);
      qd_red = r * q;
    }
    // Remaining rotation is about the desired body z: blend it by yaw weight.
    Quat<T> q_mix = qd_red.conjugate() * q_sp;
    if (q_mix.w() < T(0)) q_mix.coeffs() = -q_mix.coeffs();
    const T one_minus = T(1) - yaw_w_;
    Quat<T> q_yaw(one_minus + yaw_w_ * q_mix.w(), T(0), T(0), yaw_w_ * q_mix.z());
    q_yaw = normalized(q_yaw);
    const Quat<T> qd = qd_red * q_yaw;
    Quat<T> qe = q.conjugate() * qd;
    if (qe.w() < T(0)) qe.coeffs() = -qe.coeffs();
    Vec3<T> rate;
    for (int i = 0; i < 3; ++i) rate[i] = T(2) * qe.vec()[i] * kp_[i];
    // World yaw-rate feed-forward expressed in body: R^T (0, 0, r).
    if (yaw_rate_ff != T(0)) rate += body_z_of_world(q) * yaw_rate_ff;
    for (int i = 0; i < 3; ++i) rate[i] = math::constrain(rate[i], -lim_[i], lim_[i]);
    return rate;
  }
  const SaturatingCounter& rejected() const { return rejected_; }

 private:
  // Body z axis in world (third column of R).
  static Vec3<T> body_z(const Quat<T>& q) {
    const T w = q.w(), x = q.x(), y = q.y(), z = q.z();
    return Vec3<T>(T(2) * (x * z + w * y), T(2) * (y * z - w * x), w * w - x * x - y * y + z * z);
  }
  // World z axis in body (third row of R).
  static Vec3<T> body_z_of_world(const Quat<T>& q) {
    const T w = q.w(), x = q.x(), y = q.y(), z = q.z();
    return Vec3<T>(T(2) * (x * z - w * y), T(2) * (y * z + w * x), w * w - x * x - y * y + z * z);
  }
  static Quat<T> normalized(const Quat<T>& q) {
    const T n = math::sqrt(q.coeffs().squaredNorm());
    if (n == T(0)) return Quat<T>::Identity();
    const T inv = T(1) / n;
    return Quat<T>(q.w() * inv, q.x() * inv, q.y() * inv, q.z() * inv);
  }

  AttitudeControllerConfig cfg_{};
  T kp_[3]{}, lim_[3]{};
  T yaw_w_ = T(0);
  SaturatingCounter rejected_{};
};

// ---------------------------------------------------------------------------------------------
// Mixer<T>: quad-X with the paper's Algorithm 1 signs (DESIGN section 4), exactly:
//   PWM1 = thrust - yaw + roll + pitch      PWM3 = thrust - yaw - roll - pitch
//   PWM2 = thrust + yaw - roll + pitch      PWM4 = thrust + yaw + roll - pitch
// Geometry these signs imply in body FRD (roll + = right wing down, pitch + = nose up, yaw + =
// clockwise seen from above; a rotor's thrust F at (x, y) gives roll torque -y F and pitch
// torque x F; a rotor spinning counter-clockwise seen from above pushes the body clockwise):
//   motor 1: front-left  (x > 0, y < 0), spins clockwise (seen from above)
//   motor 2: front-right (x > 0, y > 0), spins counter-clockwise
//   motor 3: rear-right  (x < 0, y > 0), spins clockwise
//   motor 4: rear-left   (x < 0, y < 0), spins counter-clockwise
// (This is not PX4's quad-X numbering; a simulator or board must wire the motors this way.)
//
// Desaturation (airmode style), in this order:
//   1. roll+pitch spread > 1: roll/pitch scaled down to fit;
//   2. yaw reduced (only as much as needed, to zero if need be) so the spread fits in [0, 1];
//   3. yaw reduced again (to zero if need be) where it alone would push an output above 1 at
//      the demanded collective: thrust comes before yaw (PX4 does the same), so a heavy
//      airframe hovering near full collective turns slower instead of sinking;
//   4. collective shifted so every output is in [0, 1] (airmode: up and down; without airmode
//      only down, then outputs are clipped at 0).
// saturated() is true when any of these changed the demand; the rate controller uses it to
// stop its integrators. Non-finite input: outputs keep their previous values (counted).
// ---------------------------------------------------------------------------------------------
struct MixerConfig {
  bool airmode = true;
};

inline constexpr int kMotorCount = 4;
// Sign table of Algorithm 1, rows = motors 1..4, columns = roll, pitch, yaw.
inline constexpr int kMixerSigns[kMotorCount][3] = {
    {+1, +1, -1},
    {-1, +1, +1},
    {-1, -1, -1},
    {+1, -1, +1},
};

template <class T>
class Mixer {
 public:
  void configure(const MixerConfig& c) { cfg_ = c; }
  const MixerConfig& config() const { return cfg_; }

  // thrust: collective 0..1; torque: normalised roll, pitch, yaw.
  const T* mix(T thrust, const Vec3<T>& torque) {
    if (!math::is_finite(thrust) || !math::is_finite(torque)) {
      rejected_.bump();
      return out_;
    }
    bool sat = false;
    const T zero(0), one(1);
    T roll = torque.x(), pitch = torque.y(), yaw = torque.z();
    T rp[kMotorCount], yw[kMotorCount];
    for (int i = 0; i < kMotorCount; ++i) {
      rp[i] = signed_term(roll, kMixerSigns[i][0]) + signed_term(pitch, kMixerSigns[i][1]);
      yw[i] = signed_term(yaw, kMixerSigns[i][2]);
    }
    // 1. roll/pitch alone do not fit: scale them, no yaw.
    T rp_min = rp[0], rp_max = rp[0];
    for (int i = 1; i < kMotorCount; ++i) {
      rp_min = rp[i] < rp_min ? rp[i] : rp_min;
      rp_max = rp[i] > rp_max ? rp[i] : rp_max;
    }
    T yaw_scale = one;
    if (rp_max - rp_min > one) {
      const T s = one / (rp_max - rp_min);
      for (auto& v : rp) v = v * s;
      sat = true;
    }
    {
      // 2. largest yaw scale k in [0, 1] with (rp_i - rp_j) + k (y_i - y_j) <= 1 for all i, j
      //    (after step 1 yaw still goes through where it does not widen the spread, so the
      //    result is continuous across the step-1 boundary).
      //    The yaw terms are +-yaw: only a motor i with a positive term against a motor j of
      //    the other yaw sign has dy > 0 (the pairs skipped have dy <= 0 and were no-ops).
      for (int i = 0; i < kMotorCount; ++i) {
        if (!(yw[i] > zero)) continue;
        for (int j = 0; j < kMotorCount; ++j) {
          if (kMixerSigns[j][2] == kMixerSigns[i][2]) continue;   // dy == 0
          const T dy = yw[i] - yw[j];
          if (dy <= zero) continue;
          T room = one - (rp[i] - rp[j]);
          room = room < zero ? zero : room;  // rounding after step 1
          if (room < dy * yaw_scale) {
            yaw_scale = room / dy;
            sat = true;
          }
        }
      }
      yaw_scale = math::constrain(yaw_scale, zero, one);
    }
    T t = math::constrain(thrust, zero, one);
    if (t != thrust) sat = true;
    // 3. yaw gives way to the collective at the top.
    for (int i = 0; i < kMotorCount; ++i) {
      if (yw[i] <= zero) continue;
      T room = one - t - rp[i];
      room = room < zero ? zero : room;
      if (room < yw[i] * yaw_scale) {
        yaw_scale = room / yw[i];
        sat = true;
      }
    }
    T m[kMotorCount];
    T mn = zero, mx = zero;
    for (int i = 0; i < kMotorCount; ++i) {
      m[i] = rp[i] + yw[i] * yaw_scale;
      if (i == 0 || m[i] < mn) mn = m[i];
      if (i == 0 || m[i] > mx) mx = m[i];
    }
    // 4. collective shift.
    const T t_hi = one - mx;  // highest collective that keeps every output <= 1
    const T t_lo = -mn;       // lowest collective that keeps every output >= 0
    T t_new = t;
    if (cfg_.airmode) {
      t_new = math::constrain(t, t_lo, t_hi);  // t_lo <= t_hi since the spread fits
    } else if (t > t_hi) {
      t_new = t_hi;
    }
    if (t_new != t) sat = true;
    for (int i = 0; i < kMotorCount; ++i) {
      const T o = t_new + m[i];
      const T c = math::constrain(o, zero, one);
      if (c != o) sat = true;
      out_[i] = c;
    }
    saturated_ = sat;
    yaw_scale_ = yaw_scale;
    return out_;
  }

  const T* outputs() const { return out_; }
  bool saturated() const { return saturated_; }
  T yaw_scale() const { return yaw_scale_; }  // 1: full yaw delivered, 0: yaw dropped
  const SaturatingCounter& rejected() const { return rejected_; }

 private:
  static T signed_term(T v, int s) { return s > 0 ? v : -v; }
  MixerConfig cfg_{};
  T out_[kMotorCount] = {T(0), T(0), T(0), T(0)};
  T yaw_scale_ = T(1);
  bool saturated_ = false;
  SaturatingCounter rejected_{};
};

// ---------------------------------------------------------------------------------------------
// Outer loops (float). The output of the velocity and position controllers is an attitude
// setpoint + collective thrust for AttitudeController and Mixer.
// Thrust model: the collective command is assumed proportional to thrust, calibrated by
// hover_thrust (command that balances gravity, ~0.6 for the default 1 kg / 4 x 4.2 N quad).
// ---------------------------------------------------------------------------------------------
struct AttitudeSetpoint {
  Quat<float> q = Quat<float>::Identity();  // body -> world
  float thrust = 0.0f;                      // collective, 0..1
  bool thrust_saturated = false;
};

// Attitude quaternion whose body z axis is along body_z_world (unit, world NED) and whose
// heading is yaw (rad): PX4's bodyzToAttitude.
inline Quat<float> attitude_from_body_z(const Vec3<float>& body_z_world, float yaw) {
  Vec3<float> z = body_z_world.normalized();
  const Vec3<float> y_c(-std::sin(yaw), std::cos(yaw), 0.0f);
  Vec3<float> x = y_c.cross(z);
  if (x.squaredNorm() < 1e-8f) x = Vec3<float>(1.0f, 0.0f, 0.0f);  // z horizontal (degenerate)
  x.normalize();
  const Vec3<float> y = z.cross(x);
  Eigen::Matrix3f r;
  r.col(0) = x;
  r.col(1) = y;
  r.col(2) = z;
  return Quat<float>(r).normalized();
}

// The vertical integrator may reach whatever collective up to thrust_max the airframe needs,
// however far the hover estimate is off: its limit is at least g (thrust_max / hover - 1).
inline float vertical_integrator_limit(float limit, float thrust_max, float hover, float g) {
  return std::max(limit, g * (thrust_max / hover - 1.0f));
}
// The upward integrator (m/s^2) that keeps (g + I) * hover, the collective it feeds, unchanged
// when the hover estimate moves from h0 to h1.
inline float rescale_integrator(float integ_up, float h0, float h1, float g) {
  return (g + integ_up) * h0 / h1 - g;
}

struct VelocityControllerConfig {
  float kp_xy = 1.8f;        // m/s^2 per m/s   (PX4 MPC_XY_VEL_P_ACC)
  float ki_xy = 0.4f;        // m/s^2 per m     (MPC_XY_VEL_I_ACC)
  float kd_xy = 0.2f;        // m/s^2 per m/s^2 (MPC_XY_VEL_D_ACC), on measurement
  float kp_z = 4.0f;         // MPC_Z_VEL_P_ACC
  float ki_z = 2.0f;         // MPC_Z_VEL_I_ACC
  float kd_z = 0.0f;
  float hover_thrust = 0.6f;     // collective that hovers (MPC_THR_HOVER)
  float thrust_min = 0.12f;      // collective limits (MPC_THR_MIN / MAX)
  float thrust_max = 0.9f;
  float tilt_max_rad = 0.7854f;  // 45 deg (MPC_TILTMAX_AIR)
  float integrator_limit_m_s2 = 3.0f;  // |I| per axis
  float thrust_xy_margin = 0.3f;       // collective kept for horizontal control (MPC_THR_XY_MARG)
};

class VelocityController {
 public:
  VelocityController() { (void)configure(VelocityControllerConfig{}); }
  Status<ConfigError> configure(const VelocityControllerConfig& c) {
    const float v[] = {c.kp_xy, c.ki_xy, c.kd_xy, c.kp_z, c.ki_z, c.kd_z, c.hover_thrust,
                       c.thrust_min, c.thrust_max, c.tilt_max_rad, c.integrator_limit_m_s2,
                       c.thrust_xy_margin};
    for (float f : v) {
      if (!std::isfinite(f)) return unexpected(ConfigError::kNonFinite);
      if (f < 0.0f) return unexpected(ConfigError::kNegativeGain);
    }
    if (c.thrust_min > c.thrust_max || c.hover_thrust <= 0.0f || c.hover_thrust > 1.0f ||
        c.thrust_xy_margin >= c.thrust_max) {
      return unexpected(ConfigError::kBadRange);
    }
    cfg_ = c;
    return {};
  }
  const VelocityControllerConfig& config() const { return cfg_; }
  // A new hover-thrust estimate (0 < h <= 1; anything else is refused and returns false). The
  // vertical integrator is rescaled so the collective of this instant does not jump.
  bool set_hover_thrust(float h) {
    if (!std::isfinite(h) || h <= 0.0f || h > 1.0f) return false;
    const float g = static_cast<float>(kGravity_m_s2);
    integ_.z() = -rescale_integrator(-integ_.z(), cfg_.hover_thrust, h, g);
    cfg_.hover_thrust = h;
    return true;
  }
  void reset() {
    integ_ = Vec3<float>::Zero();
    prev_vel_ = Vec3<float>::Zero();
    have_prev_ = false;
  }
  void set_landed(bool l) { landed_ = l; }
  // Landed and asked to climb: the vertical integrator ramps the collective up until lift-off.
  void set_takeoff_ramp(bool r) { takeoff_ramp_ = r; }

  // vel_sp, vel: NED m/s; accel_ff: NED m/s^2; yaw_sp: rad. Returns attitude + thrust.
  AttitudeSetpoint update(const Vec3<float>& vel_sp, const Vec3<float>& vel, float yaw_sp,
                          uint32_t dt_us, const Vec3<float>& accel_ff = Vec3<float>::Zero()) {
    if (!math::is_finite(vel_sp) || !math::is_finite(vel) || !std::isfinite(yaw_sp) ||
        !math::is_finite(accel_ff) || dt_us < kMinDtUs || dt_us > kMaxDtUs) {
      rejected_.bump();
      return last_;
    }
    const float dt = static_cast<float>(dt_us) * 1e-6f;
    if (!have_prev_) {
      prev_vel_ = vel;
      have_prev_ = true;
    }
    const Vec3<float> e = vel_sp - vel;
    const Vec3<float> dv = (vel - prev_vel_) / dt;
    prev_vel_ = vel;
    const Vec3<float> kp(cfg_.kp_xy, cfg_.kp_xy, cfg_.kp_z), ki(cfg_.ki_xy, cfg_.ki_xy, cfg_.ki_z),
        kd(cfg_.kd_xy, cfg_.kd_xy, cfg_.kd_z);
    Vec3<float> a_sp = kp.cwiseProduct(e) + integ_ - kd.cwiseProduct(dv) + accel_ff;
    const float g = static_cast<float>(kGravity_m_s2);
    // Desired specific force f = a - g (NED); thrust acts along -body z.
    Vec3<float> f = a_sp - Vec3<float>(0.0f, 0.0f, g);
    // Vertical first: the collective limits bound -f.z.
    const float fz_min = cfg_.thrust_min / cfg_.hover_thrust * g;  // smallest upward force
    const float fz_max = cfg_.thrust_max / cfg_.hover_thrust * g;
    bool sat = false;
    float up = -f.z();
    // Vertical first, but a horizontal margin is kept (PX4): the vertical part may use only
    // what leaves min(horizontal demand, thrust_xy_margin) for the horizontal one, so a climb
    // at full collective in wind still holds position.
    const float margin = std::min(std::hypot(f.x(), f.y()), cfg_.thrust_xy_margin / cfg_.hover_thrust * g);
    const float up_max = std::sqrt(std::max(0.0f, fz_max * fz_max - margin * margin));
    if (up < fz_min) { up = fz_min; sat = true; }
    if (up > up_max) { up = std::max(up_max, fz_min); sat = true; }
    // Tilt limit, then what is left of the thrust budget for the horizontal part.
    Vec3<float> h(f.x(), f.y(), 0.0f);
    float h_max = up * std::tan(cfg_.tilt_max_rad);
    const float budget = std::sqrt(std::max(0.0f, fz_max * fz_max - up * up));
    h_max = std::min(h_max, budget);
    const float hn = h.norm();
    if (hn > h_max && hn > 0.0f) {
      h *= h_max / hn;
      sat = true;
    }
    f = Vec3<float>(h.x(), h.y(), -up);
    // Anti-windup: integrate only when not saturated and not landed (takeoff ramp: landed, the
    // vertical integrator may grow, up only).
    if (!sat && landed_ && takeoff_ramp_ && ki.z() * e.z() < 0.0f) {
      integ_.z() += ki.z() * e.z() * dt;
      const float lz = vertical_integrator_limit(cfg_.integrator_limit_m_s2, cfg_.thrust_max,
                                                 cfg_.hover_thrust, g);
      integ_.z() = std::max(integ_.z(), -lz);
    }
    if (!sat && !landed_) {
      integ_ += ki.cwiseProduct(e) * dt;
      const float l = cfg_.integrator_limit_m_s2;
      for (int i = 0; i < 2; ++i) integ_[i] = math::constrain(integ_[i], -l, l);
      const float lz = vertical_integrator_limit(l, cfg_.thrust_max, cfg_.hover_thrust, g);
      integ_.z() = math::constrain(integ_.z(), -lz, lz);
    }
    AttitudeSetpoint out;
    out.q = attitude_from_body_z(-f, yaw_sp);
    out.thrust = math::constrain(f.norm() / g * cfg_.hover_thrust, cfg_.thrust_min, cfg_.thrust_max);
    out.thrust_saturated = sat;
    last_ = out;
    return out;
  }
  const Vec3<float>& integrator() const { return integ_; }
  const SaturatingCounter& rejected() const { return rejected_; }

 private:
  VelocityControllerConfig cfg_{};
  Vec3<float> integ_ = Vec3<float>::Zero();
  Vec3<float> prev_vel_ = Vec3<float>::Zero();
  bool have_prev_ = false;
  bool landed_ = false;
  bool takeoff_ramp_ = false;
  AttitudeSetpoint last_{};
  SaturatingCounter rejected_{};
};

struct PositionControllerConfig {
  float kp_xy = 0.95f;         // m/s per m (PX4 MPC_XY_P)
  float kp_z = 1.0f;           // MPC_Z_P
  float speed_max_xy = 2.0f;   // m/s (horizontal norm)
  float speed_max_up = 1.0f;   // m/s
  float speed_max_down = 0.7f; // m/s
};

// Position -> velocity setpoint (P + feed-forward, speed limits) -> VelocityController.
class PositionController {
 public:
  PositionController() { (void)configure(PositionControllerConfig{}); }
  Status<ConfigError> configure(const PositionControllerConfig& c) {
    const float v[] = {c.kp_xy, c.kp_z, c.speed_max_xy, c.speed_max_up, c.speed_max_down};
    for (float f : v) {
      if (!std::isfinite(f)) return unexpected(ConfigError::kNonFinite);
      if (f < 0.0f) return unexpected(ConfigError::kNegativeGain);
    }
    cfg_ = c;
    return {};
  }
  Status<ConfigError> configure_velocity(const VelocityControllerConfig& c) {
    return vel_.configure(c);
  }
  const PositionControllerConfig& config() const { return cfg_; }
  void reset() { vel_.reset(); }
  void set_landed(bool l) { vel_.set_landed(l); }

  // Velocity setpoint for a position error (NED), limited.
  Vec3<float> velocity_setpoint(const Vec3<float>& pos_sp, const Vec3<float>& pos,
                                const Vec3<float>& vel_ff = Vec3<float>::Zero()) const {
    Vec3<float> v = Vec3<float>(cfg_.kp_xy, cfg_.kp_xy, cfg_.kp_z).cwiseProduct(pos_sp - pos) +
                    vel_ff;
    const float hn = v.head<2>().norm();
    if (hn > cfg_.speed_max_xy && hn > 0.0f) v.head<2>() *= cfg_.speed_max_xy / hn;
    v.z() = math::constrain(v.z(), -cfg_.speed_max_up, cfg_.speed_max_down);
    return v;
  }

  AttitudeSetpoint update(const Vec3<float>& pos_sp, const Vec3<float>& pos,
                          const Vec3<float>& vel, float yaw_sp, uint32_t dt_us,
                          const Vec3<float>& vel_ff = Vec3<float>::Zero()) {
    if (!math::is_finite(pos_sp) || !math::is_finite(pos) || !math::is_finite(vel_ff)) {
      rejected_.bump();
      return vel_.update(Vec3<float>::Zero(), vel, yaw_sp, dt_us);
    }
    return vel_.update(velocity_setpoint(pos_sp, pos, vel_ff), vel, yaw_sp, dt_us);
  }
  bool set_hover_thrust(float h) { return vel_.set_hover_thrust(h); }
  void set_takeoff_ramp(bool r) { vel_.set_takeoff_ramp(r); }
  const VelocityController& velocity_controller() const { return vel_; }
  const SaturatingCounter& rejected() const { return rejected_; }

 private:
  PositionControllerConfig cfg_{};
  VelocityController vel_{};
  SaturatingCounter rejected_{};
};

// Altitude hold: height setpoint (m above ground, up positive) or climb-rate demand ->
// collective thrust, tilt compensated (divided by cos(tilt), capped). Leaves the attitude to
// the pilot (angle mode + altitude hold).
struct AltitudeControllerConfig {
  float kp_pos = 1.0f;          // m/s per m
  float kp_vel = 4.0f;          // m/s^2 per m/s
  float ki_vel = 2.0f;          // m/s^2 per m
  float climb_rate_max = 1.0f;  // m/s
  float descent_rate_max = 0.7f;
  float hover_thrust = 0.6f;
  float thrust_min = 0.12f;
  float thrust_max = 0.9f;
  float integrator_limit_m_s2 = 3.0f;
  float min_cos_tilt = 0.5f;    // tilt compensation capped at 60 deg
};

class AltitudeController {
 public:
  AltitudeController() { (void)configure(AltitudeControllerConfig{}); }
  Status<ConfigError> configure(const AltitudeControllerConfig& c) {
    const float v[] = {c.kp_pos, c.kp_vel, c.ki_vel, c.climb_rate_max, c.descent_rate_max,
                       c.hover_thrust, c.thrust_min, c.thrust_max, c.integrator_limit_m_s2,
                       c.min_cos_tilt};
    for (float f : v) {
      if (!std::isfinite(f)) return unexpected(ConfigError::kNonFinite);
      if (f < 0.0f) return unexpected(ConfigError::kNegativeGain);
    }
    if (c.thrust_min > c.thrust_max || c.hover_thrust <= 0.0f || c.min_cos_tilt <= 0.0f) {
      return unexpected(ConfigError::kBadRange);
    }
    cfg_ = c;
    return {};
  }
  const AltitudeControllerConfig& config() const { return cfg_; }
  // As VelocityController::set_hover_thrust.
  bool set_hover_thrust(float h) {
    if (!std::isfinite(h) || h <= 0.0f || h > 1.0f) return false;
    integ_ = rescale_integrator(integ_, cfg_.hover_thrust, h, static_cast<float>(kGravity_m_s2));
    cfg_.hover_thrust = h;
    return true;
  }
  void reset() { integ_ = 0.0f; }
  void set_landed(bool l) { landed_ = l; }
  // As VelocityController::set_takeoff_ramp.
  void set_takeoff_ramp(bool r) { takeoff_ramp_ = r; }

  // height_sp, height: m above ground (up positive); climb_rate: m/s up positive (estimate);
  // climb_ff: pilot climb-rate demand added to the position loop's (m/s);
  // cos_tilt: body z vs world down (R(2,2)). Returns the collective 0..1.
  float update(float height_sp, float height, float climb_rate, float cos_tilt, uint32_t dt_us,
               float climb_ff = 0.0f) {
    if (!std::isfinite(height_sp) || !std::isfinite(height) || !std::isfinite(climb_rate) ||
        !std::isfinite(cos_tilt) || !std::isfinite(climb_ff) || dt_us < kMinDtUs ||
        dt_us > kMaxDtUs) {
      rejected_.bump();
      return last_;
    }
    const float dt = static_cast<float>(dt_us) * 1e-6f;
    const float vz_sp = math::constrain(cfg_.kp_pos * (height_sp - height) + climb_ff,
                                        -cfg_.descent_rate_max, cfg_.climb_rate_max);
    const float e = vz_sp - climb_rate;
    const float a_up = cfg_.kp_vel * e + integ_;
    const float g = static_cast<float>(kGravity_m_s2);
    const float c = std::max(cos_tilt, cfg_.min_cos_tilt);
    const float raw = (g + a_up) / g * cfg_.hover_thrust / c;
    const float t = math::constrain(raw, cfg_.thrust_min, cfg_.thrust_max);
    saturated_ = t != raw;
    const bool ramp = landed_ && takeoff_ramp_ && e > 0.0f;
    if ((!landed_ || ramp) && (!saturated_ || (raw > t) != (e > 0.0f))) {
      const float l = vertical_integrator_limit(cfg_.integrator_limit_m_s2, cfg_.thrust_max,
                                                cfg_.hover_thrust, g);
      integ_ = math::constrain(integ_ + cfg_.ki_vel * e * dt, -l, l);
    }
    last_ = t;
    return t;
  }
  bool saturated() const { return saturated_; }
  float integrator() const { return integ_; }
  const SaturatingCounter& rejected() const { return rejected_; }

 private:
  AltitudeControllerConfig cfg_{};
  float integ_ = 0.0f;
  float last_ = 0.0f;
  bool saturated_ = false;
  bool landed_ = false;
  bool takeoff_ramp_ = false;
  SaturatingCounter rejected_{};
};

}  // namespace canopy::control

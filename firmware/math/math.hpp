// math: the scalar and geometry vocabulary of the flight core: Vec3/Quat aliases over Eigen,
// the Q16.16 saturating fixed-point scalar `Fixed` (usable as an Eigen scalar), and helpers
// (ZYX Euler <-> quaternion, wrap_pi, constrain, is_finite, dt scaling).
// Header-only; never allocates, never throws, never reads a clock; safe from interrupts.
//
// Frames (team contract): world NED, body FRD, Hamilton quaternions (w, x, y, z) rotating
// body -> world. Angles in radians, time steps in integer microseconds.
#pragma once

#include <Eigen/Core>
#include <Eigen/Geometry>

#include <cmath>
#include <compare>
#include <cstdint>
#include <limits>
#include <type_traits>

namespace canopy::math {

template <class T>
using Vec2 = Eigen::Matrix<T, 2, 1>;
template <class T>
using Vec3 = Eigen::Matrix<T, 3, 1>;
template <class T>
using Quat = Eigen::Quaternion<T>;

// ---------------------------------------------------------------------------------------------
// Fixed: Q16.16 in an int32 (16 integer bits incl. sign, 16 fraction bits).
//   resolution 2^-16 = 1.526e-5, range +-32767.99998 (symmetric: the raw value INT32_MIN is
//   never produced, so unary minus cannot overflow).
// Every operation saturates instead of wrapping:
//   add/sub/mul: the exact result is computed in int64 and clamped to [lowest, highest].
//   mul/div round to nearest, ties away from zero (so (-a)*b == -(a*b) exactly).
//   division by zero saturates: x/0 = highest for x > 0, lowest for x < 0, and 0/0 = 0.
//   from float/double: rounded to nearest, out of range saturates, NaN becomes 0.
//   from int: exact within range, else saturates.
// Conversions out (to float/double/int) are explicit. int conversion truncates toward zero.
// sqrt/abs/sin/cos/atan2/asin are found by ADL so Eigen's norm()/normalized() work; sqrt and abs
// are integer-only, the trigonometric ones go through float (used at init and for outputs, not
// in the per-tick integer path). sqrt of a negative value returns 0.
// ---------------------------------------------------------------------------------------------
class Fixed {
 public:
  static constexpr int kFracBits = 16;
  static constexpr int32_t kOneRaw = int32_t{1} << kFracBits;
  static constexpr int32_t kRawMax = std::numeric_limits<int32_t>::max();
  static constexpr int32_t kRawMin = -kRawMax;

  constexpr Fixed() = default;
  // Arithmetic construction (explicit: a Q16.16 conversion is never silent).
  constexpr explicit Fixed(int v) : raw_(sat(static_cast<int64_t>(v) * kOneRaw)) {}
  constexpr explicit Fixed(long v) : raw_(sat_mul_int64(static_cast<int64_t>(v))) {}
  constexpr explicit Fixed(long long v) : raw_(sat_mul_int64(static_cast<int64_t>(v))) {}
  constexpr explicit Fixed(unsigned v) : raw_(sat_mul_int64(static_cast<int64_t>(v))) {}
  constexpr explicit Fixed(double v) : raw_(from_double(v)) {}
  constexpr explicit Fixed(float v) : raw_(from_double(static_cast<double>(v))) {}

  static constexpr Fixed from_raw(int32_t raw) {
    Fixed f;
    f.raw_ = raw < kRawMin ? kRawMin : raw;
    return f;
  }
  constexpr int32_t raw() const { return raw_; }
  static constexpr Fixed highest() { return from_raw(kRawMax); }
  static constexpr Fixed lowest() { return from_raw(kRawMin); }
  static constexpr Fixed epsilon() { return from_raw(1); }
  // True when the value sits on a saturation rail (a result that may have been clamped).
  constexpr bool saturated() const { return raw_ == kRawMax || raw_ == kRawMin; }

  constexpr explicit operator double() const { return static_cast<double>(raw_) / kOneRaw; }
  constexpr explicit operator float() const {
    return static_cast<float>(static_cast<double>(raw_) / kOneRaw);
  }
  constexpr explicit operator int() const { return raw_ / kOneRaw; }

  friend constexpr Fixed operator+(Fixed a, Fixed b) {
    return from_raw(sat(static_cast<int64_t>(a.raw_) + b.raw_));
  }
  friend constexpr Fixed operator-(Fixed a, Fixed b) {
    return from_raw(sat(static_cast<int64_t>(a.raw_) - b.raw_));
  }
  friend constexpr Fixed operator*(Fixed a, Fixed b) {
    const int64_t p = static_cast<int64_t>(a.raw_) * b.raw_;
    return from_raw(sat(round_shift(p)));
  }
  friend constexpr Fixed operator/(Fixed a, Fixed b) {
    if (b.raw_ == 0) {
      return a.raw_ > 0 ? highest() : (a.raw_ < 0 ? lowest() : Fixed{});
    }
    const bool neg = (a.raw_ < 0) != (b.raw_ < 0);
    const uint64_t n = static_cast<uint64_t>(a.raw_ < 0 ? -static_cast<int64_t>(a.raw_) : a.raw_)
                       << kFracBits;
    const uint64_t d = static_cast<uint64_t>(b.raw_ < 0 ? -static_cast<int64_t>(b.raw_) : b.raw_);
    const uint64_t q = (n + d / 2) / d;  // n < 2^47, no overflow
    const int64_t s = neg ? -static_cast<int64_t>(q) : static_cast<int64_t>(q);
    return from_raw(sat(s));
  }
  constexpr Fixed operator-() const { return from_raw(-raw_); }
  constexpr Fixed operator+() const { return *this; }
  constexpr Fixed& operator+=(Fixed o) { return *this = *this + o; }
  constexpr Fixed& operator-=(Fixed o) { return *this = *this - o; }
  constexpr Fixed& operator*=(Fixed o) { return *this = *this * o; }
  constexpr Fixed& operator/=(Fixed o) { return *this = *this / o; }

  friend constexpr bool operator==(Fixed a, Fixed b) = default;
  friend constexpr auto operator<=>(Fixed a, Fixed b) = default;

  // x * num / den computed exactly in int64 and rounded once (den > 0). Used to scale by a time
  // step in microseconds without first quantising dt itself (dt = 1 ms is not exact in Q16.16).
  constexpr Fixed mul_div(int64_t num, int64_t den) const {
    const int64_t p = static_cast<int64_t>(raw_) * num;  // |raw| < 2^31, |num| < 2^31
    const bool neg = (p < 0) != (den < 0);
    const uint64_t up = static_cast<uint64_t>(p < 0 ? -p : p);
    const uint64_t ud = static_cast<uint64_t>(den < 0 ? -den : den);
    if (ud == 0) return raw_ > 0 ? highest() : (raw_ < 0 ? lowest() : Fixed{});
    const uint64_t q = (up + ud / 2) / ud;
    if (q > static_cast<uint64_t>(kRawMax)) return neg ? lowest() : highest();
    return from_raw(neg ? -static_cast<int32_t>(q) : static_cast<int32_t>(q));
  }

 private:
  static constexpr int32_t sat(int64_t v) {
    return v > kRawMax ? kRawMax : (v < kRawMin ? kRawMin : static_cast<int32_t>(v));
  }
  static constexpr int32_t sat_mul_int64(int64_t v) {
    constexpr int64_t kLimit = int64_t{1} << 16;
    if (v >= kLimit) return kRawMax;
    if (v <= -kLimit) return kRawMin;
    return sat(v * kOneRaw);
  }
  // p / 2^16 rounded to nearest, ties away from zero.
  static constexpr int64_t round_shift(int64_t p) {
    constexpr int64_t kHalf = int64_t{1} << (kFracBits - 1);
    return p >= 0 ? (p + kHalf) >> kFracBits : -((-p + kHalf) >> kFracBits);
  }
  static constexpr int32_t from_double(double v) {
    if (v != v) return 0;  // NaN
    const double scaled = v * kOneRaw;
    if (scaled >= static_cast<double>(kRawMax)) return kRawMax;
    if (scaled <= static_cast<double>(kRawMin)) return kRawMin;
    const double r = scaled >= 0.0 ? scaled + 0.5 : scaled - 0.5;  // ties away from zero
    return static_cast<int32_t>(r);                                // truncation toward zero
  }

  int32_t raw_ = 0;
};

// ---- Fixed math functions (ADL: Eigen's numext calls these unqualified) -----------------------
constexpr Fixed abs(Fixed x) { return x.raw() < 0 ? -x : x; }

// Integer square root, rounded to nearest. Negative input returns 0 (documented, not NaN).
constexpr Fixed sqrt(Fixed x) {
  if (x.raw() <= 0) return Fixed{};
  // result_raw = sqrt(raw * 2^16); operand < 2^47.
  uint64_t v = static_cast<uint64_t>(x.raw()) << Fixed::kFracBits;
  uint64_t res = 0;
  uint64_t bit = uint64_t{1} << 46;
  while (bit > v) bit >>= 2;
  for (int i = 0; i < 32 && bit != 0; ++i) {  // bounded: 24 iterations suffice
    if (v >= res + bit) {
      v -= res + bit;
      res = (res >> 1) + bit;
    } else {
      res >>= 1;
    }
    bit >>= 2;
  }
  if (v > res) ++res;  // round to nearest
  return Fixed::from_raw(static_cast<int32_t>(res));
}
inline Fixed sin(Fixed x) { return Fixed(std::sin(static_cast<float>(x))); }
inline Fixed cos(Fixed x) { return Fixed(std::cos(static_cast<float>(x))); }
inline Fixed asin(Fixed x) { return Fixed(std::asin(static_cast<float>(x))); }
inline Fixed acos(Fixed x) { return Fixed(std::acos(static_cast<float>(x))); }
inline Fixed atan2(Fixed y, Fixed x) {
  return Fixed(std::atan2(static_cast<float>(y), static_cast<float>(x)));
}
constexpr bool isfinite(Fixed) { return true; }
constexpr bool isnan(Fixed) { return false; }
constexpr bool isinf(Fixed) { return false; }
constexpr Fixed real(Fixed x) { return x; }
constexpr Fixed conj(Fixed x) { return x; }
constexpr Fixed abs2(Fixed x) { return x * x; }

// float/double overloads so templates can call math::sqrt / math::abs for any scalar.
inline float sqrt(float x) { return std::sqrt(x); }
inline double sqrt(double x) { return std::sqrt(x); }
inline float abs(float x) { return std::fabs(x); }
inline double abs(double x) { return std::fabs(x); }

// ---- scalar helpers (float, double and Fixed) -------------------------------------------------
template <class T>
constexpr T constrain(T x, T lo, T hi) {
  return x < lo ? lo : (hi < x ? hi : x);
}

template <class T>
constexpr bool is_finite(T x) {
  if constexpr (std::is_floating_point_v<T>) {
    return std::isfinite(x);
  } else {
    return isfinite(x);
  }
}
template <class T>
bool is_finite(const Vec3<T>& v) {
  return is_finite(v.x()) && is_finite(v.y()) && is_finite(v.z());
}
template <class T>
bool is_finite(const Quat<T>& q) {
  return is_finite(q.w()) && is_finite(q.x()) && is_finite(q.y()) && is_finite(q.z());
}

inline constexpr double kPi = 3.14159265358979323846;
inline constexpr double kTwoPi = 2.0 * kPi;

// Wrap an angle to [-pi, pi). Non-finite input is returned unchanged.
inline double wrap_pi(double a) {
  if (!std::isfinite(a)) return a;
  return a - kTwoPi * std::floor((a + kPi) / kTwoPi);
}
inline float wrap_pi(float a) {
  if (!std::isfinite(a)) return a;
  constexpr float kPiF = static_cast<float>(kPi);
  constexpr float kTwoPiF = static_cast<float>(kTwoPi);
  float r = a - kTwoPiF * std::floor((a + kPiF) / kTwoPiF);
  if (r >= kPiF) r -= kTwoPiF;  // float rounding at the boundary
  return r;
}
// Fixed: +-pi are representable only approximately; result within one LSB of [-pi, pi).
inline Fixed wrap_pi(Fixed a) {
  const Fixed kPiFx(kPi), kTwoPiFx(kTwoPi);
  Fixed r = a;
  for (int i = 0; i < 5300 && r >= kPiFx; ++i) r -= kTwoPiFx;  // bounded: |a| < 32768
  for (int i = 0; i < 5300 && r < -kPiFx; ++i) r += kTwoPiFx;
  return r;
}

// Scale by a time step given in microseconds: x * dt_us * 1e-6 (mul_dt) and x / (dt_us * 1e-6)
// (div_dt). For Fixed both are computed exactly in int64 and rounded once; dt_us > 0.
inline constexpr int64_t kUsPerS = 1000000;
// x * num / den (den != 0): one rounding for Fixed, plain arithmetic for float.
template <class T>
constexpr T mul_ratio(T x, int64_t num, int64_t den) {
  if constexpr (std::is_same_v<T, Fixed>) {
    return x.mul_div(num, den);
  } else {
    return x * (static_cast<T>(num) / static_cast<T>(den));
  }
}
template <class T>
constexpr T mul_dt(T x, uint32_t dt_us) {
  return mul_ratio(x, static_cast<int64_t>(dt_us), kUsPerS);
}
template <class T>
constexpr T div_dt(T x, uint32_t dt_us) {
  return mul_ratio(x, kUsPerS, static_cast<int64_t>(dt_us));
}

// Integrator<T>: the running sum of x * dt for integral terms (PID I, gyro bias).
// Q16.16 cannot hold the per-tick increment ki * e * dt (often < 1 LSB), so for Fixed the sum is
// kept in int64 with 32 fraction bits and each add() is rounded once; float keeps a float sum.
// value() returns the sum as T (rounded to nearest for Fixed). clamp() bounds the sum.
template <class T>
class Integrator {
 public:
  void add(T x, uint32_t dt_us) { sum_ += mul_dt(x, dt_us); }
  T value() const { return sum_; }
  void clamp(T lo, T hi) { sum_ = constrain(sum_, lo, hi); }
  void reset(T v = T(0)) { sum_ = v; }
  void scale(T s) { sum_ = sum_ * s; }

 private:
  T sum_ = T(0);
};

template <>
class Integrator<Fixed> {
 public:
  static constexpr int kExtraBits = 16;  // 32 fraction bits in the int64 sum
  void add(Fixed x, uint32_t dt_us) {
    // raw * dt_us * 2^16 / 1e6 == raw * dt_us * 1024 / 15625 ; |raw*dt_us| < 2^31 * 2^32.
    // dt_us is bounded by the callers (<= 1 s) so the product stays below 2^61.
    const int64_t p = static_cast<int64_t>(x.raw()) * static_cast<int64_t>(dt_us) * 1024;
    const int64_t inc = p >= 0 ? (p + 7812) / 15625 : -((-p + 7812) / 15625);
    sum_ = sat_wide(sum_ + inc);
  }
  Fixed value() const {
    constexpr int64_t kHalf = int64_t{1} << (kExtraBits - 1);
    const int64_t r = sum_ >= 0 ? (sum_ + kHalf) >> kExtraBits : -((-sum_ + kHalf) >> kExtraBits);
    return Fixed::from_raw(static_cast<int32_t>(r));
  }
  void clamp(Fixed lo, Fixed hi) {
    const int64_t l = static_cast<int64_t>(lo.raw()) << kExtraBits;
    const int64_t h = static_cast<int64_t>(hi.raw()) << kExtraBits;
    sum_ = sum_ < l ? l : (sum_ > h ? h : sum_);
  }
  void reset(Fixed v = Fixed{}) { sum_ = static_cast<int64_t>(v.raw()) << kExtraBits; }
  // sum *= s, keeping the extra fraction bits (split so the product cannot overflow int64).
  void scale(Fixed s) {
    const bool neg = sum_ < 0;
    const uint64_t a = static_cast<uint64_t>(neg ? -sum_ : sum_);
    const int64_t sr = s.raw();
    const int64_t hi = static_cast<int64_t>(a >> Fixed::kFracBits) * sr;
    const int64_t lo = (static_cast<int64_t>(a & 0xFFFF) * sr) / Fixed::kOneRaw;
    const int64_t r = hi + lo;
    sum_ = sat_wide(neg ? -r : r);
  }

 private:
  static int64_t sat_wide(int64_t v) {
    constexpr int64_t kMax = static_cast<int64_t>(Fixed::kRawMax) << kExtraBits;
    return v > kMax ? kMax : (v < -kMax ? -kMax : v);
  }
  int64_t sum_ = 0;
};

// Sum of a[i] * b[i] with a single rounding for Fixed (int64 accumulation), plain for float.
template <class T, int N>
T dot_n(const T (&a)[N], const T (&b)[N]) {
  if constexpr (std::is_same_v<T, Fixed>) {
    int64_t acc = 0;
    for (int i = 0; i < N; ++i) acc += static_cast<int64_t>(a[i].raw()) * b[i].raw();
    constexpr int64_t kHalf = int64_t{1} << (Fixed::kFracBits - 1);
    const int64_t r = acc >= 0 ? (acc + kHalf) >> Fixed::kFracBits
                               : -((-acc + kHalf) >> Fixed::kFracBits);
    constexpr int64_t kMax = Fixed::kRawMax;
    return Fixed::from_raw(static_cast<int32_t>(r > kMax ? kMax : (r < -kMax ? -kMax : r)));
  } else {
    T acc = T(0);
    for (int i = 0; i < N; ++i) acc += a[i] * b[i];
    return acc;
  }
}

// dot_n with error feedback (first-order noise shaping) for recursive filters: for Fixed the
// rounding remainder of each call is carried into the next one (in `residual`, units 2^-32),
// so a filter's output has no dead band around its true value; float ignores the residual.
template <class T, int N>
T dot_n_feedback(const T (&a)[N], const T (&b)[N], int64_t& residual) {
  if constexpr (std::is_same_v<T, Fixed>) {
    int64_t acc = residual;
    for (int i = 0; i < N; ++i) acc += static_cast<int64_t>(a[i].raw()) * b[i].raw();
    constexpr int64_t kHalf = int64_t{1} << (Fixed::kFracBits - 1);
    int64_t r = acc >= 0 ? (acc + kHalf) >> Fixed::kFracBits : -((-acc + kHalf) >> Fixed::kFracBits);
    constexpr int64_t kMax = Fixed::kRawMax;
    r = r > kMax ? kMax : (r < -kMax ? -kMax : r);
    residual = acc - (r << Fixed::kFracBits);
    // A saturated output leaves a huge remainder: drop it rather than carry it.
    constexpr int64_t kResidualLimit = int64_t{1} << Fixed::kFracBits;
    if (residual > kResidualLimit || residual < -kResidualLimit) residual = 0;
    return Fixed::from_raw(static_cast<int32_t>(r));
  } else {
    (void)residual;
    return dot_n(a, b);
  }
}

// Convert any supported scalar to float/double (for logs, tests and trig).
template <class T>
constexpr float to_float(T x) { return static_cast<float>(x); }
template <class T>
constexpr double to_double(T x) { return static_cast<double>(x); }

// Element-wise conversion between scalar types (float <-> Fixed).
template <class To, class From>
Vec3<To> cast_vec(const Vec3<From>& v) {
  return Vec3<To>(To(static_cast<double>(v.x())), To(static_cast<double>(v.y())),
                  To(static_cast<double>(v.z())));
}
template <class To, class From>
Quat<To> cast_quat(const Quat<From>& q) {
  return Quat<To>(To(static_cast<double>(q.w())), To(static_cast<double>(q.x())),
                  To(static_cast<double>(q.y())), To(static_cast<double>(q.z())));
}

// ---- Euler ZYX (yaw about world D, then pitch about Y, then roll about X) ---------------------
// roll right-wing-down positive, pitch nose-up positive, yaw clockwise from above (N -> E).
template <class T>
struct Euler {
  T roll{};
  T pitch{};
  T yaw{};
};

// q = qz(yaw) * qy(pitch) * qx(roll): body -> world.
template <class T>
Quat<T> quat_from_euler(T roll, T pitch, T yaw) {
  const double r = static_cast<double>(roll) * 0.5, p = static_cast<double>(pitch) * 0.5,
               y = static_cast<double>(yaw) * 0.5;
  const double cr = std::cos(r), sr = std::sin(r), cp = std::cos(p), sp = std::sin(p),
               cy = std::cos(y), sy = std::sin(y);
  return Quat<T>(T(cr * cp * cy + sr * sp * sy), T(sr * cp * cy - cr * sp * sy),
                 T(cr * sp * cy + sr * cp * sy), T(cr * cp * sy - sr * sp * cy));
}
template <class T>
Quat<T> quat_from_euler(const Euler<T>& e) {
  return quat_from_euler(e.roll, e.pitch, e.yaw);
}

// Inverse of quat_from_euler; pitch in [-pi/2, pi/2], roll and yaw in [-pi, pi].
// Accepts non-unit quaternions (normalises in double).
template <class T>
Euler<T> euler_from_quat(const Quat<T>& q) {
  double w = static_cast<double>(q.w()), x = static_cast<double>(q.x()),
         y = static_cast<double>(q.y()), z = static_cast<double>(q.z());
  const double n = std::sqrt(w * w + x * x + y * y + z * z);
  if (n > 0.0) {
    w /= n;
    x /= n;
    y /= n;
    z /= n;
  }
  const double roll = std::atan2(2.0 * (w * x + y * z), 1.0 - 2.0 * (x * x + y * y));
  double s = 2.0 * (w * y - z * x);
  s = s > 1.0 ? 1.0 : (s < -1.0 ? -1.0 : s);
  const double pitch = std::asin(s);
  const double yaw = std::atan2(2.0 * (w * z + x * y), 1.0 - 2.0 * (y * y + z * z));
  return Euler<T>{T(roll), T(pitch), T(yaw)};
}

// Smallest rotation angle (rad, 0..pi) between two attitudes.
template <class A, class B>
double angle_between(const Quat<A>& a, const Quat<B>& b) {
  const Quat<double> ad = cast_quat<double>(a).normalized();
  const Quat<double> bd = cast_quat<double>(b).normalized();
  double d = std::fabs(ad.dot(bd));
  d = d > 1.0 ? 1.0 : d;
  return 2.0 * std::acos(d);
}

}  // namespace canopy::math

// ---- Eigen scalar registration ----------------------------------------------------------------
namespace Eigen {
template <>
struct NumTraits<canopy::math::Fixed> {
  using Real = canopy::math::Fixed;
  using NonInteger = canopy::math::Fixed;
  using Nested = canopy::math::Fixed;
  using Literal = canopy::math::Fixed;
  enum {
    IsComplex = 0,
    IsInteger = 0,
    IsSigned = 1,
    RequireInitialization = 0,
    ReadCost = 1,
    AddCost = 1,
    MulCost = 3
  };
  static inline Real epsilon() { return canopy::math::Fixed::epsilon(); }
  static inline Real dummy_precision() { return canopy::math::Fixed::from_raw(64); }  // ~1e-3
  static inline Real highest() { return canopy::math::Fixed::highest(); }
  static inline Real lowest() { return canopy::math::Fixed::lowest(); }
  static inline Real infinity() { return canopy::math::Fixed::highest(); }
  static inline Real quiet_NaN() { return canopy::math::Fixed{}; }
  static inline int digits10() { return 4; }
  static inline int digits() { return 31; }
  static inline int min_exponent() { return -15; }
  static inline int max_exponent() { return 15; }
};
}  // namespace Eigen

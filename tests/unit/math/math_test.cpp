// Tests for firmware/math: Fixed arithmetic (saturation, rounding, division by zero),
// Fixed as an Eigen scalar, and the Euler/wrap helpers.
#include "firmware/math/math.hpp"

#include <gtest/gtest.h>

#include <cmath>
#include <cstdint>

namespace cm = canopy::math;
using cm::Fixed;

namespace {
constexpr double kLsb = 1.0 / 65536.0;
}

TEST(Fixed, ConvertsFromAndToDoubleWithinHalfLsb) {
  for (double v : {0.0, 1.0, -1.0, 0.1, -0.1, 3.14159, -2.71828, 1234.5678, -32000.25}) {
    EXPECT_NEAR(static_cast<double>(Fixed(v)), v, 0.5 * kLsb) << v;
    EXPECT_NEAR(static_cast<float>(Fixed(static_cast<float>(v))), static_cast<float>(v),
                0.5 * kLsb + std::fabs(v) * 1e-7) << v;
  }
  EXPECT_EQ(Fixed(1).raw(), 65536);
  EXPECT_EQ(Fixed(-3).raw(), -3 * 65536);
  EXPECT_EQ(static_cast<int>(Fixed(2.75)), 2);
  EXPECT_EQ(static_cast<int>(Fixed(-2.75)), -2);  // truncates toward zero
}

TEST(Fixed, ConversionSaturatesOutOfRangeAndMapsNanToZero) {
  EXPECT_EQ(Fixed(1e9), Fixed::highest());
  EXPECT_EQ(Fixed(-1e9), Fixed::lowest());
  EXPECT_EQ(Fixed(40000), Fixed::highest());
  EXPECT_EQ(Fixed(-40000), Fixed::lowest());
  EXPECT_EQ(Fixed(static_cast<long long>(1) << 40), Fixed::highest());
  EXPECT_EQ(Fixed(std::numeric_limits<double>::infinity()), Fixed::highest());
  EXPECT_EQ(Fixed(-std::numeric_limits<float>::infinity()), Fixed::lowest());
  EXPECT_EQ(Fixed(std::nan("")).raw(), 0);
  EXPECT_TRUE(Fixed(1e9).saturated());
  EXPECT_FALSE(Fixed(1.0).saturated());
}

TEST(Fixed, AddAndSubSaturateAtBothEnds) {
  const Fixed big(30000.0);
  EXPECT_EQ(big + big, Fixed::highest());
  EXPECT_EQ(-big - big, Fixed::lowest());
  EXPECT_EQ(Fixed::highest() + Fixed::epsilon(), Fixed::highest());
  EXPECT_EQ(Fixed::lowest() - Fixed::epsilon(), Fixed::lowest());
  // Not saturated: exact.
  EXPECT_EQ((Fixed(1.5) + Fixed(2.25)).raw(), Fixed(3.75).raw());
  EXPECT_EQ((Fixed(1.5) - Fixed(2.25)).raw(), Fixed(-0.75).raw());
}

TEST(Fixed, UnaryMinusOfLowestDoesNotOverflow) {
  EXPECT_EQ(-Fixed::lowest(), Fixed::highest());
  EXPECT_EQ(-Fixed::highest(), Fixed::lowest());
  EXPECT_EQ(Fixed::from_raw(INT32_MIN), Fixed::lowest());  // INT32_MIN is never produced
}

TEST(Fixed, MulSaturatesAtBothEnds) {
  EXPECT_EQ(Fixed(300) * Fixed(300), Fixed::highest());
  EXPECT_EQ(Fixed(-300) * Fixed(300), Fixed::lowest());
  EXPECT_EQ(Fixed::lowest() * Fixed::lowest(), Fixed::highest());
}

TEST(Fixed, MulRoundsToNearestTiesAwayFromZero) {
  // 1 LSB * 0.5 = 0.5 LSB -> rounds away from zero to 1 LSB; -0.5 LSB -> -1 LSB.
  EXPECT_EQ((Fixed::epsilon() * Fixed(0.5)).raw(), 1);
  EXPECT_EQ((-Fixed::epsilon() * Fixed(0.5)).raw(), -1);
  // 1 LSB * 0.25 = 0.25 LSB -> 0.
  EXPECT_EQ((Fixed::epsilon() * Fixed(0.25)).raw(), 0);
  // Symmetry and error bound against double on a sweep.
  for (int i = -50; i <= 50; ++i) {
    const Fixed a(0.37 * i), b(-1.913 + 0.05 * i);
    const double exact = static_cast<double>(a) * static_cast<double>(b);
    EXPECT_NEAR(static_cast<double>(a * b), exact, 0.5 * kLsb + 1e-12);
    EXPECT_EQ(((-a) * b).raw(), -((a * b).raw()));
  }
}

TEST(Fixed, DivRoundsToNearest) {
  EXPECT_EQ((Fixed(1) / Fixed(3)).raw(), 21845);   // 21845.33 -> 21845
  EXPECT_EQ((Fixed(2) / Fixed(3)).raw(), 43691);   // 43690.67 -> 43691
  EXPECT_EQ((Fixed(-2) / Fixed(3)).raw(), -43691);
  for (int i = 1; i <= 40; ++i) {
    const Fixed a(7.3 - 0.41 * i), b(0.123 * i);
    const double exact = static_cast<double>(a) / static_cast<double>(b);
    EXPECT_NEAR(static_cast<double>(a / b), exact, 0.5 * kLsb + 1e-12);
  }
}

TEST(Fixed, DivisionByZeroSaturatesWithSignOfNumerator) {
  EXPECT_EQ(Fixed(1) / Fixed(0), Fixed::highest());
  EXPECT_EQ(Fixed(-1) / Fixed(0), Fixed::lowest());
  EXPECT_EQ((Fixed(0) / Fixed(0)).raw(), 0);
  EXPECT_EQ(Fixed(1000) / Fixed(0.001), Fixed::highest());  // overflow saturates too
}

TEST(Fixed, ComparisonsFollowValue) {
  EXPECT_LT(Fixed(-1), Fixed(0.5));
  EXPECT_GT(Fixed(2), Fixed(1.99));
  EXPECT_LE(Fixed(1), Fixed(1));
  EXPECT_NE(Fixed(1), Fixed(1) + Fixed::epsilon());
  EXPECT_EQ(cm::constrain(Fixed(5), Fixed(-1), Fixed(1)), Fixed(1));
  EXPECT_EQ(cm::constrain(Fixed(-5), Fixed(-1), Fixed(1)), Fixed(-1));
}

TEST(Fixed, SqrtAndAbsMatchDouble) {
  for (double v : {0.0, 1e-4, 0.25, 0.5, 1.0, 2.0, 10.0, 1000.0, 32000.0}) {
    EXPECT_NEAR(static_cast<double>(cm::sqrt(Fixed(v))), std::sqrt(static_cast<double>(Fixed(v))),
                1.0 * kLsb) << v;
  }
  EXPECT_EQ(cm::sqrt(Fixed(-4)).raw(), 0);
  EXPECT_EQ(cm::abs(Fixed(-2.5)), Fixed(2.5));
}

TEST(Fixed, MulDtIsExactForMicrosecondSteps) {
  // 1 ms is not representable in Q16.16 (65.536 LSB), but x * 1000 us / 1e6 is rounded once.
  const Fixed rate(1.0);
  EXPECT_EQ(cm::mul_dt(rate, 1000).raw(), 66);  // 65.536 -> 66
  EXPECT_NEAR(static_cast<double>(cm::mul_dt(Fixed(3.7), 125)), 3.7 * 125e-6, 0.5 * kLsb + 1e-9);
  EXPECT_NEAR(static_cast<double>(cm::div_dt(Fixed(0.01), 1000)),
              static_cast<double>(Fixed(0.01)) * 1000.0, 0.5 * kLsb);
  EXPECT_EQ(cm::div_dt(Fixed(100), 1), Fixed::highest());
  EXPECT_FLOAT_EQ(cm::mul_dt(2.0f, 500), 1e-3f);
}

TEST(FixedEigen, VectorOpsAgreeWithFloat) {
  const cm::Vec3<float> af(0.3f, -1.2f, 2.5f), bf(-0.7f, 0.4f, 1.1f);
  const cm::Vec3<Fixed> a = cm::cast_vec<Fixed>(af), b = cm::cast_vec<Fixed>(bf);
  const float tol = 1e-4f;
  EXPECT_NEAR(static_cast<float>(a.dot(b)), af.dot(bf), tol);
  EXPECT_NEAR(static_cast<float>(a.norm()), af.norm(), tol);
  const cm::Vec3<Fixed> c = a.cross(b);
  const cm::Vec3<float> cf = af.cross(bf);
  const cm::Vec3<Fixed> n = a.normalized();
  const cm::Vec3<float> nf = af.normalized();
  const cm::Vec3<Fixed> s = a + b * Fixed(2) - a / Fixed(4);
  const cm::Vec3<float> sf = af + bf * 2.0f - af / 4.0f;
  for (int i = 0; i < 3; ++i) {
    EXPECT_NEAR(static_cast<float>(c[i]), cf[i], tol);
    EXPECT_NEAR(static_cast<float>(n[i]), nf[i], tol);
    EXPECT_NEAR(static_cast<float>(s[i]), sf[i], tol);
  }
}

TEST(FixedEigen, QuaternionProductAndRotationAgreeWithFloat) {
  const cm::Quat<float> qf = cm::quat_from_euler(0.3f, -0.2f, 1.1f);
  const cm::Quat<float> pf = cm::quat_from_euler(-0.5f, 0.4f, -2.0f);
  const cm::Quat<Fixed> q = cm::cast_quat<Fixed>(qf), p = cm::cast_quat<Fixed>(pf);
  const cm::Quat<Fixed> qp = (q * p).normalized();
  const cm::Quat<float> qpf = (qf * pf).normalized();
  EXPECT_LT(cm::angle_between(qp, qpf), 2e-4);
  const cm::Vec3<float> vf(1.0f, -2.0f, 0.5f);
  const cm::Vec3<Fixed> v = cm::cast_vec<Fixed>(vf);
  const cm::Vec3<Fixed> rv = q * v;  // rotation via Eigen's quaternion * vector
  const cm::Vec3<float> rvf = qf * vf;
  const cm::Vec3<Fixed> rvc = q.conjugate() * v;
  const cm::Vec3<float> rvcf = qf.conjugate() * vf;
  for (int i = 0; i < 3; ++i) {
    EXPECT_NEAR(static_cast<float>(rv[i]), rvf[i], 3e-4f);
    EXPECT_NEAR(static_cast<float>(rvc[i]), rvcf[i], 3e-4f);
  }
}

TEST(Euler, RoundTripsThroughQuaternion) {
  for (double r = -3.0; r <= 3.0; r += 0.75) {
    for (double p = -1.5; p <= 1.5; p += 0.5) {
      for (double y = -3.0; y <= 3.0; y += 1.0) {
        const auto q = cm::quat_from_euler(r, p, y);
        EXPECT_NEAR(q.norm(), 1.0, 1e-12);
        const auto e = cm::euler_from_quat(q);
        EXPECT_NEAR(e.roll, r, 1e-9);
        EXPECT_NEAR(e.pitch, p, 1e-9);
        EXPECT_NEAR(e.yaw, y, 1e-9);
      }
    }
  }
}

TEST(Euler, ConventionsMatchNedFrd) {
  // Yaw 90 deg: body forward (x) points East in NED.
  const auto qy = cm::quat_from_euler(0.0, 0.0, cm::kPi / 2);
  const cm::Vec3<double> fwd = qy * cm::Vec3<double>(1, 0, 0);
  EXPECT_NEAR(fwd.y(), 1.0, 1e-12);
  // Pitch nose-up positive: body forward gets a negative Down (points up).
  const auto qp = cm::quat_from_euler(0.0, 0.3, 0.0);
  EXPECT_LT((qp * cm::Vec3<double>(1, 0, 0)).z(), 0.0);
  // Roll right positive: body right wing (y) goes down (positive D).
  const auto qr = cm::quat_from_euler(0.3, 0.0, 0.0);
  EXPECT_GT((qr * cm::Vec3<double>(0, 1, 0)).z(), 0.0);
}

TEST(WrapPi, WrapsIntoHalfOpenInterval) {
  EXPECT_NEAR(cm::wrap_pi(3.0 * cm::kPi / 2.0), -cm::kPi / 2.0, 1e-12);
  EXPECT_NEAR(cm::wrap_pi(-3.0 * cm::kPi / 2.0), cm::kPi / 2.0, 1e-12);
  EXPECT_NEAR(cm::wrap_pi(20.0), 20.0 - 6.0 * cm::kPi, 1e-12);
  for (float a = -50.0f; a < 50.0f; a += 0.37f) {
    const float w = cm::wrap_pi(a);
    EXPECT_GE(w, -static_cast<float>(cm::kPi));
    EXPECT_LT(w, static_cast<float>(cm::kPi));
    EXPECT_NEAR(std::remainder(a - w, static_cast<float>(cm::kTwoPi)), 0.0f, 1e-4f);
  }
  EXPECT_NEAR(static_cast<double>(cm::wrap_pi(Fixed(7.0))), 7.0 - cm::kTwoPi, 1e-4);
  EXPECT_NEAR(static_cast<double>(cm::wrap_pi(Fixed(-100.0))), -100.0 + 32 * cm::kPi, 1e-3);
  EXPECT_TRUE(std::isnan(cm::wrap_pi(std::nan(""))));
}

TEST(IsFinite, DetectsNanAndInfInVectors) {
  EXPECT_TRUE(cm::is_finite(cm::Vec3<float>(1, 2, 3)));
  EXPECT_FALSE(cm::is_finite(cm::Vec3<float>(1, NAN, 3)));
  EXPECT_FALSE(cm::is_finite(cm::Vec3<float>(1, 2, INFINITY)));
  EXPECT_TRUE(cm::is_finite(cm::Vec3<Fixed>(Fixed(1), Fixed(2), Fixed(3))));
  EXPECT_FALSE(cm::is_finite(cm::Quat<float>(NAN, 0, 0, 0)));
}

TEST(Integrator, FixedKeepsSubLsbIncrements) {
  // 0.01 * 1 ms = 1e-5 per step is below one Q16.16 LSB (1.5e-5); 10000 steps must give 0.1.
  cm::Integrator<Fixed> fx;
  cm::Integrator<float> fl;
  for (int i = 0; i < 10000; ++i) {
    fx.add(Fixed(0.01), 1000);
    fl.add(0.01f, 1000);
  }
  EXPECT_NEAR(static_cast<double>(fx.value()), 0.1, 1e-4);
  EXPECT_NEAR(fl.value(), 0.1f, 1e-4f);
  fx.clamp(Fixed(-0.05), Fixed(0.05));
  EXPECT_EQ(fx.value(), Fixed(0.05));
  fx.reset();
  EXPECT_EQ(fx.value().raw(), 0);
  for (int i = 0; i < 100; ++i) fx.add(Fixed(-3.0), 1000);
  EXPECT_NEAR(static_cast<double>(fx.value()), -0.3, 1e-4);
}

TEST(DotN, FixedRoundsOnceAndMatchesDouble) {
  const Fixed a[5] = {Fixed(0.001), Fixed(0.002), Fixed(0.001), Fixed(1.8), Fixed(-0.81)};
  const Fixed b[5] = {Fixed(0.3), Fixed(0.3), Fixed(0.3), Fixed(0.25), Fixed(0.2)};
  double exact = 0;
  for (int i = 0; i < 5; ++i) exact += static_cast<double>(a[i]) * static_cast<double>(b[i]);
  EXPECT_NEAR(static_cast<double>(cm::dot_n(a, b)), exact, 0.5 * kLsb + 1e-12);
}

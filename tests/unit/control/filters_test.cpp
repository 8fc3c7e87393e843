// LowPass<T>: gain at DC, at cutoff and well above it; configuration errors.
#include "firmware/control/control.hpp"

#include <gtest/gtest.h>

#include <cmath>

namespace cc = canopy::control;
namespace cm = canopy::math;

namespace {
// Steady-state amplitude of the filter output for a unit sine at f_hz.
template <class T>
double gain_at(cc::LowPass<T>& f, double f_hz, double fs) {
  f.reset();
  double peak = 0.0;
  const int n = static_cast<int>(fs * 2.0);
  for (int i = 0; i < n; ++i) {
    const double y = static_cast<double>(f.update(T(std::sin(2.0 * cm::kPi * f_hz * i / fs))));
    if (i > n / 2) peak = std::max(peak, std::fabs(y));
  }
  return peak;
}
}  // namespace

TEST(LowPass, FirstOrderHasUnityDcGain) {
  cc::LowPass<float> f;
  ASSERT_TRUE(f.configure({cc::FilterType::kFirstOrder, 20.0f, 1000.0f}));
  float y = 0;
  for (int i = 0; i < 2000; ++i) y = f.update(1.5f);
  EXPECT_NEAR(y, 1.5f, 1e-5f);
}

TEST(LowPass, FirstOrderIsAbout3dBDownAtCutoff) {
  cc::LowPass<float> f;
  ASSERT_TRUE(f.configure({cc::FilterType::kFirstOrder, 50.0f, 8000.0f}));
  EXPECT_NEAR(gain_at(f, 50.0, 8000.0), 1.0 / std::sqrt(2.0), 0.02);
  EXPECT_NEAR(gain_at(f, 500.0, 8000.0), 0.1, 0.01);  // -20 dB/decade
}

TEST(LowPass, BiquadIs3dBDownAtCutoffAnd40dBPerDecade) {
  cc::LowPass<float> f;
  ASSERT_TRUE(f.configure({cc::FilterType::kBiquad, 40.0f, 1000.0f}));
  EXPECT_NEAR(gain_at(f, 40.0, 1000.0), 1.0 / std::sqrt(2.0), 0.02);
  EXPECT_LT(gain_at(f, 400.0, 1000.0), 0.012);  // ~-40 dB (bilinear warping helps near Nyquist)
  EXPECT_NEAR(gain_at(f, 2.0, 1000.0), 1.0, 0.01);
}

TEST(LowPass, FixedBiquadMatchesFloat) {
  cc::LowPass<float> ff;
  cc::LowPass<cm::Fixed> fx;
  const cc::LowPassConfig c{cc::FilterType::kBiquad, 30.0f, 1000.0f};
  ASSERT_TRUE(ff.configure(c));
  ASSERT_TRUE(fx.configure(c));
  double max_err = 0.0;
  for (int i = 0; i < 5000; ++i) {
    const double x = 2.0 * std::sin(0.02 * i) + 0.5 * std::sin(0.9 * i);
    const float yf = ff.update(static_cast<float>(x));
    const cm::Fixed yx = fx.update(cm::Fixed(x));
    max_err = std::max(max_err, std::fabs(static_cast<double>(yx) - yf));
  }
  EXPECT_LT(max_err, 2e-3);
}

TEST(LowPass, ZeroCutoffPassesThrough) {
  cc::LowPass<float> f;
  ASSERT_TRUE(f.configure({cc::FilterType::kBiquad, 0.0f, 1000.0f}));
  EXPECT_EQ(f.update(3.25f), 3.25f);
  EXPECT_EQ(f.update(-1.0f), -1.0f);
}

TEST(LowPass, RejectsCutoffAboveNyquistAndBadRates) {
  cc::LowPass<float> f;
  auto s = f.configure({cc::FilterType::kBiquad, 600.0f, 1000.0f});
  ASSERT_FALSE(s);
  EXPECT_EQ(s.error(), cc::ConfigError::kCutoffAboveNyquist);
  EXPECT_STREQ(cc::to_string(s.error()), "filter cutoff is at or above Nyquist");
  EXPECT_EQ(f.configure({cc::FilterType::kBiquad, 10.0f, 0.0f}).error(), cc::ConfigError::kBadSampleRate);
  EXPECT_EQ(f.configure({cc::FilterType::kBiquad, -1.0f, 1000.0f}).error(), cc::ConfigError::kNegativeGain);
  EXPECT_EQ(f.configure({cc::FilterType::kBiquad, NAN, 1000.0f}).error(), cc::ConfigError::kNonFinite);
}

TEST(LowPass, NonFiniteSampleIsIgnoredAndCounted) {
  cc::LowPass<float> f;
  ASSERT_TRUE(f.configure({cc::FilterType::kFirstOrder, 20.0f, 1000.0f}));
  f.reset(1.0f);
  EXPECT_EQ(f.update(NAN), 1.0f);
  EXPECT_EQ(f.update(INFINITY), 1.0f);
  EXPECT_EQ(f.rejected().value, 2u);
  EXPECT_TRUE(std::isfinite(f.update(1.0f)));
}

TEST(LowPass, FixedBiquadHasNoDeadBandAt8kHz) {
  // 40 Hz at 8 kHz: 1 - sum(a) ~ 1e-3, so plain rounding would let the output rest anywhere
  // within ~+-500 LSB (7.6e-3) of the input. Error feedback + exact DC gain remove that.
  for (auto type : {cc::FilterType::kBiquad, cc::FilterType::kFirstOrder}) {
    cc::LowPass<cm::Fixed> f;
    ASSERT_TRUE(f.configure({type, 40.0f, 8000.0f}));
    f.reset();
    cm::Fixed y;
    double mean = 0.0;
    for (int i = 0; i < 8000; ++i) {
      y = f.update(cm::Fixed(0.123456));
      if (i >= 7000) mean += static_cast<double>(y) / 1000.0;
    }
    EXPECT_NEAR(mean, static_cast<double>(cm::Fixed(0.123456)), 2e-5);
    EXPECT_NEAR(static_cast<double>(y), 0.123456, 5e-5);
  }
}

TEST(LowPass, FixedFirstOrderMatchesFloatAt8kHz) {
  cc::LowPass<float> ff;
  cc::LowPass<cm::Fixed> fx;
  const cc::LowPassConfig c{cc::FilterType::kFirstOrder, 40.0f, 8000.0f};
  ASSERT_TRUE(ff.configure(c));
  ASSERT_TRUE(fx.configure(c));
  double max_err = 0.0;
  for (int i = 0; i < 16000; ++i) {
    const double x = std::sin(0.003 * i) + 0.2 * std::sin(0.4 * i);
    const float yf = ff.update(static_cast<float>(x));
    const cm::Fixed yx = fx.update(cm::Fixed(x));
    max_err = std::max(max_err, std::fabs(static_cast<double>(yx) - yf));
  }
  EXPECT_LT(max_err, 1e-3);
}

#include "firmware/base/base.hpp"

#include <gtest/gtest.h>

namespace {
enum class Err { kBad, kWorse };

canopy::Expected<int, Err> half(int x) {
  if (x % 2 != 0) return canopy::unexpected(Err::kBad);
  return x / 2;
}

TEST(Expected, CarriesValueOrNamedError) {
  auto ok = half(4);
  ASSERT_TRUE(ok);
  EXPECT_EQ(*ok, 2);
  auto bad = half(3);
  ASSERT_FALSE(bad);
  EXPECT_EQ(bad.error(), Err::kBad);
}

TEST(SaturatingCounter, SticksAtMaximum) {
  canopy::SaturatingCounter c;
  c.value = UINT32_MAX - 1;
  c.bump();
  c.bump();
  EXPECT_EQ(c.value, UINT32_MAX);
}
}  // namespace

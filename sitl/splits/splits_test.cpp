// sitl/splits: the ranges of splits.json, and seeds that span two splits named.
#include <gtest/gtest.h>

#include "sitl/splits/splits.hpp"

namespace canopy::sitl::splits {
namespace {

TEST(SeedSplits, RangesAreDisjointConsecutiveAndTestIsOpenEnded) {
  EXPECT_EQ(first_seed(Split::kTrain), 0u);
  EXPECT_EQ(*last_seed(Split::kTrain) + 1, first_seed(Split::kValidation));
  EXPECT_EQ(*last_seed(Split::kValidation) + 1, first_seed(Split::kTest));
  EXPECT_FALSE(last_seed(Split::kTest).has_value());
  EXPECT_EQ(first_seed(Split::kTest), 1000u) << "DESIGN §10: the test range is 1000 and up";
  for (Split s : {Split::kTrain, Split::kValidation, Split::kTest}) {
    EXPECT_EQ(split_of(first_seed(s)), s) << name(s);
    if (last_seed(s)) {
      EXPECT_EQ(split_of(*last_seed(s)), s) << name(s);
    }
  }
  EXPECT_EQ(split_of(UINT64_MAX), Split::kTest);
  EXPECT_EQ(range_text(Split::kTest), "1000 and up");
  EXPECT_EQ(range_text(Split::kTrain), "0-499");
}

TEST(SeedSplits, CommonSplitNamesASeedOfEachSplit) {
  std::string err;
  EXPECT_EQ(common_split({1000, 1001, 5000}, err), Split::kTest);
  EXPECT_EQ(common_split({1, 2}, err), Split::kTrain);
  EXPECT_FALSE(common_split({1, 1000}, err).has_value());
  EXPECT_EQ(err, "seed 1 is a train world (0-499), seed 1000 a test world (1000 and up)");
  EXPECT_FALSE(common_split({}, err).has_value());
}

}  // namespace
}  // namespace canopy::sitl::splits

// canopy-evaluate --seeds: a table is flown on one split of worlds (sitl/splits).
#include <gtest/gtest.h>

#include "sitl/evaluate/evaluate.hpp"

namespace canopy::sitl::evaluate {
namespace {

EvalParse parse(std::vector<const char*> args) {
  args.insert(args.begin(), "canopy-evaluate");
  return parse_eval_options(static_cast<int>(args.size()), args.data());
}

TEST(EvaluateSplits, SeedsFromTwoSplitsAreRefusedNamingBoth) {
  const EvalParse mixed = parse({"--seeds", "2,1000", "--out", "d"});
  ASSERT_FALSE(mixed.ok);
  EXPECT_NE(mixed.error.find("seed 2 is a train world (0-499), seed 1000 a test world (1000 and up)"), std::string::npos)
      << mixed.error;
  const EvalParse val = parse({"--seeds", "999,1000", "--out", "d"});
  EXPECT_FALSE(val.ok) << "999 is a validation world";
  EXPECT_TRUE(parse({"--seeds", "1000,1001,1002", "--out", "d"}).ok);
  EXPECT_TRUE(parse({"--seeds", "500,999", "--out", "d"}).ok);
}

}  // namespace
}  // namespace canopy::sitl::evaluate

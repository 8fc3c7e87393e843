// canopy-collect and the seed splits (sitl/splits): no data from test worlds, neither flown by
// the expert nor relabelled from an evaluation flight.
#include <gtest/gtest.h>
#include <unistd.h>

#include <filesystem>
#include <fstream>

#include "sitl/collect/collect.hpp"

namespace canopy::sitl::collect {
namespace {

namespace fs = std::filesystem;

TEST(CollectSplits, TestWorldSeedsAreRefusedNamingTheWorld) {
  ParseResult r = parse_args({"--seed", "1000", "--out", "d"});
  ASSERT_FALSE(r.options.has_value());
  EXPECT_NE(r.error.find("world 1000 is a test world (1000 and up"), std::string::npos) << r.error;
  r = parse_args({"--seed", "998", "--flights", "3", "--out", "d"});
  ASSERT_FALSE(r.options.has_value()) << "the third flight's world is 1000";
  EXPECT_NE(r.error.find("world 1000 is a test world"), std::string::npos) << r.error;
  r = parse_args({"--seed", "18446744073709551615", "--flights", "2", "--out", "d"});
  EXPECT_FALSE(r.options.has_value()) << "a seed range that wraps round is refused, not flown from 0";
  EXPECT_TRUE(parse_args({"--seed", "998", "--flights", "2", "--out", "d"}).options.has_value()) << "validation worlds";
  EXPECT_TRUE(parse_args({"--seed", "1", "--out", "d"}).options.has_value());
}

TEST(CollectSplits, RelabellingAFlightInATestWorldIsRefused) {
  const fs::path flight = fs::path(::testing::TempDir()) / ("collect_split_" + std::to_string(::getpid()));
  fs::create_directories(flight);
  std::ofstream(flight / "flight.json") << "{\"env\": \"forest\", \"seed\": 1003}";
  std::ofstream(flight / "track.csv") << "t_s,n_m,e_m,d_m,roll_deg,pitch_deg,yaw_deg,mode,intervening\n1,2,3,-4,0,0,0,auto,0\n";
  Options o;
  o.relabel = {flight.string()};
  o.out = flight.string() + "_out";
  Summary s;
  const auto err = collect(o, s);
  ASSERT_TRUE(err.has_value());
  EXPECT_NE(err->find("flown in test world 1003"), std::string::npos) << *err;
  fs::remove_all(flight);
  fs::remove_all(o.out);
}

}  // namespace
}  // namespace canopy::sitl::collect

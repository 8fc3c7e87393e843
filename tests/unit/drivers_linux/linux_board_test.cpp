// linux-aarch64 board pieces on the host: the parameter file storage and the clock.
#include <gtest/gtest.h>

#include <unistd.h>

#include <array>
#include <cstdio>
#include <fstream>
#include <string>
#include <vector>

#include "boards/linux-aarch64/linux_board.hpp"

namespace canopy::boards::linux_aarch64 {
namespace {

std::string temp_path(const char* tag) {
  return ::testing::TempDir() + "canopy_" + tag + "_" + std::to_string(::getpid()) + ".bin";
}

std::vector<char> file_bytes(const std::string& path) {
  std::ifstream f(path, std::ios::binary);
  return std::vector<char>((std::istreambuf_iterator<char>(f)), std::istreambuf_iterator<char>());
}

TEST(FileStorage, NewFileIsCreatedFullSizeAndReadsErased) {
  const std::string path = temp_path("new");
  std::remove(path.c_str());
  {
    FileStorage s;
    ASSERT_TRUE(s.open(path.c_str()));
    std::array<std::byte, 8> b{};
    ASSERT_TRUE(s.read(0, b));
    for (std::byte x : b) EXPECT_EQ(x, std::byte{0xFF});
  }
  EXPECT_EQ(file_bytes(path).size(), FileStorage::kSize);
  std::remove(path.c_str());
}

TEST(FileStorage, WritesSurviveReopening) {
  const std::string path = temp_path("persist");
  std::remove(path.c_str());
  const std::array<std::byte, 4> data{std::byte{1}, std::byte{2}, std::byte{3}, std::byte{4}};
  {
    FileStorage s;
    ASSERT_TRUE(s.open(path.c_str()));
    ASSERT_TRUE(s.write(100, data));
  }
  FileStorage again;
  ASSERT_TRUE(again.open(path.c_str()));
  std::array<std::byte, 4> back{};
  ASSERT_TRUE(again.read(100, back));
  EXPECT_EQ(back, data);
  std::remove(path.c_str());
}

TEST(FileStorage, OutOfRangeAccessIsRefused) {
  const std::string path = temp_path("range");
  FileStorage s;
  ASSERT_TRUE(s.open(path.c_str()));
  std::array<std::byte, 8> b{};
  EXPECT_FALSE(s.read(FileStorage::kSize - 4, b));
  EXPECT_FALSE(s.write(FileStorage::kSize, b));
  EXPECT_FALSE(s.write(SIZE_MAX - 1, b));
  std::remove(path.c_str());
}

TEST(FileStorage, MissingDirectoryIsReportedAndWritesFail) {
  FileStorage s;
  FileStorage::Error e{};
  EXPECT_FALSE(s.open("/nonexistent-canopy-dir/params.bin", &e));
  EXPECT_EQ(e, FileStorage::Error::kOpen);
  std::array<std::byte, 2> b{};
  EXPECT_FALSE(s.write(0, b));
}

TEST(FileStorage, ShortFileKeepsItsBytesAndSaysSo) {
  const std::string path = temp_path("short");
  {
    std::ofstream f(path, std::ios::binary | std::ios::trunc);
    f << "CNPY";
  }
  FileStorage s;
  FileStorage::Error e{};
  ASSERT_TRUE(s.open(path.c_str(), &e));
  EXPECT_EQ(e, FileStorage::Error::kShortFile);
  std::array<std::byte, 6> b{};
  ASSERT_TRUE(s.read(0, b));
  EXPECT_EQ(b[0], std::byte{'C'});
  EXPECT_EQ(b[3], std::byte{'Y'});
  EXPECT_EQ(b[4], std::byte{0xFF});
  std::remove(path.c_str());
}

TEST(MonotonicClock, StartsNearZeroAndNeverGoesBackwards) {
  MonotonicClock c;
  uint64_t last = c.now_us();
  EXPECT_LT(last, 1'000'000u);
  for (int i = 0; i < 1000; ++i) {
    const uint64_t t = c.now_us();
    EXPECT_GE(t, last);
    last = t;
  }
}

TEST(Realtime, ReportsWhatItGotEitherWay) {
  const RealtimeResult r = make_realtime(10);
  const std::string msg = r.message.data();
  EXPECT_NE(msg.find(r.fifo ? "SCHED_FIFO priority 10" : "not permitted"), std::string::npos) << msg;
}

}  // namespace
}  // namespace canopy::boards::linux_aarch64

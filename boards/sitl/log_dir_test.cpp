// LogDirectory: the *.ulg files of one folder by name, never the one being written; reads
// bounded by the listed size; erase removes what was listed and nothing else.
#include "boards/sitl/log_dir.hpp"

#include <gtest/gtest.h>
#include <unistd.h>

#include <array>
#include <cstdio>
#include <cstdlib>
#include <fstream>
#include <string>

namespace {

using canopy::boards::sitl::LogDirectory;

struct TempDir {
  std::string path;
  TempDir() {
    char tmpl[] = "/tmp/canopy-logdir-XXXXXX";
    path = ::mkdtemp(tmpl);
  }
  ~TempDir() { std::system(("rm -rf '" + path + "'").c_str()); }
  void write(const std::string& name, const std::string& bytes) const {
    std::ofstream(path + "/" + name, std::ios::binary) << bytes;
  }
  bool exists(const std::string& name) const { return ::access((path + "/" + name).c_str(), F_OK) == 0; }
};

TEST(LogDirectory, ListsUlgFilesByNameButNotTheOneBeingWritten) {
  TempDir d;
  d.write("b.ulg", std::string(300, 'b'));
  d.write("a.ulg", "ULog-a");
  d.write("notes.txt", "not a log");
  d.write("current.ulg", "growing");
  LogDirectory logs;
  std::string err;
  ASSERT_TRUE(logs.open(d.path, d.path + "/current.ulg", err)) << err;
  ASSERT_EQ(logs.refresh(), 2u);
  canopy::gcs::LogStore::Entry e{};
  ASSERT_TRUE(logs.entry(0, e));
  EXPECT_EQ(e.size, 6u);
  EXPECT_GT(e.time_utc, 0u);
  ASSERT_TRUE(logs.entry(1, e));
  EXPECT_EQ(e.size, 300u);
  EXPECT_FALSE(logs.entry(2, e));
  std::array<uint8_t, 90> buf{};
  EXPECT_EQ(logs.read(0, 0, buf), 6);
  EXPECT_EQ(std::string(buf.begin(), buf.begin() + 6), "ULog-a");
  EXPECT_EQ(logs.read(1, 270, buf), 30);   // the tail only
  EXPECT_EQ(logs.read(1, 300, buf), 0);    // at the end
  EXPECT_EQ(logs.read(5, 0, buf), -1);     // no such id
}

TEST(LogDirectory, EraseRemovesTheListedLogsOnly) {
  TempDir d;
  d.write("a.ulg", "a");
  d.write("current.ulg", "growing");
  d.write("keep.txt", "k");
  LogDirectory logs;
  std::string err;
  ASSERT_TRUE(logs.open(d.path, d.path + "/current.ulg", err)) << err;
  ASSERT_EQ(logs.refresh(), 1u);
  EXPECT_EQ(logs.erase_all(), nullptr);
  EXPECT_EQ(logs.count(), 0u);
  EXPECT_FALSE(d.exists("a.ulg"));
  EXPECT_TRUE(d.exists("current.ulg"));
  EXPECT_TRUE(d.exists("keep.txt"));
}

TEST(LogDirectory, AMissingFolderOrAFileIsRefusedByName) {
  TempDir d;
  d.write("f.ulg", "x");
  LogDirectory logs;
  std::string err;
  EXPECT_FALSE(logs.open(d.path + "/nope", "", err));
  EXPECT_NE(err.find("nope: No such file or directory"), std::string::npos) << err;
  EXPECT_FALSE(logs.open(d.path + "/f.ulg", "", err));
  EXPECT_NE(err.find("f.ulg: not a folder"), std::string::npos) << err;
  EXPECT_FALSE(logs.is_open());
}

}  // namespace

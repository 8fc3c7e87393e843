// sitl/process: spawn with a log, poll/wait, stop, capture with a limit, which, last_lines.
#include <gtest/gtest.h>
#include <unistd.h>

#include <chrono>
#include <cstdio>
#include <fstream>
#include <string>

#include "sitl/process/process.hpp"

namespace canopy::sitl::process {
namespace {

std::string temp_path(const char* name) {
  return std::string(::testing::TempDir()) + "/process_test_" + std::to_string(::getpid()) + "_" + name;
}

TEST(Process, SpawnWritesTheLogAndWaitReturnsTheExitCode) {
  const std::string log = temp_path("log");
  std::string err;
  const pid_t pid = spawn({"/bin/sh", "-c", "echo out; echo err >&2; exit 3"}, log, err);
  ASSERT_GT(pid, 0) << err;
  EXPECT_EQ(wait(pid), 3);
  EXPECT_EQ(read_file(log), "out\nerr\n");
  // append keeps what was there; the default truncates
  ASSERT_GT(pid, 0);
  const pid_t again = spawn({"/bin/sh", "-c", "echo more"}, log, err, SpawnOptions{.append = true});
  ASSERT_GT(again, 0) << err;
  EXPECT_EQ(wait(again), 0);
  EXPECT_EQ(read_file(log), "out\nerr\nmore\n");
  EXPECT_EQ(last_lines(log, 2), "err\nmore");
  EXPECT_EQ(last_lines(log, 9), "out\nerr\nmore");
  std::remove(log.c_str());
}

TEST(Process, AMissingProgramExitsWithExecFailedAndSaysWhy) {
  const std::string log = temp_path("missing");
  std::string err;
  const pid_t pid = spawn({"/nonexistent/program"}, log, err);
  ASSERT_GT(pid, 0) << err;
  EXPECT_EQ(wait(pid), kExecFailed);
  EXPECT_NE(read_file(log).find("cannot start /nonexistent/program"), std::string::npos) << read_file(log);
  std::remove(log.c_str());
}

TEST(Process, AnUnwritableLogIsAnErrorBeforeAnythingStarts) {
  std::string err;
  EXPECT_EQ(spawn({"/bin/true"}, "/nonexistent/dir/log", err), -1);
  EXPECT_NE(err.find("cannot write /nonexistent/dir/log"), std::string::npos) << err;
}

TEST(Process, PollIsFalseWhileRunningAndStopEndsAProgramThatIgnoresTerm) {
  std::string err;
  const std::string ready = temp_path("ready");
  std::remove(ready.c_str());
  const pid_t pid = spawn({"/bin/sh", "-c", "trap '' TERM; : > " + ready + "; exec sleep 30"}, "", err);
  ASSERT_GT(pid, 0) << err;
  for (int i = 0; i < 500 && read_file(ready).empty() && ::access(ready.c_str(), F_OK) != 0; ++i) ::usleep(10000);
  ASSERT_EQ(::access(ready.c_str(), F_OK), 0) << "the child never set its trap";
  int st = 0;
  EXPECT_FALSE(poll(pid, st));
  const auto t0 = std::chrono::steady_clock::now();
  stop(pid, 0.3);
  const auto took = std::chrono::steady_clock::now() - t0;
  EXPECT_GE(took, std::chrono::milliseconds(300)) << "TERM is ignored: stop waits the grace, then kills";
  EXPECT_LT(took, std::chrono::seconds(5));
  std::remove(ready.c_str());
  EXPECT_EQ(wait(pid), -1) << "stop reaps the child";
}

TEST(Process, CaptureReturnsOutputAndStatusAndKillsWhatRunsPastTheLimit) {
  const Captured ok = capture({"sh", "-c", "echo hello; exit 4"}, 10.0);
  EXPECT_EQ(ok.status, 4);
  EXPECT_FALSE(ok.timed_out);
  EXPECT_EQ(ok.out, "hello\n");
  const Captured slow = capture({"sleep", "30"}, 0.3);
  EXPECT_TRUE(slow.timed_out);
  EXPECT_EQ(slow.status, -1);
  EXPECT_NE(slow.error.find("did not finish within"), std::string::npos) << slow.error;
  const Captured missing = capture({"canopy-no-such-program"}, 5.0);
  EXPECT_EQ(missing.status, kExecFailed);
  EXPECT_NE(missing.out.find("cannot start canopy-no-such-program"), std::string::npos) << missing.out;
}

TEST(Process, WhichFindsShOnThePathAndNothingForAnUnknownName) {
  EXPECT_FALSE(which("sh").empty());
  EXPECT_TRUE(which("canopy-no-such-program").empty());
}

}  // namespace
}  // namespace canopy::sitl::process

// canopy-host as a process: a scripted CLI session on stdin gives real answers (status, tasks,
// pre-arm refusals by name, arming, flying in altitude hold, RC-loss failsafe).
#include <sys/wait.h>
#include <unistd.h>

#include <gtest/gtest.h>

#include <cstdio>
#include <string>

namespace {

constexpr const char* kHost = CANOPY_HOST_PATH;

// Runs canopy-host at full speed with `script` on stdin; returns stdout+stderr.
std::string run_host(const std::string& script, int* status = nullptr) {
  const std::string path = "/tmp/canopy_host_test_" + std::to_string(::getpid()) + ".txt";
  std::FILE* f = std::fopen(path.c_str(), "w");
  if (f == nullptr) return "cannot write script";
  std::fputs(script.c_str(), f);
  std::fclose(f);
  const std::string cmd = std::string(kHost) + " --speed 0 < " + path + " 2>&1";
  std::FILE* p = ::popen(cmd.c_str(), "r");
  std::string out;
  char buf[4096];
  std::size_t n = 0;
  while ((n = std::fread(buf, 1, sizeof buf, p)) > 0) out.append(buf, n);
  const int st = ::pclose(p);
  if (status != nullptr) *status = st;
  std::remove(path.c_str());
  return out;
}

TEST(CanopyHost, AnswersStatusAndTasksWithRealFigures) {
  int st = -1;
  const std::string out = run_host("wait 1500\nstatus\ntasks\nquit\n", &st);
  EXPECT_EQ(st, 0) << out;
  EXPECT_NE(out.find("state disarmed"), std::string::npos) << out;
  EXPECT_NE(out.find("uptime 1.5"), std::string::npos) << out;
  EXPECT_NE(out.find("imu                1000    1000"), std::string::npos) << out;
  EXPECT_NE(out.find("attitude            500     500"), std::string::npos) << out;
}

TEST(CanopyHost, RefusesArmingByNameThenArmsAndFlies) {
  const std::string out = run_host(
      "arm\n"                       // at once: not calibrated, attitude not converged
      "wait 3500\n"
      "stick thr 0.6\narm\n"        // throttle up
      "stick thr 0\nswitch mode althold\nwait 100\narm\n"
      "stick thr 0.9\nwait 1500\nstick thr 0.5\nwait 1500\nsim\nstatus\n"
      "rc off\nwait 700\nstatus\nquit\n");
  EXPECT_NE(out.find("arm refused: not_level, not_calibrated"), std::string::npos) << out;
  EXPECT_NE(out.find("arm refused: throttle_not_low"), std::string::npos) << out;
  EXPECT_NE(out.find("armed (mode althold)"), std::string::npos) << out;
  EXPECT_NE(out.find("state armed_flying"), std::string::npos) << out;
  EXPECT_NE(out.find("airborne"), std::string::npos) << out;
  EXPECT_NE(out.find("failsafe pilot_link_loss  action land"), std::string::npos) << out;
}

TEST(CanopyHost, BadFlagExitsTwo) {
  const std::string cmd = std::string(kHost) + " --warp 2>&1";
  std::FILE* p = ::popen(cmd.c_str(), "r");
  char buf[1024];
  std::string out;
  std::size_t n = 0;
  while ((n = std::fread(buf, 1, sizeof buf, p)) > 0) out.append(buf, n);
  const int st = ::pclose(p);
  EXPECT_EQ(WEXITSTATUS(st), 2);
  EXPECT_NE(out.find("usage: canopy-host"), std::string::npos) << out;
}

}  // namespace

// codec_count: runs one codec operation N times inside a named function so callgrind can count
// its instructions (a CPU-independent figure):
//   valgrind --tool=callgrind --toggle-collect='*count_raw_imu_fd*'
//            build/<dir>/bench/dronecan/codec_count raw_imu_fd 10000   (one command line)
// Instructions per operation = Ir reported / N.
#include <cstdio>
#include <cstdlib>
#include <cstring>

#include "firmware/dronecan/dronecan.hpp"

namespace dc = canopy::dronecan;
using canopy::hal::CanFrame;

namespace {

template <typename M>
__attribute__((noinline)) int round_trip(const M& msg, dc::Wire wire, int n) {
  std::array<CanFrame, dc::kMaxFramesPerTransfer> frames{};
  dc::Reassembler rx;
  int ok = 0;
  for (int i = 0; i < n; ++i) {
    auto k = dc::encode_message(msg, dc::kPriorityHigh, 10, static_cast<uint8_t>(i), wire, 0, frames);
    for (std::size_t f = 0; f < *k; ++f) {
      dc::Transfer t;
      M out{};
      if (rx.accept(frames[f], 0, t) == dc::RxResult::kComplete && dc::decode_transfer(t, out)) ++ok;
    }
  }
  return ok;
}

dc::RawImu imu() {
  dc::RawImu m;
  m.timestamp_us = 123456789;
  m.integration_interval_s = 0.001f;
  m.rate_gyro_latest = {0.01f, -0.02f, 0.5f};
  m.accelerometer_latest = {0.1f, -0.2f, -9.81f};
  return m;
}
dc::EscRawCommand cmd() {
  dc::EscRawCommand c;
  c.count = 4;
  c.cmd = {1000, 2000, 3000, 4000};
  return c;
}

__attribute__((noinline)) int count_raw_imu_classic(int n) { return round_trip(imu(), dc::Wire::kClassic, n); }
__attribute__((noinline)) int count_raw_imu_fd(int n) { return round_trip(imu(), dc::Wire::kFd, n); }
__attribute__((noinline)) int count_esc_cmd_classic(int n) { return round_trip(cmd(), dc::Wire::kClassic, n); }
__attribute__((noinline)) int count_esc_cmd_fd(int n) { return round_trip(cmd(), dc::Wire::kFd, n); }

}  // namespace

int main(int argc, char** argv) {
  if (argc != 3) {
    std::fprintf(stderr, "usage: codec_count raw_imu_classic|raw_imu_fd|esc_cmd_classic|esc_cmd_fd N\n");
    return 2;
  }
  const int n = std::atoi(argv[2]);
  int ok = -1;
  if (std::strcmp(argv[1], "raw_imu_classic") == 0) ok = count_raw_imu_classic(n);
  else if (std::strcmp(argv[1], "raw_imu_fd") == 0) ok = count_raw_imu_fd(n);
  else if (std::strcmp(argv[1], "esc_cmd_classic") == 0) ok = count_esc_cmd_classic(n);
  else if (std::strcmp(argv[1], "esc_cmd_fd") == 0) ok = count_esc_cmd_fd(n);
  else {
    std::fprintf(stderr, "codec_count: unknown operation '%s'\n", argv[1]);
    return 2;
  }
  std::printf("%s: %d of %d transfers decoded\n", argv[1], ok, n);
  return ok == n ? 0 : 1;
}

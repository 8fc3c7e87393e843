// DroneCAN codec and bus benchmarks.
//   build/<dir>/bench/dronecan/dronecan_bench --benchmark_min_time=0.2
// Codec: encode + frame + reassemble + decode of one transfer, per second (items/s).
// Bus: round trip of one 64-byte CAN FD frame between two threads or two processes over the
// local shared-memory bus, with a Unix datagram socketpair round trip as the syscall baseline
// measured in the same run.
#include <benchmark/benchmark.h>
#include <sys/socket.h>
#include <sys/wait.h>
#include <unistd.h>

#include <algorithm>
#include <atomic>
#include <chrono>
#include <cstring>
#include <string>
#include <thread>
#include <vector>

#include "drivers/socketcan/socketcan.hpp"
#include "firmware/dronecan/dronecan.hpp"

namespace dc = canopy::dronecan;
namespace sc = canopy::socketcan;
using canopy::hal::CanFrame;
using canopy::hal::CanStatus;

namespace {

dc::RawImu sample_imu() {
  dc::RawImu m;
  m.timestamp_us = 123456789;
  m.integration_interval_s = 0.001f;
  m.rate_gyro_latest = {0.01f, -0.02f, 0.5f};
  m.rate_gyro_integral = {1e-5f, -2e-5f, 5e-4f};
  m.accelerometer_latest = {0.1f, -0.2f, -9.81f};
  m.accelerometer_integral = {1e-4f, -2e-4f, -9.81e-3f};
  return m;
}

template <typename M>
void codec_round_trip(benchmark::State& state, const M& msg, dc::Wire wire) {
  std::array<CanFrame, dc::kMaxFramesPerTransfer> frames{};
  dc::Reassembler rx;
  dc::TransferIdCounter tid;
  uint64_t t = 0;
  std::size_t nframes = 0;
  for (auto _ : state) {
    auto n = dc::encode_message(msg, dc::kPriorityHigh, 10, tid.next(), wire, t, frames);
    nframes = *n;
    M out{};
    for (std::size_t i = 0; i < nframes; ++i) {
      dc::Transfer tr;
      if (rx.accept(frames[i], t, tr) == dc::RxResult::kComplete) {
        if (!dc::decode_transfer(tr, out)) state.SkipWithError("decode failed");
      }
    }
    benchmark::DoNotOptimize(out);
    ++t;
  }
  state.SetItemsProcessed(static_cast<int64_t>(state.iterations()));
  state.counters["frames"] = static_cast<double>(nframes);
  if (rx.stats().total_rejected() != 0) state.SkipWithError("frames rejected");
}

void BM_RawImu_Classic_EncodeDecode(benchmark::State& s) { codec_round_trip(s, sample_imu(), dc::Wire::kClassic); }
void BM_RawImu_Fd_EncodeDecode(benchmark::State& s) { codec_round_trip(s, sample_imu(), dc::Wire::kFd); }

dc::EscRawCommand sample_cmd() {
  dc::EscRawCommand c;
  c.count = 4;
  c.cmd = {1000, 2000, 3000, 4000};
  return c;
}
void BM_EscRawCommand_Classic_EncodeDecode(benchmark::State& s) { codec_round_trip(s, sample_cmd(), dc::Wire::kClassic); }
void BM_EscRawCommand_Fd_EncodeDecode(benchmark::State& s) { codec_round_trip(s, sample_cmd(), dc::Wire::kFd); }

void BM_RawImu_Fd_EncodeOnly(benchmark::State& state) {
  const dc::RawImu m = sample_imu();
  std::array<CanFrame, 2> frames{};
  uint8_t tid = 0;
  for (auto _ : state) {
    auto n = dc::encode_message(m, dc::kPriorityHigh, 10, tid++, dc::Wire::kFd, 0, frames);
    benchmark::DoNotOptimize(n);
    benchmark::DoNotOptimize(frames);
  }
  state.SetItemsProcessed(static_cast<int64_t>(state.iterations()));
}

void BM_RawImu_Fd_DecodeOnly(benchmark::State& state) {
  std::array<uint8_t, dc::RawImu::kMaxBytes> buf{};
  const std::size_t n = dc::encode(sample_imu(), buf, dc::Wire::kFd);
  for (auto _ : state) {
    dc::RawImu out;
    auto st = dc::decode(std::span<const uint8_t>(buf.data(), n), dc::Wire::kFd, out);
    benchmark::DoNotOptimize(st);
    benchmark::DoNotOptimize(out);
  }
  state.SetItemsProcessed(static_cast<int64_t>(state.iterations()));
}

void BM_Crc16_64Bytes(benchmark::State& state) {
  std::array<uint8_t, 64> d{};
  for (std::size_t i = 0; i < d.size(); ++i) d[i] = static_cast<uint8_t>(i);
  for (auto _ : state) benchmark::DoNotOptimize(dc::crc16_add(dc::kCrcInit, d));
  state.SetBytesProcessed(static_cast<int64_t>(state.iterations() * d.size()));
}

// ---- bus -----------------------------------------------------------------------------------
std::string bench_bus_name(const char* tag) { return std::string("bench-") + std::to_string(::getpid()) + "-" + tag; }

CanFrame fd_frame(uint32_t id) {
  CanFrame f;
  f.id = id;
  f.fd = true;
  f.len = 64;
  return f;
}

// Per-iteration round-trip times: the mean hides the shape under load, so p50/p99 are
// reported as counters (microseconds).
class Percentiles {
 public:
  void start() { t0_ = std::chrono::steady_clock::now(); }
  void stop() { us_.push_back(std::chrono::duration<double, std::micro>(std::chrono::steady_clock::now() - t0_).count()); }
  void report(benchmark::State& state) {
    if (us_.empty()) return;
    std::sort(us_.begin(), us_.end());
    state.counters["p50_us"] = us_[us_.size() / 2];
    state.counters["p99_us"] = us_[us_.size() * 99 / 100];
  }

 private:
  std::chrono::steady_clock::time_point t0_;
  std::vector<double> us_;
};

bool wait_receive(sc::Bus& bus, CanFrame& f) {
  for (int guard = 0; guard < 1000; ++guard) {
    if (bus.receive(f) == CanStatus::kOk) return true;
    bus.wait_readable(1'000'000);
  }
  return false;
}

// Same thread, no waiting: the cost of the fast path (send + receive, no syscall).
void BM_LocalBus_SendReceive_SameThread(benchmark::State& state) {
  const std::string name = bench_bus_name("same");
  auto a = sc::open_bus("local:" + name);
  auto b = sc::open_bus("local:" + name);
  if (!a || !b) {
    state.SkipWithError("open_bus failed");
    return;
  }
  const CanFrame f = fd_frame(1);
  CanFrame g;
  for (auto _ : state) {
    (*a)->send(f);
    (*b)->receive(g);
    benchmark::DoNotOptimize(g);
  }
  state.SetItemsProcessed(static_cast<int64_t>(state.iterations()));
  sc::unlink_local_bus(name);
}

// Ping-pong between two threads; Arg = spin_us before sleeping on the futex.
void BM_LocalBus_RoundTrip_Threads(benchmark::State& state) {
  const std::string name = bench_bus_name("thr");
  sc::BusOptions o;
  o.spin_us = static_cast<uint32_t>(state.range(0));
  auto a = sc::open_bus("local:" + name, o);
  auto b = sc::open_bus("local:" + name, o);
  if (!a || !b) {
    state.SkipWithError("open_bus failed");
    return;
  }
  std::atomic<bool> stop{false};
  std::thread echo([&] {
    CanFrame f;
    while (!stop.load(std::memory_order_relaxed)) {
      if (!(*b)->wait_readable(100'000)) continue;
      while ((*b)->receive(f) == CanStatus::kOk) (*b)->send(f);
    }
  });
  const CanFrame f = fd_frame(2);
  CanFrame g;
  Percentiles pct;
  for (auto _ : state) {
    pct.start();
    (*a)->send(f);
    if (!wait_receive(**a, g)) state.SkipWithError("no echo");
    pct.stop();
  }
  pct.report(state);
  stop = true;
  echo.join();
  state.SetItemsProcessed(static_cast<int64_t>(state.iterations()));
  sc::unlink_local_bus(name);
}

// Ping-pong with an echo process (fork); Arg = spin_us.
void BM_LocalBus_RoundTrip_Processes(benchmark::State& state) {
  const std::string name = bench_bus_name("proc");
  sc::BusOptions o;
  o.spin_us = static_cast<uint32_t>(state.range(0));
  auto a = sc::open_bus("local:" + name, o);
  if (!a) {
    state.SkipWithError("open_bus failed");
    return;
  }
  int ready[2];
  if (::pipe(ready) != 0) return;
  const pid_t pid = ::fork();
  if (pid == 0) {
    auto b = sc::open_bus("local:" + name, o);
    if (!b) ::_exit(1);
    if (::write(ready[1], "r", 1) != 1) ::_exit(1);
    CanFrame f;
    while (true) {
      if (!(*b)->wait_readable(2'000'000)) ::_exit(0);  // idle: the benchmark is over
      while ((*b)->receive(f) == CanStatus::kOk) {
        if (f.id == 0xDEAD) ::_exit(0);
        (*b)->send(f);
      }
    }
  }
  char c;
  if (::read(ready[0], &c, 1) != 1) state.SkipWithError("echo process did not start");
  const CanFrame f = fd_frame(3);
  CanFrame g;
  Percentiles pct;
  for (auto _ : state) {
    pct.start();
    (*a)->send(f);
    if (!wait_receive(**a, g)) state.SkipWithError("no echo");
    pct.stop();
  }
  pct.report(state);
  (*a)->send(fd_frame(0xDEAD));
  int st = 0;
  ::waitpid(pid, &st, 0);
  ::close(ready[0]);
  ::close(ready[1]);
  state.SetItemsProcessed(static_cast<int64_t>(state.iterations()));
  sc::unlink_local_bus(name);
}

// Baseline: a Unix datagram socketpair round trip with an echo process (one syscall per
// send and per receive, blocking).
void BM_UnixDatagram_RoundTrip_Processes(benchmark::State& state) {
  int sv[2];
  if (::socketpair(AF_UNIX, SOCK_DGRAM, 0, sv) != 0) {
    state.SkipWithError("socketpair failed");
    return;
  }
  const pid_t pid = ::fork();
  if (pid == 0) {
    ::close(sv[0]);
    CanFrame f;
    while (::recv(sv[1], &f, sizeof f, 0) == static_cast<ssize_t>(sizeof f)) {
      if (f.id == 0xDEAD) ::_exit(0);
      if (::send(sv[1], &f, sizeof f, 0) != static_cast<ssize_t>(sizeof f)) ::_exit(1);
    }
    ::_exit(0);
  }
  ::close(sv[1]);
  CanFrame f = fd_frame(4);
  CanFrame g;
  Percentiles pct;
  for (auto _ : state) {
    pct.start();
    if (::send(sv[0], &f, sizeof f, 0) != static_cast<ssize_t>(sizeof f)) state.SkipWithError("send");
    if (::recv(sv[0], &g, sizeof g, 0) != static_cast<ssize_t>(sizeof g)) state.SkipWithError("recv");
    pct.stop();
  }
  pct.report(state);
  f.id = 0xDEAD;
  (void)::send(sv[0], &f, sizeof f, 0);
  int st = 0;
  ::waitpid(pid, &st, 0);
  ::close(sv[0]);
  state.SetItemsProcessed(static_cast<int64_t>(state.iterations()));
}

// Cost of the cheapest syscall (the yardstick for everything below; large under UML).
void BM_Syscall_Getppid(benchmark::State& state) {
  for (auto _ : state) benchmark::DoNotOptimize(::getppid());
  state.SetItemsProcessed(static_cast<int64_t>(state.iterations()));
}

// Round trip of one 64-byte FD frame over kernel SocketCAN (vcan0) with an echo process.
// Skipped where there is no vcan0 (run inside scripts/uml-vcan).
void BM_KernelBus_RoundTrip_Processes(benchmark::State& state) {
  auto a = sc::open_bus("vcan0");
  if (!a) {
    state.SkipWithError(a.error().what());
    return;
  }
  int ready[2];
  if (::pipe(ready) != 0) return;
  const pid_t pid = ::fork();
  if (pid == 0) {
    auto b = sc::open_bus("vcan0");
    if (!b) ::_exit(1);
    if (::write(ready[1], "r", 1) != 1) ::_exit(1);
    CanFrame f;
    while (true) {
      if (!(*b)->wait_readable(2'000'000)) ::_exit(0);
      while ((*b)->receive(f) == CanStatus::kOk) {
        if (f.id == 0xDEAD) ::_exit(0);
        if (f.id == 5) (*b)->send(fd_frame(6));
      }
    }
  }
  char c;
  if (::read(ready[0], &c, 1) != 1) state.SkipWithError("echo process did not start");
  const CanFrame f = fd_frame(5);
  CanFrame g;
  Percentiles pct;
  for (auto _ : state) {
    pct.start();
    (*a)->send(f);
    bool got = false;
    for (int guard = 0; guard < 1000 && !got; ++guard) {
      if (!(*a)->wait_readable(1'000'000)) break;
      while ((*a)->receive(g) == CanStatus::kOk) got |= g.id == 6;
    }
    if (!got) state.SkipWithError("no echo");
    pct.stop();
  }
  pct.report(state);
  (*a)->send(fd_frame(0xDEAD));
  int st = 0;
  ::waitpid(pid, &st, 0);
  ::close(ready[0]);
  ::close(ready[1]);
  state.SetItemsProcessed(static_cast<int64_t>(state.iterations()));
}

}  // namespace

BENCHMARK(BM_RawImu_Classic_EncodeDecode);
BENCHMARK(BM_RawImu_Fd_EncodeDecode);
BENCHMARK(BM_EscRawCommand_Classic_EncodeDecode);
BENCHMARK(BM_EscRawCommand_Fd_EncodeDecode);
BENCHMARK(BM_RawImu_Fd_EncodeOnly);
BENCHMARK(BM_RawImu_Fd_DecodeOnly);
BENCHMARK(BM_Crc16_64Bytes);
BENCHMARK(BM_LocalBus_SendReceive_SameThread);
BENCHMARK(BM_LocalBus_RoundTrip_Threads)->Arg(0)->Arg(20)->Arg(200)->UseRealTime();
BENCHMARK(BM_LocalBus_RoundTrip_Processes)->Arg(0)->Arg(20)->Arg(200)->UseRealTime();
BENCHMARK(BM_UnixDatagram_RoundTrip_Processes)->UseRealTime();
BENCHMARK(BM_Syscall_Getppid);
BENCHMARK(BM_KernelBus_RoundTrip_Processes)->UseRealTime();

BENCHMARK_MAIN();

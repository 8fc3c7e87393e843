// mavlink_bench: cost of the MAVLink codec per frame (pack + frame + CRC; parse byte by byte with
// CRC and zero-extension; the same signed, SHA-256 on both sides), and the sizes that matter on
// a board (parser, signing state, the gcs link with its queue).
//   build/<dir>/bench/mavlink/mavlink_bench --benchmark_min_time=0.3
#include <benchmark/benchmark.h>

#include <cstdio>
#include <vector>

#include "firmware/gcs/gcs.hpp"
#include "firmware/mavlink/mavlink.hpp"

namespace mav = canopy::mavlink;

namespace {

constexpr std::size_t kFramesPerStream = 64;

mav::Attitude attitude() { return mav::Attitude{123456, 0.01f, -0.02f, 1.57f, 0.001f, 0.002f, -0.003f}; }

std::vector<uint8_t> stream(mav::Signer* signer) {
  std::vector<uint8_t> out;
  std::array<uint8_t, mav::kMaxFrameLen> f{};
  for (std::size_t i = 0; i < kFramesPerStream; ++i) {
    const auto n = mav::encode(attitude(), {static_cast<uint8_t>(i), 1, 1}, f, signer);
    out.insert(out.end(), f.begin(), f.begin() + static_cast<std::ptrdiff_t>(*n));
  }
  return out;
}

mav::Signer signer() {
  mav::Signer s;
  s.key.fill(0x5A);
  s.link_id = 1;
  s.timestamp = 1000;
  return s;
}

void BM_EncodeAttitude(benchmark::State& st) {
  std::array<uint8_t, mav::kMaxFrameLen> f{};
  const mav::Attitude a = attitude();
  uint8_t seq = 0;
  for (auto _ : st) {
    auto n = mav::encode(a, {seq++, 1, 1}, f);
    benchmark::DoNotOptimize(n);
    benchmark::ClobberMemory();
  }
  st.SetItemsProcessed(st.iterations());
}
BENCHMARK(BM_EncodeAttitude);

void BM_EncodeAttitudeSigned(benchmark::State& st) {
  std::array<uint8_t, mav::kMaxFrameLen> f{};
  const mav::Attitude a = attitude();
  mav::Signer s = signer();
  for (auto _ : st) {
    auto n = mav::encode(a, {0, 1, 1}, f, &s);
    benchmark::DoNotOptimize(n);
    benchmark::ClobberMemory();
  }
  st.SetItemsProcessed(st.iterations());
}
BENCHMARK(BM_EncodeAttitudeSigned);

// Parses kFramesPerStream ATTITUDE frames byte by byte and decodes each: items = frames.
void BM_ParseAttitude(benchmark::State& st) {
  const std::vector<uint8_t> bytes = stream(nullptr);
  for (auto _ : st) {
    mav::Parser p;
    std::size_t got = 0;
    p.feed(bytes, [&](const mav::Frame& f) {
      mav::Attitude a;
      if (mav::decode(f, a)) ++got;
      benchmark::DoNotOptimize(a);
    });
    if (got != kFramesPerStream) st.SkipWithError("frames lost");
  }
  st.SetItemsProcessed(st.iterations() * static_cast<int64_t>(kFramesPerStream));
  st.SetBytesProcessed(st.iterations() * static_cast<int64_t>(bytes.size()));
}
BENCHMARK(BM_ParseAttitude);

void BM_ParseAttitudeSigned(benchmark::State& st) {
  mav::Signer s = signer();
  const std::vector<uint8_t> bytes = stream(&s);
  for (auto _ : st) {
    mav::Verifier v;
    v.key = s.key;
    mav::Parser p;
    p.set_verifier(&v);
    std::size_t got = 0;
    p.feed(bytes, [&](const mav::Frame&) { ++got; });
    if (got != kFramesPerStream) st.SkipWithError("frames lost");
  }
  st.SetItemsProcessed(st.iterations() * static_cast<int64_t>(kFramesPerStream));
}
BENCHMARK(BM_ParseAttitudeSigned);

// Garbage with no STX: what a wrong-baud serial line costs the parser per byte.
void BM_ParseGarbage(benchmark::State& st) {
  std::vector<uint8_t> bytes(4096);
  for (std::size_t i = 0; i < bytes.size(); ++i) bytes[i] = static_cast<uint8_t>((i * 37) % 0xF0);
  for (auto _ : st) {
    mav::Parser p;
    p.feed(bytes, [](const mav::Frame&) {});
    benchmark::DoNotOptimize(p.stats().garbage_bytes.value);
  }
  st.SetBytesProcessed(st.iterations() * static_cast<int64_t>(bytes.size()));
}
BENCHMARK(BM_ParseGarbage);

}  // namespace

int main(int argc, char** argv) {
  std::printf("sizeof: Parser %zu B, Frame %zu B, Verifier %zu B, Signer %zu B, gcs::Link %zu B "
              "(queue %zu frames)\n",
              sizeof(mav::Parser), sizeof(mav::Frame), sizeof(mav::Verifier), sizeof(mav::Signer),
              sizeof(canopy::gcs::Link), canopy::gcs::kQueueFrames);
  benchmark::Initialize(&argc, argv);
  benchmark::RunSpecifiedBenchmarks();
  benchmark::Shutdown();
  return 0;
}

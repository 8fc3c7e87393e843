// The logger as canopy-fw runs it, for the benchmarks: the synthetic flight's ten topics at the
// default profile, tick() every 1 kHz step, drain() every 20 ticks (a 50 Hz slot) into a sink
// that only counts bytes.
#pragma once

#include <cstdint>
#include <vector>

#include "firmware/ulog/ulog.hpp"
#include "sitl/log/synth_topics.hpp"

namespace canopy::bench {

inline constexpr uint64_t kDrainEveryTicks = 20;
inline constexpr std::size_t kRingBytes = 16384;

class CountingSink final : public ulog::Sink {
 public:
  Status<ulog::Error> write(std::span<const uint8_t> b) override {
    bytes += b.size();
    return {};
  }
  uint64_t bytes = 0;
};

struct LoggerRig {
  sitl::log::SynthFlight flight;
  std::vector<uint8_t> ring = std::vector<uint8_t>(kRingBytes);
  ulog::Logger logger;
  CountingSink sink;
  uint64_t tick = 0;
  uint64_t start_bytes = 0;

  LoggerRig() {
    (void)logger.init(ring);
    for (const auto& t : sitl::log::topics(flight)) (void)logger.add_from_profile(*t.desc, t.latest);
    (void)logger.start(1'000'000, sink);
    start_bytes = sink.bytes;
  }
  uint64_t now() const { return 1'000'000 + tick * 1000; }
  void step_only() {
    flight.step(tick, now());
    ++tick;
  }
  void step_and_log() {
    flight.step(tick, now());
    logger.tick(now());
    if (tick % kDrainEveryTicks == kDrainEveryTicks - 1) logger.drain(now());
    ++tick;
  }
};

}  // namespace canopy::bench

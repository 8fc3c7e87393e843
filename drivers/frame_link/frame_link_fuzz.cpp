// libFuzzer target for frame_link::Receiver (not part of the CMake build). The input is a
// script: each op byte chooses feeding the next bytes, letting time pass, a take()/release(),
// a lost-bytes note, or a well-formed frame from the sender (so the fuzzer reaches the payload
// and sequence paths that the CRC would otherwise guard). Traps when the receiver breaks its
// contract: a frame of another size, a stale frame handed over, a sequence that does not rise
// within one fresh period, a wrong stale() answer, or more unread/discarded than accepted.
//   clang++ -std=c++20 -g -O1 -fsanitize=fuzzer,address,undefined -I. \
//     drivers/frame_link/frame_link_fuzz.cpp drivers/frame_link/frame_link.cpp \
//     firmware/base/assert_host.cpp -o frame_link_fuzz && ./frame_link_fuzz -max_total_time=60
#include <cstddef>
#include <cstdint>

#include "drivers/frame_link/frame_link.hpp"

namespace {
namespace fl = canopy::frame_link;

constexpr uint64_t kMaxStepUs = 4096;
constexpr std::size_t kMaxFeed = 512;

void check(bool ok) {
  if (!ok) __builtin_trap();
}

uint8_t g_frame[fl::kMaxFrameBytes];
uint8_t g_pixels[fl::kMaxPayloadBytes];
fl::Receiver g_rx;
}  // namespace

extern "C" int LLVMFuzzerTestOneInput(const uint8_t* data, std::size_t size) {
  fl::Config config;
  config.width = 8;   // small frames, so the sender op and byte-wise feeds mix quickly
  config.height = 4;
  config.stale_after_us = 20'000;
  config.byte_gap_us = 2'000;
  if (!g_rx.configure(config)) __builtin_trap();
  uint64_t now = 1;
  uint32_t next_seq = 1;
  bool have_taken = false;
  uint32_t last_taken_seq = 0;
  uint64_t last_taken_received_us = 0;
  std::size_t i = 0;
  while (i < size) {   // every op consumes at least its op byte
    const uint8_t op = data[i++];
    switch (op & 7u) {
      case 0:
      case 1: {   // raw bytes
        std::size_t n = (op >> 3) + 1u;
        if (n > size - i) n = size - i;
        if (n > kMaxFeed) n = kMaxFeed;
        g_rx.feed({data + i, n}, now);
        i += n;
        break;
      }
      case 2:     // time passes
        now += (uint64_t{op} << 4) % kMaxStepUs + 1;
        g_rx.poll(now);
        break;
      case 3: {   // a good frame, possibly cut short
        for (std::size_t p = 0; p < fl::payload_bytes(config.width, config.height); ++p) {
          g_pixels[p] = static_cast<uint8_t>(p * 13u + next_seq);
        }
        const uint32_t seq = (op & 0x80u) ? next_seq - 1u : next_seq++;   // sometimes a repeat
        const auto n = fl::encode({seq, now, config.width, config.height},
                                  {g_pixels, fl::payload_bytes(config.width, config.height)}, g_frame);
        check(n.has_value());
        const std::size_t cut = (op & 0x40u) ? *n / 2 : *n;
        g_rx.feed({g_frame, cut}, now);
        break;
      }
      case 4: {   // the reader
        fl::Frame f;
        if (g_rx.take(now, f)) {
          check(f.bgr != nullptr && f.width == config.width && f.height == config.height);
          check(f.received_us <= now && now - f.received_us <= config.stale_after_us);
          // The sequence history only restarts after stale_after_us without an accepted frame.
          if (have_taken && f.received_us - last_taken_received_us <= config.stale_after_us) {
            check(f.sequence > last_taken_seq);
          }
          have_taken = true;
          last_taken_seq = f.sequence;
          last_taken_received_us = f.received_us;
        }
        break;
      }
      case 5:
        g_rx.release();
        break;
      case 6:
        g_rx.note_lost_bytes();
        break;
      default: {
        const uint64_t last = g_rx.last_accepted_us();   // 0: none since configure()
        check(g_rx.stale(now) == (last == 0 || now - last > config.stale_after_us));
        break;
      }
    }
  }
  const fl::Counters& c = g_rx.counters();
  check(c.unread.value + c.stale_discards.value <= c.accepted.value);
  return 0;
}

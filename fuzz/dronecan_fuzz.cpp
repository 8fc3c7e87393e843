// DroneCAN: a stream of frames into the reassembler (every completed transfer decoded by its
// type), and the raw bytes into every decoder directly, classic and FD.
// Input: records of [id u32][flags u8: bit0 FD, bits 1..7 length][data ...][time step u8].
#include "firmware/dronecan/dronecan.hpp"
#include "fuzz/fuzz.hpp"

namespace dc = canopy::dronecan;

namespace {

template <typename M>
void decode_raw(std::span<const uint8_t> payload) {
  M m;
  (void)dc::decode(payload, dc::Wire::kClassic, m);
  (void)dc::decode(payload, dc::Wire::kFd, m);
}

}  // namespace

extern "C" int LLVMFuzzerTestOneInput(const uint8_t* data, std::size_t size) {
  canopy::fuzz::Bytes in(data, size);
  const std::span<const uint8_t> all(data, size);
  decode_raw<dc::RawImu>(all);
  decode_raw<dc::MagneticFieldStrength2>(all);
  decode_raw<dc::EscRawCommand>(all);
  decode_raw<dc::EscStatus>(all);
  decode_raw<dc::NodeStatus>(all);
  decode_raw<dc::RangeMeasurement>(all);
  decode_raw<dc::FlowMeasurement>(all);
  decode_raw<dc::RcInput>(all);
  decode_raw<dc::BatteryInfo>(all);

  static dc::Reassembler rx;   // state carried across inputs too, like a long-lived node
  rx.reset();
  uint64_t now_us = 0;
  for (int frames = 0; frames < 256 && !in.empty(); ++frames) {
    canopy::hal::CanFrame f;
    f.id = in.u32() & 0x1FFFFFFFu;
    const uint8_t flags = in.u8();
    f.fd = (flags & 1u) != 0;
    const std::size_t len = flags >> 1;
    const std::size_t max = f.fd ? canopy::hal::kCanFdMaxData : canopy::hal::kCanClassicMaxData;
    const std::span<const uint8_t> body = in.take(len < max ? len : max);
    f.len = static_cast<uint8_t>(body.size());
    std::memcpy(f.data.data(), body.data(), body.size());
    now_us += static_cast<uint64_t>(in.u8()) * 1000u;   // up to 255 ms between frames: timeouts
    f.timestamp_us = now_us;
    dc::Transfer t;
    if (rx.accept(f, now_us, t) == dc::RxResult::kComplete) {
      dc::AnyMessage m;
      (void)dc::decode_any(t, m);
    }
    rx.expire(now_us);
  }
  return 0;
}

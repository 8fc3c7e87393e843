// MAVLink: the v1/v2 parser on any byte stream (resync, CRC, lengths, flags, signing with a
// verifier that does or does not take unsigned frames), every accepted frame unpacked into its
// message; then the input read as (message, payload) records, each packed into a frame, parsed
// back and checked to round-trip: the parser must accept exactly that frame, with the payload
// the packer wrote.
#include <algorithm>
#include <array>

#include "firmware/mavlink/mavlink.hpp"
#include "fuzz/fuzz.hpp"

namespace mav = canopy::mavlink;

namespace {

// Larger than any message struct Canopy knows (checked below).
constexpr std::size_t kScratchBytes = 1024;
alignas(16) std::array<uint8_t, kScratchBytes> g_msg;
alignas(16) std::array<uint8_t, kScratchBytes> g_msg_back;

void unpack_checked(const mav::Frame& f, std::array<uint8_t, kScratchBytes>& into) {
  if (f.info == nullptr || f.info->id != f.msgid || f.len > f.info->max_len) __builtin_trap();
  if (f.info->struct_size > kScratchBytes) __builtin_trap();
  mav::unpack_payload(*f.info, f.payload, into.data());
}

}  // namespace

extern "C" int LLVMFuzzerTestOneInput(const uint8_t* data, std::size_t size) {
  canopy::fuzz::Bytes in(data, size);
  const uint8_t mode = in.u8();

  // 1. The raw stream, through a parser with or without a verifier.
  mav::Verifier verifier{};
  verifier.accept_unsigned = (mode & 2) != 0;
  for (std::size_t i = 0; i < verifier.key.size(); ++i) verifier.key[i] = static_cast<uint8_t>(i);
  mav::Parser raw;
  if ((mode & 1) != 0) raw.set_verifier(&verifier);
  const std::span<const uint8_t> stream(data, size);
  raw.feed(stream, [](const mav::Frame& f) { unpack_checked(f, g_msg); });
  raw.flush([](const mav::Frame& f) { unpack_checked(f, g_msg); });

  // 2. Records: [message index][payload length][payload bytes], packed, parsed back, compared.
  const auto known = mav::known_messages();
  if (known.empty()) __builtin_trap();
  uint8_t seq = 0;
  while (!in.empty()) {
    const mav::MessageInfo& info = *known[in.u8() % known.size()];
    const std::span<const uint8_t> bytes = in.take(in.u8());
    std::array<uint8_t, mav::kMaxPayloadLen> payload{};
    std::copy_n(bytes.begin(), std::min<std::size_t>(bytes.size(), info.max_len), payload.begin());
    g_msg.fill(0);
    mav::unpack_payload(info, payload, g_msg.data());

    std::array<uint8_t, mav::kMaxFrameLen> frame{};
    const auto n = mav::encode_frame(info, g_msg.data(), {seq++, 1, 1}, frame);
    if (!n) __builtin_trap();   // kMaxFrameLen always suffices

    mav::Parser back;
    int frames = 0;
    back.feed(std::span<const uint8_t>(frame.data(), *n), [&](const mav::Frame& f) {
      ++frames;
      if (f.msgid != info.id) __builtin_trap();
      g_msg_back.fill(0);
      unpack_checked(f, g_msg_back);
    });
    back.flush();
    if (frames != 1) __builtin_trap();
    std::array<uint8_t, mav::kMaxPayloadLen> a{}, b{};
    mav::pack_payload(info, g_msg.data(), a);
    mav::pack_payload(info, g_msg_back.data(), b);
    if (!std::equal(a.begin(), a.begin() + info.max_len, b.begin())) __builtin_trap();
  }
  return 0;
}

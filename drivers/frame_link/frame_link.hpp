// frame_link: camera frames from a co-processor over a byte link (the F405 has no camera
// interface). Owns the wire format (docs/boards.md, "Camera co-processor link"), the sender's
// encoder and the board-side Receiver: a byte-fed parser that resynchronises on the magic,
// two fixed frame buffers (the reader holds one complete frame while the next arrives), a
// saturating counter per refusal reason and a staleness query. Never allocates, never blocks,
// every loop is bounded by its input or by kHeaderBytes. Not for interrupts: a peripheral
// driver collects bytes in its interrupt and feeds them from the main loop.
#pragma once

#include <array>
#include <cstddef>
#include <cstdint>
#include <span>

#include "firmware/base/base.hpp"

namespace canopy::frame_link {

// ---- wire format (all little-endian) -------------------------------------------------------
inline constexpr std::array<uint8_t, 4> kMagic = {'C', 'F', 'R', 'M'};   // no self-overlap
inline constexpr uint8_t kVersion = 1;
inline constexpr uint8_t kFormatBgr888 = 1;       // HWC, B G R, top row first
inline constexpr std::size_t kBytesPerPixel = 3;
inline constexpr std::size_t kHeaderBytes = 32;
namespace offset {                                // byte offsets inside the header
inline constexpr std::size_t kMagic = 0, kVersion = 4, kFormat = 5, kWidth = 6, kHeight = 8,
                             kReserved = 10, kSequence = 12, kCaptureUs = 16, kPayloadBytes = 24,
                             kCrc = 28;
}  // namespace offset
// The CRC-32 (IEEE 802.3: reflected polynomial 0xEDB88320, init and final xor 0xFFFFFFFF)
// covers header bytes [0, offset::kCrc) followed by the payload.
inline constexpr uint32_t kCrcPolyReflected = 0xEDB88320u;
inline constexpr uint32_t kCrcInit = 0xFFFFFFFFu;
inline constexpr uint32_t kCrcXorOut = 0xFFFFFFFFu;

// Frame buffers are sized for the f405 network's input (nn/model kPresetF405: 64x64 BGR).
inline constexpr uint16_t kMaxWidth = 64;
inline constexpr uint16_t kMaxHeight = 64;
inline constexpr std::size_t kMaxPayloadBytes = std::size_t{kMaxWidth} * kMaxHeight * kBytesPerPixel;
inline constexpr std::size_t kMaxFrameBytes = kHeaderBytes + kMaxPayloadBytes;

constexpr std::size_t payload_bytes(uint16_t width, uint16_t height) {
  return std::size_t{width} * height * kBytesPerPixel;
}
constexpr std::size_t frame_bytes(uint16_t width, uint16_t height) {
  return kHeaderBytes + payload_bytes(width, height);
}

// CRC-32 as above, incrementally: crc32_update(kCrcInit, a) then (.., b), final ^ kCrcXorOut.
uint32_t crc32_update(uint32_t crc, std::span<const uint8_t> bytes);
uint32_t crc32(std::span<const uint8_t> bytes);

// ---- sender (the co-processor; the simulator plays it in HIL) ------------------------------
struct FrameInfo {
  uint32_t sequence = 0;       // strictly increasing per frame sent
  uint64_t capture_us = 0;     // capture time in the board's clock
  uint16_t width = kMaxWidth;
  uint16_t height = kMaxHeight;
};
enum class EncodeError : uint8_t {
  kBadSize,        // width or height 0, or bgr.size() != width * height * 3
  kOutputTooSmall, // out shorter than frame_bytes(width, height)
};
const char* to_string(EncodeError e);

// Packs one BGR frame into out (header + payload). Returns the bytes written.
Expected<std::size_t, EncodeError> encode(const FrameInfo& info, std::span<const uint8_t> bgr,
                                          std::span<uint8_t> out);

// ---- receiver (the board) ------------------------------------------------------------------
// Why a frame (or what looked like one) was refused. Each has its own counter.
enum class Drop : uint8_t {
  kBadCrc,        // CRC-32 over header and payload differs
  kBadSize,       // width/height/payload length other than configured
  kBadFormat,     // pixel format other than BGR888
  kBadVersion,    // version other than kVersion, or a reserved field set
  kOutOfOrder,    // sequence not above the last accepted one (repeated or older)
  kTruncated,     // no byte for byte_gap_us inside a frame (the sender stopped)
  kOverrun,       // a frame arrived while both buffers were busy (one held, one unread)
  kLostBytes,     // the peripheral lost bytes inside the frame (hardware overrun, ring full)
};
inline constexpr std::size_t kDropCount = 8;
const char* to_string(Drop d);

struct Counters {
  SaturatingCounter accepted;          // complete frames made available to the reader
  SaturatingCounter missed;            // sequence numbers skipped between accepted frames
  SaturatingCounter unread;            // accepted frames replaced by a newer one before take()
  SaturatingCounter stale_discards;    // unread frames discarded because they went stale
  std::array<SaturatingCounter, kDropCount> dropped{};   // by Drop
  uint32_t drops(Drop d) const { return dropped[static_cast<std::size_t>(d)].value; }
};

struct Config {
  uint16_t width = kMaxWidth;
  uint16_t height = kMaxHeight;
  uint64_t stale_after_us = 500'000;   // no accepted frame for this long -> stale()
  uint64_t byte_gap_us = 5'000;        // silence inside a frame this long -> kTruncated
};
enum class ConfigError : uint8_t {
  kBadSize,   // width or height 0 or above kMaxWidth / kMaxHeight
  kBadTime,   // stale_after_us or byte_gap_us 0
};
const char* to_string(ConfigError e);

// A complete frame handed to the reader; valid until the next take() or release().
struct Frame {
  const uint8_t* bgr = nullptr;
  uint16_t width = 0;
  uint16_t height = 0;
  uint32_t sequence = 0;
  uint64_t capture_us = 0;    // from the header (board clock domain)
  uint64_t received_us = 0;   // board time at which its last byte was fed
};

// Call order: configure() once, then feed()/poll()/note_lost_bytes() as bytes come and
// take()/release()/stale() from the reader, all from one context. Cost: feed() is O(bytes)
// (a CRC update and a copy per payload byte); a header failure rescans at most kHeaderBytes.
class Receiver {
 public:
  // Validates and applies the configuration; resets the parser, buffers and sequence history
  // (counters are kept). On error nothing changes.
  Status<ConfigError> configure(const Config& config);

  // Bytes received by now_us, in order, in any split (one byte, a DMA burst, a whole frame).
  // Ignored before a successful configure().
  void feed(std::span<const uint8_t> bytes, uint64_t now_us);
  // Call when time passes (e.g. a poll that found no bytes): drops a frame that got no byte
  // for more than byte_gap_us (kTruncated). feed() itself never times out: bytes that waited
  // in a peripheral's buffer are not a gap on the wire.
  void poll(uint64_t now_us);
  // The peripheral lost bytes between the last feed() and the next: the frame in progress
  // (if any) is dropped as kLostBytes and the parser hunts for the next magic.
  void note_lost_bytes();

  // Releases the frame taken before, then hands over the newest complete unread frame.
  // False when there is none, or when it went stale (older than stale_after_us at now_us;
  // discarded and counted). Never returns a frame twice.
  bool take(uint64_t now_us, Frame& out);
  // Gives the taken frame's buffer back early (optional; take() does it too).
  void release();

  // True when no frame was accepted in the last stale_after_us (or none ever was): the
  // caller's guidance holds. After a stale period the sequence history restarts, so a
  // co-processor that rebooted is accepted again.
  bool stale(uint64_t now_us) const;
  uint64_t last_accepted_us() const { return last_accept_us_; }   // 0: none yet

  const Counters& counters() const { return counters_; }
  const Config& config() const { return config_; }

 private:
  // Every member starts at zero, so a static Receiver lives in .bss (not 24 KB of .data).
  enum class State : uint8_t { kHunt = 0, kHeader, kPayload };
  static constexpr uint8_t kNone = 0;   // no buffer; buffers are numbered 1..kBuffers
  static constexpr uint8_t kBuffers = 2;

  void drop(Drop d);
  void header_complete();
  void payload_complete(uint64_t now_us);
  void rescan_header();
  void restart_hunt();

  Config config_{0, 0, 0, 0};    // configure() first
  std::size_t expected_payload_ = 0;
  State state_ = State::kHunt;
  std::size_t magic_matched_ = 0;
  std::array<uint8_t, kHeaderBytes> header_{};
  std::size_t header_n_ = 0;
  std::size_t payload_n_ = 0;
  uint32_t crc_ = 0;
  uint32_t frame_crc_ = 0;
  uint8_t fill_ = kNone;                    // buffer being filled; kNone: skipping (overrun)
  uint64_t last_byte_us_ = 0;

  struct Slot {
    std::array<uint8_t, kMaxPayloadBytes> bgr;
    uint32_t sequence;
    uint64_t capture_us;
    uint64_t received_us;
  };
  std::array<Slot, kBuffers> slots_{};
  Slot& slot(uint8_t b) { return slots_[b - 1u]; }
  uint8_t ready_ = kNone;                   // complete, not taken yet
  uint8_t held_ = kNone;                    // taken by the reader

  bool have_sequence_ = false;
  uint32_t last_sequence_ = 0;
  uint32_t pending_sequence_ = 0;
  uint64_t pending_capture_us_ = 0;
  uint64_t last_accept_us_ = 0;
  bool ever_accepted_ = false;
  Counters counters_{};
};

}  // namespace canopy::frame_link

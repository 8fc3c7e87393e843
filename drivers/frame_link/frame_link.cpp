#include "drivers/frame_link/frame_link.hpp"

#include <algorithm>
#include <cstring>

namespace canopy::frame_link {
namespace {

constexpr std::array<uint32_t, 256> make_crc_table() {
  std::array<uint32_t, 256> t{};
  for (uint32_t i = 0; i < t.size(); ++i) {
    uint32_t c = i;
    for (int bit = 0; bit < 8; ++bit) c = (c & 1u) ? (c >> 1) ^ kCrcPolyReflected : c >> 1;
    t[i] = c;
  }
  return t;
}
constexpr std::array<uint32_t, 256> kCrcTable = make_crc_table();

uint16_t get16(const uint8_t* p) { return static_cast<uint16_t>(p[0] | (p[1] << 8)); }
uint32_t get32(const uint8_t* p) {
  return uint32_t{p[0]} | (uint32_t{p[1]} << 8) | (uint32_t{p[2]} << 16) | (uint32_t{p[3]} << 24);
}
uint64_t get64(const uint8_t* p) { return uint64_t{get32(p)} | (uint64_t{get32(p + 4)} << 32); }
void put16(uint8_t* p, uint16_t v) {
  p[0] = static_cast<uint8_t>(v);
  p[1] = static_cast<uint8_t>(v >> 8);
}
void put32(uint8_t* p, uint32_t v) {
  for (int i = 0; i < 4; ++i) p[i] = static_cast<uint8_t>(v >> (8 * i));
}
void put64(uint8_t* p, uint64_t v) {
  put32(p, static_cast<uint32_t>(v));
  put32(p + 4, static_cast<uint32_t>(v >> 32));
}

}  // namespace

uint32_t crc32_update(uint32_t crc, std::span<const uint8_t> bytes) {
  for (uint8_t b : bytes) crc = kCrcTable[(crc ^ b) & 0xFFu] ^ (crc >> 8);
  return crc;
}

uint32_t crc32(std::span<const uint8_t> bytes) { return crc32_update(kCrcInit, bytes) ^ kCrcXorOut; }

const char* to_string(EncodeError e) {
  switch (e) {
    case EncodeError::kBadSize: return "frame size does not match width x height x 3";
    case EncodeError::kOutputTooSmall: return "output buffer smaller than the frame";
  }
  return "?";
}

const char* to_string(Drop d) {
  switch (d) {
    case Drop::kBadCrc: return "bad_crc";
    case Drop::kBadSize: return "bad_size";
    case Drop::kBadFormat: return "bad_format";
    case Drop::kBadVersion: return "bad_version";
    case Drop::kOutOfOrder: return "out_of_order";
    case Drop::kTruncated: return "truncated";
    case Drop::kOverrun: return "overrun";
    case Drop::kLostBytes: return "lost_bytes";
  }
  return "?";
}

const char* to_string(ConfigError e) {
  switch (e) {
    case ConfigError::kBadSize: return "frame size 0 or above the 64x64 buffers";
    case ConfigError::kBadTime: return "stale_after_us and byte_gap_us must be > 0";
  }
  return "?";
}

Expected<std::size_t, EncodeError> encode(const FrameInfo& info, std::span<const uint8_t> bgr,
                                          std::span<uint8_t> out) {
  if (info.width == 0 || info.height == 0) return unexpected(EncodeError::kBadSize);
  const std::size_t payload = payload_bytes(info.width, info.height);
  if (bgr.size() != payload) return unexpected(EncodeError::kBadSize);
  const std::size_t total = kHeaderBytes + payload;
  if (out.size() < total) return unexpected(EncodeError::kOutputTooSmall);
  uint8_t* h = out.data();
  std::copy(kMagic.begin(), kMagic.end(), h + offset::kMagic);
  h[offset::kVersion] = kVersion;
  h[offset::kFormat] = kFormatBgr888;
  put16(h + offset::kWidth, info.width);
  put16(h + offset::kHeight, info.height);
  put16(h + offset::kReserved, 0);
  put32(h + offset::kSequence, info.sequence);
  put64(h + offset::kCaptureUs, info.capture_us);
  put32(h + offset::kPayloadBytes, static_cast<uint32_t>(payload));
  std::memcpy(h + kHeaderBytes, bgr.data(), payload);
  uint32_t crc = crc32_update(kCrcInit, std::span<const uint8_t>(h, offset::kCrc));
  crc = crc32_update(crc, bgr) ^ kCrcXorOut;
  put32(h + offset::kCrc, crc);
  return total;
}

// ---- Receiver ------------------------------------------------------------------------------

Status<ConfigError> Receiver::configure(const Config& config) {
  if (config.width == 0 || config.height == 0 || config.width > kMaxWidth ||
      config.height > kMaxHeight) {
    return unexpected(ConfigError::kBadSize);
  }
  if (config.stale_after_us == 0 || config.byte_gap_us == 0) return unexpected(ConfigError::kBadTime);
  config_ = config;
  expected_payload_ = payload_bytes(config.width, config.height);
  restart_hunt();
  ready_ = kNone;
  held_ = kNone;
  have_sequence_ = false;
  ever_accepted_ = false;
  last_accept_us_ = 0;
  return {};
}

void Receiver::drop(Drop d) { counters_.dropped[static_cast<std::size_t>(d)].bump(); }

void Receiver::restart_hunt() {
  state_ = State::kHunt;
  magic_matched_ = 0;
  header_n_ = 0;
  payload_n_ = 0;
  fill_ = kNone;
}

void Receiver::note_lost_bytes() {
  if (state_ != State::kHunt || magic_matched_ != 0) {
    if (state_ != State::kHunt) drop(Drop::kLostBytes);
    restart_hunt();
  }
}

void Receiver::poll(uint64_t now_us) {
  if (state_ != State::kHunt && now_us - last_byte_us_ > config_.byte_gap_us) {
    drop(Drop::kTruncated);
    restart_hunt();
  }
}

void Receiver::feed(std::span<const uint8_t> bytes, uint64_t now_us) {
  if (bytes.empty() || expected_payload_ == 0) return;   // nothing, or not configured
  last_byte_us_ = now_us;
  std::size_t i = 0;
  while (i < bytes.size()) {   // every branch consumes at least one byte
    switch (state_) {
      case State::kHunt: {
        const uint8_t b = bytes[i++];
        if (b == kMagic[magic_matched_]) {
          ++magic_matched_;
        } else {
          magic_matched_ = (b == kMagic[0]) ? 1 : 0;   // kMagic has no self-overlap
        }
        if (magic_matched_ == kMagic.size()) {
          std::copy(kMagic.begin(), kMagic.end(), header_.begin());
          header_n_ = kMagic.size();
          magic_matched_ = 0;
          state_ = State::kHeader;
        }
        break;
      }
      case State::kHeader: {
        const std::size_t n = std::min(kHeaderBytes - header_n_, bytes.size() - i);
        std::copy_n(bytes.begin() + static_cast<std::ptrdiff_t>(i), n,
                    header_.begin() + static_cast<std::ptrdiff_t>(header_n_));
        header_n_ += n;
        i += n;
        if (header_n_ == kHeaderBytes) header_complete();
        break;
      }
      case State::kPayload: {
        const std::size_t n = std::min(expected_payload_ - payload_n_, bytes.size() - i);
        const std::span<const uint8_t> run = bytes.subspan(i, n);
        if (fill_ != kNone) {
          std::copy(run.begin(), run.end(), slot(fill_).bgr.begin() + static_cast<std::ptrdiff_t>(payload_n_));
          crc_ = crc32_update(crc_, run);
        }
        payload_n_ += n;
        i += n;
        if (payload_n_ == expected_payload_) payload_complete(now_us);
        break;
      }
    }
  }
}

void Receiver::header_complete() {
  const uint8_t* h = header_.data();
  if (h[offset::kVersion] != kVersion || get16(h + offset::kReserved) != 0) {
    drop(Drop::kBadVersion);
    rescan_header();
    return;
  }
  if (h[offset::kFormat] != kFormatBgr888) {
    drop(Drop::kBadFormat);
    rescan_header();
    return;
  }
  if (get16(h + offset::kWidth) != config_.width || get16(h + offset::kHeight) != config_.height ||
      get32(h + offset::kPayloadBytes) != expected_payload_) {
    drop(Drop::kBadSize);
    rescan_header();
    return;
  }
  pending_sequence_ = get32(h + offset::kSequence);
  pending_capture_us_ = get64(h + offset::kCaptureUs);
  frame_crc_ = get32(h + offset::kCrc);
  crc_ = crc32_update(kCrcInit, std::span<const uint8_t>(h, offset::kCrc));
  payload_n_ = 0;
  // A free buffer: neither held by the reader nor holding the unread frame.
  fill_ = kNone;
  for (uint8_t b = 1; b <= kBuffers; ++b) {
    if (b != held_ && b != ready_) {
      fill_ = b;
      break;
    }
  }
  if (fill_ == kNone) drop(Drop::kOverrun);   // its payload is skipped, not buffered
  state_ = State::kPayload;
}

// A complete header was refused: the real magic may start inside it. Resume at the first
// later position whose bytes are a (possibly partial) magic; bounded by kHeaderBytes.
void Receiver::rescan_header() {
  for (std::size_t p = 1; p < kHeaderBytes; ++p) {
    const std::size_t n = std::min(kMagic.size(), kHeaderBytes - p);
    if (!std::equal(header_.begin() + static_cast<std::ptrdiff_t>(p),
                    header_.begin() + static_cast<std::ptrdiff_t>(p + n), kMagic.begin())) {
      continue;
    }
    if (n == kMagic.size()) {
      std::copy(header_.begin() + static_cast<std::ptrdiff_t>(p), header_.end(), header_.begin());
      header_n_ = kHeaderBytes - p;
      state_ = State::kHeader;
    } else {
      restart_hunt();
      magic_matched_ = n;
    }
    return;
  }
  restart_hunt();
}

void Receiver::payload_complete(uint64_t now_us) {
  const uint8_t filled = fill_;
  restart_hunt();
  if (filled == kNone) return;   // overrun: already counted
  if ((crc_ ^ kCrcXorOut) != frame_crc_) {
    drop(Drop::kBadCrc);
    return;
  }
  if (stale(now_us)) have_sequence_ = false;   // a quiet link restarts the sequence history
  if (have_sequence_ && pending_sequence_ <= last_sequence_) {
    drop(Drop::kOutOfOrder);
    return;
  }
  if (have_sequence_) {
    const uint32_t gap = pending_sequence_ - last_sequence_ - 1;
    counters_.missed.value = (counters_.missed.value > UINT32_MAX - gap)
                                 ? UINT32_MAX
                                 : counters_.missed.value + gap;
  }
  have_sequence_ = true;
  last_sequence_ = pending_sequence_;
  Slot& s = slot(filled);
  s.sequence = pending_sequence_;
  s.capture_us = pending_capture_us_;
  s.received_us = now_us;
  if (ready_ != kNone) counters_.unread.bump();   // replaced before the reader took it
  ready_ = filled;
  ever_accepted_ = true;
  last_accept_us_ = now_us;
  counters_.accepted.bump();
}

bool Receiver::take(uint64_t now_us, Frame& out) {
  release();
  if (ready_ == kNone) return false;
  const Slot& s = slot(ready_);
  if (now_us - s.received_us > config_.stale_after_us) {
    ready_ = kNone;
    counters_.stale_discards.bump();
    return false;
  }
  held_ = ready_;
  ready_ = kNone;
  out.bgr = s.bgr.data();
  out.width = config_.width;
  out.height = config_.height;
  out.sequence = s.sequence;
  out.capture_us = s.capture_us;
  out.received_us = s.received_us;
  return true;
}

void Receiver::release() { held_ = kNone; }

bool Receiver::stale(uint64_t now_us) const {
  return !ever_accepted_ || now_us - last_accept_us_ > config_.stale_after_us;
}

}  // namespace canopy::frame_link

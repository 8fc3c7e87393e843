// dronecan codec implementation. See dronecan.hpp for the contract.
#include "firmware/dronecan/dronecan.hpp"

#include <algorithm>
#include <bit>
#include <cstring>

namespace canopy::dronecan {
namespace {

constexpr uint32_t kPriorityShift = 24;
constexpr uint32_t kDataTypeShift = 8;
constexpr uint32_t kServiceBit = 1u << 7;
constexpr uint32_t kRequestBit = 1u << 15;
constexpr uint32_t kServiceTypeShift = 16;
constexpr uint32_t kDestinationShift = 8;
constexpr uint32_t kNodeMask = 0x7F;
constexpr uint32_t kPriorityMask = 0x1F;
constexpr uint32_t kMessageTypeMask = 0xFFFF;
constexpr uint32_t kServiceTypeMask = 0xFF;
constexpr uint16_t kCrcPoly = 0x1021;
constexpr unsigned kBitsPerByte = 8;
constexpr std::size_t kSignatureBytes = 8;

constexpr std::array<uint16_t, 256> make_crc_table() {
  std::array<uint16_t, 256> t{};
  for (unsigned i = 0; i < 256; ++i) {
    uint16_t c = static_cast<uint16_t>(i << 8);
    for (unsigned b = 0; b < kBitsPerByte; ++b) {
      c = (c & 0x8000u) ? static_cast<uint16_t>((c << 1) ^ kCrcPoly) : static_cast<uint16_t>(c << 1);
    }
    t[i] = c;
  }
  return t;
}
constexpr std::array<uint16_t, 256> kCrcTable = make_crc_table();

// Valid CAN FD data lengths, ascending.
constexpr std::array<uint8_t, 16> kFdLengths = {0, 1, 2, 3, 4, 5, 6, 7, 8, 12, 16, 20, 24, 32, 48, 64};

// Half-precision layout.
constexpr uint32_t kF32ExpMask = 0xFF;
constexpr int kF32Bias = 127;
constexpr int kF16Bias = 15;
constexpr int kF16MaxExp = 31;
constexpr uint16_t kF16Inf = 0x7C00;
constexpr uint16_t kF16MaxFinite = 0x7BFF;  // 65504
constexpr float kF16MaxValue = 65504.0f;
constexpr unsigned kMantissaDrop = 13;      // 23 - 10 mantissa bits

// Unsigned n-bit saturation (DSDL saturated cast mode).
uint64_t sat_u(uint64_t v, unsigned bits) {
  const uint64_t max = (bits >= 64) ? ~0ULL : ((1ULL << bits) - 1);
  return v > max ? max : v;
}
int64_t sat_i(int64_t v, unsigned bits) {
  const int64_t max = (int64_t{1} << (bits - 1)) - 1;
  const int64_t min = -(int64_t{1} << (bits - 1));
  return v < min ? min : (v > max ? max : v);
}

// Bits needed for a dynamic array length prefix: ceil(log2(max + 1)).
constexpr unsigned length_prefix_bits(std::size_t max) {
  unsigned b = 0;
  while ((std::size_t{1} << b) < max + 1) ++b;
  return b;
}

// Shared tail of every decoder: all bits read, no extra bytes (classic) or only zero FD padding.
Status<DecodeError> finish(const BitReader& r, std::span<const uint8_t> in, Wire wire,
                           const char* name) {
  if (r.underflow()) return unexpected(DecodeError{DecodeErrorCode::kTooShort, name, in.size()});
  const std::size_t used = (r.bit_count() + 7) / 8;
  const std::size_t extra = in.size() - used;
  if (extra == 0) return {};
  if (wire == Wire::kClassic || extra > kMaxFdPadding) {
    return unexpected(DecodeError{DecodeErrorCode::kTooLong, name, in.size()});
  }
  for (std::size_t i = used; i < in.size(); ++i) {
    if (in[i] != 0) return unexpected(DecodeError{DecodeErrorCode::kNonZeroPadding, name, in.size()});
  }
  return {};
}

// Length of a trailing dynamic array: TAO (classic) infers it from what is left; FD reads the
// prefix. Returns false with `err` set when the count is impossible.
bool read_array_len(BitReader& r, std::span<const uint8_t> in, Wire wire, std::size_t max,
                    unsigned elem_bits, const char* name, std::size_t& n, DecodeError& err) {
  if (r.underflow()) {
    err = DecodeError{DecodeErrorCode::kTooShort, name, in.size()};
    return false;
  }
  if (wire == Wire::kFd) {
    n = static_cast<std::size_t>(r.get_uint(length_prefix_bits(max)));
    if (r.underflow()) {
      err = DecodeError{DecodeErrorCode::kTooShort, name, in.size()};
      return false;
    }
  } else {
    const std::size_t left = r.bits_left();
    n = left / elem_bits;
    if (left - n * elem_bits >= kBitsPerByte) {
      err = DecodeError{DecodeErrorCode::kTooLong, name, in.size()};
      return false;
    }
  }
  if (n > max) {
    err = DecodeError{wire == Wire::kFd ? DecodeErrorCode::kArrayTooLong : DecodeErrorCode::kTooLong,
                      name, in.size()};
    return false;
  }
  return true;
}

void put_array_len(BitWriter& w, Wire wire, std::size_t n, std::size_t max) {
  if (wire == Wire::kFd) w.put_uint(n, length_prefix_bits(max));
}

constexpr unsigned kTimestampBits = 56;
constexpr uint64_t kTimestampMask = (1ULL << kTimestampBits) - 1;

std::size_t checked(const BitWriter& w) {
  CANOPY_ASSERT(!w.overflow());
  return w.byte_count();
}

void append_uint(std::span<char> out, std::size_t& pos, uint32_t v) {
  char digits[10];
  std::size_t n = 0;
  do {
    digits[n++] = static_cast<char>('0' + v % 10);
    v /= 10;
  } while (v != 0 && n < sizeof digits);
  while (n > 0 && pos + 1 < out.size()) out[pos++] = digits[--n];
}
void append_str(std::span<char> out, std::size_t& pos, const char* s) {
  for (; *s != '\0' && pos + 1 < out.size(); ++s) out[pos++] = *s;
}

}  // namespace

// ---- IDs -----------------------------------------------------------------------------------
uint32_t make_message_id(uint8_t priority, uint16_t data_type_id, uint8_t source_node) {
  CANOPY_ASSERT(priority <= kMaxPriority && source_node <= kMaxNodeId);
  return (uint32_t{priority} << kPriorityShift) | (uint32_t{data_type_id} << kDataTypeShift) |
         uint32_t{source_node};
}

uint32_t make_service_id(uint8_t priority, uint8_t service_type_id, bool request,
                         uint8_t destination_node, uint8_t source_node) {
  CANOPY_ASSERT(priority <= kMaxPriority && source_node <= kMaxNodeId &&
                destination_node <= kMaxNodeId);
  return (uint32_t{priority} << kPriorityShift) | (uint32_t{service_type_id} << kServiceTypeShift) |
         (request ? kRequestBit : 0u) | (uint32_t{destination_node} << kDestinationShift) |
         kServiceBit | uint32_t{source_node};
}

CanId parse_id(uint32_t id) {
  CanId c;
  c.priority = static_cast<uint8_t>((id >> kPriorityShift) & kPriorityMask);
  c.service = (id & kServiceBit) != 0;
  c.source_node = static_cast<uint8_t>(id & kNodeMask);
  if (c.service) {
    c.data_type_id = static_cast<uint16_t>((id >> kServiceTypeShift) & kServiceTypeMask);
    c.request = (id & kRequestBit) != 0;
    c.destination_node = static_cast<uint8_t>((id >> kDestinationShift) & kNodeMask);
  } else {
    c.data_type_id = static_cast<uint16_t>((id >> kDataTypeShift) & kMessageTypeMask);
  }
  return c;
}

// ---- CRC -----------------------------------------------------------------------------------
uint16_t crc16_add_byte(uint16_t crc, uint8_t byte) {
  return static_cast<uint16_t>((crc << 8) ^ kCrcTable[((crc >> 8) ^ byte) & 0xFFu]);
}

uint16_t crc16_add(uint16_t crc, std::span<const uint8_t> bytes) {
  for (const uint8_t b : bytes) crc = crc16_add_byte(crc, b);
  return crc;
}

uint16_t crc16_add_signature(uint16_t crc, uint64_t data_type_signature) {
  for (std::size_t i = 0; i < kSignatureBytes; ++i) {
    crc = crc16_add_byte(crc, static_cast<uint8_t>(data_type_signature >> (kBitsPerByte * i)));
  }
  return crc;
}

// ---- float16 -------------------------------------------------------------------------------
uint16_t float_to_half(float value) {
  const uint32_t f = std::bit_cast<uint32_t>(value);
  const uint16_t sign = static_cast<uint16_t>((f >> 16) & 0x8000u);
  const uint32_t exp = (f >> 23) & kF32ExpMask;
  uint32_t mant = f & 0x7FFFFFu;
  if (exp == kF32ExpMask) {  // inf or NaN (NaN made quiet so it never turns into inf)
    return static_cast<uint16_t>(sign | kF16Inf | (mant != 0 ? (0x200u | (mant >> kMantissaDrop)) : 0u));
  }
  const int e = static_cast<int>(exp) - kF32Bias + kF16Bias;
  if (e >= kF16MaxExp) return static_cast<uint16_t>(sign | kF16Inf);
  if (e <= 0) {  // half subnormal or zero
    if (e < -10) return sign;
    mant |= 0x800000u;
    const unsigned shift = static_cast<unsigned>(14 - e);
    uint32_t h = mant >> shift;
    const uint32_t rem = mant & ((1u << shift) - 1u);
    const uint32_t half = 1u << (shift - 1u);
    if (rem > half || (rem == half && (h & 1u) != 0)) ++h;
    return static_cast<uint16_t>(sign | h);
  }
  uint32_t h = (static_cast<uint32_t>(e) << 10) | (mant >> kMantissaDrop);
  const uint32_t rem = mant & 0x1FFFu;
  if (rem > 0x1000u || (rem == 0x1000u && (h & 1u) != 0)) ++h;  // carry may reach inf: correct
  return static_cast<uint16_t>(sign | h);
}

float half_to_float(uint16_t half) {
  const uint32_t sign = static_cast<uint32_t>(half & 0x8000u) << 16;
  const uint32_t exp = (half >> 10) & 0x1Fu;
  const uint32_t mant = half & 0x3FFu;
  if (exp == 0) {
    if (mant == 0) return std::bit_cast<float>(sign);
    // subnormal: mant * 2^-24, exact in float
    constexpr float kTwoPowMinus24 = 5.9604644775390625e-08f;
    const float v = static_cast<float>(mant) * kTwoPowMinus24;
    return sign != 0 ? -v : v;
  }
  if (exp == static_cast<uint32_t>(kF16MaxExp)) {
    return std::bit_cast<float>(sign | 0x7F800000u | (mant << kMantissaDrop));
  }
  const uint32_t e32 = exp - static_cast<uint32_t>(kF16Bias) + static_cast<uint32_t>(kF32Bias);
  return std::bit_cast<float>(sign | (e32 << 23) | (mant << kMantissaDrop));
}

uint16_t float_to_half_saturated(float value) {
  if (value > kF16MaxValue && value != std::bit_cast<float>(0x7F800000u)) return kF16MaxFinite;
  if (value < -kF16MaxValue && value != std::bit_cast<float>(0xFF800000u)) {
    return static_cast<uint16_t>(0x8000u | kF16MaxFinite);
  }
  return float_to_half(value);
}

// ---- FD lengths ----------------------------------------------------------------------------
bool is_valid_fd_length(std::size_t len) {
  return std::find(kFdLengths.begin(), kFdLengths.end(), len) != kFdLengths.end();
}

std::size_t fd_round_up(std::size_t len) {
  CANOPY_ASSERT(len <= hal::kCanFdMaxData);
  for (const uint8_t l : kFdLengths) {
    if (l >= len) return l;
  }
  return hal::kCanFdMaxData;
}

// ---- bit packing ---------------------------------------------------------------------------
void BitWriter::put8(uint8_t value, unsigned bits) {
  if (overflow_ || bits_ + bits > buf_.size() * kBitsPerByte) {
    overflow_ = true;
    return;
  }
  const std::size_t byte = bits_ / kBitsPerByte;
  const unsigned shift = static_cast<unsigned>(bits_ % kBitsPerByte);
  const unsigned top = (static_cast<unsigned>(value) << (kBitsPerByte - bits)) & 0xFFu;
  if (shift == 0) buf_[byte] = 0;
  buf_[byte] = static_cast<uint8_t>(buf_[byte] | (top >> shift));
  if (shift + bits > kBitsPerByte) {
    buf_[byte + 1] = static_cast<uint8_t>((top << (kBitsPerByte - shift)) & 0xFFu);
  }
  bits_ += bits;
}

void BitWriter::put_uint(uint64_t value, unsigned bits) {
  CANOPY_ASSERT(bits <= 64);
  // Fast path: byte-aligned whole bytes are stored directly (little-endian byte order).
  if ((bits_ % kBitsPerByte) == 0 && !overflow_ && bits >= kBitsPerByte &&
      bits_ + bits <= buf_.size() * kBitsPerByte) {
    const std::size_t byte = bits_ / kBitsPerByte;
    const unsigned nbytes = bits / kBitsPerByte;
    for (unsigned i = 0; i < nbytes; ++i) buf_[byte + i] = static_cast<uint8_t>(value >> (kBitsPerByte * i));
    bits_ += nbytes * kBitsPerByte;
    bits -= nbytes * kBitsPerByte;
    if (bits == 0) return;
    value >>= kBitsPerByte * nbytes;  // nbytes < 8 here, so the shift is < 64
  }
  while (bits >= kBitsPerByte) {
    put8(static_cast<uint8_t>(value & 0xFFu), kBitsPerByte);
    value >>= kBitsPerByte;
    bits -= kBitsPerByte;
  }
  if (bits > 0) put8(static_cast<uint8_t>(value & ((1u << bits) - 1u)), bits);
}

void BitWriter::put_f32(float value) { put_uint(std::bit_cast<uint32_t>(value), 32); }

uint8_t BitReader::get8(unsigned bits) {
  if (underflow_ || bits_ + bits > buf_.size() * kBitsPerByte) {
    underflow_ = true;
    bits_ = buf_.size() * kBitsPerByte;
    return 0;
  }
  const std::size_t byte = bits_ / kBitsPerByte;
  const unsigned shift = static_cast<unsigned>(bits_ % kBitsPerByte);
  unsigned w = static_cast<unsigned>(buf_[byte]) << kBitsPerByte;
  if (shift + bits > kBitsPerByte) w |= buf_[byte + 1];
  bits_ += bits;
  return static_cast<uint8_t>((w >> (2 * kBitsPerByte - shift - bits)) & ((1u << bits) - 1u));
}

uint64_t BitReader::get_uint(unsigned bits) {
  CANOPY_ASSERT(bits <= 64);
  uint64_t v = 0;
  unsigned i = 0;
  // Fast path: byte-aligned whole bytes are read directly.
  if ((bits_ % kBitsPerByte) == 0 && !underflow_ && bits >= kBitsPerByte &&
      bits_ + bits <= buf_.size() * kBitsPerByte) {
    const std::size_t byte = bits_ / kBitsPerByte;
    const unsigned nbytes = bits / kBitsPerByte;
    for (; i < nbytes; ++i) v |= uint64_t{buf_[byte + i]} << (kBitsPerByte * i);
    bits_ += nbytes * kBitsPerByte;
    bits -= nbytes * kBitsPerByte;
  }
  while (bits >= kBitsPerByte) {
    v |= uint64_t{get8(kBitsPerByte)} << (kBitsPerByte * i);
    ++i;
    bits -= kBitsPerByte;
  }
  if (bits > 0) v |= uint64_t{get8(bits)} << (kBitsPerByte * i);
  return v;
}

int64_t BitReader::get_int(unsigned bits) {
  uint64_t u = get_uint(bits);
  if (bits > 0 && bits < 64 && ((u >> (bits - 1)) & 1u) != 0) u |= ~0ULL << bits;
  return static_cast<int64_t>(u);
}

float BitReader::get_f32() { return std::bit_cast<float>(static_cast<uint32_t>(get_uint(32))); }

// ---- transfer encoding ---------------------------------------------------------------------
const char* encode_error_name(EncodeError e) {
  switch (e) {
    case EncodeError::kPayloadTooLong: return "payload too long";
    case EncodeError::kOutputTooSmall: return "output frame buffer too small";
    case EncodeError::kBadHeader: return "priority or node id out of range";
  }
  return "?";
}

std::size_t frames_needed(std::size_t payload_len, Wire wire) {
  const std::size_t per = wire == Wire::kFd ? kFdFramePayload : kClassicFramePayload;
  if (payload_len <= per) return 1;
  return (payload_len + kCrcBytes + per - 1) / per;
}

Expected<std::size_t, EncodeError> encode_transfer(const TransferHeader& header,
                                                   std::span<const uint8_t> payload, Wire wire,
                                                   uint64_t timestamp_us,
                                                   std::span<hal::CanFrame> out) {
  if (payload.size() > kMaxPayload) return unexpected(EncodeError::kPayloadTooLong);
  if (header.priority > kMaxPriority || header.source_node > kMaxNodeId) {
    return unexpected(EncodeError::kBadHeader);
  }
  const std::size_t n = frames_needed(payload.size(), wire);
  if (out.size() < n) return unexpected(EncodeError::kOutputTooSmall);
  const bool fd = wire == Wire::kFd;
  const std::size_t per = fd ? kFdFramePayload : kClassicFramePayload;
  const uint32_t id = make_message_id(header.priority, header.data_type_id, header.source_node);
  const uint8_t tid = header.transfer_id & kTransferIdMask;

  if (n == 1) {
    hal::CanFrame& f = out[0];
    f.timestamp_us = timestamp_us;
    f.id = id;
    f.fd = fd;
    const std::size_t len = fd ? fd_round_up(payload.size() + 1) : payload.size() + 1;
    std::fill(f.data.begin(), f.data.end(), uint8_t{0});
    std::copy(payload.begin(), payload.end(), f.data.begin());
    f.data[len - 1] = make_tail(true, true, false, tid);
    f.len = static_cast<uint8_t>(len);
    return std::size_t{1};
  }

  const std::size_t total = payload.size() + kCrcBytes;
  const std::size_t last_chunk = total - per * (n - 1);
  const std::size_t padding = fd ? fd_round_up(last_chunk + 1) - (last_chunk + 1) : 0;
  uint16_t crc = crc16_add_signature(kCrcInit, header.data_type_signature);
  crc = crc16_add(crc, payload);
  for (std::size_t i = 0; i < padding; ++i) crc = crc16_add_byte(crc, 0);

  // Virtual stream: crc low, crc high, payload...
  auto stream_byte = [&](std::size_t i) -> uint8_t {
    if (i == 0) return static_cast<uint8_t>(crc & 0xFFu);
    if (i == 1) return static_cast<uint8_t>(crc >> 8);
    return payload[i - kCrcBytes];
  };
  std::size_t pos = 0;
  for (std::size_t k = 0; k < n; ++k) {
    hal::CanFrame& f = out[k];
    f.timestamp_us = timestamp_us;
    f.id = id;
    f.fd = fd;
    std::fill(f.data.begin(), f.data.end(), uint8_t{0});
    const bool last = k + 1 == n;
    const std::size_t chunk = last ? last_chunk : per;
    for (std::size_t j = 0; j < chunk; ++j) f.data[j] = stream_byte(pos + j);
    pos += chunk;
    const std::size_t len = chunk + (last ? padding : 0) + 1;
    f.data[len - 1] = make_tail(k == 0, last, (k & 1u) != 0, tid);
    f.len = static_cast<uint8_t>(len);
  }
  return n;
}

// ---- reassembly ----------------------------------------------------------------------------
const char* rx_error_name(RxError e) {
  switch (e) {
    case RxError::kBadTail: return "bad_tail";
    case RxError::kToggleError: return "toggle";
    case RxError::kTransferIdMismatch: return "tid_mismatch";
    case RxError::kCrcMismatch: return "crc";
    case RxError::kWrongLength: return "length";
    case RxError::kUnknownType: return "unknown_type";
    case RxError::kTimeout: return "timeout";
    case RxError::kNoFreeSlot: return "no_slot";
    case RxError::kInterrupted: return "interrupted";
    case RxError::kCount: break;
  }
  return "?";
}

uint32_t RxStats::total_rejected() const {
  uint64_t sum = 0;
  for (const auto& c : rejected) sum += c.value;
  return sum > UINT32_MAX ? UINT32_MAX : static_cast<uint32_t>(sum);
}

std::size_t format_stats(const RxStats& s, std::span<char> out) {
  if (out.empty()) return 0;
  std::size_t pos = 0;
  append_str(out, pos, "frames ");
  append_uint(out, pos, s.frames.value);
  append_str(out, pos, " transfers ");
  append_uint(out, pos, s.transfers.value);
  append_str(out, pos, " multi ");
  append_uint(out, pos, s.multi_frame_transfers.value);
  append_str(out, pos, " |");
  for (std::size_t i = 0; i < static_cast<std::size_t>(RxError::kCount); ++i) {
    append_str(out, pos, " ");
    append_str(out, pos, rx_error_name(static_cast<RxError>(i)));
    append_str(out, pos, " ");
    append_uint(out, pos, s.rejected[i].value);
  }
  out[pos] = '\0';
  return pos;
}

const std::array<TypeInfo, 9> kKnownTypes = {{
    {RawImu::kDataTypeId, RawImu::kSignature, RawImu::kName},
    {MagneticFieldStrength2::kDataTypeId, MagneticFieldStrength2::kSignature,
     MagneticFieldStrength2::kName},
    {EscRawCommand::kDataTypeId, EscRawCommand::kSignature, EscRawCommand::kName},
    {EscStatus::kDataTypeId, EscStatus::kSignature, EscStatus::kName},
    {NodeStatus::kDataTypeId, NodeStatus::kSignature, NodeStatus::kName},
    {RangeMeasurement::kDataTypeId, RangeMeasurement::kSignature, RangeMeasurement::kName},
    {FlowMeasurement::kDataTypeId, FlowMeasurement::kSignature, FlowMeasurement::kName},
    {RcInput::kDataTypeId, RcInput::kSignature, RcInput::kName},
    {BatteryInfo::kDataTypeId, BatteryInfo::kSignature, BatteryInfo::kName},
}};

const TypeInfo* find_known_type(uint16_t data_type_id) {
  for (const TypeInfo& t : kKnownTypes) {
    if (t.data_type_id == data_type_id) return &t;
  }
  return nullptr;
}

Reassembler::Reassembler() : types_(kKnownTypes) {}
Reassembler::Reassembler(std::span<const TypeInfo> types) : types_(types) {}

void Reassembler::reset() {
  for (Slot& s : slots_) s.busy = false;
  stats_ = RxStats{};
}

std::size_t Reassembler::busy_slots() const {
  return static_cast<std::size_t>(
      std::count_if(slots_.begin(), slots_.end(), [](const Slot& s) { return s.busy; }));
}

const TypeInfo* Reassembler::find_type(uint16_t dtid) const {
  for (const TypeInfo& t : types_) {
    if (t.data_type_id == dtid) return &t;
  }
  return nullptr;
}

RxResult Reassembler::reject(RxError e) {
  last_error_ = e;
  stats_.rejected[static_cast<std::size_t>(e)].bump();
  return RxResult::kRejected;
}

void Reassembler::expire(uint64_t now_us) {
  for (Slot& s : slots_) {
    if (s.busy && now_us > s.last_frame_us && now_us - s.last_frame_us > timeout_us_) {
      s.busy = false;
      stats_.rejected[static_cast<std::size_t>(RxError::kTimeout)].bump();
    }
  }
}

RxResult Reassembler::accept(const hal::CanFrame& frame, uint64_t now_us, Transfer& out) {
  stats_.frames.bump();
  if (frame.len == 0) return reject(RxError::kBadTail);
  if (frame.fd ? !is_valid_fd_length(frame.len) : frame.len > hal::kCanClassicMaxData) {
    return reject(RxError::kWrongLength);
  }
  const CanId id = parse_id(frame.id);
  if (id.service) return reject(RxError::kUnknownType);
  const TypeInfo* type = find_type(id.data_type_id);
  if (type == nullptr) return reject(RxError::kUnknownType);

  const Tail tail = parse_tail(frame.data[frame.len - 1]);
  const std::size_t payload_len = frame.len - 1u;
  const std::size_t full = frame.fd ? hal::kCanFdMaxData : hal::kCanClassicMaxData;

  Slot* slot = nullptr;
  for (Slot& s : slots_) {
    if (s.busy && s.source_node == id.source_node && s.data_type_id == id.data_type_id) {
      slot = &s;
      break;
    }
  }
  auto stale = [&](const Slot& s) {
    return now_us > s.last_frame_us && now_us - s.last_frame_us > timeout_us_;
  };

  if (tail.start) {
    if (slot != nullptr) {  // the previous transfer of this (source, type) never finished
      stats_.rejected[static_cast<std::size_t>(stale(*slot) ? RxError::kTimeout
                                                            : RxError::kInterrupted)].bump();
      slot->busy = false;
    }
    if (tail.toggle) return reject(RxError::kToggleError);
    if (tail.end) {  // single-frame transfer: no CRC
      std::copy_n(frame.data.begin(), payload_len, single_.begin());
      out = Transfer{frame.timestamp_us, id.data_type_id, id.source_node, id.priority,
                     tail.transfer_id, frame.fd,
                     std::span<const uint8_t>(single_.data(), payload_len)};
      stats_.transfers.bump();
      return RxResult::kComplete;
    }
    if (frame.len != full) return reject(RxError::kWrongLength);
    if (slot == nullptr) {
      for (Slot& s : slots_) {
        if (!s.busy) {
          slot = &s;
          break;
        }
      }
    }
    if (slot == nullptr) {
      // Reclaim a slot whose transfer went quiet before giving up.
      for (Slot& s : slots_) {
        if (stale(s)) {
          stats_.rejected[static_cast<std::size_t>(RxError::kTimeout)].bump();
          s.busy = false;
          slot = &s;
          break;
        }
      }
    }
    if (slot == nullptr) return reject(RxError::kNoFreeSlot);
    Slot& s = *slot;
    s.busy = true;
    s.source_node = id.source_node;
    s.data_type_id = id.data_type_id;
    s.transfer_id = tail.transfer_id;
    s.priority = id.priority;
    s.next_toggle = true;
    s.fd = frame.fd;
    s.crc_expected = static_cast<uint16_t>(frame.data[0] | (frame.data[1] << 8));
    const std::span<const uint8_t> body(frame.data.data() + kCrcBytes, payload_len - kCrcBytes);
    s.crc_running = crc16_add(crc16_add_signature(kCrcInit, type->signature), body);
    std::copy(body.begin(), body.end(), s.data.begin());
    s.len = body.size();
    s.first_frame_us = frame.timestamp_us;
    s.last_frame_us = now_us;
    return RxResult::kInProgress;
  }

  if (slot == nullptr) return reject(RxError::kBadTail);  // continuation without a start
  Slot& s = *slot;
  if (stale(s)) {
    s.busy = false;
    return reject(RxError::kTimeout);
  }
  if (tail.transfer_id != s.transfer_id) return reject(RxError::kTransferIdMismatch);
  if (tail.toggle != s.next_toggle) {
    s.busy = false;
    return reject(RxError::kToggleError);
  }
  if (frame.fd != s.fd || (!tail.end && frame.len != full) || s.len + payload_len > kMaxPayload) {
    s.busy = false;
    return reject(RxError::kWrongLength);
  }
  const std::span<const uint8_t> body(frame.data.data(), payload_len);
  std::copy(body.begin(), body.end(), s.data.begin() + static_cast<std::ptrdiff_t>(s.len));
  s.len += payload_len;
  s.crc_running = crc16_add(s.crc_running, body);
  s.next_toggle = !s.next_toggle;
  s.last_frame_us = now_us;
  if (!tail.end) return RxResult::kInProgress;

  s.busy = false;
  if (s.crc_running != s.crc_expected) return reject(RxError::kCrcMismatch);
  out = Transfer{s.first_frame_us, s.data_type_id, s.source_node, s.priority, s.transfer_id, s.fd,
                 std::span<const uint8_t>(s.data.data(), s.len)};
  stats_.transfers.bump();
  stats_.multi_frame_transfers.bump();
  return RxResult::kComplete;
}

// ---- typed messages ------------------------------------------------------------------------
const char* decode_error_name(DecodeErrorCode c) {
  switch (c) {
    case DecodeErrorCode::kTooShort: return "payload too short";
    case DecodeErrorCode::kTooLong: return "payload too long";
    case DecodeErrorCode::kArrayTooLong: return "array length beyond DSDL maximum";
    case DecodeErrorCode::kNonZeroPadding: return "non-zero CAN FD padding";
    case DecodeErrorCode::kUnknownType: return "unknown data type";
  }
  return "?";
}

namespace {
constexpr unsigned kF16Bits = 16;
constexpr unsigned kEscCmdBits = 14;
constexpr unsigned kRpmBits = 18;
constexpr unsigned kPowerPctBits = 7;
constexpr unsigned kEscIndexBits = 5;
constexpr unsigned kHealthBits = 2;
constexpr unsigned kModeBits = 3;
constexpr unsigned kOrientationBits = 5;
constexpr unsigned kSensorTypeBits = 5;
constexpr unsigned kReadingTypeBits = 3;
constexpr unsigned kRcIdBits = 4;
constexpr unsigned kRcChannelBits = 12;
}  // namespace

std::size_t encode(const RawImu& m, std::span<uint8_t> out, Wire wire) {
  CANOPY_ASSERT(out.size() >= RawImu::kMaxBytes && m.covariance_len <= RawImu::kMaxCovariance);
  BitWriter w(out);
  w.put_uint(m.timestamp_us & kTimestampMask, kTimestampBits);
  w.put_f32(m.integration_interval_s);
  for (float v : m.rate_gyro_latest) w.put_f16(v);
  for (float v : m.rate_gyro_integral) w.put_f32(v);
  for (float v : m.accelerometer_latest) w.put_f16(v);
  for (float v : m.accelerometer_integral) w.put_f32(v);
  put_array_len(w, wire, m.covariance_len, RawImu::kMaxCovariance);
  for (std::size_t i = 0; i < m.covariance_len; ++i) w.put_f16(m.covariance[i]);
  return checked(w);
}

Status<DecodeError> decode(std::span<const uint8_t> in, Wire wire, RawImu& m) {
  BitReader r(in);
  m.timestamp_us = r.get_uint(kTimestampBits);
  m.integration_interval_s = r.get_f32();
  for (float& v : m.rate_gyro_latest) v = r.get_f16();
  for (float& v : m.rate_gyro_integral) v = r.get_f32();
  for (float& v : m.accelerometer_latest) v = r.get_f16();
  for (float& v : m.accelerometer_integral) v = r.get_f32();
  std::size_t n = 0;
  DecodeError err;
  if (!read_array_len(r, in, wire, RawImu::kMaxCovariance, kF16Bits, RawImu::kName, n, err)) {
    return unexpected(err);
  }
  m.covariance_len = static_cast<uint8_t>(n);
  for (std::size_t i = 0; i < n; ++i) m.covariance[i] = r.get_f16();
  return finish(r, in, wire, RawImu::kName);
}

std::size_t encode(const MagneticFieldStrength2& m, std::span<uint8_t> out, Wire wire) {
  CANOPY_ASSERT(out.size() >= MagneticFieldStrength2::kMaxBytes &&
                m.covariance_len <= MagneticFieldStrength2::kMaxCovariance);
  BitWriter w(out);
  w.put_uint(m.sensor_id, 8);
  for (float v : m.magnetic_field_ga) w.put_f16(v);
  put_array_len(w, wire, m.covariance_len, MagneticFieldStrength2::kMaxCovariance);
  for (std::size_t i = 0; i < m.covariance_len; ++i) w.put_f16(m.covariance[i]);
  return checked(w);
}

Status<DecodeError> decode(std::span<const uint8_t> in, Wire wire, MagneticFieldStrength2& m) {
  BitReader r(in);
  m.sensor_id = static_cast<uint8_t>(r.get_uint(8));
  for (float& v : m.magnetic_field_ga) v = r.get_f16();
  std::size_t n = 0;
  DecodeError err;
  if (!read_array_len(r, in, wire, MagneticFieldStrength2::kMaxCovariance, kF16Bits,
                      MagneticFieldStrength2::kName, n, err)) {
    return unexpected(err);
  }
  m.covariance_len = static_cast<uint8_t>(n);
  for (std::size_t i = 0; i < n; ++i) m.covariance[i] = r.get_f16();
  return finish(r, in, wire, MagneticFieldStrength2::kName);
}

std::size_t encode(const EscRawCommand& m, std::span<uint8_t> out, Wire wire) {
  CANOPY_ASSERT(out.size() >= EscRawCommand::kMaxBytes && m.count <= EscRawCommand::kMaxEsc);
  BitWriter w(out);
  put_array_len(w, wire, m.count, EscRawCommand::kMaxEsc);
  for (std::size_t i = 0; i < m.count; ++i) w.put_int(sat_i(m.cmd[i], kEscCmdBits), kEscCmdBits);
  return checked(w);
}

Status<DecodeError> decode(std::span<const uint8_t> in, Wire wire, EscRawCommand& m) {
  BitReader r(in);
  std::size_t n = 0;
  DecodeError err;
  if (!read_array_len(r, in, wire, EscRawCommand::kMaxEsc, kEscCmdBits, EscRawCommand::kName, n,
                      err)) {
    return unexpected(err);
  }
  m.count = static_cast<uint8_t>(n);
  for (std::size_t i = 0; i < n; ++i) m.cmd[i] = static_cast<int16_t>(r.get_int(kEscCmdBits));
  return finish(r, in, wire, EscRawCommand::kName);
}

std::size_t encode(const EscStatus& m, std::span<uint8_t> out, Wire) {
  CANOPY_ASSERT(out.size() >= EscStatus::kMaxBytes);
  BitWriter w(out);
  w.put_uint(m.error_count, 32);
  w.put_f16(m.voltage);
  w.put_f16(m.current);
  w.put_f16(m.temperature);
  w.put_int(sat_i(m.rpm, kRpmBits), kRpmBits);
  w.put_uint(sat_u(m.power_rating_pct, kPowerPctBits), kPowerPctBits);
  w.put_uint(sat_u(m.esc_index, kEscIndexBits), kEscIndexBits);
  return checked(w);
}

Status<DecodeError> decode(std::span<const uint8_t> in, Wire wire, EscStatus& m) {
  BitReader r(in);
  m.error_count = static_cast<uint32_t>(r.get_uint(32));
  m.voltage = r.get_f16();
  m.current = r.get_f16();
  m.temperature = r.get_f16();
  m.rpm = static_cast<int32_t>(r.get_int(kRpmBits));
  m.power_rating_pct = static_cast<uint8_t>(r.get_uint(kPowerPctBits));
  m.esc_index = static_cast<uint8_t>(r.get_uint(kEscIndexBits));
  return finish(r, in, wire, EscStatus::kName);
}

std::size_t encode(const NodeStatus& m, std::span<uint8_t> out, Wire) {
  CANOPY_ASSERT(out.size() >= NodeStatus::kMaxBytes);
  BitWriter w(out);
  w.put_uint(m.uptime_sec, 32);
  w.put_uint(sat_u(m.health, kHealthBits), kHealthBits);
  w.put_uint(sat_u(m.mode, kModeBits), kModeBits);
  w.put_uint(sat_u(m.sub_mode, kModeBits), kModeBits);
  w.put_uint(m.vendor_specific_status_code, 16);
  return checked(w);
}

Status<DecodeError> decode(std::span<const uint8_t> in, Wire wire, NodeStatus& m) {
  BitReader r(in);
  m.uptime_sec = static_cast<uint32_t>(r.get_uint(32));
  m.health = static_cast<uint8_t>(r.get_uint(kHealthBits));
  m.mode = static_cast<uint8_t>(r.get_uint(kModeBits));
  m.sub_mode = static_cast<uint8_t>(r.get_uint(kModeBits));
  m.vendor_specific_status_code = static_cast<uint16_t>(r.get_uint(16));
  return finish(r, in, wire, NodeStatus::kName);
}

std::size_t encode(const RangeMeasurement& m, std::span<uint8_t> out, Wire) {
  CANOPY_ASSERT(out.size() >= RangeMeasurement::kMaxBytes);
  BitWriter w(out);
  w.put_uint(m.timestamp_us & kTimestampMask, kTimestampBits);
  w.put_uint(m.sensor_id, 8);
  for (int8_t a : m.fixed_axis_roll_pitch_yaw) w.put_int(sat_i(a, kOrientationBits), kOrientationBits);
  w.put_bool(m.orientation_defined);
  w.put_f16(m.field_of_view);
  w.put_uint(sat_u(m.sensor_type, kSensorTypeBits), kSensorTypeBits);
  w.put_uint(sat_u(m.reading_type, kReadingTypeBits), kReadingTypeBits);
  w.put_f16(m.range);
  return checked(w);
}

Status<DecodeError> decode(std::span<const uint8_t> in, Wire wire, RangeMeasurement& m) {
  BitReader r(in);
  m.timestamp_us = r.get_uint(kTimestampBits);
  m.sensor_id = static_cast<uint8_t>(r.get_uint(8));
  for (int8_t& a : m.fixed_axis_roll_pitch_yaw) a = static_cast<int8_t>(r.get_int(kOrientationBits));
  m.orientation_defined = r.get_bool();
  m.field_of_view = r.get_f16();
  m.sensor_type = static_cast<uint8_t>(r.get_uint(kSensorTypeBits));
  m.reading_type = static_cast<uint8_t>(r.get_uint(kReadingTypeBits));
  m.range = r.get_f16();
  return finish(r, in, wire, RangeMeasurement::kName);
}

std::size_t encode(const FlowMeasurement& m, std::span<uint8_t> out, Wire) {
  CANOPY_ASSERT(out.size() >= FlowMeasurement::kMaxBytes);
  BitWriter w(out);
  w.put_f32(m.integration_interval);
  for (float v : m.rate_gyro_integral) w.put_f32(v);
  for (float v : m.flow_integral) w.put_f32(v);
  w.put_uint(m.quality, 8);
  return checked(w);
}

Status<DecodeError> decode(std::span<const uint8_t> in, Wire wire, FlowMeasurement& m) {
  BitReader r(in);
  m.integration_interval = r.get_f32();
  for (float& v : m.rate_gyro_integral) v = r.get_f32();
  for (float& v : m.flow_integral) v = r.get_f32();
  m.quality = static_cast<uint8_t>(r.get_uint(8));
  return finish(r, in, wire, FlowMeasurement::kName);
}

std::size_t encode(const RcInput& m, std::span<uint8_t> out, Wire wire) {
  CANOPY_ASSERT(out.size() >= RcInput::kMaxBytes && m.count <= RcInput::kMaxChannels);
  BitWriter w(out);
  w.put_uint(m.status, 16);
  w.put_uint(m.quality, 8);
  w.put_uint(sat_u(m.id, kRcIdBits), kRcIdBits);
  put_array_len(w, wire, m.count, RcInput::kMaxChannels);
  for (std::size_t i = 0; i < m.count; ++i) {
    w.put_uint(sat_u(m.rcin[i], kRcChannelBits), kRcChannelBits);
  }
  return checked(w);
}

Status<DecodeError> decode(std::span<const uint8_t> in, Wire wire, RcInput& m) {
  BitReader r(in);
  m.status = static_cast<uint16_t>(r.get_uint(16));
  m.quality = static_cast<uint8_t>(r.get_uint(8));
  m.id = static_cast<uint8_t>(r.get_uint(kRcIdBits));
  std::size_t n = 0;
  DecodeError err;
  if (!read_array_len(r, in, wire, RcInput::kMaxChannels, kRcChannelBits, RcInput::kName, n, err)) {
    return unexpected(err);
  }
  m.count = static_cast<uint8_t>(n);
  for (std::size_t i = 0; i < n; ++i) m.rcin[i] = static_cast<uint16_t>(r.get_uint(kRcChannelBits));
  return finish(r, in, wire, RcInput::kName);
}

namespace {
constexpr unsigned kBatteryFlagBits = 11;
constexpr unsigned kBatteryPctBits = 7;
constexpr unsigned kModelNameCharBits = 8;
}  // namespace

std::size_t encode(const BatteryInfo& m, std::span<uint8_t> out, Wire wire) {
  CANOPY_ASSERT(out.size() >= BatteryInfo::kMaxBytes);
  CANOPY_ASSERT(m.model_name_len <= BatteryInfo::kMaxModelName);
  BitWriter w(out);
  for (float v : {m.temperature, m.voltage, m.current, m.average_power_10sec, m.remaining_capacity_wh,
                  m.full_charge_capacity_wh, m.hours_to_full_charge}) {
    w.put_f16(v);
  }
  w.put_uint(sat_u(m.status_flags, kBatteryFlagBits), kBatteryFlagBits);
  w.put_uint(sat_u(m.state_of_health_pct, kBatteryPctBits), kBatteryPctBits);
  w.put_uint(sat_u(m.state_of_charge_pct, kBatteryPctBits), kBatteryPctBits);
  w.put_uint(sat_u(m.state_of_charge_pct_stdev, kBatteryPctBits), kBatteryPctBits);
  w.put_uint(m.battery_id, 8);
  w.put_uint(m.model_instance_id, 32);
  put_array_len(w, wire, m.model_name_len, BatteryInfo::kMaxModelName);
  for (std::size_t i = 0; i < m.model_name_len; ++i) w.put_uint(m.model_name[i], kModelNameCharBits);
  return checked(w);
}

Status<DecodeError> decode(std::span<const uint8_t> in, Wire wire, BatteryInfo& m) {
  BitReader r(in);
  m.temperature = r.get_f16();
  m.voltage = r.get_f16();
  m.current = r.get_f16();
  m.average_power_10sec = r.get_f16();
  m.remaining_capacity_wh = r.get_f16();
  m.full_charge_capacity_wh = r.get_f16();
  m.hours_to_full_charge = r.get_f16();
  m.status_flags = static_cast<uint16_t>(r.get_uint(kBatteryFlagBits));
  m.state_of_health_pct = static_cast<uint8_t>(r.get_uint(kBatteryPctBits));
  m.state_of_charge_pct = static_cast<uint8_t>(r.get_uint(kBatteryPctBits));
  m.state_of_charge_pct_stdev = static_cast<uint8_t>(r.get_uint(kBatteryPctBits));
  m.battery_id = static_cast<uint8_t>(r.get_uint(8));
  m.model_instance_id = static_cast<uint32_t>(r.get_uint(32));
  std::size_t n = 0;
  DecodeError err;
  // The name is a trailing byte array (TAO on classic; FD keeps the 5-bit prefix).
  if (!read_array_len(r, in, wire, BatteryInfo::kMaxModelName, kModelNameCharBits, BatteryInfo::kName, n, err)) {
    return unexpected(err);
  }
  m.model_name_len = static_cast<uint8_t>(n);
  for (std::size_t i = 0; i < n; ++i) m.model_name[i] = static_cast<uint8_t>(r.get_uint(kModelNameCharBits));
  return finish(r, in, wire, BatteryInfo::kName);
}

namespace {
template <typename M>
Status<DecodeError> decode_as(const Transfer& t, AnyMessage& out) {
  M m{};
  const Status<DecodeError> st = decode(t.payload, t.wire(), m);
  if (st) out = m;
  return st;
}
}  // namespace

Status<DecodeError> decode_any(const Transfer& t, AnyMessage& out) {
  out = std::monostate{};
  switch (t.data_type_id) {
    case RawImu::kDataTypeId: return decode_as<RawImu>(t, out);
    case MagneticFieldStrength2::kDataTypeId: return decode_as<MagneticFieldStrength2>(t, out);
    case EscRawCommand::kDataTypeId: return decode_as<EscRawCommand>(t, out);
    case EscStatus::kDataTypeId: return decode_as<EscStatus>(t, out);
    case NodeStatus::kDataTypeId: return decode_as<NodeStatus>(t, out);
    case RangeMeasurement::kDataTypeId: return decode_as<RangeMeasurement>(t, out);
    case FlowMeasurement::kDataTypeId: return decode_as<FlowMeasurement>(t, out);
    case RcInput::kDataTypeId: return decode_as<RcInput>(t, out);
    case BatteryInfo::kDataTypeId: return decode_as<BatteryInfo>(t, out);
    default: break;
  }
  return unexpected(DecodeError{DecodeErrorCode::kUnknownType, "", t.payload.size()});
}

}  // namespace canopy::dronecan

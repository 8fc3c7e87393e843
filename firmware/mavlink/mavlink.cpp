// mavlink: frame encoding, the payload packers (one loop over a message's descriptor) and the
// resynchronising parser. See mavlink.hpp for the contract.
#include "firmware/mavlink/mavlink.hpp"

#include <algorithm>
#include <cstring>

namespace canopy::mavlink {
namespace {

constexpr const MessageInfo* kMessages[] = {
    &Traits<Heartbeat>::info,          &Traits<SysStatus>::info,
    &Traits<ParamRequestRead>::info,   &Traits<ParamRequestList>::info,
    &Traits<ParamValue>::info,         &Traits<ParamSet>::info,
    &Traits<Attitude>::info,           &Traits<AttitudeQuaternion>::info,
    &Traits<LocalPositionNed>::info,   &Traits<ServoOutputRaw>::info,
    &Traits<MissionSetCurrent>::info,  &Traits<MissionCurrent>::info,
    &Traits<MissionRequestList>::info, &Traits<MissionCount>::info,
    &Traits<MissionClearAll>::info,    &Traits<MissionItemReached>::info,
    &Traits<MissionAck>::info,
    &Traits<MissionRequestInt>::info,  &Traits<RcChannels>::info,
    &Traits<ManualControl>::info,      &Traits<MissionItemInt>::info,
    &Traits<CommandInt>::info,         &Traits<CommandLong>::info,
    &Traits<CommandAck>::info,         &Traits<SetPositionTargetLocalNed>::info,
    &Traits<PositionTargetLocalNed>::info, &Traits<HighresImu>::info,
    &Traits<LogRequestList>::info,     &Traits<LogEntry>::info,
    &Traits<LogRequestData>::info,     &Traits<LogData>::info,
    &Traits<LogErase>::info,           &Traits<LogRequestEnd>::info,      &Traits<BatteryStatus>::info,
    &Traits<AutopilotVersion>::info,   &Traits<MessageInterval>::info,
    &Traits<ExtendedSysState>::info,   &Traits<StatusText>::info,
};

constexpr bool sorted_by_id() {
  for (std::size_t i = 1; i < std::size(kMessages); ++i) {
    if (kMessages[i - 1]->id >= kMessages[i]->id) return false;
  }
  return true;
}
static_assert(sorted_by_id(), "kMessages must be sorted by id, without duplicates (binary search)");

constexpr uint8_t kMinTruncatedLen = 1;   // mavgen never truncates the first payload byte

uint32_t read_le(const uint8_t* p, std::size_t n) {
  uint32_t v = 0;
  for (std::size_t i = 0; i < n; ++i) v |= static_cast<uint32_t>(p[i]) << (8 * i);
  return v;
}
uint64_t read_le48(const uint8_t* p) {
  uint64_t v = 0;
  for (std::size_t i = 0; i < 6; ++i) v |= static_cast<uint64_t>(p[i]) << (8 * i);
  return v;
}

}  // namespace

std::span<const MessageInfo* const> known_messages() { return kMessages; }

const MessageInfo* find_message(uint32_t id) {
  const auto* it = std::lower_bound(std::begin(kMessages), std::end(kMessages), id,
                                    [](const MessageInfo* m, uint32_t v) { return m->id < v; });
  return it != std::end(kMessages) && (*it)->id == id ? *it : nullptr;
}

const MessageInfo* find_message(const char* name) {
  for (const MessageInfo* m : kMessages) {
    if (std::strcmp(m->name, name) == 0) return m;
  }
  return nullptr;
}

const char* drop_name(Drop d) {
  switch (d) {
    case Drop::kBadCrc: return "bad_crc";
    case Drop::kUnknownId: return "unknown_id";
    case Drop::kBadLength: return "bad_length";
    case Drop::kTruncated: return "truncated";
    case Drop::kBadFlags: return "bad_flags";
    case Drop::kUnsigned: return "unsigned";
    case Drop::kBadSignature: return "bad_signature";
    case Drop::kReplay: return "replay";
    case Drop::kStreamsFull: return "streams_full";
    case Drop::kCount: break;
  }
  return "?";
}

// ---- payloads --------------------------------------------------------------------------------
void pack_payload(const MessageInfo& info, const void* msg, std::span<uint8_t> out) {
  CANOPY_ASSERT(out.size() >= info.max_len);
  const auto* src = static_cast<const uint8_t*>(msg);
  for (std::size_t i = 0; i < info.field_count; ++i) {
    const FieldDef& f = info.fields[i];
    std::memcpy(out.data() + info.wire_offset[i], src + f.offset, std::size_t{wire_size(f.type)} * f.count);
  }
}

void unpack_payload(const MessageInfo& info, std::span<const uint8_t> payload, void* msg) {
  CANOPY_ASSERT(payload.size() >= info.max_len);
  auto* dst = static_cast<uint8_t*>(msg);
  for (std::size_t i = 0; i < info.field_count; ++i) {
    const FieldDef& f = info.fields[i];
    std::memcpy(dst + f.offset, payload.data() + info.wire_offset[i], std::size_t{wire_size(f.type)} * f.count);
  }
}

// ---- encoding --------------------------------------------------------------------------------
Expected<std::size_t, EncodeError> encode_frame(const MessageInfo& info, const void* msg, const Address& addr,
                                                std::span<uint8_t> out, Signer* signer) {
  std::array<uint8_t, kMaxPayloadLen> payload{};
  pack_payload(info, msg, payload);
  std::size_t len = info.max_len;
  while (len > kMinTruncatedLen && payload[len - 1] == 0) --len;
  const std::size_t total = kHeaderLenV2 + len + kChecksumLen + (signer != nullptr ? kSignatureLen : 0);
  if (out.size() < total) return unexpected(EncodeError::kBufferTooSmall);

  out[0] = kStxV2;
  out[1] = static_cast<uint8_t>(len);
  out[2] = signer != nullptr ? kIncompatSigned : 0;
  out[3] = 0;
  out[4] = addr.seq;
  out[5] = addr.sysid;
  out[6] = addr.compid;
  out[7] = static_cast<uint8_t>(info.id & 0xFFu);
  out[8] = static_cast<uint8_t>((info.id >> 8) & 0xFFu);
  out[9] = static_cast<uint8_t>((info.id >> 16) & 0xFFu);
  std::copy_n(payload.begin(), len, out.begin() + kHeaderLenV2);
  uint16_t crc = crc_accumulate(kCrcInit, out.subspan(1, kHeaderLenV2 - 1 + len));
  crc = crc_accumulate(crc, info.crc_extra);
  out[kHeaderLenV2 + len] = static_cast<uint8_t>(crc & 0xFFu);
  out[kHeaderLenV2 + len + 1] = static_cast<uint8_t>(crc >> 8);
  if (signer != nullptr) {
    const std::size_t s = kHeaderLenV2 + len + kChecksumLen;
    out[s] = signer->link_id;
    for (std::size_t i = 0; i < 6; ++i) out[s + 1 + i] = static_cast<uint8_t>((signer->timestamp >> (8 * i)) & 0xFFu);
    const auto sig = signature_of(signer->key, out.first(s + 7));
    std::copy(sig.begin(), sig.end(), out.begin() + static_cast<std::ptrdiff_t>(s + 7));
    signer->timestamp = (signer->timestamp + 1) & kTimestampMask;
  }
  return total;
}

// ---- parser ----------------------------------------------------------------------------------
bool Parser::push(uint8_t byte) {
  CANOPY_ASSERT(len_ < buf_.size());   // scan() never leaves a full buffer behind
  buf_[len_++] = byte;
  return scan();
}

bool Parser::poll() { return scan(); }

void Parser::drop_first(Drop why) {
  stats_.dropped[static_cast<std::size_t>(why)].bump();
  std::copy(buf_.begin() + 1, buf_.begin() + static_cast<std::ptrdiff_t>(len_), buf_.begin());
  --len_;
}

void Parser::drop_all(Drop why) {
  stats_.dropped[static_cast<std::size_t>(why)].bump();
  len_ = 0;
}

bool Parser::scan() {
  // Each pass either returns or consumes at least one buffered byte: bounded by the buffer.
  for (std::size_t pass = 0; pass <= buf_.size(); ++pass) {
    if (len_ == 0) return false;
    if (buf_[0] != kStxV2 && buf_[0] != kStxV1) {
      std::size_t skip = 1;
      while (skip < len_ && buf_[skip] != kStxV2 && buf_[skip] != kStxV1) ++skip;
      for (std::size_t i = 0; i < skip; ++i) stats_.garbage_bytes.bump();
      std::copy(buf_.begin() + static_cast<std::ptrdiff_t>(skip), buf_.begin() + static_cast<std::ptrdiff_t>(len_),
                buf_.begin());
      len_ -= skip;
      continue;
    }
    const bool v2 = buf_[0] == kStxV2;
    const std::size_t header = v2 ? kHeaderLenV2 : kHeaderLenV1;
    if (len_ < header) return false;
    const uint8_t plen = buf_[1];
    const uint8_t incompat = v2 ? buf_[2] : 0;
    if ((incompat & static_cast<uint8_t>(~kIncompatSigned)) != 0) {
      drop_first(Drop::kBadFlags);
      continue;
    }
    const uint32_t msgid = v2 ? read_le(&buf_[7], 3) : buf_[5];
    const MessageInfo* info = find_message(msgid);
    if (info == nullptr) {
      drop_first(Drop::kUnknownId);
      continue;
    }
    if (plen > info->max_len || (!v2 && plen < info->min_len)) {
      drop_first(Drop::kBadLength);
      continue;
    }
    const bool is_signed = (incompat & kIncompatSigned) != 0;
    const std::size_t total = header + plen + kChecksumLen + (is_signed ? kSignatureLen : 0);
    if (len_ < total) return false;
    uint16_t crc = crc_accumulate(kCrcInit, std::span<const uint8_t>(buf_).subspan(1, header - 1 + plen));
    crc = crc_accumulate(crc, info->crc_extra);
    if (crc != static_cast<uint16_t>(read_le(&buf_[header + plen], kChecksumLen))) {
      drop_first(Drop::kBadCrc);
      continue;
    }
    // The CRC holds: this is a real frame. A signing refusal drops it whole.
    if (!check_signature(total)) continue;
    frame_.version = v2 ? 2 : 1;
    frame_.incompat_flags = incompat;
    frame_.compat_flags = v2 ? buf_[3] : 0;
    frame_.seq = buf_[v2 ? 4 : 2];
    frame_.sysid = buf_[v2 ? 5 : 3];
    frame_.compid = buf_[v2 ? 6 : 4];
    frame_.msgid = msgid;
    frame_.len = plen;
    frame_.info = info;
    frame_.is_signed = is_signed;
    frame_.link_id = is_signed ? buf_[header + plen + kChecksumLen] : 0;
    frame_.timestamp = is_signed ? read_le48(&buf_[header + plen + kChecksumLen + 1]) : 0;
    frame_.payload.fill(0);   // zero-extension of a truncated payload
    std::copy_n(buf_.begin() + static_cast<std::ptrdiff_t>(header), plen, frame_.payload.begin());
    std::copy(buf_.begin() + static_cast<std::ptrdiff_t>(total), buf_.begin() + static_cast<std::ptrdiff_t>(len_),
              buf_.begin());
    len_ -= total;
    stats_.frames.bump();
    return true;
  }
  return false;
}

// Drops the frame (all `total` bytes) and returns false when the verifier refuses it.
bool Parser::check_signature(std::size_t total) {
  Verifier* v = verifier_;
  const bool v2 = buf_[0] == kStxV2;
  const bool is_signed = v2 && (buf_[2] & kIncompatSigned) != 0;
  if (v == nullptr) return true;
  auto refuse = [&](Drop why) {
    stats_.dropped[static_cast<std::size_t>(why)].bump();
    std::copy(buf_.begin() + static_cast<std::ptrdiff_t>(total), buf_.begin() + static_cast<std::ptrdiff_t>(len_),
              buf_.begin());
    len_ -= total;
    return false;
  };
  if (!is_signed) return v->accept_unsigned ? true : refuse(Drop::kUnsigned);
  const std::span<const uint8_t> whole(buf_.data(), total);
  const auto expect = signature_of(v->key, whole.first(total - kSignatureBytes));
  if (!std::equal(expect.begin(), expect.end(), whole.end() - kSignatureBytes)) return refuse(Drop::kBadSignature);
  const std::size_t s = total - kSignatureLen;
  const uint8_t link_id = buf_[s];
  const uint64_t ts = read_le48(&buf_[s + 1]);
  const uint8_t sysid = buf_[5], compid = buf_[6];
  Verifier::Stream* stream = nullptr;
  for (std::size_t i = 0; i < v->stream_count; ++i) {
    Verifier::Stream& st = v->streams[i];
    if (st.sysid == sysid && st.compid == compid && st.link_id == link_id) stream = &st;
  }
  if (stream != nullptr) {
    if (ts <= stream->timestamp) return refuse(Drop::kReplay);
  } else {
    if (ts + kMaxTimestampLagUnits < v->timestamp) return refuse(Drop::kReplay);
    if (v->stream_count == v->streams.size()) return refuse(Drop::kStreamsFull);
    stream = &v->streams[v->stream_count++];
    *stream = Verifier::Stream{sysid, compid, link_id, 0};
  }
  stream->timestamp = ts;
  v->timestamp = std::max(v->timestamp, ts);
  return true;
}

}  // namespace canopy::mavlink

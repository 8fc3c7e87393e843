// mavlink-codec-check: the codec on stdin/stdout, for checking it against another MAVLink
// implementation (tests/mavlink/node_interop.js drives it with node-mavlink).
//
//   mavlink-codec-check encode [--key HEX64] [--seed N]
//       One line per known message: "<frame hex> <json>", the frame packed by firmware/mavlink
//       from pseudo-random field values, the JSON {"name","id","fields":{xml name: value}}.
//       With --key the frames are signed (link id 1, timestamps from 1000).
//   mavlink-codec-check decode [--key HEX64]
//       Reads hex frames (any whitespace between bytes; one or more frames a line), parses them
//       byte by byte and prints one JSON line per accepted frame, then {"stats":{...}} last.
//       With --key the parser requires signatures made with that key.
// Exit 0 on success, 2 on bad arguments or a line that is not hex (named on stderr).
#include <cctype>
#include <cinttypes>
#include <cmath>
#include <cstdio>
#include <cstring>
#include <optional>
#include <random>
#include <string>
#include <vector>

#include "firmware/mavlink/mavlink.hpp"

namespace mav = canopy::mavlink;

namespace {

constexpr int kExitUsage = 2;
constexpr uint64_t kFirstSignedTimestamp = 1000;
constexpr uint8_t kSignedLinkId = 1;
constexpr uint8_t kCheckSysId = 1, kCheckCompId = 1;

void usage(FILE* out) {
  std::fputs(
      "usage: mavlink-codec-check encode [--key HEX64] [--seed N]\n"
      "       mavlink-codec-check decode [--key HEX64]\n"
      "encode: one line per known message: frame hex, then its field values as JSON\n"
      "decode: hex frames on stdin -> one JSON line per accepted frame, then parser stats\n",
      out);
}

std::optional<std::array<uint8_t, mav::kSecretKeyLen>> parse_key(const char* hex) {
  std::array<uint8_t, mav::kSecretKeyLen> key{};
  if (std::strlen(hex) != 2 * key.size()) return std::nullopt;
  for (std::size_t i = 0; i < key.size(); ++i) {
    unsigned v = 0;
    if (std::sscanf(hex + 2 * i, "%2x", &v) != 1 || !std::isxdigit(static_cast<unsigned char>(hex[2 * i])) ||
        !std::isxdigit(static_cast<unsigned char>(hex[2 * i + 1])))
      return std::nullopt;
    key[i] = static_cast<uint8_t>(v);
  }
  return key;
}

// Prints one element of a field as JSON (uint64/int64 as strings: JSON numbers lose precision).
void print_element(std::string& out, mav::WireType t, const uint8_t* p) {
  char buf[48];
  switch (t) {
    case mav::WireType::kU8: std::snprintf(buf, sizeof buf, "%u", unsigned{*p}); break;
    case mav::WireType::kI8: { int8_t v; std::memcpy(&v, p, 1); std::snprintf(buf, sizeof buf, "%d", int{v}); break; }
    case mav::WireType::kU16: { uint16_t v; std::memcpy(&v, p, 2); std::snprintf(buf, sizeof buf, "%u", unsigned{v}); break; }
    case mav::WireType::kI16: { int16_t v; std::memcpy(&v, p, 2); std::snprintf(buf, sizeof buf, "%d", int{v}); break; }
    case mav::WireType::kU32: { uint32_t v; std::memcpy(&v, p, 4); std::snprintf(buf, sizeof buf, "%" PRIu32, v); break; }
    case mav::WireType::kI32: { int32_t v; std::memcpy(&v, p, 4); std::snprintf(buf, sizeof buf, "%" PRId32, v); break; }
    case mav::WireType::kU64: { uint64_t v; std::memcpy(&v, p, 8); std::snprintf(buf, sizeof buf, "\"%" PRIu64 "\"", v); break; }
    case mav::WireType::kI64: { int64_t v; std::memcpy(&v, p, 8); std::snprintf(buf, sizeof buf, "\"%" PRId64 "\"", v); break; }
    case mav::WireType::kFloat: { float v; std::memcpy(&v, p, 4); std::snprintf(buf, sizeof buf, "%.17g", double{v}); break; }
    case mav::WireType::kDouble: { double v; std::memcpy(&v, p, 8); std::snprintf(buf, sizeof buf, "%.17g", v); break; }
    case mav::WireType::kChar: std::snprintf(buf, sizeof buf, "%u", unsigned{*p}); break;
  }
  out += buf;
}

std::string fields_json(const mav::MessageInfo& info, const uint8_t* msg) {
  std::string out = "{";
  for (std::size_t i = 0; i < info.field_count; ++i) {
    const mav::FieldDef& f = info.fields[i];
    if (i > 0) out += ",";
    out += "\"";
    out += f.name;
    out += "\":";
    const uint8_t* p = msg + f.offset;
    if (f.type == mav::WireType::kChar) {   // a string up to the first NUL (printable ASCII here)
      out += "\"";
      for (std::size_t k = 0; k < f.count && p[k] != 0; ++k) out += static_cast<char>(p[k]);
      out += "\"";
    } else if (f.count > 1) {
      out += "[";
      for (std::size_t k = 0; k < f.count; ++k) {
        if (k > 0) out += ",";
        print_element(out, f.type, p + k * mav::wire_size(f.type));
      }
      out += "]";
    } else {
      print_element(out, f.type, p);
    }
  }
  return out + "}";
}

// Random but exactly representable values: integers over their whole range, finite floats, char
// arrays of printable ASCII (sometimes the full length, with no NUL).
void randomise(const mav::MessageInfo& info, uint8_t* msg, std::mt19937_64& rng) {
  for (std::size_t i = 0; i < info.field_count; ++i) {
    const mav::FieldDef& f = info.fields[i];
    uint8_t* p = msg + f.offset;
    if (f.type == mav::WireType::kChar) {
      const std::size_t n = rng() % 2 == 0 ? f.count : 1 + rng() % (f.count - 1);
      for (std::size_t k = 0; k < f.count; ++k) p[k] = k < n ? static_cast<uint8_t>('A' + rng() % 26) : 0;
      continue;
    }
    for (std::size_t k = 0; k < f.count; ++k) {
      uint8_t* e = p + k * mav::wire_size(f.type);
      if (f.type == mav::WireType::kFloat) {
        const float v = static_cast<float>(static_cast<int64_t>(rng() % 2000001) - 1000000) / 1024.0f;
        std::memcpy(e, &v, sizeof v);
      } else if (f.type == mav::WireType::kDouble) {
        const double v = static_cast<double>(static_cast<int64_t>(rng() % 2000001) - 1000000) / 4096.0;
        std::memcpy(e, &v, sizeof v);
      } else {
        const uint64_t v = rng();
        std::memcpy(e, &v, mav::wire_size(f.type));
      }
    }
  }
  // Non-zero last wire byte is not forced: truncation is part of what the other side must undo.
}

std::string hex_of(std::span<const uint8_t> b) {
  std::string s;
  char buf[3];
  for (uint8_t x : b) {
    std::snprintf(buf, sizeof buf, "%02x", x);
    s += buf;
  }
  return s;
}

int run_encode(std::optional<std::array<uint8_t, mav::kSecretKeyLen>> key, uint64_t seed) {
  std::mt19937_64 rng(seed);
  mav::Signer signer;
  if (key) {
    signer.key = *key;
    signer.link_id = kSignedLinkId;
    signer.timestamp = kFirstSignedTimestamp;
  }
  uint8_t seq = 0;
  for (const mav::MessageInfo* info : mav::known_messages()) {
    std::array<uint8_t, 256> msg{};
    randomise(*info, msg.data(), rng);
    std::array<uint8_t, mav::kMaxFrameLen> out{};
    auto n = mav::encode_frame(*info, msg.data(), {seq++, kCheckSysId, kCheckCompId}, out,
                               key ? &signer : nullptr);
    if (!n) {
      std::fprintf(stderr, "mavlink-codec-check: %s does not fit a frame\n", info->name);
      return 1;
    }
    std::printf("%s {\"name\":\"%s\",\"id\":%" PRIu32 ",\"fields\":%s}\n",
                hex_of(std::span<const uint8_t>(out.data(), *n)).c_str(), info->name, info->id,
                fields_json(*info, msg.data()).c_str());
  }
  return 0;
}

int run_decode(std::optional<std::array<uint8_t, mav::kSecretKeyLen>> key) {
  mav::Parser parser;
  mav::Verifier verifier;
  if (key) {
    verifier.key = *key;
    parser.set_verifier(&verifier);
  }
  auto print = [](const mav::Frame& f) {
    std::array<uint8_t, 256> msg{};
    mav::unpack_payload(*f.info, f.payload, msg.data());
    std::printf("{\"name\":\"%s\",\"id\":%" PRIu32 ",\"version\":%u,\"sysid\":%u,\"compid\":%u,\"seq\":%u,"
                "\"len\":%u,\"signed\":%s,\"fields\":%s}\n",
                f.info->name, f.msgid, unsigned{f.version}, unsigned{f.sysid}, unsigned{f.compid},
                unsigned{f.seq}, unsigned{f.len}, f.is_signed ? "true" : "false",
                fields_json(*f.info, msg.data()).c_str());
  };
  char line[4096];
  int line_no = 0;
  while (std::fgets(line, sizeof line, stdin) != nullptr) {
    ++line_no;
    if (std::strchr(line, '\n') == nullptr && !std::feof(stdin)) {
      std::fprintf(stderr, "mavlink-codec-check: line %d is longer than %zu characters\n", line_no, sizeof line - 1);
      return kExitUsage;
    }
    std::vector<uint8_t> bytes;
    int nibble = -1;
    for (const char* c = line; *c != '\0'; ++c) {
      if (std::isspace(static_cast<unsigned char>(*c))) continue;
      if (!std::isxdigit(static_cast<unsigned char>(*c))) {
        std::fprintf(stderr, "mavlink-codec-check: line %d: '%c' is not a hex digit\n", line_no, *c);
        return kExitUsage;
      }
      const int v = std::isdigit(static_cast<unsigned char>(*c)) ? *c - '0' : std::tolower(*c) - 'a' + 10;
      if (nibble < 0) {
        nibble = v;
      } else {
        bytes.push_back(static_cast<uint8_t>(nibble * 16 + v));
        nibble = -1;
      }
    }
    if (nibble >= 0) {
      std::fprintf(stderr, "mavlink-codec-check: line %d has an odd number of hex digits\n", line_no);
      return kExitUsage;
    }
    parser.feed(bytes, print);
  }
  parser.flush(print);
  const mav::ParserStats& s = parser.stats();
  std::printf("{\"stats\":{\"frames\":%" PRIu32 ",\"garbage_bytes\":%" PRIu32, s.frames.value, s.garbage_bytes.value);
  for (std::size_t i = 0; i < static_cast<std::size_t>(mav::Drop::kCount); ++i) {
    std::printf(",\"%s\":%" PRIu32, mav::drop_name(static_cast<mav::Drop>(i)), s.dropped[i].value);
  }
  std::printf("}}\n");
  return 0;
}

}  // namespace

int main(int argc, char** argv) {
  if (argc >= 2 && (std::strcmp(argv[1], "--help") == 0 || std::strcmp(argv[1], "-h") == 0)) {
    usage(stdout);
    return 0;
  }
  if (argc < 2 || (std::strcmp(argv[1], "encode") != 0 && std::strcmp(argv[1], "decode") != 0)) {
    usage(stderr);
    return kExitUsage;
  }
  const bool encode = std::strcmp(argv[1], "encode") == 0;
  std::optional<std::array<uint8_t, mav::kSecretKeyLen>> key;
  uint64_t seed = 1;
  for (int i = 2; i < argc; ++i) {
    if (std::strcmp(argv[i], "--key") == 0 && i + 1 < argc) {
      key = parse_key(argv[++i]);
      if (!key) {
        std::fprintf(stderr, "mavlink-codec-check: --key wants 64 hex digits (32 bytes), got '%s'\n", argv[i]);
        return kExitUsage;
      }
    } else if (encode && std::strcmp(argv[i], "--seed") == 0 && i + 1 < argc) {
      char* end = nullptr;
      seed = std::strtoull(argv[++i], &end, 10);
      if (end == argv[i] || *end != '\0') {
        std::fprintf(stderr, "mavlink-codec-check: --seed wants a decimal number, got '%s'\n", argv[i]);
        return kExitUsage;
      }
    } else {
      std::fprintf(stderr, "mavlink-codec-check: unknown or incomplete argument '%s'\n", argv[i]);
      usage(stderr);
      return kExitUsage;
    }
  }
  return encode ? run_encode(key, seed) : run_decode(key);
}

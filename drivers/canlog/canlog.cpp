// canlog: candump -L line reader/writer. See canlog.hpp.
#include "drivers/canlog/canlog.hpp"

#include <algorithm>
#include <cstring>

namespace canopy::canlog {
namespace {

constexpr uint64_t kUsPerSecond = 1'000'000ULL;
constexpr std::size_t kFractionDigits = 6;
constexpr std::size_t kMaxSecondsDigits = 12;
constexpr std::size_t kStdIdDigits = 3;
constexpr std::size_t kExtIdDigits = 8;
constexpr uint32_t kMaxStdId = 0x7FF;
constexpr uint32_t kMaxExtId = 0x1FFFFFFF;
constexpr std::array<uint8_t, 16> kFdLengths = {0, 1, 2, 3, 4, 5, 6, 7, 8, 12, 16, 20, 24, 32, 48, 64};
constexpr char kHex[] = "0123456789ABCDEF";

int hex_value(char c) {
  if (c >= '0' && c <= '9') return c - '0';
  if (c >= 'A' && c <= 'F') return c - 'A' + 10;
  if (c >= 'a' && c <= 'f') return c - 'a' + 10;
  return -1;
}
bool is_digit(char c) { return c >= '0' && c <= '9'; }
bool is_space(char c) { return c == ' ' || c == '\t'; }

Status<ParseError> error(ParseReason r, std::size_t column) { return unexpected(ParseError{r, 0, column}); }

// Appends to out at pos; false when it does not fit (leaving room for the NUL).
struct Out {
  std::span<char> buf;
  std::size_t pos = 0;
  bool ok = true;
  void put(char c) {
    if (pos + 1 >= buf.size()) {
      ok = false;
      return;
    }
    buf[pos++] = c;
  }
  void put_dec(uint64_t v, std::size_t min_digits) {
    char d[20];
    std::size_t n = 0;
    do {
      d[n++] = static_cast<char>('0' + v % 10);
      v /= 10;
    } while (v != 0 && n < sizeof d);
    while (n < min_digits && n < sizeof d) d[n++] = '0';
    while (n > 0) put(d[--n]);
  }
  void put_hex(uint32_t v, std::size_t digits) {
    for (std::size_t i = digits; i > 0; --i) put(kHex[(v >> (4 * (i - 1))) & 0xF]);
  }
};

}  // namespace

const char* parse_reason_name(ParseReason r) {
  switch (r) {
    case ParseReason::kBadTimestamp: return "bad timestamp (expected \"(seconds.microseconds)\")";
    case ParseReason::kBadInterface: return "missing or too long interface name";
    case ParseReason::kBadId: return "bad CAN ID (3 or 8 hex digits, at most 29 bits)";
    case ParseReason::kMissingHash: return "missing '#' after the CAN ID";
    case ParseReason::kRemoteFrame: return "remote (RTR) frames are not supported";
    case ParseReason::kOddHexDigits: return "odd number of hex digits in data";
    case ParseReason::kBadHex: return "non-hex character in data";
    case ParseReason::kBadFdFlags: return "CAN FD '##' must be followed by one hex flags digit";
    case ParseReason::kTooLong: return "too much data (classic 8, FD 64 bytes) or line too long";
    case ParseReason::kBadFdLength: return "CAN FD data length is not a DLC size (0-8,12,16,20,24,32,48,64)";
    case ParseReason::kTrailingText: return "unexpected text after the data";
  }
  return "?";
}

Status<ParseError> parse_line(std::string_view line, Record& out) {
  if (!line.empty() && line.back() == '\r') line.remove_suffix(1);
  if (line.size() > kMaxLineLength) return error(ParseReason::kTooLong, kMaxLineLength);
  out = Record{};
  std::size_t p = 0;
  const std::size_t n = line.size();
  // (seconds.microseconds)
  if (p >= n || line[p] != '(') return error(ParseReason::kBadTimestamp, p);
  ++p;
  uint64_t secs = 0;
  std::size_t digits = 0;
  while (p < n && is_digit(line[p]) && digits < kMaxSecondsDigits) {
    secs = secs * 10 + static_cast<uint64_t>(line[p] - '0');
    ++p;
    ++digits;
  }
  if (digits == 0 || p >= n || line[p] != '.') return error(ParseReason::kBadTimestamp, p);
  ++p;
  uint64_t usec = 0;
  for (std::size_t i = 0; i < kFractionDigits; ++i, ++p) {
    if (p >= n || !is_digit(line[p])) return error(ParseReason::kBadTimestamp, p);
    usec = usec * 10 + static_cast<uint64_t>(line[p] - '0');
  }
  if (p >= n || line[p] != ')') return error(ParseReason::kBadTimestamp, p);
  ++p;
  out.frame.timestamp_us = secs * kUsPerSecond + usec;
  // interface
  if (p >= n || !is_space(line[p])) return error(ParseReason::kBadInterface, p);
  while (p < n && is_space(line[p])) ++p;
  const std::size_t if_start = p;
  while (p < n && !is_space(line[p])) ++p;
  const std::size_t if_len = p - if_start;
  if (if_len == 0 || if_len > kMaxIfaceName) return error(ParseReason::kBadInterface, if_start);
  std::memcpy(out.iface.data(), line.data() + if_start, if_len);
  out.iface[if_len] = '\0';
  // ID#
  while (p < n && is_space(line[p])) ++p;
  const std::size_t id_start = p;
  uint32_t id = 0;
  while (p < n && line[p] != '#') {
    const int v = hex_value(line[p]);
    if (v < 0 || p - id_start >= kExtIdDigits) {
      return error(is_space(line[p]) ? ParseReason::kMissingHash : ParseReason::kBadId, p);
    }
    id = (id << 4) | static_cast<uint32_t>(v);
    ++p;
  }
  if (p >= n) return error(ParseReason::kMissingHash, p);
  const std::size_t id_digits = p - id_start;
  if (id_digits == kStdIdDigits) {
    out.extended = false;
    if (id > kMaxStdId) return error(ParseReason::kBadId, id_start);
  } else if (id_digits == kExtIdDigits) {
    if (id > kMaxExtId) return error(ParseReason::kBadId, id_start);
  } else {
    return error(ParseReason::kBadId, id_start);
  }
  out.frame.id = id;
  ++p;  // '#'
  if (p < n && line[p] == '#') {
    out.frame.fd = true;
    ++p;
    const int flags = p < n ? hex_value(line[p]) : -1;
    if (flags < 0) return error(ParseReason::kBadFdFlags, p);
    out.fd_flags = static_cast<uint8_t>(flags);
    ++p;
  } else if (p < n && (line[p] == 'R' || line[p] == 'r')) {
    return error(ParseReason::kRemoteFrame, p);
  }
  // data
  const std::size_t max = out.frame.fd ? hal::kCanFdMaxData : hal::kCanClassicMaxData;
  std::size_t len = 0;
  const std::size_t data_start = p;
  while (p < n && !is_space(line[p])) {
    const int hi = hex_value(line[p]);
    if (hi < 0) return error(ParseReason::kBadHex, p);
    if (p + 1 >= n || is_space(line[p + 1])) return error(ParseReason::kOddHexDigits, data_start);
    const int lo = hex_value(line[p + 1]);
    if (lo < 0) return error(ParseReason::kBadHex, p + 1);
    if (len >= max) return error(ParseReason::kTooLong, p);
    out.frame.data[len++] = static_cast<uint8_t>((hi << 4) | lo);
    p += 2;
  }
  if (p < n) return error(ParseReason::kTrailingText, p);
  if (out.frame.fd && std::find(kFdLengths.begin(), kFdLengths.end(), len) == kFdLengths.end()) {
    return error(ParseReason::kBadFdLength, data_start);
  }
  out.frame.len = static_cast<uint8_t>(len);
  return {};
}

std::size_t format_line(const Record& r, std::span<char> out) {
  if (out.empty()) return 0;
  Out o{out};
  o.put('(');
  o.put_dec(r.frame.timestamp_us / kUsPerSecond, 1);
  o.put('.');
  o.put_dec(r.frame.timestamp_us % kUsPerSecond, kFractionDigits);
  o.put(')');
  o.put(' ');
  for (std::size_t i = 0; i < kMaxIfaceName && r.iface[i] != '\0'; ++i) o.put(r.iface[i]);
  o.put(' ');
  o.put_hex(r.frame.id, r.extended ? kExtIdDigits : kStdIdDigits);
  o.put('#');
  const std::size_t max = r.frame.fd ? hal::kCanFdMaxData : hal::kCanClassicMaxData;
  if (r.frame.fd) {
    o.put('#');
    o.put(kHex[r.fd_flags & 0xF]);
  }
  for (std::size_t i = 0; i < std::min<std::size_t>(r.frame.len, max); ++i) o.put_hex(r.frame.data[i], 2);
  o.put('\n');
  if (!o.ok) {
    out[0] = '\0';
    return 0;
  }
  out[o.pos] = '\0';
  return o.pos;
}

Record make_record(const hal::CanFrame& frame, std::string_view iface) {
  Record r;
  r.frame = frame;
  r.extended = true;
  r.fd_flags = frame.fd ? static_cast<uint8_t>(kFdFlagBrs | kFdFlagFdf) : 0;
  const std::size_t n = std::min(iface.size(), kMaxIfaceName);
  std::memcpy(r.iface.data(), iface.data(), n);
  r.iface[n] = '\0';
  return r;
}

Expected<bool, ParseError> Reader::next(Record& out) {
  // Bounded: one iteration per line of the file.
  while (std::fgets(buf_.data(), static_cast<int>(buf_.size()), file_) != nullptr) {
    ++line_;
    std::size_t len = std::strlen(buf_.data());
    const bool complete = len > 0 && buf_[len - 1] == '\n';
    if (!complete && !std::feof(file_)) {
      // Longer than any valid line: report it and skip the rest of it.
      int c = 0;
      while ((c = std::fgetc(file_)) != EOF && c != '\n') {
      }
      return unexpected(ParseError{ParseReason::kTooLong, line_, kMaxLineLength});
    }
    if (complete) --len;
    std::string_view line(buf_.data(), len);
    if (!line.empty() && line.back() == '\r') line.remove_suffix(1);
    if (std::all_of(line.begin(), line.end(), is_space)) continue;
    const Status<ParseError> st = parse_line(line, out);
    if (!st) {
      ParseError e = st.error();
      e.line = line_;
      return unexpected(e);
    }
    return true;
  }
  return false;
}

bool Writer::write(const Record& record) {
  std::array<char, kMaxLineLength + 2> buf{};
  const std::size_t n = format_line(record, buf);
  if (n == 0) return false;
  if (std::fwrite(buf.data(), 1, n, file_) != n) return false;
  ++lines_;
  return true;
}

}  // namespace canopy::canlog

// canlog: reads and writes CAN logs in can-utils' `candump -L` line format, so captures made
// with candump can be decoded by Canopy and Canopy's own logs replayed with canplayer:
//   (1712345678.123456) vcan0 1F3E810A#0102030405060708        classic frame
//   (1712345678.123456) vcan0 1F3E810A##5<hex data>            CAN FD frame, flags nibble
// Malformed lines are rejected with their line number and a reason, never skipped silently.
// Host/Linux only (stdio); allocates nothing (fixed line buffer); no exceptions.
#pragma once

#include <array>
#include <cstddef>
#include <cstdint>
#include <cstdio>
#include <span>
#include <string_view>

#include "firmware/base/base.hpp"
#include "firmware/hal/hal.hpp"

namespace canopy::canlog {

inline constexpr std::size_t kMaxIfaceName = 15;   // IFNAMSIZ - 1
inline constexpr std::size_t kMaxLineLength = 200; // longest valid line is ~170 characters
inline constexpr uint8_t kFdFlagBrs = 0x1;         // CANFD_BRS (bit-rate switch)
inline constexpr uint8_t kFdFlagEsi = 0x2;         // CANFD_ESI
inline constexpr uint8_t kFdFlagFdf = 0x4;         // CANFD_FDF (Linux >= 5.14 sets it on FD frames)

struct Record {
  hal::CanFrame frame{};                    // frame.timestamp_us = log time in microseconds
  bool extended = true;                     // 8-digit ID; false: 3-digit 11-bit standard ID
  uint8_t fd_flags = 0;                     // FD only: the nibble after "##"
  std::array<char, kMaxIfaceName + 1> iface{};
};

enum class ParseReason : uint8_t {
  kBadTimestamp,     // not "(seconds.microseconds)" with 6 fraction digits
  kBadInterface,     // missing, or longer than 15 characters
  kBadId,            // not 3 (standard) or 8 (extended) hex digits, or beyond 29 bits
  kMissingHash,      // no '#' after the ID
  kRemoteFrame,      // "#R": remote frames carry no data and are not supported
  kOddHexDigits,     // data has an odd number of hex digits
  kBadHex,           // a data character is not a hex digit
  kBadFdFlags,       // "##" not followed by one hex flags digit
  kTooLong,          // classic > 8 bytes, FD > 64 bytes, or the line exceeds kMaxLineLength
  kBadFdLength,      // FD data length is not a CAN FD DLC size
  kTrailingText,     // something after the data
};
const char* parse_reason_name(ParseReason r);

struct ParseError {
  ParseReason reason = ParseReason::kBadTimestamp;
  std::size_t line = 0;       // 1-based line number (0 when parsing a single string)
  std::size_t column = 0;     // 0-based offset where the problem was found
};

// Parses one line (without the newline).
Status<ParseError> parse_line(std::string_view line, Record& out);
// Formats one record as a candump -L line with a trailing '\n'; returns the length written
// (0 if out is too small; kMaxLineLength is always enough). The FD flags nibble written is
// record.fd_flags (use kFdFlagBrs for frames sent with bit-rate switch).
std::size_t format_line(const Record& record, std::span<char> out);
// Convenience: a record from a frame on `iface`. FD frames get BRS|FDF ("##5"), which is what
// candump prints for them on current kernels.
Record make_record(const hal::CanFrame& frame, std::string_view iface);

// Reads a log line by line. Blank lines are skipped; any other malformed line stops with its
// line number and reason.
class Reader {
 public:
  explicit Reader(std::FILE* file) : file_(file) {}
  // true: `out` holds the next record; false: end of file. Error: line number + reason.
  Expected<bool, ParseError> next(Record& out);
  std::size_t line_number() const { return line_; }

 private:
  std::FILE* file_;
  std::size_t line_ = 0;
  std::array<char, kMaxLineLength + 2> buf_{};
};

// Writes records as candump -L lines. Returns false if the stream reported an error.
class Writer {
 public:
  explicit Writer(std::FILE* file) : file_(file) {}
  bool write(const Record& record);
  bool write(const hal::CanFrame& frame, std::string_view iface) { return write(make_record(frame, iface)); }
  std::size_t lines() const { return lines_; }

 private:
  std::FILE* file_;
  std::size_t lines_ = 0;
};

}  // namespace canopy::canlog

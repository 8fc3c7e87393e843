// candump -L reader/writer tests: exact line layout, round trips, and every rejection reason
// with its line number.
#include "drivers/canlog/canlog.hpp"
#include "firmware/dronecan/dronecan.hpp"

#include <gtest/gtest.h>

#include <cstdio>
#include <random>
#include <string>
#include <utility>
#include <vector>

namespace cl = canopy::canlog;
using canopy::hal::CanFrame;

TEST(Canlog, ParsesClassicLine) {
  cl::Record r;
  ASSERT_TRUE(cl::parse_line("(1712345678.123456) vcan0 1F3E810A#0102030405060708", r).has_value());
  EXPECT_EQ(r.frame.timestamp_us, 1712345678123456ULL);
  EXPECT_STREQ(r.iface.data(), "vcan0");
  EXPECT_EQ(r.frame.id, 0x1F3E810Au);
  EXPECT_TRUE(r.extended);
  EXPECT_FALSE(r.frame.fd);
  ASSERT_EQ(r.frame.len, 8);
  EXPECT_EQ(r.frame.data[0], 0x01);
  EXPECT_EQ(r.frame.data[7], 0x08);
}

TEST(Canlog, ParsesFdLineWithFlagsAndLowercaseHex) {
  std::string line = "(0.000001) can1 0803EB0A##1";
  for (int i = 0; i < 12; ++i) line += "ab";
  cl::Record r;
  ASSERT_TRUE(cl::parse_line(line, r).has_value());
  EXPECT_TRUE(r.frame.fd);
  EXPECT_EQ(r.fd_flags, cl::kFdFlagBrs);
  EXPECT_EQ(r.frame.len, 12);
  EXPECT_EQ(r.frame.data[11], 0xAB);
  EXPECT_EQ(r.frame.timestamp_us, 1u);
}

TEST(Canlog, ParsesStandardIdsAndEmptyFrames) {
  cl::Record r;
  ASSERT_TRUE(cl::parse_line("(5.500000) vcan0 123#", r).has_value());
  EXPECT_FALSE(r.extended);
  EXPECT_EQ(r.frame.id, 0x123u);
  EXPECT_EQ(r.frame.len, 0);
}

TEST(Canlog, FormatsExactlyAsCandump) {
  CanFrame f;
  f.timestamp_us = 1712345678000042ULL;
  f.id = 0x1003EB0A;
  f.len = 3;
  f.data[0] = 0xDE;
  f.data[1] = 0x0A;
  f.data[2] = 0xC1;
  char buf[cl::kMaxLineLength + 2];
  std::size_t n = cl::format_line(cl::make_record(f, "vcan0"), buf);
  EXPECT_EQ(std::string(buf, n), "(1712345678.000042) vcan0 1003EB0A#DE0AC1\n");
  f.fd = true;
  f.len = 12;
  n = cl::format_line(cl::make_record(f, "vcan0"), buf);
  EXPECT_EQ(std::string(buf, n), "(1712345678.000042) vcan0 1003EB0A##5DE0AC1000000000000000000\n");
  char tiny[10];
  EXPECT_EQ(cl::format_line(cl::make_record(f, "vcan0"), tiny), 0u);
}

TEST(Canlog, RandomFramesRoundTrip) {
  std::mt19937 rng(5);
  const uint8_t fd_lengths[] = {0, 1, 5, 8, 12, 16, 20, 24, 32, 48, 64};
  for (int i = 0; i < 500; ++i) {
    CanFrame f;
    f.timestamp_us = (static_cast<uint64_t>(rng()) << 20) | rng() % 1000000;
    f.id = rng() & 0x1FFFFFFF;
    f.fd = rng() & 1;
    f.len = f.fd ? fd_lengths[rng() % 11] : static_cast<uint8_t>(rng() % 9);
    for (std::size_t k = 0; k < f.len; ++k) f.data[k] = static_cast<uint8_t>(rng());
    char buf[cl::kMaxLineLength + 2];
    const std::size_t n = cl::format_line(cl::make_record(f, "vcan0"), buf);
    ASSERT_GT(n, 0u);
    cl::Record r;
    ASSERT_TRUE(cl::parse_line(std::string_view(buf, n - 1), r).has_value()) << buf;
    EXPECT_EQ(r.frame.timestamp_us, f.timestamp_us);
    EXPECT_EQ(r.frame.id, f.id);
    EXPECT_EQ(r.frame.fd, f.fd);
    ASSERT_EQ(r.frame.len, f.len);
    EXPECT_TRUE(std::equal(f.data.begin(), f.data.begin() + f.len, r.frame.data.begin()));
  }
}

TEST(Canlog, MalformedLinesAreRejectedWithReason) {
  const std::vector<std::pair<const char*, cl::ParseReason>> cases = {
      {"1712345678.123456 vcan0 1F3E810A#00", cl::ParseReason::kBadTimestamp},
      {"(1712345678.1234) vcan0 1F3E810A#00", cl::ParseReason::kBadTimestamp},
      {"(1712345678.123456)vcan0 1F3E810A#00", cl::ParseReason::kBadInterface},
      {"(1.000000) averyveryverylonginterface 1F3E810A#00", cl::ParseReason::kBadInterface},
      {"(1.000000) vcan0 1F3E810#00", cl::ParseReason::kBadId},
      {"(1.000000) vcan0 3F3E810A#00", cl::ParseReason::kBadId},
      {"(1.000000) vcan0 1F3E81GA#00", cl::ParseReason::kBadId},
      {"(1.000000) vcan0 800#00", cl::ParseReason::kBadId},
      {"(1.000000) vcan0 1F3E810A", cl::ParseReason::kMissingHash},
      {"(1.000000) vcan0 1F3E810A#R", cl::ParseReason::kRemoteFrame},
      {"(1.000000) vcan0 1F3E810A#001", cl::ParseReason::kOddHexDigits},
      {"(1.000000) vcan0 1F3E810A#00ZZ", cl::ParseReason::kBadHex},
      {"(1.000000) vcan0 1F3E810A##", cl::ParseReason::kBadFdFlags},
      {"(1.000000) vcan0 1F3E810A##X00", cl::ParseReason::kBadFdFlags},
      {"(1.000000) vcan0 1F3E810A#000102030405060708", cl::ParseReason::kTooLong},
      {"(1.000000) vcan0 1F3E810A##1000102030405060708", cl::ParseReason::kBadFdLength},
      {"(1.000000) vcan0 1F3E810A#0001 extra", cl::ParseReason::kTrailingText},
  };
  for (const auto& [line, reason] : cases) {
    cl::Record r;
    const auto st = cl::parse_line(line, r);
    ASSERT_FALSE(st.has_value()) << line;
    EXPECT_EQ(st.error().reason, reason) << line << " -> " << cl::parse_reason_name(st.error().reason);
  }
  std::string huge = "(1.000000) vcan0 1F3E810A##1" + std::string(300, '0');
  cl::Record r;
  EXPECT_EQ(cl::parse_line(huge, r).error().reason, cl::ParseReason::kTooLong);
}

TEST(Canlog, ReaderReportsTheLineNumberOfTheBadLine) {
  std::FILE* f = std::tmpfile();
  ASSERT_NE(f, nullptr);
  std::fputs("(1.000000) vcan0 1003EB0A#C0\n\n(1.000100) vcan0 1003EB0A##1C1\r\n(1.000200) vcan0 XYZ\n", f);
  std::rewind(f);
  cl::Reader reader(f);
  cl::Record r;
  auto a = reader.next(r);
  ASSERT_TRUE(a.has_value() && *a);
  auto b = reader.next(r);
  ASSERT_TRUE(b.has_value() && *b);   // blank line skipped, CRLF accepted
  EXPECT_EQ(reader.line_number(), 3u);
  EXPECT_TRUE(r.frame.fd);
  auto c = reader.next(r);
  ASSERT_FALSE(c.has_value());
  EXPECT_EQ(c.error().line, 4u);
  EXPECT_EQ(c.error().reason, cl::ParseReason::kBadId);
  std::fclose(f);
}

TEST(Canlog, OverlongLineIsAnErrorAndReadingContinuesAfterIt) {
  std::FILE* f = std::tmpfile();
  ASSERT_NE(f, nullptr);
  std::fputs(("(1.000000) vcan0 1003EB0A#" + std::string(400, 'A') + "\n").c_str(), f);
  std::fputs("(2.000000) vcan0 1003EB0A#C0\n", f);
  std::rewind(f);
  cl::Reader reader(f);
  cl::Record r;
  auto a = reader.next(r);
  ASSERT_FALSE(a.has_value());
  EXPECT_EQ(a.error().reason, cl::ParseReason::kTooLong);
  EXPECT_EQ(a.error().line, 1u);
  auto b = reader.next(r);
  ASSERT_TRUE(b.has_value() && *b);
  EXPECT_EQ(r.frame.timestamp_us, 2000000u);
  auto end = reader.next(r);
  ASSERT_TRUE(end.has_value());
  EXPECT_FALSE(*end);
  std::fclose(f);
}

TEST(Canlog, WriterOutputReadsBack) {
  std::FILE* f = std::tmpfile();
  ASSERT_NE(f, nullptr);
  cl::Writer w(f);
  for (uint32_t i = 0; i < 20; ++i) {
    CanFrame fr;
    fr.timestamp_us = 1000000u * i + i;
    fr.id = 0x1003EB00u | i;
    fr.fd = (i % 2) == 0;
    fr.len = fr.fd ? 64 : 8;
    fr.data[0] = static_cast<uint8_t>(i);
    ASSERT_TRUE(w.write(fr, "vcan0"));
  }
  EXPECT_EQ(w.lines(), 20u);
  std::rewind(f);
  cl::Reader reader(f);
  cl::Record r;
  uint32_t n = 0;
  while (true) {
    auto got = reader.next(r);
    ASSERT_TRUE(got.has_value());
    if (!*got) break;
    EXPECT_EQ(r.frame.id & 0xFF, n);
    EXPECT_EQ(r.frame.data[0], n);
    EXPECT_EQ(r.frame.fd, n % 2 == 0);
    ++n;
  }
  EXPECT_EQ(n, 20u);
  std::fclose(f);
}

// Lines written by the real candump -L (can-utils 2020.11, Linux 6.1 in UML) while tests/bus ran:
// step 1's ESC Status from node 20 (classic, 3 frames) and RawIMU from node 10 (one FD frame).
TEST(Canlog, RealCandumpLinesDecodeWithTheDronecanCodec) {
  const char* lines[] = {
      "(1797039188.869895) vcan0 08040A14#8D4C000000000080",
      "(1797039188.869897) vcan0 08040A14#4C00000000000020",
      "(1797039188.869898) vcan0 08040A14#000040",
      "(1797039188.869908) vcan0 0803EB0A##5E80300000000006F12833A000000000000000000000000000000000000"
      "00000000E8C800000000000000000000000000000000000000000000000000000000C0",
  };
  canopy::dronecan::Reassembler rx;
  std::vector<canopy::dronecan::AnyMessage> got;
  for (const char* l : lines) {
    cl::Record r;
    ASSERT_TRUE(cl::parse_line(l, r).has_value()) << l;
    canopy::dronecan::Transfer t;
    if (rx.accept(r.frame, r.frame.timestamp_us, t) == canopy::dronecan::RxResult::kComplete) {
      canopy::dronecan::AnyMessage m;
      ASSERT_TRUE(canopy::dronecan::decode_any(t, m).has_value());
      got.push_back(m);
    }
  }
  EXPECT_EQ(rx.stats().total_rejected(), 0u);  // CRC 0x4C8D and toggles of the ESC Status check out
  ASSERT_EQ(got.size(), 2u);
  const auto& esc = std::get<canopy::dronecan::EscStatus>(got[0]);
  EXPECT_EQ(esc.voltage, 16.0f);
  EXPECT_EQ(esc.esc_index, 0);
  const auto& imu = std::get<canopy::dronecan::RawImu>(got[1]);
  EXPECT_EQ(imu.timestamp_us, 1000u);
  EXPECT_EQ(imu.integration_interval_s, 0.001f);
  EXPECT_NEAR(imu.accelerometer_latest[2], -9.81f, 0.005f);
}

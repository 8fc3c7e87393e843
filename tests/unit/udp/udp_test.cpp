// udp: the link spec (defaults, every bad part named) and two endpoints exchanging datagrams
// over loopback.
#include "drivers/udp/udp.hpp"

#include <gtest/gtest.h>

#include <unistd.h>

#include <string>

namespace udp = canopy::udp;

TEST(UdpSpec, DefaultsAreLoopbackToTheGroundStationPort) {
  udp::ErrorText why{};
  const auto s = udp::parse_spec("udp:14580", why);
  ASSERT_TRUE(s) << why.data();
  EXPECT_EQ(s->bind_port, 14580);
  EXPECT_STREQ(s->bind_host.data(), "127.0.0.1");
  EXPECT_STREQ(s->remote_host.data(), "127.0.0.1");
  EXPECT_EQ(s->remote_port, 14550);
}

TEST(UdpSpec, ARemoteAddressOtherThanLoopbackBindsAllInterfaces) {
  udp::ErrorText why{};
  const auto s = udp::parse_spec("udp:14581:192.168.1.20:14551", why);
  ASSERT_TRUE(s) << why.data();
  EXPECT_EQ(s->bind_port, 14581);
  EXPECT_STREQ(s->remote_host.data(), "192.168.1.20");
  EXPECT_EQ(s->remote_port, 14551);
  EXPECT_STREQ(s->bind_host.data(), "0.0.0.0");
}

TEST(UdpSpec, BadSpecsNameTheProblem) {
  const std::pair<const char*, const char*> cases[] = {
      {"tcp:14580", "not a udp"},
      {"udp:", "bind port"},
      {"udp:0", "bind port"},
      {"udp:65536", "bind port"},
      {"udp:14x80", "bind port"},
      {"udp:14580:127.0.0.1", "HOST:PORT"},
      {"udp:14580:localhost:14550", "IPv4"},
      {"udp:14580:127.0.0.1:", "remote port"},
      {"udp:14580:127.0.0.1:99999", "remote port"},
  };
  for (const auto& [spec, expect] : cases) {
    udp::ErrorText why{};
    EXPECT_FALSE(udp::parse_spec(spec, why)) << spec;
    EXPECT_NE(std::string(why.data()).find(expect), std::string::npos) << spec << ": " << why.data();
  }
}

TEST(UdpEndpoint, TwoEndpointsExchangeDatagramsOverLoopback) {
  udp::ErrorText why{};
  // Ports from the test's pid keep parallel runs apart; a pair some other socket holds is skipped.
  udp::Endpoint ea, eb;
  unsigned base = 0;
  for (unsigned k = 0; k < 32 && !eb.is_open(); ++k) {
    base = 20000 + static_cast<unsigned>((::getpid() * 7 + k * 2) % 20000);
    const auto a = udp::parse_spec("udp:" + std::to_string(base) + ":127.0.0.1:" + std::to_string(base + 1), why);
    const auto b = udp::parse_spec("udp:" + std::to_string(base + 1) + ":127.0.0.1:" + std::to_string(base), why);
    ASSERT_TRUE(a && b) << why.data();
    if (ea.open(*a, why) && !eb.open(*b, why)) ea.close();
  }
  ASSERT_TRUE(ea.is_open() && eb.is_open()) << why.data();
  std::array<uint8_t, 64> buf{};
  EXPECT_EQ(eb.receive(buf), 0u);   // nothing yet: does not block
  const uint8_t msg[] = {0xFD, 1, 2, 3};
  ASSERT_TRUE(ea.send(msg));
  std::size_t n = 0;
  for (int i = 0; i < 1000 && n == 0; ++i) n = eb.receive(buf);
  ASSERT_EQ(n, sizeof msg);
  EXPECT_EQ(buf[0], 0xFD);
  EXPECT_EQ(buf[3], 3);
  // The same port twice is refused with the address named.
  const auto again_spec = udp::parse_spec("udp:" + std::to_string(base), why);
  ASSERT_TRUE(again_spec) << why.data();
  udp::Endpoint again;
  EXPECT_FALSE(again.open(*again_spec, why));
  EXPECT_NE(std::string(why.data()).find(std::to_string(base)), std::string::npos) << why.data();
}

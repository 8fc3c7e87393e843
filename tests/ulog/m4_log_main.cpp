// The synthetic flight logged by firmware/ulog on a Cortex-M4 (QEMU netduinoplus2 = STM32F405,
// built with arm-none-eabi-g++ by m4_qemu_log.sh): one second at 1 kHz into a RAM sink (QEMU
// models no flash chip), then the log streamed over USART1 as hex lines
//   ULOGHEX <up to 64 bytes as hex>   ...   ULOGEND <bytes> <dropped messages> <stop reason>
// for the host to rebuild the .ulg and read it with @foxglove/ulog.
#include <cstdint>
#include <cstring>

#include "firmware/params/params.hpp"
#include "firmware/ulog/ulog.hpp"
#include "sitl/log/synth_topics.hpp"

namespace canopy { [[noreturn]] void assert_failed(const char*, int, const char*) { while (true) {} } }
namespace {
constexpr uint32_t kTicks = 1000;
constexpr uint32_t kDrainEvery = 20;
constexpr std::size_t kLogBytes = 48 * 1024;
constexpr std::size_t kHexBytesPerLine = 64;
volatile uint32_t& reg(uintptr_t a) { return *reinterpret_cast<volatile uint32_t*>(a); }
constexpr uintptr_t kUsart1 = 0x40011000;
void putc_(char c) { while (!(reg(kUsart1) & (1u << 7))) {} reg(kUsart1 + 4) = static_cast<uint8_t>(c); }
void puts_(const char* s) { while (*s) putc_(*s++); }
void hex8(uint8_t v) { const char* d = "0123456789abcdef"; putc_(d[v >> 4]); putc_(d[v & 15]); }
void hex32(uint32_t v) { for (int i = 3; i >= 0; --i) hex8(static_cast<uint8_t>(v >> (8 * i))); }

class RamSink final : public canopy::ulog::Sink {
 public:
  canopy::Status<canopy::ulog::Error> write(std::span<const uint8_t> b) override {
    if (b.size() > kLogBytes - size) return canopy::unexpected(canopy::ulog::Error::kSinkFull);
    std::memcpy(buf + size, b.data(), b.size());
    size += b.size();
    return {};
  }
  uint8_t buf[kLogBytes];
  std::size_t size = 0;
};
alignas(8) uint8_t g_ring[16384];
canopy::sitl::log::SynthFlight g_flight;
canopy::ulog::Logger g_logger;
canopy::params::ParamStore g_params;
RamSink g_sink;
}  // namespace

extern "C" int canopy_board_main() {
  reg(0x40023844) |= (1u << 4);                   // RCC APB2ENR USART1EN
  reg(kUsart1 + 0x0C) = (1u << 13) | (1u << 3);   // UE | TE
  namespace ulog = canopy::ulog;
  bool ok = g_params.add_group(canopy::sitl::log::kSynthParams).has_value() && g_logger.init(g_ring).has_value();
  for (const auto& t : canopy::sitl::log::topics(g_flight)) ok = ok && g_logger.add_from_profile(*t.desc, t.latest).has_value();
  g_logger.set_params(&g_params);
  ok = ok && g_logger.add_info({"sys_name", "Canopy"}).has_value() && g_logger.add_info({"ver_hw", "MATEKF405"}).has_value();
  ok = ok && g_logger.start(1'000'000, g_sink).has_value();
  if (!ok) { puts_("ULOGFAIL setup\n"); while (true) {} }
  for (uint32_t k = 0; k < kTicks; ++k) {
    const uint64_t now = 1'000'000 + uint64_t{k} * 1000;
    g_flight.step(k, now);
    if (k == 500) (void)g_params.set_float("rate_roll_p", 0.18f);
    if (k == 700) g_logger.text(ulog::LogLevel::kWarning, now, "failsafe: battery low, landing");
    g_logger.tick(now);
    if (k % kDrainEvery == kDrainEvery - 1) g_logger.drain(now);
  }
  g_logger.finish(1'000'000 + uint64_t{kTicks} * 1000);
  for (std::size_t i = 0; i < g_sink.size; i += kHexBytesPerLine) {
    puts_("ULOGHEX ");
    for (std::size_t j = i; j < i + kHexBytesPerLine && j < g_sink.size; ++j) hex8(g_sink.buf[j]);
    putc_('\n');
  }
  puts_("ULOGEND ");
  hex32(static_cast<uint32_t>(g_sink.size));
  putc_(' ');
  hex32(g_logger.stats().dropped_messages);
  putc_(' ');
  puts_(ulog::to_string(g_logger.stats().stop_reason));
  putc_('\n');
  while (true) {}
}

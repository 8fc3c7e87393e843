#include "drivers/spi/spi.hpp"

#include <array>

namespace canopy::spi {

bool read_registers(Device& dev, uint8_t reg, std::span<uint8_t> out) {
  if (out.size() > kMaxBurst) return false;
  std::array<uint8_t, kMaxBurst + 1> tx{};
  std::array<uint8_t, kMaxBurst + 1> rx{};
  tx[0] = static_cast<uint8_t>(reg | kReadFlag);
  const std::size_t n = out.size() + 1;
  if (!dev.transfer(std::span<const uint8_t>(tx.data(), n), std::span<uint8_t>(rx.data(), n))) {
    return false;
  }
  for (std::size_t i = 0; i < out.size(); ++i) out[i] = rx[i + 1];
  return true;
}

bool write_register(Device& dev, uint8_t reg, uint8_t value) {
  const std::array<uint8_t, 2> tx{static_cast<uint8_t>(reg & ~kReadFlag), value};
  std::array<uint8_t, 2> rx{};
  return dev.transfer(tx, rx);
}

}  // namespace canopy::spi

// Register-level fakes for the STM32 drivers: a sparse register file with optional device
// models that intercept reads/writes of their address range (RCC, USART, SPI, bxCAN, flash
// interface, DMA), and a write log so tests can check the order of register accesses.
#pragma once

#include <cstdint>
#include <map>
#include <utility>
#include <vector>

#include "drivers/stm32/stm32.hpp"

namespace canopy::test {

class RegisterModel {
 public:
  virtual ~RegisterModel() = default;
  // Return true when the access belongs to this model (value in/out).
  virtual bool read(uintptr_t addr, uint32_t& value) = 0;
  virtual bool write(uintptr_t addr, uint32_t value) = 0;
};

class FakeMmio final : public stm32::Mmio {
 public:
  uint32_t read32(uintptr_t addr) override {
    ++reads;
    uint32_t v = 0;
    for (RegisterModel* m : models) {
      if (m->read(addr, v)) return v;
    }
    auto it = regs.find(addr);
    return it == regs.end() ? 0 : it->second;
  }
  void write32(uintptr_t addr, uint32_t value) override {
    log.emplace_back(addr, value);
    for (RegisterModel* m : models) {
      if (m->write(addr, value)) return;
    }
    regs[addr] = value;
  }
  uint32_t peek(uintptr_t addr) const {
    auto it = regs.find(addr);
    return it == regs.end() ? 0 : it->second;
  }
  void poke(uintptr_t addr, uint32_t value) { regs[addr] = value; }
  // Index of the first logged write of `value` to `addr` (or -1).
  int find_write(uintptr_t addr, uint32_t value) const {
    for (std::size_t i = 0; i < log.size(); ++i) {
      if (log[i].first == addr && log[i].second == value) return static_cast<int>(i);
    }
    return -1;
  }
  int count_writes(uintptr_t addr) const {
    int n = 0;
    for (const auto& w : log) n += (w.first == addr) ? 1 : 0;
    return n;
  }

  std::map<uintptr_t, uint32_t> regs;
  std::vector<RegisterModel*> models;
  std::vector<std::pair<uintptr_t, uint32_t>> log;
  uint64_t reads = 0;
};

}  // namespace canopy::test

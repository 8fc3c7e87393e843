// Test support: an in-memory hal::Storage (starts erased, 0xFF like flash) with fault injection.
#pragma once

#include <cstddef>
#include <cstring>
#include <span>
#include <vector>

#include "firmware/hal/hal.hpp"

namespace canopy::test {

class MemoryStorage final : public hal::Storage {
 public:
  explicit MemoryStorage(std::size_t bytes) : data_(bytes, std::byte{0xFF}) {}
  std::size_t size() const override { return data_.size(); }
  bool read(std::size_t offset, std::span<std::byte> out) override {
    ++reads;
    if (fail_reads || offset > data_.size() || out.size() > data_.size() - offset) return false;
    std::memcpy(out.data(), data_.data() + offset, out.size());
    return true;
  }
  bool write(std::size_t offset, std::span<const std::byte> in) override {
    ++writes;
    if (fail_writes || offset > data_.size() || in.size() > data_.size() - offset) return false;
    std::memcpy(data_.data() + offset, in.data(), in.size());
    return true;
  }
  std::vector<std::byte>& bytes() { return data_; }
  void flip_bit(std::size_t byte, unsigned bit) {
    data_.at(byte) ^= static_cast<std::byte>(1u << bit);
  }

  bool fail_reads = false;
  bool fail_writes = false;
  int reads = 0;
  int writes = 0;

 private:
  std::vector<std::byte> data_;
};

}  // namespace canopy::test

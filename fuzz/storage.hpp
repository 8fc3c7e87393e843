// fuzz: an in-memory hal::Storage for the CLI and parameter targets (starts erased, 0xFF).
#pragma once

#include <cstddef>
#include <cstring>
#include <span>
#include <vector>

#include "firmware/hal/hal.hpp"
#include "firmware/params/params.hpp"

namespace canopy::fuzz {

class MemoryStorage final : public hal::Storage {
 public:
  explicit MemoryStorage(std::size_t bytes) : data_(bytes, std::byte{0xFF}) {}
  std::size_t size() const override { return data_.size(); }
  bool read(std::size_t offset, std::span<std::byte> out) override {
    if (offset > data_.size() || out.size() > data_.size() - offset) return false;
    std::memcpy(out.data(), data_.data() + offset, out.size());
    return true;
  }
  bool write(std::size_t offset, std::span<const std::byte> in) override {
    if (offset > data_.size() || in.size() > data_.size() - offset) return false;
    std::memcpy(data_.data() + offset, in.data(), in.size());
    return true;
  }
  std::vector<std::byte>& bytes() { return data_; }

 private:
  std::vector<std::byte> data_;
};

// One parameter of each type and range shape the CLI and the storage image must handle.
inline constexpr const char* kFuzzModes[] = {"RATE", "ANGLE", "ALTHOLD"};
inline constexpr params::ParamDef kFuzzParams[] = {
    params::int_param("loop_rate", 1000, 100, 8000, "Hz", "int"),
    params::int_param("offset_us", 0, -1000000, 1000000, "us", "signed int"),
    params::float_param("rate_roll_p", 0.15f, 0.0f, 1.0f, "", "float"),
    params::float_param("hover_thr", 0.5f, 0.05f, 0.95f, "", "float"),
    params::float_param("big", 0.0f, -3.0e38f, 3.0e38f, "", "float near FLT_MAX"),
    params::bool_param("airmode", true, "bool"),
    params::enum_param("mode_default", 1, kFuzzModes, "enum"),
};

}  // namespace canopy::fuzz

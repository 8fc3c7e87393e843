// fuzz: libFuzzer targets for every parser that takes bytes from outside (issue 25 item 7):
// DroneCAN frames (reassembler + every decoder), MTRL model files, mission scripts, airframe
// JSON, CLI lines with `set` values, the parameter storage image, HIL sample frames, PPM
// images, MAVLink bytes (parser, unpacking, pack/parse round trip). Each target is one file `<parser>_fuzz.cpp` defining LLVMFuzzerTestOneInput; built
// only by the `fuzz` preset (clang, -fsanitize=fuzzer,address,undefined), seeds in
// fuzz/corpus/<target>/, run for a bounded time by scripts/fuzz (docs/reliability.md).
// A crash found here becomes a regression test in the normal suite (tests/unit, tests/nn).
// This header holds what several targets share: a byte reader that never reads past the end.
#pragma once

#include <cstddef>
#include <cstdint>
#include <cstring>
#include <span>
#include <string_view>

namespace canopy::fuzz {

// Consumes the fuzzer's bytes front to back; past the end every read returns zeros.
class Bytes {
 public:
  Bytes(const uint8_t* data, std::size_t size) : data_(data), size_(size) {}
  bool empty() const { return at_ >= size_; }
  std::size_t left() const { return at_ < size_ ? size_ - at_ : 0; }
  uint8_t u8() { return at_ < size_ ? data_[at_++] : 0; }
  uint32_t u32() {
    uint32_t v = 0;
    for (int i = 0; i < 4; ++i) v |= static_cast<uint32_t>(u8()) << (8 * i);
    return v;
  }
  // Up to n bytes (fewer at the end).
  std::span<const uint8_t> take(std::size_t n) {
    const std::size_t k = n < left() ? n : left();
    const std::span<const uint8_t> s(data_ + at_, k);
    at_ += k;
    return s;
  }
  std::string_view rest_as_text() {
    const std::span<const uint8_t> s = take(left());
    return {reinterpret_cast<const char*>(s.data()), s.size()};
  }

 private:
  const uint8_t* data_;
  std::size_t size_;
  std::size_t at_ = 0;
};

}  // namespace canopy::fuzz

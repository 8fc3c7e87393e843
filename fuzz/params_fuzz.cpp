// The parameter storage image (flash or file): any bytes load as values or as defaults with a
// reason, never a value out of range. Odd first byte: the header's CRC is fixed up first, so
// the records behind it are reached too.
#include <cstring>

#include "firmware/params/params.hpp"
#include "fuzz/fuzz.hpp"
#include "fuzz/storage.hpp"

extern "C" int LLVMFuzzerTestOneInput(const uint8_t* data, std::size_t size) {
  using namespace canopy;
  if (size == 0) return 0;
  const bool fix_crc = (data[0] & 1u) != 0;
  fuzz::MemoryStorage storage(size - 1);
  if (size > 1) std::memcpy(storage.bytes().data(), data + 1, size - 1);
  std::vector<std::byte>& b = storage.bytes();
  constexpr std::size_t kHeader = 16;
  if (fix_crc && b.size() >= kHeader) {
    // {u32 magic, u16 version, u16 count, u32 payload bytes, u32 CRC over bytes 0..11 + payload}
    uint32_t payload = 0;
    std::memcpy(&payload, b.data() + 8, 4);
    if (payload <= b.size() - kHeader) {
      uint32_t st = params::crc32_update(0xFFFFFFFFu, std::span<const std::byte>(b.data(), 12));
      st = params::crc32_update(st, std::span<const std::byte>(b.data() + kHeader, payload));
      const uint32_t crc = params::crc32_final(st);
      std::memcpy(b.data() + 12, &crc, 4);
    }
  }
  params::ParamStore store;
  if (!store.add_group(fuzz::kFuzzParams)) __builtin_trap();
  (void)store.load(storage);
  for (std::size_t i = 0; i < store.size(); ++i) {
    const params::ParamDef& d = store.def(i);
    if (d.type == params::Type::kFloat) {
      const float v = *store.get_float(d.name);
      if (!(v >= d.min_f && v <= d.max_f)) __builtin_trap();
    } else if (d.type == params::Type::kInt32) {
      const int32_t v = *store.get_int(d.name);
      if (v < d.min_i || v > d.max_i) __builtin_trap();
    }
  }
  return 0;
}

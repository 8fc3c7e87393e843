// MTRL model files (nn/format): decode() validates a file in place or names the problem.
// First byte even: the rest is the file. Odd: the rest patches a valid random f405 int8 model
// (records of [offset u32][byte]: offsets with the top bit set land in the header and tensor
// table, the rest anywhere), and the trailing CRC is fixed up, so the checks behind the CRC
// (tensor table, shapes, quantisation, data ranges) see the damage.
#include <array>
#include <cstring>
#include <utility>
#include <vector>

#include "fuzz/fuzz.hpp"
#include "nn/format/format.hpp"
#include "nn/tools/tools.hpp"

namespace {

using namespace canopy::nn;

constexpr std::size_t kTableRegion = 4096;   // header + tensor table and quant records

const std::vector<std::byte>& valid_model() {
  static const std::vector<std::byte> m = tools::encode_int8_model(tools::random_int8_model(kPresetF405, 1));
  return m;
}

void check(std::span<const std::byte> file) {
  const auto peek = format::peek_preset(file);
  const Preset& p = peek ? **peek : kPresetF405;
  const auto view = format::decode(file, p);
  if (!view && view.error().what()[0] == '\0') __builtin_trap();   // a refusal names the problem
  (void)format::decode(file, p, format::ModelKind::int8);
  (void)format::decode(file, p, format::ModelKind::float32);
}

}  // namespace

extern "C" int LLVMFuzzerTestOneInput(const uint8_t* data, std::size_t size) {
  canopy::fuzz::Bytes in(data, size);
  const bool patch = (in.u8() & 1u) != 0;
  if (!patch) {
    const std::span<const uint8_t> rest = in.take(in.left());
    const tools::AlignedBytes file = tools::to_aligned(std::as_bytes(rest));
    check(std::span<const std::byte>(file.data(), file.size()));
    return 0;
  }
  // One aligned copy of the valid model, patched in place and restored afterwards (a 500 KB
  // copy per input would dominate the run time).
  static tools::AlignedBytes file = tools::to_aligned(valid_model());
  const std::size_t n = file.size();
  constexpr int kMaxPatches = 64;
  std::array<std::pair<std::size_t, std::byte>, kMaxPatches + 1> undo{};
  int patches = 0;
  for (; patches < kMaxPatches && in.left() >= 5; ++patches) {
    const uint32_t off = in.u32();
    const uint8_t v = in.u8();
    const std::size_t at = (off & 0x80000000u) != 0 ? (off & 0x7FFFFFFFu) % kTableRegion : off % n;
    undo[static_cast<std::size_t>(patches)] = {at, file.data()[at]};
    file.data()[at] = static_cast<std::byte>(v);
  }
  std::byte* crc_at = file.data() + n - format::kCrcBytes;
  std::array<std::byte, format::kCrcBytes> old_crc{};
  std::memcpy(old_crc.data(), crc_at, format::kCrcBytes);
  const uint32_t crc = format::crc32(std::span<const std::byte>(file.data(), n - format::kCrcBytes));
  std::memcpy(crc_at, &crc, format::kCrcBytes);
  const auto view = format::decode(std::span<const std::byte>(file.data(), n), kPresetF405);
  if (!view && view.error().what()[0] == '\0') __builtin_trap();
  std::memcpy(crc_at, old_crc.data(), format::kCrcBytes);
  for (int k = patches - 1; k >= 0; --k) file.data()[undo[static_cast<std::size_t>(k)].first] = undo[static_cast<std::size_t>(k)].second;
  return 0;
}

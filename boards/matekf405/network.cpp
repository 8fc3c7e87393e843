// boot_network(): the embedded model through format::decode (magic, CRC, preset, topology,
// tensor table, quantisation) and Int8Engine::prepare (multipliers, accumulator bounds).
#include "boards/matekf405/network.hpp"

#include <array>
#include <cstdio>
#include <span>

#include "boards/matekf405/ccm.hpp"
#include "nn/format/format.hpp"

// model_blob.cpp: the model file's bytes in flash (kDataAlignment-aligned), empty when the
// image was built without one.
extern "C" const unsigned char canopy_f405_model_begin[];
extern "C" const unsigned char canopy_f405_model_end[];

namespace canopy::boards::matekf405 {
namespace {
constexpr std::size_t kRefusalChars = 200;
nn::Int8Engine g_engine;
nn::format::ModelView g_view;
std::array<char, kRefusalChars> g_refusal{};
NetworkBoot g_boot;
bool g_booted = false;
}  // namespace

const NetworkBoot& boot_network() {
  if (g_booted) return g_boot;
  g_booted = true;
  const auto bytes = static_cast<std::size_t>(canopy_f405_model_end - canopy_f405_model_begin);
  g_boot.model_bytes = bytes;
  std::span<std::byte> arena(ccm_buffers().network_arena);   // CPU only: CCM (ccm.hpp)
  g_boot.arena_bytes = arena.size();
  if (bytes == 0) {
    g_boot.refusal = "no model in this image (CANOPY_F405_MODEL is empty)";
    return g_boot;
  }
  const std::span<const std::byte> file(reinterpret_cast<const std::byte*>(canopy_f405_model_begin), bytes);
  auto view = nn::format::decode(file, nn::kPresetF405, nn::format::ModelKind::int8);
  if (!view) {
    std::snprintf(g_refusal.data(), g_refusal.size(), "model refused (%s): %s",
                  nn::format::error_code_name(view.error().code), view.error().what());
    g_boot.refusal = g_refusal.data();
    return g_boot;
  }
  g_view = *view;
  if (auto s = g_engine.prepare(g_view, arena); !s) {
    std::snprintf(g_refusal.data(), g_refusal.size(), "model refused by the engine (%s): %s",
                  nn::engine_error_name(s.error().code), s.error().what());
    g_boot.refusal = g_refusal.data();
    return g_boot;
  }
  g_boot.engine = &g_engine;
  return g_boot;
}

}  // namespace canopy::boards::matekf405

// Internal helpers shared by the engine sources (not part of the public API).
#pragma once

#include <span>

#include "nn/engine/engine.hpp"

namespace canopy::nn {

#if defined(__GNUC__)
__attribute__((format(printf, 2, 3)))
#endif
Unexpected<EngineError> engine_fail(EngineErrorCode code, const char* fmt, ...);
Status<EngineError> check_arena(std::span<std::byte> arena, std::size_t need);
Status<EngineError> check_image(const Preset& p, const ImageView& image);
// out[o] = float(acc[o]) * head_scale[o]
void dequantize_heads(const Int8Layer& L, int n, const int32_t* acc, float* out);

template <typename T>
T* region_ptr(std::span<std::byte> arena, const Region& r) {
  return reinterpret_cast<T*>(arena.data() + r.offset);
}

}  // namespace canopy::nn

// Public fixed-point helpers (engine.hpp) and error names.
#include <cmath>

#include "nn/engine/engine.hpp"
#include "nn/engine/fixed_point.hpp"

namespace canopy::nn {

QuantizedMultiplier quantize_multiplier(double real_multiplier) {
  if (real_multiplier == 0.0) return {0, 0};
  int shift = 0;
  const double q = std::frexp(real_multiplier, &shift);
  constexpr double kQ31 = 2147483648.0;  // 2^31
  auto q_fixed = static_cast<int64_t>(std::round(q * kQ31));  // ties away from zero
  if (q_fixed == (int64_t{1} << 31)) {
    q_fixed /= 2;
    ++shift;
  }
  if (shift < -31) {  // would shift every bit out: flush to zero like TFLite
    shift = 0;
    q_fixed = 0;
  }
  return {static_cast<int32_t>(q_fixed), static_cast<int32_t>(shift)};
}

int32_t srdhm(int32_t a, int32_t b) { return fx::srdhm(a, b); }
int32_t rounding_divide_by_pot(int32_t x, int exponent) { return fx::rdpot(x, exponent); }
int32_t multiply_by_quantized_multiplier(int32_t x, int32_t multiplier, int32_t shift) {
  return fx::mbqm(x, multiplier, shift);
}

int8_t quantize_value(float real, float scale, int32_t zero_point) {
  const float r = std::round(real / scale);
  // Clamp in float first so the int conversion is always defined.
  constexpr float kLimit = 1.0e9f;
  const float c = (r >= -kLimit) ? (r <= kLimit ? r : kLimit) : -kLimit;  // NaN -> low
  int32_t v = static_cast<int32_t>(c) + zero_point;
  v = v < fx::kInt8Min ? fx::kInt8Min : v;
  v = v > fx::kInt8Max ? fx::kInt8Max : v;
  return static_cast<int8_t>(v);
}

const char* engine_error_name(EngineErrorCode c) {
  switch (c) {
    case EngineErrorCode::wrong_kind: return "wrong_kind";
    case EngineErrorCode::arena_too_small: return "arena_too_small";
    case EngineErrorCode::arena_misaligned: return "arena_misaligned";
    case EngineErrorCode::bad_multiplier: return "bad_multiplier";
    case EngineErrorCode::accumulator_overflow: return "accumulator_overflow";
    case EngineErrorCode::bad_image: return "bad_image";
    case EngineErrorCode::not_prepared: return "not_prepared";
    case EngineErrorCode::not_started: return "not_started";
  }
  return "unknown";
}

}  // namespace canopy::nn

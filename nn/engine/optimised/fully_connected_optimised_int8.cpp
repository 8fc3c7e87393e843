// Dense layers as GEMV over the widened input: 4 output rows per pass share each input load.
#include "nn/engine/fixed_point.hpp"
#include "nn/engine/optimised/dot_kernels.hpp"
#include "nn/engine/optimised/optimised_ops.hpp"

namespace canopy::nn::opt {
namespace {
constexpr int kRowBlock = 4;

void gemv(const int16_t* x, int depth, const int8_t* weight, int o_begin, int o_end,
          int32_t* acc) {
  int o = o_begin;
  for (; o + kRowBlock <= o_end; o += kRowBlock) {
    const int8_t* w = weight + static_cast<int64_t>(o) * depth;
    dot_1x4(w, w + depth, w + 2 * depth, w + 3 * depth, x, depth, acc + (o - o_begin));
  }
  for (; o < o_end; ++o) acc[o - o_begin] = dot_1x1(weight + static_cast<int64_t>(o) * depth, x, depth);
}
}  // namespace

int64_t fully_connected_optimised_int8(const int16_t* x, int depth, const int8_t* weight,
                                       const Requant& q, int o_begin, int o_end, int8_t* out) {
  constexpr int kMaxBlock = 64;
  int32_t acc[kMaxBlock];
  for (int b = o_begin; b < o_end; b += kMaxBlock) {
    const int e = (b + kMaxBlock < o_end) ? b + kMaxBlock : o_end;
    gemv(x, depth, weight, b, e, acc);
    for (int o = b; o < e; ++o) {
      out[o] = fx::requantize(acc[o - b] + q.bias[o], q.multiplier[o], q.shift[o], q.output_zp,
                              q.act_min, q.act_max);
    }
  }
  return static_cast<int64_t>(o_end - o_begin) * depth;
}

int64_t head_optimised_int8(const int16_t* x, int depth, const int8_t* weight,
                            const int32_t* bias, int n, int32_t* acc) {
  gemv(x, depth, weight, 0, n, acc);
  for (int o = 0; o < n; ++o) acc[o] += bias[o];
  return static_cast<int64_t>(n) * depth;
}

}  // namespace canopy::nn::opt

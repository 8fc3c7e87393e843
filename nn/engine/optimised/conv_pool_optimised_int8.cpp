// Fused conv3x3 (valid, stride 1) + bias + ReLU (clamp) + maxpool 2x2 for one pooled row:
// im2col into int16 (x - zp), GEMM in 4-pixel x 2-channel blocks, scalar requantisation.
#include "nn/engine/fixed_point.hpp"
#include "nn/engine/optimised/dot_kernels.hpp"
#include "nn/engine/optimised/optimised_ops.hpp"
#include "nn/engine/plan.hpp"

namespace canopy::nn::opt {
namespace {

constexpr int kPixelBlock = 4;
constexpr int kChannelBlock = 2;

void im2col_row(Shape3 in_shape, const int8_t* in, int y, int pixels, int32_t zp, int depth_pad,
                int16_t* col) {
  const int span = kKernelSize * in_shape.c;  // one kernel row: 3 pixels x Cin, contiguous
  const int depth = kKernelSize * span;
  for (int x = 0; x < pixels; ++x) {
    int16_t* c = col + static_cast<int64_t>(x) * depth_pad;
    for (int ky = 0; ky < kKernelSize; ++ky) {
      const int8_t* src = in + (static_cast<int64_t>(y + ky) * in_shape.w + x) * in_shape.c;
      widen_sub_int8(src, span, zp, c + ky * span);
    }
    for (int k = depth; k < depth_pad; ++k) c[k] = 0;
  }
}

inline int8_t rq(int32_t acc, const Requant& q, int c) {
  return fx::requantize(acc + q.bias[c], q.multiplier[c], q.shift[c], q.output_zp, q.act_min,
                        q.act_max);
}

// out[p][c] for p < pixels, c < cout.
void gemm_row(const int16_t* col, int pixels, int depth, int depth_pad, const int8_t* w,
              int cout, const Requant& q, int8_t* out) {
  int p = 0;
  for (; p + kPixelBlock <= pixels; p += kPixelBlock) {
    const int16_t* x0 = col + static_cast<int64_t>(p) * depth_pad;
    const int16_t* x1 = x0 + depth_pad;
    const int16_t* x2 = x1 + depth_pad;
    const int16_t* x3 = x2 + depth_pad;
    int c = 0;
    for (; c + kChannelBlock <= cout; c += kChannelBlock) {
      int32_t acc[kPixelBlock * kChannelBlock];
      const int8_t* w0 = w + static_cast<int64_t>(c) * depth;
      dot_4x2(w0, w0 + depth, x0, x1, x2, x3, depth, acc);
      for (int i = 0; i < kPixelBlock; ++i) {
        int8_t* o = out + static_cast<int64_t>(p + i) * cout + c;
        o[0] = rq(acc[i * 2], q, c);
        o[1] = rq(acc[i * 2 + 1], q, c + 1);
      }
    }
    for (; c < cout; ++c) {
      const int8_t* wc = w + static_cast<int64_t>(c) * depth;
      const int16_t* xs[kPixelBlock] = {x0, x1, x2, x3};
      for (int i = 0; i < kPixelBlock; ++i) {
        out[static_cast<int64_t>(p + i) * cout + c] = rq(dot_1x1(wc, xs[i], depth), q, c);
      }
    }
  }
  for (; p < pixels; ++p) {
    const int16_t* x = col + static_cast<int64_t>(p) * depth_pad;
    for (int c = 0; c < cout; ++c) {
      out[static_cast<int64_t>(p) * cout + c] =
          rq(dot_1x1(w + static_cast<int64_t>(c) * depth, x, depth), q, c);
    }
  }
}

}  // namespace

int64_t conv_pool_row_optimised_int8(Shape3 in_shape, const int8_t* in, int32_t input_zp,
                                     int cout, const int8_t* weight, const Requant& q, int r,
                                     int16_t* col, int8_t* rows, int8_t* out) {
  const int conv_w = in_shape.w - (kKernelSize - 1);
  const int pool_w = conv_w / kPoolSize;
  const int pixels = pool_w * kPoolSize;  // columns the pool reads
  const int depth = kKernelSize * kKernelSize * in_shape.c;
  const int depth_pad = padded_depth(depth);
  for (int dy = 0; dy < kPoolSize; ++dy) {
    im2col_row(in_shape, in, kPoolSize * r + dy, pixels, input_zp, depth_pad, col);
    gemm_row(col, pixels, depth, depth_pad, weight, cout, q, rows + static_cast<int64_t>(dy) * pixels * cout);
  }
  const int8_t* r0 = rows;
  const int8_t* r1 = rows + static_cast<int64_t>(pixels) * cout;
  int8_t* o = out + static_cast<int64_t>(r) * pool_w * cout;
  for (int px = 0; px < pool_w; ++px) {
    const int8_t* a = r0 + static_cast<int64_t>(2 * px) * cout;
    const int8_t* b = r1 + static_cast<int64_t>(2 * px) * cout;
    for (int c = 0; c < cout; ++c) {
      int8_t m = a[c];
      m = a[c + cout] > m ? a[c + cout] : m;
      m = b[c] > m ? b[c] : m;
      m = b[c + cout] > m ? b[c + cout] : m;
      o[static_cast<int64_t>(px) * cout + c] = m;
    }
  }
  return int64_t{kPoolSize} * pixels * cout * depth;
}

}  // namespace canopy::nn::opt

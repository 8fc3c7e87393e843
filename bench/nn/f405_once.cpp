// One f405 int8 inference for instruction counting under callgrind (collection is switched on
// around Int8Engine::run only):
//   valgrind --tool=callgrind --collect-atstart=no build/<dir>/bench/nn/nn_f405_once
// Links the portable kernels (the non-AVX2 path linux-aarch64 builds); nn_f405_once_avx2 the AVX2
// ones. The Cortex-M4 kernels are counted in QEMU by bench/nn/m4_qemu.sh.
#include <valgrind/callgrind.h>

#include <cstdio>

#include "nn/engine/engine.hpp"
#include "nn/tools/tools.hpp"

using namespace canopy::nn;

int main() {
  const Preset& p = kPresetF405;
  tools::AlignedBytes file = tools::to_aligned(tools::encode_int8_model(tools::random_int8_model(p, 1)));
  auto view = format::decode(file.span(), p);
  if (!view) {
    std::fprintf(stderr, "%s\n", view.error().what());
    return 1;
  }
  tools::AlignedBytes arena(Int8Engine::arena_bytes(p));
  Int8Engine e;
  if (!e.prepare(*view, arena.span())) return 1;
  tools::Image img;
  img.h = p.input_h;
  img.w = p.input_w;
  img.bgr.resize(static_cast<std::size_t>(input_shape(p).count()));
  for (std::size_t i = 0; i < img.bgr.size(); ++i) img.bgr[i] = static_cast<uint8_t>((i * 7919u) >> 5);
  Outputs o{};
  CALLGRIND_TOGGLE_COLLECT;
  const auto st = e.run(img.view(), o);
  CALLGRIND_TOGGLE_COLLECT;
  if (!st) return 1;
  std::printf("f405 int8 (%s kernels): arena %zu bytes, int8 weight bytes %lld, file %zu bytes, "
              "MACs %lld, max step unit %llu MACs\nx %.6g qw %.6g\n",
              Int8Engine::kernels(), Int8Engine::arena_bytes(p),
              static_cast<long long>(preset_int8_weight_bytes(p)), file.size(),
              static_cast<long long>(preset_macs(p)), static_cast<unsigned long long>(e.max_unit_macs()),
              static_cast<double>(o[0]), static_cast<double>(o[3]));
  return 0;
}

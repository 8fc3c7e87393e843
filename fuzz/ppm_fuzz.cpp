// PPM frames (mtrl-infer --image, calibration sets): parse_ppm accepts a P6 image or names the
// problem; an accepted image has exactly h*w*3 bytes.
#include <string>

#include "fuzz/fuzz.hpp"
#include "nn/tools/tools.hpp"

extern "C" int LLVMFuzzerTestOneInput(const uint8_t* data, std::size_t size) {
  canopy::nn::tools::Image img;
  std::string error;
  const std::span<const std::byte> bytes(reinterpret_cast<const std::byte*>(data), size);
  if (canopy::nn::tools::parse_ppm(bytes, img, error)) {
    if (img.bgr.size() != static_cast<std::size_t>(img.h) * static_cast<std::size_t>(img.w) * 3u) __builtin_trap();
  } else if (error.empty()) {
    __builtin_trap();   // a refusal always says why
  }
  (void)canopy::nn::tools::parse_ppm(bytes, img, error, 64, 64);
  return 0;
}

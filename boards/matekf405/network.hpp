// The MTRL network in the MatekF405 image: the int8 model embedded in flash at build time
// (CMake cache option CANOPY_F405_MODEL, linked by model_blob.cpp), checked at boot and
// prepared into its arena. Owns the engine and the model view; the 55 KB arena is CPU-only and
// lives in CCM (ccm.hpp). Allocates nothing, touches no hardware.
// Call boot_network() once from the board's init, after init_ccm(), before the scheduler starts.
#pragma once

#include <cstddef>

#include "nn/engine/engine.hpp"

namespace canopy::boards::matekf405 {

struct NetworkBoot {
  nn::Int8Engine* engine = nullptr;  // prepared and ready for start()/step(), or null
  // Null when `engine` is set; otherwise why not, naming the check: "no model in this image
  // (CANOPY_F405_MODEL is empty)" or "model refused (crc_mismatch): ..." (the decoder's or the
  // engine's own message: magic, version, CRC, preset, topology, tensors, quantisation,
  // accumulator bounds).
  const char* refusal = nullptr;
  std::size_t model_bytes = 0;       // the embedded file
  std::size_t arena_bytes = 0;       // Int8Engine::arena_bytes(kPresetF405)
};

// Decodes the embedded model for the f405 preset (int8), prepares the engine (cost O(weights),
// ~3 M instructions) and reports. Idempotent: later calls return the first result.
const NetworkBoot& boot_network();

}  // namespace canopy::boards::matekf405

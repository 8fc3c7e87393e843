// ccm (MatekF405): see ccm.hpp.
#include "boards/matekf405/ccm.hpp"

#include <cstring>

#include "firmware/base/base.hpp"

namespace canopy::boards::matekf405 {
namespace {
// The chip's copy: `.ccm` is NOLOAD and outside the startup's zeroing (init_ccm() zeroes it).
__attribute__((section(".ccm"))) CcmBuffers g_ccm;
CcmBuffers* g_buffers = nullptr;
}  // namespace

void init_ccm(bool emulated) {
  g_buffers = emulated ? reinterpret_cast<CcmBuffers*>(kEmulatorCcmBase) : &g_ccm;
  std::memset(static_cast<void*>(g_buffers), 0, sizeof(CcmBuffers));
}

CcmBuffers& ccm_buffers() {
  CANOPY_ASSERT(g_buffers != nullptr);
  return *g_buffers;
}

}  // namespace canopy::boards::matekf405

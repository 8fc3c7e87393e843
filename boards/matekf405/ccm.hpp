// ccm (MatekF405): the STM32F405's 64 KB of core-coupled RAM (CPU only: no DMA reaches it) as
// one struct of CPU-only buffers. To move a buffer there, add a member to CcmBuffers (never a
// DMA target: DShot, SPI and ADC buffers stay in SRAM); a static_assert keeps the struct within
// the 64 KB. On the chip the struct is the linker's `.ccm` section at 0x10000000 (the size
// report counts it under CCM). QEMU's netduinoplus2 maps no CCM (an access there faults) but
// 64 KB of SRAM above the chip's 128 KB, so in the emulator the same struct lives at
// 0x20020000. Hence nothing is placed in CCM statically: code reaches the buffers through
// ccm_buffers() after init_ccm(), which zeroes them where they are (the startup code does not
// touch CCM).
#pragma once

#include <cstddef>
#include <cstdint>

#include "boards/matekf405/flight_log.hpp"
#include "nn/engine/engine.hpp"

namespace canopy::boards::matekf405 {

struct CcmBuffers {
  alignas(nn::kArenaAlignment) std::byte network_arena[nn::Int8Engine::arena_bytes(nn::kPresetF405)];
  alignas(8) uint8_t flight_log[FlightLog::kMemoryBytes];   // the logger's ring (and RAM store)
};
inline constexpr std::size_t kCcmBytes = 64 * 1024;
static_assert(sizeof(CcmBuffers) <= kCcmBytes, "CcmBuffers is larger than the F405's 64 KB CCM");

inline constexpr uintptr_t kCcmBase = 0x10000000;
inline constexpr uintptr_t kEmulatorCcmBase = 0x20020000;   // QEMU's SRAM past the chip's 128 KB

// Picks where the buffers live (the chip's CCM, or the emulator's stand-in) and zeroes them.
// Once, at boot, before any ccm_buffers().
void init_ccm(bool emulated);
CcmBuffers& ccm_buffers();

}  // namespace canopy::boards::matekf405

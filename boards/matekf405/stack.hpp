// MatekF405 stack: the main stack's high-water mark. The reset handler paints the whole stack
// region (from _sstack, the end of the linker's reserve, up to the live stack pointer) with a
// pattern; stack_used_bytes() scans up from _sstack for the first word the stack has overwritten.
// An estimate from below (a frame may skip words), exact enough to size the linker's reserve.
// Also checked: the reserve (_stack_size in stm32f405.ld) the link guarantees.
#pragma once

#include <cstddef>

namespace canopy::boards::matekf405 {
std::size_t stack_used_bytes();       // deepest the stack has been since reset
std::size_t stack_reserved_bytes();   // the linker's reserve (the link fails if it does not fit)
}  // namespace canopy::boards::matekf405

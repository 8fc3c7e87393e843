// The model file chosen at configure time (CANOPY_F405_MODEL) as bytes in flash: the
// assembler includes the file unchanged (.incbin), so the image carries exactly the file that
// boot_network() checks. CANOPY_F405_MODEL_PATH is empty for an image without a model.
#include "nn/format/format.hpp"

#ifndef CANOPY_F405_MODEL_PATH
#error "CANOPY_F405_MODEL_PATH must name the model file (or be empty)"
#endif

static_assert(canopy::nn::format::kDataAlignment == 16, "the .balign below");

__asm__(
    "  .section .rodata.canopy_f405_model, \"a\", %progbits\n"
    "  .balign 16\n"
    "  .global canopy_f405_model_begin\n"
    "canopy_f405_model_begin:\n"
#if CANOPY_F405_HAS_MODEL
    "  .incbin \"" CANOPY_F405_MODEL_PATH "\"\n"
#endif
    "  .global canopy_f405_model_end\n"
    "canopy_f405_model_end:\n"
    "  .previous\n");

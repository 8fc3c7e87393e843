/* STM32F405RG (MatekF405 class): 1 MB flash, 128 KB SRAM (SRAM1 112 KB + SRAM2 16 KB,
 * contiguous), 64 KB CCM (core-coupled: CPU only, no DMA).
 *
 * What lives where
 *   sector 0      0x08000000  16 KB  vector table (the reset vector must be at the start)
 *   sector 1      0x08004000  16 KB  parameter storage (drivers/stm32_flash erases it alone)
 *   sectors 2-11  0x08008000 992 KB  code, constants, .data load image
 *   SRAM          0x20000000 128 KB  .data, .bss (includes DMA buffers: DShot, SPI), stack
 *                                    (kStackSize at the top, grows down towards .bss)
 *   CCM           0x10000000  64 KB  .ccm: the board's CcmBuffers (boards/matekf405/ccm.hpp),
 *                                    CPU-only buffers (never DMA targets). QEMU 7.2's
 *                                    netduinoplus2 does not model CCM: the board puts the
 *                                    same struct at 0x20020000 there, and zeroes it itself.
 * The boot code zeroes .bss and copies .data; .noinit (last fault record) is left alone so
 * it survives a watchdog or software reset; .ccm is not touched (see above).
 */
ENTRY(Reset_Handler)

MEMORY
{
  FLASH_VECTORS (rx) : ORIGIN = 0x08000000, LENGTH = 16K
  FLASH_PARAMS  (r)  : ORIGIN = 0x08004000, LENGTH = 16K
  FLASH         (rx) : ORIGIN = 0x08008000, LENGTH = 992K
  SRAM          (rwx): ORIGIN = 0x20000000, LENGTH = 128K
  CCM           (rw) : ORIGIN = 0x10000000, LENGTH = 64K
}

/* The deepest the main stack goes (the `board` command's "stack:" line, stack.hpp) is 14.2 KB,
 * at boot: the model check (nn::format::decode's 9 KB frame under boot_network()). Below the
 * reserve lies the end of .bss (newlib's malloc state among it): a stack past it corrupts those. */
_stack_size = 16K;
_estack = ORIGIN(SRAM) + LENGTH(SRAM);
_params_start = ORIGIN(FLASH_PARAMS);
_params_size = LENGTH(FLASH_PARAMS);

SECTIONS
{
  .isr_vector :
  {
    KEEP(*(.isr_vector))
  } > FLASH_VECTORS

  .text :
  {
    . = ALIGN(4);
    *(.text .text.*)
    *(.glue_7) *(.glue_7t) *(.eh_frame)
    KEEP(*(.init))
    KEEP(*(.fini))
    . = ALIGN(4);
  } > FLASH

  .rodata :
  {
    . = ALIGN(4);
    *(.rodata .rodata.*)
    . = ALIGN(4);
  } > FLASH

  .ARM.exidx :
  {
    __exidx_start = .;
    *(.ARM.exidx* .gnu.linkonce.armexidx.*)
    __exidx_end = .;
  } > FLASH

  .init_array :
  {
    . = ALIGN(4);
    __init_array_start = .;
    KEEP(*(SORT(.init_array.*)))
    KEEP(*(.init_array))
    __init_array_end = .;
  } > FLASH

  .data :
  {
    . = ALIGN(4);
    _sdata = .;
    *(.data .data.*)
    . = ALIGN(4);
    _edata = .;
  } > SRAM AT > FLASH
  _sidata = LOADADDR(.data);

  .bss (NOLOAD) :
  {
    . = ALIGN(4);
    _sbss = .;
    *(.bss .bss.*)
    *(COMMON)
    . = ALIGN(4);
    _ebss = .;
  } > SRAM

  .noinit (NOLOAD) :
  {
    . = ALIGN(4);
    *(.noinit .noinit.*)
    . = ALIGN(4);
  } > SRAM

  /* Reserve the stack so the link fails when .data + .bss leave no room for it. */
  .stack (NOLOAD) :
  {
    . = ALIGN(8);
    _sstack = .;
    . = . + _stack_size;
  } > SRAM
  ASSERT(_sstack + _stack_size <= _estack, "stack does not fit in SRAM")

  .ccm (NOLOAD) :
  {
    . = ALIGN(8);
    *(.ccm .ccm.*)
    . = ALIGN(4);
  } > CCM

  .ARM.attributes 0 : { *(.ARM.attributes) }
}

/* mps2-an385 (Cortex-M3, as QEMU emulates it) for the firmware in the graph (main.c):
 * code and data in the 4 MB at 0x0 (QEMU loads the ELF's sections where they run, so
 * nothing is copied from flash), .bss zeroed by the reset handler, the power-up word
 * QEMU's loader writes (the runner's boot noise) first in the 4 MB at 0x20000000, the
 * stack at its top. */
MEMORY
{
  SSRAM1 (rwx) : ORIGIN = 0x00000000, LENGTH = 4M
  SSRAM23 (rwx) : ORIGIN = 0x20000000, LENGTH = 4M
}
SECTIONS
{
  .text : { KEEP(*(.isr_vector)) *(.text*) *(.rodata*) } > SSRAM1
  .ARM.exidx : { *(.ARM.exidx*) } > SSRAM1
  .data : { *(.data*) } > SSRAM1
  .bss (NOLOAD) : { _sbss = .; *(.bss*) *(COMMON) . = ALIGN(4); _ebss = .; } > SSRAM1
  end = .;
  .noinit (NOLOAD) : { KEEP(*(.noinit)) } > SSRAM23
  _estack = ORIGIN(SSRAM23) + LENGTH(SSRAM23);
}

/* mps2-an385 (Cortex-M3, as QEMU emulates it) for semihosted test programs: code, data
 * and heap in the 4 MB at 0x0, the stack at the top of the 4 MB at 0x20000000. newlib's
 * rdimon crt0 (--specs=rdimon.specs) clears .bss between __bss_start__ and __bss_end__,
 * puts the heap after end and passes the semihosting command line to main. QEMU loads
 * the ELF's sections where they run (no copy of .data from flash: the 0x0 region is RAM). */
MEMORY
{
  SSRAM1 (rwx) : ORIGIN = 0x00000000, LENGTH = 4M
  SSRAM23 (rwx) : ORIGIN = 0x20000000, LENGTH = 4M
}
SECTIONS
{
  .text : { KEEP(*(.vectors)) *(.text*) *(.rodata*) KEEP(*(.init)) KEEP(*(.fini)) } > SSRAM1
  .ARM.exidx : { *(.ARM.exidx*) } > SSRAM1
  .preinit_array : { __preinit_array_start = .; KEEP(*(.preinit_array*));
                     __preinit_array_end = .; } > SSRAM1
  .init_array : { __init_array_start = .; KEEP(*(.init_array*)); __init_array_end = .; } > SSRAM1
  .fini_array : { __fini_array_start = .; KEEP(*(.fini_array*)); __fini_array_end = .; } > SSRAM1
  .data : { *(.data*) } > SSRAM1
  .bss (NOLOAD) : { __bss_start__ = .; *(.bss*) *(COMMON) . = ALIGN(8); __bss_end__ = .; } > SSRAM1
  end = .;
  _end = .;
  __end__ = .;
  __stack = ORIGIN(SSRAM23) + LENGTH(SSRAM23);
}

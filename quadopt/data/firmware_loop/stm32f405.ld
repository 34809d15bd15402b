/* STM32F405 (qemu-system-arm -M netduinoplus2): 1 MiB flash, 128 KiB SRAM. No heap. */
ENTRY(Reset_Handler)
MEMORY
{
  FLASH (rx)  : ORIGIN = 0x08000000, LENGTH = 1024K
  RAM   (rwx) : ORIGIN = 0x20000000, LENGTH = 128K
}
_estack = ORIGIN(RAM) + LENGTH(RAM);
_min_stack = 0x2000;

SECTIONS
{
  .isr_vector : { . = ALIGN(4); LONG(_estack) KEEP(*(.isr_vector)) . = ALIGN(4); } > FLASH  /* word 0: initial SP */
  .text :
  {
    . = ALIGN(4);
    *(.text) *(.text*) *(.glue_7) *(.glue_7t) *(.eh_frame)
    KEEP(*(.init)) KEEP(*(.fini))
    *(.rodata) *(.rodata*)
    . = ALIGN(4);
  } > FLASH
  .ARM.extab : { *(.ARM.extab* .gnu.linkonce.armextab.*) } > FLASH
  .ARM.exidx : { __exidx_start = .; *(.ARM.exidx*) __exidx_end = .; } > FLASH
  _sidata = LOADADDR(.data);
  .data :
  {
    . = ALIGN(4); _sdata = .;
    *(.data) *(.data*)
    . = ALIGN(4); _edata = .;
  } > RAM AT> FLASH
  .bss (NOLOAD) :
  {
    . = ALIGN(4); _sbss = .;
    *(.bss) *(.bss*) *(COMMON)
    . = ALIGN(4); _ebss = .;
  } > RAM
  ASSERT(_ebss + _min_stack <= _estack, "RAM overflow: .data + .bss leave less than _min_stack for the stack")
  /DISCARD/ : { *(.ARM.attributes) }
}

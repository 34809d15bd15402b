/* Cortex-M4F startup for the STM32F405 test firmware: vector table, reset handler
   (FPU on, .data copied, .bss zeroed), fault handler that exits QEMU with code 99,
   and stack painting to measure the stack a call really uses. */
#include <stdint.h>
#include "qh_harness.h"

extern uint32_t _sidata, _sdata, _edata, _sbss, _ebss, _estack;
int main(void);
void Reset_Handler(void);
void Default_Handler(void);

#define SCB_CPACR (*(volatile uint32_t *)0xE000ED88u)

void Reset_Handler(void) {
  uint32_t *src, *dst;
  /* Enable CP10/CP11 (the FPU) before any floating-point instruction runs. */
  SCB_CPACR |= (0xFu << 20);
  __asm volatile("dsb\n\tisb" ::: "memory");
  for (src = &_sidata, dst = &_sdata; dst < &_edata;) *dst++ = *src++;
  for (dst = &_sbss; dst < &_ebss;) *dst++ = 0u;
  qh_exit(main());
}

void Default_Handler(void) {
  qh_write0("FAULT: unexpected exception\n");
  qh_exit(99);
}

__attribute__((section(".isr_vector"), used))
static void (*const vector_table[15])(void) = { /* entry 0 (initial SP) is in the linker script */
  Reset_Handler,
  Default_Handler, Default_Handler, Default_Handler, Default_Handler, Default_Handler, /* NMI..UsageFault */
  0, 0, 0, 0,
  Default_Handler, Default_Handler, 0, Default_Handler, Default_Handler, /* SVC, DebugMon, -, PendSV, SysTick */
};

/* Stack painting: fill free RAM between .bss and the current stack pointer with a pattern,
   then after the call find the deepest word that changed. */
#define QH_PAINT 0xA5A5A5A5u
static uint32_t *paint_top;

void qh_stack_paint(void) {
  uint32_t *sp, *p;
  __asm volatile("mov %0, sp" : "=r"(sp));
  paint_top = sp - 8;
  for (p = &_ebss; p < paint_top; p++) *p = QH_PAINT;
}

long qh_stack_used(void) {
  uint32_t *p = &_ebss;
  while (p < paint_top && *p == QH_PAINT) p++;
  return (long)((char *)paint_top - (char *)p);
}

/* Cortex-M4F startup for the STM32F405 (QEMU netduinoplus2): vector table, reset handler (FPU
   on, .data copied, .bss zeroed), SysTick at the loop rate, a fault handler that exits QEMU. */
#include <stdint.h>
#include "loop.h"

extern uint32_t _sidata, _sdata, _edata, _sbss, _ebss, _estack;
int main(void);
void Reset_Handler(void);
void Default_Handler(void);
void SysTick_Handler(void);

#define SCB_CPACR (*(volatile uint32_t *)0xE000ED88u)
#define SYST_CSR (*(volatile uint32_t *)0xE000E010u)
#define SYST_RVR (*(volatile uint32_t *)0xE000E014u)
#define SYST_CVR (*(volatile uint32_t *)0xE000E018u)

volatile uint32_t loop_ticks;

void Reset_Handler(void) {
  uint32_t *src, *dst;
  SCB_CPACR |= (0xFu << 20); /* CP10/CP11: the FPU, before any floating-point instruction */
  __asm volatile("dsb\n\tisb" ::: "memory");
  for (src = &_sidata, dst = &_sdata; dst < &_edata;) *dst++ = *src++;
  for (dst = &_sbss; dst < &_ebss;) *dst++ = 0u;
  loop_exit(main());
}

void loop_timer_start(uint32_t core_hz, uint32_t rate_hz) {
  SYST_RVR = core_hz / rate_hz - 1u;
  SYST_CVR = 0u;
  SYST_CSR = 7u; /* processor clock, interrupt, enable */
}

void SysTick_Handler(void) { loop_ticks++; }

void Default_Handler(void) {
  loop_write("FAULT: unexpected exception\n");
  loop_exit(99);
}

__attribute__((section(".isr_vector"), used))
static void (*const vector_table[15])(void) = { /* entry 0 (initial SP) is in the linker script */
  Reset_Handler,
  Default_Handler, Default_Handler, Default_Handler, Default_Handler, Default_Handler, /* NMI..UsageFault */
  0, 0, 0, 0,
  Default_Handler, Default_Handler, 0, Default_Handler, SysTick_Handler, /* SVC, DebugMon, -, PendSV, SysTick */
};

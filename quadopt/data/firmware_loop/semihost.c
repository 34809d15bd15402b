/* ARM semihosting (bkpt 0xAB): SYS_WRITE0 for text, SYS_EXIT_EXTENDED for QEMU's exit code.
   Only for the emulator or a debugger: on a board without one attached, bkpt faults. */
#include <stdint.h>
#include "loop.h"

static int semihost_call(int op, const void *arg) {
  register int r0 __asm("r0") = op;
  register const void *r1 __asm("r1") = arg;
  __asm volatile("bkpt 0xAB" : "+r"(r0) : "r"(r1) : "memory");
  return r0;
}

void loop_write(const char *s) { (void)semihost_call(0x04, s); }

void loop_exit(int code) {
  uint32_t block[2];
  block[0] = 0x20026u; /* ADP_Stopped_ApplicationExit */
  block[1] = (uint32_t)code;
  (void)semihost_call(0x20, block);
  for (;;) {
  }
}

/* ARM semihosting (bkpt 0xAB): SYS_WRITE0 for text, SYS_EXIT_EXTENDED to set QEMU's exit code. */
#include <stdint.h>
#include "qh_harness.h"

#define SYS_WRITE0 0x04
#define SYS_EXIT_EXTENDED 0x20
#define ADP_STOPPED_APPLICATION_EXIT 0x20026u

static int semihost_call(int op, const void *arg) {
  register int r0 __asm("r0") = op;
  register const void *r1 __asm("r1") = arg;
  __asm volatile("bkpt 0xAB" : "+r"(r0) : "r"(r1) : "memory");
  return r0;
}

void qh_write0(const char *s) { (void)semihost_call(SYS_WRITE0, s); }

void qh_exit(int code) {
  uint32_t block[2];
  block[0] = ADP_STOPPED_APPLICATION_EXIT;
  block[1] = (uint32_t)code;
  (void)semihost_call(SYS_EXIT_EXTENDED, block);
  for (;;) {
  }
}

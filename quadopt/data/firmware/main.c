/* Harness main: evaluate every suite, print outputs as exact hex bytes, check on target.
   Output lines:  S <name> <n_cases> <n_out> <sizeof real>
                  C <case> <rc> <hex of each output, bytes in memory order>
                  K <name> <stack bytes used by the first call, -1 if unknown>
                  R <failures> <errors>
   Tolerance: per output argument (group), max |out - expect| <= atol + rtol * max |expect|.
   Exit code: 0 all within tolerance, 1 some case out of tolerance or an error status (rc < 0;
   a positive rc is a warning with valid outputs, e.g. a saturated mixer).
   No printf: a tiny hex/decimal printer keeps libc out, so the symbol guards mean something. */
#include "qh_harness.h"

static char line[64];
static int pos;

static void flush(void) { line[pos] = 0; qh_write0(line); pos = 0; }
static void put(char c) { if (pos >= (int)sizeof line - 2) flush(); line[pos++] = c; }
static void puts_(const char *s) { while (*s) put(*s++); }
static void put_dec(long v) {
  char buf[24]; int n = 0;
  unsigned long u = v < 0 ? (unsigned long)(-v) : (unsigned long)v;
  if (v < 0) put('-');
  do { buf[n++] = (char)('0' + (int)(u % 10u)); u /= 10u; } while (u);
  while (n) put(buf[--n]);
}
static void put_hex_bytes(const void *p, int n) {
  static const char hex[] = "0123456789abcdef";
  const unsigned char *b = (const unsigned char *)p;
  int i;
  for (i = 0; i < n; i++) { put(hex[b[i] >> 4]); put(hex[b[i] & 15]); }
}
static qh_real absr(qh_real x) { return x < 0 ? -x : x; }

/* Probe markers for qemu-insn-count: distinct bodies so they are not merged, never inlined. */
volatile int qh_probe_sink;
__attribute__((noinline)) void qh_probe_start(void) { qh_probe_sink = 1; __asm volatile("" ::: "memory"); }
__attribute__((noinline)) void qh_probe_stop(void) { qh_probe_sink = 2; __asm volatile("" ::: "memory"); }

int main(void) {
  int s, c, k, g, failures = 0, errors = 0;
  for (s = 0; s < qh_n_suites; s++) {
    const qh_suite *S = &qh_suites[s];
    long stack = -1;
    puts_("S "); puts_(S->name); put(' '); put_dec(S->n_cases); put(' '); put_dec(S->n_out);
    put(' '); put_dec((long)sizeof(qh_real)); put('\n'); flush();
    for (c = 0; c < S->n_cases; c++) {
      const qh_real *e = S->expect + (long)c * S->n_out;
      int rc, bad = 0;
      if (c == 0) qh_stack_paint();
      rc = S->eval(S->in + (long)c * S->n_in, qh_out);
      if (c == 0) stack = qh_stack_used();
      puts_("C "); put_dec(c); put(' '); put_dec(rc);
      for (k = 0; k < S->n_out; k++) {
        put(' '); put_hex_bytes(&qh_out[k], (int)sizeof(qh_real));
      }
      put('\n'); flush();
      for (g = 0, k = 0; g < S->n_groups; g++) {
        qh_real err = 0, ref = 0;
        int end = k + S->group_size[g];
        for (; k < end; k++) {
          qh_real d = absr(qh_out[k] - e[k]);
          if (d > err || d != d) err = d; /* a NaN sticks, and fails the check below */
          if (absr(e[k]) > ref) ref = absr(e[k]);
        }
        if (!(err <= qh_atol + qh_rtol * ref)) bad = 1;
      }
      if (rc < 0) errors++;
      else if (bad) failures++;
    }
    puts_("K "); puts_(S->name); put(' '); put_dec(stack); put('\n'); flush();
  }
  puts_("R "); put_dec(failures); put(' '); put_dec(errors); put('\n'); flush();
  return (failures || errors) ? 1 : 0;
}

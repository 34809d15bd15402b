/* Test harness interface. The generated cases.c defines the suites (tables + eval glue);
   main.c runs them; semihost.c/startup.c (QEMU) or host_io.c (host) provide I/O. */
#ifndef QH_HARNESS_H
#define QH_HARNESS_H
#ifndef QH_REAL
#define QH_REAL float
#endif
typedef QH_REAL qh_real;

typedef struct {
  const char *name;
  int n_cases, n_in, n_out;
  const qh_real *in;      /* n_cases x n_in, row-major */
  const qh_real *expect;  /* n_cases x n_out: CasADi VM (double) rounded to qh_real */
  int (*eval)(const qh_real *in, qh_real *out);
  int n_groups;           /* output arguments: each is checked on its own scale */
  const int *group_size;  /* n_groups sizes, summing to n_out */
} qh_suite;

extern const qh_suite qh_suites[];
extern const int qh_n_suites;
extern const qh_real qh_rtol, qh_atol;
extern qh_real qh_out[];

void qh_write0(const char *s);
void qh_exit(int code)
#ifdef __GNUC__
    __attribute__((noreturn))
#endif
    ;
void qh_probe_start(void);
void qh_probe_stop(void);
void qh_stack_paint(void);
long qh_stack_used(void);
#endif

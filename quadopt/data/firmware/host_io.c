/* Host build of the harness: the same main.c and cases, with stdio instead of semihosting. */
#include <stdio.h>
#include <stdlib.h>
#include "qh_harness.h"

void qh_write0(const char *s) { fputs(s, stdout); }
void qh_exit(int code) { fflush(stdout); exit(code); }
void qh_stack_paint(void) {}
long qh_stack_used(void) { return -1; }

/* The example firmware's board layer: timer, text output, exit. */
#ifndef LOOP_H
#define LOOP_H
#include <stdint.h>
extern volatile uint32_t loop_ticks;
void loop_timer_start(uint32_t core_hz, uint32_t rate_hz);
void loop_write(const char *s);
void loop_exit(int code)
#ifdef __GNUC__
    __attribute__((noreturn))
#endif
    ;
#endif

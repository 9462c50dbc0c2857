/* m4.h: what startup.c gives the golden program (semihosting output, exit, SysTick). */
#ifndef LSDPPO_M4_H
#define LSDPPO_M4_H
#include <stdint.h>
void m4_say(const char *line);
void m4_exit(int ok);
void m4_ticks_start(void);
uint64_t m4_ticks(void);
#endif

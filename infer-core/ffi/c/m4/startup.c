/* startup.c: reset and fault handling, SysTick counting and semihosting output for the
 * golden program on QEMU's mps2-an386 (Cortex-M4F). Not flight code: a flight image has
 * its own startup; this is the least that runs the C API on the emulated core. */
#include <stdint.h>
#include <string.h>

#include "m4.h"

extern uint32_t __data_start, __data_end, __data_load, __bss_start, __bss_end, __stack_top;
int main(void);

/* Semihosting call: r0 = operation, r1 = argument; `bkpt 0xab` traps to the emulator. */
static uint32_t semihost(uint32_t op, const void *arg) {
  register uint32_t r0 __asm__("r0") = op;
  register const void *r1 __asm__("r1") = arg;
  __asm__ volatile("bkpt 0xab" : "+r"(r0) : "r"(r1) : "memory");
  return r0;
}

void m4_say(const char *line) {
  semihost(0x04, line); /* SYS_WRITE0 */
  semihost(0x04, "\n");
}

void m4_exit(int ok) {
  /* SYS_EXIT: ADP_Stopped_ApplicationExit ends QEMU with status 0, anything else with 1. */
  semihost(0x18, (const void *)(ok ? 0x20026u : 0x20023u));
  for (;;) {
  }
}

/* SysTick on the processor clock, 24-bit, counting wraps in the interrupt. */
#define SYST_CSR (*(volatile uint32_t *)0xE000E010u)
#define SYST_RVR (*(volatile uint32_t *)0xE000E014u)
#define SYST_CVR (*(volatile uint32_t *)0xE000E018u)
static volatile uint32_t systick_wraps;

static void systick_handler(void) { systick_wraps++; }

void m4_ticks_start(void) {
  SYST_CSR = 0;
  SYST_RVR = 0xFFFFFFu;
  SYST_CVR = 0;
  systick_wraps = 0;
  SYST_CSR = 7u; /* enable, interrupt, processor clock */
}

uint64_t m4_ticks(void) {
  uint32_t w, v;
  do {
    w = systick_wraps;
    v = SYST_CVR;
  } while (w != systick_wraps);
  return (uint64_t)w * 0x1000000u + (0xFFFFFFu - v);
}

static void fault_handler(void) {
  m4_say("FAIL: processor fault (a panic in the library would trap here with udf)");
  m4_exit(0);
}

void reset_handler(void);

__attribute__((section(".vectors"), used)) static void (*const vectors[16])(void) = {
    (void (*)(void))(&__stack_top),
    reset_handler,
    fault_handler, /* NMI */
    fault_handler, /* HardFault */
    fault_handler, /* MemManage */
    fault_handler, /* BusFault */
    fault_handler, /* UsageFault */
    0, 0, 0, 0,
    fault_handler, /* SVCall */
    fault_handler, /* DebugMonitor */
    0,
    fault_handler, /* PendSV */
    systick_handler,
};

void reset_handler(void) {
  /* Full access to the FPU (CP10, CP11): the f32 path and blob validation use it. */
  *(volatile uint32_t *)0xE000ED88u |= 0xFu << 20;
  __asm__ volatile("dsb\n\tisb");
  memcpy(&__data_start, &__data_load, (size_t)((char *)&__data_end - (char *)&__data_start));
  memset(&__bss_start, 0, (size_t)((char *)&__bss_end - (char *)&__bss_start));
  m4_exit(main() == 0);
}

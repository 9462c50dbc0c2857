/* main.c: the golden check on an emulated Cortex-M4F (QEMU mps2-an386, built and run by
 * .ci/embed). Opens the model blob in place in flash, runs one chunk on the fixed-point
 * path (and the f32 path when the blob has f32 weights) through liblsdppo.a built for
 * thumbv7em-none-eabihf, and compares bits and op counts with ref.h from infer-core's
 * Rust API on the host. Also measures, on the emulated target, the deepest stack of
 * lsdppo_model_open and lsdppo_act_fixed (stack painting) and the SysTick time of one
 * chunk, which with QEMU's -icount shift=0 counts emulated instructions (not cycles). */
#include <stdint.h>
#include <string.h>

#include "check.h"
#include "m4.h"

#ifndef REF_WS_VALUES
#error "ref.h must define REF_WS_VALUES and REF_WS_SPIKES"
#endif

extern const uint8_t model_blob[], model_blob_end[];
extern uint32_t __stack_limit, __bss_start, __bss_end;

static lsdppo_model model;
static lsdppo_counter counter;
static int32_t values[REF_WS_VALUES];
static uint8_t spikes[REF_WS_SPIKES];

#define PAINT 0xA5C35A3Cu

static inline uint32_t sp_now(void) {
  uint32_t sp;
  __asm__ volatile("mov %0, sp" : "=r"(sp));
  return sp;
}

/* Fills the unused stack below this function's frame with PAINT. */
static __attribute__((noinline)) void paint(void) {
  volatile uint32_t *p = &__stack_limit;
  volatile uint32_t *end = (volatile uint32_t *)(sp_now() - 64);
  while (p < end) *p++ = PAINT;
}

/* Lowest stack address written since the last paint. */
static uint32_t lowest_written(void) {
  const volatile uint32_t *p = &__stack_limit;
  while (*p == PAINT) p++;
  return (uint32_t)p;
}

static int report_stack(const char *what, uint32_t top) {
  uint32_t low = lowest_written();
  if (low <= (uint32_t)&__stack_limit) {
    m4_say("FAIL: stack overflow (the 64 KiB stack region is exhausted):");
    m4_say(what);
    return 1;
  }
  check_line(m4_say, "stack: ", top - low, what);
  return 0;
}

/* SysTick ticks of a loop of 2,000,000 instructions (subs + bne, 1,000,000 times). */
static uint64_t ticks_of_2m_instructions(void) {
  m4_ticks_start();
  uint32_t n = 1000000u;
  __asm__ volatile("1: subs %0, %0, #1\n\tbne 1b" : "+r"(n));
  return m4_ticks();
}

int main(void) {
  int fails = 0;
  m4_say("golden check of config " REF_NAME " on an emulated Cortex-M4F (QEMU mps2-an386)");
  size_t len = (size_t)(model_blob_end - model_blob);

  uint32_t top = sp_now();
  paint();
  lsdppo_status st = lsdppo_model_open(model_blob, len, &model);
  fails += report_stack(" bytes deep: lsdppo_model_open (CRC and validation)", top);
  if (st != LSDPPO_STATUS_OK) {
    m4_say("FAIL: lsdppo_model_open returned:");
    m4_say(lsdppo_status_str(st));
    return 1;
  }
  lsdppo_info info;
  lsdppo_model_info(&model, &info);
  if (info.blob != model_blob) {
    m4_say("FAIL: the model does not borrow the blob in place");
    fails++;
  } else {
    check_line(m4_say, "ok: model borrows the blob in place at address ", (uintptr_t)info.blob,
               (uintptr_t)info.blob < 0x20000000u ? " (code memory, the board's flash)"
                                                  : " (PSRAM)");
  }
  check_line(m4_say, "blob bytes: ", info.blob_len, "");
  check_line(m4_say, "RAM of data+bss (handle, counter, workspace): ",
             (uint64_t)((char *)&__bss_end - (char *)&__bss_start), " bytes");

  size_t nv = 0, ns = 0;
  lsdppo_workspace_size(&model, &nv, &ns);
  check_line(m4_say, "workspace: ", (uint64_t)(nv * 4 + ns), " bytes");

  /* One measured chunk: stack depth and emulated time. */
  int32_t chunk[REF_CHUNK_LEN];
  top = sp_now();
  paint();
  m4_ticks_start();
  st = lsdppo_act_fixed(&model, ref_obs_q16, REF_OBS_LEN, REF_SEED, LSDPPO_NOISE_DDPM, values, nv,
                        spikes, ns, &counter, chunk, REF_CHUNK_LEN);
  uint64_t ticks = m4_ticks();
  fails += report_stack(" bytes deep: lsdppo_act_fixed (one chunk)", top);
  if (st != LSDPPO_STATUS_OK) {
    m4_say("FAIL: lsdppo_act_fixed returned:");
    m4_say(lsdppo_status_str(st));
    return 1;
  }
#if REF_HAS_F32
  {
    float obs_f[REF_OBS_LEN], out_f[REF_CHUNK_LEN];
    memcpy(obs_f, ref_obs_f32_bits, sizeof obs_f);
    top = sp_now();
    paint();
    st = lsdppo_act_f32(&model, obs_f, REF_OBS_LEN, REF_SEED, LSDPPO_NOISE_DDPM, (float *)values,
                        nv, spikes, ns, &counter, out_f, REF_CHUNK_LEN);
    fails += report_stack(" bytes deep: lsdppo_act_f32 (one chunk)", top);
    fails += st != LSDPPO_STATUS_OK;
  }
#endif
  uint64_t cal = ticks_of_2m_instructions();
  check_line(m4_say, "emulated: SysTick ticks per chunk: ", ticks, "");
  check_line(m4_say, "emulated: SysTick ticks per 2,000,000 instructions: ", cal, "");
  if (cal > 0) {
    check_line(m4_say, "emulated: instructions per chunk (QEMU -icount, not cycles): ~",
               ticks * 2000000u / cal, "");
  }

  fails += check_golden(m4_say, &model, values, REF_WS_VALUES, spikes, REF_WS_SPIKES, &counter);
  m4_say(fails ? "m4 golden check: FAILED" : "m4 golden check: all checks passed");
  return fails ? 1 : 0;
}

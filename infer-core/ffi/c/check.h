/* check.h: the golden comparison shared by the host C test and the Cortex-M program.
 * Runs one chunk of the model through the C API and compares bits and counts with the
 * reference header (ref.h, written by infer-core's Rust API on the host). `say` prints
 * one line (stdio on the host, semihosting on the target). Returns failures. */
#ifndef LSDPPO_CHECK_H
#define LSDPPO_CHECK_H

#include <stddef.h>
#include <stdint.h>
#include <string.h>

#include "lsdppo.h"
#include "ref.h"

typedef void (*say_fn)(const char *line);

/* A decimal of v into buf (no printf on the target). */
static char *check_u64(char *buf, uint64_t v) {
  char tmp[24];
  int n = 0;
  do {
    tmp[n++] = (char)('0' + (v % 10));
    v /= 10;
  } while (v != 0);
  while (n > 0) *buf++ = tmp[--n];
  *buf = 0;
  return buf;
}

static void check_line(say_fn say, const char *a, uint64_t v, const char *b) {
  char line[160];
  size_t n = strlen(a);
  if (n > 100) n = 100;
  memcpy(line, a, n);
  char *end = check_u64(line + n, v);
  size_t m = strlen(b);
  if (m > 56) m = 56;
  memcpy(end, b, m);
  end[m] = 0;
  say(line);
}

static void totals_of(const lsdppo_counter *c, uint64_t t[12]) {
  lsdppo_counts_t s;
  memset(&s, 0, sizeof s);
  lsdppo_counts(c, &s);
  const uint64_t v[12] = {s.macs,        s.acs,           s.spikes,        s.neuron_updates,
                          s.layernorm_elems, s.activation_evals, s.sampler_ops, s.noise_draws,
                          s.sdli_gates,  s.normalize_ops, s.denoise_steps, s.chunks};
  memcpy(t, v, sizeof v);
}

/* Compares n words; prints the first difference. */
static int check_words(say_fn say, const char *what, const void *got, const void *want, size_t n) {
  const uint32_t *g = (const uint32_t *)got, *w = (const uint32_t *)want;
  for (size_t i = 0; i < n; i++) {
    if (g[i] != w[i]) {
      check_line(say, "FAIL: ", (uint64_t)i, " is the first differing entry of:");
      say(what);
      return 1;
    }
  }
  return 0;
}

static int check_counts(say_fn say, const char *what, const uint64_t got[12], const uint64_t want[12]) {
  for (int i = 0; i < 12; i++) {
    if (got[i] != want[i]) {
      check_line(say, "FAIL: counter #", (uint64_t)i, " differs in:");
      say(what);
      check_line(say, "  got  ", got[i], "");
      check_line(say, "  want ", want[i], "");
      return 1;
    }
  }
  return 0;
}

/* The whole golden check on an opened model. `values`/`spikes` are the caller's
 * workspace (sizes checked here). */
static int check_golden(say_fn say, const lsdppo_model *model, int32_t *values, size_t values_cap,
                        uint8_t *spikes, size_t spikes_cap, lsdppo_counter *counter) {
  int fails = 0;
  size_t nv = 0, ns = 0;
  if (lsdppo_workspace_size(model, &nv, &ns) != LSDPPO_STATUS_OK || nv > values_cap ||
      ns > spikes_cap) {
    say("FAIL: workspace size unavailable or larger than the buffers");
    return 1;
  }
  /* The blob under test is the one the reference was computed from: its stored CRC-32
   * (which lsdppo_model_open checked against its bytes) is the reference blob's. This
   * catches changed bytes that happen not to change the chunk (e.g. a one-LSB weight
   * change below the output resolution); the comparisons below catch the rest. */
  lsdppo_info info;
  memset(&info, 0, sizeof info);
  lsdppo_model_info(model, &info);
  const uint8_t *tail = info.blob + info.blob_len - 4;
  uint32_t crc = (uint32_t)tail[0] | (uint32_t)tail[1] << 8 | (uint32_t)tail[2] << 16 |
                 (uint32_t)tail[3] << 24;
  if (info.blob_len != REF_BLOB_LEN || crc != REF_BLOB_CRC) {
    say("FAIL: the blob is not the one the reference was computed from (length or CRC-32)");
    fails++;
  } else {
    say("ok: the blob is the one the reference was computed from (length and CRC-32)");
  }
  int32_t chunk[REF_CHUNK_LEN];
  uint64_t t[12];
  lsdppo_counter_reset(counter);
  lsdppo_status st = lsdppo_act_fixed(model, ref_obs_q16, REF_OBS_LEN, REF_SEED, LSDPPO_NOISE_DDPM,
                                      values, nv, spikes, ns, counter, chunk, REF_CHUNK_LEN);
  if (st != LSDPPO_STATUS_OK) {
    say("FAIL: lsdppo_act_fixed returned:");
    say(lsdppo_status_str(st));
    return 1;
  }
  totals_of(counter, t);
  fails += check_words(say, "fixed-point chunk bits", chunk, ref_chunk_fixed, REF_CHUNK_LEN);
  fails += check_counts(say, "fixed-point op counts", t, ref_counts_fixed);
  if (fails == 0) {
    check_line(say, "ok: fixed-point chunk bits equal the Rust reference (", REF_CHUNK_LEN,
               " values)");
    check_line(say, "ok: fixed-point MACs equal the Rust reference: ", t[0], "");
    check_line(say, "ok: fixed-point ACs equal the Rust reference: ", t[1], "");
  }
#if REF_HAS_F32
  {
    float obs_f[REF_OBS_LEN], out_f[REF_CHUNK_LEN];
    memcpy(obs_f, ref_obs_f32_bits, sizeof obs_f);
    lsdppo_counter_reset(counter);
    st = lsdppo_act_f32(model, obs_f, REF_OBS_LEN, REF_SEED, LSDPPO_NOISE_DDPM, (float *)values, nv,
                        spikes, ns, counter, out_f, REF_CHUNK_LEN);
    if (st != LSDPPO_STATUS_OK) {
      say("FAIL: lsdppo_act_f32 returned:");
      say(lsdppo_status_str(st));
      return fails + 1;
    }
    totals_of(counter, t);
    int f = check_words(say, "f32 chunk bits", out_f, ref_chunk_f32_bits, REF_CHUNK_LEN);
    f += check_counts(say, "f32 op counts", t, ref_counts_f32);
    if (f == 0) say("ok: f32 chunk bits and op counts equal the Rust reference");
    fails += f;
  }
#endif
  return fails;
}

#endif

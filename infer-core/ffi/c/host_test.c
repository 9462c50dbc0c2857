/* host_test.c: the C test of the C API on the host (built and run by .ci/embed).
 * Loads a model blob from a file (the committed golden blob), runs one chunk on the
 * fixed-point and the f32 path through liblsdppo.a and compares bits and op counts with
 * ref.h, which infer-core's Rust API wrote from the blob the writer regenerates; then
 * checks that broken blobs and arguments give their status codes. Exit 0 only if all
 * checks pass. */
#include <stdio.h>
#include <stdlib.h>
#include <string.h>

#include "check.h"

static void say(const char *line) { printf("%s\n", line); }

static int expect(const char *what, lsdppo_status got, lsdppo_status want) {
  if (got == want) return 0;
  printf("FAIL: %s: got %d (%s), want %d (%s)\n", what, (int)got, lsdppo_status_str(got), (int)want,
         lsdppo_status_str(want));
  return 1;
}

int main(int argc, char **argv) {
  if (argc != 2) {
    fprintf(stderr, "usage: %s MODEL.bin\n", argv[0]);
    return 2;
  }
  FILE *f = fopen(argv[1], "rb");
  if (!f) {
    perror(argv[1]);
    return 2;
  }
  static uint8_t blob[1 << 20];
  size_t len = fread(blob, 1, sizeof blob, f);
  fclose(f);

  static lsdppo_model model;
  static lsdppo_counter counter;
  int fails = 0;
  char why[128];
  lsdppo_status st = lsdppo_model_open(blob, len, &model);
  if (st != LSDPPO_STATUS_OK) {
    lsdppo_explain_blob(blob, len, why, sizeof why);
    printf("FAIL: lsdppo_model_open: %s\n", why);
    return 1;
  }
  lsdppo_info info;
  fails += expect("lsdppo_model_info", lsdppo_model_info(&model, &info), LSDPPO_STATUS_OK);
  if (info.blob != blob) {
    printf("FAIL: the model does not borrow the caller's blob\n");
    fails++;
  }
  printf("model: %u bytes, obs %u, chunk %u, K %u, T %u, M %u, hidden %u, %u-bit weights\n",
         (unsigned)info.blob_len, info.obs_dim, info.chunk_len, info.k_steps, info.snn_t,
         info.blocks, info.hidden, info.weight_bits);

  size_t nv = 0, ns = 0;
  lsdppo_workspace_size(&model, &nv, &ns);
  int32_t *values = calloc(nv, sizeof *values);
  uint8_t *spikes = calloc(ns, 1);
  fails += check_golden(say, &model, values, nv, spikes, ns, &counter);

  /* Errors come back as status codes. */
  int32_t out[REF_CHUNK_LEN];
  fails += expect("short workspace",
                  lsdppo_act_fixed(&model, ref_obs_q16, REF_OBS_LEN, 1, LSDPPO_NOISE_MEAN_PATH, values,
                                   nv - 1, spikes, ns, &counter, out, REF_CHUNK_LEN),
                  LSDPPO_STATUS_WORKSPACE_TOO_SMALL);
  fails += expect("wrong observation length",
                  lsdppo_act_fixed(&model, ref_obs_q16, REF_OBS_LEN - 1, 1, LSDPPO_NOISE_MEAN_PATH,
                                   values, nv, spikes, ns, &counter, out, REF_CHUNK_LEN),
                  LSDPPO_STATUS_OBS_LENGTH);
  fails += expect("unknown noise mode",
                  lsdppo_act_fixed(&model, ref_obs_q16, REF_OBS_LEN, 1, 7, values, nv, spikes, ns,
                                   &counter, out, REF_CHUNK_LEN),
                  LSDPPO_STATUS_BAD_ARGUMENT);
  fails += expect("output inside the workspace",
                  lsdppo_act_fixed(&model, ref_obs_q16, REF_OBS_LEN, 1, LSDPPO_NOISE_MEAN_PATH,
                                   values, nv, spikes, ns, &counter, values, REF_CHUNK_LEN),
                  LSDPPO_STATUS_OVERLAP);
  fails += expect("null model", lsdppo_workspace_size(NULL, &nv, &ns), LSDPPO_STATUS_NULL_POINTER);
  static lsdppo_model closed;
  fails += expect("model never opened", lsdppo_workspace_size(&closed, &nv, &ns),
                  LSDPPO_STATUS_NOT_OPEN);
  fails += expect("truncated blob", lsdppo_model_open(blob, len - 1, &closed),
                  LSDPPO_STATUS_TRUNCATED);
  blob[len / 2] ^= 0x40;
  fails += expect("one flipped byte", lsdppo_model_open(blob, len, &closed),
                  LSDPPO_STATUS_CHECKSUM_MISMATCH);
  lsdppo_explain_blob(blob, len, why, sizeof why);
  printf("explained: %s\n", why);
  blob[len / 2] ^= 0x40;
  blob[0] = 'X';
  fails += expect("bad magic", lsdppo_model_open(blob, len, &closed), LSDPPO_STATUS_BAD_MAGIC);

  free(values);
  free(spikes);
  if (fails) {
    printf("c host test: %d check(s) FAILED\n", fails);
    return 1;
  }
  printf("c host test: all checks passed\n");
  return 0;
}

// cpp_check.cpp: the header from C++ (F´ and other C++ flight frameworks), built and run
// by .ci/embed: it must compile without warnings, keep its sizes, and link and run.
#include "lsdppo.h"

static_assert(sizeof(lsdppo_model) == 8 * LSDPPO_MODEL_WORDS, "model handle size");
static_assert(sizeof(lsdppo_counter) == 8 * LSDPPO_COUNTER_WORDS, "counter size");
static_assert(sizeof(lsdppo_counts_t) == 12 * 8, "twelve totals");

int main() {
  static lsdppo_model model{};
  size_t values = 0, spikes = 0;
  const lsdppo_status st = lsdppo_workspace_size(&model, &values, &spikes);
  return st == LSDPPO_STATUS_NOT_OPEN ? 0 : 1;
}

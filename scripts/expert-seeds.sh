#!/usr/bin/env bash
# The experts on seeds they were not tuned on (docs/RESULTS.md, "Experts"): for each task,
# 100 attempts (DART noise 0.1) under each base seed 0–9, through the generation path;
# prints the per-seed table with the phase every failed attempt ended in, then the lowest
# per-seed success of each task. Floor: ≥ 0.95 on every seed.
# Usage: scripts/expert-seeds.sh [task ...]   (default: all five tasks)
#        ATTEMPTS=N NOISE=x FIRST=a LAST=b scripts/expert-seeds.sh cap
# A failed attempt is replayed step by step with
#   target/release/examples/expert_sweep trace <task> <attempt> <noise> <base seed>
set -euo pipefail
cd "$(dirname "$0")/.."
cargo build --release -p expert --example expert_sweep --quiet
tasks=("$@")
[ ${#tasks[@]} -gt 0 ] || tasks=(all)
for t in "${tasks[@]}"; do
  target/release/examples/expert_sweep seeds "$t" "${ATTEMPTS:-100}" "${NOISE:-0.1}" "${FIRST:-0}" "${LAST:-9}"
done

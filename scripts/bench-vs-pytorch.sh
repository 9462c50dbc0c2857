#!/usr/bin/env bash
# Side-by-side benchmarks against the PyTorch reference: `lsdppo bench train` and
# `lsdppo bench infer` with --against-pytorch, REPS times each, every JSON line (with the
# 1-minute load average before the run) appended to OUT. Needs python/.venv
# (scripts/setup-pytorch-ref.sh) or PYTHON. Usage:
#   scripts/bench-vs-pytorch.sh [REPS=3] [SECONDS=2] [OUT=runs/bench-vs-pytorch.jsonl] [PYTORCH_THREADS=2]
set -euo pipefail
cd "$(dirname "$0")/.."
reps="${1:-3}"; secs="${2:-2}"; out="${3:-runs/bench-vs-pytorch.jsonl}"; threads="${4:-2}"
bin="${LSDPPO:-target/release/lsdppo}"
[ -x "$bin" ] || cargo build --release -p tools
mkdir -p "$(dirname "$out")"
for r in $(seq 1 "$reps"); do
  for what in train infer; do
    load="$(cut -d' ' -f1 /proc/loadavg 2>/dev/null || echo null)"
    line="$("$bin" bench "$what" --seconds "$secs" --pytorch-threads "$threads" \
      --against-pytorch ${PYTHON:+"$PYTHON"} --json | tail -1)"
    printf '{"bench":"%s","rep":%s,"load_avg_1m":%s,"date":"%s","result":%s}\n' \
      "$what" "$r" "$load" "$(date -u +%FT%TZ)" "$line" | tee -a "$out"
  done
done

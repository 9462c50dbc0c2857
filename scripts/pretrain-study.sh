#!/usr/bin/env bash
# The pretraining study of docs/RESULTS.md: for each task, 200 expert demonstrations, the
# CPU-default SDP pretrained with configs/fast.toml, exported, and evaluated for 100
# episodes on the fixed-point path. Resumable: a task whose eval.json exists is skipped.
# Usage: [EPOCHS=N] scripts/pretrain-study.sh [task ...]   (default: all five tasks, 300 epochs)
set -euo pipefail
cd "$(dirname "$0")/.."
tasks=("$@")
[ ${#tasks[@]} -gt 0 ] || tasks=(hatch stow cap panel drawer)
cargo build --release -p tools --quiet
bin=target/release/lsdppo
# shellcheck source=scripts/pretrain-run.sh
source scripts/pretrain-run.sh
out=runs/study
mkdir -p "$out" data
for t in "${tasks[@]}"; do
  d="$out/$t"
  if [ -f "$d/eval.json" ]; then echo "$t: done ($d/eval.json)"; continue; fi
  mkdir -p "$d"
  [ -f "data/$t.demos" ] || $bin demos --task "$t" --episodes 200 --seed 0 --out "data/$t.demos" --json | tail -1 > "$d/demos.json"
  epochs=${EPOCHS:+--epochs $EPOCHS}
  # shellcheck disable=SC2086
  pretrain_export_eval "$d" "$t" "data/$t.demos" --config configs/fast.toml $epochs
  echo "$t: $(cat "$d/eval.json")"
done

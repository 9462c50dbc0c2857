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
out=runs/study
mkdir -p "$out" data
for t in "${tasks[@]}"; do
  d="$out/$t"
  if [ -f "$d/eval.json" ]; then echo "$t: done ($d/eval.json)"; continue; fi
  mkdir -p "$d"
  [ -f "data/$t.demos" ] || $bin demos --task "$t" --episodes 200 --seed 0 --out "data/$t.demos" --json | tail -1 > "$d/demos.json"
  if [ -f "$d/pretrain.ckpt" ]; then resume=--resume; else resume=; fi
  start=$(date +%s)
  epochs=${EPOCHS:+--epochs $EPOCHS}
  $bin pretrain --demos "data/$t.demos" --out "$d" --config configs/fast.toml $epochs $resume --json | tail -1 > "$d/pretrain.json"
  echo "{\"train_seconds\": $(( $(date +%s) - start ))}" > "$d/train_time.json"
  $bin export --ckpt "$d/pretrain.ckpt" --out "$d/$t.sdp" --force --json | tail -1 > "$d/export.json"
  $bin eval --model "$d/$t.sdp" --task "$t" --episodes 100 --seed 1 --backend fixed --json | tail -1 > "$d/eval.json.tmp"
  mv "$d/eval.json.tmp" "$d/eval.json"
  echo "$t: $(cat "$d/eval.json")"
done

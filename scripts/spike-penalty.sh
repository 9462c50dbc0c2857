#!/usr/bin/env bash
# The spike-penalty study of docs/RESULTS.md ("Trading success for spikes"): for each task,
# 200 expert demonstrations (seed 0), the CPU-default SDP pretrained with configs/fast.toml
# for EPOCHS epochs at each firing-rate penalty weight λ in LAMBDAS, exported, then one
# `lsdppo sweep` over those models × 8- and 16-bit weights, 100 episodes on seed 1 (seeds
# the demonstrations never used), on infer-core's fixed-point path.
# Resumable: a finished pretraining or export is skipped, and the sweep reuses its points.
# Usage: [EPOCHS=150] [LAMBDAS="0 0.2 1"] scripts/spike-penalty.sh [task ...]  (default: hatch stow)
set -euo pipefail
cd "$(dirname "$0")/.."
tasks=("$@")
[ ${#tasks[@]} -gt 0 ] || tasks=(hatch stow)
epochs=${EPOCHS:-150}
read -r -a lambdas <<< "${LAMBDAS:-0 0.2 1}"
cargo build --release -p tools --quiet
bin=target/release/lsdppo
out=runs/spike-penalty
mkdir -p "$out" data
for t in "${tasks[@]}"; do
  [ -f "data/$t.demos" ] || $bin demos --task "$t" --episodes 200 --seed 0 --out "data/$t.demos" --json | tail -1
  models=()
  for l in "${lambdas[@]}"; do
    d="$out/$t-l$l"
    mkdir -p "$d"
    if [ ! -f "$d/pretrain.json" ]; then
      if [ -f "$d/pretrain.ckpt" ]; then resume=--resume; else resume=; fi
      $bin pretrain --demos "data/$t.demos" --out "$d" --config configs/fast.toml --epochs "$epochs" \
        --spike-penalty "$l" $resume --json | tail -1 > "$d/pretrain.json.tmp"
      mv "$d/pretrain.json.tmp" "$d/pretrain.json"
    fi
    [ -f "$d/$t-l$l.sdp" ] || $bin export --ckpt "$d/pretrain.ckpt" --out "$d/$t-l$l.sdp" --json | tail -1
    echo "$t λ=$l: $(cat "$d/pretrain.json")"
    models+=("$d/$t-l$l.sdp")
  done
  $bin sweep --task "$t" --models "${models[@]}" --weight-bits 8,16 --episodes 100 --seed 1 \
    --out "$out/sweep-$t" --json | tail -1 > "$out/sweep-$t.json"
  cat "$out/sweep-$t/sweep.csv"
done

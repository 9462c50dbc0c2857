#!/usr/bin/env bash
# i8 per-channel weights against i16 on the five task models (issue 16, item 3): for each
# task, the study's SDP (runs/study/<task>/pretrain.ckpt, see scripts/pretrain-study.sh)
# is exported twice with the current blob format, --weight-bits 16 and 8, and each blob is
# evaluated on the same EPISODES (default 200) test episodes, seed 1, fixed-point path.
# Resumable: a finished evaluation (eval.json) is kept. The table, with the i16 interval
# and a two-sided two-proportion test: python3 scripts/quant-table.py [OUT].
# Usage: [EPISODES=200] [OUT=runs/quant] scripts/quant-check.sh [--dry-run] [task ...]
set -euo pipefail
out=${OUT:-runs/quant}
cd "$(dirname "$0")/.."
# shellcheck source=scripts/study-args.sh
source scripts/study-args.sh
study_args "$@"
# Minutes per 200-episode evaluation alone on the two cores (2026-12-22/24 measurements:
# ≈ 3 on cap, ≈ 6 on drawer; stow guessed from its episode length, hatch/panel at H 256).
eval_min() { case $1 in drawer | stow) echo 6 ;; cap) echo 3 ;; *) echo 2 ;; esac; }
est=0
for t in "${tasks[@]}"; do
  case $t in hatch | stow | cap | panel | drawer) ;; *) echo "unknown task $t (hatch stow cap panel drawer)" >&2; exit 1 ;; esac
  [ -f "runs/study/$t/pretrain.ckpt" ] || { echo "$t: no runs/study/$t/pretrain.ckpt; run scripts/pretrain-study.sh $t first" >&2; exit 1; }
  for b in 16 8; do
    [ -f "$out/$t/i$b/eval.json" ] || est=$((est + $(eval_min "$t") * episodes / 200))
  done
done
echo "i8 vs i16 of ${tasks[*]} in $out: about $est minutes left on 2 cores"
[ $dry = 1 ] && exit 0
cargo build --release -p tools --quiet
private_bin "$out"
for t in "${tasks[@]}"; do
  for b in 16 8; do
    d=$out/$t/i$b
    [ -f "$d/eval.json" ] && continue
    mkdir -p "$d"
    $bin export --ckpt "runs/study/$t/pretrain.ckpt" --out "$d/$t.sdp" --weight-bits "$b" --no-f32 \
      --force --json | tail -1 > "$d/export.json"
    $bin eval --model "$d/$t.sdp" --task "$t" --episodes "$episodes" --seed 1 --backend fixed \
      --json | tail -1 > "$d/eval.json.tmp"
    mv "$d/eval.json.tmp" "$d/eval.json"
    echo "$t/i$b: $(cat "$d/eval.json")"
  done
done

#!/usr/bin/env bash
# i8 spike agreement of two builds on the same checkpoints and inputs: each build exports
# the quickstart and the cap study SDP with --weight-bits 8 (f32 kept) and cross-checks
# them over 200 mean-path chunks, plus the paper-width random blob. Used for the blob
# format 3 -> 4 table of docs/RESULTS.md (OLD: a binary of the earlier build, e.g. the
# private copy runs/quant/.lsdppo). Output: one JSON line per (build, model) in OUT/log.
# Usage: OLD=path/to/old/lsdppo [NEW=target/release/lsdppo] [OUT=runs/xcheck-i8] scripts/i8-crosscheck.sh
set -euo pipefail
cd "$(dirname "$0")/.."
: "${OLD:?set OLD to the lsdppo binary of the earlier build}"
NEW=${NEW:-target/release/lsdppo}
out=${OUT:-runs/xcheck-i8}
mkdir -p "$out"
for who in OLD NEW; do
  b=${!who}
  $b export --ckpt runs/quickstart/pretrain.ckpt --out "$out/qs-$who.sdp" --weight-bits 8 --force --json >/dev/null
  $b export --ckpt runs/study/cap/pretrain.ckpt --out "$out/cap-$who.sdp" --weight-bits 8 --force --json >/dev/null
  for m in qs cap; do
    echo "$who $m $($b crosscheck --model "$out/$m-$who.sdp" --chunks 200 --json | tail -1)"
  done
  echo "$who paper $($b crosscheck --random paper --obs-dim 31 --weight-bits 8 --chunks 200 --json | tail -1)"
done | tee "$out/log"

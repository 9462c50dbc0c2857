#!/usr/bin/env bash
# The pretraining study of docs/RESULTS.md: for each task, 200 expert demonstrations and the
# SDP pretrained with the task's recipe (scripts/recipe.sh: dataset flags, width, epochs),
# exported with i16 weights, and evaluated for 100 episodes (seed 1) on the fixed-point
# path. Resumable: a task whose eval.json exists is skipped, a started one resumes.
# Usage: [EPOCHS=N] scripts/pretrain-study.sh [task ...]   (default: all five tasks;
# EPOCHS overrides the recipe's epoch count)
set -euo pipefail
cd "$(dirname "$0")/.."
tasks=("$@")
[ ${#tasks[@]} -gt 0 ] || tasks=(hatch stow cap panel drawer)
cargo build --release -p tools --quiet
bin=target/release/lsdppo
# shellcheck source=scripts/pretrain-run.sh
source scripts/pretrain-run.sh
# shellcheck source=scripts/recipe.sh
source scripts/recipe.sh
out=runs/study
mkdir -p "$out"
for t in "${tasks[@]}"; do
  d="$out/$t"
  if [ -f "$d/eval.json" ]; then echo "$t: done ($d/eval.json)"; continue; fi
  mkdir -p "$d"
  make_recipe_demos "$t" "$d/demos.json"
  flags=("${recipe_pretrain_flags[@]}")
  if [ -n "${EPOCHS:-}" ]; then
    for i in "${!flags[@]}"; do [ "${flags[$i]}" = --epochs ] && flags[i+1]=$EPOCHS; done
  fi
  pretrain_export_eval "$d" "$t" "$recipe_demos" "${flags[@]}"
  echo "$t: $(cat "$d/eval.json")"
done

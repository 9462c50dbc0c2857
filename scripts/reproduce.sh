#!/usr/bin/env bash
# The whole study of the README at CPU scale, resumable: demonstrations and pretraining
# (scripts/pretrain-study.sh), the SDP / SDPPO / L-SDPPO ablation (scripts/ablation.sh),
# the baselines of Table II (scripts/baselines.sh, MINUTES=5 per RL baseline and task),
# then `lsdppo report` (tables, curves, trajectories in runs/ablation/report/).
# Every stage skips what is already done, so rerunning after an interruption continues.
# Usage: scripts/reproduce.sh [--dry-run]
set -euo pipefail
cd "$(dirname "$0")/.."
weak=(stow cap drawer)
strong=(hatch panel)
# Durations measured on the 2-core reference machine (README): pretraining with the
# recipe (scripts/recipe.sh) 4–5 min per strong task and 10–18 min per weak one (H 512),
# demonstrations < 1 min, the ablation as scripts/ablation.sh --dry-run estimates it
# (SDPPO, then L-SDPPO, 75 iterations each on both cores for the weak tasks, 12 for the
# strong ones, five evaluations of 200 episodes per task); baselines ≈ 30 min per task (DP pretraining 4–8 min,
# PPO, GPPO and DPPO 5 min each, their evaluations).
todo_min=0
for t in "${weak[@]}"; do [ -f "runs/study/$t/eval.json" ] || todo_min=$((todo_min + 20)); done
for t in "${strong[@]}"; do [ -f "runs/study/$t/eval.json" ] || todo_min=$((todo_min + 7)); done
# The ablation estimates its own part (per task, from measured iteration times).
minutes_of() { grep -o 'about [0-9]*' | grep -o '[0-9]*'; }
todo_min=$((todo_min + $(scripts/ablation.sh --dry-run "${weak[@]}" | minutes_of)))
todo_min=$((todo_min + $(ITERS=12 scripts/ablation.sh --dry-run "${strong[@]}" | minutes_of)))
for t in "${weak[@]}" "${strong[@]}"; do [ -f "runs/ablation/$t/dppo/eval.json" ] || todo_min=$((todo_min + 30)); done
echo "estimated time left: about $todo_min minutes on 2 cores"
[ "${1:-}" = "--dry-run" ] && exit 0
scripts/pretrain-study.sh hatch panel stow cap drawer
ITERS=12 scripts/ablation.sh "${strong[@]}"
scripts/ablation.sh "${weak[@]}"
MINUTES=5 scripts/baselines.sh gbc gbc-sample dp ppo ppo-sample gppo gppo-sample dppo
target/release/lsdppo report --runs runs/ablation --paper-widths

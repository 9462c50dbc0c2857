#!/usr/bin/env bash
# Pilots of the pretraining study (issue: why BC is weak on the free-object tasks): each
# pilot pretrains the SDP on a task's 200 demonstrations with one setting changed, exports
# it with i16 weights and evaluates it for 100 episodes (seed 1) on the fixed-point path.
# Resumable: a pilot whose eval.json exists is skipped, a pilot with a checkpoint resumes.
# Results: runs/bc-pilots/<name>/{pretrain,eval,train_time}.json;
# `python3 scripts/pilot-table.py` prints them as a table. A dataset is made only if its file
# is missing: the datasets of the earlier pilots came from the experts of their day (the cap
# and stow releases changed since), so regenerating them gives other demonstrations.
#
# Usage: scripts/bc-pilots.sh NAME [NAME ...]   (pilots below; default: all)
set -euo pipefail
cd "$(dirname "$0")/.."

# name | task | dataset (made with the flags that follow if missing) | `lsdppo demos` flags | pretrain flags
pilots=(
  "hatch-e150|hatch|data/hatch.demos||--config configs/fast.toml --epochs 150"
  "panel-e150|panel|data/panel.demos||--config configs/fast.toml --epochs 150"
  "drawer-e150|drawer|data/drawer.demos||--config configs/fast.toml --epochs 150"
  "cap-e150|cap|data/cap.demos||--config configs/fast.toml --epochs 150"
  "cap-e600|cap|data/cap.demos||--config configs/fast.toml --epochs 600"
  "cap-1mode-e150|cap|data/cap-front-near.demos|--modes front/near|--config configs/fast.toml --epochs 150"
  "cap-relnoise-e150|cap|data/cap-relnoise.demos|--release-noise 0.03|--config configs/fast.toml --epochs 150"
  "stow-1mode-e150|stow|data/stow-front-low.demos|--modes front/low|--config configs/fast.toml --epochs 150"
  "stow-e600|stow|data/stow.demos||--config configs/fast.toml --epochs 600"
  "drawer-e600|drawer|data/drawer.demos||--config configs/fast.toml --epochs 600"
  # After the cap expert's release follows the lid (closed loop) instead of holding still:
  "cap-servo-e150|cap|data/cap-servo.demos||--config configs/fast.toml --epochs 150"
  "cap-servo-relnoise-e150|cap|data/cap-servo-relnoise.demos|--release-noise 0.03|--config configs/fast.toml --epochs 150"
  # After the stow expert keeps the hand braced against the container while it settles and lets go
  # ("wall" in the names: the first intent, a push onto the back wall, which the cube never reaches):
  "stow-wall-relnoise-e150|stow|data/stow-wall-relnoise.demos|--release-noise 0.03|--config configs/fast.toml --epochs 150"
  "stow-wall-e150|stow|data/stow-wall.demos||--config configs/fast.toml --epochs 150"
  # After the drawer expert keeps 3 cm more between its palm and the handle:
  "drawer-clear-e150|drawer|data/drawer-clear.demos||--config configs/fast.toml --epochs 150"
  "drawer-clear-e400|drawer|data/drawer-clear.demos||--config configs/fast.toml --epochs 400"
  # The two changed experts with a longer budget (still under 30 min per task):
  "stow-wall-e500|stow|data/stow-wall.demos||--config configs/fast.toml --epochs 500"
  "cap-servo-relnoise-e400|cap|data/cap-servo-relnoise.demos|--release-noise 0.03|--config configs/fast.toml --epochs 400"
  # The three changed experts with one expert mode each (the mode is drawn at random, not from
  # the observation, so a one-step observation cannot tell the learner which mode it is in):
  "cap-servo-relnoise-1mode-e150|cap|data/cap-servo-relnoise-front-near.demos|--modes front/near --release-noise 0.03|--config configs/fast.toml --epochs 150"
  "stow-wall-1mode-e150|stow|data/stow-wall-front-low.demos|--modes front/low|--config configs/fast.toml --epochs 150"
  "drawer-clear-1mode-e150|drawer|data/drawer-clear-front-far.demos|--modes front/far|--config configs/fast.toml --epochs 150"
  # The network twice as wide (H 512, M 2; `lsdppo pretrain --hidden 512`):
  "cap-servo-relnoise-h512-e150|cap|data/cap-servo-relnoise.demos|--release-noise 0.03|--config configs/fast.toml --epochs 150 --hidden 512"
  "drawer-clear-h512-e150|drawer|data/drawer-clear.demos||--config configs/fast.toml --epochs 150 --hidden 512"
  "stow-wall-h512-e150|stow|data/stow-wall.demos||--config configs/fast.toml --epochs 150 --hidden 512"
)

want=("$@")
cargo build --release -p tools --quiet
bin=target/release/lsdppo
# shellcheck source=scripts/pretrain-run.sh
source scripts/pretrain-run.sh
out=runs/bc-pilots
mkdir -p "$out" data
for p in "${pilots[@]}"; do
  IFS='|' read -r name task demos demo_flags flags <<<"$p"
  if [ ${#want[@]} -gt 0 ] && [[ ! " ${want[*]} " == *" $name "* ]]; then continue; fi
  d="$out/$name"
  if [ -f "$d/eval.json" ]; then echo "$name: done ($d/eval.json)"; continue; fi
  mkdir -p "$d"
  # shellcheck disable=SC2086
  [ -f "$demos" ] || $bin demos --task "$task" --episodes 200 --seed 0 $demo_flags --out "$demos" --json | tail -1 > "$d/demos.json"
  # shellcheck disable=SC2086
  pretrain_export_eval "$d" "$task" "$demos" $flags
  echo "$name: $(cat "$d/eval.json")"
done

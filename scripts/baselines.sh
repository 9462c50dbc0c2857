#!/usr/bin/env bash
# The baselines of Table II at CPU scale, into runs/ablation/<task>/<method>/ beside the
# SDP / SDPPO / L-SDPPO runs of scripts/ablation.sh, so `lsdppo report` reads them all.
#   gbc   Gaussian behaviour cloning on the task's recipe dataset (scripts/recipe.sh, 100
#         epochs), acting with the mean
#   gbc-sample  the same checkpoint evaluated with seeded draws from its Gaussian
#   dp    the ANN diffusion MLP pretrained like the SDP (the same recipe: dataset, width,
#         epochs; scripts/recipe.sh), exported, fixed-point eval
#   ppo   Gaussian PPO from scratch            (configs/ppo.toml: 20 minutes per task)
#   gppo  PPO from the gbc checkpoint          (configs/gppo.toml: actor lr 3e-5)
#   ppo-sample, gppo-sample  those states evaluated with seeded draws (as they act in training)
#   dppo  DPPO on the dp checkpoint (configs/dppo.toml: the same code and settings as the
#         SDPPO runs of scripts/ablation.sh)
# MINUTES, when set, overrides the configs' time limit of the RL baselines (ppo, gppo, dppo).
# Evaluations: seed 1; 200 episodes for dp and dppo (as the ablation's, which the
# significance table compares them with; EPISODES overrides), 100 for the others.
# Resumable: finished evaluations are kept.
# Usage: [TASKS="stow cap"] [MINUTES=20] scripts/baselines.sh [method ...]
set -euo pipefail
cd "$(dirname "$0")/.."
methods=("$@")
[ ${#methods[@]} -gt 0 ] || methods=(gbc gbc-sample dp ppo ppo-sample gppo gppo-sample dppo)
read -r -a tasks <<< "${TASKS:-hatch stow cap panel drawer}"
minutes=()
if [ -n "${MINUTES:-}" ]; then minutes=(--max-minutes "$MINUTES"); fi
cargo build --release -p tools --quiet
# shellcheck source=scripts/recipe.sh
source scripts/recipe.sh
out=runs/ablation
mkdir -p "$out"
bin=$out/.lsdppo-baselines
# Replaced by rename, so a copy still running from another invocation is not disturbed.
cp target/release/lsdppo "$bin.tmp.$$"
mv "$bin.tmp.$$" "$bin"
for t in "${tasks[@]}"; do
  make_recipe_demos "$t"
  demos=$recipe_demos
  for m in "${methods[@]}"; do
    d=$out/$t/$m
    [ -f "$d/eval.json" ] && { echo "$t/$m: done"; continue; }
    mkdir -p "$d"
    case $m in
      gbc) $bin baseline gbc --demos "$demos" --out "$d" --force --json | tail -1 > "$d/run.json" ;;
      gbc-sample)
        [ -f "$out/$t/gbc/gbc.ckpt" ] || { echo "$t: run the gbc baseline first" >&2; exit 1; }
        cp "$out/$t/gbc/gbc.ckpt" "$d/gbc.ckpt"
        $bin baseline gbc --out "$d" --eval-only --act sample --json | tail -1 > "$d/run.json" ;;
      dp)
        p=runs/study-dp/$t
        mkdir -p "$p"
        flags=(--kind ann "${recipe_pretrain_flags[@]}")
        if [ -f "$p/pretrain.ckpt" ]; then flags=(--resume); fi
        $bin pretrain --demos "$demos" --out "$p" "${flags[@]}" --json | tail -1 > "$p/pretrain.json"
        $bin export --ckpt "$p/pretrain.ckpt" --out "$d/model.sdp" --force --json | tail -1 > "$d/export.json"
        $bin eval --model "$d/model.sdp" --task "$t" --episodes "${EPISODES:-200}" --seed 1 --backend fixed \
          --save-success "$d/episode.demos" --json | tail -1 > "$d/eval.json.tmp"
        mv "$d/eval.json.tmp" "$d/eval.json" ;;
      ppo|gppo)
        if [ -f "$d/ppo.state" ]; then resume=--resume; else resume=; fi
        # GPPO steps 10x smaller (configs/gppo.toml says why).
        src=(--task "$t"); [ "$m" = gppo ] && src=(--gbc "$out/$t/gbc/gbc.ckpt")
        $bin baseline "$m" --config "configs/$m.toml" "${src[@]}" --out "$d" \
          ${minutes[@]+"${minutes[@]}"} $resume --json | tail -1 > "$d/run.json" ;;
      ppo-sample|gppo-sample)
        src=$out/$t/${m%-sample}
        [ -f "$src/ppo.state" ] || { echo "$t: run the ${m%-sample} baseline first" >&2; exit 1; }
        cp "$src/ppo.state" "$d/ppo.state"
        $bin baseline "${m%-sample}" --out "$d" --eval-only --act sample --json | tail -1 > "$d/run.json" ;;
      dppo)
        [ -f "runs/study-dp/$t/pretrain.ckpt" ] || { echo "$t: run the dp baseline first" >&2; exit 1; }
        if [ -f "$d/finetune.state" ]; then resume=--resume; else resume=; fi
        $bin finetune --config configs/dppo.toml --ckpt "runs/study-dp/$t/pretrain.ckpt" \
          --out "$d" --demos "$demos" ${minutes[@]+"${minutes[@]}"} \
          $resume --json > "$d/finetune.log" 2>&1
        tail -1 "$d/finetune.log" > "$d/finetune.json"
        $bin eval --model "$d/finetuned.sdp" --task "$t" --episodes "${EPISODES:-200}" --seed 1 --backend fixed \
          --save-success "$d/episode.demos" --json | tail -1 > "$d/eval.json.tmp"
        mv "$d/eval.json.tmp" "$d/eval.json" ;;
      *) echo "unknown method $m (gbc gbc-sample dp ppo ppo-sample gppo gppo-sample dppo)" >&2; exit 1 ;;
    esac
    [ -f "$d/eval.json" ] && echo "$t/$m: $(cat "$d/eval.json")"
  done
done

#!/usr/bin/env bash
# The SDP / SDPPO / L-SDPPO ablation of the README (paper Table III) at CPU scale.
# For each task: the pretrained SDP of runs/study/<task> (see scripts/pretrain-study.sh) is
# fine-tuned with SDPPO and with L-SDPPO, the two runs side by side (one core each); then
# the three blobs are evaluated for 100 episodes with seed 1 on the fixed-point path.
# Resumable: an interrupted fine-tuning continues from its state, finished evaluations
# are kept. The table: `lsdppo report --runs runs/ablation`.
# The fine-tuning settings are the README's, committed as configs/ablation-sdppo.toml and
# configs/ablation-l-sdppo.toml: decoder scope, actor lr 1e-4, the paper's clip schedule and
# batch (10,000), 32 envs, the BC term of Eq. 23 with c_b = 0.5 on the task's recipe dataset (scripts/recipe.sh),
# validation every 8 iterations on seeds apart from the test seeds, at most 150 iterations
# or 20 minutes. L-SDPPO first adapts the pretrained network to the SDLI gate at ψ_max (20
# epochs of the pretraining loss on the demonstrations, every layer) and then runs at ψ_max.
# The variables override the configs only when set: ITERS, MINUTES, ENVS, BC (c_b), ADAPT
# (adaptation epochs; ADAPT=0 skips it and ramps ψ over a quarter of the iterations
# instead, as the paper's warm-up) and EXTRA (further finetune flags, given after the
# config, so they override its keys). Besides the final blob (<method>/) the
# best-validation blob is evaluated too (<method>-best/).
# Usage: [ITERS=150] [MINUTES=20] [ENVS=32] [BC=0.5] [ADAPT=20] [EXTRA="..."] [OUT=runs/ablation]
#        scripts/ablation.sh [task ...]
set -euo pipefail
cd "$(dirname "$0")/.."
tasks=("$@")
[ ${#tasks[@]} -gt 0 ] || tasks=(hatch stow cap panel drawer)
flags=()
if [ -n "${ITERS:-}" ]; then flags+=(--iterations "$ITERS"); fi
if [ -n "${MINUTES:-}" ]; then flags+=(--max-minutes "$MINUTES"); fi
if [ -n "${ENVS:-}" ]; then flags+=(--envs "$ENVS"); fi
if [ -n "${BC:-}" ]; then flags+=(--bc-coef "$BC"); fi
read -r -a extra <<< "${EXTRA:-}"
cargo build --release -p tools --quiet
# shellcheck source=scripts/recipe.sh
source scripts/recipe.sh
out=${OUT:-runs/ablation}
mkdir -p "$out"
# A private copy, so rebuilding the workspace meanwhile does not touch the running study.
bin=$out/.lsdppo
cp target/release/lsdppo "$bin.tmp.$$"
mv "$bin.tmp.$$" "$bin"
for t in "${tasks[@]}"; do
  src=runs/study/$t
  [ -f "$src/pretrain.ckpt" ] || { echo "$t: no $src/pretrain.ckpt; run scripts/pretrain-study.sh $t first" >&2; exit 1; }
  make_recipe_demos "$t"
  pids=()
  for m in sdppo l-sdppo; do
    d=$out/$t/$m
    [ -f "$d/eval.json" ] && continue
    mkdir -p "$d"
    if [ -f "$d/finetune.state" ]; then resume=--resume; else resume=; fi
    cfg=configs/ablation-$m.toml
    sdli=()
    if [ "$m" = l-sdppo ] && [ -n "${ADAPT:-}" ]; then
      if [ "$ADAPT" -gt 0 ]; then sdli=(--sdli-adapt-epochs "$ADAPT")
      else cfg=configs/ablation-sdppo.toml; sdli=(--method l-sdppo); fi
    fi
    $bin finetune --config "$cfg" --ckpt "$src/pretrain.ckpt" --out "$d" \
      --demos "$recipe_demos" ${flags[@]+"${flags[@]}"} ${sdli[@]+"${sdli[@]}"} \
      ${extra[@]+"${extra[@]}"} $resume --json > "$d/finetune.log" 2>&1 &
    pids+=($!)
  done
  for p in "${pids[@]}"; do wait "$p"; done
  for m in sdp sdppo l-sdppo sdppo-best l-sdppo-best; do
    d=$out/$t/$m
    [ -f "$d/eval.json" ] && continue
    mkdir -p "$d"
    case $m in
      sdp) model=$d/model.sdp; cp "$src/$t.sdp" "$model" ;;
      *-best) [ -f "$out/$t/${m%-best}/best.sdp" ] || continue
              model=$d/model.sdp; cp "$out/$t/${m%-best}/best.sdp" "$model"
              cp "$out/$t/${m%-best}/best.json" "$d/best.json" ;;
      *) model=$d/finetuned.sdp; tail -1 "$d/finetune.log" > "$d/finetune.json" ;;
    esac
    $bin eval --model "$model" --task "$t" --episodes 100 --seed 1 --backend fixed \
      --save-success "$d/episode.demos" --json | tail -1 > "$d/eval.json.tmp"
    mv "$d/eval.json.tmp" "$d/eval.json"
    echo "$t/$m: $(cat "$d/eval.json")"
  done
done

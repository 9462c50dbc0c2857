#!/usr/bin/env bash
# The SDP / SDPPO / L-SDPPO ablation of the README (paper Table III) at CPU scale.
# For each task: the pretrained SDP of runs/study/<task> (see scripts/pretrain-study.sh) is
# fine-tuned with SDPPO and with L-SDPPO, the two runs side by side (one core each); then
# the three blobs are evaluated for 100 episodes with seed 1 on the fixed-point path.
# Resumable: an interrupted fine-tuning continues from its state, finished evaluations
# are kept. The table: `lsdppo report --runs runs/ablation`.
# The fine-tuning settings are the README's: decoder scope, actor lr 1e-4, the paper's clip
# schedule and batch (10,000), 32 envs, the BC term of Eq. 23 with c_b = BC (default 0.5)
# on data/<task>.demos, validation every 8 iterations on seeds apart from the test seeds.
# L-SDPPO first adapts the pretrained network to the SDLI gate at ψ_max (ADAPT epochs,
# default 20, of the pretraining loss on the demonstrations, every layer; ADAPT=0 skips it
# and ramps ψ over a quarter of ITERS instead, as the paper's warm-up) and then runs at ψ_max.
# Each run stops at ITERS iterations or MINUTES minutes, whichever comes first. Besides
# the final blob (<method>/) the best-validation blob is evaluated too (<method>-best/).
# Usage: [ITERS=150] [MINUTES=20] [ENVS=32] [BC=0.5] [ADAPT=20] [EXTRA="..."] [OUT=runs/ablation]
#        scripts/ablation.sh [task ...]
set -euo pipefail
cd "$(dirname "$0")/.."
tasks=("$@")
[ ${#tasks[@]} -gt 0 ] || tasks=(hatch stow cap panel drawer)
iters=${ITERS:-150}
minutes=${MINUTES:-20}
bc=${BC:-0.5}
envs=${ENVS:-32}
adapt=${ADAPT:-20}
extra=${EXTRA:---train-scope decoder --actor-lr 1e-4 --clip-scale 1 --minibatch 10000 --eval-every 8}
cargo build --release -p tools --quiet
out=${OUT:-runs/ablation}
mkdir -p "$out"
# A private copy, so rebuilding the workspace meanwhile does not touch the running study.
bin=$out/.lsdppo
cp target/release/lsdppo "$bin.tmp.$$"
mv "$bin.tmp.$$" "$bin"
for t in "${tasks[@]}"; do
  src=runs/study/$t
  [ -f "$src/pretrain.ckpt" ] || { echo "$t: no $src/pretrain.ckpt; run scripts/pretrain-study.sh $t first" >&2; exit 1; }
  pids=()
  for m in sdppo l-sdppo; do
    d=$out/$t/$m
    [ -f "$d/eval.json" ] && continue
    mkdir -p "$d"
    if [ -f "$d/finetune.state" ]; then resume=--resume; else resume=; fi
    sdli=
    if [ "$m" = l-sdppo ] && [ "$adapt" -gt 0 ]; then sdli="--sdli-adapt-epochs $adapt --psi-warmup 0"; fi
    # shellcheck disable=SC2086
    $bin finetune --ckpt "$src/pretrain.ckpt" --method $m --out "$d" --iterations "$iters" \
      --envs "$envs" --max-minutes "$minutes" $extra $sdli $resume \
      --bc-coef "$bc" --demos "data/$t.demos" --json > "$d/finetune.log" 2>&1 &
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

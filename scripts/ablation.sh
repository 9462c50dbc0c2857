#!/usr/bin/env bash
# The SDP / SDPPO / L-SDPPO ablation of the README (paper Table III) at CPU scale.
# For each task: the pretrained SDP of runs/study/<task> (see scripts/pretrain-study.sh) is
# fine-tuned with SDPPO and then with L-SDPPO, one run after the other on both cores
# (PARALLEL=1: side by side, one core each); then the blobs are evaluated for EPISODES
# (default 200) test episodes with seed 1 on the fixed-point path. The test episodes'
# resets derive from (1, episode index) by a 64-bit hash; the rollouts derive from
# (training seed, iteration, env) and the validation from 1000, so no training or
# validation episode is a test episode.
# Resumable: an interrupted fine-tuning continues from its state, finished evaluations
# are kept. The table: `lsdppo report --runs runs/ablation`.
# The fine-tuning settings are committed as configs/ablation-sdppo.toml and
# configs/ablation-l-sdppo.toml: decoder scope, actor lr 3e-4, the paper's clip schedule × 10 and
# batch (10,000), 32 envs, sampling-std floor 0.03 on the fine-tuned steps, the BC term of
# Eq. 23 with c_b = 0.5 on the task's recipe dataset (scripts/recipe.sh), validation every
# 8 iterations on seeds apart from the test seeds, 40 iterations (a guard stops a run at
# 90 min, and --resume continues it).
# L-SDPPO first adapts the pretrained network to the SDLI gate at ψ_max (20 epochs of the
# pretraining loss on the demonstrations, every layer) and then runs at ψ_max.
# The variables override the configs only when set: ITERS, MINUTES, ENVS, BC (c_b), SEED
# (the fine-tuning seed; use another OUT per seed and `lsdppo report --seed-runs OUT` to put
# the seeds side by side), ADAPT (adaptation epochs; ADAPT=0 skips
# it and ramps ψ over a quarter of the iterations instead, as the paper's warm-up) and EXTRA
# (further finetune flags, given after the config, so they override its keys), METHODS
# (the fine-tuning methods to run, default "sdppo l-sdppo"; the SDP is always evaluated). Besides
# the final blob (<method>/) the best-validation blob is evaluated too (<method>-best/).
# SELECT=K (default 0: off) adds a second selection, <method>-sel/: the run keeps every
# validated policy (--keep-validated), the K best by validation (ties: the later) are
# evaluated again on SEL_EPISODES (default 200) fresh episodes of seed SEL_SEED (default
# 2000, apart from the test seed 1 and the validation seed 1000), and the best of those
# (ties: the later) is tested like the others; select.json says which and why. A K at least
# the number of validations (e.g. SELECT=99) re-evaluates every kept blob.
# EMA=d (default: off) keeps a running average of the actor weights with decay d beside
# each run (finetune --actor-ema d; PPO does not see it, the run's own policies stay those
# of a run without it) and tests it like the actor: <method>-ema/ (the final average),
# <method>-ema-best/ and, with SELECT, <method>-ema-sel/ (over val-ema-*.sdp).
# The time estimate of what is left is printed first; --dry-run prints only that.
# Usage: [ITERS=40] [MINUTES=90] [ENVS=32] [BC=0.5] [ADAPT=20] [SEED=0] [EPISODES=200]
#        [PARALLEL=0] [EXTRA="..."] [METHODS="sdppo l-sdppo"] [OUT=runs/ablation]
#        [SELECT=0] [SEL_EPISODES=200] [SEL_SEED=2000] [EMA=]
#        scripts/ablation.sh [--dry-run] [task ...]
set -euo pipefail
cd "$(dirname "$0")/.."
# shellcheck source=scripts/study-args.sh
source scripts/study-args.sh
study_args "$@"
out=${OUT:-runs/ablation}
parallel=${PARALLEL:-0}
read -r -a methods <<< "${METHODS:-sdppo l-sdppo}"
for m in "${methods[@]}"; do
  case $m in sdppo | l-sdppo) ;; *) echo "METHODS: unknown method $m (sdppo l-sdppo)" >&2; exit 1 ;; esac
done
select=${SELECT:-0}
sel_episodes=${SEL_EPISODES:-200}
sel_seed=${SEL_SEED:-2000}
case $select in '' | *[!0-9]*) echo "SELECT: not a number: $select" >&2; exit 1 ;; esac
ema=${EMA:-}
evals=(sdp)
for m in "${methods[@]}"; do
  evals+=("$m" "$m-best")
  [ "$select" -gt 0 ] && evals+=("$m-sel")
  if [ -n "$ema" ]; then
    evals+=("$m-ema" "$m-ema-best")
    [ "$select" -gt 0 ] && evals+=("$m-ema-sel")
  fi
done
# The estimate, from runs of 2026-12-22 on this 2-core machine (H 512 SDPs, 32 envs, alone
# on the cores): one iteration of 75 ≈ 20 s on cap (13 s rollout), ≈ 42 s on drawer (30 s
# rollout, its episodes are longer), the others guessed from their episode lengths;
# SDLI adaptation ≈ 3 min; one evaluation of 200 episodes ≈ 3 min on cap (2026-12-22).
# Side by side (PARALLEL=1) the two runs take about as long together as one after the other.
# ITERS scales it. At the full scope (EXTRA with --train-scope all) an update costs 10–15×
# the decoder's: 75 iterations ≈ 68 min on stow (36.5 min for 40, 2026-12-25), ≈ 100 on
# drawer (≈ 80 s an iteration), ≈ 95 on cap (22 in 28 min); hatch and panel guessed.
# Evaluations of 200 episodes measured 2026-12-25 alone on the cores: ≈ 1.1 min on stow,
# 2.0–2.6 on drawer (50 validation episodes ≈ 30 s); the estimate rounds them up.
# EXTRA's words, read once: the estimate looks for --train-scope all and --eval-every
# (else the configs' 8: a second selection has at most iters / every + 1 candidates,
# whatever SELECT says), and the runs get them as flags.
read -r -a extra <<< "${EXTRA:-}"
full_scope=0
every=8
for i in "${!extra[@]}"; do
  case ${extra[$i]} in
    --train-scope) [ "${extra[i+1]:-}" = all ] && full_scope=1 ;;
    --eval-every) every=${extra[i+1]:-8} ;;
  esac
done
case $every in '' | 0 | *[!0-9]*) every=8 ;; esac
run_min() {
  if [ "$full_scope" = 1 ]; then
    case $1 in cap) echo 95 ;; drawer) echo 100 ;; stow) echo 68 ;; *) echo 60 ;; esac
  else
    case $1 in cap) echo 26 ;; drawer) echo 55 ;; stow) echo 40 ;; *) echo 20 ;; esac
  fi
}
eval_min() { case $1 in stow) echo 2 ;; *) echo 3 ;; esac; }
iters=${ITERS:-40}
# sel_left SEL: the candidates of the selection SEL still to be evaluated.
sel_left() {
  local k=$select n=$((iters / every + 1)) have
  [ "$k" -gt "$n" ] && k=$n
  have=$(find "$1" -maxdepth 1 -name 'cand-*.json' 2> /dev/null | wc -l)
  [ "$have" -gt "$k" ] && have=$k
  echo $((k - have))
}
est=0
for t in "${tasks[@]}"; do
  for m in "${methods[@]}"; do
    if [ ! -f "$out/$t/$m/finetune.json" ] && [ ! -f "$out/$t/$m/eval.json" ]; then
      r=$(($(run_min "$t") * iters / 75))
      # The guard (MINUTES) stops a run earlier.
      [ -n "${MINUTES:-}" ] && [ "$MINUTES" -lt "$r" ] 2> /dev/null && r=$MINUTES
      est=$((est + r))
      [ "$m" = l-sdppo ] && est=$((est + 3))
    fi
  done
  for m in "${evals[@]}"; do
    [ -f "$out/$t/$m/eval.json" ] || est=$((est + $(eval_min "$t") * episodes / 200))
    case $m in *-sel) [ -f "$out/$t/$m/select.json" ] ||
      est=$((est + $(eval_min "$t") * sel_episodes * $(sel_left "$out/$t/$m") / 200)) ;; esac
  done
done
echo "ablation of ${tasks[*]} in $out: about $est minutes left on 2 cores"
[ $dry = 1 ] && exit 0
flags=()
if [ -n "${ITERS:-}" ]; then flags+=(--iterations "$ITERS"); fi
if [ -n "${MINUTES:-}" ]; then flags+=(--max-minutes "$MINUTES"); fi
if [ -n "${ENVS:-}" ]; then flags+=(--envs "$ENVS"); fi
if [ -n "${BC:-}" ]; then flags+=(--bc-coef "$BC"); fi
if [ -n "${SEED:-}" ]; then flags+=(--seed "$SEED"); fi
if [ "$select" -gt 0 ]; then flags+=(--keep-validated); fi
if [ -n "$ema" ]; then flags+=(--actor-ema "$ema"); fi
# select_blob RUN SEL TASK [PREFIX LOG]: the second selection of RUN's kept validation blobs
# (PREFIX-<iteration>.sdp, default val; their validation in LOG, default validation.jsonl)
# into SEL (cand-<iteration>.json per candidate, select.json, model.sdp); fails when none is
# kept.
select_blob() {
  local run=$1 sel=$2 task=$3 prefix=${4:-val} log=${5:-validation.jsonl} i f c
  mkdir -p "$sel"
  local cands
  cands=$(python3 -c '
import json, os, sys
run, k, prefix, log = sys.argv[1], int(sys.argv[2]), sys.argv[3], sys.argv[4]
rows = [json.loads(l) for l in open(os.path.join(run, log)) if l.strip()]
rows = [r for r in rows if os.path.exists(os.path.join(run, "%s-%03d.sdp" % (prefix, r["iteration"])))]
rows.sort(key=lambda r: (r["val_success_rate"], r["iteration"]), reverse=True)
print(" ".join(str(r["iteration"]) for r in rows[:k]))' "$run" "$select" "$prefix" "$log")
  [ -n "$cands" ] || { echo "$run: no kept validation blobs ($prefix-*.sdp)" >&2; return 1; }
  for i in $cands; do
    f=$run/$(printf '%s-%03d.sdp' "$prefix" "$i")
    c=$sel/cand-$i.json
    [ -f "$c" ] && continue
    $bin eval --model "$f" --task "$task" --episodes "$sel_episodes" --seed "$sel_seed" \
      --backend fixed --json | tail -1 > "$c.tmp"
    mv "$c.tmp" "$c"
    echo "$task: selection candidate $i: $(python3 -c 'import json,sys; print(json.load(open(sys.argv[1]))["success_rate"])' "$c")"
  done
  python3 -c '
import json, os, shutil, sys
run, sel, seed, prefix, log = sys.argv[1], sys.argv[2], int(sys.argv[3]), sys.argv[4], sys.argv[5]
its = [int(i) for i in sys.argv[6:]]
val = {json.loads(l)["iteration"]: json.loads(l) for l in open(os.path.join(run, log)) if l.strip()}
c = [{"iteration": i, "val_success_rate": val[i]["val_success_rate"],
      "sel_success_rate": json.load(open(os.path.join(sel, "cand-%d.json" % i)))["success_rate"]} for i in its]
best = max(c, key=lambda r: (r["sel_success_rate"], r["iteration"]))
shutil.copyfile(os.path.join(run, "%s-%03d.sdp" % (prefix, best["iteration"])), os.path.join(sel, "model.sdp.tmp"))
os.replace(os.path.join(sel, "model.sdp.tmp"), os.path.join(sel, "model.sdp"))
out = {"chosen": best["iteration"], "sel_seed": seed, "sel_episodes": json.load(open(os.path.join(sel, "cand-%d.json" % best["iteration"])))["episodes"], "candidates": c}
open(os.path.join(sel, "select.json.tmp"), "w").write(json.dumps(out) + "\n")
os.replace(os.path.join(sel, "select.json.tmp"), os.path.join(sel, "select.json"))
print("chose iteration %d" % best["iteration"])' "$run" "$sel" "$sel_seed" "$prefix" "$log" $cands
}
cargo build --release -p tools --quiet
# shellcheck source=scripts/recipe.sh
source scripts/recipe.sh
private_bin "$out"
for t in "${tasks[@]}"; do
  src=runs/study/$t
  [ -f "$src/pretrain.ckpt" ] || { echo "$t: no $src/pretrain.ckpt; run scripts/pretrain-study.sh $t first" >&2; exit 1; }
  make_recipe_demos "$t"
  pids=()
  for m in "${methods[@]}"; do
    d=$out/$t/$m
    [ -f "$d/eval.json" ] && continue
    # A finished run (its blob written after the last iteration) is not resumed again.
    [ -f "$d/finetune.json" ] && continue
    mkdir -p "$d"
    if [ -f "$d/finetune.state" ]; then resume=--resume; else resume=; fi
    cfg=configs/ablation-$m.toml
    sdli=()
    if [ "$m" = l-sdppo ] && [ -n "${ADAPT:-}" ]; then
      if [ "$ADAPT" -gt 0 ]; then sdli=(--sdli-adapt-epochs "$ADAPT")
      else cfg=configs/ablation-sdppo.toml; sdli=(--method l-sdppo); fi
    fi
    echo "$t/$m: fine-tuning (log: $d/finetune.log)"
    if [ "$parallel" = 1 ]; then
      $bin finetune --config "$cfg" --ckpt "$src/pretrain.ckpt" --out "$d" \
        --demos "$recipe_demos" ${flags[@]+"${flags[@]}"} ${sdli[@]+"${sdli[@]}"} \
        ${extra[@]+"${extra[@]}"} $resume --json >> "$d/finetune.log" 2>&1 &
      pids+=($!)
    else
      $bin finetune --config "$cfg" --ckpt "$src/pretrain.ckpt" --out "$d" \
        --demos "$recipe_demos" ${flags[@]+"${flags[@]}"} ${sdli[@]+"${sdli[@]}"} \
        ${extra[@]+"${extra[@]}"} $resume --json >> "$d/finetune.log" 2>&1
    fi
  done
  for p in "${pids[@]+"${pids[@]}"}"; do wait "$p"; done
  for m in "${methods[@]}"; do
    d=$out/$t/$m
    [ -f "$d/finetune.json" ] || [ -f "$d/eval.json" ] || tail -1 "$d/finetune.log" > "$d/finetune.json"
  done
  for m in "${evals[@]}"; do
    d=$out/$t/$m
    [ -f "$d/eval.json" ] && continue
    mkdir -p "$d"
    case $m in
      # Exported here by the same binary as the fine-tuned blobs, so that all rows of a
      # task share one blob format and its quantization (the study's blob may be older).
      sdp) model=$d/model.sdp
           $bin export --ckpt "$src/pretrain.ckpt" --out "$model" --force --json | tail -1 > "$d/export.json" ;;
      *-ema-sel) select_blob "$out/$t/${m%-ema-sel}" "$d" "$t" val-ema validation-ema.jsonl || continue
                 model=$d/model.sdp ;;
      *-sel) select_blob "$out/$t/${m%-sel}" "$d" "$t" || continue
             model=$d/model.sdp ;;
      *-ema-best) [ -f "$out/$t/${m%-ema-best}/best-ema.sdp" ] || continue
                  model=$d/model.sdp; cp "$out/$t/${m%-ema-best}/best-ema.sdp" "$model"
                  cp "$out/$t/${m%-ema-best}/best-ema.json" "$d/best.json" ;;
      *-best) [ -f "$out/$t/${m%-best}/best.sdp" ] || continue
              model=$d/model.sdp; cp "$out/$t/${m%-best}/best.sdp" "$model"
              cp "$out/$t/${m%-best}/best.json" "$d/best.json" ;;
      *-ema) [ -f "$out/$t/${m%-ema}/finetuned-ema.sdp" ] || continue
             model=$d/model.sdp; cp "$out/$t/${m%-ema}/finetuned-ema.sdp" "$model" ;;
      *) model=$d/finetuned.sdp ;;
    esac
    $bin eval --model "$model" --task "$t" --episodes "$episodes" --seed 1 --backend fixed \
      --save-success "$d/episode.demos" --json | tail -1 > "$d/eval.json.tmp"
    mv "$d/eval.json.tmp" "$d/eval.json"
    echo "$t/$m: $(cat "$d/eval.json")"
  done
done

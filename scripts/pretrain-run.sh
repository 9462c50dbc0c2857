# Sourced by scripts/pretrain-study.sh and scripts/bc-pilots.sh (needs $bin, the lsdppo
# binary). pretrain_export_eval DIR TASK DEMOS [PRETRAIN FLAGS...]: pretrains in DIR on the
# dataset DEMOS (resuming DIR's checkpoint if there is one), exports the blob with i16
# weights, evaluates it for 100 episodes (seed 1) on the fixed-point path, and writes
# pretrain.json, train_time.json, export.json and, last, eval.json (a finished run's mark).
# A resumed run gets only --resume: its checkpoint holds its settings, and `lsdppo
# pretrain` refuses --config, --hidden and --blocks on a resume.
pretrain_export_eval() {
  local d=$1 task=$2 demos=$3
  shift 3
  local flags=("$@")
  if [ -f "$d/pretrain.ckpt" ]; then flags=(--resume); fi
  local start
  start=$(date +%s)
  $bin pretrain --demos "$demos" --out "$d" "${flags[@]}" --json | tail -1 > "$d/pretrain.json"
  echo "{\"train_seconds\": $(( $(date +%s) - start ))}" > "$d/train_time.json"
  $bin export --ckpt "$d/pretrain.ckpt" --out "$d/$task.sdp" --force --json | tail -1 > "$d/export.json"
  $bin eval --model "$d/$task.sdp" --task "$task" --episodes 100 --seed 1 --backend fixed --json | tail -1 > "$d/eval.json.tmp"
  mv "$d/eval.json.tmp" "$d/eval.json"
}

# Sourced by the study scripts (ablation.sh, quant-check.sh): study_args "$@" sets
#   dry    1 when the first argument is --dry-run (then dropped), else 0
#   tasks  the remaining arguments, or all five tasks when none are left
#   episodes  test episodes per evaluation: EPISODES, default 200
study_args() {
  dry=0
  if [ "${1:-}" = "--dry-run" ]; then dry=1; shift; fi
  tasks=("$@")
  [ ${#tasks[@]} -gt 0 ] || tasks=(hatch stow cap panel drawer)
  episodes=${EPISODES:-200}
}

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

# private_bin OUT: copies target/release/lsdppo to OUT/.lsdppo and sets bin to it, so that
# rebuilding the workspace meanwhile does not touch a running study.
private_bin() {
  bin=$1/.lsdppo
  mkdir -p "$1"
  cp target/release/lsdppo "$bin.tmp.$$"
  mv "$bin.tmp.$$" "$bin"
}

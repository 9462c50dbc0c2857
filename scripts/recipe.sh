# Sourced by the study scripts (pretrain-study.sh, baselines.sh, ablation.sh): the
# per-task pretraining recipe that the pilots of docs/RESULTS.md ("Why pretraining is weak
# on the free-object tasks") chose, in one place so that the SDP, the DP baseline and the
# fine-tuning runs all start from the same data and settings.
#
# recipe TASK sets
#   recipe_demos           the dataset (made by `lsdppo demos` with recipe_demo_flags if missing;
#                          under data/recipe/ so that a dataset of an older expert in data/ is
#                          never picked up by mistake)
#   recipe_demo_flags      flags of `lsdppo demos` besides --task/--episodes/--seed/--out
#   recipe_pretrain_flags  flags of `lsdppo pretrain` (the same for --kind snn and ann)
# and fails on an unknown task.
recipe() {
  recipe_demos=data/recipe/$1.demos
  recipe_demo_flags=()
  case $1 in
    hatch | panel)
      # Solved at the CPU default width (1.00 and 0.99 with 150 epochs).
      recipe_pretrain_flags=(--config configs/fast.toml --epochs 150) ;;
    cap)
      # Release noise 0.03 in the expert's release (the data then hold recoveries from a
      # disturbed release) and the network twice as wide.
      recipe_demo_flags=(--release-noise 0.03)
      recipe_pretrain_flags=(--config configs/fast.toml --epochs 150 --hidden 512) ;;
    stow | drawer)
      recipe_pretrain_flags=(--config configs/fast.toml --epochs 150 --hidden 512) ;;
    *)
      echo "recipe: unknown task $1 (hatch stow cap panel drawer)" >&2
      return 1 ;;
  esac
}

# make_recipe_demos TASK [LOG]: the recipe's dataset of TASK, made if missing (200
# demonstrations, seed 0); the JSON summary goes to LOG if given. Needs $bin.
make_recipe_demos() {
  recipe "$1"
  [ -f "$recipe_demos" ] && return 0
  mkdir -p "$(dirname "$recipe_demos")"
  local log=${2:-/dev/null}
  $bin demos --task "$1" --episodes 200 --seed 0 ${recipe_demo_flags[@]+"${recipe_demo_flags[@]}"} \
    --out "$recipe_demos" --json | tail -1 > "$log"
}

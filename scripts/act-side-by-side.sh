#!/usr/bin/env bash
# Batch-1 act() time of two builds of infer-core's profiling example, side by side on this
# machine: rounds alternate between the two binaries so that drift in the machine's load
# hits both alike; prints the median per configuration. Make the "before" binary from an
# older commit with the same example source, e.g.
#   git worktree add /tmp/base <commit> && cp infer-core/examples/act_loop.rs /tmp/base/infer-core/examples/
#   (cd /tmp/base && CARGO_TARGET_DIR=/tmp/base-target cargo build --release -p infer-core --example act_loop)
# Usage: scripts/act-side-by-side.sh BEFORE_BIN AFTER_BIN [ROUNDS]
set -euo pipefail
before=$1 after=$2 rounds=${3:-5}
echo "cpu: $(grep -m1 'model name' /proc/cpuinfo | cut -d: -f2 | sed 's/^ //'); simd: $(grep -o -m1 -w 'avx512f' /proc/cpuinfo || grep -o -m1 -w avx2 /proc/cpuinfo || echo sse2)"
printf '| config | before µs | after µs | after / before |\n|---|---:|---:|---:|\n'
for cfg in "paper snn fixed 20 16" "paper snn fixed 20 8" "paper snn f32 20 16" "paper ann fixed 20 16" "paper ann f32 20 16" \
           "cpu snn fixed 200 16" "cpu snn f32 200 16" "cpu ann fixed 200 16" "cpu ann f32 200 16"; do
  read -r -a a <<< "$cfg"
  b=() n=()
  for _ in $(seq "$rounds"); do
    b+=("$("$before" "${a[@]}" | cut -d' ' -f1)")
    n+=("$("$after" "${a[@]}" | cut -d' ' -f1)")
  done
  mb=$(printf '%s\n' "${b[@]}" | sort -n | sed -n "$(( (rounds + 1) / 2 ))p")
  mn=$(printf '%s\n' "${n[@]}" | sort -n | sed -n "$(( (rounds + 1) / 2 ))p")
  printf '| %s %s %s i%s | %s | %s | %.2f |\n' "${a[0]}" "${a[1]}" "${a[2]}" "${a[4]}" "$mb" "$mn" "$(echo "$mn / $mb" | bc -l)"
done

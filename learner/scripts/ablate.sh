#!/usr/bin/env bash
# Trains every configuration × seed (two runs at a time, one per core; JOBS=N for N), evaluates each run's best
# policy on a fresh twin seed (3 rounds of test episodes), and prints the table of
# `quaid summarize`. Runs that already finished are kept, so a stopped study continues.
#
#   learner/scripts/ablate.sh STEPS OUT "SEEDS" CONFIG...
#   learner/scripts/ablate.sh 60000 runs/ablation "0 1" default learner/configs/paper-normal.toml
#
# CONFIG "default" is the embedded configuration; a run is OUT/<config name>-seed<N>.
set -euo pipefail
steps=$1 out=$2 seeds=$3
shift 3
quaid=${QUAID:-target/debug/quaid}
[ -x "$quaid" ] || cargo build -q -p quaid-lab
mkdir -p "$out"
jobs=()
# Seed by seed, so that a study cut short has every configuration at its first seeds.
for seed in $seeds; do
  for config in "$@"; do jobs+=("$config $(basename "$config" .toml)-seed$seed $seed"); done
done
one() {
  local config=$1 run=$2 seed=$3
  local dir="$out/$run"
  if [ ! -s "$dir/summary.json" ]; then
    rm -rf "$dir"
    local args=(train --steps "$steps" --seed "$seed" --out "$dir" --quiet)
    [ "$config" = default ] || args+=(--config "$config")
    "$quaid" "${args[@]}" > "$out/$run.log" 2>&1 || { echo "$run failed: see $out/$run.log" >&2; return 0; }
  fi
  [ -s "$dir/eval.json" ] || "$quaid" eval --checkpoint "$dir/checkpoints/best" --episodes 3 --seed $((1000 + seed)) --json "$dir/eval.json" > "$dir/eval.log" 2>&1
  echo "done: $run"
}
export -f one
export out steps quaid
printf '%s\n' "${jobs[@]}" | xargs -P "${JOBS:-2}" -L 1 bash -c 'one "$@"' _
runs=()
for j in "${jobs[@]}"; do set -- $j; [ -s "$out/$2/summary.json" ] && runs+=("$out/$2"); done
"$quaid" summarize "${runs[@]}"

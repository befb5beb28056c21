#!/usr/bin/env bash
# The value of fitting (issue 24), over three seeds, with its ceiling: a perturbed twin stands in
# for "your robot"; it is recorded with `quaid record` and the nominal twin fitted to it with
# `quaid fit`; then gait-normal policies are trained, three seeds each, on the nominal twin, on
# the fitted twin and on the perturbed twin itself (the ceiling), and every one is evaluated on
# the perturbed twin (10 rounds, seed 1000). Two trainings at a time (one per core).
#
#     learner/results/fit-value/run.sh [OUT]      # default runs/fit-value; ≈ 1 h on 2 cores
#
# A finished step is not run again (rerun the script to continue). The table: summary.md in OUT,
# copied here with the evaluations.
set -euo pipefail
cd "$(dirname "$0")/../../.."
out=${1:-runs/fit-value}
here=learner/results/fit-value
mkdir -p "$out"
cargo build -q -p quaid-lab
cargo build -q -p quaid-sim --example fit_recovery
quaid=target/debug/quaid
base=learner/configs/gait-normal.toml

# The perturbed twin (fit_recovery's fixed perturbation: stall torque × 1.2, no-load speed
# × 0.85, body mass × 1.25, foot friction × 0.75, latency + 20 ms) and its training file.
robot="$out/robot"
if [ ! -s "$robot/train.toml" ]; then
  target/debug/examples/fit_recovery 0 "$robot"
  latency=$(sed -n '/^\[servo_link\]/,/^\[/s/^latency_s = //p' "$robot/twin.toml")
  friction=$(sed -n '/^\[physics\]/,/^\[/s/^ground_friction = //p' "$robot/twin.toml")
  { cat "$base"; printf '\n# The perturbed twin: "your robot".\n[twin.robot]\nconfig = "%s"\n[twin.servo_link]\nlatency_s = %s\n[twin.physics]\nground_friction = %s\n' \
      "$robot/robot.toml" "$latency" "$friction"; } > "$robot/train.toml.tmp"
  mv "$robot/train.toml.tmp" "$robot/train.toml"
fi

# Record it (≈ 2 min of its clock) and fit the nominal twin to the recording.
[ -s "$out/robot.jsonl" ] || "$quaid" record --config "$robot/train.toml" --out "$out/robot.jsonl"
[ -s "$out/fit/train.toml" ] || "$quaid" fit --log "$out/robot.jsonl" --config "$base" --out "$out/fit" --json > "$out/fit.json"

train() { # NAME CONFIG SEED
  local run="$out/runs/$1-seed$3"
  if [ ! -s "$run/summary.json" ]; then
    if [ -d "$run" ]; then "$quaid" train --resume "$run" --quiet; else "$quaid" train --config "$2" --seed "$3" --out "$run" --quiet; fi
  fi
  [ -s "$run/eval-robot.json" ] || "$quaid" eval --checkpoint "$run/checkpoints/best" --config "$robot/train.toml" --episodes 10 --seed 1000 --json "$run/eval-robot.json" > /dev/null
}
mkdir -p "$out/runs"
jobs_=()
for seed in 0 1 2; do
  for kind in "nominal $base" "fitted $out/fit/train.toml" "ceiling $robot/train.toml"; do
    set -- $kind
    train "$1" "$2" "$seed" > "$out/runs/$1-seed$seed.log" 2>&1 &
    jobs_+=($!)
    if [ ${#jobs_[@]} -ge 2 ]; then wait "${jobs_[0]}"; jobs_=("${jobs_[@]:1}"); fi
  done
done
wait

# The table: each policy on the perturbed twin, mean ± sd over the seeds.
python3 - "$out" > "$out/summary.md" <<'EOF'
import json, math, sys, pathlib
out = pathlib.Path(sys.argv[1])
print("| policy (gait mode, normal resets, 300k steps) | seeds | on the perturbed twin: distance (m) | mean \\|yaw error\\| (°) | return |")
print("|---|---|---|---|---|")
for kind, label in [("nominal", "trained on the nominal twin"), ("fitted", "trained on the fitted twin"), ("ceiling", "trained on the perturbed twin itself (ceiling)")]:
    rows = []
    for seed in range(3):
        e = json.load(open(out / "runs" / f"{kind}-seed{seed}" / "eval-robot.json"))["mean"]
        rows.append((e["metrics"]["distance_m"], math.degrees(e["metrics"]["yaw_error_abs_rad"]), e["mean_return"]))
    def ms(i):
        v = [r[i] for r in rows]; m = sum(v) / len(v)
        return f"{m:.2f} ± {math.sqrt(sum((x - m) ** 2 for x in v) / (len(v) - 1)):.2f}"
    seeds = ", ".join(f"{r[0]:.2f} m / {r[1]:.1f}°" for r in rows)
    print(f"| {label} | {seeds} | {ms(0)} | {ms(1)} | {ms(2)} |")
EOF
cat "$out/summary.md"
mkdir -p "$here"
cp "$out/summary.md" "$out/fit.json" "$here/"
cp "$out/fit/fit.md" "$here/fit.md"
for f in "$out"/runs/*/eval-robot.json; do cp "$f" "$here/$(basename "$(dirname "$f")")-eval-robot.json"; done

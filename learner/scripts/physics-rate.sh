#!/usr/bin/env bash
# The twin's scripted gaits and standing at several physics rates (BENCHMARKS.md "Lower physics
# rates"), on the robot a twin file names. Prints one line per rate and gait: forward distance
# over seeds 0-2 (min-max), the worst tilt and, standing, the drift.
#   learner/scripts/physics-rate.sh ROBOT_TOML [RATES...]
#   learner/scripts/physics-rate.sh robot/quaid-lite.toml 400 200 120 100 80
set -euo pipefail
robot=$(realpath "$1"); shift
rates=${*:-400 200 120 100 80 60}
quaid=${QUAID:-quaid}
tmp=$(mktemp -d)
for hz in $rates; do
  printf '[robot]\nconfig = "%s"\n[physics]\nphysics_hz = %s\n' "$robot" "$hz" > "$tmp/twin.toml"
  for gait in trot crawl stand; do
    dur=8; [ "$gait" = stand ] && dur=60
    for seed in 0 1 2; do
      "$quaid" sim --config "$tmp/twin.toml" --gait "$gait" --duration "$dur" --seed "$seed" --json > "$tmp/$gait-$seed.json"
    done
    python3 - "$hz" "$gait" "$tmp"/"$gait"-*.json <<'PY'
import json, sys
hz, gait, files = sys.argv[1], sys.argv[2], sys.argv[3:]
runs = [json.load(open(f)) for f in files]
fw = [r["forward_m"] for r in runs]
d = [r["distance_m"] for r in runs]
tilt = max(r["max_tilt_deg"] for r in runs)
iv = sum(r["interventions"] for r in runs)
what = f"drift {1000 * max(d):.0f} mm" if gait == "stand" else f"forward {min(fw):.2f}-{max(fw):.2f} m"
print(f"{hz:>5} Hz  {gait:5}  {what:22}  max tilt {tilt:5.1f}°  interventions {iv}")
PY
  done
done
rm -rf "$tmp"

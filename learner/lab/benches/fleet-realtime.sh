#!/usr/bin/env bash
# Does the learner keep up with K robots at 20 Hz? `quaid twin --robots K --clock realtime`
# (each robot on the wall clock at the control rate, as hardware is) and a fleet trainer that
# treats them as hardware (not `simulated`: it never waits for the learner), through a private
# Mosquitto; one update per step after a 1000-step warm-up. Prints updates / (steps − warm-up)
# and any falling-behind warning.  learner/lab/benches/fleet-realtime.sh K [STEPS]
set -euo pipefail
quaid=${QUAID:-target/debug/quaid}
k=${1:-4}
steps=${2:-5000}
dir=$(mktemp -d)
port=$((20000 + RANDOM % 20000))
printf 'listener %s 127.0.0.1\nallow_anonymous true\nset_tcp_nodelay true\n' "$port" > "$dir/mosquitto.conf"
mosquitto -c "$dir/mosquitto.conf" > "$dir/broker.log" 2>&1 &
broker=$!
sleep 0.5
"$quaid" twin --broker "mqtt://127.0.0.1:$port" --robot rt --robots "$k" --clock realtime 2> "$dir/twin.log" &
twin=$!
trap 'kill $twin $broker 2>/dev/null; rm -rf "$dir"' EXIT
sleep 2
robots=$(seq -s, -f 'rt-%g' 1 "$k")
printf '[run]\nwarmup_steps = 1000\nselection_rounds = 0\n[link]\nkind = "mqtt"\nbroker = "mqtt://127.0.0.1:%s"\n' "$port" > "$dir/c.toml"
"$quaid" train --quiet --config "$dir/c.toml" --robots "$robots" --steps "$steps" --out "$dir/run" > /dev/null 2> "$dir/train.log" || { cat "$dir/train.log"; exit 1; }
python3 - "$dir/run/summary.json" "$k" <<'PY'
import json, sys
d = json.load(open(sys.argv[1]))
k, s, u, w = int(sys.argv[2]), d["steps"], d["updates"], d["wall_s"]
print(f"| {k} | {20 * k} | {s} | {u} | {w:.0f} | {s / w:.1f} | {u / max(s - 1000, 1):.3f} |")
PY
grep -h "behind" "$dir/train.log" || echo "(no falling-behind warning)"

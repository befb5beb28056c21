#!/usr/bin/env bash
# A fleet's throughput on one machine, one sitting: collected steps/s and updates/s with 1, 2
# and 4 in-process twins, learning (run.updates_per_step = 1) and collecting only (0). One twin
# is the ordinary run (sync schedule); two and four are fleets (`--robots`, the learner on its
# own thread, twins waiting for it). Prints a table; ratios against the one-twin run.
#   learner/lab/benches/fleet.sh [STEPS]   (default 30000; QUAID=path/to/quaid)
set -euo pipefail
quaid=${QUAID:-target/debug/quaid}
steps=${1:-30000}
dir=$(mktemp -d)
trap 'rm -rf "$dir"' EXIT
echo "| updates per step | twins | steps | updates | wall (s) | steps/s | updates/s | steps/s ratio |"
echo "|---|---|---|---|---|---|---|---|"
for utd in 1 0; do
  printf '[run]\nselection_rounds = 0\nupdates_per_step = %s\n' "$utd" > "$dir/c.toml"
  base=
  for k in 1 2 4; do
    robots=()
    [ "$k" -gt 1 ] && robots=(--robots "$(seq -s, -f 'twin%g' 1 "$k")")
    "$quaid" train --quiet --config "$dir/c.toml" --steps "$steps" "${robots[@]}" --out "$dir/u$utd-k$k" > /dev/null 2> "$dir/log" || { cat "$dir/log"; exit 1; }
    read -r s u w < <(python3 -c "import json,sys; d=json.load(open(sys.argv[1])); print(d['steps'], d['updates'], d['wall_s'])" "$dir/u$utd-k$k/summary.json")
    rate=$(python3 -c "print(f'{$s/$w:.0f} | {$u/$w:.0f}')")
    base=${base:-$(python3 -c "print($s/$w)")}
    echo "| $utd | $k | $s | $u | $(printf %.1f "$w") | $rate | $(python3 -c "print(f'{$s/$w/$base:.2f}')") |"
  done
done

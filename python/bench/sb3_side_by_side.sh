#!/usr/bin/env bash
# Stable-Baselines3 TD3 on quaid/Twin-v0 beside `quaid train`, same twin, same configuration,
# same budget, one sitting (BENCHMARKS.md, "SB3 side by side"). Installs what it needs into its
# own virtual environment (target/sb3-venv: the quaid package from ./python, stable-baselines3
# with PyTorch); the Rust build and its tests need none of it.
#   python/bench/sb3_side_by_side.sh [STEPS] [SEED]     (default 30000 0)
set -euo pipefail
cd "$(dirname "$0")/../.."
venv=${SB3_VENV:-target/sb3-venv}
[ -x "$venv/bin/python" ] || python3 -m venv "$venv"
"$venv/bin/pip" install -q ./python stable-baselines3
cargo build -q -p quaid-lab
exec "$venv/bin/python" python/bench/sb3_side_by_side.py --quaid target/debug/quaid --steps "${1:-30000}" --seed "${2:-0}"

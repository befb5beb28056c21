#!/usr/bin/env python3
"""Ship a finished `quaid experiment`: its report, each run's curve and evaluation, and for each
of the paper's three strategies the best run's best policy (by its best test return, as the
paper selects), with a FROM file whose command reproduces the committed evaluation.

    learner/scripts/ship-experiment.py runs/experiment-paper paper experiment
    learner/scripts/ship-experiment.py runs/experiment-gait gait gait-experiment

writes learner/results/<report>/ (summary.md, results.csv, the figures),
learner/results/<prefix>/<prefix>-<strategy>-seed<k>-{tests.csv,learning_curve.svg,eval.json,
eval-selected.json} and learner/results/policies/<prefix>-<strategy>/. Evaluations are
`quaid eval --episodes 10 --seed 1000` of checkpoints/best and checkpoints/selected. QUAID names
the binary (default: quaid on the PATH)."""

import json
import os
import shutil
import subprocess
import sys
from pathlib import Path

QUAID = os.environ.get("QUAID", "quaid")
STRATEGIES = ["yaw", "uniform", "normal"]


def evaluate(checkpoint: Path, out: Path) -> dict:
    subprocess.run([QUAID, "eval", "--checkpoint", str(checkpoint), "--episodes", "10", "--seed", "1000", "--json", str(out)],
                   check=True, stdout=subprocess.DEVNULL)
    return json.loads(out.read_text())


def main() -> None:
    experiment, prefix, report = Path(sys.argv[1]), sys.argv[2], sys.argv[3]
    results = Path("learner/results")
    # What an earlier experiment shipped under these names goes first (its runs may have been
    # other strategies or seeds: nothing stale stays beside the new report).
    for old in [results / report, results / prefix]:
        if old.exists():
            shutil.rmtree(old)
    (results / report).mkdir(parents=True, exist_ok=True)
    for f in ["summary.md", "results.csv", "learning_curves.png"] + sorted(p.name for p in experiment.glob("trajectories-*.png")):
        shutil.copy(experiment / f, results / report / f)
    runs_out = results / prefix
    runs_out.mkdir(parents=True, exist_ok=True)
    for strategy_dir in sorted((experiment / "runs").iterdir()):
        strategy = strategy_dir.name
        best = None
        finished = []
        for run in sorted(strategy_dir.glob("seed*")):
            # A run still training (or stopped before its end) is left out, as the report leaves it.
            summary_path = run / "summary.json"
            summary = json.loads(summary_path.read_text()) if summary_path.exists() else None
            if summary is None or summary.get("error") or not (run / "checkpoints/selected").exists():
                print(f"{prefix}-{strategy}-{run.name}: not finished, left out", flush=True)
                continue
            finished.append(run)
            stem = runs_out / f"{prefix}-{strategy}-{run.name}"
            shutil.copy(run / "tests.csv", f"{stem}-tests.csv")
            shutil.copy(run / "learning_curve.svg", f"{stem}-learning_curve.svg")
            evaluate(run / "checkpoints/best", Path(f"{stem}-eval.json"))
            evaluate(run / "checkpoints/selected", Path(f"{stem}-eval-selected.json"))
            if best is None or summary["best"]["mean_return"] > best[1]["best"]["mean_return"]:
                best = (run, summary)
            print(f"{prefix}-{strategy}-{run.name}: evaluated", flush=True)
        if strategy not in STRATEGIES or best is None:
            continue
        run, summary = best
        policy = results / "policies" / f"{prefix}-{strategy}"
        if policy.exists():
            shutil.rmtree(policy)
        policy.mkdir(parents=True)
        for f in ["actor.bpk", "encoder.bpk", "meta.json"]:
            shutil.copy(run / "checkpoints/best" / f, policy / f)
        shutil.copy(run / "config.toml", policy / "config.toml")
        seeds = sorted(r.name.removeprefix("seed") for r in finished)
        name = f"{prefix}-{strategy}-{run.name}"
        (policy / "FROM").write_text(
            f"The best checkpoint (by mean test return, {summary['best']['mean_return']:.2f}, after step {summary['best']['after_step']}) "
            f"of the run {name}, the best of seeds {seeds[0]}-{seeds[-1]} by that return: its curve and evaluation are learner/results/{prefix}/{name}-*.\n"
            f"Trained with: quaid experiment --config learner/configs/{'experiment' if prefix == 'paper' else prefix + '-experiment'}.toml (strategy {strategy}, {run.name})\n"
            f"Reproduce its evaluation: quaid eval --checkpoint learner/results/policies/{prefix}-{strategy} --episodes 10 --seed 1000\n")
        print(f"{policy}: from {name}", flush=True)


if __name__ == "__main__":
    main()

//! The experiment's report: `results.csv`, `summary.md`, the learning curves (mean over seeds)
//! and the trajectories of each strategy's best run.

use std::fmt::Write as _;
use std::path::{Path, PathBuf};

use anyhow::{Context, Result};
use quaid_learner::TestRound;
use quaid_learner::record::metric;

use super::config::{ExperimentConfig, Strategy};
use crate::plot::Panel;
use crate::validate::Validation;

/// One trained run's outcome, as the tables need it.
#[derive(Clone, Debug)]
pub struct RunResult {
    pub strategy: String,
    pub seed: u64,
    pub dir: PathBuf,
    pub best: TestRound,
    pub curve: Vec<TestRound>,
    pub validations: Vec<Validation>,
}

fn mean_sd(values: &[f64]) -> (f64, f64) {
    let n = values.len().max(1) as f64;
    let mean = values.iter().sum::<f64>() / n;
    let var = values.iter().map(|v| (v - mean).powi(2)).sum::<f64>() / (n - 1.0).max(1.0);
    (mean, var.sqrt())
}

fn pm(values: &[f64], digits: usize) -> String {
    let (m, s) = mean_sd(values);
    if values.len() > 1 { format!("{m:.digits$} ± {s:.digits$}") } else { format!("{m:.digits$}") }
}

/// `results.csv`, `summary.md`, `learning_curves.{svg,png}`, `trajectories-<course>-<period>s.{svg,png}`.
pub fn report(config: &ExperimentConfig, out: &Path, results: &[RunResult], quick: bool) -> Result<()> {
    let mut csv = String::from("strategy,seed,best_after_step,best_return,distance_m,yaw_error_abs_rad,course,period_s,completed,waypoints_reached,waypoints,interventions,time_s,path_m,cross_track_mean_m,cross_track_max_m\n");
    for r in results {
        for v in &r.validations {
            let _ = writeln!(
                csv,
                "{},{},{},{:.3},{:.4},{:.4},{},{},{},{},{},{},{:.2},{:.3},{:.4},{:.4}",
                r.strategy,
                r.seed,
                r.best.after_step,
                r.best.mean_return,
                metric(&r.best, "distance_m"),
                metric(&r.best, "yaw_error_abs_rad"),
                v.course.name,
                v.follow.period_s,
                v.completed,
                v.waypoints_reached,
                v.waypoints,
                v.interventions,
                v.time_s,
                v.path_m,
                v.cross_track_mean_m,
                v.cross_track_max_m
            );
        }
    }
    std::fs::write(out.join("results.csv"), csv).context("writing results.csv")?;

    let strategies: Vec<&Strategy> = config.strategies.iter().filter(|s| results.iter().any(|r| r.strategy == s.name)).collect();
    let runs_of = |s: &Strategy| results.iter().filter(|r| r.strategy == s.name).collect::<Vec<_>>();
    let mut md = format!("# Experiment `{}`{}\n\n", config.name, if quick { " (--quick: scaled down, not the study)" } else { "" });
    let periods: Vec<String> = config.validation.periods_s.iter().map(|p| format!("{p} s")).collect();
    let _ = writeln!(md, "{} runs; best policy of each run by its mean test return; validation on the twin (seed {}), a new heading every {} (the paper: 5 s), at most {} s per course. Mean ± standard deviation over seeds.\n", results.len(), config.validation.seed, periods.join(" or "), if quick { config.quick.max_time_s } else { config.validation.max_time_s });
    md.push_str("## Training (best test round)\n\n| strategy | seeds | best test return | distance per test episode, m | mean \\|yaw error\\|, ° |\n|---|---|---|---|---|\n");
    for s in &strategies {
        let runs = runs_of(s);
        let col = |f: &dyn Fn(&RunResult) -> f64| runs.iter().map(|r| f(r)).collect::<Vec<_>>();
        let _ = writeln!(
            md,
            "| {} | {} | {} | {} | {} |",
            s.name,
            runs.len(),
            pm(&col(&|r| r.best.mean_return), 1),
            pm(&col(&|r| metric(&r.best, "distance_m")), 2),
            pm(&col(&|r| metric(&r.best, "yaw_error_abs_rad").to_degrees()), 1)
        );
    }
    let legs = config.validations()?;
    md.push_str("\n## Validation\n\n| strategy | course, heading period | completed | waypoints reached | interventions | cross-track mean, m | cross-track max, m | time, s |\n|---|---|---|---|---|---|---|---|\n");
    for s in &strategies {
        let runs = runs_of(s);
        for (c, (course, period_s, _)) in legs.iter().enumerate() {
            let name = format!("{}, {period_s} s", course.name);
            let vs: Vec<&Validation> = runs.iter().filter_map(|r| r.validations.get(c)).collect();
            let col = |f: &dyn Fn(&Validation) -> f64| vs.iter().map(|v| f(v)).collect::<Vec<_>>();
            let _ = writeln!(
                md,
                "| {} | {name} | {}/{} | {} of {} | {} | {} | {} | {} |",
                s.name,
                vs.iter().filter(|v| v.completed).count(),
                vs.len(),
                pm(&col(&|v| v.waypoints_reached as f64), 1),
                vs.first().map_or(0, |v| v.waypoints),
                pm(&col(&|v| v.interventions as f64), 1),
                pm(&col(&|v| v.cross_track_mean_m), 3),
                pm(&col(&|v| v.cross_track_max_m), 3),
                pm(&col(&|v| v.time_s), 1)
            );
        }
    }

    // Learning curves: each strategy's mean over its seeds on a common grid of steps (test
    // rounds fall at different steps per seed: episodes cut short by exits end sooner), each
    // seed's value being its latest round at or before the grid point.
    let grid_step = 5000u64.min(results.iter().flat_map(|r| r.curve.first()).map(|c| c.after_step.max(1)).min().unwrap_or(5000));
    let mean_curves: Vec<(String, Vec<TestRound>)> = strategies
        .iter()
        .map(|s| {
            let runs = runs_of(s);
            let first = runs.iter().filter_map(|r| r.curve.first()).map(|c| c.after_step).max().unwrap_or(0);
            let last = runs.iter().filter_map(|r| r.curve.last()).map(|c| c.after_step).min().unwrap_or(0);
            let names: Vec<String> = runs.iter().find_map(|r| r.curve.first()).map(|c| c.metrics.iter().map(|(n, _)| n.clone()).collect()).unwrap_or_default();
            let rounds = (first.div_ceil(grid_step)..=last / grid_step)
                .map(|k| {
                    let at = k * grid_step;
                    let held: Vec<&TestRound> = runs.iter().filter_map(|r| r.curve.iter().rev().find(|c| c.after_step <= at)).collect();
                    let avg = |f: &dyn Fn(&TestRound) -> f64| held.iter().map(|r| f(r)).sum::<f64>() / held.len().max(1) as f64;
                    TestRound { after_step: at, mean_return: avg(&|r| r.mean_return), metrics: names.iter().map(|n| (n.clone(), avg(&|r| metric(r, n)))).collect() }
                })
                .collect();
            (s.name.clone(), rounds)
        })
        .collect();
    let panels: Vec<Panel> = crate::plot::curve_panels(&mean_curves).into_iter().filter(|p| ["mean test return", "distance_m", "yaw_error_abs_rad", "interventions"].contains(&p.title.as_str())).collect();
    crate::plot::curves(&out.join("learning_curves"), "training steps (mean over seeds)", &panels)?;
    md.push_str("\n## Figures\n\n![learning curves](learning_curves.png)\n\n");

    // Trajectories: per course and period, each strategy's best run (by best test return).
    for (c, (course, period_s, dir)) in legs.iter().enumerate() {
        let paths: Vec<_> = strategies
            .iter()
            .filter_map(|s| runs_of(s).into_iter().max_by(|a, b| a.best.mean_return.total_cmp(&b.best.mean_return)))
            .filter_map(|r| r.validations.get(c).map(|v| v.path(&format!("{} (seed {}){}", r.strategy, r.seed, if v.completed { "" } else { ": not completed" }))))
            .collect();
        crate::plot::trajectory(&out.join(format!("trajectories-{dir}")), &format!("{}, a heading every {period_s} s: each strategy's best run", course.name), course, &paths)?;
        let _ = writeln!(md, "![{dir}](trajectories-{dir}.png)\n");
    }
    md.push_str("Every run: `runs/<strategy>/seed<k>/` (its training logs, `learning_curve.png`, and `validate/<course>-<period>s/` with `validation.json`, `trajectory.csv`, `trajectory.png`). All numbers: `results.csv`.\n");
    std::fs::write(out.join("summary.md"), md).context("writing summary.md")?;
    Ok(())
}

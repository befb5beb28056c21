//! The paper's study in one command (`quaid experiment`): for each heading strategy and seed,
//! train on the twin, take the run's best policy (by its test rounds), validate it on every
//! course, and write one folder — a results table, learning curves (the paper's Fig. 4),
//! trajectories (its Fig. 6) and `summary.md`.
//!
//! Runs go in parallel (`jobs`, one per core), each into `OUT/runs/<strategy>/seed<k>/`. A run
//! whose `summary.json` says it finished is kept, and a validation whose `validation.json`
//! exists is kept, so a stopped experiment continues where it stopped (a run cut off in the
//! middle goes on from its last resumable checkpoint, as if never stopped).

mod config;
mod summary;

use std::collections::VecDeque;
use std::path::Path;
use std::sync::atomic::{AtomicBool, Ordering};
use std::sync::{Arc, Mutex};

use anyhow::{Context, Result, bail, ensure};
use indicatif::{MultiProgress, ProgressBar, ProgressStyle};
use quaid_learner::{LearnerError, RunDir, TrainConfig, TrainOptions, train};

pub use config::{ExperimentConfig, Quick, Strategy, ValidationConfig};
pub use summary::{RunResult, report};

use crate::course::FollowConfig;
use crate::plot::draw_curve;
use crate::twin::{open_env, twin_config};
use crate::validate::{Validation, validate_policy};

/// Runs (or continues) the experiment into `out`; returns every run's result. `shard` (K, N)
/// runs only every N-th run from the K-th (1-based), strategies by seeds in the file's order.
/// Setting `stop` stops the runs in flight cleanly and starts no more (run the same command to
/// continue).
pub fn run(config: &ExperimentConfig, base_dir: &Path, out: &Path, quick: bool, shard: Option<(usize, usize)>, stop: Option<Arc<AtomicBool>>) -> Result<Vec<RunResult>> {
    std::fs::create_dir_all(out).with_context(|| format!("creating {}", out.display()))?;
    std::fs::write(out.join("experiment.toml"), toml::to_string(config)?).context("saving the experiment file")?;
    let seeds = if quick { &config.quick.seeds } else { &config.seeds };
    let mut tasks = VecDeque::new();
    for strategy in &config.strategies {
        for &seed in seeds {
            // Configurations are checked before anything trains.
            tasks.push_back((strategy.clone(), seed, config.train_config(base_dir, strategy, seed, quick)?));
        }
    }
    if let Some((k, n)) = shard {
        ensure!((1..=n).contains(&k), "shard {k}/{n}: K must be within 1..=N");
        tasks = tasks.into_iter().enumerate().filter(|(i, _)| i % n == k - 1).map(|(_, t)| t).collect();
    }
    let total = tasks.len();
    let bars = MultiProgress::new();
    let overall = bars.add(ProgressBar::new(total as u64));
    overall.set_style(ProgressStyle::with_template("{elapsed_precise} {pos}/{len} runs trained and validated {msg}").expect("template"));
    let queue = Mutex::new(tasks);
    let results = Mutex::new(Vec::new());
    let failures = Mutex::new(Vec::new());
    let max_time_s = if quick { config.quick.max_time_s } else { config.validation.max_time_s };
    std::thread::scope(|scope| {
        for _ in 0..config.jobs.min(total) {
            scope.spawn(|| {
                loop {
                    if stop.as_ref().is_some_and(|s| s.load(Ordering::Relaxed)) {
                        break;
                    }
                    let Some((strategy, seed, train_config)) = queue.lock().expect("queue").pop_front() else { break };
                    let dir = out.join("runs").join(&strategy.name).join(format!("seed{seed}"));
                    let bar = bars.insert_before(&overall, ProgressBar::new(0));
                    bar.set_prefix(format!("{}/seed{seed} ", strategy.name));
                    let result = one_run(config, &strategy, seed, &train_config, &dir, max_time_s, &bar, stop.clone());
                    bar.finish_and_clear();
                    bars.remove(&bar);
                    match result {
                        Ok(r) => {
                            let done: Vec<String> = r.validations.iter().map(|v| format!("{} at {} s {}", v.course.name, v.follow.period_s, if v.completed { "completed" } else { "not completed" })).collect();
                            say(&bars, format!("{}/seed{seed}: best test return {:.1} after step {}; {}", strategy.name, r.best.mean_return, r.best.after_step, done.join(", ")));
                            results.lock().expect("results").push(r);
                        }
                        Err(e) => {
                            say(&bars, format!("{}/seed{seed} failed: {e:#}", strategy.name));
                            failures.lock().expect("failures").push(format!("{}/seed{seed}: {e:#}", strategy.name));
                        }
                    }
                    overall.inc(1);
                }
            });
        }
    });
    overall.finish_and_clear();
    let mut results = results.into_inner().expect("results");
    let order = |r: &RunResult| (config.strategies.iter().position(|s| s.name == r.strategy), r.seed);
    results.sort_by_key(order);
    report(config, out, &results, quick)?;
    let failures = failures.into_inner().expect("failures");
    if stop.as_ref().is_some_and(|s| s.load(Ordering::Relaxed)) {
        return Err(anyhow::Error::new(LearnerError::Stopped)
            .context(format!("stopped on request after {} of {total} runs: run the same command again to continue (the report holds what is done)", results.len())));
    }
    if !failures.is_empty() {
        bail!("{} of {total} runs failed (the report holds the others; run the same command again to retry them):\n  {}", failures.len(), failures.join("\n  "));
    }
    Ok(results)
}

/// Redraws the report from the runs of `out` that have finished, training nothing: a finished
/// run not yet validated on every course is validated first (seconds each). Safe while the
/// experiment runs. Returns the runs reported.
pub fn report_only(config: &ExperimentConfig, base_dir: &Path, out: &Path, quick: bool) -> Result<Vec<RunResult>> {
    let seeds = if quick { &config.quick.seeds } else { &config.seeds };
    let max_time_s = if quick { config.quick.max_time_s } else { config.validation.max_time_s };
    let mut results = Vec::new();
    for strategy in &config.strategies {
        for &seed in seeds {
            let train_config = config.train_config(base_dir, strategy, seed, quick)?;
            let dir = out.join("runs").join(&strategy.name).join(format!("seed{seed}"));
            if finished(&dir, train_config.total_steps()) {
                results.push(validated(config, strategy, seed, &train_config, &dir, max_time_s, &ProgressBar::hidden())?);
            }
        }
    }
    ensure!(!results.is_empty(), "{} holds no finished run of this experiment yet", out.display());
    report(config, out, &results, quick)?;
    Ok(results)
}

/// Trains one run unless it already finished, then validates its best policy on every course
/// not yet validated.
#[allow(clippy::too_many_arguments)]
fn one_run(config: &ExperimentConfig, strategy: &Strategy, seed: u64, train_config: &TrainConfig, dir: &Path, max_time_s: f64, bar: &ProgressBar, stop: Option<Arc<AtomicBool>>) -> Result<RunResult> {
    let total = train_config.total_steps();
    if !finished(dir, total) {
        let mut env = open_env(train_config, twin_config(train_config)?)?;
        if let Some(stop) = &stop {
            env.stop_on(stop.clone());
        }
        let options = TrainOptions { bar: Some(bar.clone()), stop, steps: Some(total), draw_curve: Some(draw_curve), ..Default::default() };
        match RunDir::new(dir).config().is_file() {
            // A run cut off in the middle goes on from its last resumable checkpoint, exactly.
            true => quaid_learner::resume(train_config, &mut env, dir, &options)?,
            false => train(train_config, &mut env, dir, &options)?,
        };
    }
    validated(config, strategy, seed, train_config, dir, max_time_s, bar)
}

/// A finished run's result, its best policy validated on every course not yet validated.
fn validated(config: &ExperimentConfig, strategy: &Strategy, seed: u64, train_config: &TrainConfig, dir: &Path, max_time_s: f64, bar: &ProgressBar) -> Result<RunResult> {
    let curve = quaid_learner::logs::read_tests(&RunDir::new(dir).tests())?;
    let best = curve.iter().max_by(|a, b| a.mean_return.total_cmp(&b.mean_return)).cloned().with_context(|| format!("{} has no test round", dir.display()))?;
    let mut validations = Vec::new();
    for (course, period_s, name) in config.validations()? {
        let follow_config = FollowConfig { period_s, ..Default::default() };
        let vdir = dir.join("validate").join(&name);
        let v = match load_validation(&vdir) {
            Some(v) => v,
            None => {
                bar.set_message(format!("validating on {name}"));
                let v = validate_policy(train_config, &RunDir::new(dir).best(), &course, &follow_config, max_time_s, config.validation.seed, Default::default())?;
                v.save(&vdir)?;
                v
            }
        };
        validations.push(v);
    }
    Ok(RunResult { strategy: strategy.name.clone(), seed, dir: dir.to_path_buf(), best, curve, validations })
}

/// A line above the bars, or on stderr when there are none (output into a log).
fn say(bars: &MultiProgress, line: String) {
    if bars.is_hidden() {
        eprintln!("{line}");
    } else {
        let _ = bars.println(line);
    }
}

fn finished(dir: &Path, total: u64) -> bool {
    let run = RunDir::new(dir);
    let Ok(summary) = quaid_learner::RunSummary::read(&run) else { return false };
    summary.error.is_none() && summary.steps == total && run.best().join("actor.bpk").is_file()
}

/// A saved validation with its trajectory read back, or None (not there, or unreadable: redo it).
fn load_validation(dir: &Path) -> Option<Validation> {
    let mut v: Validation = serde_json::from_str(&std::fs::read_to_string(dir.join("validation.json")).ok()?).ok()?;
    v.trajectory = crate::validate::read_trajectory(&dir.join("trajectory.csv")).ok()?;
    Some(v)
}


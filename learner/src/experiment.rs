//! The paper's study in one command (`quaid experiment`): for each heading strategy and seed,
//! train on the twin, take the run's best policy (by its test rounds), validate it on every
//! course, and write one folder — a results table, learning curves (the paper's Fig. 4),
//! trajectories (its Fig. 6) and `summary.md`.
//!
//! Runs go in parallel (`jobs`, one per core), each into `OUT/runs/<strategy>/seed<k>/`. A run
//! whose `summary.json` says it finished is kept, and a validation whose `validation.json`
//! exists is kept, so a stopped experiment continues where it stopped (a run cut off in the
//! middle goes on from its last resumable checkpoint, as if never stopped).

use std::collections::VecDeque;
use std::fmt::Write as _;
use std::path::{Path, PathBuf};
use std::sync::atomic::{AtomicBool, Ordering};
use std::sync::{Arc, Mutex};

use anyhow::{Context, Result, bail, ensure};
use indicatif::{MultiProgress, ProgressBar, ProgressStyle};
use serde::{Deserialize, Serialize};

use crate::run_dir::RunDir;
use crate::config::TrainConfig;
use crate::course::{Course, FollowConfig};
use crate::episode::TestRound;
use crate::plot::Panel;
use crate::report::metric;
use crate::twin::{open_env, twin_config};
use crate::validate::{SteeringWalker, Validation, follow};
use crate::{RobotEnv, TrainOptions, train};

/// An experiment file (`learner/configs/experiment.toml` is the paper's).
#[derive(Clone, Debug, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct ExperimentConfig {
    pub name: String,
    pub seeds: Vec<u64>,
    pub courses: Vec<String>,
    /// Runs trained at once (one per core).
    pub jobs: usize,
    pub validation: ValidationConfig,
    #[serde(rename = "strategy")]
    pub strategies: Vec<Strategy>,
    /// What `--quick` changes: fewer seeds, a shorter validation, and `train` merged over every
    /// strategy's configuration.
    pub quick: Quick,
}

#[derive(Clone, Debug, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct ValidationConfig {
    /// Each course is followed once per heading period, seconds (the paper: 5; a faster robot
    /// covers more ground between headings, so shorter ones compare like with like).
    pub periods_s: Vec<f64>,
    /// Give up on a course after this long, seconds.
    pub max_time_s: f64,
    /// The twin's seed for validations (not a training seed).
    pub seed: u64,
}

/// One strategy: a training configuration file (relative to the experiment file), and/or a
/// table merged over it.
#[derive(Clone, Debug, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct Strategy {
    pub name: String,
    pub config: Option<PathBuf>,
    #[serde(default)]
    pub train: toml::Table,
}

#[derive(Clone, Debug, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct Quick {
    pub seeds: Vec<u64>,
    pub max_time_s: f64,
    pub train: toml::Table,
}

impl ExperimentConfig {
    pub fn load(path: &Path) -> Result<(Self, PathBuf)> {
        let text = std::fs::read_to_string(path).with_context(|| format!("cannot read the experiment file {}", path.display()))?;
        let config: Self = toml::from_str(&text).with_context(|| format!("experiment file {}", path.display()))?;
        config.validate().with_context(|| format!("experiment file {}", path.display()))?;
        Ok((config, path.parent().map(Path::to_path_buf).unwrap_or_default()))
    }

    fn validate(&self) -> Result<()> {
        ensure!(!self.seeds.is_empty() && !self.quick.seeds.is_empty(), "seeds and quick.seeds need at least one seed each");
        ensure!(!self.strategies.is_empty(), "no [[strategy]]: nothing to train");
        ensure!((1..=64).contains(&self.jobs), "jobs must be 1…64, got {}", self.jobs);
        for (i, s) in self.strategies.iter().enumerate() {
            ensure!(!s.name.is_empty() && s.name.chars().all(|c| c.is_ascii_alphanumeric() || "-_".contains(c)), "strategy {i}: name {:?} must be letters, digits, - or _ (it names a folder)", s.name);
            ensure!(self.strategies[..i].iter().all(|o| o.name != s.name), "strategy `{}` is listed twice", s.name);
        }
        for c in &self.courses {
            Course::load(c)?;
        }
        ensure!(!self.validation.periods_s.is_empty(), "validation.periods_s needs at least one period");
        for &p in &self.validation.periods_s {
            FollowConfig { period_s: p, ..Default::default() }.validate()?;
        }
        for t in [self.validation.max_time_s, self.quick.max_time_s] {
            ensure!(t.is_finite() && t > 0.0, "validation times must be positive seconds, got {t}");
        }
        Ok(())
    }

    /// Every validation of a run: the course, its heading period and its folder under
    /// `validate/` (`<course>-<period>s`), courses in order, then periods.
    pub fn validations(&self) -> Result<Vec<(Course, f64, String)>> {
        let mut out = Vec::new();
        for c in &self.courses {
            let course = Course::load(c)?;
            for &p in &self.validation.periods_s {
                let dir = format!("{}-{p}s", course.name);
                out.push((course.clone(), p, dir));
            }
        }
        Ok(out)
    }

    /// The training configuration of `strategy` for `seed` (quick: with `quick.train` merged).
    pub fn train_config(&self, base_dir: &Path, strategy: &Strategy, seed: u64, quick: bool) -> Result<TrainConfig> {
        let mut table = toml::Table::new();
        let mut origin = format!("strategy `{}`", strategy.name);
        if let Some(file) = &strategy.config {
            let path = base_dir.join(file);
            let text = std::fs::read_to_string(&path).with_context(|| format!("strategy `{}`: cannot read {}", strategy.name, path.display()))?;
            table = text.parse().with_context(|| format!("strategy `{}`: {} is not valid TOML", strategy.name, path.display()))?;
            origin = format!("{origin} ({})", path.display());
        }
        crate::config::merge_config(&mut table, strategy.train.clone());
        if quick {
            crate::config::merge_config(&mut table, self.quick.train.clone());
        }
        table.insert("seed".into(), toml::Value::Integer(seed as i64));
        let mut config = TrainConfig::from_toml_str(&toml::to_string(&table)?, &origin)?;
        // Runs trained side by side share the cores: each fused update on one thread (the
        // same numbers as on two: the batch's halves are summed in the same fixed order).
        if self.jobs > 1 {
            config.td3.threads = 1;
        }
        // The run saves the twin's resolved settings, not just the file's overrides.
        let twin = twin_config(&config)?;
        config.twin = toml::Table::try_from(&twin).context("re-encoding the twin configuration")?;
        Ok(config)
    }
}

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

/// Runs (or continues) the experiment into `out`; returns every run's result. Setting `stop`
/// stops the runs in flight cleanly and starts no more (run the same command to continue).
pub fn run(config: &ExperimentConfig, base_dir: &Path, out: &Path, quick: bool, stop: Option<Arc<AtomicBool>>) -> Result<Vec<RunResult>> {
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
        return Err(anyhow::Error::new(crate::LearnerError::Stopped)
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
        let options = TrainOptions { bar: Some(bar.clone()), stop, steps: Some(total), ..Default::default() };
        match RunDir::new(dir).config().is_file() {
            // A run cut off in the middle goes on from its last resumable checkpoint, exactly.
            true => crate::train::resume(train_config, &mut env, dir, &options)?,
            false => train(train_config, &mut env, dir, &options)?,
        };
    }
    validated(config, strategy, seed, train_config, dir, max_time_s, bar)
}

/// A finished run's result, its best policy validated on every course not yet validated.
fn validated(config: &ExperimentConfig, strategy: &Strategy, seed: u64, train_config: &TrainConfig, dir: &Path, max_time_s: f64, bar: &ProgressBar) -> Result<RunResult> {
    let curve = crate::logs::read_tests(&RunDir::new(dir).tests())?;
    let best = curve.iter().max_by(|a, b| a.mean_return.total_cmp(&b.mean_return)).cloned().with_context(|| format!("{} has no test round", dir.display()))?;
    let mut validations = Vec::new();
    for (course, period_s, name) in config.validations()? {
        let follow_config = FollowConfig { period_s, ..Default::default() };
        let vdir = dir.join("validate").join(&name);
        let v = match load_validation(&vdir) {
            Some(v) => v,
            None => {
                bar.set_message(format!("validating on {name}"));
                let v = validate_policy(train_config, &RunDir::new(dir).best(), &course, &follow_config, max_time_s, config.validation.seed, 0.0)?;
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
    let Ok(text) = std::fs::read_to_string(run.summary()) else { return false };
    let Ok(summary) = serde_json::from_str::<serde_json::Value>(&text) else { return false };
    summary["error"].is_null() && summary["steps"].as_u64() == Some(total) && run.best().join("actor.bpk").is_file()
}

/// A saved validation with its trajectory read back, or None (not there, or unreadable: redo it).
fn load_validation(dir: &Path) -> Option<Validation> {
    let mut v: Validation = serde_json::from_str(&std::fs::read_to_string(dir.join("validation.json")).ok()?).ok()?;
    let csv = std::fs::read_to_string(dir.join("trajectory.csv")).ok()?;
    for line in csv.lines().skip(1) {
        let f: Vec<&str> = line.split(',').collect();
        let num = |i: usize| f.get(i).and_then(|v| v.parse::<f64>().ok());
        v.trajectory.push(crate::validate::TrajectoryRow {
            t_s: num(0)?,
            x_m: num(1)?,
            y_m: num(2)?,
            yaw_rad: num(3)?,
            heading_rad: num(4)?,
            waypoint: num(5)? as usize,
            event: "",
        });
    }
    Some(v)
}

/// The twin of `config` with its robot at the course's start, facing the first waypoint (on
/// hardware a person puts it there: the twin settings are not used).
fn course_env(config: &TrainConfig, course: &Course, seed: u64) -> Result<RobotEnv> {
    let mut twin = twin_config(config)?;
    twin.seed = seed;
    let (start, yaw) = course.start();
    twin.platform.start_m = [start[0] as f32, start[1] as f32];
    twin.platform.start_yaw_rad = yaw as f32;
    open_env(config, twin)
}

/// The policy of `checkpoint` follows `course` (what `quaid validate --checkpoint` does).
pub fn validate_policy(config: &TrainConfig, checkpoint: &Path, course: &Course, follow_config: &FollowConfig, max_time_s: f64, seed: u64, frame_every_s: f64) -> Result<Validation> {
    let mut env = course_env(config, course, seed)?;
    let (encoder, actor, device) = crate::eval::load_policy(config, &env, checkpoint)?;
    follow(&mut env, &encoder, &mut crate::eval::Policy(&actor, &device), course.clone(), follow_config.clone(), max_time_s, frame_every_s)
}

/// The scripted steering walker follows `course` (what `quaid validate --walker` does).
pub fn validate_walker(config: &TrainConfig, course: &Course, follow_config: &FollowConfig, max_time_s: f64, seed: u64, frame_every_s: f64) -> Result<Validation> {
    let mut walker = SteeringWalker::new(config)?;
    let mut env = course_env(config, course, seed)?;
    let device = quaid_models::burn::prelude::Device::flex();
    let encoder = config.encoder.init(crate::Environment::obs_dim(&env), 0, &device);
    follow(&mut env, &encoder, &mut walker, course.clone(), follow_config.clone(), max_time_s, frame_every_s)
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
    let panels: Vec<Panel> = crate::logs::curve_panels(&mean_curves).into_iter().filter(|p| ["mean test return", "distance_m", "yaw_error_abs_rad", "interventions"].contains(&p.title.as_str())).collect();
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

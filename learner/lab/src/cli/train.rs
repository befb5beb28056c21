//! `quaid train`: a new run, or one resumed.

use std::path::PathBuf;

use anyhow::Result;
use quaid_lab::plot::draw_curve;
use quaid_lab::twin::{open_env, open_fleet, resolve};
use quaid_learner::{RunDir, TrainConfig, TrainOptions};
use quaid_robot::mqtt::LinkKind;

use super::args::TrainArgs;
use super::show::{count, describe};
use super::signals::stop_on_signals;

pub fn train(args: TrainArgs) -> Result<()> {
    anyhow::ensure!(args.steps != Some(0), "--steps must be at least 1 (nothing was created)");
    let (mut config, out) = match &args.resume {
        Some(dir) => {
            anyhow::ensure!(dir.exists(), "--resume {}: it does not exist", dir.display());
            let saved = RunDir::new(dir).config();
            anyhow::ensure!(saved.is_file(), "{} holds no run to resume (no config.toml)", dir.display());
            (TrainConfig::load(&saved)?, dir.clone())
        }
        None => {
            // --robots replaces [link] robot and robots, before the file is checked.
            let mut overrides = toml::Table::new();
            if let Some(robots) = &args.robots {
                let link = toml::toml! { robot = "" };
                overrides.insert("link".into(), toml::Value::Table(toml::Table::from_iter(link.into_iter().chain([("robots".to_string(), toml::Value::try_from(robots)?)]))));
            }
            let mut config = match &args.config {
                Some(path) => TrainConfig::load_with(path, overrides)?,
                None => TrainConfig::from_toml_str(&toml::to_string(&overrides)?, "--robots")?,
            };
            if let Some(seed) = args.seed {
                config.seed = seed;
            }
            if let [one] = config.link.robots.as_slice() {
                config.link = config.link.for_robot(&one.clone());
            }
            let name = args.config.as_ref().and_then(|p| p.file_stem()).map_or("default".into(), |s| s.to_string_lossy().into_owned());
            let out = args.out.clone().unwrap_or_else(|| PathBuf::from(format!("runs/{name}-seed{}", config.seed)));
            anyhow::ensure!(!RunDir::new(&out).config().exists(), "{} already holds a run; choose another --out, or go on with it: --resume {} (nothing was overwritten)", out.display(), out.display());
            (config, out)
        }
    };
    let twin = resolve(&mut config)?;
    let stop = stop_on_signals()?;
    let options = TrainOptions { steps: args.steps, progress: !args.quiet, stop: Some(stop.clone()), draw_curve: Some(draw_curve), ..Default::default() };
    if !config.link.fleet().is_empty() {
        return fleet(&config, &out, &options, args.resume.is_some(), &stop);
    }
    let mut env = open_env(&config, twin)?;
    let on = match config.link.kind {
        LinkKind::InProcess => "the in-process twin".to_string(),
        LinkKind::Mqtt => format!("robot `{}` via {}", config.link.robot, config.link.broker),
    };
    env.stop_on(stop);
    let summary = if args.resume.is_some() {
        eprintln!("resuming {} on {on} ({:?} schedule, {} heading resets)", out.display(), config.run.schedule, config.heading.name());
        quaid_learner::resume(&config, &mut env, &out, &options)?
    } else {
        let steps = args.steps.unwrap_or(config.total_steps());
        eprintln!("training {steps} steps on {on} ({:?} schedule, {} heading resets) into {}", config.run.schedule, config.heading.name(), out.display());
        quaid_learner::train(&config, &mut env, &out, &options)?
    };
    report(&config, &summary);
    let counters = env.counters();
    println!(
        "link: {} mocap gaps, {} mocap frames refused, {} unacknowledged commands, {} interventions, {} outages ridden out ({:.1} s)",
        counters.mocap_missing, counters.mocap_rejected, counters.unacknowledged, counters.interventions, counters.outages, counters.outage_s
    );
    println!("run saved in {}", out.display());
    Ok(())
}

/// What a run reached, on the terminal.
fn report(config: &quaid_learner::TrainConfig, summary: &quaid_learner::RunSummary) {
    println!(
        "{}, {}, {} in {:.0} s ({:.0} steps/s)",
        count(summary.steps, "step"),
        count(summary.episodes as u64, "episode"),
        count(summary.updates, "update"),
        summary.wall_s,
        summary.steps_per_s
    );
    if let Some(best) = &summary.best {
        println!("best test (after step {}): {}", best.after_step, describe(best));
    }
    if let Some(selected) = &summary.selected {
        println!("selected (checkpoints/selected, after step {}), over {} new rounds: {}", selected.after_step, config.run.selection_rounds, describe(selected));
    }
}

/// A fleet run: every robot of `[link] robots` on its own thread, one learner.
fn fleet(config: &quaid_learner::TrainConfig, out: &std::path::Path, options: &TrainOptions, resume: bool, stop: &std::sync::Arc<std::sync::atomic::AtomicBool>) -> Result<()> {
    let mut members = open_fleet(config, stop)?;
    let names: Vec<String> = members.iter().map(|m| format!("{} ({})", m.name, if m.simulated { "twin" } else { "hardware" })).collect();
    let on = match config.link.kind {
        LinkKind::InProcess => "in-process twins".to_string(),
        LinkKind::Mqtt => format!("via {}", config.link.broker),
    };
    eprintln!("{} a fleet of {}: {} {on} ({} heading resets, {} updates per step)", if resume { "resuming" } else { "training" }, members.len(), names.join(", "), config.heading.name(), config.run.updates_per_step);
    let summary = match resume {
        true => quaid_learner::resume_fleet(config, &mut members, out, options)?,
        false => quaid_learner::train_fleet(config, &mut members, out, options)?,
    };
    report(config, &summary);
    for (name, n) in summary.transitions_by_robot.iter().flatten() {
        println!("robot `{name}`: {}", count(*n, "transition"));
    }
    if let Err(e) = quaid_lab::plot::draw_fleet_curve(out) {
        eprintln!("the per-robot learning curve was not drawn: {e:#}");
    }
    println!("run saved in {}", out.display());
    Ok(())
}

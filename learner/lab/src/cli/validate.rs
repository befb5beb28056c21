//! `quaid validate`: a saved policy or the scripted walker follows a course.

use std::path::PathBuf;

use anyhow::{Context, Result};
use quaid_learner::TrainConfig;

use super::args::ValidateArgs;
use super::policy::checkpoint_config;

pub fn validate(args: ValidateArgs) -> Result<()> {
    let course = quaid_lab::course::Course::load(&args.course)?;
    let follow = quaid_lab::course::FollowConfig { period_s: args.period_s, ..Default::default() };
    follow.validate()?;
    let config = match &args.checkpoint {
        Some(checkpoint) => checkpoint_config(checkpoint, &args.config)?,
        None => args.config.as_deref().map_or_else(|| Ok(TrainConfig::default()), TrainConfig::load)?,
    };
    let out = args.out.clone().unwrap_or_else(|| PathBuf::from(format!("runs/validate-{}", course.name)));
    anyhow::ensure!(
        args.overwrite || !out.join("validation.json").exists(),
        "{} already holds a validation: choose another --out, or replace it with --overwrite (nothing was written)",
        out.display()
    );
    #[cfg(feature = "render")]
    let frame_every_s = if args.render { quaid_lab::render::FRAME_EVERY_S } else { 0.0 };
    #[cfg(not(feature = "render"))]
    let frame_every_s = {
        anyhow::ensure!(!args.render, "--render needs quaid built with the `render` feature (cargo build -p quaid-lab --features render)");
        0.0
    };
    let mut watch = quaid_lab::validate::Watch { frame_every_s, on_step: None };
    #[cfg(feature = "rerun")]
    let mut recorder = match &args.rerun {
        Some(file) => {
            let r = quaid_lab::recording::Recorder::create(file, &format!("quaid validate --course {}", course.name))?;
            r.course(&course)?;
            Some(r)
        }
        None => None,
    };
    // A recording that fails (a full disk) stops recording; the validation goes on and is written.
    #[cfg(feature = "rerun")]
    let mut record = |env: &quaid_learner::RobotEnv, step: Option<&quaid_learner::env::Step>, event: &str| -> Result<()> {
        if let Some(r) = recorder.as_mut() {
            r.keep(|r| r.env(env, step).and_then(|()| if event.is_empty() { Ok(()) } else { r.event(event) }));
        }
        Ok(())
    };
    #[cfg(feature = "rerun")]
    if args.rerun.is_some() {
        watch.on_step = Some(&mut record);
    }
    #[cfg(not(feature = "rerun"))]
    anyhow::ensure!(args.rerun.is_none(), "{}", super::NO_RERUN);
    let v = match &args.checkpoint {
        Some(checkpoint) => quaid_lab::validate::validate_policy(&config, checkpoint, &course, &follow, args.max_time_s, args.seed, watch)?,
        None => quaid_lab::validate::validate_walker(&config, &course, &follow, args.max_time_s, args.seed, watch)?,
    };
    v.save(&out)?;
    println!(
        "{}: {} — {}/{} waypoints in {:.1} s, {} intervention(s), path {:.2} m, cross-track mean {:.3} m, max {:.3} m{}",
        course.name,
        if v.completed { "completed" } else { "not completed" },
        v.waypoints_reached,
        v.waypoints,
        v.time_s,
        v.interventions,
        v.path_m,
        v.cross_track_mean_m,
        v.cross_track_max_m,
        v.stopped.as_ref().map(|s| format!(" ({s})")).unwrap_or_default()
    );
    println!("written: validation.json, trajectory.csv, trajectory.svg, trajectory.png in {}", out.display());
    #[cfg(feature = "rerun")]
    if let (Some(r), Some(file)) = (recorder, &args.rerun) {
        r.finish().context("the Rerun recording (everything else is written)")?;
        println!("recorded: {} (open it with `rerun {}`)", file.display(), file.display());
    }
    #[cfg(feature = "render")]
    if args.render {
        // Everything above is written whether or not there is an adapter.
        let written = quaid_lab::render::render_validation(&v, &out).context("rendering the run (everything else is written)")?;
        println!("rendered: {}", written.iter().map(|p| p.display().to_string()).collect::<Vec<_>>().join(", "));
    }
    Ok(())
}

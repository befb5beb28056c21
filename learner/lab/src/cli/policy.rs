//! Commands on a saved policy: `quaid eval`, `quaid select`, and finding a checkpoint's
//! configuration.

use std::path::PathBuf;

use anyhow::{Context, Result};
use quaid_lab::twin::{open_env, twin_config};
use quaid_learner::{RunDir, TrainConfig};

use super::args::EvalArgs;
use super::show::describe;

/// The training configuration of a checkpoint: `--config`, else the one inside it (a shipped
/// policy), else the run's: two levels up (`RUN/checkpoints/best`), three for a candidate
/// (`RUN/checkpoints/candidates/step-N`).
pub fn checkpoint_config(checkpoint: &std::path::Path, config: &Option<PathBuf>) -> Result<TrainConfig> {
    check_checkpoint(checkpoint)?;
    let config_path = match config {
        Some(p) => p.clone(),
        None => ["config.toml", "../../config.toml", "../../../config.toml"].iter().map(|p| checkpoint.join(p)).find(|p| p.is_file()).unwrap_or_else(|| checkpoint.join("../../config.toml")),
    };
    TrainConfig::load(&config_path).with_context(|| format!("the run's configuration (pass --config if {} is not it)", config_path.display()))
}

/// A checkpoint folder is named, not a run's, and it holds a policy: say which mistake it is
/// before anything is loaded.
fn check_checkpoint(checkpoint: &std::path::Path) -> Result<()> {
    let shown = checkpoint.display();
    let run = RunDir::new(checkpoint);
    if run.config().is_file() && run.best().parent().is_some_and(|c| c.is_dir()) {
        anyhow::bail!("{shown} is a run, not a checkpoint: pass one of its checkpoints, e.g. --checkpoint {}", run.best().display());
    }
    if !checkpoint.exists() && !quaid_learner::checkpoint::previous(checkpoint).exists() {
        let hint = match checkpoint.file_name().and_then(|n| n.to_str()) {
            Some("selected") => format!(" (a run writes `selected` when it finishes; a stopped run has {} and `latest`)", checkpoint.with_file_name("best").display()),
            _ => String::new(),
        };
        anyhow::bail!("there is no checkpoint at {shown}{hint}");
    }
    anyhow::ensure!(
        checkpoint.join("actor.bpk").is_file() || quaid_learner::checkpoint::previous(checkpoint).join("actor.bpk").is_file(),
        "{shown} holds no checkpoint (no actor.bpk): a checkpoint is a run's checkpoints/best, latest, selected or candidates/step-N, or a shipped policy"
    );
    Ok(())
}

/// Fails now, not after a long evaluation, where `path` cannot be written: its folder must exist.
fn check_writable(path: &std::path::Path) -> Result<()> {
    let dir = path.parent().filter(|d| !d.as_os_str().is_empty()).unwrap_or(std::path::Path::new("."));
    anyhow::ensure!(dir.is_dir(), "cannot write {}: the folder {} does not exist", path.display(), dir.display());
    anyhow::ensure!(!path.is_dir(), "cannot write {}: it is a folder", path.display());
    Ok(())
}

pub fn eval(args: EvalArgs) -> Result<()> {
    if let Some(path) = &args.json {
        check_writable(path)?;
    }
    let mut config = checkpoint_config(&args.checkpoint, &args.config)?;
    // The policy's encoder and networks are rebuilt with the training seed's shapes, then loaded;
    // only the twin gets the evaluation seed.
    let mut twin = twin_config(&config)?;
    twin.seed = args.seed;
    let offsets = args.heading_offsets.clone().unwrap_or_else(|| config.run.test_heading_offsets_deg.clone());
    config.run.test_heading_offsets_deg = offsets.clone();
    let mut env = open_env(&config, twin)?;
    #[cfg(not(feature = "rerun"))]
    anyhow::ensure!(args.rerun.is_none(), "{}", super::NO_RERUN);
    #[cfg(feature = "rerun")]
    let (result, recorded) = match &args.rerun {
        Some(file) => {
            let mut recorder = quaid_lab::recording::Recorder::create(file, &format!("quaid eval {}", args.checkpoint.display()))?;
            let mut env = quaid_lab::recording::Recorded { env: &mut env, recorder: &mut recorder };
            let result = quaid_learner::evaluate(&config, &mut env, &args.checkpoint, &offsets, args.episodes)?;
            // The figures are printed and written even if the recording failed.
            (result, Some(recorder.finish().map(|()| file)))
        }
        None => (quaid_learner::evaluate(&config, &mut env, &args.checkpoint, &offsets, args.episodes)?, None),
    };
    #[cfg(not(feature = "rerun"))]
    let result = quaid_learner::evaluate(&config, &mut env, &args.checkpoint, &offsets, args.episodes)?;
    for (i, r) in result.rounds.iter().enumerate() {
        println!("round {i}: {}", describe(r));
    }
    println!("mean over {} round(s) at offsets {offsets:?}°: {}", result.rounds.len(), describe(&result.mean));
    if let Some(path) = &args.json {
        std::fs::write(path, serde_json::to_string_pretty(&result)?).with_context(|| format!("writing {}", path.display()))?;
    }
    #[cfg(feature = "rerun")]
    if let Some(recorded) = recorded {
        let file = recorded.context("the Rerun recording (the figures are written)")?;
        println!("recorded: {} (open it with `rerun {}`)", file.display(), file.display());
    }
    Ok(())
}

pub fn select(run: &std::path::Path, rounds: Option<usize>, seed: u64) -> Result<()> {
    let run = RunDir::new(run);
    let config = TrainConfig::load(&run.config()).with_context(|| format!("{} holds no run", run.path().display()))?;
    let rounds = rounds.unwrap_or(config.run.selection_rounds);
    anyhow::ensure!(rounds > 0, "--rounds must be at least 1 (the run's run.selection_rounds is 0)");
    let mut twin = twin_config(&config)?;
    twin.seed = seed;
    let mut env = open_env(&config, twin)?;
    let (candidates, chosen) = quaid_learner::select(&config, &mut env, &run, rounds, true)?;
    let c = &candidates[chosen];
    println!("selected the candidate after step {} (test return {:.2}): over {rounds} new rounds {}", c.retest.after_step, c.test.mean_return, describe(&c.retest));
    println!("written: {}, {}", run.selected().display(), run.selection().display());
    Ok(())
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn a_checkpoint_finds_its_runs_configuration() {
        let run = std::env::temp_dir().join(format!("quaid-checkpoint-config-{}", std::process::id()));
        let candidate = run.join("checkpoints/candidates/step-5");
        std::fs::create_dir_all(&candidate).unwrap();
        std::fs::create_dir_all(run.join("checkpoints/best")).unwrap();
        for dir in [run.join("checkpoints/best"), candidate.clone()] {
            std::fs::write(dir.join("actor.bpk"), b"").unwrap();
        }
        std::fs::write(run.join("config.toml"), "seed = 7\n").unwrap();
        for dir in [run.join("checkpoints/best"), candidate.clone()] {
            assert_eq!(checkpoint_config(&dir, &None).unwrap().seed, 7, "{}", dir.display());
        }
        // A shipped policy carries its own.
        std::fs::write(candidate.join("config.toml"), "seed = 9\n").unwrap();
        assert_eq!(checkpoint_config(&candidate, &None).unwrap().seed, 9);
        // A checkpoint whose run's configuration is gone: where to pass one.
        std::fs::remove_file(run.join("config.toml")).unwrap();
        let err = format!("{:#}", checkpoint_config(&run.join("checkpoints/best"), &None).unwrap_err());
        assert!(err.contains("pass --config"), "{err}");
        std::fs::remove_dir_all(&run).unwrap();
        let err = format!("{:#}", checkpoint_config(&run.join("checkpoints/best"), &None).unwrap_err());
        assert!(err.contains("there is no checkpoint at"), "{err}");
    }
}

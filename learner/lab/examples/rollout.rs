//! The reference the Python environment is checked against (python/tests): the Rust
//! environment over the in-process twin of `--seed`, driven by a fixed action sequence, one JSON
//! line per step (observation, reward, terminated, truncated). An episode ends where a training
//! episode does (terminal, an intervention, `[run] episode_steps`) and the next starts from there.
//!
//!     cargo run -p quaid-lab --example rollout -- [--config FILE] [--mode gait|direct] --seed S --steps N
use anyhow::{Context, Result};
use quaid_lab::twin::{open_env, resolve};
use quaid_learner::config::ActionMode;
use quaid_learner::env::EpisodeKind;
use quaid_learner::{Environment, TrainConfig};

/// Action `i` at step `t`: exact in f32, the same from Python's arithmetic.
fn action(t: usize, i: usize) -> f32 {
    (((7 * t + 3 * i) % 11) as f64 / 5.5 - 1.0) as f32
}

fn main() -> Result<()> {
    let args: Vec<String> = std::env::args().collect();
    let arg = |name: &str| args.iter().position(|a| a == name).and_then(|i| args.get(i + 1));
    let mut config = match arg("--config") {
        Some(path) => TrainConfig::load(path.as_ref())?,
        None => TrainConfig::default(),
    };
    match arg("--mode").map(String::as_str) {
        Some("gait") => config.action.mode = ActionMode::Gait,
        Some("direct") => config.action.mode = ActionMode::Direct,
        _ => {}
    }
    config.seed = arg("--seed").context("--seed S")?.parse()?;
    let steps: usize = arg("--steps").context("--steps N")?.parse()?;
    let twin = resolve(&mut config)?;
    let mut env = open_env(&config, twin)?;
    let mut in_episode = 0;
    println!("{}", serde_json::json!({ "reset": env.reset(EpisodeKind::Train { steps: 0 })? }));
    for t in 0..steps {
        let a: Vec<f32> = (0..env.act_dim()).map(|i| action(t, i)).collect();
        let step = env.step(&a)?;
        in_episode += 1;
        let truncated = step.truncated || in_episode >= config.run.episode_steps;
        println!("{}", serde_json::json!({ "obs": step.obs, "reward": step.reward, "terminated": step.terminal, "truncated": truncated }));
        if step.terminal || truncated {
            in_episode = 0;
            println!("{}", serde_json::json!({ "reset": env.reset(EpisodeKind::Train { steps: t as u64 + 1 })? }));
        }
    }
    Ok(())
}

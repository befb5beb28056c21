//! Helpers of the trainer's tests (`tests/tests/train_*.rs`): the small known task the learner
//! must learn (`Reach`), run directories, configurations, and short runs on the twin.

use std::path::PathBuf;

use anyhow::Result;
use quaid_learner::env::{Agg, EpisodeKind, Environment, Step};
use quaid_learner::{TrainConfig, TrainOptions, train};

use quaid_lab::twin::open_env;

/// A point mass on the plane that must reach the origin: x' = clip(x + 0.1·a), r = −|x'|.
/// The optimal return from the test starts (radius 0.8) is about −2.9; standing still gives −24.
pub struct Reach {
    pub x: [f32; 2],
    pub rng: u64,
}

impl Reach {
    pub fn rand(&mut self) -> f32 {
        self.rng ^= self.rng << 13;
        self.rng ^= self.rng >> 7;
        self.rng ^= self.rng << 17;
        (self.rng >> 40) as f32 / (1u64 << 24) as f32 * 2.0 - 1.0
    }
}

impl Environment for Reach {
    fn obs_dim(&self) -> usize {
        2
    }
    fn act_dim(&self) -> usize {
        2
    }
    fn metrics(&self) -> &'static [(&'static str, Agg)] {
        &[("distance", Agg::Mean)]
    }
    fn reset(&mut self, kind: EpisodeKind) -> Result<Vec<f32>> {
        self.x = match kind {
            EpisodeKind::Train { .. } => [self.rand(), self.rand()],
            EpisodeKind::Test { offset_rad } => [0.8 * offset_rad.cos() as f32, 0.8 * offset_rad.sin() as f32],
        };
        Ok(self.x.to_vec())
    }
    fn step(&mut self, a: &[f32]) -> Result<Step> {
        for (x, a) in self.x.iter_mut().zip(a) {
            *x = (*x + 0.1 * a).clamp(-1.0, 1.0);
        }
        let d = self.x[0].hypot(self.x[1]);
        Ok(Step { obs: self.x.to_vec(), reward: -d, terminal: false, truncated: false, metrics: vec![d as f64] })
    }
}

/// The run directory of test `name`, in the temp dir and named by this process (removed if there).
pub fn out_dir(name: &str) -> PathBuf {
    let dir = std::env::temp_dir().join(format!("quaid-test-{name}-{}", std::process::id()));
    std::fs::remove_dir_all(&dir).ok();
    dir
}

/// A training configuration: `text` (TOML) over the defaults.
pub fn config(text: &str) -> TrainConfig {
    TrainConfig::from_toml_str(text, "<test>").unwrap()
}

/// Small networks and a short run, for the reaching task.
pub const SMALL: &str = r#"
[run]
episodes = 100
episode_steps = 30
warmup_steps = 300
test_every = 20
test_heading_offsets_deg = [0.0, 90.0, 180.0, 270.0]
[encoder]
hidden = 8
[td3]
hidden = [64, 64]
batch_size = 64
actor_lr = 1e-3
critic_lr = 1e-3
"#;

/// A short run on the twin: 4 episodes of 50 steps, small networks.
pub const TWIN_SHORT: &str = r#"
[run]
episodes = 4
episode_steps = 50
warmup_steps = 100
test_every = 2
test_heading_offsets_deg = [0.0]
replay_capacity = 1000
[encoder]
hidden = 8
[td3]
hidden = [32, 32]
batch_size = 32
"#;

/// The twin of a training configuration: its `[twin]` section and its seed.
pub fn seeded_twin(config: &TrainConfig) -> quaid_sim::TwinConfig {
    quaid_lab::twin::twin_config(config).unwrap()
}

/// A run through the link that `config.link` picks (the in-process twin by default).
pub fn twin_run(config: &TrainConfig, name: &str) -> (PathBuf, quaid_learner::RunSummary) {
    let mut env = open_env(config, seeded_twin(config)).unwrap();
    let out = out_dir(name);
    // The learning curve drawn after each test round, as `quaid train` has it.
    let summary = train(config, &mut env, &out, &TrainOptions { draw_curve: Some(quaid_lab::plot::draw_curve), ..Default::default() }).unwrap();
    (out, summary)
}

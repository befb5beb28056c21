//! The training configuration: one TOML tree with embedded defaults (`configs/default.toml`),
//! merged key by key under the user's file, then checked. Unknown keys and impossible values are
//! refused with a message naming the field.

use std::path::Path;

use anyhow::{Context, Result, bail, ensure};
use quaid_models::{EncoderConfig, Td3Config};
use quaid_robot::merge_toml;
use quaid_robot::mqtt::LinkConfig;
use serde::{Deserialize, Serialize};

mod removed;
pub use removed::removed_key_hint;

pub const DEFAULT_TRAIN_CONFIG: &str = include_str!("../configs/default.toml");

#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct TrainConfig {
    pub seed: u64,
    pub run: RunConfig,
    pub heading: HeadingConfig,
    pub observation: ObservationConfig,
    pub reward: RewardWeights,
    pub action: ActionConfig,
    /// The reference gait of `action.mode = "gait"`.
    pub gait: quaid_robot::GaitParams,
    pub encoder: EncoderConfig,
    pub td3: Td3Config,
    /// Which robot: the in-process twin (default), or MQTT to `quaid twin` or the hardware.
    pub link: LinkConfig,
    /// Overrides of the twin configuration (in-process link).
    pub twin: toml::Table,
}

#[derive(Clone, Copy, Debug, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum Schedule {
    Sync,
    Concurrent,
}

#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct RunConfig {
    pub episodes: usize,
    pub episode_steps: usize,
    pub warmup_steps: usize,
    pub exploration_noise: f64,
    /// Gait mode: a steering offset N(0, σ = this), drawn every 40 steps (`rtd3::TURN_NOISE_HOLD_STEPS`),
    /// added to the left stride action and taken from the right one, so that exploration turns
    /// the robot for seconds at a time (white noise per step averages out). 0: off. Not in the
    /// paper.
    pub turn_noise: f64,
    pub schedule: Schedule,
    pub updates_per_step: f64,
    pub replay_capacity: usize,
    pub test_every: usize,
    /// Also save `checkpoints/latest` at the first episode end after every this many steps
    /// (0: only at test rounds), so that a crash loses at most that much.
    #[serde(default)]
    pub checkpoint_every_steps: u64,
    pub test_heading_offsets_deg: Vec<f64>,
    /// Keep the checkpoints of the best `candidates` test rounds (`checkpoints/candidates/`);
    /// 0: none, and no selection.
    pub candidates: usize,
    /// At the end of a run, test each candidate again for this many rounds (no exploration, on
    /// the environment that trained it) and copy the one with the best mean return to
    /// `checkpoints/selected`; 0: no selection. Not in the paper (it takes the best test round).
    pub selection_rounds: usize,
    /// Store every training transition twice: as it happened and as its left-right mirror image
    /// (`Environment::mirror`). Not in the paper. The replay buffer then holds
    /// `replay_capacity / 2` steps.
    pub mirror: bool,
}

/// How the target heading is set at each episode reset (`[heading] strategy`), each strategy
/// with only its own parameters (left out: the paper's π/4, and the switch or widening at half
/// of the paper's 300k-step budget).
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(tag = "strategy", rename_all = "snake_case", deny_unknown_fields)]
pub enum HeadingConfig {
    /// The current yaw: just walk forward.
    Yaw,
    /// yaw + U(−half_width_deg, +half_width_deg).
    Uniform {
        #[serde(default = "quarter_turn")]
        half_width_deg: f64,
    },
    /// yaw + N(0, sigma_deg).
    Normal {
        #[serde(default = "quarter_turn")]
        sigma_deg: f64,
    },
    /// Uniform until `switch_after_steps` training steps, then normal.
    UniformThenNormal {
        #[serde(default = "quarter_turn")]
        half_width_deg: f64,
        #[serde(default = "quarter_turn")]
        sigma_deg: f64,
        #[serde(default = "half_budget")]
        switch_after_steps: u64,
    },
    /// Uniform, its half width growing linearly from `start_deg` to `half_width_deg` over
    /// `over_steps` training steps.
    Curriculum {
        #[serde(default)]
        start_deg: f64,
        #[serde(default = "quarter_turn")]
        half_width_deg: f64,
        #[serde(default = "half_budget")]
        over_steps: u64,
    },
    /// Yaw and uniform resets, episode by episode.
    Alternating {
        #[serde(default = "quarter_turn")]
        half_width_deg: f64,
    },
}

fn quarter_turn() -> f64 {
    45.0
}

fn half_budget() -> u64 {
    150_000
}

impl HeadingConfig {
    /// The strategy's name, as `[heading] strategy` spells it.
    pub fn name(&self) -> &'static str {
        match self {
            HeadingConfig::Yaw => "yaw",
            HeadingConfig::Uniform { .. } => "uniform",
            HeadingConfig::Normal { .. } => "normal",
            HeadingConfig::UniformThenNormal { .. } => "uniform_then_normal",
            HeadingConfig::Curriculum { .. } => "curriculum",
            HeadingConfig::Alternating { .. } => "alternating",
        }
    }

    fn validate(&self) -> Result<()> {
        let angle = |name: &str, v: f64| {
            ensure!(v.is_finite() && (0.0..=180.0).contains(&v), "heading.{name} must be in [0, 180] degrees, got {v}");
            Ok(())
        };
        match *self {
            HeadingConfig::Yaw => Ok(()),
            HeadingConfig::Uniform { half_width_deg } | HeadingConfig::Alternating { half_width_deg } => angle("half_width_deg", half_width_deg),
            HeadingConfig::Normal { sigma_deg } => angle("sigma_deg", sigma_deg),
            HeadingConfig::UniformThenNormal { half_width_deg, sigma_deg, .. } => angle("half_width_deg", half_width_deg).and(angle("sigma_deg", sigma_deg)),
            HeadingConfig::Curriculum { start_deg, half_width_deg, over_steps } => {
                angle("start_deg", start_deg)?;
                angle("half_width_deg", half_width_deg)?;
                ensure!(start_deg <= half_width_deg, "heading.start_deg ({start_deg}) must not exceed heading.half_width_deg ({half_width_deg})");
                ensure!(over_steps > 0, "heading.over_steps must be at least 1");
                Ok(())
            }
        }
    }
}

/// Deep-merges `over` into `base` ([`merge_toml`]), but a `[heading]` in `over` that names its
/// strategy replaces `base`'s whole: the other strategy's parameters do not apply to it.
pub fn merge_config(base: &mut toml::Table, mut over: toml::Table) {
    if over.get("heading").and_then(|h| h.get("strategy")).is_some()
        && let Some(heading) = over.remove("heading")
    {
        base.insert("heading".into(), heading);
    }
    merge_toml(base, over);
}

#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct ObservationConfig {
    pub time_since_action: bool,
    pub distance: bool,
    pub current: bool,
    pub yaw_error: bool,
    pub yaw_change: bool,
    pub roll: bool,
    pub servo_positions: bool,
    /// The previous filtered action ā (what the servos are being driven to): not in the paper.
    pub filtered_action: bool,
    /// The gait clock (sin, cos of 2π·phase): not in the paper; in gait mode the gait's phase,
    /// in direct mode a free-running clock at the gait's frequency (`[gait] frequency_hz`).
    pub clock: bool,
    pub current_threshold_a: f64,
}

#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct RewardWeights {
    pub distance: f64,
    pub yaw_change: f64,
    pub yaw: f64,
    pub roll: f64,
    pub current: f64,
    /// 0: the current term is the total current above `observation.current_threshold_a` (the
    /// paper's). > 0: the sum of each servo's current above this many amperes — a stall, not a
    /// fast gait.
    pub current_per_servo_a: f64,
    /// Penalty for a fall (an intervention of kind `fell`), which also ends the episode.
    pub fall: f64,
}

#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct ActionConfig {
    /// "direct": the policy's actions are the servo targets (the paper). "gait": the reference
    /// gait ([gait]) plus a bounded residual, its stride modulated per side by the policy.
    pub mode: ActionMode,
    pub filter: f64,
    /// Gait mode: the residual's bound, normalized servo units.
    pub residual: f64,
    /// Gait mode: stride scale of each side = 1 + stride_modulation × ā (left, right).
    pub stride_modulation: f64,
}

#[derive(Clone, Copy, Debug, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum ActionMode {
    Direct,
    Gait,
}

impl Default for TrainConfig {
    fn default() -> Self {
        Self::from_toml_str("", "<defaults>").expect("the embedded training configuration is valid")
    }
}

impl TrainConfig {
    /// Parses `text` merged over the embedded defaults, then validates it.
    pub fn from_toml_str(text: &str, origin: &str) -> Result<Self> {
        let mut merged: toml::Table = DEFAULT_TRAIN_CONFIG.parse().context("the embedded training configuration")?;
        let user: toml::Table = text.parse().with_context(|| format!("training configuration {origin} is not valid TOML"))?;
        merge_config(&mut merged, user);
        let config: Self = toml::Value::Table(merged).try_into().map_err(removed_key_hint).with_context(|| format!("training configuration {origin}"))?;
        config.validate().with_context(|| format!("training configuration {origin}"))?;
        Ok(config)
    }

    pub fn load(path: &Path) -> Result<Self> {
        Self::load_with(path, toml::Table::new())
    }

    /// Reads a file with `overrides` (the command line's) merged over it, then validates it.
    pub fn load_with(path: &Path, overrides: toml::Table) -> Result<Self> {
        let text = std::fs::read_to_string(path).with_context(|| format!("cannot read the training configuration {}", path.display()))?;
        let mut user: toml::Table = text.parse().with_context(|| format!("training configuration {} is not valid TOML", path.display()))?;
        merge_config(&mut user, overrides);
        let mut config = Self::from_toml_str(&toml::to_string(&user)?, &path.display().to_string())?;
        // TLS files named in the file resolve against its directory.
        config.link.base_dir = path.parent().map(Path::to_path_buf).unwrap_or_default();
        Ok(config)
    }

    /// The configuration as it is saved with a run: a password written in the file is left out.
    pub fn for_saving(&self) -> Self {
        let mut c = self.clone();
        if c.link.password.take().is_some() {
            c.link.password_env.get_or_insert_with(|| "QUAID_MQTT_PASSWORD".into());
        }
        c
    }

    /// The run's frozen GRU encoder for observations of `obs_dim`: random from a seed derived
    /// from the run's, so that a saved policy's is rebuilt the same wherever it is loaded.
    pub fn encoder(&self, obs_dim: usize, device: &quaid_models::burn::prelude::Device) -> quaid_models::GruEncoder {
        self.encoder.init(obs_dim, self.seed ^ 0x6e7c_0de7, device)
    }

    /// Total training steps (the budget).
    pub fn total_steps(&self) -> u64 {
        (self.run.episodes * self.run.episode_steps) as u64
    }

    pub fn validate(&self) -> Result<()> {
        let r = &self.run;
        ensure!(r.episodes > 0, "run.episodes must be at least 1");
        ensure!(r.episode_steps > 0, "run.episode_steps must be at least 1, got 0");
        ensure!(r.exploration_noise.is_finite() && r.exploration_noise >= 0.0, "run.exploration_noise must be ≥ 0, got {}", r.exploration_noise);
        ensure!(r.turn_noise.is_finite() && r.turn_noise >= 0.0, "run.turn_noise must be ≥ 0, got {}", r.turn_noise);
        ensure!(r.turn_noise == 0.0 || self.action.mode == ActionMode::Gait, "run.turn_noise = {} steers through the stride actions of action.mode = \"gait\" (this configuration's mode is direct: set run.turn_noise = 0)", r.turn_noise);
        ensure!(r.updates_per_step.is_finite() && r.updates_per_step >= 0.0, "run.updates_per_step must be ≥ 0, got {}", r.updates_per_step);
        ensure!(r.replay_capacity >= self.td3.batch_size, "run.replay_capacity ({}) must hold at least one batch (td3.batch_size = {})", r.replay_capacity, self.td3.batch_size);
        ensure!(r.test_every > 0, "run.test_every must be at least 1");
        ensure!(!r.test_heading_offsets_deg.is_empty(), "run.test_heading_offsets_deg must list at least one heading offset");
        ensure!(r.test_heading_offsets_deg.iter().all(|d| d.is_finite()), "run.test_heading_offsets_deg must be finite numbers");
        ensure!(r.selection_rounds == 0 || r.candidates > 0, "run.selection_rounds = {} needs candidates to select from (run.candidates is 0)", r.selection_rounds);
        self.heading.validate()?;
        ensure!(self.observation.current_threshold_a.is_finite() && self.observation.current_threshold_a >= 0.0, "observation.current_threshold_a must be ≥ 0 A, got {}", self.observation.current_threshold_a);
        let o = &self.observation;
        if ![o.time_since_action, o.distance, o.current, o.yaw_error, o.yaw_change, o.roll, o.servo_positions, o.filtered_action, o.clock].contains(&true) {
            bail!("[observation] switches every part off: the policy would be blind");
        }
        let w = &self.reward;
        for (name, v) in [("distance", w.distance), ("yaw_change", w.yaw_change), ("yaw", w.yaw), ("roll", w.roll), ("current", w.current), ("fall", w.fall)] {
            ensure!(v.is_finite(), "reward.{name} must be a finite number, got {v}");
        }
        ensure!(w.current_per_servo_a.is_finite() && w.current_per_servo_a >= 0.0, "reward.current_per_servo_a must be ≥ 0 A, got {}", w.current_per_servo_a);
        let a = &self.action;
        ensure!(a.residual.is_finite() && (0.0..=2.0).contains(&a.residual), "action.residual must be in [0, 2], got {}", a.residual);
        ensure!(a.stride_modulation.is_finite() && (0.0..=2.0).contains(&a.stride_modulation), "action.stride_modulation must be in [0, 2], got {}", a.stride_modulation);
        self.gait.validate("gait")?;
        ensure!((0.0..1.0).contains(&self.action.filter), "action.filter (c) must be in [0, 1), got {}", self.action.filter);
        self.td3.validate().map_err(anyhow::Error::msg)?;
        self.link.broker_config()?;
        // The [twin] section is the twin's to check (the binary does, before it builds one).
        Ok(())
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn err(text: &str) -> String {
        format!("{:#}", TrainConfig::from_toml_str(text, "test.toml").unwrap_err())
    }

    #[test]
    fn defaults_are_the_papers() {
        let c = TrainConfig::default();
        assert_eq!((c.run.episodes, c.run.episode_steps), (600, 500));
        assert_eq!(c.heading, HeadingConfig::Normal { sigma_deg: 45.0 });
        assert_eq!(c.action.filter, 0.5);
        // Ours: the heading weight 1.0 (README "Making it walk"); paper-*.toml have the paper's.
        assert_eq!((c.reward.distance, c.reward.yaw_change, c.reward.yaw, c.reward.roll, c.reward.current), (1.0, 1.0, 1.0, 0.1, 1.0));
        let p = TrainConfig::load(&Path::new(env!("CARGO_MANIFEST_DIR")).join("configs/paper-normal.toml")).unwrap();
        assert_eq!((p.reward.distance, p.reward.yaw_change, p.reward.yaw, p.reward.roll, p.reward.current), (1.0, 1.0, 0.1, 0.1, 1.0));
        assert_eq!((p.reward.current_per_servo_a, p.action.mode, p.observation.filtered_action, p.observation.clock), (0.0, ActionMode::Direct, false, false));
    }

    #[test]
    fn malformed_configs_name_what_is_wrong() {
        assert!(err("[run]\nepisodes_steps = 3").contains("unknown field `episodes_steps`"), "{}", err("[run]\nepisodes_steps = 3"));
        // A saved run's configuration with a key since removed says how to drop it.
        let old = err("[action]\nrange = 1.0");
        assert!(old.contains("`range` was removed") && old.contains("drop-removed-keys.py"), "{old}");
        assert!(!err("[run]\nepisodes_steps = 3").contains("was removed"));
        assert!(err("[heading]\nsigma_deg = -1.0").contains("heading.sigma_deg"));
        assert!(err("[run]\nepisode_steps = 0").contains("run.episode_steps"));
        assert!(err("[heading]\nstrategy = \"spiral\"").contains("unknown variant `spiral`"));
        assert!(err("[action]\nfilter = 1.0").contains("action.filter"));
        assert!(err("[td3]\ngamma = 1.5").contains("td3.gamma"));
        assert!(err("seed = ").contains("not valid TOML"));
        assert!(err("[run]\nturn_noise = 0.3\n[action]\nmode = \"direct\"").contains("run.turn_noise = 0.3 steers through the stride actions"));
        assert!(err("[run]\nturn_noise = -1.0").contains("run.turn_noise must be ≥ 0"));
        assert!(err("[link]\nkind = \"mqtt\"").contains("robot"), "{}", err("[link]\nkind = \"mqtt\""));
        assert!(format!("{:#}", TrainConfig::load(Path::new("/nonexistent/train.toml")).unwrap_err()).contains("/nonexistent/train.toml"));
    }

    #[test]
    fn each_heading_strategy_takes_only_its_own_keys() {
        // Naming a strategy replaces the default's [heading] whole; its keys default to π/4 and
        // half the paper's budget.
        let c = TrainConfig::from_toml_str("[heading]\nstrategy = \"curriculum\"", "t").unwrap();
        assert_eq!(c.heading, HeadingConfig::Curriculum { start_deg: 0.0, half_width_deg: 45.0, over_steps: 150_000 });
        let e = err("[heading]\nstrategy = \"uniform\"\nsigma_deg = 10.0");
        assert!(e.contains("sigma_deg"), "another strategy's key is refused by name: {e}");
        // Without a strategy, a key changes the default's.
        assert_eq!(TrainConfig::from_toml_str("[heading]\nsigma_deg = 30.0", "t").unwrap().heading, HeadingConfig::Normal { sigma_deg: 30.0 });
        assert!(err("[heading]\nstrategy = \"curriculum\"\nstart_deg = 50.0").contains("must not exceed"));
    }

    #[test]
    fn the_rust_defaults_are_default_toml() {
        assert_eq!(TrainConfig::default().td3, quaid_models::Td3Config::default());
    }

    #[test]
    fn the_shipped_configs_load() {
        let root = Path::new(env!("CARGO_MANIFEST_DIR"));
        let dirs = ["configs", "configs/ablation", "configs/sensitivity"];
        let policies = std::fs::read_dir(root.join("results/policies")).unwrap().map(|e| e.unwrap().path());
        let files = dirs.iter().flat_map(|d| std::fs::read_dir(root.join(d)).unwrap().map(|e| e.unwrap().path())).chain(policies.map(|p| p.join("config.toml")));
        for path in files {
            // (*experiment.toml is the experiment's own format.)
            if path.extension().is_some_and(|e| e == "toml") && !path.to_string_lossy().ends_with("experiment.toml") {
                TrainConfig::load(&path).unwrap_or_else(|e| panic!("{}: {e:#}", path.display()));
            }
        }
        // The paper's three in its formulation (direct joint actions), the gait extension's beside them.
        for s in ["yaw", "uniform", "normal"] {
            for (prefix, mode) in [("paper", ActionMode::Direct), ("gait", ActionMode::Gait)] {
                let c = TrainConfig::load(&root.join(format!("configs/{prefix}-{s}.toml"))).unwrap();
                assert_eq!((c.heading.name(), c.action.mode), (s, mode), "{prefix}-{s}.toml");
            }
        }
    }
}

//! Exploration during training: random actions through the warm-up, then the policy plus
//! Gaussian noise (and `run.turn_noise` steering through the stride actions); each transition
//! goes to the learner.

use anyhow::Result;
use rand::Rng;
use rand_chacha::ChaCha8Rng;
use rand_distr::{Distribution, Normal};

use crate::config::TrainConfig;
use crate::episode::Agent;
use crate::learner::Learner;

/// Training: random actions during the warm-up, then the policy plus Gaussian exploration noise.
pub(crate) struct Explorer<'a> {
    pub(crate) learner: &'a mut Learner,
    pub(crate) step: &'a mut u64,
    pub(crate) rng: &'a mut ChaCha8Rng,
    pub(crate) noise: Normal<f64>,
    pub(crate) act_dim: usize,
    pub(crate) config: &'a TrainConfig,
    pub(crate) stop: Option<&'a std::sync::atomic::AtomicBool>,
    /// The environment's stride actions (left, right), which `run.turn_noise` steers through,
    /// the episode's steering offset and the policy actions taken so far.
    pub(crate) stride: Option<[usize; 2]>,
    pub(crate) turn: f32,
    pub(crate) acts: usize,
}

impl Agent for Explorer<'_> {
    fn act(&mut self, state: &[f32]) -> Vec<f32> {
        if *self.step < self.config.run.warmup_steps as u64 {
            let sigma = self.config.run.warmup_sigma as f32;
            if sigma > 0.0 {
                return (0..self.act_dim).map(|_| (sigma * self.rng.sample::<f32, _>(rand_distr::StandardNormal)).clamp(-1.0, 1.0)).collect();
            }
            return (0..self.act_dim).map(|_| self.rng.random_range(-1.0..=1.0)).collect();
        }
        let run = &self.config.run;
        let explore = run.exploration_noise > 0.0;
        let mut action = self.learner.act(state);
        if let Some([left, right]) = self.stride
            && run.turn_noise > 0.0
        {
            if self.acts.is_multiple_of(run.turn_noise_hold_steps) {
                let z: f64 = self.rng.sample(rand_distr::StandardNormal);
                self.turn = (run.turn_noise * z) as f32;
            }
            action[left] += self.turn;
            action[right] -= self.turn;
        }
        self.acts += 1;
        action.into_iter().map(|a| (a + if explore { self.noise.sample(self.rng) as f32 } else { 0.0 }).clamp(-1.0, 1.0)).collect()
    }

    fn learn(&mut self, s: &[f32], a: &[f32], r: f32, s2: &[f32], done: bool) -> Result<()> {
        if self.stop.is_some_and(|s| s.load(std::sync::atomic::Ordering::Relaxed)) {
            return Err(crate::LearnerError::Stopped.into());
        }
        // A custom environment (or a bug) handing over NaN: caught before it is stored.
        if !r.is_finite() || !s2.iter().all(|v| v.is_finite()) {
            return Err(crate::LearnerError::NonFinite(format!("the environment's step {} gave reward {r} and observation {s2:?}; nothing of it was stored", *self.step + 1)).into());
        }
        *self.step += 1;
        self.learner.observe(s, a, r, s2, done, *self.step)
    }

    fn mirrors(&self) -> bool {
        self.config.run.mirror
    }

    fn learn_mirrored(&mut self, s: &[f32], a: &[f32], r: f32, s2: &[f32], done: bool) -> Result<()> {
        self.learner.store(s, a, r, s2, done)
    }
}

//! Heading resets: at every episode reset the target heading becomes the current yaw plus an
//! offset drawn by the configured strategy. The paper's three (yaw, uniform, normal) and its
//! future-work ideas (uniform → normal after K steps, a widening uniform curriculum, alternating
//! yaw and random resets) are all named strategies of one config section.

use rand::Rng;
use rand_distr::{Distribution, Normal};

use crate::config::HeadingConfig;

/// Draws heading offsets (radians, to be added to the current yaw).
#[derive(Clone, Debug)]
pub struct HeadingReset {
    config: HeadingConfig,
    episodes: u64,
}

impl HeadingReset {
    pub fn new(config: HeadingConfig) -> Self {
        Self { config, episodes: 0 }
    }

    /// Training episodes drawn for so far (the alternating strategy's clock).
    pub fn episodes(&self) -> u64 {
        self.episodes
    }

    pub fn set_episodes(&mut self, episodes: u64) {
        self.episodes = episodes;
    }

    /// The offset for the next training episode, given how many training steps have been taken.
    pub fn draw(&mut self, steps: u64, rng: &mut impl Rng) -> f64 {
        let episode = self.episodes;
        self.episodes += 1;
        let uniform = |rng: &mut dyn rand::RngCore, half_deg: f64| if half_deg > 0.0 { rng.random_range(-half_deg..=half_deg).to_radians() } else { 0.0 };
        let normal = |rng: &mut dyn rand::RngCore, sigma_deg: f64| Normal::new(0.0, sigma_deg.to_radians()).map_or(0.0, |n| n.sample(rng));
        match self.config {
            HeadingConfig::Yaw => 0.0,
            HeadingConfig::Uniform { half_width_deg } => uniform(rng, half_width_deg),
            HeadingConfig::Normal { sigma_deg } => normal(rng, sigma_deg),
            HeadingConfig::UniformThenNormal { half_width_deg, switch_after_steps, .. } if steps < switch_after_steps => uniform(rng, half_width_deg),
            HeadingConfig::UniformThenNormal { sigma_deg, .. } => normal(rng, sigma_deg),
            HeadingConfig::Curriculum { .. } => uniform(rng, self.curriculum_half_width_deg(steps)),
            HeadingConfig::Alternating { .. } if episode.is_multiple_of(2) => 0.0,
            HeadingConfig::Alternating { half_width_deg } => uniform(rng, half_width_deg),
        }
    }

    /// The curriculum's current half width: `start_deg` growing linearly to `half_width_deg`
    /// (the configured half width for any other strategy).
    pub fn curriculum_half_width_deg(&self, steps: u64) -> f64 {
        match self.config {
            HeadingConfig::Curriculum { start_deg, half_width_deg, over_steps } => {
                let f = (steps as f64 / over_steps.max(1) as f64).min(1.0);
                start_deg + (half_width_deg - start_deg) * f
            }
            HeadingConfig::Uniform { half_width_deg } | HeadingConfig::Alternating { half_width_deg } | HeadingConfig::UniformThenNormal { half_width_deg, .. } => half_width_deg,
            HeadingConfig::Yaw | HeadingConfig::Normal { .. } => 0.0,
        }
    }
}

#[cfg(test)]
mod tests {
    use rand::SeedableRng;
    use rand_chacha::ChaCha8Rng;

    use super::*;
    use crate::config::TrainConfig;

    fn strategy(name: &str) -> HeadingReset {
        let text = format!("[heading]\nstrategy = \"{name}\"\n{}", match name {
            "uniform_then_normal" => "switch_after_steps = 1000",
            "curriculum" => "start_deg = 5.0\nover_steps = 1000",
            _ => "",
        });
        HeadingReset::new(TrainConfig::from_toml_str(&text, "test").unwrap().heading)
    }

    fn draws(h: &mut HeadingReset, steps: u64, n: usize) -> Vec<f64> {
        let mut rng = ChaCha8Rng::seed_from_u64(1);
        (0..n).map(|_| h.draw(steps, &mut rng).to_degrees()).collect()
    }

    fn std(v: &[f64]) -> f64 {
        let m = v.iter().sum::<f64>() / v.len() as f64;
        (v.iter().map(|x| (x - m).powi(2)).sum::<f64>() / v.len() as f64).sqrt()
    }

    #[test]
    fn each_strategy_draws_from_its_distribution() {
        assert!(draws(&mut strategy("yaw"), 0, 100).iter().all(|&d| d == 0.0));
        let u = draws(&mut strategy("uniform"), 0, 20000);
        assert!(u.iter().all(|d| d.abs() <= 45.0));
        assert!((std(&u) - 45.0 / 3f64.sqrt()).abs() < 0.5, "uniform σ {}", std(&u));
        let n = draws(&mut strategy("normal"), 0, 20000);
        assert!((std(&n) - 45.0).abs() < 1.0, "normal σ {}", std(&n));
        assert!(n.iter().any(|d| d.abs() > 45.0), "the normal has tails beyond π/4");
        // Uniform before the switch, normal after it.
        let mut h = strategy("uniform_then_normal");
        assert!(draws(&mut h, 999, 5000).iter().all(|d| d.abs() <= 45.0));
        assert!((std(&draws(&mut h, 1000, 20000)) - 45.0).abs() < 1.0);
        // The curriculum widens from start_deg to half_width_deg.
        let mut h = strategy("curriculum");
        assert!(draws(&mut h, 0, 2000).iter().all(|d| d.abs() <= 5.0));
        assert_eq!(h.curriculum_half_width_deg(500), 25.0);
        let wide = draws(&mut h, 5000, 2000);
        assert!(wide.iter().all(|d| d.abs() <= 45.0) && wide.iter().any(|d| d.abs() > 40.0));
        // Alternating: every other episode keeps the yaw.
        let alt = draws(&mut strategy("alternating"), 0, 100);
        assert!(alt.iter().step_by(2).all(|&d| d == 0.0));
        assert!(alt.iter().skip(1).step_by(2).all(|&d| d != 0.0));
    }
}

//! A known answer for `quaid fit`: twins perturbed by hidden amounts, and recordings of them.
//! What the fit's recovery is measured on (the `fit_recovery` example, the recovery test).

use quaid_robot::excite::{ExcitationConfig, Segment};
use quaid_robot::recording::{Header, Recording, SegmentInfo};
use rand::{Rng, SeedableRng};

use super::params::PARAMS;
use crate::{RobotModel, Twin, TwinConfig};

/// The parameters a perturbation scales, in the order of [`Perturbation::factors`].
pub const PERTURBED: [&str; 4] = ["stall torque", "no-load speed", "body mass", "foot friction"];

/// A perturbation of the nominal twin: each of [`PERTURBED`] scaled, the latency lengthened.
#[derive(Clone, Copy, Debug)]
pub struct Perturbation {
    pub factors: [f64; 4],
    pub extra_latency_s: f32,
}

impl Perturbation {
    /// Issue 24's perturbations, drawn by `seed`: each factor 1 ± U(0.1, 0.3), the latency
    /// + U(10, 30) ms.
    pub fn drawn(seed: u64) -> Self {
        let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(seed);
        let factors = [(); 4].map(|_| {
            let size = rng.random_range(0.10..0.30);
            if rng.random::<bool>() { 1.0 + size } else { 1.0 - size }
        });
        Self { factors, extra_latency_s: rng.random_range(0.010f32..0.030) }
    }

    /// `config` and `model` perturbed, the twin seeded with `seed` (its noise and jitter draws).
    pub fn apply(&self, config: &TwinConfig, model: &RobotModel, seed: u64) -> (TwinConfig, RobotModel) {
        let (mut pc, mut pm) = (config.clone(), model.clone());
        pc.seed = seed;
        for (name, f) in PERTURBED.iter().zip(self.factors) {
            let p = PARAMS.iter().find(|p| p.name == *name).expect("a fitted parameter");
            let v = p.get(&pc, &pm) * f;
            p.set(&mut pc, &mut pm, v);
        }
        pc.servo_link.latency_s += self.extra_latency_s;
        (pc, pm)
    }
}

type BoxError = Box<dyn std::error::Error + Send + Sync>;

/// `script` recorded from a twin of `config` and `model` (noise and jitter as configured), as
/// `quaid record` writes it, read back.
pub fn record(config: &TwinConfig, model: &RobotModel, script: &ExcitationConfig) -> Result<Recording, BoxError> {
    let period = f64::from(config.physics.control_period_s);
    let plan = script.plan(&model.config, period)?;
    let header = Header::new(&model.config, period, "twin", plan.iter().map(|s| SegmentInfo { name: s.name.clone(), rest_steps: s.rest_steps }).collect());
    record_plan(config, model, &plan, &header, script.tilt_limit_deg)
}

/// The commands of `rec` sent again, segment by segment, to a twin of `config` and `model`: a
/// recording of the same script with the twin's own noise and timing draws (a parametric
/// bootstrap's resample).
pub fn replay(config: &TwinConfig, model: &RobotModel, rec: &Recording) -> Result<Recording, BoxError> {
    let plan: Vec<Segment> = rec
        .header
        .segments
        .iter()
        .enumerate()
        .map(|(i, s)| Segment { name: s.name.clone(), rest_steps: s.rest_steps, targets: rec.rows.iter().filter(|r| r.segment == i).map(|r| r.cmd.targets).collect() })
        .collect();
    record_plan(config, model, &plan, &rec.header, ExcitationConfig::default().tilt_limit_deg)
}

fn record_plan(config: &TwinConfig, model: &RobotModel, plan: &[Segment], header: &Header, tilt_limit_deg: f32) -> Result<Recording, BoxError> {
    let mut twin = Twin::new(config.clone(), model.clone())?;
    let mut buf = Vec::new();
    quaid_robot::record::record(&mut twin, plan, header, &mut buf, tilt_limit_deg, std::time::Duration::from_secs(1), &|| false, &mut |_, _| {})?;
    Ok(Recording::parse(&buf[..], "memory")?)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn a_replay_sends_the_recordings_commands_again_with_the_twins_own_draws() {
        let script = ExcitationConfig::from_toml_str("[steps]\nhold_s = 0.3\n[chirp]\nduration_s = 1.0\n[shift]\ncycles = 1\n[gait]\nbouts = 1\nbout_s = 2.0\n", "test").unwrap();
        let config = TwinConfig::default();
        let model = config.robot_model().unwrap();
        let rec = record(&config, &model, &script).unwrap();
        let same = replay(&config, &model, &rec).unwrap();
        assert_eq!(same.rows.len(), rec.rows.len());
        assert_eq!(same.header.segments.len(), rec.header.segments.len());
        // The same twin and seed: the same recording, row for row.
        for (a, b) in rec.rows.iter().zip(&same.rows) {
            assert_eq!((a.segment, a.cmd.targets), (b.segment, b.cmd.targets));
            assert_eq!(a.telemetry.positions, b.telemetry.positions);
        }
        // Another seed: the same commands, other noise draws.
        let other = replay(&TwinConfig { seed: config.seed + 1, ..config.clone() }, &model, &rec).unwrap();
        assert!(rec.rows.iter().zip(&other.rows).all(|(a, b)| a.cmd.targets == b.cmd.targets));
        assert!(rec.rows.iter().zip(&other.rows).any(|(a, b)| a.telemetry.positions != b.telemetry.positions));
    }
}

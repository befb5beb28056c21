//! The R-TD3 sequence encoder: an untrained GRU, random from the seed and frozen, unrolled
//! cumulatively from the start of each episode. Its hidden vector, concatenated with the current
//! observation, is the state that the actor, the critics and the replay buffer see.

use burn::nn::{Gru, GruConfig};
use burn::prelude::*;
use serde::{Deserialize, Serialize};

use crate::{host, seeded};

#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct EncoderConfig {
    /// Size of the GRU hidden vector; 0 turns the encoder off (plain TD3).
    pub hidden: usize,
}

impl EncoderConfig {
    /// A random, frozen GRU over observations of `obs_dim`, its weights drawn from `seed`.
    pub fn init(&self, obs_dim: usize, seed: u64, device: &Device) -> GruEncoder {
        let gru = (self.hidden > 0).then(|| seeded(device, seed, || GruConfig::new(obs_dim, self.hidden, true).init(device), crate::touch));
        GruEncoder { gru, obs_dim, hidden: self.hidden, device: device.clone() }
    }
}

/// The frozen encoder. It lives on the plain device: no graph is ever recorded through it.
#[derive(Debug)]
pub struct GruEncoder {
    gru: Option<Gru>,
    obs_dim: usize,
    hidden: usize,
    device: Device,
}

impl GruEncoder {
    pub fn hidden(&self) -> usize {
        self.hidden
    }

    /// The state at the start of an episode.
    pub fn reset(&self) -> Vec<f32> {
        vec![0.0; self.hidden]
    }

    /// One step: the hidden vector after seeing `obs`, given the one before it.
    pub fn step(&self, obs: &[f32], h: &[f32]) -> Vec<f32> {
        let Some(gru) = &self.gru else { return Vec::new() };
        assert_eq!(obs.len(), self.obs_dim, "encoder input size");
        let x = Tensor::<3>::from_data(TensorData::new(obs.to_vec(), [1, 1, self.obs_dim]), &self.device);
        let h0 = Tensor::<2>::from_data(TensorData::new(h.to_vec(), [1, self.hidden]), &self.device);
        host(gru.forward(x, Some(h0)).reshape([1, self.hidden]))
    }

    /// The hidden vector after each observation of a whole sequence, from the zero state.
    pub fn encode_sequence(&self, seq: &[Vec<f32>]) -> Vec<Vec<f32>> {
        let Some(gru) = &self.gru else { return vec![Vec::new(); seq.len()] };
        let flat: Vec<f32> = seq.iter().flatten().copied().collect();
        let x = Tensor::<3>::from_data(TensorData::new(flat, [1, seq.len(), self.obs_dim]), &self.device);
        let out = host(gru.forward(x, None).reshape([seq.len(), self.hidden]));
        out.chunks(self.hidden).map(<[f32]>::to_vec).collect()
    }

    /// Saves the weights (burnpack) so that a policy always travels with its encoder.
    pub fn save(&self, path: &std::path::Path) -> Result<(), crate::ModelError> {
        let Some(gru) = &self.gru else { return Ok(()) };
        gru.clone().save_file(path).map_err(|e| crate::ModelError::Record { path: path.display().to_string(), msg: e.to_string() })
    }

    /// Loads weights saved by [`GruEncoder::save`] into an encoder of the same shape.
    pub fn load(mut self, path: &std::path::Path) -> Result<Self, crate::ModelError> {
        if let Some(gru) = self.gru.take() {
            let gru = gru.try_load_file(path).map_err(|e| crate::ModelError::Record { path: path.display().to_string(), msg: e.to_string() })?;
            self.gru = Some(gru);
        }
        Ok(self)
    }

    /// All weights flattened (a checksum for tests and for run metadata).
    pub fn flat_params(&self) -> Vec<f32> {
        self.gru.as_ref().map(crate::polyak::flat_params).unwrap_or_default()
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn encoder(seed: u64) -> GruEncoder {
        EncoderConfig { hidden: 16 }.init(5, seed, &Device::flex())
    }

    #[test]
    fn whole_sequence_equals_stepping() {
        let enc = encoder(3);
        let seq: Vec<Vec<f32>> = (0..40).map(|t| (0..5).map(|i| ((t * 5 + i) as f32 * 0.37).sin()).collect()).collect();
        let whole = enc.encode_sequence(&seq);
        let mut h = enc.reset();
        for (t, obs) in seq.iter().enumerate() {
            h = enc.step(obs, &h);
            let err = h.iter().zip(&whole[t]).map(|(a, b)| (a - b).abs()).fold(0.0f32, f32::max);
            assert!(err < 1e-5, "step {t}: stepping and whole-sequence differ by {err}");
        }
        // The state depends on the history, not just the last input.
        let other = enc.step(&seq[39], &enc.reset());
        assert!(other.iter().zip(&h).any(|(a, b)| (a - b).abs() > 1e-3));
    }

    #[test]
    fn weights_come_from_the_seed_and_survive_a_save() {
        let (a, b, c) = (encoder(7), encoder(7), encoder(8));
        assert_eq!(a.flat_params(), b.flat_params());
        assert_ne!(a.flat_params(), c.flat_params());
        let dir = std::env::temp_dir().join(format!("quaid-enc-{}", std::process::id()));
        std::fs::create_dir_all(&dir).unwrap();
        let path = dir.join("encoder.bpk");
        a.save(&path).unwrap();
        let loaded = c.load(&path).unwrap();
        assert_eq!(loaded.flat_params(), a.flat_params());
        std::fs::remove_dir_all(dir).ok();
    }
}

//! Neural networks for R-TD3 on burn's CPU backends: the frozen GRU sequence encoder, the actor
//! and the twin critics, each with its `Config`, and the TD3 update over them.
//!
//! The crate knows nothing about robots: observations are flat `f32` vectors. All randomness
//! that the update uses (target-policy smoothing noise) comes from a seeded host RNG, and
//! network initialisation happens under a process-wide lock after seeding the device, so the
//! same seed gives the same networks and the same updates even when tests run in parallel.

pub mod encoder;
mod fused;
pub mod nets;
pub mod polyak;
pub mod td3;

use std::sync::Mutex;

pub use burn;
use burn::prelude::*;

pub use encoder::{EncoderConfig, GruEncoder};
pub use nets::{Actor, ActorConfig, Critic, CriticConfig};
pub use td3::{Batch, Td3, Td3Config, UpdatePath, UpdateStats};

#[derive(Debug, thiserror::Error)]
pub enum ModelError {
    #[error("{path}: {msg}")]
    Record { path: String, msg: String },
}

/// Builds modules from the device's random generator right after seeding it, with no other
/// thread in between (burn may seed the backend globally). burn initialises parameters lazily,
/// on first use, so every parameter is touched before the lock is released.
pub fn seeded<T>(device: &Device, seed: u64, build: impl FnOnce() -> T, materialize: impl Fn(&T)) -> T {
    static INIT: Mutex<()> = Mutex::new(());
    let _guard = INIT.lock().unwrap_or_else(|poisoned| poisoned.into_inner());
    device.seed(seed);
    let built = build();
    materialize(&built);
    built
}

/// Forces burn's lazy parameter initialisation.
pub fn touch<M: burn::module::Module>(module: &M) {
    struct Touch;
    impl burn::module::ModuleVisitor for Touch {
        fn visit_float<const D: usize>(&mut self, param: &burn::module::Param<Tensor<D>>) {
            let _ = param.val();
        }
    }
    module.visit(&mut Touch);
}

/// A `[rows, cols]` tensor from host data.
pub fn matrix(data: Vec<f32>, rows: usize, cols: usize, device: &Device) -> Tensor<2> {
    Tensor::from_data(TensorData::new(data, [rows, cols]), device)
}

/// A tensor's values on the host.
pub fn host(t: Tensor<2>) -> Vec<f32> {
    t.into_data().try_into_vec::<f32>().expect("f32 tensor")
}

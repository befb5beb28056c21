//! The actor and the twin critics: plain ReLU MLPs.

use burn::nn::{Linear, LinearConfig};
use burn::prelude::*;
use burn::tensor::activation::relu;
use serde::{Deserialize, Serialize};

/// A ReLU multilayer perceptron with a linear output layer.
#[derive(Module, Debug)]
pub struct Mlp {
    layers: Vec<Linear>,
}

impl Mlp {
    pub fn new(d_in: usize, hidden: &[usize], d_out: usize, device: &Device) -> Self {
        let mut dims = vec![d_in];
        dims.extend_from_slice(hidden);
        dims.push(d_out);
        let layers = dims.windows(2).map(|w| LinearConfig::new(w[0], w[1]).init(device)).collect();
        Self { layers }
    }

    pub fn forward(&self, mut x: Tensor<2>) -> Tensor<2> {
        let last = self.layers.len() - 1;
        for (i, layer) in self.layers.iter().enumerate() {
            x = layer.forward(x);
            if i < last {
                x = relu(x);
            }
        }
        x
    }
}

#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct ActorConfig {
    pub obs_dim: usize,
    pub act_dim: usize,
    pub hidden: Vec<usize>,
}

impl ActorConfig {
    pub fn init(&self, device: &Device) -> Actor {
        Actor { net: Mlp::new(self.obs_dim, &self.hidden, self.act_dim, device) }
    }
}

/// The deterministic policy: observation → action in [-1, 1] (tanh output).
#[derive(Module, Debug)]
pub struct Actor {
    pub net: Mlp,
}

impl Actor {
    pub fn forward(&self, obs: Tensor<2>) -> Tensor<2> {
        self.net.forward(obs).tanh()
    }
}

#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct CriticConfig {
    pub obs_dim: usize,
    pub act_dim: usize,
    pub hidden: Vec<usize>,
}

impl CriticConfig {
    pub fn init(&self, device: &Device) -> Critic {
        let d_in = self.obs_dim + self.act_dim;
        Critic { q1: Mlp::new(d_in, &self.hidden, 1, device), q2: Mlp::new(d_in, &self.hidden, 1, device) }
    }
}

/// TD3's twin Q networks in one module, so one backward pass and one optimizer serve both
/// (burn has no `retain_graph`).
#[derive(Module, Debug)]
pub struct Critic {
    pub q1: Mlp,
    pub q2: Mlp,
}

impl Critic {
    pub fn forward(&self, obs: Tensor<2>, act: Tensor<2>) -> (Tensor<2>, Tensor<2>) {
        let x = Tensor::cat(vec![obs, act], 1);
        (self.q1.forward(x.clone()), self.q2.forward(x))
    }

    pub fn q1(&self, obs: Tensor<2>, act: Tensor<2>) -> Tensor<2> {
        self.q1.forward(Tensor::cat(vec![obs, act], 1))
    }
}

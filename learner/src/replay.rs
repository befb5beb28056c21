//! The replay buffer: a fixed-capacity ring of transitions in flat `f32` arrays (one allocation
//! per field, no per-transition boxing), sampled uniformly.

use quaid_models::Batch;
use rand::Rng;

pub struct Replay {
    capacity: usize,
    obs_dim: usize,
    act_dim: usize,
    len: usize,
    next: usize,
    obs: Vec<f32>,
    act: Vec<f32>,
    rew: Vec<f32>,
    next_obs: Vec<f32>,
    done: Vec<f32>,
}

impl Replay {
    pub fn new(capacity: usize, obs_dim: usize, act_dim: usize) -> Self {
        Self {
            capacity,
            obs_dim,
            act_dim,
            len: 0,
            next: 0,
            obs: vec![0.0; capacity * obs_dim],
            act: vec![0.0; capacity * act_dim],
            rew: vec![0.0; capacity],
            next_obs: vec![0.0; capacity * obs_dim],
            done: vec![0.0; capacity],
        }
    }

    pub fn len(&self) -> usize {
        self.len
    }

    pub fn is_empty(&self) -> bool {
        self.len == 0
    }

    /// Stores a transition, overwriting the oldest when full.
    pub fn push(&mut self, obs: &[f32], act: &[f32], rew: f32, next_obs: &[f32], done: bool) {
        let (i, o, a) = (self.next, self.obs_dim, self.act_dim);
        self.obs[i * o..(i + 1) * o].copy_from_slice(obs);
        self.act[i * a..(i + 1) * a].copy_from_slice(act);
        self.rew[i] = rew;
        self.next_obs[i * o..(i + 1) * o].copy_from_slice(next_obs);
        self.done[i] = done as u8 as f32;
        self.next = (i + 1) % self.capacity;
        self.len = (self.len + 1).min(self.capacity);
    }

    /// A uniform sample of `n` transitions (with replacement).
    pub fn sample(&self, n: usize, rng: &mut impl Rng) -> Batch {
        assert!(self.len > 0, "sampling an empty replay buffer");
        let (o, a) = (self.obs_dim, self.act_dim);
        let mut b = Batch { len: n, obs: Vec::with_capacity(n * o), act: Vec::with_capacity(n * a), rew: Vec::with_capacity(n), next_obs: Vec::with_capacity(n * o), done: Vec::with_capacity(n) };
        for _ in 0..n {
            let i = rng.random_range(0..self.len);
            b.obs.extend_from_slice(&self.obs[i * o..(i + 1) * o]);
            b.act.extend_from_slice(&self.act[i * a..(i + 1) * a]);
            b.rew.push(self.rew[i]);
            b.next_obs.extend_from_slice(&self.next_obs[i * o..(i + 1) * o]);
            b.done.push(self.done[i]);
        }
        b
    }
}

#[cfg(test)]
mod tests {
    use rand::SeedableRng;
    use rand_chacha::ChaCha8Rng;

    use super::*;

    #[test]
    fn the_ring_keeps_the_newest_and_samples_whole_transitions() {
        let mut r = Replay::new(3, 2, 1);
        for k in 0..5 {
            let k = k as f32;
            r.push(&[k, k], &[-k], k * 10.0, &[k + 1.0, k + 1.0], k == 4.0);
        }
        assert_eq!(r.len(), 3);
        let b = r.sample(200, &mut ChaCha8Rng::seed_from_u64(0));
        for j in 0..b.len {
            let k = b.obs[2 * j];
            assert!((2.0..=4.0).contains(&k), "transition {k} was overwritten");
            assert_eq!((b.obs[2 * j + 1], b.act[j], b.rew[j], b.next_obs[2 * j], b.done[j]), (k, -k, k * 10.0, k + 1.0, (k == 4.0) as u8 as f32));
        }
    }
}

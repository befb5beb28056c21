//! One TD3 update on a minibatch: burn's autodiff and optimizer (the reference), or the
//! hand-fused update (`crate::fused`), which draws the same smoothing noise in the same order.

use burn::optim::GradientsParams;
use burn::prelude::*;
use rand_distr::{Distribution, Normal};

use super::{Batch, Nets, Td3, UpdateStats, smoothed_action, td_target};
use crate::fused;
use crate::polyak::polyak;
use crate::{host, matrix};

impl Td3 {
    /// One TD3 update on a minibatch.
    pub fn update(&mut self, b: &Batch) -> UpdateStats {
        if self.fused.is_some() {
            return self.update_fused(b);
        }
        let (n, dev) = (b.len, &self.device);
        let Nets { mut actor, mut critic, mut actor_target, mut critic_target } = self.nets.take().expect("networks present");
        let obs = matrix(b.obs.clone(), n, self.obs_dim, dev);
        let act = matrix(b.act.clone(), n, self.act_dim, dev);
        let next_obs = matrix(b.next_obs.clone(), n, self.obs_dim, dev);

        // The TD target, on the plain device: no graph is recorded.
        let noise = Normal::new(0.0, self.config.policy_noise.max(1e-12)).expect("finite σ");
        let noise: Vec<f32> = (0..n * self.act_dim).map(|_| if self.config.policy_noise > 0.0 { noise.sample(&mut self.rng) as f32 } else { 0.0 }).collect();
        let next_act = smoothed_action(actor_target.forward(next_obs.clone()), matrix(noise, n, self.act_dim, dev), self.config.noise_clip);
        let (tq1, tq2) = critic_target.forward(next_obs, next_act);
        let y = td_target(matrix(b.rew.clone(), n, 1, dev), matrix(b.done.clone(), n, 1, dev), tq1, tq2, self.config.gamma);

        // Critic: both Q networks regress on the same target; one backward pass.
        let (obs_ad, act_ad, y_ad) = (obs.autodiff(), act.autodiff(), y.autodiff());
        let (q1, q2) = critic.forward(obs_ad.clone(), act_ad);
        let q_mean = host(q1.clone().without_autodiff().mean().reshape([1, 1]))[0];
        let critic_loss = (q1 - y_ad.clone()).square().mean() + (q2 - y_ad).square().mean();
        let critic_loss_value = host(critic_loss.clone().without_autodiff().reshape([1, 1]))[0];
        let grads = GradientsParams::from_grads(critic_loss.backward(), &critic);
        critic = self.critic_opt.step(self.config.critic_lr, critic, grads);

        // Delayed actor, then all targets move towards the online networks.
        let mut actor_loss_value = None;
        if self.updates.is_multiple_of(self.config.policy_delay as u64) {
            // Through a plain snapshot of the critic: the gradient reaches the action only.
            let actor_loss = critic.valid().q1(obs_ad.clone(), actor.forward(obs_ad)).mean().neg();
            actor_loss_value = Some(host(actor_loss.clone().without_autodiff().reshape([1, 1]))[0]);
            let grads = GradientsParams::from_grads(actor_loss.backward(), &actor);
            actor = self.actor_opt.step(self.config.actor_lr, actor, grads);
            actor_target = polyak(actor_target, &actor, self.config.tau);
            critic_target = polyak(critic_target, &critic, self.config.tau);
            self.policy = actor.valid();
        }
        self.nets = Some(Nets { actor, critic, actor_target, critic_target });
        self.updates += 1;
        UpdateStats { critic_loss: critic_loss_value, actor_loss: actor_loss_value, q_mean }
    }

    fn update_fused(&mut self, b: &Batch) -> UpdateStats {
        let c = &self.config;
        // The same noise stream as the burn path, drawn in the same order.
        let normal = Normal::new(0.0, c.policy_noise.max(1e-12)).expect("finite σ");
        let noise: Vec<f32> = (0..b.len * self.act_dim).map(|_| if c.policy_noise > 0.0 { normal.sample(&mut self.rng) as f32 } else { 0.0 }).collect();
        let hyper = fused::Hyper { gamma: c.gamma as f32, noise_clip: c.noise_clip as f32, batch: b.len };
        let actor_step = self.updates.is_multiple_of(c.policy_delay as u64);
        let nets = self.fused.as_mut().expect("fused networks");
        let (critic_loss, q_mean, actor_loss) = fused::update(
            nets,
            b,
            &noise,
            self.obs_dim,
            self.act_dim,
            &hyper,
            (c.actor_lr as f32, c.critic_lr as f32),
            c.adam_epsilon,
            c.tau as f32,
            actor_step,
            c.threads == 2,
        );
        if actor_step {
            self.policy = fused::actor_into(self.policy.clone(), &nets.actor);
        }
        self.updates += 1;
        UpdateStats { critic_loss, actor_loss, q_mean }
    }
}

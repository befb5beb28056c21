//! The TD3 update fused by hand on flat `f32` buffers, over both cores.
//!
//! Why not burn here: for these sizes (batch 256, 256 × 256 layers) burn's Flex backend runs
//! every op on one thread, records an autodiff graph per update and runs one Adam pass per
//! parameter tensor; one update took ≈ 5.9 ms (BENCHMARKS.md). The MLPs here are plain ReLU
//! stacks, so their backward pass is three lines per layer. This module does exactly the update
//! of [`crate::Td3`] (same noise stream, same Adam as burn's, same Polyak) with `gemm` — the
//! matmul kernels burn's Flex uses — and splits the minibatch into two fixed halves, one per
//! core; the halves' gradients are summed in a fixed order, so a run stays deterministic. The
//! networks are copied in from and out to burn modules, which stay the storage format
//! (checkpoints, the acting policy).

use burn::module::{Module, ModuleMapper, ModuleVisitor, Param};
use burn::prelude::*;
use gemm::{Parallelism, gemm};

use crate::{Actor, Critic};

/// A ReLU MLP whose layers are stored one after the other in `params`: for each layer its
/// weight (in × out, row-major, as burn's `Linear` keeps it), then its bias (out).
#[derive(Clone, Debug, PartialEq)]
pub(crate) struct FlatMlp {
    dims: Vec<usize>,
    pub(crate) params: Vec<f32>,
}

/// What a forward pass keeps for the backward one: each layer's input, and the output.
struct Tape {
    inputs: Vec<Vec<f32>>,
    out: Vec<f32>,
}

/// `c[m×n] (+)= a[m×k] · b[k×n]`; `a_t` / `b_t`: the stored matrix is the transpose (k×m / n×k).
#[allow(clippy::too_many_arguments)]
pub(crate) fn mm_f32(m: usize, n: usize, k: usize, c: &mut [f32], accumulate: bool, a: &[f32], a_t: bool, b: &[f32], b_t: bool) {
    assert!(c.len() >= m * n && a.len() >= m * k && b.len() >= k * n);
    let (a_rs, a_cs) = if a_t { (1, m as isize) } else { (k as isize, 1) };
    let (b_rs, b_cs) = if b_t { (1, k as isize) } else { (n as isize, 1) };
    // SAFETY: the asserts above bound every index gemm forms from these shapes and strides; the
    // three buffers are distinct borrows.
    unsafe {
        gemm(m, n, k, c.as_mut_ptr(), 1, n as isize, accumulate, a.as_ptr(), a_cs, a_rs, b.as_ptr(), b_cs, b_rs, 1.0, 1.0, false, false, false, Parallelism::None);
    }
}

impl FlatMlp {
    fn layers(&self) -> impl Iterator<Item = (usize, usize, usize)> + '_ {
        // (in, out, offset of the weight)
        self.dims.windows(2).scan(0, |off, w| {
            let at = *off;
            *off += w[0] * w[1] + w[1];
            Some((w[0], w[1], at))
        })
    }

    fn forward(&self, x: Vec<f32>, n: usize) -> Tape {
        let last = self.dims.len() - 2;
        let mut inputs = Vec::with_capacity(self.dims.len() - 1);
        let mut h = x;
        for (l, (i, o, at)) in self.layers().enumerate() {
            let (w, b) = (&self.params[at..at + i * o], &self.params[at + i * o..at + i * o + o]);
            let mut z = Vec::with_capacity(n * o);
            for _ in 0..n {
                z.extend_from_slice(b);
            }
            mm_f32(n, o, i, &mut z, true, &h, false, w, false);
            if l < last {
                for v in &mut z {
                    *v = v.max(0.0);
                }
            }
            inputs.push(std::mem::replace(&mut h, z));
        }
        Tape { inputs, out: h }
    }

    /// Back-propagates `d` (the loss gradient at the linear output) through the tape; writes the
    /// parameter gradients into `grads` when given, and returns the gradient at the input when
    /// `input_grad` (else an empty vector).
    fn backward(&self, tape: &Tape, mut d: Vec<f32>, n: usize, mut grads: Option<&mut [f32]>, input_grad: bool) -> Vec<f32> {
        let layers: Vec<_> = self.layers().collect();
        for (l, &(i, o, at)) in layers.iter().enumerate().rev() {
            let input = &tape.inputs[l];
            if let Some(g) = grads.as_deref_mut() {
                mm_f32(i, o, n, &mut g[at..at + i * o], false, input, true, &d, false);
                let gb = &mut g[at + i * o..at + i * o + o];
                gb.copy_from_slice(&d[..o]);
                for row in d[o..].chunks_exact(o) {
                    for (g, v) in gb.iter_mut().zip(row) {
                        *g += v;
                    }
                }
            }
            if l == 0 && !input_grad {
                return Vec::new();
            }
            let mut d_in = vec![0.0; n * i];
            mm_f32(n, i, o, &mut d_in, false, &d, false, &self.params[at..at + i * o], true);
            if l > 0 {
                // The input was a ReLU's output: no gradient where it was clipped.
                for (d, &x) in d_in.iter_mut().zip(input) {
                    *d = if x > 0.0 { *d } else { 0.0 };
                }
            }
            d = d_in;
        }
        d
    }
}

/// Collects a module's float parameters in visiting order.
struct Gather(Vec<f32>);

impl ModuleVisitor for Gather {
    fn visit_float<const D: usize>(&mut self, param: &Param<Tensor<D>>) {
        self.0.extend(param.val().without_autodiff().into_data().try_to_vec::<f32>().expect("f32 parameters"));
    }
}

/// Replaces a module's float parameters, in visiting order, by consecutive slices of `values`.
struct Scatter<'a> {
    values: &'a [f32],
    at: usize,
}

impl ModuleMapper for Scatter<'_> {
    fn map_float<const D: usize>(&mut self, param: Param<Tensor<D>>) -> Param<Tensor<D>> {
        let values = self.values;
        let at = &mut self.at;
        param.map(|t| {
            let (shape, device, grad) = (t.shape(), t.device(), t.is_require_grad());
            let n = shape.num_elements();
            let data = TensorData::new(values[*at..*at + n].to_vec(), shape);
            *at += n;
            Tensor::<D>::from_data(data, &device).set_require_grad(grad)
        })
    }
}

fn gather<M: Module>(m: &M) -> Vec<f32> {
    let mut g = Gather(Vec::new());
    m.visit(&mut g);
    g.0
}

fn scatter<M: Module>(m: M, values: &[f32]) -> M {
    let mut s = Scatter { values, at: 0 };
    let m = m.map(&mut s);
    assert_eq!(s.at, values.len(), "flat parameters match the module");
    m
}

impl FlatMlp {
    fn new(dims: Vec<usize>, params: Vec<f32>) -> Self {
        let want: usize = dims.windows(2).map(|w| w[0] * w[1] + w[1]).sum();
        assert_eq!(params.len(), want, "an MLP {dims:?} has {want} parameters (weight, bias per layer)");
        Self { dims, params }
    }
}

pub(crate) fn actor_from(actor: &Actor, dims: Vec<usize>) -> FlatMlp {
    FlatMlp::new(dims, gather(actor))
}

pub(crate) fn critic_from(critic: &Critic, dims: Vec<usize>) -> (FlatMlp, FlatMlp) {
    (FlatMlp::new(dims.clone(), gather(&critic.q1)), FlatMlp::new(dims, gather(&critic.q2)))
}

pub(crate) fn actor_into(actor: Actor, flat: &FlatMlp) -> Actor {
    scatter(actor, &flat.params)
}

pub(crate) fn critic_into(critic: Critic, q1: &FlatMlp, q2: &FlatMlp) -> Critic {
    Critic { q1: scatter(critic.q1, &q1.params), q2: scatter(critic.q2, &q2.params) }
}

/// burn's Adam (β 0.9 / 0.999): θ −= lr · m̂-corrected / (√v + ε·√(1 − β2ᵗ)).
#[derive(Clone, Debug, serde::Serialize, serde::Deserialize)]
pub(crate) struct Adam {
    m: Vec<f32>,
    v: Vec<f32>,
    time: i32,
}

impl Adam {
    pub(crate) fn new(n: usize) -> Self {
        Self { m: vec![0.0; n], v: vec![0.0; n], time: 0 }
    }

    /// One step over `parts` (parameters and their gradients, in the order the moments keep).
    fn step(&mut self, parts: &mut [(&mut [f32], &[f32])], lr: f32, epsilon: f32) {
        let (b1, b2) = (0.9f32, 0.999f32);
        self.time += 1;
        let bc2_sqrt = (1.0 - b2.powi(self.time)).sqrt();
        let factor = bc2_sqrt / (1.0 - b1.powi(self.time));
        let eps = epsilon * bc2_sqrt;
        let first = self.time == 1;
        // Part by part over plain slices, so that the loop vectorizes (the same operations in the
        // same order per element: the same bits as an element-at-a-time loop).
        let mut at = 0;
        for (p, g) in parts.iter_mut() {
            let len = p.len();
            let (m, v) = (&mut self.m[at..at + len], &mut self.v[at..at + len]);
            at += len;
            let all = p.iter_mut().zip(&g[..len]).zip(m.iter_mut()).zip(v.iter_mut());
            if first {
                // burn starts the moments at (1 − β)·g rather than blending into zeros.
                for (((p, &g), m), v) in all {
                    *m = g * (1.0 - b1);
                    *v = g * g * (1.0 - b2);
                    *p -= (*m * factor / (v.sqrt() + eps)) * lr;
                }
            } else {
                for (((p, &g), m), v) in all {
                    *m = *m * b1 + g * (1.0 - b1);
                    *v = *v * b2 + g * g * (1.0 - b2);
                    *p -= (*m * factor / (v.sqrt() + eps)) * lr;
                }
            }
        }
        assert_eq!(at, self.m.len(), "the parts cover the moments");
    }
}

/// Every network of a TD3 agent, flat, and the two optimizers.
#[derive(Clone, Debug)]
pub(crate) struct FusedNets {
    pub(crate) actor: FlatMlp,
    pub(crate) q1: FlatMlp,
    pub(crate) q2: FlatMlp,
    pub(crate) actor_target: FlatMlp,
    pub(crate) q1_target: FlatMlp,
    pub(crate) q2_target: FlatMlp,
    pub(crate) actor_adam: Adam,
    pub(crate) critic_adam: Adam,
}

/// One half-batch's view: rows of obs, act, rew, next_obs, done and the smoothing noise.
struct Rows<'a> {
    n: usize,
    obs: &'a [f32],
    act: &'a [f32],
    rew: &'a [f32],
    next_obs: &'a [f32],
    done: &'a [f32],
    noise: &'a [f32],
}

/// `[obs | act]` row by row.
fn concat(obs: &[f32], act: &[f32], n: usize) -> Vec<f32> {
    let (o, a) = (obs.len() / n, act.len() / n);
    let mut x = Vec::with_capacity(n * (o + a));
    for (ro, ra) in obs.chunks_exact(o).zip(act.chunks_exact(a)) {
        x.extend_from_slice(ro);
        x.extend_from_slice(ra);
    }
    x
}

/// What one half-batch contributes to a critic step: the gradients of q1 and q2 over its rows
/// (the other half's are added after), Σ(q1 − y)², Σ(q2 − y)² and Σ q1.
struct CriticPart {
    g1: Vec<f32>,
    g2: Vec<f32>,
    sq1: f64,
    sq2: f64,
    q_sum: f64,
}

pub(crate) struct Hyper {
    pub gamma: f32,
    pub noise_clip: f32,
    pub batch: usize,
}

impl FusedNets {
    fn critic_part(&self, r: &Rows, h: &Hyper) -> CriticPart {
        let n = r.n;
        // The TD target: smoothed target action, the smaller target critic.
        let mut next_act = self.actor_target.forward(r.next_obs.to_vec(), n).out;
        for (a, &e) in next_act.iter_mut().zip(r.noise) {
            *a = (a.tanh() + e.clamp(-h.noise_clip, h.noise_clip)).clamp(-1.0, 1.0);
        }
        let xt = concat(r.next_obs, &next_act, n);
        let (t1, t2) = (self.q1_target.forward(xt.clone(), n).out, self.q2_target.forward(xt, n).out);
        let y: Vec<f32> = (0..n).map(|i| r.rew[i] + (1.0 - r.done[i]) * t1[i].min(t2[i]) * h.gamma).collect();
        // Both critics regress on it: loss = mean (q1 − y)² + mean (q2 − y)² over the whole batch.
        let x = concat(r.obs, r.act, n);
        let (tape1, tape2) = (self.q1.forward(x.clone(), n), self.q2.forward(x, n));
        let scale = 2.0 / h.batch as f32;
        let (mut sq1, mut sq2, mut q_sum) = (0.0, 0.0, 0.0);
        let d1: Vec<f32> = tape1.out.iter().zip(&y).map(|(q, y)| (q - y) * scale).collect();
        let d2: Vec<f32> = tape2.out.iter().zip(&y).map(|(q, y)| (q - y) * scale).collect();
        for i in 0..n {
            sq1 += f64::from((tape1.out[i] - y[i]).powi(2));
            sq2 += f64::from((tape2.out[i] - y[i]).powi(2));
            q_sum += f64::from(tape1.out[i]);
        }
        let mut g1 = vec![0.0; self.q1.params.len()];
        let mut g2 = vec![0.0; self.q2.params.len()];
        self.q1.backward(&tape1, d1, n, Some(&mut g1), false);
        self.q2.backward(&tape2, d2, n, Some(&mut g2), false);
        CriticPart { g1, g2, sq1, sq2, q_sum }
    }

    /// The actor's gradient of −mean Q1(s, π(s)) over its rows, and Σ Q1.
    fn actor_part(&self, obs: &[f32], n: usize, batch: usize) -> (Vec<f32>, f64) {
        let obs_dim = obs.len() / n;
        let tape_a = self.actor.forward(obs.to_vec(), n);
        let a: Vec<f32> = tape_a.out.iter().map(|z| z.tanh()).collect();
        let tape_q = self.q1.forward(concat(obs, &a, n), n);
        let q_sum: f64 = tape_q.out.iter().map(|&q| f64::from(q)).sum();
        let dq = vec![-1.0 / batch as f32; n];
        // Through the critic to its input only (the critic is not trained here).
        let dx = self.q1.backward(&tape_q, dq, n, None, true);
        let act_dim = a.len() / n;
        let mut d_pre = Vec::with_capacity(n * act_dim);
        for (row, a) in dx.chunks_exact(obs_dim + act_dim).zip(a.chunks_exact(act_dim)) {
            d_pre.extend(row[obs_dim..].iter().zip(a).map(|(d, a)| d * (1.0 - a * a)));
        }
        let mut g = vec![0.0; self.actor.params.len()];
        self.actor.backward(&tape_a, d_pre, n, Some(&mut g), false);
        (g, q_sum)
    }
}

/// The batch split in two fixed halves (rows `0..n/2` and the rest).
fn halves<'a>(b: &'a crate::Batch, noise: &'a [f32], obs_dim: usize, act_dim: usize) -> [Rows<'a>; 2] {
    let n = b.len;
    let k = n / 2;
    let rows = |r: std::ops::Range<usize>| Rows {
        n: r.len(),
        obs: &b.obs[r.start * obs_dim..r.end * obs_dim],
        act: &b.act[r.start * act_dim..r.end * act_dim],
        rew: &b.rew[r.clone()],
        next_obs: &b.next_obs[r.start * obs_dim..r.end * obs_dim],
        done: &b.done[r.clone()],
        noise: &noise[r.start * act_dim..r.end * act_dim],
    };
    [rows(0..k), rows(k..n)]
}

/// Runs `f` on both halves, the second on another thread when `parallel`.
fn both<T: Send>(parallel: bool, f: impl Fn(usize) -> T + Sync) -> [T; 2] {
    if parallel {
        std::thread::scope(|s| {
            let other = s.spawn(|| f(1));
            let first = f(0);
            [first, other.join().expect("the update's second thread panicked")]
        })
    } else {
        [f(0), f(1)]
    }
}

fn sum_into(a: &mut [f32], b: &[f32]) {
    a.iter_mut().zip(b).for_each(|(a, b)| *a += b);
}

fn polyak(target: &mut FlatMlp, online: &FlatMlp, tau: f32) {
    for (t, o) in target.params.iter_mut().zip(&online.params) {
        *t = *t * (1.0 - tau) + *o * tau;
    }
}

/// One fused update: the critic step, and when `actor_step` the actor step and the Polyak
/// updates. Returns (critic loss, mean Q1, actor loss).
#[allow(clippy::too_many_arguments)]
pub(crate) fn update(nets: &mut FusedNets, b: &crate::Batch, noise: &[f32], obs_dim: usize, act_dim: usize, h: &Hyper, lrs: (f32, f32), epsilon: f32, tau: f32, actor_step: bool, parallel: bool) -> (f32, f32, Option<f32>) {
    let n = b.len;
    let parallel = parallel && n >= 2;
    let rows = halves(b, noise, obs_dim, act_dim);
    let [mut a, p] = both(parallel, |i| nets.critic_part(&rows[i], h));
    sum_into(&mut a.g1, &p.g1);
    sum_into(&mut a.g2, &p.g2);
    let critic_loss = ((a.sq1 + p.sq1) / n as f64 + (a.sq2 + p.sq2) / n as f64) as f32;
    let q_mean = ((a.q_sum + p.q_sum) / n as f64) as f32;
    // One Adam over both critics (burn's: one optimizer for the Critic module).
    nets.critic_adam.step(&mut [(&mut nets.q1.params, &a.g1), (&mut nets.q2.params, &a.g2)], lrs.1, epsilon);

    let mut actor_loss = None;
    if actor_step {
        let [(mut g, s0), (g1, s1)] = both(parallel, |i| nets.actor_part(rows[i].obs, rows[i].n, n));
        sum_into(&mut g, &g1);
        actor_loss = Some(-((s0 + s1) / n as f64) as f32);
        nets.actor_adam.step(&mut [(&mut nets.actor.params, &g)], lrs.0, epsilon);
        polyak(&mut nets.actor_target, &nets.actor, tau);
        polyak(&mut nets.q1_target, &nets.q1, tau);
        polyak(&mut nets.q2_target, &nets.q2, tau);
    }
    (critic_loss, q_mean, actor_loss)
}

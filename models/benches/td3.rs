//! TD3 update throughput and batch-1 policy latency on burn's Flex CPU backend, as a table.
//!
//!     cargo bench -p quaid-models --bench td3
//!
//! Workload (as in the PyTorch reference measurement): obs 80 (48 observation + 32 GRU hidden), act 8, actor and
//! each critic 256×256, batch 256; one update = critic step, and every 2nd one the actor step and
//! the Polyak updates. Host batches are uploaded each update. Median of 3 runs of 200 updates.
//! The update paths side by side: burn's (the reference) and the fused one on 1 and on 2 cores.
//! The PyTorch figures are the reference measurements on this machine kind (torch 2.15 CPU).

use std::time::Instant;

/// The `quaid` binary's allocator (see learner/lab/src/main.rs).
#[global_allocator]
static ALLOCATOR: mimalloc::MiMalloc = mimalloc::MiMalloc;

use quaid_models::burn::prelude::*;
use quaid_models::{Batch, EncoderConfig, Td3, Td3Config, UpdatePath};

const OBS: usize = 80;
const ACT: usize = 8;

fn batch(n: usize, salt: usize) -> Batch {
    let f = |k: usize| (0..k).map(|i| (((i + salt * 7919) as f32) * 0.618).sin()).collect::<Vec<f32>>();
    Batch { len: n, obs: f(n * OBS), act: f(n * ACT), rew: f(n), next_obs: f(n * OBS), done: vec![0.0; n] }
}

fn median(mut v: Vec<f64>) -> f64 {
    v.sort_by(|a, b| a.total_cmp(b));
    v[v.len() / 2]
}

fn td3(device: &Device, hidden: usize, batch_size: usize, (update, threads): (UpdatePath, usize)) -> Td3 {
    Td3::new(Td3Config { hidden: vec![hidden, hidden], batch_size, update, threads, ..Td3Config::default() }, OBS, ACT, 0, device)
}

/// Updates/s of each path, measured in turn (A B C A B C …) so that all see the same machine.
fn updates_per_s(device: &Device, hidden: usize, batch_size: usize, paths: &[(UpdatePath, usize)]) -> Vec<f64> {
    let pool: Vec<Batch> = (0..8).map(|s| batch(batch_size, s)).collect();
    let mut agents: Vec<Td3> = paths.iter().map(|&p| td3(device, hidden, batch_size, p)).collect();
    for agent in &mut agents {
        for i in 0..20 {
            agent.update(&pool[i % 8]);
        }
    }
    let mut runs = vec![Vec::new(); paths.len()];
    for _ in 0..3 {
        for (agent, runs) in agents.iter_mut().zip(&mut runs) {
            let t = Instant::now();
            for i in 0..200 {
                agent.update(&pool[i % 8]);
            }
            runs.push(200.0 / t.elapsed().as_secs_f64());
        }
    }
    runs.into_iter().map(median).collect()
}

fn calls_per_s(mut f: impl FnMut()) -> f64 {
    for _ in 0..200 {
        f();
    }
    let runs = (0..3)
        .map(|_| {
            let t = Instant::now();
            let mut n = 0;
            while t.elapsed().as_secs_f64() < 0.5 {
                for _ in 0..64 {
                    f();
                }
                n += 64;
            }
            n as f64 / t.elapsed().as_secs_f64()
        })
        .collect();
    median(runs)
}

fn main() {
    let backends = [("flex", Device::flex())];
    let x86v4 = if cfg!(feature = "x86-v4") { "+x86-v4" } else { "" };
    let paths = [(UpdatePath::Burn, 1), (UpdatePath::Fused, 1), (UpdatePath::Fused, 2)];
    let names = ["burn autodiff + optimizer, 1 core (the reference)", "fused, 1 core", "fused, 2 cores (the default)"];
    println!("TD3 update (obs {OBS}, act {ACT}), updates/s, median of 3×200, the paths interleaved; PyTorch 2.15: 219/s on 2 threads, 165/s on 1 (reference measurements)");
    println!("| backend | update | 256×256, batch 256 | ratio to burn | ratio to PyTorch 2 threads | 128×128, batch 256 | ratio to burn |");
    println!("|---|---|---|---|---|---|---|");
    for (name, device) in &backends {
        let big = updates_per_s(device, 256, 256, &paths);
        let small = updates_per_s(device, 128, 256, &paths);
        let label = if *name == "flex" { format!("{name}{x86v4}") } else { name.to_string() };
        for (i, path) in names.iter().enumerate() {
            println!("| {label} | {path} | {:.0} | {:.2}× | {:.2}× | {:.0} | {:.2}× |", big[i], big[i] / big[0], big[i] / 219.0, small[i], small[i] / small[0]);
        }
    }
    println!();
    println!("Batch-1 calls/s (acting in the control loop)");
    println!("| backend | GRU step (14 → 32) | actor 256×256 (46 → 8) |");
    println!("|---|---|---|");
    for (name, device) in &backends {
        let enc = EncoderConfig { hidden: 32 }.init(14, 0, device);
        let obs = vec![0.1f32; 14];
        let mut h = enc.reset();
        let gru = calls_per_s(|| h = enc.step(&obs, &h));
        let td3 = Td3::new(Td3Config { hidden: vec![256, 256], ..Td3Config::default() }, 46, ACT, 0, device);
        let state = vec![0.1f32; 46];
        let mut sink = 0.0;
        let actor = calls_per_s(|| sink += td3.act(&state)[0]);
        std::hint::black_box(sink);
        println!("| {name} | {gru:.0} | {actor:.0} |");
    }
}

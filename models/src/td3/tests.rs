//! The TD3 update's tests: the target and its smoothing, the delayed actor, Polyak averaging,
//! determinism, the fused update against burn's, and checkpoints that round-trip.

use super::*;
use crate::polyak::{any_grad, flat_params};

const OBS: usize = 6;
const ACT: usize = 2;

fn small() -> Td3Config {
    Td3Config { hidden: vec![32, 32], batch_size: 16, update: UpdatePath::Burn, ..Td3Config::default() }
}

fn batch(n: usize, salt: f32) -> Batch {
    let f = |k: usize, d: usize| (0..k * d).map(|i| ((i as f32 + salt) * 0.731).sin()).collect::<Vec<f32>>();
    Batch { len: n, obs: f(n, OBS), act: f(n, ACT), rew: f(n, 1), next_obs: f(n, OBS).iter().map(|v| v * 0.5).collect(), done: (0..n).map(|i| (i % 7 == 0) as u8 as f32).collect() }
}

fn t(v: &[f32], rows: usize) -> Tensor<2> {
    matrix(v.to_vec(), rows, v.len() / rows, &Device::flex())
}

#[test]
fn smoothing_noise_is_clipped_and_the_action_stays_in_range() {
    let a = t(&[0.0, 0.9, -0.9, 0.2], 1);
    let noise = t(&[3.0, 0.3, -0.3, -0.1], 1);
    let s = host(smoothed_action(a, noise, 0.5));
    assert_eq!(s, vec![0.5, 1.0, -1.0, 0.1]);
}

#[test]
fn the_target_takes_the_smaller_twin_and_stops_at_terminals() {
    let y = host(td_target(t(&[1.0, 1.0, 0.0], 3), t(&[0.0, 1.0, 0.0], 3), t(&[2.0, 5.0, -1.0], 3), t(&[3.0, 4.0, -2.0], 3), 0.5));
    assert_eq!(y, vec![1.0 + 0.5 * 2.0, 1.0, 0.5 * -2.0]);
}

#[test]
fn the_actor_and_the_targets_move_only_every_policy_delay_updates() {
    let mut td3 = Td3::new(Td3Config { policy_delay: 3, ..small() }, OBS, ACT, 1, &Device::flex());
    for k in 0..7u64 {
        let (actor, critic, at, ct) = (flat_params(&td3.actor()), flat_params(&td3.critic()), flat_params(&td3.actor_target()), flat_params(&td3.critic_target()));
        let stats = td3.update(&batch(16, k as f32));
        let delayed = k % 3 == 0;
        assert_ne!(critic, flat_params(&td3.critic()), "update {k}: the critic learns every update");
        assert_eq!(delayed, actor != flat_params(&td3.actor()), "update {k}: the actor learns every 3rd update only");
        assert_eq!(delayed, at != flat_params(&td3.actor_target()), "update {k}: actor target");
        assert_eq!(delayed, ct != flat_params(&td3.critic_target()), "update {k}: critic target");
        assert_eq!(delayed, stats.actor_loss.is_some());
        assert!(stats.critic_loss.is_finite());
    }
}

#[test]
fn polyak_blends_by_tau_and_targets_never_get_gradients() {
    let tau = 0.25;
    let mut td3 = Td3::new(Td3Config { tau, ..small() }, OBS, ACT, 2, &Device::flex());
    let (before, online_before) = (flat_params(&td3.critic_target()), flat_params(&td3.critic()));
    assert_eq!(before, online_before, "targets start as copies");
    td3.update(&batch(16, 0.0));
    let (after, online) = (flat_params(&td3.critic_target()), flat_params(&td3.critic()));
    for ((b, a), o) in before.iter().zip(&after).zip(&online) {
        let want = (1.0 - tau as f32) * b + tau as f32 * o;
        assert!((a - want).abs() < 1e-6, "target {a} != (1-τ)·{b} + τ·{o}");
    }
    assert!(!any_grad(&td3.actor_target()) && !any_grad(&td3.critic_target()), "targets are plain modules");
    assert!(!any_grad(&td3.policy()), "the acting policy is plain");
    assert!(any_grad(&td3.actor()) && any_grad(&td3.critic()), "online networks train");
}

#[test]
fn same_seed_same_updates() {
    let run = |seed| {
        let mut td3 = Td3::new(small(), OBS, ACT, seed, &Device::flex());
        let losses: Vec<f32> = (0..5).map(|k| td3.update(&batch(16, k as f32)).critic_loss).collect();
        (losses, td3.act(&[0.1; OBS]))
    };
    assert_eq!(run(5), run(5));
    assert_ne!(run(5).1, run(6).1);
}

fn max_diff(a: &[f32], b: &[f32]) -> f32 {
    assert_eq!(a.len(), b.len());
    a.iter().zip(b).map(|(x, y)| (x - y).abs()).fold(0.0, f32::max)
}

#[test]
fn the_fused_update_computes_what_the_burn_update_does() {
    // A fixed batch, 4 updates (two with the actor step), every network compared. Adam's ε is
    // raised from 1e-8: with it, a gradient that rounds to ±1e-9 on either path moves its
    // weight by ±lr, which is the optimizer's arithmetic, not the update's.
    for path in [2, 1] {
        let config = Td3Config { hidden: vec![64, 48], batch_size: 64, adam_epsilon: 1e-4, update: UpdatePath::Burn, ..Td3Config::default() };
        let mut reference = Td3::new(config.clone(), OBS, ACT, 9, &Device::flex());
        let mut fused = Td3::new(Td3Config { update: UpdatePath::Fused, threads: path, ..config }, OBS, ACT, 9, &Device::flex());
        assert_eq!(flat_params(&reference.critic()), flat_params(&fused.critic()), "{path:?}: the same networks to start with");
        for k in 0..4 {
            let b = batch(64, k as f32);
            let (r, f) = (reference.update(&b), fused.update(&b));
            assert!((r.critic_loss - f.critic_loss).abs() <= 1e-5 * r.critic_loss.abs().max(1.0), "{path:?} update {k}: critic loss {r:?} vs {f:?}");
            assert!((r.q_mean - f.q_mean).abs() <= 1e-5, "{path:?} update {k}: {r:?} vs {f:?}");
            assert_eq!(r.actor_loss.is_some(), f.actor_loss.is_some());
            if let (Some(a), Some(b)) = (r.actor_loss, f.actor_loss) {
                assert!((a - b).abs() <= 1e-5, "{path:?} update {k}: actor loss {a} vs {b}");
            }
            for (name, x, y) in [
                ("actor", flat_params(&reference.actor()), flat_params(&fused.actor())),
                ("critic", flat_params(&reference.critic()), flat_params(&fused.critic())),
                ("actor target", flat_params(&reference.actor_target()), flat_params(&fused.actor_target())),
                ("critic target", flat_params(&reference.critic_target()), flat_params(&fused.critic_target())),
            ] {
                let d = max_diff(&x, &y);
                assert!(d <= 1e-5, "{path:?} update {k}: {name} differs by {d:e}");
            }
            assert!(max_diff(&reference.act(&[0.2; OBS]), &fused.act(&[0.2; OBS])) <= 1e-5);
        }
    }
}

#[test]
fn the_fused_update_repeats_exactly_and_saves_like_burns() {
    let config = Td3Config { update: UpdatePath::Fused, ..small() };
    let run = || {
        let mut td3 = Td3::new(config.clone(), OBS, ACT, 5, &Device::flex());
        let losses: Vec<f32> = (0..6).map(|k| td3.update(&batch(16, k as f32)).critic_loss).collect();
        (losses, flat_params(&td3.critic()), td3)
    };
    let (a, b) = (run(), run());
    assert_eq!((&a.0, &a.1), (&b.0, &b.1), "bit for bit");
    let dir = std::env::temp_dir().join(format!("quaid-fused-{}", std::process::id()));
    std::fs::create_dir_all(&dir).unwrap();
    a.2.save(&dir).unwrap();
    let mut loaded = Td3::new(config.clone(), OBS, ACT, 77, &Device::flex());
    loaded.load(&dir).unwrap();
    assert_eq!(flat_params(&loaded.critic_target()), flat_params(&a.2.critic_target()));
    assert_eq!(loaded.act(&[0.3; OBS]), a.2.act(&[0.3; OBS]));
    std::fs::remove_dir_all(dir).ok();
}

#[test]
fn a_checkpoint_round_trips() {
    let dir = std::env::temp_dir().join(format!("quaid-td3-{}", std::process::id()));
    std::fs::create_dir_all(&dir).unwrap();
    let mut a = Td3::new(small(), OBS, ACT, 3, &Device::flex());
    a.update(&batch(16, 1.0));
    a.save(&dir).unwrap();
    let mut b = Td3::new(small(), OBS, ACT, 4, &Device::flex());
    b.load(&dir).unwrap();
    assert_eq!(a.act(&[0.3; OBS]), b.act(&[0.3; OBS]));
    assert_eq!(flat_params(&a.critic_target()), flat_params(&b.critic_target()));
    let err = b.load(&dir.join("missing")).unwrap_err().to_string();
    assert!(err.contains("missing") && err.contains("actor.bpk"), "{err}");
    std::fs::remove_dir_all(dir).ok();
}

#[test]
fn a_saved_training_goes_on_exactly_as_the_one_it_was_saved_from() {
    for update in [UpdatePath::Burn, UpdatePath::Fused] {
        let config = Td3Config { update, ..small() };
        let dir = std::env::temp_dir().join(format!("quaid-td3-training-{update:?}-{}", std::process::id()));
        std::fs::create_dir_all(&dir).unwrap();
        let mut a = Td3::new(config.clone(), OBS, ACT, 3, &Device::flex());
        for k in 0..5 {
            a.update(&batch(16, k as f32));
        }
        a.save_training(&dir).unwrap();
        // Another seed: everything that matters comes from the files.
        let mut b = Td3::new(config.clone(), OBS, ACT, 4, &Device::flex());
        b.load_training(&dir).unwrap();
        assert_eq!(b.updates(), 5);
        for k in 5..11 {
            let (sa, sb) = (a.update(&batch(16, k as f32)), b.update(&batch(16, k as f32)));
            assert_eq!(sa, sb, "{update:?}: update {k}");
        }
        for (what, x, y) in [
            ("actor", flat_params(&a.actor()), flat_params(&b.actor())),
            ("critic", flat_params(&a.critic()), flat_params(&b.critic())),
            ("actor target", flat_params(&a.actor_target()), flat_params(&b.actor_target())),
            ("critic target", flat_params(&a.critic_target()), flat_params(&b.critic_target())),
        ] {
            assert_eq!(x, y, "{update:?}: the {what} differs after resuming");
        }
        // Saved by the other update path: refused by name.
        let other = Td3Config { update: if update == UpdatePath::Burn { UpdatePath::Fused } else { UpdatePath::Burn }, ..small() };
        let err = Td3::new(other, OBS, ACT, 3, &Device::flex()).load_training(&dir).unwrap_err().to_string();
        assert!(err.contains("another update path"), "{err}");
        std::fs::remove_dir_all(dir).ok();
    }
}

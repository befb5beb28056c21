//! The trainer learns: R-TD3 on a small known task (a point mass that must reach the origin,
//! `quaid_tests::train::Reach`), in one loop and then as two robot loops feeding one learner
//! service.

use std::time::Duration;

use quaid_learner::env::{EpisodeKind, Environment};
use quaid_learner::{TrainOptions, train};
use quaid_tests::train::{Reach, SMALL, config, out_dir};

#[test]
fn r_td3_learns_to_reach_a_point() {
    let config = config(SMALL);
    let out = out_dir("reach");
    let mut env = Reach { x: [0.0; 2], rng: 0x1234_5678 };
    let summary = train(&config, &mut env, &out, &TrainOptions { steps: Some(3000), ..Default::default() }).unwrap();
    let first = std::fs::read_to_string(out.join("tests.csv")).unwrap();
    let returns: Vec<f64> = first.lines().skip(1).map(|l| l.split(',').nth(1).unwrap().parse().unwrap()).collect();
    let best = summary.best.unwrap().mean_return;
    // A policy that has not learned drifts or stands: about −20 or worse.
    assert!(best > -5.0, "R-TD3 did not learn the reaching task in 3000 steps: best test return {best:.2}, test returns {returns:?}");
    assert!(summary.updates > 2000, "{} updates", summary.updates);
    // `quaid eval`'s path: the saved best policy (actor + frozen encoder), loaded into fresh
    // networks, scores what its test round scored (this task's test starts are fixed).
    let mut fresh = Reach { x: [0.0; 2], rng: 99 };
    let offsets = &config.run.test_heading_offsets_deg;
    let eval = quaid_learner::evaluate(&config, &mut fresh, &out.join("checkpoints/best"), offsets, 2).unwrap();
    assert!((eval.mean.mean_return - best).abs() < 1e-4, "evaluated {} vs best test {best}", eval.mean.mean_return);
    assert_eq!(eval.rounds.len(), 2);
    // The selection at the end: each of the best 5 test rounds' checkpoints tested again over
    // 10 rounds. Here a test scores what its round scored, so the best round is selected.
    let rounds = returns.len();
    let mut top = returns.clone();
    top.sort_by(|a, b| b.total_cmp(a));
    let table = std::fs::read_to_string(out.join("selection.csv")).unwrap();
    let rows: Vec<Vec<f64>> = table.lines().skip(1).map(|l| l.split(',').map(|x| x.parse().unwrap()).collect()).collect();
    assert_eq!(rows.len(), rounds.min(5), "{table}");
    let mut tested: Vec<f64> = rows.iter().map(|r| r[1]).collect();
    tested.sort_by(|a, b| b.total_cmp(a));
    for (t, r) in tested.iter().zip(&top) {
        assert!((t - r).abs() < 1e-4, "the candidates are not the best test rounds: {table} vs {returns:?}");
    }
    for r in &rows {
        assert!((r[1] - r[3]).abs() < 1e-4, "a candidate scored otherwise on its re-test: {table}");
    }
    let selected = summary.selected.expect("a selection");
    assert_eq!(rows.iter().filter(|r| r[2] == 1.0).count(), 1, "{table}");
    assert!((selected.mean_return - best).abs() < 1e-4, "selected {} vs best {best}", selected.mean_return);
    let meta: serde_json::Value = serde_json::from_str(&std::fs::read_to_string(out.join("checkpoints/selected/meta.json")).unwrap()).unwrap();
    assert_eq!(meta["step"].as_u64(), Some(selected.after_step));
    let again = quaid_learner::evaluate(&config, &mut Reach { x: [0.0; 2], rng: 7 }, &out.join("checkpoints/selected"), offsets, 1).unwrap();
    assert!((again.mean.mean_return - best).abs() < 1e-4, "checkpoints/selected is not the selected policy");
    std::fs::remove_dir_all(out).ok();
}

#[test]
fn two_robot_loops_feed_one_learner_service_and_both_follow_its_policy() {
    use quaid_learner::LearnerService;
    use quaid_learner::replay::Replay;
    use quaid_models::Td3;
    let mut config = config(SMALL);
    config.run.warmup_steps = 300;
    let device = quaid_models::burn::prelude::Device::flex();
    let td3 = Td3::new(config.td3.clone(), 2, 2, 7, &device);
    let mut service = LearnerService::start(td3, Replay::new(10_000, 2, 2), 7, Box::new(std::io::sink()), config.clone());
    // Each loop: its own "robot" (the reaching task), sender and policy view; explores with
    // uniform actions for its share of the warm-up, then the newest policy plus noise.
    let loops: Vec<_> = (0..2u64)
        .map(|k| {
            let (sender, mut policy) = (service.sender(), service.snapshots());
            std::thread::spawn(move || {
                let mut env = Reach { x: [0.0; 2], rng: 0x9e37_79b9 + k };
                let mut versions = Vec::new();
                for step in 0..1500 {
                    if step % 30 == 0 {
                        env.reset(EpisodeKind::Train { steps: step }).unwrap();
                    }
                    // Robots act in real time; this one would outrun the learner, so it waits for
                    // a policy about as fresh as a real-time loop would have.
                    let fresh = step.saturating_sub(150) / 4;
                    let waiting = std::time::Instant::now();
                    while policy.refresh() < fresh {
                        assert!(waiting.elapsed() < Duration::from_secs(120), "loop {k}: the learner stopped publishing");
                        std::thread::sleep(Duration::from_micros(500));
                    }
                    let s = env.x.to_vec();
                    let a: Vec<f32> = if step < 150 {
                        vec![env.rand(), env.rand()]
                    } else {
                        policy.act(&s).iter().map(|a| (a + 0.2 * env.rand()).clamp(-1.0, 1.0)).collect()
                    };
                    let st = env.step(&a).unwrap();
                    sender.send(&s, &a, st.reward, &st.obs, false).unwrap();
                    versions.push(policy.refresh());
                }
                versions
            })
        })
        .collect();
    let versions: Vec<Vec<u64>> = loops.into_iter().map(|h| h.join().unwrap()).collect();
    // Both loops saw the policy improve (a snapshot taken by one is still there for the other).
    for (k, v) in versions.iter().enumerate() {
        assert!(v.windows(2).all(|w| w[0] <= w[1]), "loop {k}: versions went back");
        assert!(*v.last().unwrap() > 100, "loop {k} saw only {} policy versions", v.last().unwrap());
    }
    // The policy learned from both loops' 3000 transitions reaches the point from the test starts.
    let mut policy = service.snapshots();
    let mut ret = 0.0;
    for offset in [0.0f64, 90.0, 180.0, 270.0] {
        let mut env = Reach { x: [0.0; 2], rng: 5 };
        let mut s = env.reset(EpisodeKind::Test { offset_rad: offset.to_radians() }).unwrap();
        for _ in 0..30 {
            let st = env.step(&policy.act(&s)).unwrap();
            ret += f64::from(st.reward) / 4.0;
            s = st.obs;
        }
    }
    eprintln!("service test: return {ret:.2}");
    let out = out_dir("service");
    service.save(&out.join("checkpoints/last"), &quaid_models::EncoderConfig { hidden: 0 }.init(2, 0, &device), 3000, None).unwrap();
    let updates = service.finish().unwrap();
    // (The loops waited for a fresh policy, not for every update owed: ≈ 700 were made.)
    assert!(updates > 500, "{updates} updates from 3000 transitions");
    assert!(ret > -8.0, "after 3000 transitions from two loops and {updates} updates the policy's test return is {ret:.2} (standing still: −24)");
    assert!(out.join("checkpoints/last/actor.bpk").is_file());
    std::fs::remove_dir_all(out).ok();
}

//! The trainer end to end: a real learning test on a small known task, and short runs on the twin
//! (outputs, checkpoints, determinism, both schedules).

use std::path::PathBuf;
use std::time::Duration;

use anyhow::Result;
use quaid_learner::env::{Agg, EpisodeKind, Environment, Step};
use quaid_learner::{RobotEnv, TrainConfig, TrainOptions, train};
use quaid_sim::device::Clock;
use quaid_robot::mqtt::{LinkConfig, LinkKind};
use quaid_tests::open_link;
use quaid_tests::DeviceThread;
use quaid_tests::broker::{Broker, password};

/// A point mass on the plane that must reach the origin: x' = clip(x + 0.1·a), r = −|x'|.
/// The optimal return from the test starts (radius 0.8) is about −2.9; standing still gives −24.
struct Reach {
    x: [f32; 2],
    rng: u64,
}

impl Reach {
    fn rand(&mut self) -> f32 {
        self.rng ^= self.rng << 13;
        self.rng ^= self.rng >> 7;
        self.rng ^= self.rng << 17;
        (self.rng >> 40) as f32 / (1u64 << 24) as f32 * 2.0 - 1.0
    }
}

impl Environment for Reach {
    fn obs_dim(&self) -> usize {
        2
    }
    fn act_dim(&self) -> usize {
        2
    }
    fn metrics(&self) -> &'static [(&'static str, Agg)] {
        &[("distance", Agg::Mean)]
    }
    fn reset(&mut self, kind: EpisodeKind) -> Result<Vec<f32>> {
        self.x = match kind {
            EpisodeKind::Train { .. } => [self.rand(), self.rand()],
            EpisodeKind::Test { offset_rad } => [0.8 * offset_rad.cos() as f32, 0.8 * offset_rad.sin() as f32],
        };
        Ok(self.x.to_vec())
    }
    fn step(&mut self, a: &[f32]) -> Result<Step> {
        for (x, a) in self.x.iter_mut().zip(a) {
            *x = (*x + 0.1 * a).clamp(-1.0, 1.0);
        }
        let d = self.x[0].hypot(self.x[1]);
        Ok(Step { obs: self.x.to_vec(), reward: -d, terminal: false, truncated: false, metrics: vec![d as f64] })
    }
}

/// The reaching task, until the "robot" is lost after `fail_at` steps.
struct Failing {
    inner: Reach,
    steps: usize,
    fail_at: usize,
}

impl Environment for Failing {
    fn obs_dim(&self) -> usize {
        2
    }
    fn act_dim(&self) -> usize {
        2
    }
    fn metrics(&self) -> &'static [(&'static str, Agg)] {
        self.inner.metrics()
    }
    fn reset(&mut self, kind: EpisodeKind) -> Result<Vec<f32>> {
        self.inner.reset(kind)
    }
    fn step(&mut self, a: &[f32]) -> Result<Step> {
        self.steps += 1;
        if self.steps >= self.fail_at {
            return Err(quaid_learner::LearnerError::Link(quaid_robot::LinkError::Timeout(Duration::from_secs(1))).into());
        }
        self.inner.step(a)
    }
}

fn out_dir(name: &str) -> PathBuf {
    let dir = std::env::temp_dir().join(format!("quaid-test-{name}-{}", std::process::id()));
    std::fs::remove_dir_all(&dir).ok();
    dir
}

fn config(text: &str) -> TrainConfig {
    TrainConfig::from_toml_str(text, "<test>").unwrap()
}

const SMALL: &str = r#"
[run]
episodes = 100
episode_steps = 30
warmup_steps = 300
test_every = 20
test_heading_offsets_deg = [0.0, 90.0, 180.0, 270.0]
[encoder]
hidden = 8
[td3]
hidden = [64, 64]
batch_size = 64
actor_lr = 1e-3
critic_lr = 1e-3
"#;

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

const TWIN_SHORT: &str = r#"
[run]
episodes = 4
episode_steps = 50
warmup_steps = 100
test_every = 2
test_heading_offsets_deg = [0.0]
replay_capacity = 1000
[encoder]
hidden = 8
[td3]
hidden = [32, 32]
batch_size = 32
"#;

fn seeded_twin(config: &TrainConfig) -> quaid_sim::TwinConfig {
    quaid_lab::twin::twin_config(config).unwrap()
}

/// A run through the link that `config.link` picks (the in-process twin by default).
fn twin_run(config: &TrainConfig, name: &str) -> (PathBuf, quaid_learner::RunSummary) {
    let link = open_link(&config.link, seeded_twin(config)).unwrap();
    let mut env = RobotEnv::new(link, config, &quaid_lab::twin::robot_config(config).unwrap(), Duration::from_secs(2)).unwrap();
    let out = out_dir(name);
    // The learning curve drawn after each test round, as `quaid train` has it.
    let summary = train(config, &mut env, &out, &TrainOptions { draw_curve: Some(quaid_lab::plot::draw_curve), ..Default::default() }).unwrap();
    (out, summary)
}

#[test]
fn a_short_run_on_the_twin_writes_logs_and_checkpoints_and_repeats_exactly() {
    let config = config(TWIN_SHORT);
    let (a, summary) = twin_run(&config, "twin-a");
    assert_eq!(summary.steps, 200);
    assert_eq!(summary.updates, 101, "one update per step after the warm-up");
    let episodes = std::fs::read_to_string(a.join("episodes.csv")).unwrap();
    let header = episodes.lines().next().unwrap();
    assert_eq!(header, "kind,episode,start_step,steps,return,r_distance,r_yaw_change,r_yaw,r_roll,r_current,r_fall,distance_m,yaw_error_abs_rad,interventions,falls,stuck,exits,outages,heading_offset_deg");
    // Every step is learned from except the ones an intervention cut short (they end the episode).
    let train_rows: Vec<Vec<f64>> = episodes.lines().filter(|l| l.starts_with("train")).map(|l| l.split(',').skip(1).map(|x| x.parse().unwrap()).collect()).collect();
    // A fall is learned from (terminal, penalised); leaving the platform is not.
    let (steps, cut): (f64, f64) = train_rows.iter().fold((0.0, 0.0), |(s, c), r| (s + r[2], c + r[12] - (r[9] < 0.0) as u8 as f64));
    assert_eq!(steps - cut, 200.0, "{episodes}");
    assert!(train_rows.len() >= 4);
    assert_eq!(episodes.lines().filter(|l| l.starts_with("test")).count(), train_rows.len().div_ceil(2), "a test episode every 2 training episodes and at the end");
    // Each row's return is the sum of its named reward terms.
    for line in episodes.lines().skip(1) {
        let v: Vec<f64> = line.split(',').skip(4).map(|x| x.parse().unwrap()).collect();
        assert!((v[0] - v[1..7].iter().sum::<f64>()).abs() < 1e-3, "{line}");
    }
    let updates = std::fs::read_to_string(a.join("updates.csv")).unwrap();
    assert_eq!(updates.lines().count(), 102);
    for ck in ["best", "latest"] {
        for f in ["actor.bpk", "critic.bpk", "actor_target.bpk", "critic_target.bpk", "encoder.bpk", "meta.json"] {
            assert!(a.join("checkpoints").join(ck).join(f).is_file(), "checkpoints/{ck}/{f}");
        }
    }
    // Both test rounds' checkpoints are candidates; one of them is selected.
    let candidates: Vec<String> = std::fs::read_dir(a.join("checkpoints/candidates")).unwrap().map(|e| e.unwrap().file_name().into_string().unwrap()).collect();
    assert_eq!(candidates.len(), 2, "{candidates:?}");
    assert!(a.join("checkpoints/selected/actor.bpk").is_file());
    let selection = std::fs::read_to_string(a.join("selection.csv")).unwrap();
    assert_eq!(selection.lines().count(), 3, "{selection}");
    let mut saved = TrainConfig::load(&a.join("config.toml")).unwrap();
    saved.link.base_dir = config.link.base_dir.clone();
    assert_eq!(saved, config, "the resolved configuration is saved and loads back");
    // Same seed, same run.
    let (b, _) = twin_run(&config, "twin-b");
    assert_eq!(episodes, std::fs::read_to_string(b.join("episodes.csv")).unwrap());
    assert_eq!(updates, std::fs::read_to_string(b.join("updates.csv")).unwrap());
    assert_eq!(selection, std::fs::read_to_string(b.join("selection.csv")).unwrap());
    // Another seed, another run.
    let (c, _) = twin_run(&TrainConfig { seed: 1, ..config.clone() }, "twin-c");
    assert_ne!(episodes, std::fs::read_to_string(c.join("episodes.csv")).unwrap());
    for d in [a, b, c] {
        std::fs::remove_dir_all(d).ok();
    }
}

#[test]
fn leaving_the_platform_ends_the_episode_there() {
    // A platform so small that the warm-up's flailing leaves it within an episode.
    let small = "[twin.platform]\nsize_x_m = 0.5\nsize_y_m = 0.5\nreset_margin_m = 0.1\nreset_yaw = \"random\"\n";
    let config = config(&format!("{TWIN_SHORT}\n{small}"));
    let (out, _) = twin_run(&config, "exit-end");
    let episodes = std::fs::read_to_string(out.join("episodes.csv")).unwrap();
    std::fs::remove_dir_all(out).ok();
    // (kind, steps, exits)
    let ended: Vec<_> = episodes.lines().skip(1).map(|l| {
        let f: Vec<&str> = l.split(',').collect();
        (f[0].to_owned(), f[3].parse::<usize>().unwrap(), f[16].parse::<f64>().unwrap())
    }).collect();
    assert!(ended.iter().any(|r| r.0 == "train" && r.2 > 0.0), "the robot never left the small platform: {ended:?}");
    assert!(ended.iter().filter(|r| r.2 > 0.0).all(|r| r.1 < 50 && r.2 == 1.0), "{ended:?}");
}

#[test]
fn the_concurrent_schedule_trains_without_stalling_the_control_loop() {
    let mut config = config(TWIN_SHORT);
    config.run.schedule = quaid_learner::config::Schedule::Concurrent;
    let (out, summary) = twin_run(&config, "twin-concurrent");
    assert_eq!(summary.steps, 200);
    assert!(summary.updates > 0 && summary.updates <= 101, "{} updates", summary.updates);
    for f in ["actor.bpk", "encoder.bpk", "meta.json"] {
        assert!(out.join("checkpoints/best").join(f).is_file(), "{f}");
    }
    std::fs::remove_dir_all(out).ok();
    // Plain TD3 (no encoder) on the learner thread saves its checkpoints too (it used to fail at
    // the first test round: there is no encoder file to move into the checkpoint).
    config.encoder.hidden = 0;
    let (out, summary) = twin_run(&config, "twin-concurrent-plain");
    assert_eq!(summary.steps, 200);
    assert!(out.join("checkpoints/best/actor.bpk").is_file() && !out.join("checkpoints/best/encoder.bpk").exists());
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

#[test]
fn a_bad_twin_section_is_refused_naming_the_field() {
    let config = config("[twin.physics]\nphysics_hz = -5.0");
    let err = format!("{:#}", quaid_lab::twin::twin_config(&config).unwrap_err());
    assert!(err.contains("physics_hz"), "{err}");
}

#[test]
fn training_through_mosquitto_to_the_twin_is_the_in_process_run() {
    let config = config(TWIN_SHORT);
    let (local, _) = twin_run(&config, "link-local");
    let broker = Broker::start();
    let device = DeviceThread::start(&broker, "train-0", seeded_twin(&config), Clock::Lockstep);
    let link = LinkConfig { kind: LinkKind::Mqtt, broker: broker.url(), robot: "train-0".into(), username: Some("trainer".into()), password: Some(password("trainer")), ..LinkConfig::default() };
    let remote_config = TrainConfig { link, ..config.clone() };
    let (remote, summary) = twin_run(&remote_config, "link-mqtt");
    let report = device.stop();
    assert!(report.status.commands.applied >= summary.steps, "{:?}", report.status.commands);
    for file in ["episodes.csv", "updates.csv", "tests.csv"] {
        assert_eq!(std::fs::read_to_string(local.join(file)).unwrap(), std::fs::read_to_string(remote.join(file)).unwrap(), "{file} differs between the in-process and the MQTT link");
    }
    let saved = std::fs::read_to_string(remote.join("config.toml")).unwrap();
    // The learning curve reads back from tests.csv and draws the same SVG the run wrote.
    let rounds = quaid_learner::logs::read_tests(&remote.join("tests.csv")).unwrap();
    let redrawn = out_dir("curve-redrawn");
    std::fs::create_dir_all(&redrawn).unwrap();
    quaid_lab::plot::learning_curve(&quaid_learner::RunDir::new(&redrawn).learning_curve(), &rounds).unwrap();
    for f in ["learning_curve.svg", "learning_curve.png"] {
        assert_eq!(std::fs::read(redrawn.join(f)).unwrap(), std::fs::read(remote.join(f)).unwrap(), "{f}");
    }
    std::fs::remove_dir_all(redrawn).ok();
    assert!(!saved.contains(&password("trainer")), "the broker password is not saved with the run");
    for d in [local, remote] {
        std::fs::remove_dir_all(d).ok();
    }
}

#[test]
fn a_lost_robot_stops_the_run_with_a_clear_error_and_keeps_what_was_learned() {
    let config = config(SMALL);
    let out = out_dir("lost");
    let mut env = Failing { inner: Reach { x: [0.0; 2], rng: 9 }, steps: 0, fail_at: 700 };
    let err = train(&config, &mut env, &out, &TrainOptions::default()).unwrap_err();
    assert!(matches!(err.downcast_ref::<quaid_learner::LearnerError>(), Some(quaid_learner::LearnerError::Link(quaid_robot::LinkError::Timeout(_)))), "{err:#}");
    let err = format!("{err:#}");
    assert!(err.contains("training stopped at step"), "{err}");
    for f in ["actor.bpk", "critic.bpk", "encoder.bpk", "meta.json"] {
        assert!(out.join("checkpoints/interrupted").join(f).is_file(), "{f}");
    }
    let summary: serde_json::Value = serde_json::from_str(&std::fs::read_to_string(out.join("summary.json")).unwrap()).unwrap();
    assert!(summary["error"].as_str().unwrap().contains("no telemetry"));
    assert!(summary["steps"].as_u64().unwrap() >= 600, "{summary}");
    // Episodes finished before the failure are all in the log.
    assert!(std::fs::read_to_string(out.join("episodes.csv")).unwrap().lines().count() > 20);
    std::fs::remove_dir_all(out).ok();
}

/// The shipped best policies (learner/results/policies: actor + frozen encoder + config) still
/// walk on a twin of another seed: a regression test of the twin, the environment, the gait and
/// the policy format together (one round of the 0°/±45° test episodes each).
#[test]
fn the_shipped_policies_still_walk() {
    let root = std::path::Path::new(env!("CARGO_MANIFEST_DIR")).join("../learner/results/policies");
    for strategy in ["gait-yaw", "gait-uniform", "gait-normal"] {
        let dir = root.join(strategy);
        let config = TrainConfig::load(&dir.join("config.toml")).unwrap();
        let mut twin = quaid_lab::twin::twin_config(&config).unwrap();
        twin.seed = 1000;
        let link = open_link(&config.link, twin).unwrap();
        let mut env = RobotEnv::new(link, &config, &quaid_lab::twin::robot_config(&config).unwrap(), Duration::from_secs(2)).unwrap();
        let eval = quaid_learner::evaluate(&config, &mut env, &dir, &config.run.test_heading_offsets_deg, 1).unwrap();
        let distance = quaid_learner::record::metric(&eval.mean, "distance_m");
        assert!(distance >= 1.0, "{strategy}: {distance} m along the heading");
    }
}

#[test]
fn a_shipped_policy_follows_the_line_and_the_quasi_circle() {
    use quaid_lab::course::{Course, FollowConfig};
    let dir = std::path::Path::new(env!("CARGO_MANIFEST_DIR")).join("../learner/results/policies/gait-normal");
    let config = TrainConfig::load(&dir.join("config.toml")).unwrap();
    // (course, heading period, most cross-track error allowed): measured (the policy shipped on
    // 2026-12-15) the line in 6.7 s, 0.09 m off it at most; the circle in 20.4 s, 0.29 m off at
    // most (the one before: 7.7 s, 0.21 m; 20.9 s, 0.28 m) (period 1 s: at 0.4 m/s
    // the paper's 5 s carries this robot off the platform between headings).
    for (name, period_s, max_xt) in [("line", 5.0, 0.35), ("quasi_circle", 1.0, 0.45)] {
        let course = Course::load(name).unwrap();
        let follow = FollowConfig { period_s, ..Default::default() };
        let v = quaid_lab::validate::validate_policy(&config, &dir, &course, &follow, 60.0, 1000, 0.0).unwrap();
        assert!(v.completed, "{name}: {v:?}");
        assert_eq!((v.waypoints_reached, v.interventions), (course.waypoints.len() - 1, 0), "{name}");
        assert!(v.cross_track_max_m <= max_xt, "{name}: {} m off the course", v.cross_track_max_m);
        assert!(v.path_m >= 0.95 * 2.8 && v.trajectory.len() > 20, "{name}: path {} m", v.path_m);
        // The headings point at the waypoints: on the line, about straight ahead.
        if name == "line" {
            assert!(v.trajectory.iter().all(|r| r.heading_rad.abs() < 0.35), "{:?}", v.trajectory.iter().map(|r| r.heading_rad).collect::<Vec<_>>());
        }
        let out = out_dir(&format!("validate-{name}"));
        v.save(&out).unwrap();
        let csv = std::fs::read_to_string(out.join("trajectory.csv")).unwrap();
        assert_eq!(csv.lines().count(), v.trajectory.len() + 1);
        assert!(std::fs::read_to_string(out.join("validation.json")).unwrap().contains("\"completed\": true"));
        std::fs::remove_dir_all(out).ok();
    }
}

/// Validation without a learned policy: the reference gait steered by its stride per side
/// (`SteeringWalker`) follows all three courses on the twin at the paper's 5 s heading period.
#[test]
fn a_scripted_steering_walker_follows_every_course() {
    use quaid_lab::course::{Course, FollowConfig};
    // On the 1.17 kg robot: quaid-lite does not turn by stride difference (tests/twin.rs).
    let config = TrainConfig::load(&std::path::Path::new(env!("CARGO_MANIFEST_DIR")).join("../learner/configs/robot-quaid.toml")).unwrap();
    // Measured (seed 1000): line 25.8 s, 0.03 m off at most; quasi-circle 69.0 s, 0.09 m;
    // figure eight 125.0 s, 0.09 m; no interventions.
    for (name, max_s) in [("line", 40.0), ("quasi_circle", 100.0), ("figure_eight", 170.0)] {
        let course = Course::load(name).unwrap();
        let v = quaid_lab::validate::validate_walker(&config, &course, &FollowConfig::default(), 180.0, 1000, 0.0).unwrap();
        assert!(v.completed, "{name}: {:?}", v.stopped);
        assert_eq!((v.waypoints_reached, v.interventions), (course.waypoints.len() - 1, 0), "{name}");
        assert!(v.cross_track_max_m <= 0.15, "{name}: {} m off the course", v.cross_track_max_m);
        assert!(v.time_s <= max_s, "{name}: {} s", v.time_s);
        let length: f64 = course.waypoints.windows(2).map(|w| (w[1][0] - w[0][0]).hypot(w[1][1] - w[0][1])).sum();
        assert!(v.path_m >= length - 0.4, "{name}: path {} m of a {length} m course", v.path_m);
        // The heading controller re-aims at least every 5 s and once per waypoint.
        let headings = v.trajectory.iter().filter(|r| r.event == "heading" || r.event == "reached").count();
        assert!(headings >= (v.time_s / 5.0) as usize && headings >= course.waypoints.len() - 1, "{name}: {headings} headings in {} s", v.time_s);
    }
    // A configuration it cannot steer is refused by name.
    let direct = TrainConfig::load(&std::path::Path::new(env!("CARGO_MANIFEST_DIR")).join("../learner/configs/paper-normal.toml")).unwrap();
    let err = quaid_lab::validate::SteeringWalker::new(&direct).err().unwrap().to_string();
    assert!(err.contains("action.mode"), "{err}");
}

/// The trainer rides out broker outages: Mosquitto SIGKILLed and restarted 5 times, then frozen
/// (SIGSTOP) for 6 s, during a 20k-step run through `quaid twin`'s device loop. The run
/// completes; each outage ends its episode (marked in episodes.csv) and nothing across a gap is
/// learned; every step's transition is stored once.
#[test]
fn training_through_mosquitto_rides_out_broker_restarts_and_a_frozen_broker() {
    let text = TWIN_SHORT.replace("episodes = 4", "episodes = 40").replace("episode_steps = 50", "episode_steps = 500").replace("replay_capacity = 1000", "replay_capacity = 30000").replace("test_every = 2", "test_every = 20");
    let config = config(&text);
    let mut broker = Broker::start();
    let device = DeviceThread::start(&broker, "outage-0", seeded_twin(&config), Clock::Lockstep);
    let link = LinkConfig { kind: LinkKind::Mqtt, broker: broker.url(), robot: "outage-0".into(), username: Some("trainer".into()), password: Some(password("trainer")), outage_limit_s: 30.0, ..LinkConfig::default() };
    let remote = TrainConfig { link: link.clone(), ..config.clone() };
    let out = out_dir("outage");
    let run_out = out.clone();
    let trainer = std::thread::spawn(move || {
        let link = open_link(&remote.link, seeded_twin(&remote)).unwrap();
        let mut env = RobotEnv::new(link, &remote, &quaid_lab::twin::robot_config(&remote).unwrap(), remote.link.telemetry_timeout()).unwrap();
        let summary = train(&remote, &mut env, &run_out, &TrainOptions::default());
        (summary, env.counters())
    });
    let episodes = |out: &std::path::Path| std::fs::read_to_string(out.join("episodes.csv")).map_or(0, |t| t.lines().count().saturating_sub(1));
    let wait_for = |n: usize| {
        let deadline = std::time::Instant::now() + Duration::from_secs(120);
        while episodes(&out) < n {
            assert!(std::time::Instant::now() < deadline, "the run is stuck at {} episodes", episodes(&out));
            std::thread::sleep(Duration::from_millis(20));
        }
    };
    for k in 1..=5 {
        wait_for(5 * k);
        broker.restart_after(Duration::from_millis(300 * k as u64));
    }
    wait_for(30);
    broker.freeze_for(Duration::from_secs(6));
    let (summary, counters) = trainer.join().unwrap();
    let summary = summary.unwrap_or_else(|e| panic!("the run did not ride out the outages: {e:#}"));
    drop(device.stop());
    assert_eq!(summary.steps, 20_000);
    assert_eq!(summary.transitions, summary.steps, "every step's transition stored once");
    // Each restart or freeze costs one outage, unless it fell between two exchanges.
    assert!(counters.outages >= 4, "{counters:?}");
    assert!(counters.outage_max_s < 10.0, "{counters:?}");
    eprintln!("{} outages, {:.1} s in all, the longest {:.1} s", counters.outages, counters.outage_s, counters.outage_max_s);
    // Each outage ended its episode, marked in the log.
    let log = std::fs::read_to_string(out.join("episodes.csv")).unwrap();
    let header: Vec<&str> = log.lines().next().unwrap().split(',').collect();
    let col = header.iter().position(|h| *h == "outages").unwrap();
    let marked: f64 = log.lines().skip(1).map(|l| l.split(',').nth(col).unwrap().parse::<f64>().unwrap()).sum();
    assert_eq!(marked as u64, counters.outages, "{counters:?}");
    std::fs::remove_dir_all(out).ok();
}

/// A broker that does not come back: the run gives up after `link.outage_limit_s`, with an
/// error that says so, and keeps its networks.
#[test]
fn a_broker_gone_for_good_stops_the_run_after_the_outage_limit_with_the_networks_saved() {
    let config = config(&TWIN_SHORT.replace("episodes = 4", "episodes = 40"));
    let mut broker = Broker::start();
    let device = DeviceThread::start(&broker, "gone-0", seeded_twin(&config), Clock::Lockstep);
    let link = LinkConfig { kind: LinkKind::Mqtt, broker: broker.url(), robot: "gone-0".into(), username: Some("trainer".into()), password: Some(password("trainer")), outage_limit_s: 2.0, ..LinkConfig::default() };
    let remote = TrainConfig { link, ..config.clone() };
    let out = out_dir("gone");
    let run_out = out.clone();
    let trainer = std::thread::spawn(move || {
        let link = open_link(&remote.link, seeded_twin(&remote)).unwrap();
        let mut env = RobotEnv::new(link, &remote, &quaid_lab::twin::robot_config(&remote).unwrap(), remote.link.telemetry_timeout()).unwrap();
        train(&remote, &mut env, &run_out, &TrainOptions::default()).map(|_| ())
    });
    while std::fs::read_to_string(out.join("episodes.csv")).map_or(0, |t| t.lines().count()) < 3 {
        std::thread::sleep(Duration::from_millis(10));
    }
    let killed = std::time::Instant::now();
    broker.kill();
    let err = format!("{:#}", trainer.join().unwrap().unwrap_err());
    let waited = killed.elapsed();
    assert!(err.contains("stayed down") && err.contains("outage_limit_s"), "{err}");
    assert!(waited >= Duration::from_secs(2) && waited < Duration::from_secs(10), "gave up after {waited:?}");
    assert!(out.join("checkpoints/resume/actor.bpk").is_file() && out.join("checkpoints/resume/env.bin").is_file());
    drop(device);
    std::fs::remove_dir_all(out).ok();
}

/// Checkpoints carry a checksum per file and keep the one before: a corrupt or truncated file
/// is caught on load, which falls back to the previous checkpoint; with both damaged, the error
/// names the file.
#[test]
fn a_damaged_checkpoint_is_caught_on_load_and_the_previous_one_is_used() {
    use quaid_learner::checkpoint::{previous, verified, verify};
    let config = config(TWIN_SHORT);
    let (out, _) = twin_run(&config, "damaged");
    let latest = out.join("checkpoints/latest");
    let prev = previous(&latest);
    assert!(prev.join("actor.bpk").is_file(), "two test rounds: the previous latest is kept");
    verify(&latest).unwrap();
    verify(&prev).unwrap();
    assert_eq!(verified(&latest).unwrap(), latest);
    let policy = |dir: &std::path::Path| {
        let link = open_link(&config.link, seeded_twin(&config)).unwrap();
        let env = RobotEnv::new(link, &config, &quaid_lab::twin::robot_config(&config).unwrap(), Duration::from_secs(2)).unwrap();
        quaid_learner::eval::load_policy(&config, &env, dir).map(|_| ())
    };
    // One flipped byte in the actor.
    let actor = latest.join("actor.bpk");
    let mut bytes = std::fs::read(&actor).unwrap();
    let mid = bytes.len() / 2;
    bytes[mid] ^= 0x40;
    std::fs::write(&actor, &bytes).unwrap();
    let err = format!("{:#}", verify(&latest).unwrap_err());
    assert!(err.contains("actor.bpk is damaged"), "{err}");
    assert_eq!(verified(&latest).unwrap(), prev);
    policy(&latest).expect("the previous checkpoint loads instead");
    // A truncated critic in the previous one too: nothing sound is left, and the error says why.
    let critic = prev.join("critic.bpk");
    let len = std::fs::metadata(&critic).unwrap().len();
    std::fs::File::options().write(true).open(&critic).unwrap().set_len(len / 3).unwrap();
    let err = format!("{:#}", policy(&latest).unwrap_err());
    assert!(err.contains("actor.bpk is damaged") && err.contains("critic.bpk is damaged"), "{err}");
    std::fs::remove_dir_all(out).ok();
}

/// A TD3 update that blows up (a learning rate of 1e30) stops the run in that update: the error
/// says so, and no checkpoint of the diverged networks is written.
#[test]
fn a_diverging_update_stops_the_run_before_anything_non_finite_is_saved() {
    let config = config(&format!("{SMALL}\n").replace("critic_lr = 1e-3", "critic_lr = 1e30").replace("actor_lr = 1e-3", "actor_lr = 1e30"));
    let out = out_dir("diverge");
    let mut env = Reach { x: [0.0; 2], rng: 5 };
    let err = train(&config, &mut env, &out, &TrainOptions::default()).unwrap_err();
    assert!(matches!(err.downcast_ref::<quaid_learner::LearnerError>(), Some(quaid_learner::LearnerError::Diverged { .. })), "{err:#}");
    assert!(format!("{err:#}").contains("not saved"), "{err:#}");
    assert!(!out.join("checkpoints/interrupted").exists());
    std::fs::remove_dir_all(out).ok();
}

/// `run.checkpoint_every_steps`: `checkpoints/latest` is saved between test rounds too, so that
/// a crash loses at most that many steps.
#[test]
fn checkpoints_are_saved_every_n_steps_between_test_rounds() {
    let config = config(&SMALL.replace("warmup_steps = 300", "warmup_steps = 300\ncheckpoint_every_steps = 100"));
    let out = out_dir("every");
    let mut env = Failing { inner: Reach { x: [0.0; 2], rng: 9 }, steps: 0, fail_at: 1000 };
    train(&config, &mut env, &out, &TrainOptions::default()).unwrap_err();
    // 1000 environment steps are ≈ 880 training steps (a test round of 4 × 30 steps at 600):
    // the round saved it at 600, the periodic saves up to the first episode end after 800.
    let meta: serde_json::Value = serde_json::from_str(&std::fs::read_to_string(out.join("checkpoints/latest/meta.json")).unwrap()).unwrap();
    let step = meta["step"].as_u64().unwrap();
    assert!((800..880).contains(&step), "latest saved at step {step}");
    quaid_learner::checkpoint::verify(&out.join("checkpoints/latest")).unwrap();
    std::fs::remove_dir_all(out).ok();
}

/// `quaid train --resume` on a finished run trains it on to a new total, in both schedules; a
/// damaged resumable checkpoint falls back to the one before (and, in the sync schedule, the
/// run from there is the same run again); with both damaged the error names what is wrong.
#[test]
fn a_finished_run_goes_on_to_a_new_total_and_a_damaged_resume_checkpoint_falls_back() {
    use quaid_learner::config::Schedule;
    for schedule in [Schedule::Sync, Schedule::Concurrent] {
        let mut config = config(TWIN_SHORT);
        config.run.schedule = schedule;
        let (out, first) = twin_run(&config, &format!("more-{schedule:?}"));
        assert_eq!(first.steps, 200);
        let go_on = |steps: u64| {
            let link = open_link(&config.link, seeded_twin(&config)).unwrap();
            let mut env = RobotEnv::new(link, &config, &quaid_lab::twin::robot_config(&config).unwrap(), Duration::from_secs(2)).unwrap();
            quaid_learner::resume(&config, &mut env, &out, &TrainOptions { steps: Some(steps), ..Default::default() })
        };
        let more = go_on(400).unwrap();
        assert_eq!((more.steps, more.transitions), (400, 400), "{schedule:?}");
        let updates = std::fs::read_to_string(out.join("updates.csv")).unwrap();
        assert_eq!(updates.lines().count() as u64, more.updates + 1, "{schedule:?}: one row per update, the header, nothing twice");
        let rows: Vec<u64> = updates.lines().skip(1).map(|l| l.split(',').next().unwrap().parse().unwrap()).collect();
        assert_eq!(rows, (1..=more.updates).collect::<Vec<_>>(), "{schedule:?}: update numbers run on");
        let episodes = std::fs::read_to_string(out.join("episodes.csv")).unwrap();
        // One flipped byte in the newest resumable checkpoint: the one before (at step 200) is used.
        let env_bin = out.join("checkpoints/resume/env.bin");
        let mut bytes = std::fs::read(&env_bin).unwrap();
        bytes[10] ^= 0x10;
        std::fs::write(&env_bin, &bytes).unwrap();
        let again = go_on(400).unwrap();
        assert_eq!(again.steps, 400);
        if schedule == Schedule::Sync {
            assert_eq!(std::fs::read_to_string(out.join("episodes.csv")).unwrap(), episodes, "from step 200 again: the same run");
            assert_eq!(std::fs::read_to_string(out.join("updates.csv")).unwrap(), updates);
        }
        // Both damaged (the newest was rewritten by the run just made; cut its trainer.bin,
        // and the one before's env.bin).
        let trainer = out.join("checkpoints/resume/trainer.bin");
        let len = std::fs::metadata(&trainer).unwrap().len();
        std::fs::File::options().write(true).open(&trainer).unwrap().set_len(len / 2).unwrap();
        let prev_env = out.join("checkpoints/resume.prev/env.bin");
        let mut bytes = std::fs::read(&prev_env).unwrap();
        bytes[20] ^= 0x10;
        std::fs::write(&prev_env, &bytes).unwrap();
        let err = format!("{:#}", go_on(600).unwrap_err());
        assert!(err.contains("cannot be resumed") && err.contains("trainer.bin is damaged") && err.contains("env.bin is damaged"), "{err}");
        std::fs::remove_dir_all(out).ok();
    }
}

/// An environment that hands over a NaN reward, then a NaN observation: the run stops in that
/// step with an error saying so, nothing of it is stored, and what was learned before is saved.
#[test]
fn a_non_finite_reward_or_observation_stops_the_run_before_it_is_stored() {
    for poison in ["reward", "observation"] {
        let config = config(SMALL);
        let out = out_dir(&format!("nan-{poison}"));
        struct Poisoned(Reach, usize, &'static str);
        impl Environment for Poisoned {
            fn obs_dim(&self) -> usize {
                2
            }
            fn act_dim(&self) -> usize {
                2
            }
            fn metrics(&self) -> &'static [(&'static str, Agg)] {
                self.0.metrics()
            }
            fn reset(&mut self, kind: EpisodeKind) -> Result<Vec<f32>> {
                self.0.reset(kind)
            }
            fn step(&mut self, a: &[f32]) -> Result<Step> {
                self.1 += 1;
                let mut step = self.0.step(a)?;
                if self.1 == 500 {
                    match self.2 {
                        "reward" => step.reward = f32::NAN,
                        _ => step.obs[1] = f32::INFINITY,
                    }
                }
                Ok(step)
            }
        }
        let mut env = Poisoned(Reach { x: [0.0; 2], rng: 3 }, 0, poison);
        let err = train(&config, &mut env, &out, &TrainOptions::default()).unwrap_err();
        assert!(matches!(err.downcast_ref::<quaid_learner::LearnerError>(), Some(quaid_learner::LearnerError::NonFinite(_))), "{poison}: {err:#}");
        assert!(format!("{err:#}").contains("nothing of it was stored"), "{err:#}");
        let summary: serde_json::Value = serde_json::from_str(&std::fs::read_to_string(out.join("summary.json")).unwrap()).unwrap();
        assert_eq!(summary["transitions"], summary["steps"], "{summary}");
        assert!(summary["steps"].as_u64().unwrap() < 500, "{summary}");
        let actor = quaid_models::td3::load_actor(&config.td3, 2 + 8, 2, &out.join("checkpoints/interrupted"), &quaid_models::burn::prelude::Device::flex()).unwrap();
        let action = quaid_models::td3::act(&actor, &[0.1; 10], &quaid_models::burn::prelude::Device::flex());
        assert!(action.iter().all(|a| a.is_finite()), "{action:?}");
        std::fs::remove_dir_all(out).ok();
    }
}

/// The twin without noise or jitter, direct actions unfiltered at full range: an action is the
/// servo targets. On the 1.17 kg robot at 200 Hz: quaid-lite, light and bouncy, stands rolled by
/// 0.0025 rad (its mirrored servos quantize and settle each in its own direction) and its turning
/// trot leaves its mirror image within the second (Σ|r − r'| 29 % of Σ|r|, measured).
const TWIN_EXACT: &str = r#"
[twin.robot]
config = "builtin:quaid"
[twin.physics]
physics_hz = 200.0
[run]
turn_noise = 0.0
[action]
mode = "direct"
filter = 0.0
range = 1.0
[twin.servo_link]
jitter_s = 0.0
readback_noise_rad = 0.0
[twin.mocap]
position_noise_m = 0.0
orientation_noise_rad = 0.0
dropout_probability = 0.0
"#;

#[test]
fn the_twin_driven_by_mirrored_commands_walks_the_mirror_image() {
    let config = config(TWIN_EXACT);
    let robot = quaid_lab::twin::robot_config(&config).unwrap();
    let env = || RobotEnv::new(open_link(&config.link, seeded_twin(&config)).unwrap(), &config, &robot, Duration::from_secs(2)).unwrap();
    let (mut a, mut b) = (env(), env());
    let m = a.mirror().unwrap().clone();
    // A trot turning left (left stride short), and its mirror image: a trot turning right.
    let gait = quaid_robot::Gait::new(config.gait.clone(), &robot).unwrap();
    let (obs_a, obs_b) = (a.reset(EpisodeKind::Test { offset_rad: 0.0 }).unwrap(), b.reset(EpisodeKind::Test { offset_rad: 0.0 }).unwrap());
    // The default observation ends with the clock (sin, cos): a time signal, the same in both.
    let physical = 0..obs_a.len() - 2;
    let image = m.obs.apply(&obs_a);
    assert!(physical.clone().all(|i| (image[i] - obs_b[i]).abs() < 1e-3), "standing, the robot is its own mirror image: {image:?} vs {obs_b:?}");
    let (yaw_error, roll) = (3, 5);
    let (mut worst, mut size) = (vec![0f32; obs_a.len()], vec![0f32; obs_a.len()]);
    let mut returns = (0f32, 0f32);
    // One second: contact dynamics are chaotic (rapier's solver order and rounding are not
    // mirror-symmetric), and the two runs drift apart beyond it.
    for k in 0..20 {
        let targets = gait.targets(k as f64 * 0.05 * config.gait.frequency_hz, [0.4, 1.4]);
        let (sa, sb) = (a.step(&targets).unwrap(), b.step(&m.action(&targets)).unwrap());
        assert!(!(sa.truncated || sa.terminal || sb.truncated || sb.terminal), "step {k}: the turning trot fell or was stopped");
        // (Σ|r|, Σ|r − r'|)
        returns.0 += sa.reward.abs();
        returns.1 += (sa.reward - sb.reward).abs();
        let image = m.obs.apply(&sa.obs);
        for i in physical.clone() {
            worst[i] = worst[i].max((image[i] - sb.obs[i]).abs());
            size[i] = size[i].max((image[i] - sa.obs[i]).abs());
        }
    }
    let turned = m.obs.apply(&a.step(&[0.0; 8]).unwrap().obs)[yaw_error];
    eprintln!("returns {returns:?}, turned {:.1}°; per part, |mirror(a) − b| {worst:?}, |mirror(a) − a| {size:?}", turned.to_degrees());
    assert!(turned.abs() > 3f32.to_radians(), "the trot turned only {:.1}°", turned.to_degrees());
    assert!(returns.1 < 0.15 * returns.0, "Σ|r| and Σ|r − r'| {returns:?}: the reward is symmetric");
    assert!(worst[yaw_error] < 0.6f32.to_radians() && worst[roll] < 0.6f32.to_radians(), "{worst:?}");
    // Every part the mirror changes is explained by it: the mirrored run is ten times closer to
    // the image than to the run itself.
    for i in physical.filter(|&i| size[i] > 1e-3) {
        assert!(worst[i] < 0.1 * size[i], "part {i}: {} from the image, {} between image and original", worst[i], size[i]);
    }
}

#[test]
fn with_run_mirror_each_step_is_stored_twice_and_earns_one_update() {
    let (plain, plain_summary) = twin_run(&config(TWIN_SHORT), "mirror-off");
    let mirrored = config(&TWIN_SHORT.replace("replay_capacity = 1000", "replay_capacity = 1000\nmirror = true"));
    let (a, summary) = twin_run(&mirrored, "mirror-a");
    let (b, _) = twin_run(&mirrored, "mirror-b");
    assert_eq!(summary.updates, plain_summary.updates, "updates per collected step, not per stored transition");
    assert_eq!(summary.transitions, 2 * plain_summary.transitions);
    assert_eq!(train_rows(&plain)[..2], train_rows(&a)[..2], "the warm-up's episodes are what the robot did");
    assert_ne!(read(&plain, "updates.csv"), read(&a, "updates.csv"), "the learner saw the mirror images");
    same_runs_then_remove(plain, a, b);
}

#[test]
fn turn_noise_steers_exploration_and_repeats_exactly() {
    let (plain, _) = twin_run(&config(&TWIN_SHORT.replace("replay_capacity = 1000", "replay_capacity = 1000\nturn_noise = 0.0")), "turn-off");
    let turning = config(&TWIN_SHORT.replace("replay_capacity = 1000", "replay_capacity = 1000\nturn_noise = 0.5\nturn_noise_hold_steps = 10"));
    let (a, _) = twin_run(&turning, "turn-a");
    let (b, _) = twin_run(&turning, "turn-b");
    let (rows_plain, rows_a) = (train_rows(&plain), train_rows(&a));
    assert_eq!(rows_plain[..2], rows_a[..2], "the warm-up (random actions) has no turn noise");
    assert_ne!(rows_plain[2..], rows_a[2..], "after it, the robot is steered");
    same_runs_then_remove(plain, a, b);
}

fn read(dir: &std::path::Path, file: &str) -> String {
    std::fs::read_to_string(dir.join(file)).unwrap()
}

/// The training episodes' rows of a run's episodes.csv.
fn train_rows(dir: &std::path::Path) -> Vec<String> {
    read(dir, "episodes.csv").lines().filter(|l| l.starts_with("train")).map(String::from).collect()
}

/// Runs `a` and `b` (the same seed and configuration) logged the same; all three are removed.
fn same_runs_then_remove(other: PathBuf, a: PathBuf, b: PathBuf) {
    for f in ["updates.csv", "episodes.csv", "tests.csv"] {
        assert_eq!(read(&a, f), read(&b, f), "{f}: the same seed gives the same run");
    }
    for d in [other, a, b] {
        std::fs::remove_dir_all(d).ok();
    }
}

/// Ctrl-C reaches every state that steps the robot, not only training: a test round or the
/// selection at the end (1500 steps, 75 s on the robot) stops at its next step too.
#[test]
fn a_stop_ends_any_episode_at_its_next_step() {
    let config = config(TWIN_SHORT);
    let link = open_link(&config.link, seeded_twin(&config)).unwrap();
    let mut env = RobotEnv::new(link, &config, &quaid_lab::twin::robot_config(&config).unwrap(), Duration::from_secs(2)).unwrap();
    let stop = std::sync::Arc::new(std::sync::atomic::AtomicBool::new(false));
    env.stop_on(stop.clone());
    env.reset(EpisodeKind::Test { offset_rad: 0.0 }).unwrap();
    let action = vec![0.0; env.act_dim()];
    env.step(&action).unwrap();
    stop.store(true, std::sync::atomic::Ordering::Relaxed);
    let err = env.step(&action).unwrap_err();
    assert!(matches!(err.downcast_ref::<quaid_learner::LearnerError>(), Some(quaid_learner::LearnerError::Stopped)), "{err:#}");
    assert!(env.reset(EpisodeKind::Test { offset_rad: 0.0 }).is_err());
}

//! Short training runs on the in-process twin: logs, checkpoints and the selection at the end,
//! repeating exactly; an episode ended where the robot leaves the platform; the concurrent
//! schedule; a bad twin section refused; a stop ending any episode.


use quaid_learner::env::{EpisodeKind, Environment};
use quaid_learner::TrainConfig;
use quaid_lab::twin::open_env;
use quaid_tests::train::{TWIN_SHORT, config, seeded_twin, twin_run};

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
    let small = "[twin.platform]\nsize_x_m = 0.5\nsize_y_m = 0.5\n";
    let config = config(&format!("{TWIN_SHORT}\n{small}"));
    let (out, _) = twin_run(&config, "exit-end");
    let episodes = std::fs::read_to_string(out.join("episodes.csv")).unwrap();
    std::fs::remove_dir_all(out).ok();
    // (kind, steps, exits)
    let mut lines = episodes.lines();
    let header: Vec<&str> = lines.next().unwrap().split(',').collect();
    let col = |name: &str| header.iter().position(|h| *h == name).unwrap();
    let (kind, steps, exits) = (col("kind"), col("steps"), col("exits"));
    let ended: Vec<_> = lines.map(|l| {
        let f: Vec<&str> = l.split(',').collect();
        (f[kind].to_owned(), f[steps].parse::<usize>().unwrap(), f[exits].parse::<f64>().unwrap())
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
fn a_bad_twin_section_is_refused_naming_the_field() {
    let config = config("[twin.physics]\nphysics_hz = -5.0");
    let err = format!("{:#}", quaid_lab::twin::twin_config(&config).unwrap_err());
    assert!(err.contains("physics_hz"), "{err}");
}

/// Ctrl-C reaches every state that steps the robot, not only training: a test round or the
/// selection at the end (1500 steps, 75 s on the robot) stops at its next step too.
#[test]
fn a_stop_ends_any_episode_at_its_next_step() {
    let config = config(TWIN_SHORT);
    let mut env = open_env(&config, seeded_twin(&config)).unwrap();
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

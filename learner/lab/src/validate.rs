//! Trajectory validation (what `quaid validate` does): a saved policy (or the scripted steering
//! walker) follows a course on the twin, its heading set by the [`HeadingController`] through
//! the same environment the trainer uses.

use std::io::Write;
use std::path::Path;

use anyhow::{Context, Result, bail, ensure};
use serde::{Deserialize, Serialize};

use quaid_learner::config::{ActionMode, TrainConfig};
use quaid_learner::env::{EpisodeKind, Environment, Step};
use quaid_learner::rtd3::Agent;
use quaid_learner::RobotEnv;
use quaid_models::GruEncoder;

use crate::course::{Course, Decision, FollowConfig, HeadingController};
use crate::twin::{open_env, twin_config};

/// One control step of a validation run.
#[derive(Clone, Debug, Serialize)]
pub struct TrajectoryRow {
    pub t_s: f64,
    pub x_m: f64,
    pub y_m: f64,
    pub yaw_rad: f64,
    pub heading_rad: f64,
    pub waypoint: usize,
    /// "", "heading", "reached", "stall", or the platform's intervention ("fell", "left", …).
    pub event: &'static str,
}

/// Reads a `trajectory.csv` back (by its columns' names; the events are not kept).
pub fn read_trajectory(path: &Path) -> Result<Vec<TrajectoryRow>> {
    #[derive(Deserialize)]
    struct Row {
        t_s: f64,
        x_m: f64,
        y_m: f64,
        yaw_rad: f64,
        heading_rad: f64,
        waypoint: usize,
    }
    let mut reader = csv::Reader::from_path(path).with_context(|| format!("reading {}", path.display()))?;
    reader
        .deserialize()
        .enumerate()
        .map(|(i, row)| {
            let r: Row = row.with_context(|| format!("{} row {}", path.display(), i + 1))?;
            Ok(TrajectoryRow { t_s: r.t_s, x_m: r.x_m, y_m: r.y_m, yaw_rad: r.yaw_rad, heading_rad: r.heading_rad, waypoint: r.waypoint, event: "" })
        })
        .collect()
}

/// What `quaid validate` writes as `validation.json`.
#[derive(Clone, Debug, Serialize, Deserialize)]
pub struct Validation {
    pub course: Course,
    pub follow: FollowConfig,
    pub completed: bool,
    /// Why it stopped before the last waypoint, if it did.
    pub stopped: Option<String>,
    pub waypoints_reached: usize,
    pub waypoints: usize,
    /// Stalls (a person nudged the robot, re-aimed) and platform interventions.
    pub interventions: usize,
    pub stalls: Vec<[f64; 2]>,
    pub time_s: f64,
    pub path_m: f64,
    pub cross_track_mean_m: f64,
    pub cross_track_max_m: f64,
    #[serde(skip)]
    pub trajectory: Vec<TrajectoryRow>,
    /// The body every `frame_every_s` (where the environment knows it), for renders.
    #[serde(skip)]
    pub frames: Vec<Frame>,
}

/// The robot's body at one moment of a validation run.
#[derive(Clone, Debug)]
pub struct Frame {
    pub t_s: f64,
    /// How far along the trajectory (its row count then).
    pub row: usize,
    pub body: Vec<quaid_robot::BodyMesh>,
}

/// What a validation run keeps besides its trajectory and figures.
#[derive(Default)]
pub struct Watch<'a> {
    /// The body every this many seconds of the robot's clock, where the environment knows it
    /// (0: never), for renders.
    pub frame_every_s: f64,
    /// Called after the reset (no step) and after every step, with the step's event ("",
    /// "heading", "reached", "stall"): a recording.
    pub on_step: Option<&'a mut dyn FnMut(&RobotEnv, Option<&Step>, &str) -> Result<()>>,
}

/// Runs `agent` (a policy without exploration) on `env` along `course` for at most `max_time_s`
/// of the robot's clock, keeping what `watch` asks for. The robot should stand at the course's
/// start (the twin is put there by the caller); the run starts from wherever it is.
pub fn follow(env: &mut RobotEnv, encoder: &GruEncoder, agent: &mut dyn Agent, course: Course, cfg: FollowConfig, max_time_s: f64, mut watch: Watch) -> Result<Validation> {
    let frame_every_s = watch.frame_every_s;
    ensure!(max_time_s.is_finite() && max_time_s > 0.0, "the validation's time limit must be a positive number of seconds, got {max_time_s}");
    course.validate()?;
    cfg.validate()?;
    let mut ctl = HeadingController::new(course.clone(), cfg.clone());
    let obs = env.reset(EpisodeKind::Test { offset_rad: 0.0 })?;
    let Some((mut p, yaw, t0)) = env.pose_now() else { bail!("the robot gave no pose: nothing to validate") };
    let mut last_step: Option<Step> = None;
    let mut heading = yaw;
    let mut h = encoder.step(&obs, &encoder.reset());
    let mut state = [obs.as_slice(), &h].concat();
    let mut rows = Vec::new();
    let (mut path, mut xt_sum, mut xt_max, mut n) = (0.0, 0.0, 0.0f64, 0usize);
    let mut stopped = Some(format!("time ran out after {max_time_s} s"));
    let mut interventions = 0;
    let mut t = t0;
    let mut frames: Vec<Frame> = Vec::new();
    loop {
        if frame_every_s > 0.0
            && frames.last().is_none_or(|f| t - t0 - f.t_s >= frame_every_s - 1e-9)
            && let Some(body) = env.body()
        {
            frames.push(Frame { t_s: t - t0, row: rows.len(), body });
        }
        let reached_before = ctl.reached();
        let event = match ctl.step(t - t0, p) {
            Decision::Done => {
                stopped = None;
                "reached"
            }
            Decision::Keep => "",
            Decision::Heading(hd) => {
                heading = hd;
                env.set_heading(hd)?;
                if ctl.reached() > reached_before { "reached" } else { "heading" }
            }
            Decision::Stalled(hd) => {
                heading = hd;
                interventions += 1;
                env.set_heading(hd)?;
                "stall"
            }
        };
        if let Some(on_step) = watch.on_step.as_mut() {
            on_step(env, last_step.as_ref(), event)?;
        }
        let (_, yaw, _) = env.pose_now().expect("a pose once there was one");
        rows.push(TrajectoryRow { t_s: t - t0, x_m: p[0], y_m: p[1], yaw_rad: yaw, heading_rad: heading, waypoint: ctl.reached(), event });
        let xt = course.cross_track_m(p);
        (xt_sum, xt_max, n) = (xt_sum + xt, xt_max.max(xt), n + 1);
        if stopped.is_none() || t - t0 >= max_time_s {
            break;
        }
        let action = agent.act(&state);
        let out = env.step(&action)?;
        if out.terminal || out.truncated {
            if let Some(on_step) = watch.on_step.as_mut() {
                on_step(env, Some(&out), "intervention")?;
            }
            interventions += 1;
            stopped = Some("the platform intervened (a fall, a stuck robot or the edge): the run was cut there".into());
            break;
        }
        h = encoder.step(&out.obs, &h);
        state = [out.obs.as_slice(), &h].concat();
        let (q, _, tq) = env.pose_now().expect("a pose once there was one");
        path += (q[0] - p[0]).hypot(q[1] - p[1]);
        ensure!(tq > t, "the robot's clock did not advance over a control step ({t} → {tq} s)");
        (p, t) = (q, tq);
        last_step = Some(out);
    }
    Ok(Validation {
        completed: stopped.is_none(),
        stopped,
        waypoints_reached: ctl.reached(),
        waypoints: course.waypoints.len() - 1,
        interventions,
        stalls: ctl.stalls.clone(),
        time_s: t - t0,
        path_m: path,
        cross_track_mean_m: xt_sum / n.max(1) as f64,
        cross_track_max_m: xt_max,
        course,
        follow: cfg,
        trajectory: rows,
        frames,
    })
}

/// The twin of `config` with its robot at the course's start, facing the first waypoint (on
/// hardware a person puts it there: the twin settings are not used).
fn course_env(config: &TrainConfig, course: &Course, seed: u64) -> Result<RobotEnv> {
    let mut twin = twin_config(config)?;
    twin.seed = seed;
    let (start, yaw) = course.start();
    twin.platform.start_m = [start[0] as f32, start[1] as f32];
    twin.platform.start_yaw_rad = yaw as f32;
    open_env(config, twin)
}

/// The policy of `checkpoint` follows `course` (what `quaid validate --checkpoint` does).
pub fn validate_policy(config: &TrainConfig, checkpoint: &Path, course: &Course, follow_config: &FollowConfig, max_time_s: f64, seed: u64, watch: Watch) -> Result<Validation> {
    let mut env = course_env(config, course, seed)?;
    let (encoder, actor, device) = quaid_learner::eval::load_policy(config, &env, checkpoint)?;
    follow(&mut env, &encoder, &mut quaid_learner::eval::Policy(&actor, &device), course.clone(), follow_config.clone(), max_time_s, watch)
}

/// The scripted steering walker follows `course` (what `quaid validate --walker` does).
pub fn validate_walker(config: &TrainConfig, course: &Course, follow_config: &FollowConfig, max_time_s: f64, seed: u64, watch: Watch) -> Result<Validation> {
    let mut walker = SteeringWalker::new(config)?;
    let mut env = course_env(config, course, seed)?;
    let device = quaid_models::burn::prelude::Device::flex();
    let encoder = config.encoder.init(Environment::obs_dim(&env), 0, &device);
    follow(&mut env, &encoder, &mut walker, course.clone(), follow_config.clone(), max_time_s, watch)
}

/// A scripted walker that steers: the reference gait without a residual, the stride of each side
/// set from the observed yaw error (the outer side longer, the inner side shorter or backwards).
/// It validates the validation — courses, heading controller, metrics — without a learned
/// policy, and checks a robot and its twin before anything is trained on them.
pub struct SteeringWalker {
    yaw_error_index: usize,
    actions: usize,
    stride_modulation: f32,
    /// Stride-scale difference between the sides per radian of yaw error …
    pub gain: f32,
    /// … at most this much (each side ± this around the forward stride).
    pub max_turn: f32,
    /// The forward stride scale when the turn saturates (1 when going straight).
    pub forward_min: f32,
}

impl SteeringWalker {
    /// For a configuration in gait mode that observes the yaw error (in radians, not squashed).
    pub fn new(config: &TrainConfig) -> Result<Self> {
        let o = &config.observation;
        ensure!(config.action.mode == ActionMode::Gait, "the steering walker needs action.mode = \"gait\" (it steers by the stride of each side)");
        ensure!(config.action.stride_modulation > 0.0, "the steering walker needs action.stride_modulation > 0");
        ensure!(o.yaw_error, "the steering walker needs observation.yaw_error on");
        let yaw_error_index = [o.time_since_action, o.distance, o.current].iter().filter(|&&on| on).count();
        // Tuned on the twin (tests/tests/train_policies.rs): a saturated turn of ±0.7 in place
        // beats a wider one (±1: it falls; ±1.5 or turning while striding forward: it circles a
        // waypoint).
        Ok(Self { yaw_error_index, actions: quaid_robot::NUM_SERVOS + 2, stride_modulation: config.action.stride_modulation as f32, gain: 3.0, max_turn: 0.7, forward_min: 0.0 })
    }
}

impl Agent for SteeringWalker {
    fn act(&mut self, state: &[f32]) -> Vec<f32> {
        // yaw − heading > 0: the robot points left of the heading, so it turns right: a longer
        // left stride, a shorter right one.
        let turn = (self.gain * state[self.yaw_error_index]).clamp(-self.max_turn, self.max_turn);
        let forward = 1.0 - (1.0 - self.forward_min) * turn.abs() / self.max_turn;
        let action = |scale: f32| ((scale - 1.0) / self.stride_modulation).clamp(-1.0, 1.0);
        let mut a = vec![0.0; self.actions];
        let [left, right] = quaid_learner::env::STRIDE_ACTIONS;
        a[left] = action(forward + turn);
        a[right] = action(forward - turn);
        a
    }
    fn learn(&mut self, _: &[f32], _: &[f32], _: f32, _: &[f32], _: bool) -> Result<()> {
        Ok(())
    }
}

impl Validation {
    /// The positions it went through (from the trajectory).
    pub fn path(&self, label: &str) -> crate::plot::Path2 {
        crate::plot::Path2 { label: label.to_string(), points: self.trajectory.iter().map(|r| [r.x_m, r.y_m]).collect(), stalls: self.stalls.clone() }
    }

    /// One line: completed or not, waypoints, time, interventions, path, cross-track error.
    pub fn describe(&self) -> String {
        format!(
            "{} — {}/{} waypoints in {:.1} s, {} intervention(s), path {:.2} m, cross-track mean {:.3} m, max {:.3} m",
            if self.completed { "completed" } else { "not completed" },
            self.waypoints_reached,
            self.waypoints,
            self.time_s,
            self.interventions,
            self.path_m,
            self.cross_track_mean_m,
            self.cross_track_max_m,
        )
    }

    /// Writes `validation.json`, `trajectory.csv` and its picture `trajectory.{svg,png}` into `dir`.
    pub fn save(&self, dir: &Path) -> Result<()> {
        std::fs::create_dir_all(dir).with_context(|| format!("creating {}", dir.display()))?;
        std::fs::write(dir.join("validation.json"), serde_json::to_string_pretty(self)?).context("writing validation.json")?;
        let mut csv = std::io::BufWriter::new(std::fs::File::create(dir.join("trajectory.csv")).context("writing trajectory.csv")?);
        writeln!(csv, "t_s,x_m,y_m,yaw_rad,heading_rad,waypoint,event")?;
        for r in &self.trajectory {
            writeln!(csv, "{:.3},{:.4},{:.4},{:.4},{:.4},{},{}", r.t_s, r.x_m, r.y_m, r.yaw_rad, r.heading_rad, r.waypoint, r.event)?;
        }
        csv.flush()?;
        let title = format!("{}: {}", self.course.name, if self.completed { "completed" } else { "not completed" });
        crate::plot::trajectory(&dir.join("trajectory"), &title, &self.course, &[self.path("robot")])?;
        Ok(())
    }
}

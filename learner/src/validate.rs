//! Trajectory validation (what `quaid validate` does): a saved policy follows a course, its
//! heading set by the [`HeadingController`] through the same environment the trainer uses.

use std::io::Write;
use std::path::Path;

use anyhow::{Context, Result, bail};
use serde::Serialize;

use crate::course::{Course, Decision, FollowConfig, HeadingController};
use crate::env::{EpisodeKind, Environment};
use crate::episode::Agent;
use quaid_models::GruEncoder;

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

/// What `quaid validate` writes as `validation.json`.
#[derive(Clone, Debug, Serialize)]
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
}

/// Runs `agent` (a policy without exploration) on `env` along `course` for at most `max_steps`
/// control steps. The robot should stand at the course's start (the twin is put there by the
/// caller); the run starts from wherever it is.
pub fn follow(env: &mut dyn Environment, encoder: &GruEncoder, agent: &mut dyn Agent, course: Course, cfg: FollowConfig, max_steps: usize) -> Result<Validation> {
    course.validate()?;
    cfg.validate()?;
    let mut ctl = HeadingController::new(course.clone(), cfg.clone());
    let obs = env.reset(EpisodeKind::Test { offset_rad: 0.0 })?;
    let Some((mut p, yaw, t0)) = env.pose_now() else { bail!("this environment gives no pose: nothing to validate") };
    let mut heading = yaw;
    let mut h = encoder.step(&obs, &encoder.reset());
    let mut state = [obs.as_slice(), &h].concat();
    let mut rows = Vec::new();
    let (mut path, mut xt_sum, mut xt_max, mut n) = (0.0, 0.0, 0.0f64, 0usize);
    let mut stopped = Some(format!("time ran out after {max_steps} steps"));
    let mut interventions = 0;
    let mut t = t0;
    for step in 0..=max_steps {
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
        let (_, yaw, _) = env.pose_now().expect("a pose once there was one");
        rows.push(TrajectoryRow { t_s: t - t0, x_m: p[0], y_m: p[1], yaw_rad: yaw, heading_rad: heading, waypoint: ctl.reached(), event });
        let xt = course.cross_track_m(p);
        (xt_sum, xt_max, n) = (xt_sum + xt, xt_max.max(xt), n + 1);
        if stopped.is_none() || step == max_steps {
            break;
        }
        let action = agent.act(&state);
        let out = env.step(&action)?;
        if out.terminal || out.truncated || out.replaced {
            interventions += 1;
            stopped = Some("the platform intervened (a fall, a stuck robot or the edge): the run was cut there".into());
            break;
        }
        h = encoder.step(&out.obs, &h);
        state = [out.obs.as_slice(), &h].concat();
        let (q, _, tq) = env.pose_now().expect("a pose once there was one");
        path += (q[0] - p[0]).hypot(q[1] - p[1]);
        (p, t) = (q, tq);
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
    })
}

impl Validation {
    /// Writes `validation.json` and `trajectory.csv` into `dir`.
    pub fn save(&self, dir: &Path) -> Result<()> {
        std::fs::create_dir_all(dir).with_context(|| format!("creating {}", dir.display()))?;
        std::fs::write(dir.join("validation.json"), serde_json::to_string_pretty(self)?).context("writing validation.json")?;
        let mut csv = std::io::BufWriter::new(std::fs::File::create(dir.join("trajectory.csv")).context("writing trajectory.csv")?);
        writeln!(csv, "t_s,x_m,y_m,yaw_rad,heading_rad,waypoint,event")?;
        for r in &self.trajectory {
            writeln!(csv, "{:.3},{:.4},{:.4},{:.4},{:.4},{},{}", r.t_s, r.x_m, r.y_m, r.yaw_rad, r.heading_rad, r.waypoint, r.event)?;
        }
        csv.flush()?;
        Ok(())
    }
}

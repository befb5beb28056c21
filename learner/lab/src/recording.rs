//! Rerun recordings (`--rerun FILE.rrd` on `quaid sim`, `eval` and `validate`; feature `rerun`):
//! one `.rrd` file a user opens in the Rerun viewer (`rerun FILE.rrd`).
//!
//! Everything is on the `robot_time` timeline, the robot's own clock (the telemetry's `t_us`):
//! - `world/robot/<link>`: each link's collision shapes (the URDF's geometry) once, moved by a
//!   3D transform every control step (where the link knows the body: the twin);
//! - `world/path` (the body's path so far), `world/heading` (the commanded heading, an arrow
//!   from the body), `world/platform`, `world/course` and `world/course/waypoints`;
//! - `servos/{target,position,current_a}/<leg>_<hip|knee>`: the targets sent, the positions
//!   and currents read back;
//! - `reward/<term>` and `reward/total`, `metrics/<name>`: each step's reward terms and measures;
//! - `events`: headings, waypoints, interventions and episodes, as text.

use std::path::Path;

use anyhow::{Context, Result};
use quaid_learner::env::{Agg, Environment, EpisodeKind, Servos, Step};
use quaid_learner::RobotEnv;
use quaid_robot::{BodyMesh, LEG_NAMES, NUM_SERVOS};
use rerun::{RecordingStream, RecordingStreamBuilder};

use crate::course::{Course, PLATFORM_M};

/// The timeline every temporal value is logged on.
pub const TIMELINE: &str = "robot_time";
/// The path is logged again after this many new points (and at the end).
const PATH_EVERY: usize = 10;
/// Height above the ground of the path and the heading arrow, metres.
const MARK_Z: f32 = 0.002;

/// The servos' names in command order: `fl_hip`, `fl_knee`, …, `rr_knee`.
pub fn servo_names() -> [String; NUM_SERVOS] {
    std::array::from_fn(|i| format!("{}_{}", LEG_NAMES[i / 2], ["hip", "knee"][i % 2]))
}

/// An open recording: what is logged goes to its file as it is logged.
pub struct Recorder {
    rec: RecordingStream,
    path: Vec<[f32; 3]>,
    logged_path: usize,
    meshes: bool,
    servo_names: [String; NUM_SERVOS],
    /// The first failure of a [`Recorder::keep`] (a full disk): reported by [`Recorder::finish`].
    failed: Option<anyhow::Error>,
}

impl Recorder {
    /// Creates `file` (replacing one there) for a recording named `name` (the command and what it
    /// ran), with the platform in it.
    pub fn create(file: &Path, name: &str) -> Result<Self> {
        let dir = file.parent().filter(|d| !d.as_os_str().is_empty()).unwrap_or(Path::new("."));
        anyhow::ensure!(dir.is_dir(), "cannot write the recording {}: the folder {} does not exist", file.display(), dir.display());
        let rec = RecordingStreamBuilder::new("quaid").recording_name(name).save(file).with_context(|| format!("creating the recording {}", file.display()))?;
        rec.log_static("world", &rerun::ViewCoordinates::RIGHT_HAND_Z_UP())?;
        let [hx, hy] = PLATFORM_M.map(|s| (s / 2.0) as f32);
        let outline = [[-hx, -hy, 0.0], [hx, -hy, 0.0], [hx, hy, 0.0], [-hx, hy, 0.0], [-hx, -hy, 0.0]];
        rec.log_static("world/platform", &rerun::LineStrips3D::new([outline]).with_colors([rerun::Color::from_rgb(120, 120, 120)]))?;
        Ok(Self { rec, path: Vec::new(), logged_path: 0, meshes: false, servo_names: servo_names(), failed: None })
    }

    /// The course: its polyline and its waypoints (static: the same at every time).
    pub fn course(&self, course: &Course) -> Result<()> {
        let points: Vec<[f32; 3]> = course.waypoints.iter().map(|p| [p[0] as f32, p[1] as f32, 0.001]).collect();
        let blue = rerun::Color::from_rgb(40, 110, 220);
        self.rec.log_static("world/course", &rerun::LineStrips3D::new([points.clone()]).with_colors([blue]))?;
        let labels: Vec<String> = (0..points.len()).map(|i| i.to_string()).collect();
        self.rec.log_static("world/course/waypoints", &rerun::Points3D::new(points).with_radii([0.03]).with_colors([blue]).with_labels(labels))?;
        Ok(())
    }

    /// Sets the time of what is logged next: `t_s` on the robot's clock.
    pub fn at(&self, t_s: f64) {
        self.rec.set_duration_secs(TIMELINE, t_s.max(0.0));
    }

    /// Every link's geometry (static, in the link's frame) and where it is now.
    pub fn body(&mut self, body: &[BodyMesh]) -> Result<()> {
        for l in body {
            let colour = if l.link == "base" { rerun::datatypes::Rgba32::from_rgb(235, 130, 40) } else { rerun::datatypes::Rgba32::from_rgb(150, 150, 155) };
            let mesh = rerun::Mesh3D::new(l.vertices.clone()).with_triangle_indices(l.triangles.iter().map(|&[a, b, c]| rerun::TriangleIndices(rerun::datatypes::UVec3D::new(a, b, c)))).with_albedo_factor(colour);
            self.rec.log_static(format!("world/robot/{}", l.link), &mesh)?;
        }
        self.meshes |= !body.is_empty();
        self.links(body.iter().map(|l| (l.link.as_str(), l.position_m, l.quat_wxyz)))
    }

    /// Every link where it is now (name, position, orientation w, x, y, z).
    pub fn links<'a>(&self, poses: impl IntoIterator<Item = (&'a str, [f32; 3], [f32; 4])>) -> Result<()> {
        for (link, position, [w, x, y, z]) in poses {
            self.rec.log(format!("world/robot/{link}"), &rerun::Transform3D::from_translation_rotation(position, rerun::Quaternion::from_xyzw([x, y, z, w])))?;
        }
        Ok(())
    }

    /// Where the link knows the body: its geometry the first time, its links' poses after.
    fn body_of(&mut self, meshes: impl FnOnce() -> Option<Vec<BodyMesh>>, poses: impl FnOnce() -> Option<Vec<(String, [f32; 3], [f32; 4])>>) -> Result<()> {
        if !self.meshes {
            return meshes().map_or(Ok(()), |b| self.body(&b));
        }
        self.links(poses().iter().flatten().map(|(l, p, q)| (l.as_str(), *p, *q)))
    }

    /// The body's position on the ground (its path) and the commanded heading, radians.
    pub fn pose(&mut self, xy: [f64; 2], heading_rad: Option<f64>) -> Result<()> {
        let p = [xy[0] as f32, xy[1] as f32, MARK_Z];
        self.path.push(p);
        if self.path.len() - self.logged_path >= PATH_EVERY {
            self.log_path()?;
        }
        if let Some(h) = heading_rad {
            let v = [0.25 * h.cos() as f32, 0.25 * h.sin() as f32, 0.0];
            self.rec.log("world/heading", &rerun::Arrows3D::from_vectors([v]).with_origins([p]).with_colors([rerun::Color::from_rgb(220, 40, 40)]))?;
        }
        Ok(())
    }

    fn log_path(&mut self) -> Result<()> {
        self.logged_path = self.path.len();
        self.rec.log("world/path", &rerun::LineStrips3D::new([self.path.clone()]).with_colors([rerun::Color::from_rgb(30, 160, 60)]))?;
        Ok(())
    }

    /// The servos' targets, positions and currents.
    pub fn servos(&self, s: &Servos) -> Result<()> {
        for (series, values) in [("target", &s.targets), ("position", &s.positions), ("current_a", &s.current_a)] {
            for (name, &v) in self.servo_names.iter().zip(values) {
                self.rec.log(format!("servos/{series}/{name}"), &rerun::Scalars::single(f64::from(v)))?;
            }
        }
        Ok(())
    }

    /// A step's metrics by name: the reward terms (`r_…`, and their total) under `reward/`, the
    /// rest under `metrics/`.
    pub fn metrics(&self, names: &[(&str, Agg)], values: &[f64], reward: f32) -> Result<()> {
        for ((name, _), &v) in names.iter().zip(values) {
            let entity = match name.strip_prefix("r_") {
                Some(term) => format!("reward/{term}"),
                None => format!("metrics/{name}"),
            };
            self.rec.log(entity, &rerun::Scalars::single(v))?;
        }
        self.rec.log("reward/total", &rerun::Scalars::single(f64::from(reward)))?;
        Ok(())
    }

    /// A line of text on the `events` log (a new heading, a waypoint, an intervention).
    pub fn event(&self, text: &str) -> Result<()> {
        self.rec.log("events", &rerun::TextLog::new(text))?;
        Ok(())
    }

    /// Everything `env` knows after a reset (`step` None) or a step: its time, pose and heading,
    /// servos, body (where the link knows it) and the step's metrics.
    pub fn env(&mut self, env: &RobotEnv, step: Option<&Step>) -> Result<()> {
        let Some((xy, _, t_s)) = env.pose_now() else { return Ok(()) };
        self.at(t_s);
        self.body_of(|| env.body(), || env.link_poses())?;
        self.pose(xy, Some(env.heading()))?;
        if let Some(s) = env.servos() {
            self.servos(&s)?;
        }
        if let Some(step) = step {
            self.metrics(env.metrics(), &step.metrics, step.reward)?;
        }
        Ok(())
    }

    /// One control period of a scripted twin (`quaid sim`): the body, its path and the servos.
    pub fn script_step(&mut self, s: &quaid_sim::report::ScriptStep) -> Result<()> {
        let telemetry = &s.output.telemetry;
        self.at(telemetry.t_us as f64 / 1e6);
        self.body_of(|| quaid_robot::Link::body(s.twin), || Some(s.twin.link_poses()))?;
        let [x, y, _] = s.truth.position_m;
        self.pose([f64::from(x), f64::from(y)], None)?;
        self.servos(&Servos { targets: s.command.targets, positions: telemetry.positions, current_a: telemetry.current_a })
    }

    /// Runs `log` unless an earlier one failed. A failure (a full disk) stops the recording, not
    /// the run: it is kept, and [`Recorder::finish`] reports it after the run's own outputs.
    pub fn keep(&mut self, log: impl FnOnce(&mut Self) -> Result<()>) {
        if self.failed.is_none()
            && let Err(e) = log(self)
        {
            self.failed = Some(e);
        }
    }

    /// Writes what is still buffered and closes the file; the first failure kept, if any.
    pub fn finish(mut self) -> Result<()> {
        if let Some(e) = self.failed.take() {
            return Err(e);
        }
        if self.logged_path < self.path.len() {
            self.log_path()?;
        }
        self.rec.flush_blocking().context("writing the recording")?;
        Ok(())
    }
}

/// An environment whose every reset and step is recorded (what `quaid eval --rerun` runs).
pub struct Recorded<'a> {
    pub env: &'a mut RobotEnv,
    pub recorder: &'a mut Recorder,
}

impl Environment for Recorded<'_> {
    fn obs_dim(&self) -> usize {
        self.env.obs_dim()
    }
    fn act_dim(&self) -> usize {
        self.env.act_dim()
    }
    fn metrics(&self) -> &'static [(&'static str, Agg)] {
        self.env.metrics()
    }
    fn reset(&mut self, kind: EpisodeKind) -> Result<Vec<f32>> {
        let obs = self.env.reset(kind)?;
        let text = match kind {
            EpisodeKind::Test { offset_rad } => format!("test episode: heading {:+.0}° from the yaw", offset_rad.to_degrees()),
            EpisodeKind::Train { .. } => "training episode".to_string(),
        };
        let env = &*self.env;
        self.recorder.keep(|r| r.env(env, None).and_then(|()| r.event(&text)));
        Ok(obs)
    }
    fn step(&mut self, action: &[f32]) -> Result<Step> {
        let step = self.env.step(action)?;
        let env = &*self.env;
        self.recorder.keep(|r| r.env(env, Some(&step)));
        Ok(step)
    }
    fn heading_offset_rad(&self) -> Option<f64> {
        self.env.heading_offset_rad()
    }
    fn layout(&self) -> Option<&quaid_learner::env::Layout> {
        self.env.layout()
    }
}

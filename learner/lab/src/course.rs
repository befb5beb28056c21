//! Validation courses and the heading controller that follows them (the paper's validation: a
//! new heading θ = atan2(waypoint − position) every 5 s; a person nudges a stalled robot).
//!
//! Pure logic on positions and times, so that it is tested without a robot; `quaid validate`
//! (to come) feeds it the environment's pose and applies its heading with
//! `RobotEnv::set_heading`.

use std::f64::consts::PI;
use std::path::Path;

use anyhow::{Context, Result, bail, ensure};
use serde::{Deserialize, Serialize};

/// A course: waypoints in metres in the platform frame (origin at its centre). The first is the
/// start (the robot is put there facing the second); the others are visited in order.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct Course {
    pub name: String,
    pub waypoints: Vec<[f64; 2]>,
}

/// The platform the built-in courses fit: 3.5 m × 2.5 m, centred on the origin.
pub const PLATFORM_M: [f64; 2] = [3.5, 2.5];

impl Course {
    /// The paper's three courses, sized for the 3.5 m × 2.5 m platform with 0.35 m to spare.
    pub fn builtin(name: &str) -> Option<Self> {
        let waypoints = match name {
            // Straight ahead along the long side, 2.8 m.
            "line" => (0..=7).map(|k| [-1.4 + 0.4 * f64::from(k), 0.0]).collect(),
            // A circle of 0.8 m radius from its lowest point, counter-clockwise, 16 waypoints.
            "quasi_circle" => (0..=16).map(|k| {
                let a = -PI / 2.0 + 2.0 * PI * f64::from(k) / 16.0;
                [0.8 * a.cos(), 0.8 * a.sin() + 0.0]
            }).collect(),
            // Two 0.65 m loops side by side, through the centre: left loop counter-clockwise,
            // right loop clockwise (a lemniscate of Gerono scaled to 2.6 m × 1.3 m).
            "figure_eight" => (0..=24).map(|k| {
                let t = 2.0 * PI * f64::from(k) / 24.0;
                [1.3 * t.sin(), 1.3 * t.sin() * t.cos()]
            }).collect(),
            _ => return None,
        };
        Some(Self { name: name.to_string(), waypoints })
    }

    pub const BUILTIN: [&'static str; 3] = ["line", "quasi_circle", "figure_eight"];

    /// A built-in course by name, or a file: TOML (`name`, `waypoints = [[x, y], …]`) or CSV
    /// (`x,y` per line, an optional header).
    pub fn load(name_or_path: &str) -> Result<Self> {
        if let Some(c) = Self::builtin(name_or_path) {
            return Ok(c);
        }
        let path = Path::new(name_or_path);
        let text = std::fs::read_to_string(path)
            .with_context(|| format!("course `{name_or_path}` is neither a built-in ({}) nor a readable file", Self::BUILTIN.join(", ")))?;
        let stem = path.file_stem().map_or("course".into(), |s| s.to_string_lossy().into_owned());
        let course = if path.extension().is_some_and(|e| e == "csv") {
            let mut waypoints = Vec::new();
            for (i, line) in text.lines().enumerate().filter(|(_, l)| !l.trim().is_empty()) {
                let parsed: Option<Vec<f64>> = line.split(',').map(|v| v.trim().parse().ok()).collect();
                match parsed.as_deref() {
                    Some([x, y]) => waypoints.push([*x, *y]),
                    _ if i == 0 => continue, // a header
                    _ => bail!("{}: line {} is not `x,y` in metres: {line:?}", path.display(), i + 1),
                }
            }
            Self { name: stem, waypoints }
        } else {
            toml::from_str(&text).with_context(|| format!("course file {}", path.display()))?
        };
        course.validate().with_context(|| format!("course file {}", path.display()))?;
        Ok(course)
    }

    /// A start and at least one waypoint, every one finite and on the platform.
    pub fn validate(&self) -> Result<()> {
        ensure!(self.waypoints.len() >= 2, "course `{}` needs a start and at least one waypoint, got {}", self.name, self.waypoints.len());
        let [hx, hy] = PLATFORM_M.map(|s| s / 2.0);
        for (i, &[x, y]) in self.waypoints.iter().enumerate() {
            ensure!(x.is_finite() && y.is_finite(), "course `{}`: waypoint {i} is not finite: ({x}, {y})", self.name);
            ensure!(x.abs() <= hx && y.abs() <= hy, "course `{}`: waypoint {i} ({x}, {y}) m is off the {} m × {} m platform", self.name, PLATFORM_M[0], PLATFORM_M[1]);
        }
        Ok(())
    }

    /// Where the robot starts: the first waypoint, facing the second (yaw, radians).
    pub fn start(&self) -> ([f64; 2], f64) {
        let [a, b] = [self.waypoints[0], self.waypoints[1]];
        (a, (b[1] - a[1]).atan2(b[0] - a[0]))
    }

    /// Distance from `p` to the course's polyline, metres.
    pub fn cross_track_m(&self, p: [f64; 2]) -> f64 {
        self.waypoints.windows(2).map(|s| segment_distance(s[0], s[1], p)).fold(f64::INFINITY, f64::min)
    }
}

fn dist(a: [f64; 2], b: [f64; 2]) -> f64 {
    (a[0] - b[0]).hypot(a[1] - b[1])
}

fn segment_distance(a: [f64; 2], b: [f64; 2], p: [f64; 2]) -> f64 {
    let (dx, dy) = (b[0] - a[0], b[1] - a[1]);
    let len2 = dx * dx + dy * dy;
    let t = if len2 > 0.0 { (((p[0] - a[0]) * dx + (p[1] - a[1]) * dy) / len2).clamp(0.0, 1.0) } else { 0.0 };
    dist([a[0] + t * dx, a[1] + t * dy], p)
}

/// How the heading controller follows a course (defaults: the paper's 5 s).
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct FollowConfig {
    /// A new heading atan2(waypoint − position) this often, seconds of the robot's clock.
    pub period_s: f64,
    /// A waypoint within this distance is reached (the next one becomes the target at once).
    pub reach_radius_m: f64,
    /// No progress of `stall_progress_m` toward the waypoint for this long is a stall.
    pub stall_s: f64,
    pub stall_progress_m: f64,
}

impl Default for FollowConfig {
    fn default() -> Self {
        Self { period_s: 5.0, reach_radius_m: 0.2, stall_s: 10.0, stall_progress_m: 0.1 }
    }
}

impl FollowConfig {
    pub fn validate(&self) -> Result<()> {
        for (name, v) in [("period_s", self.period_s), ("reach_radius_m", self.reach_radius_m), ("stall_s", self.stall_s), ("stall_progress_m", self.stall_progress_m)] {
            ensure!(v.is_finite() && v > 0.0, "validation.{name} must be a positive number, got {v}");
        }
        Ok(())
    }
}

/// What the controller decided this step.
#[derive(Clone, Copy, Debug, PartialEq)]
pub enum Decision {
    /// Keep the current heading.
    Keep,
    /// Set this heading (radians), because the period elapsed or a waypoint was reached.
    Heading(f64),
    /// The robot stalled: a person nudges it (the paper's arrows). Set this heading, re-aimed
    /// at the waypoint, and count an intervention.
    Stalled(f64),
    /// The last waypoint was reached.
    Done,
}

/// Follows a course: θ = atan2(waypoint − position) at every period, at once on reaching a
/// waypoint, and on a stall.
#[derive(Clone, Debug)]
pub struct HeadingController {
    course: Course,
    cfg: FollowConfig,
    next: usize,
    last_heading_t: Option<f64>,
    /// (time, distance to the waypoint) when progress was last made.
    progress: Option<(f64, f64)>,
    pub stalls: Vec<[f64; 2]>,
}

impl HeadingController {
    pub fn new(course: Course, cfg: FollowConfig) -> Self {
        Self { course, cfg, next: 1, last_heading_t: None, progress: None, stalls: Vec::new() }
    }

    /// Waypoints reached so far (the start not counted).
    pub fn reached(&self) -> usize {
        self.next - 1
    }

    pub fn course(&self) -> &Course {
        &self.course
    }

    /// The waypoint being aimed at (None when the course is done).
    pub fn target(&self) -> Option<[f64; 2]> {
        self.course.waypoints.get(self.next).copied()
    }

    fn aim(&self, p: [f64; 2]) -> f64 {
        let w = self.course.waypoints[self.next];
        (w[1] - p[1]).atan2(w[0] - p[0])
    }

    /// One control step at time `t_s` (robot clock) with the robot at `p`.
    pub fn step(&mut self, t_s: f64, p: [f64; 2]) -> Decision {
        let mut advanced = false;
        while self.next < self.course.waypoints.len() && dist(self.course.waypoints[self.next], p) <= self.cfg.reach_radius_m {
            self.next += 1;
            advanced = true;
        }
        if self.next == self.course.waypoints.len() {
            return Decision::Done;
        }
        let d = dist(self.course.waypoints[self.next], p);
        if advanced {
            self.progress = Some((t_s, d));
        }
        let (since, best) = *self.progress.get_or_insert((t_s, d));
        if best - d >= self.cfg.stall_progress_m {
            self.progress = Some((t_s, d));
        } else if t_s - since >= self.cfg.stall_s {
            self.stalls.push(p);
            self.progress = Some((t_s, d));
            self.last_heading_t = Some(t_s);
            return Decision::Stalled(self.aim(p));
        }
        if advanced || self.last_heading_t.is_none_or(|t0| t_s - t0 >= self.cfg.period_s - 1e-9) {
            self.last_heading_t = Some(t_s);
            return Decision::Heading(self.aim(p));
        }
        Decision::Keep
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn course(w: &[[f64; 2]]) -> Course {
        Course { name: "test".into(), waypoints: w.to_vec() }
    }

    #[test]
    fn headings_point_at_the_waypoint_every_period_and_advance_on_reaching_it() {
        let mut c = HeadingController::new(course(&[[0.0, 0.0], [1.0, 1.0], [1.0, -1.0]]), FollowConfig { period_s: 5.0, ..Default::default() });
        // First step: aim at once, atan2(1, 1) = 45°.
        assert_eq!(c.step(0.0, [0.0, 0.0]), Decision::Heading(PI / 4.0));
        // Within the period nothing changes, even if the robot drifted.
        assert_eq!(c.step(2.5, [0.0, 0.5]), Decision::Keep);
        assert_eq!(c.step(4.95, [0.2, 0.5]), Decision::Keep);
        // At the period: re-aimed from where it is.
        let Decision::Heading(h) = c.step(5.0, [0.5, 0.5]) else { panic!("a new heading at 5 s") };
        assert!((h - PI / 4.0).abs() < 1e-12);
        // Reaching the first waypoint aims at the second at once: straight down, −90°.
        assert_eq!(c.step(6.0, [1.0, 0.9]), Decision::Heading(-PI / 2.0));
        assert_eq!(c.reached(), 1);
        assert_eq!(c.step(7.0, [1.0, -0.85]), Decision::Done);
        assert_eq!(c.reached(), 2);
    }

    #[test]
    fn no_progress_for_the_stall_time_is_a_stall_and_progress_resets_it() {
        let cfg = FollowConfig { period_s: 5.0, stall_s: 3.0, stall_progress_m: 0.1, ..Default::default() };
        let mut c = HeadingController::new(course(&[[0.0, 0.0], [2.0, 0.0]]), cfg);
        assert!(matches!(c.step(0.0, [0.0, 0.0]), Decision::Heading(_)));
        // Creeping 0.05 m in 2.9 s is not progress, but not yet a stall either.
        assert_eq!(c.step(2.9, [0.05, 0.0]), Decision::Keep);
        // 3 s without 0.1 m of progress: a stall, re-aimed, its place recorded.
        assert_eq!(c.step(3.0, [0.05, 0.3]), Decision::Stalled((-0.3f64).atan2(1.95)));
        assert_eq!(c.stalls, vec![[0.05, 0.3]]);
        // Progress resets the clock: walking 0.2 m within the next 3 s is no stall.
        assert_eq!(c.step(4.0, [0.3, 0.3]), Decision::Keep);
        assert_eq!(c.step(6.5, [0.45, 0.3]), Decision::Keep);
        assert!(matches!(c.step(8.0, [0.45, 0.3]), Decision::Heading(_)), "the period still applies");
        assert_eq!(c.stalls.len(), 1);
    }

    #[test]
    fn builtin_courses_fit_the_platform_and_files_load_or_say_what_is_wrong() {
        for name in Course::BUILTIN {
            let c = Course::load(name).unwrap();
            c.validate().unwrap();
            assert!(c.waypoints.len() >= 8, "{name}");
        }
        assert_eq!(Course::builtin("line").unwrap().start(), ([-1.4, 0.0], 0.0));
        // The figure eight crosses itself at the centre, and the quasi-circle closes.
        let eight = Course::builtin("figure_eight").unwrap();
        assert!(eight.waypoints.iter().any(|w| w[0].abs() < 1e-9 && w[1].abs() < 1e-9));
        let circle = Course::builtin("quasi_circle").unwrap();
        let last = circle.waypoints.last().unwrap();
        assert!((last[0] - 0.0).abs() < 1e-9 && (last[1] + 0.8).abs() < 1e-9);

        let dir = std::env::temp_dir().join(format!("quaid-course-{}", std::process::id()));
        std::fs::create_dir_all(&dir).unwrap();
        let csv = dir.join("zigzag.csv");
        std::fs::write(&csv, "x,y\n0.5,0.5\n1.0,-0.5\n").unwrap();
        assert_eq!(Course::load(csv.to_str().unwrap()).unwrap().waypoints, vec![[0.5, 0.5], [1.0, -0.5]]);
        std::fs::write(&csv, "1.0,-0.5\n").unwrap();
        assert!(format!("{:#}", Course::load(csv.to_str().unwrap()).unwrap_err()).contains("needs a start"));
        let toml_file = dir.join("square.toml");
        std::fs::write(&toml_file, "name = \"square\"\nwaypoints = [[0.5, 0.5], [-0.5, 0.5]]\n").unwrap();
        assert_eq!(Course::load(toml_file.to_str().unwrap()).unwrap().name, "square");
        std::fs::write(&csv, "x,y\n0.5,0.5\n9.0,0.0\n").unwrap();
        let err = format!("{:#}", Course::load(csv.to_str().unwrap()).unwrap_err());
        assert!(err.contains("waypoint 1") && err.contains("off the"), "{err}");
        std::fs::write(&csv, "x,y\n0.5;0.5\n").unwrap();
        let err = format!("{:#}", Course::load(csv.to_str().unwrap()).unwrap_err());
        assert!(err.contains("line 2"), "{err}");
        let err = format!("{:#}", Course::load("no-such-course").unwrap_err());
        assert!(err.contains("line, quasi_circle, figure_eight"), "{err}");
        std::fs::remove_dir_all(dir).ok();
    }

    #[test]
    fn cross_track_error_is_the_distance_to_the_polyline() {
        let c = course(&[[0.0, 0.0], [1.0, 0.0], [1.0, 1.0]]);
        assert!((c.cross_track_m([0.5, 0.2]) - 0.2).abs() < 1e-12);
        assert!((c.cross_track_m([1.3, 0.5]) - 0.3).abs() < 1e-12);
        assert!((c.cross_track_m([-0.4, 0.3]) - 0.5).abs() < 1e-12, "before the start: to the start point");
    }
}

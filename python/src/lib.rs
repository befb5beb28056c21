//! `quaid._quaid`: the twin's training environment (`quaid_learner::RobotEnv` over the in-process
//! twin) for Python, which `quaid.env.TwinEnv` wraps as a Gymnasium environment. Observation,
//! action, reward, termination and truncation are the Rust environment's; a training
//! configuration file configures it as it configures `quaid train`. Each reset and step lets go
//! of the GIL while the twin runs.

use std::path::PathBuf;

use pyo3::exceptions::{PyRuntimeError, PyValueError};
use pyo3::prelude::*;
use quaid_lab::twin::{open_env, resolve};
use quaid_learner::config::ActionMode;
use quaid_learner::env::EpisodeKind;
use quaid_learner::{Environment, RobotEnv, TrainConfig};

/// One twin and its environment.
#[pyclass(module = "quaid._quaid")]
struct Env {
    config: TrainConfig,
    /// (Python objects may be shared between threads: the environment is reached through
    /// `&mut self`, `get_mut`, never locked.)
    env: std::sync::Mutex<RobotEnv>,
    /// Steps of the running episode, and of all episodes (the heading strategy's clock).
    steps: usize,
    total: u64,
    renderer: Option<quaid_render::Renderer>,
}

fn value_error(e: anyhow::Error) -> PyErr {
    PyValueError::new_err(format!("{e:#}"))
}

fn runtime_error(e: anyhow::Error) -> PyErr {
    PyRuntimeError::new_err(format!("{e:#}"))
}

impl Env {
    fn env(&self) -> std::sync::MutexGuard<'_, RobotEnv> {
        self.env.lock().unwrap_or_else(|p| p.into_inner())
    }

    /// The environment of `config` with the twin of `seed`.
    fn build(config: &TrainConfig, seed: u64) -> anyhow::Result<(TrainConfig, RobotEnv)> {
        let mut config = config.clone();
        config.seed = seed;
        let twin = resolve(&mut config)?;
        let env = open_env(&config, twin)?;
        Ok((config, env))
    }
}

#[pymethods]
impl Env {
    /// `config`: a training configuration TOML (None: the embedded default); `mode`: "gait" or
    /// "direct" over the file's `[action] mode`.
    #[new]
    #[pyo3(signature = (config=None, mode=None))]
    fn new(config: Option<PathBuf>, mode: Option<&str>) -> PyResult<Self> {
        let mut c = match &config {
            Some(path) => TrainConfig::load(path).map_err(value_error)?,
            None => TrainConfig::default(),
        };
        c.action.mode = match mode {
            None => c.action.mode,
            Some("gait") => ActionMode::Gait,
            Some("direct") => ActionMode::Direct,
            Some(other) => return Err(PyValueError::new_err(format!("mode = {other:?}: \"gait\" or \"direct\""))),
        };
        if c.link.kind != quaid_robot::mqtt::LinkKind::InProcess {
            return Err(PyValueError::new_err("[link] kind = \"mqtt\": the Python environment runs the in-process twin only"));
        }
        let (config, env) = Self::build(&c, c.seed).map_err(value_error)?;
        Ok(Self { config, env: env.into(), steps: 0, total: 0, renderer: None })
    }

    #[getter]
    fn obs_dim(&self) -> usize {
        self.env().obs_dim()
    }

    #[getter]
    fn act_dim(&self) -> usize {
        self.env().act_dim()
    }

    /// Steps after which an episode is truncated (`[run] episode_steps`).
    #[getter]
    fn episode_steps(&self) -> usize {
        self.config.run.episode_steps
    }

    /// The control period, seconds (1 / the render fps).
    #[getter]
    fn control_period_s(&self) -> f64 {
        let physics = self.config.twin.get("physics");
        physics.and_then(|p| p.get("control_period_s")).and_then(toml::Value::as_float).unwrap_or(0.05)
    }

    /// The target heading's offset from the yaw at the episode's start, degrees.
    fn heading_offset_deg(&self) -> f64 {
        self.env().heading_offset_rad().map_or(f64::NAN, f64::to_degrees)
    }

    /// Names of the per-step metrics `step` returns (the reward's terms among them).
    #[getter]
    fn metric_names(&self) -> Vec<&'static str> {
        self.env().metrics().iter().map(|(n, _)| *n).collect()
    }

    /// A new episode (a heading drawn by the configuration's strategy from the current yaw, or
    /// `heading_offset_deg` from it: a test episode); with `seed`, on a fresh twin of that seed
    /// first. Returns the first observation.
    #[pyo3(signature = (seed=None, heading_offset_deg=None))]
    fn reset(&mut self, py: Python<'_>, seed: Option<u64>, heading_offset_deg: Option<f64>) -> PyResult<Vec<f32>> {
        if let Some(seed) = seed {
            let (config, env) = py.allow_threads(|| Self::build(&self.config, seed)).map_err(value_error)?;
            (self.config, self.env, self.total) = (config, env.into(), 0);
        }
        self.steps = 0;
        let (env, total) = (self.env.get_mut().expect("not poisoned"), self.total);
        let kind = match heading_offset_deg {
            Some(deg) if deg.is_finite() => EpisodeKind::Test { offset_rad: deg.to_radians() },
            Some(deg) => return Err(PyValueError::new_err(format!("heading_offset_deg = {deg}: a finite number of degrees"))),
            None => EpisodeKind::Train { steps: total },
        };
        py.allow_threads(|| env.reset(kind)).map_err(runtime_error)
    }

    /// One control period with `action` in [-1, 1]^act_dim: (observation, reward, terminated,
    /// truncated, metrics). Truncated: an intervention, or `episode_steps` reached.
    fn step(&mut self, py: Python<'_>, action: Vec<f32>) -> PyResult<(Vec<f32>, f32, bool, bool, Vec<f64>)> {
        if action.len() != self.env().act_dim() {
            return Err(PyValueError::new_err(format!("an action has {} values, not {}", self.env().act_dim(), action.len())));
        }
        if let Some(bad) = action.iter().find(|a| !a.is_finite()) {
            return Err(PyValueError::new_err(format!("the action holds {bad}: nothing was sent to the servos")));
        }
        let env = self.env.get_mut().expect("not poisoned");
        let step = py.allow_threads(|| env.step(&action)).map_err(runtime_error)?;
        self.steps += 1;
        self.total += 1;
        let truncated = step.truncated || self.steps >= self.config.run.episode_steps;
        Ok((step.obs, step.reward, step.terminal, truncated, step.metrics))
    }

    /// The robot's body in 3D, followed by the camera: `(height, width, rgb bytes)`. Needs a
    /// graphics adapter (Mesa's software one will do).
    fn render(&mut self, py: Python<'_>) -> PyResult<(u32, u32, Vec<u8>)> {
        let body = self.env().body().ok_or_else(|| PyRuntimeError::new_err("this link cannot show the body"))?;
        if self.renderer.is_none() {
            self.renderer = Some(py.allow_threads(|| quaid_render::Renderer::new(400, 300)).map_err(|e| runtime_error(e.into()))?);
        }
        let renderer = self.renderer.as_ref().expect("made above");
        let image = py.allow_threads(|| {
            let mut scene = quaid_render::Scene::new();
            scene.platform(quaid_lab::course::PLATFORM_M.map(|s| s as f32));
            scene.body(&body);
            let centre = body.iter().find(|l| l.link == "base").or(body.first()).map_or([0.0; 3], |b| b.centre());
            renderer.render(&scene, &quaid_render::Camera::follow(centre, 0.9))
        });
        let image = image.map_err(|e| runtime_error(e.into()))?;
        let rgb = image.rgba.chunks_exact(4).flat_map(|p| [p[0], p[1], p[2]]).collect();
        Ok((image.height, image.width, rgb))
    }
}

#[pymodule]
fn _quaid(m: &Bound<'_, PyModule>) -> PyResult<()> {
    m.add_class::<Env>()?;
    Ok(())
}

//! Fitting the twin to a robot (`quaid fit`): the twin's parameters ([`params::PARAMS`]) that
//! make it predict a recording best, by replaying the recording's commands in it and comparing
//! window by window ([`problem`]), minimising the prediction error with CMA-ES (the `cmaes`
//! crate).
//!
//! Each parameter's uncertainty is the Gauss–Newton estimate at the optimum, clustered by window
//! (the residuals' Jacobian by central differences; errors within a window may be correlated); a
//! parameter the recording pins to within its `resolution` (two standard errors) is called
//! identifiable, any other "not identifiable from this recording" — and, while body mass is
//! fitted, none of [`params::FORCE_SCALE`] (a valley the standard error does not see; weighing
//! the robot, [`FitOptions::weighed_kg`], removes it). The estimate is local and
//! sees no bias: a predictor that differs from the robot can pin a wrong value (measured on a
//! known answer: README "Bringing up your robot").

use std::time::Instant;

use quaid_robot::recording::Recording;
use serde::Serialize;

use crate::{RobotModel, SimError, TwinConfig};

pub mod known;
mod local;
pub mod params;
pub mod predict;
pub mod problem;
mod write;

use params::PARAMS;
use problem::{ErrorSums, Measured, SIGNALS, Window};
pub use write::write_fitted;

/// Replays of the nominal twin with its own random command timing that measure how far its
/// draws spread in each window ([`predict::measure_spread`]), at the start of a fit.
pub const SPREAD_DRAWS: usize = 3;

#[derive(Clone, Debug)]
pub struct FitOptions {
    /// The optimiser's budget, in predictions of the recording (each one replay of it where its
    /// telemetry reports the frame waits, else one or two: [`predict::predict`]); 1,200 by
    /// default (the drawn perturbations' fits at it: README "Bringing up your robot").
    pub max_evals: usize,
    /// Every this-many-th window is held out of the fit (and the errors reported on them).
    pub holdout_every: usize,
    /// The optimiser's seed (CMA-ES's draws; the predictor twin draws nothing).
    pub seed: u64,
    /// Parameters to fit, by name (empty: every one the robot has).
    pub only: Vec<String>,
    /// The robot weighed, kg: the body's mass is this less the other links' (the URDF's), and
    /// not fitted. Body mass, stall torque, loop gain and gear friction scaled alike change the
    /// recording little (README, "Bringing up your robot"): the weight pins that scale.
    pub weighed_kg: Option<f64>,
}

impl Default for FitOptions {
    fn default() -> Self {
        Self { max_evals: 1200, holdout_every: 4, seed: 7, only: Vec::new(), weighed_kg: None }
    }
}

#[derive(Clone, Debug, Serialize)]
pub struct FittedParam {
    pub name: String,
    pub unit: String,
    pub key: String,
    pub nominal: f64,
    pub fitted: f64,
    /// One standard error: relative (a fraction) for a scale parameter, in `unit` for an offset.
    pub std_error: f64,
    pub relative: bool,
    /// With a bootstrap ([`Fitter::bootstrap`]): the largest distance of a refit from `fitted`,
    /// in `std_error`'s terms.
    pub bootstrap_max_dev: Option<f64>,
    pub identifiable: bool,
    /// Why it is not identifiable when its standard error alone would say it is.
    pub why_not: Option<String>,
}

/// Errors per signal (RMS, in each signal's unit; the signals the recording has) and the
/// objective they make.
#[derive(Clone, Debug, Serialize)]
pub struct SignalErrors {
    pub rms: Vec<(String, String, f64)>,
    pub objective: f64,
}

impl SignalErrors {
    fn of(e: &ErrorSums) -> Self {
        let rms = SIGNALS.iter().zip(e.rms()).zip(e.count).filter(|&(_, n)| n > 0);
        Self { rms: rms.map(|(((n, u, _), r), _)| (n.to_string(), u.to_string(), r)).collect(), objective: e.objective() }
    }
}

#[derive(Clone, Debug, Serialize)]
pub struct FitReport {
    pub params: Vec<FittedParam>,
    /// On the held-out windows: the nominal twin's errors and the fitted twin's.
    pub before_error: SignalErrors,
    pub after_error: SignalErrors,
    /// On the windows fitted.
    pub fit_before: f64,
    pub fit_after: f64,
    pub windows_fitted: usize,
    pub windows_held_out: usize,
    pub evaluations: usize,
    pub seconds: f64,
    /// Resamples refitted by a bootstrap (0: none).
    pub bootstrap_draws: usize,
    /// Commands replayed with the wait for their PWM frame the telemetry reported (0: a robot
    /// that does not time its frames, predicted at the jitter's mean), and all commands.
    pub frame_waits_reported: usize,
    pub commands: usize,
    /// The robot's weighed mass and the body's mass it gave, kg ([`FitOptions::weighed_kg`]).
    pub weighed: Option<(f64, f64)>,
}

/// A recording made ready to fit: its windows, the predictor twin, the parameters to fit.
pub struct Fitter {
    pub windows: Vec<Window>,
    /// The recording's commands, one per row (the predictor replays them all).
    commands: Vec<[f32; quaid_robot::NUM_SERVOS]>,
    /// Each command's timing as the telemetry reports it (none: a robot that does not time its
    /// PWM frames; [`predict::predict`]).
    waits: Option<Vec<predict::Logged>>,
    config: TwinConfig,
    model: RobotModel,
    /// Indices into PARAMS, and their nominal values.
    active: Vec<usize>,
    nominal: Vec<f64>,
    options: FitOptions,
}

/// Levenberg–Marquardt steps after CMA-ES ([`Fitter::polish`]): ≈ 22 replays each.
const POLISH_STEPS: usize = 4;

/// Progress of a fit, for the one who waits.
pub struct Progress {
    pub evaluations: usize,
    pub best: f64,
    pub seconds: f64,
}

impl Fitter {
    /// Checks the recording against the twin of `config` and `model` (nominal) and cuts it
    /// into windows.
    pub fn new(rec: &Recording, config: &TwinConfig, model: &RobotModel, options: FitOptions) -> Result<Self, SimError> {
        let model = &weighed(model, options.weighed_kg)?;
        let mut windows = problem::windows(rec, config, model, options.holdout_every)?;
        for name in &options.only {
            if !PARAMS.iter().any(|p| p.name == name) {
                let known: Vec<&str> = PARAMS.iter().map(|p| p.name).collect();
                return Err(SimError::OutOfRange { field: "fit parameter".into(), value: format!("`{name}`"), expected: format!("one of: {}", known.join(", ")) });
            }
        }
        // A weighed robot's body mass is not fitted.
        let wanted = |p: &params::Param| (options.only.is_empty() || options.only.iter().any(|n| n == p.name)) && !(options.weighed_kg.is_some() && p.name == "body mass");
        let active: Vec<usize> = (0..PARAMS.len()).filter(|&i| PARAMS[i].applies(config, model) && wanted(&PARAMS[i])).collect();
        let nominal = active.iter().map(|&i| PARAMS[i].get(config, model)).collect();
        let commands: Vec<_> = rec.rows.iter().map(|r| r.cmd.targets).collect();
        let waits = predict::frame_waits(rec);
        let predictor = predict::predictor_config(config, options.seed);
        predict::measure_spread(&mut windows, &commands, &predictor, model, SPREAD_DRAWS)?;
        Ok(Self { windows, commands, waits, config: predictor, model: model.clone(), active, nominal, options })
    }

    /// The twin at optimiser coordinates `x` (one per active parameter; 0 = nominal).
    pub fn candidate(&self, x: &[f64]) -> (TwinConfig, RobotModel) {
        let (mut config, mut model) = (self.config.clone(), self.model.clone());
        for ((&i, &nominal), &xi) in self.active.iter().zip(&self.nominal).zip(x) {
            PARAMS[i].set(&mut config, &mut model, PARAMS[i].value(nominal, xi));
        }
        (config, model)
    }

    fn selected(&self, held_out: bool) -> Vec<&Window> {
        self.windows.iter().filter(|w| w.held_out == held_out).collect()
    }

    /// Predictions of the windows (the held-out ones, or the fitted ones) at `x`.
    pub fn predict(&self, x: &[f64], held_out: bool) -> Result<(Vec<&Window>, Vec<Vec<Measured>>), SimError> {
        let (config, model) = self.candidate(x);
        let predicted = predict::predict(&self.windows, &self.commands, self.waits.as_deref(), &config, &model)?;
        Ok(self.windows.iter().zip(predicted).filter(|(w, _)| w.held_out == held_out).unzip())
    }

    /// One replay at `x`: the fitted windows with their predictions, and the held-out windows'
    /// errors.
    fn replay(&self, x: &[f64]) -> Result<(Fitted<'_>, ErrorSums), SimError> {
        let (config, model) = self.candidate(x);
        let predicted = predict::predict(&self.windows, &self.commands, self.waits.as_deref(), &config, &model)?;
        let (mut fitted, mut held_out) = (Vec::new(), ErrorSums::default());
        for (w, p) in self.windows.iter().zip(predicted) {
            if w.held_out {
                held_out.add(&problem::errors(w, &p));
            } else {
                fitted.push((w, p));
            }
        }
        Ok((fitted, held_out))
    }

    /// The objective on the fitted windows (a candidate the twin refuses costs a large number).
    fn objective(&self, x: &[f64]) -> f64 {
        self.predict(x, false).map_or(1e6, |(windows, predicted)| problem::total(&windows, &predicted).objective()).min(1e6)
    }

    /// Whether the body's mass is among the parameters fitted (the robot not weighed).
    pub fn fits_body_mass(&self) -> bool {
        self.active.iter().any(|&i| PARAMS[i].name == "body mass")
    }

    /// CMA-ES from `start` (its objective `start_value`) with step `sigma` over `evals`
    /// replays; the best point, its objective and the replays made. `start` itself stays the
    /// answer if nothing sampled beats it (CMA-ES samples around its mean and never the mean
    /// itself).
    fn minimise(&self, start: &[f64], start_value: f64, sigma: f64, evals: usize, began: Instant, progress: &mut dyn FnMut(&Progress)) -> Result<(Vec<f64>, f64, usize), SimError> {
        let objective = |x: &cmaes::DVector<f64>| self.objective(x.as_slice());
        let mut options = cmaes::CMAESOptions::new(start.to_vec(), sigma);
        // With the body mass fitted the objective has the force-scale valley and minima beside
        // it: twice the default population (4 + ⌊3 ln n⌋) found seed 2's where the default
        // stopped at 1.7–1.9× the truth's objective over three starts (README).
        if self.fits_body_mass() {
            options = options.population_size(2 * (4 + (3.0 * (start.len() as f64).ln()).floor() as usize));
        }
        let mut cma = options
            .max_function_evals(evals)
            .tol_fun(1e-4)
            .seed(self.options.seed)
            .build(objective)
            .map_err(|e| SimError::OutOfRange { field: "fit options".into(), value: format!("{e:?}"), expected: "a valid CMA-ES set-up".into() })?;
        loop {
            let done = cma.next_parallel();
            if let Some(best) = cma.overall_best_individual() {
                progress(&Progress { evaluations: cma.function_evals(), best: best.value, seconds: began.elapsed().as_secs_f64() });
            }
            if done.is_some() {
                break;
            }
        }
        let (best, value) = match cma.overall_best_individual() {
            Some(b) if b.value < start_value => (b.point.as_slice().to_vec(), b.value),
            _ => (start.to_vec(), start_value),
        };
        Ok((best, value, cma.function_evals()))
    }

    /// Fits: CMA-ES from the nominal twin, then each parameter's uncertainty at the optimum.
    pub fn run(&self, progress: &mut dyn FnMut(&Progress)) -> Result<(FitReport, Vec<f64>), SimError> {
        let began = Instant::now();
        let n = self.active.len();
        let zero = vec![0.0; n];
        // The nominal twin's errors: the report's "before", and where CMA-ES starts.
        let (fitted, before) = self.replay(&zero)?;
        let (windows, predicted): (Vec<_>, Vec<_>) = fitted.into_iter().unzip();
        let fit_before = problem::total(&windows, &predicted).objective().min(1e6);
        // CMA-ES from the nominal twin with 3/5 of the replays, then again from its best with a
        // third of the step: the first run's step has shrunk slowly along the valleys by the end
        // (seeds 1 and 3 of `fit_recovery --seeds` stopped at twice and four times the truth's
        // objective after 800 replays).
        let (mut best, mut value, mut evaluations, mut lowest) = (zero.clone(), fit_before, 0, f64::INFINITY);
        for (sigma, until) in [(0.5, self.options.max_evals * 3 / 5), (0.15, self.options.max_evals)] {
            let budget = until.saturating_sub(evaluations);
            if budget == 0 {
                continue;
            }
            let (found, found_value, more) = self.minimise(&best, value, sigma, budget, began, &mut |p| {
                lowest = lowest.min(p.best);
                progress(&Progress { evaluations: evaluations + p.evaluations, best: lowest, ..*p })
            })?;
            (best, value, evaluations) = (found, found_value, evaluations + more);
        }
        let (best, fit_after, polished, at_best) = self.polish(&best, value, POLISH_STEPS)?;
        evaluations += polished;
        let (sigma, after) = self.standard_errors(&best, at_best)?;
        let mass_fitted = self.fits_body_mass();
        let params = (0..n)
            .map(|k| {
                let (i, nominal) = (self.active[k], self.nominal[k]);
                let p = &PARAMS[i];
                let std_error = p.error_of(sigma[k]);
                let why_not = (mass_fitted && params::FORCE_SCALE.contains(&p.name))
                    .then(|| "trades with body mass, stall torque, loop gain and gear friction along one valley: weigh the robot (`--weighed-kg`)".to_string());
                FittedParam {
                    name: p.name.into(),
                    unit: p.unit.into(),
                    key: p.key.into(),
                    nominal,
                    fitted: p.value(nominal, best[k]),
                    std_error,
                    relative: matches!(p.map, params::Map::Scale { .. }),
                    bootstrap_max_dev: None,
                    identifiable: std_error.is_finite() && 2.0 * std_error <= p.resolution && why_not.is_none(),
                    why_not,
                }
            })
            .collect();
        let report = FitReport {
            params,
            before_error: SignalErrors::of(&before),
            after_error: SignalErrors::of(&after),
            fit_before,
            fit_after,
            windows_fitted: self.selected(false).len(),
            windows_held_out: self.selected(true).len(),
            evaluations,
            seconds: began.elapsed().as_secs_f64(),
            bootstrap_draws: 0,
            frame_waits_reported: self.waits.iter().flatten().filter(|w| matches!(w, predict::Logged::Wait(_))).count(),
            commands: self.commands.len(),
            weighed: self.options.weighed_kg.map(|kg| (kg, self.model.body_inertial().0)),
        };
        Ok((report, best))
    }

}

/// The fitted windows of one replay, each with its prediction.
type Fitted<'a> = Vec<(&'a Window, Vec<Measured>)>;

/// `f` of each item, each on its own thread (the fit's replays are independent; the OS shares
/// the cores out), in order.
fn in_parallel<T: Sync, R: Send>(items: &[T], f: impl Fn(&T) -> R + Sync) -> Vec<R> {
    std::thread::scope(|s| {
        let f = &f;
        let handles: Vec<_> = items.iter().map(|item| s.spawn(move || f(item))).collect();
        handles.into_iter().map(|h| h.join().unwrap_or_else(|panic| std::panic::resume_unwind(panic))).collect()
    })
}

/// `model` with its body's mass from the robot weighed at `kg` (none: as it is).
fn weighed(model: &RobotModel, kg: Option<f64>) -> Result<RobotModel, SimError> {
    let Some(kg) = kg else { return Ok(model.clone()) };
    let (body, com) = model.body_inertial();
    let others = model.total_mass_kg() - body;
    if !(kg.is_finite() && kg > others) {
        return Err(SimError::OutOfRange {
            field: "the robot's weighed mass".into(),
            value: format!("{kg} kg"),
            expected: format!("more than its other links' {others:.4} kg (the URDF's; the body is the rest)"),
        });
    }
    Ok(model.with_body_inertial(kg - others, com))
}

impl Fitter {
    /// A parametric bootstrap of the fit at `x` — the local standard error sees neither the
    /// objective's valleys nor the predictor's bias: `draws` resamples (the recording's
    /// commands replayed by the fitted twin with `nominal`'s noise and timing, seeds
    /// `nominal.seed + 1 …`), each fitted again as this fit was, from the nominal twin. Returns
    /// each refit's coordinates.
    pub fn bootstrap(&self, rec: &Recording, x: &[f64], nominal: &TwinConfig, draws: usize, progress: &mut dyn FnMut(usize, &Progress)) -> Result<Vec<Vec<f64>>, SimError> {
        (0..draws)
            .map(|b| {
                let (mut twin, model) = self.fitted_twin(x, nominal);
                twin.seed = nominal.seed.wrapping_add(1 + b as u64);
                let resample = known::replay(&twin, &model, rec).map_err(|e| SimError::Fit(format!("bootstrap resample {}: {e}", b + 1)))?;
                let refit = Fitter::new(&resample, nominal, &self.model, self.options.clone())?;
                let zero = vec![0.0; self.active.len()];
                let (best, _, _) = refit.minimise(&zero, refit.objective(&zero), 0.5, self.options.max_evals, Instant::now(), &mut |p| progress(b, p))?;
                Ok(best)
            })
            .collect()
    }

    /// What the bootstrap's `refits` of the fit at `x` say, into `report`: each parameter's
    /// largest distance of a refit from the fit; it stays identifiable only if every refit is
    /// within its resolution of the fit.
    pub fn apply_bootstrap(&self, report: &mut FitReport, x: &[f64], refits: &[Vec<f64>]) {
        for (k, p) in report.params.iter_mut().enumerate() {
            let def = &PARAMS[self.active[k]];
            let dev = refits.iter().map(|r| def.error_of((r[k] - x[k]).abs())).fold(0.0, f64::max);
            p.bootstrap_max_dev = Some(dev);
            p.identifiable &= dev <= def.resolution;
        }
        report.bootstrap_draws = refits.len();
    }

    /// The fitted twin at `x` as a user runs it: the fitted values, with `nominal`'s seed,
    /// measurement noise, sensors and domain randomization (the predictor has none).
    pub fn fitted_twin(&self, x: &[f64], nominal: &TwinConfig) -> (TwinConfig, RobotModel) {
        let (mut fitted, model) = self.candidate(x);
        fitted.seed = nominal.seed;
        fitted.servo_link.readback_noise_rad = nominal.servo_link.readback_noise_rad;
        (fitted.mocap, fitted.imu, fitted.range, fitted.domain_rand) = (nominal.mocap.clone(), nominal.imu.clone(), nominal.range.clone(), nominal.domain_rand.clone());
        (fitted, model)
    }
}

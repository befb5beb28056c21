//! `quaid record` and `quaid fit`: a recording of the robot driven through the excitation
//! script, and the twin fitted to it.

use std::path::{Path, PathBuf};
use std::sync::atomic::Ordering;

use anyhow::{Context, Result};
use quaid_lab::plot::{Line, Panel, curves};
use quaid_lab::twin::{open_link, robot_config, twin_config};
use quaid_learner::TrainConfig;
use quaid_robot::excite::ExcitationConfig;
use quaid_robot::recording::{Header, Recording, SegmentInfo};
use quaid_sim::fit::{FitOptions, FitReport, Fitter, write_fitted};

use super::args::{FitArgs, RecordArgs};
use super::signals::stop_on_signals;

fn load_config(path: &Option<PathBuf>) -> Result<TrainConfig> {
    Ok(match path {
        Some(p) => TrainConfig::load(p)?,
        None => TrainConfig::default(),
    })
}

pub fn record(args: RecordArgs) -> Result<()> {
    anyhow::ensure!(!args.out.exists(), "{} exists; choose another --out (nothing was overwritten)", args.out.display());
    let config = load_config(&args.config)?;
    let script = match &args.script {
        Some(p) => ExcitationConfig::from_toml_str(&std::fs::read_to_string(p).with_context(|| format!("reading the script {}", p.display()))?, &p.display().to_string())?,
        None => ExcitationConfig::default(),
    };
    let twin = twin_config(&config)?;
    let robot = robot_config(&config)?;
    let period = f64::from(twin.physics.control_period_s);
    let plan = script.plan(&robot, period)?;
    let seconds = plan.iter().map(|s| s.targets.len()).sum::<usize>() as f64 * period;
    let link_name = format!("{:?}", config.link.kind).to_lowercase();
    let header = Header::new(&robot, period, &link_name, plan.iter().map(|s| SegmentInfo { name: s.name.clone(), rest_steps: s.rest_steps }).collect());
    let mut link = open_link(&config.link, twin).context("opening the link to the robot")?;
    let stop = stop_on_signals()?;
    let file = std::fs::File::create(&args.out).with_context(|| format!("creating {}", args.out.display()))?;
    eprintln!("recording {} segments ({seconds:.0} s) from robot `{}` over the {link_name} link into {}; Ctrl-C stops (the servos go back to standing)", plan.len(), robot.name, args.out.display());
    let n = plan.len();
    let summary = quaid_robot::record::record(
        link.as_mut(),
        &plan,
        &header,
        std::io::BufWriter::new(file),
        script.tilt_limit_deg,
        config.link.telemetry_timeout(),
        &|| stop.load(Ordering::Relaxed),
        &mut |i, name| eprintln!("  [{:>2}/{n}] {name}", i + 1),
    )
    .with_context(|| format!("writing {}", args.out.display()))?;
    if summary.bad_mocap_frames > 0 {
        eprintln!("warning: {} mocap frame(s) were not finite and were left out", summary.bad_mocap_frames);
    }
    match &summary.stopped {
        None => {
            println!("recorded {} control periods ({:.1} s) into {}", summary.rows, summary.rows as f64 * period, args.out.display());
            Ok(())
        }
        Some(why) => anyhow::bail!("the recording stopped after {} control periods: {why} (what was recorded is in {})", summary.rows, args.out.display()),
    }
}

pub fn fit(args: FitArgs) -> Result<()> {
    let rec = Recording::read(&args.log)?;
    if let Some(why) = rec.footer.as_ref().and_then(|f| f.stopped.as_ref()) {
        eprintln!("note: this recording stopped early: {why}");
    } else if rec.footer.is_none() {
        eprintln!("note: this recording has no footer: the recorder was stopped; fitting the {} periods it holds", rec.rows.len());
    }
    let config = load_config(&args.config)?;
    let twin = twin_config(&config)?;
    let model = twin.robot_model()?;
    let stem = args.log.file_stem().map_or("recording".into(), |s| s.to_string_lossy().into_owned());
    let out = args.out.clone().unwrap_or_else(|| args.log.with_file_name(format!("fit-{stem}")));
    let options = FitOptions { max_evals: args.evals, only: args.only.clone(), weighed_kg: args.weighed_kg, ..FitOptions::default() };
    let fitter = Fitter::new(&rec, &twin, &model, options)?;
    eprintln!(
        "fitting {} windows ({} held out) of {:.0} s to the twin of robot `{}`, ≤ {} predictions, on {} threads",
        fitter.windows.len(),
        fitter.windows.iter().filter(|w| w.held_out).count(),
        rec.rows.len() as f64 * rec.header.control_period_s,
        model.config.name,
        args.evals,
        std::thread::available_parallelism().map_or(1, |n| n.get())
    );
    if fitter.fits_body_mass() {
        eprintln!("the robot not weighed: body mass is fitted, and it, stall torque, loop gain and gear friction will be called not identifiable (weigh it and pass --weighed-kg)");
    }
    let mut shown = 0;
    let (mut report, x) = fitter.run(&mut |p| {
        if p.evaluations >= shown + 100 {
            shown = p.evaluations;
            eprintln!("  {:>5} predictions, best objective {:.3}, {:.0} s", p.evaluations, p.best, p.seconds);
        }
    })?;
    if args.bootstrap > 0 {
        eprintln!("bootstrap: {} resamples from the fitted twin, each refitted ({} predictions each)", args.bootstrap, args.evals);
        let mut shown = (usize::MAX, 0);
        let refits = fitter.bootstrap(&rec, &x, &twin, args.bootstrap, &mut |b, p| {
            if shown.0 != b || p.evaluations >= shown.1 + 100 {
                shown = (b, p.evaluations);
                eprintln!("  resample {}/{}: {:>5} predictions, best objective {:.3}, {:.0} s", b + 1, args.bootstrap, p.evaluations, p.best, p.seconds);
            }
        })?;
        fitter.apply_bootstrap(&mut report, &x, &refits);
    }
    let (fitted, fitted_model) = fitter.fitted_twin(&x, &twin);
    let twin_path = write_fitted(&out, &fitted, &fitted_model, &model, &args.log.display().to_string())?;
    let train_path = write_training_file(&args.config, &out, &fitted)?;
    std::fs::write(out.join("fit.json"), serde_json::to_string_pretty(&report)?)?;
    let md = markdown(&report, &args.log, &twin_path) + &format!("\nTrain on it: `quaid train --config {}`.\n", train_path.display());
    std::fs::write(out.join("fit.md"), &md)?;
    plots(&fitter, &x, &out)?;
    if args.json {
        println!("{}", serde_json::to_string_pretty(&report)?);
    } else {
        print!("{md}");
    }
    Ok(())
}

/// The training file (`--config`, or the embedded default's empty one) with the fitted twin in
/// its `[twin]` section: the fitted robot, latency and foot friction over what it had.
fn write_training_file(config: &Option<PathBuf>, out: &Path, fitted: &quaid_sim::TwinConfig) -> Result<PathBuf> {
    let mut table: toml::Table = match config {
        Some(p) => std::fs::read_to_string(p)?.parse().with_context(|| format!("re-reading {}", p.display()))?,
        None => toml::Table::new(),
    };
    let over: toml::Table = toml::toml! {
        [twin.robot]
        config = (out.join("robot.toml").display().to_string())
        [twin.servo_link]
        latency_s = (f64::from(fitted.servo_link.latency_s))
        [twin.physics]
        ground_friction = (f64::from(fitted.physics.ground_friction))
    };
    quaid_robot::merge_toml(&mut table, over);
    let path = out.join("train.toml");
    let from = config.as_ref().map_or("the default training configuration".into(), |p| p.display().to_string());
    std::fs::write(&path, format!("# {from} on the twin `quaid fit` fitted (its [twin] section; paths from where quaid runs).\n{}", toml::to_string(&table)?))?;
    TrainConfig::load(&path).with_context(|| format!("the training file written, {}, does not load", path.display()))?;
    Ok(path)
}

fn markdown(r: &FitReport, log: &Path, twin: &Path) -> String {
    let mut s = format!("# Fit of the twin to {}\n\n", log.display());
    s += &format!("{} windows fitted, {} held out; {} replays in {:.0} s. Fitted twin: {} (its robot beside it).\n\n", r.windows_fitted, r.windows_held_out, r.evaluations, r.seconds, twin.display());
    s += &match r.frame_waits_reported {
        0 => "Command timing: the robot's telemetry reports no PWM frame waits (`frame_wait_us`); each command predicted at the jitter's mean.\n\n".to_string(),
        n => format!("Command timing: {n} of {} commands replayed with the PWM frame wait the robot reported (the rest, superseded within the control period they were applied in, at its start).\n\n", r.commands),
    };
    s += &match r.weighed {
        Some((kg, body)) => format!("Body mass: from the robot weighed at {kg:.4} kg, {body:.4} kg (the other links' from the URDF), not fitted.\n\n"),
        None if r.params.iter().any(|p| p.name == "body mass") => {
            "Body mass: fitted, the robot not weighed (`--weighed-kg`): body mass, stall torque, loop gain and gear friction scaled alike change a recording little, so none of them is called identifiable; weigh the robot to have them.\n\n".into()
        }
        None => String::new(),
    };
    if !r.before_error.rms.iter().any(|(name, _, _)| name == "supply voltage") {
        s += "Supply voltage: the robot's telemetry reports none (`supply_v`); the supply resistance is fitted from its effect on the servos alone.\n\n";
    }
    s += "| parameter | nominal | fitted | ± (1 s.e.) | bootstrap: refits within | |\n|---|---|---|---|---|---|\n";
    let terms = |p: &quaid_sim::fit::FittedParam, v: f64| if !v.is_finite() { "∞".into() } else if p.relative { format!("{:.1} %", 100.0 * v) } else { format!("{:.4} {}", v, p.unit) };
    for p in &r.params {
        let verdict = match (&p.why_not, p.identifiable) {
            (Some(why), _) => format!("not identifiable: {why}"),
            (None, true) => "identifiable".into(),
            (None, false) => "not identifiable from this recording".into(),
        };
        let boot = p.bootstrap_max_dev.map_or("—".into(), |d| terms(p, d));
        s += &format!("| {} ({}) | {:.4} | {:.4} | {} | {boot} | {verdict} |\n", p.name, p.unit, p.nominal, p.fitted, terms(p, p.std_error));
    }
    s += "\n\"Identifiable\": this recording pins the value within its resolution (two local standard errors";
    if r.bootstrap_draws > 0 {
        s += &format!(", and each of {} bootstrap refits within the resolution of the fit", r.bootstrap_draws);
    }
    s += "). A twin that differs from the robot in what is not fitted can still pin a wrong value.\n";
    s += "\nPrediction error on the held-out windows (RMS, each signal averaged over 5 control periods):\n\n| signal | nominal twin | fitted twin | ratio |\n|---|---|---|---|\n";
    for ((name, unit, before), (_, _, after)) in r.before_error.rms.iter().map(|(a, b, c)| (a, b, *c)).zip(r.after_error.rms.iter().map(|(a, b, c)| (a, b, *c))) {
        s += &format!("| {name} ({unit}) | {before:.4} | {after:.4} | {:.2} |\n", before / after.max(1e-12));
    }
    s += &format!("| objective | {:.3} | {:.3} | {:.2} |\n", r.before_error.objective, r.after_error.objective, r.before_error.objective / r.after_error.objective.max(1e-12));
    s
}

/// Measured against predicted (nominal and fitted) on the first held-out window: one joint's
/// position, its current, the body's height and yaw.
fn plots(fitter: &Fitter, x: &[f64], out: &Path) -> Result<()> {
    let zero = vec![0.0; x.len()];
    // The two replays at once (both cores).
    let (before, after) = std::thread::scope(|s| {
        let before = s.spawn(|| fitter.predict(&zero, true));
        let after = fitter.predict(x, true);
        (before.join().unwrap_or_else(|panic| std::panic::resume_unwind(panic)), after)
    });
    let ((windows, before), (_, after)) = (before?, after?);
    let Some(w) = windows.first() else { return Ok(()) };
    let joint = 1; // fl knee: loaded standing, in every segment that moves
    let series = |f: &dyn Fn(&quaid_sim::fit::problem::Measured) -> Option<f32>, rows: &[quaid_sim::fit::problem::Measured]| -> Vec<(f64, f64)> {
        rows.iter().enumerate().filter_map(|(k, r)| f(r).map(|v| (k as f64 * 0.05, f64::from(v)))).collect()
    };
    let panel = |title: &str, f: &dyn Fn(&quaid_sim::fit::problem::Measured) -> Option<f32>| Panel {
        title: title.into(),
        lines: vec![
            Line { label: "measured".into(), points: series(f, &w.rows) },
            Line { label: "nominal twin".into(), points: series(f, &before[0]) },
            Line { label: "fitted twin".into(), points: series(f, &after[0]) },
        ],
    };
    let mut panels = vec![
        panel("fl knee (rad)", &|r| Some(r.joints_rad[joint])),
        panel("fl knee current (A)", &|r| Some(r.current_a[joint])),
        panel("body height change (mm)", &|r| r.pose.map(|p| 1000.0 * p[2])),
        panel("body yaw change (rad)", &|r| r.pose.map(|p| p[5])),
    ];
    if w.rows.iter().any(|r| r.supply_v.is_some()) {
        panels.push(panel("supply voltage (V)", &|r| r.supply_v));
    }
    curves(&out.join(format!("fit-{}", w.segment.replace(' ', "-"))), "time in the window (s)", &panels)?;
    Ok(())
}

//! `quaid`: the command line of the quaid system.

use std::path::PathBuf;

use anyhow::{Context, Result};
use clap::{Parser, Subcommand, ValueEnum};
use quaid_learner::{RunDir, TrainConfig, TrainOptions};
use quaid_sim::report::{Summary, run_script};
use quaid_sim::scripted::Script;
use quaid_sim::device::{self, Clock};
use quaid_learner::twin::{open_env, robot_config, twin_config};
use quaid_robot::mqtt::{LinkConfig, LinkKind, TlsFiles};
use quaid_sim::{Twin, TwinConfig};

/// mimalloc, not glibc's malloc: the fused TD3 update allocates and frees a few MB per update,
/// which glibc hands back to the OS and faults in again each time (the bf16 update ran 1.7×
/// faster with mimalloc: BENCHMARKS.md).
#[global_allocator]
static ALLOCATOR: mimalloc::MiMalloc = mimalloc::MiMalloc;

#[derive(Parser)]
#[command(name = "quaid", version, about = "Train a low-cost servo quadruped to walk in a commanded direction, on its digital twin or on the real robot.")]
struct Cli {
    #[command(subcommand)]
    command: Command,
}

#[derive(Subcommand)]
enum Command {
    /// Run the twin in-process with a scripted command source and report what the body did.
    Sim(SimArgs),
    /// Train a policy with R-TD3 (on the in-process twin unless the configuration says otherwise).
    Train(TrainArgs),
    /// Run the twin as a networked robot: the device side of robot/PROTOCOL.md over MQTT.
    Twin(TwinArgs),
    /// Run a saved policy without exploration and report the test-round figures.
    Eval(EvalArgs),
    /// Test a finished run's candidate checkpoints (its best test rounds) again and copy the best
    /// by mean return to RUN/checkpoints/selected (what a run does when it ends, on the twin or
    /// robot that trained it; this uses a twin of --seed, or the run's robot).
    Select {
        /// The run directory.
        run: PathBuf,
        /// Rounds of test episodes per candidate (default: the run's run.selection_rounds).
        #[arg(long)]
        rounds: Option<usize>,
        /// Seed of the twin (default 2000: neither a training nor an evaluation seed).
        #[arg(long, default_value_t = 2000)]
        seed: u64,
    },
    /// Follow a course with a saved policy or the scripted walker (a new heading toward the
    /// next waypoint every period_s) and write validation.json, trajectory.csv and its picture.
    Validate(ValidateArgs),
    /// The paper's study in one command: for each strategy and seed, train, validate the best
    /// policy on every course, and write tables, learning curves and trajectories into one
    /// folder. A stopped experiment continues where it stopped.
    Experiment {
        /// The experiment file (the paper's: learner/configs/experiment.toml).
        #[arg(long, default_value = "learner/configs/experiment.toml")]
        config: PathBuf,
        /// A scaled-down version end to end in a few minutes (the file's [quick] section).
        #[arg(long)]
        quick: bool,
        /// Output folder (default: runs/experiment-<name>[-quick]).
        #[arg(long)]
        out: Option<PathBuf>,
        /// Only redraw the report from the runs finished so far (validating those not yet
        /// validated); train nothing. Safe while the experiment runs.
        #[arg(long)]
        report: bool,
    },
    /// Print a markdown table of finished runs, grouped by name without `-seedN` (mean ± sd).
    Summarize {
        /// Run directories.
        #[arg(required = true)]
        runs: Vec<PathBuf>,
    },
    /// Draw a run's learning curve (its tests.csv) as RUN/learning_curve.{svg,png}.
    Plot {
        /// A run directory (its tests.csv), a tests.csv file, or a folder holding `*tests.csv`
        /// files in it or its subfolders (learner/results): each is drawn beside itself as
        /// `…learning_curve.svg`.
        run: PathBuf,
    },
}

#[derive(clap::Args)]
struct TrainArgs {
    /// Training configuration TOML (default: the embedded one, the paper's setup; a file only
    /// needs what it changes). Shipped: learner/configs/paper-{yaw,uniform,normal}.toml.
    #[arg(long)]
    config: Option<PathBuf>,
    /// Training steps (default: episodes × episode_steps from the configuration).
    #[arg(long)]
    steps: Option<u64>,
    /// Seed (overrides the configuration's; also seeds the twin).
    #[arg(long)]
    seed: Option<u64>,
    /// Run directory (default: runs/<config name>-seed<seed>). An existing run is never overwritten.
    #[arg(long)]
    out: Option<PathBuf>,
    /// No progress bar.
    #[arg(long)]
    quiet: bool,
    /// Continue the stopped, killed or finished run in this directory from its resumable
    /// checkpoint, with its own configuration (--steps: the new total).
    #[arg(long, conflicts_with_all = ["config", "seed", "out"])]
    resume: Option<PathBuf>,
}

#[derive(clap::Args)]
struct EvalArgs {
    /// A checkpoint directory (RUN/checkpoints/best, …, or a shipped policy under
    /// learner/results/policies/); its config.toml is the one inside it, else the run's two levels
    /// up, unless --config names one.
    #[arg(long)]
    checkpoint: PathBuf,
    /// The training configuration the policy was trained with (default: the run's config.toml).
    #[arg(long)]
    config: Option<PathBuf>,
    /// Rounds of test episodes (one episode per heading offset each).
    #[arg(long, default_value_t = 1)]
    episodes: usize,
    /// Seed of the twin (a fresh one: not the training seed unless you ask for it).
    #[arg(long, default_value_t = 1000)]
    seed: u64,
    /// Heading offsets from the current yaw, degrees (default: the run's test offsets).
    #[arg(long, value_delimiter = ',', allow_hyphen_values = true)]
    heading_offsets: Option<Vec<f64>>,
    /// Also write the result as JSON here.
    #[arg(long)]
    json: Option<PathBuf>,
}

#[derive(clap::Args)]
struct ValidateArgs {
    /// A checkpoint directory, as for `quaid eval`.
    #[arg(long, required_unless_present = "walker")]
    checkpoint: Option<PathBuf>,
    /// No policy: the scripted steering walker (the reference gait, its stride per side set from
    /// the yaw error) follows the course — a check of the robot, the link and the course.
    #[arg(long, conflicts_with = "checkpoint")]
    walker: bool,
    /// Also render the run with wgpu: topdown.png (course, path, robot) and robot.gif (the
    /// body in 3D, following it). Needs a graphics adapter (Mesa's software one will do).
    #[arg(long)]
    render: bool,
    /// The training configuration the policy was trained with (default: as `quaid eval` finds it).
    #[arg(long)]
    config: Option<PathBuf>,
    /// A built-in course (line, quasi_circle, figure_eight) or a TOML / CSV file of waypoints.
    #[arg(long)]
    course: String,
    /// Seconds between headings (the paper: 5).
    #[arg(long, default_value_t = 5.0)]
    period_s: f64,
    /// Give up after this long (robot clock), seconds.
    #[arg(long, default_value_t = 180.0)]
    max_time_s: f64,
    /// Seed of the twin.
    #[arg(long, default_value_t = 1000)]
    seed: u64,
    /// Where to write validation.json and trajectory.csv (default: runs/validate-<course>).
    #[arg(long)]
    out: Option<PathBuf>,
    /// Replace the validation already in --out (without it, one there is never overwritten).
    #[arg(long)]
    overwrite: bool,
}

#[derive(clap::Args)]
struct TwinArgs {
    /// Broker URL: mqtt://HOST:PORT, or mqtts://HOST:PORT for TLS.
    #[arg(long)]
    broker: String,
    /// Robot id ([a-z0-9_-]{1,32}); topics are quaid/ID/...
    #[arg(long)]
    robot: String,
    /// Twin configuration TOML (its [device] section sets the watchdog, e-stop and network).
    #[arg(long)]
    config: Option<PathBuf>,
    /// lockstep: one control period per command (deterministic); realtime: the wall clock.
    #[arg(long, value_enum, default_value_t = ClockArg::Lockstep)]
    clock: ClockArg,
    /// Seed (overrides the configuration's).
    #[arg(long)]
    seed: Option<u64>,
    /// Broker user name.
    #[arg(long)]
    username: Option<String>,
    /// Environment variable that holds the broker password.
    #[arg(long, requires = "username")]
    password_env: Option<String>,
    /// CA certificate (PEM) for mqtts://; default: the system roots.
    #[arg(long)]
    ca: Option<PathBuf>,
    /// Client certificate and key (PEM) for mutual TLS.
    #[arg(long, requires = "key")]
    cert: Option<PathBuf>,
    #[arg(long, requires = "cert")]
    key: Option<PathBuf>,
}

#[derive(Clone, Copy, ValueEnum)]
enum ClockArg {
    Lockstep,
    Realtime,
}

#[derive(clap::Args)]
struct SimArgs {
    /// Twin configuration TOML (default: the embedded one; a file only needs what it changes).
    #[arg(long)]
    config: Option<PathBuf>,
    /// Scripted command source.
    #[arg(long, value_enum, default_value_t = Gait::Trot)]
    gait: Gait,
    /// Simulated time to run, seconds.
    #[arg(long, default_value_t = 10.0)]
    duration: f64,
    /// Seed (overrides the configuration's).
    #[arg(long)]
    seed: Option<u64>,
    /// Print the summary as JSON.
    #[arg(long)]
    json: bool,
    /// Write the body trajectory (simulator truth, one row per control period) to this CSV.
    #[arg(long)]
    csv: Option<PathBuf>,
    /// Also print the torque margin per joint, standing and in the reference gait (two more runs).
    #[arg(long)]
    margin: bool,
}

#[derive(Clone, Copy, ValueEnum)]
enum Gait {
    /// Neutral commands: hold the standing pose.
    Stand,
    /// The configuration's [gait] section (a trot by default): the reference gait, open loop.
    Trot,
    /// The same gait as a crawl: one leg at a time, duty 0.75, at 1 Hz (at the trot's 1.5 Hz its
    /// quarter-cycle swing would ask 9.1 rad/s of servos rated 7.5).
    Crawl,
}

fn main() -> Result<std::process::ExitCode> {
    #[cfg(feature = "render")]
    quiet_vulkan_device_select();
    match dispatch(Cli::parse().command) {
        // A stop on request is not a failure: say where it stopped and how to go on (no
        // "Error:", no backtrace), and exit as a process stopped by Ctrl-C does.
        Err(e) if matches!(e.downcast_ref::<quaid_learner::LearnerError>(), Some(quaid_learner::LearnerError::Stopped)) => {
            eprintln!("{e}");
            Ok(std::process::ExitCode::from(130))
        }
        done => done.map(|()| std::process::ExitCode::SUCCESS),
    }
}

/// Mesa's Vulkan device-select layer asks Wayland for the display's GPU when the renderer starts,
/// and on a machine without a session (no `XDG_RUNTIME_DIR`: a server, CI) libwayland prints
/// "error: XDG_RUNTIME_DIR is invalid" for each probe, though rendering works. With no display
/// there is nothing to select for: the layer is skipped (`NODEVICE_SELECT`), unless set already.
#[cfg(feature = "render")]
fn quiet_vulkan_device_select() {
    if std::env::var_os("XDG_RUNTIME_DIR").is_none() && std::env::var_os("NODEVICE_SELECT").is_none() {
        // SAFETY: the first thing main does, before any other thread exists.
        unsafe { std::env::set_var("NODEVICE_SELECT", "1") };
    }
}

fn dispatch(command: Command) -> Result<()> {
    match command {
        Command::Sim(args) => sim(args),
        Command::Train(args) => train(args),
        Command::Twin(args) => twin(args),
        Command::Eval(args) => eval(args),
        Command::Select { run, rounds, seed } => select(&run, rounds, seed),
        Command::Summarize { runs } => {
            // A run still going (or failed) has no summary yet: say so and leave it out.
            let figures: Vec<_> = runs
                .iter()
                .filter_map(|r| quaid_learner::report::RunFigures::load(r).map_err(|e| eprintln!("left out: {e:#}")).ok())
                .collect();
            anyhow::ensure!(!figures.is_empty(), "none of the runs has finished");
            print!("{}", quaid_learner::report::markdown(&figures));
            Ok(())
        }
        Command::Plot { run } => plot(&run),
        Command::Validate(args) => validate(args),
        Command::Experiment { config, quick, out, report } => experiment(&config, quick, out, report),
    }
}

fn experiment(path: &std::path::Path, quick: bool, out: Option<PathBuf>, report: bool) -> Result<()> {
    let (config, base_dir) = quaid_learner::experiment::ExperimentConfig::load(path)?;
    let out = out.unwrap_or_else(|| PathBuf::from(format!("runs/experiment-{}{}", config.name, if quick { "-quick" } else { "" })));
    if report {
        let done = quaid_learner::experiment::report_only(&config, &base_dir, &out, quick)?;
        let seeds = if quick { config.quick.seeds.len() } else { config.seeds.len() };
        println!("{} of {} runs finished (and validated); the report: {}", done.len(), config.strategies.len() * seeds, out.join("summary.md").display());
        return Ok(());
    }
    let seeds = if quick { config.quick.seeds.len() } else { config.seeds.len() };
    eprintln!("experiment `{}`{}: {} strategies × {} seeds, {} at a time, into {}", config.name, if quick { " (quick)" } else { "" }, config.strategies.len(), seeds, config.jobs, out.display());
    let results = quaid_learner::experiment::run(&config, &base_dir, &out, quick, Some(stop_on_signals()?))?;
    println!("{} runs trained and validated; the report: {}", results.len(), out.join("summary.md").display());
    Ok(())
}

/// Every `*tests.csv` under `dir`, its subfolders included.
fn find_tests(dir: &std::path::Path, found: &mut Vec<PathBuf>) -> Result<()> {
    for entry in std::fs::read_dir(dir).with_context(|| format!("reading {}", dir.display()))? {
        let p = entry?.path();
        if p.is_dir() {
            find_tests(&p, found)?;
        } else if p.file_name().is_some_and(|n| n.to_string_lossy().ends_with("tests.csv")) {
            found.push(p);
        }
    }
    Ok(())
}

/// Draws each tests.csv that `path` names or holds (in any subfolder) as the learning curve beside it.
fn plot(path: &std::path::Path) -> Result<()> {
    let files: Vec<PathBuf> = if path.is_file() {
        vec![path.to_path_buf()]
    } else if path.join("tests.csv").is_file() {
        vec![path.join("tests.csv")]
    } else {
        anyhow::ensure!(path.is_dir(), "{} is neither a run directory nor a tests.csv", path.display());
        let mut found = Vec::new();
        find_tests(path, &mut found)?;
        found.sort();
        anyhow::ensure!(!found.is_empty(), "{} holds no tests.csv and no *tests.csv files (searched its subfolders too)", path.display());
        found
    };
    for file in files {
        let rounds = quaid_learner::logs::read_tests(&file)?;
        let name = file.file_name().map(|n| n.to_string_lossy().replace("tests.csv", "learning_curve")).unwrap_or_default();
        let [svg, png] = quaid_learner::plot::curves(&file.with_file_name(name), "training steps", &quaid_learner::logs::curve_panels(&[("run".into(), rounds.clone())]))?;
        println!("{} drawn in {} and {}", count(rounds.len() as u64, "test round"), svg.display(), png.display());
    }
    Ok(())
}

/// "1 step", "2 steps".
fn count(n: impl Into<u64>, what: &str) -> String {
    let n = n.into();
    if n == 1 { format!("1 {what}") } else { format!("{n} {what}s") }
}

/// The training configuration of a checkpoint: `--config`, else the one inside it (a shipped
/// policy), else the run's: two levels up (`RUN/checkpoints/best`), three for a candidate
/// (`RUN/checkpoints/candidates/step-N`).
fn checkpoint_config(checkpoint: &std::path::Path, config: &Option<PathBuf>) -> Result<TrainConfig> {
    check_checkpoint(checkpoint)?;
    let config_path = match config {
        Some(p) => p.clone(),
        None => ["config.toml", "../../config.toml", "../../../config.toml"].iter().map(|p| checkpoint.join(p)).find(|p| p.is_file()).unwrap_or_else(|| checkpoint.join("../../config.toml")),
    };
    TrainConfig::load(&config_path).with_context(|| format!("the run's configuration (pass --config if {} is not it)", config_path.display()))
}

/// A checkpoint folder is named, not a run's, and it holds a policy: say which mistake it is
/// before anything is loaded.
fn check_checkpoint(checkpoint: &std::path::Path) -> Result<()> {
    let shown = checkpoint.display();
    let run = RunDir::new(checkpoint);
    if run.config().is_file() && run.best().parent().is_some_and(|c| c.is_dir()) {
        anyhow::bail!("{shown} is a run, not a checkpoint: pass one of its checkpoints, e.g. --checkpoint {}", run.best().display());
    }
    if !checkpoint.exists() && !quaid_learner::checkpoint::previous(checkpoint).exists() {
        let hint = match checkpoint.file_name().and_then(|n| n.to_str()) {
            Some("selected") => format!(" (a run writes `selected` when it finishes; a stopped run has {} and `latest`)", checkpoint.with_file_name("best").display()),
            _ => String::new(),
        };
        anyhow::bail!("there is no checkpoint at {shown}{hint}");
    }
    anyhow::ensure!(
        checkpoint.join("actor.bpk").is_file() || quaid_learner::checkpoint::previous(checkpoint).join("actor.bpk").is_file(),
        "{shown} holds no checkpoint (no actor.bpk): a checkpoint is a run's checkpoints/best, latest, selected or candidates/step-N, or a shipped policy"
    );
    Ok(())
}

/// Fails now, not after a long evaluation, where `path` cannot be written: its folder must exist.
fn check_writable(path: &std::path::Path) -> Result<()> {
    let dir = path.parent().filter(|d| !d.as_os_str().is_empty()).unwrap_or(std::path::Path::new("."));
    anyhow::ensure!(dir.is_dir(), "cannot write {}: the folder {} does not exist", path.display(), dir.display());
    anyhow::ensure!(!path.is_dir(), "cannot write {}: it is a folder", path.display());
    Ok(())
}

fn validate(args: ValidateArgs) -> Result<()> {
    let course = quaid_learner::course::Course::load(&args.course)?;
    let follow = quaid_learner::course::FollowConfig { period_s: args.period_s, ..Default::default() };
    follow.validate()?;
    let config = match &args.checkpoint {
        Some(checkpoint) => checkpoint_config(checkpoint, &args.config)?,
        None => args.config.as_deref().map_or_else(|| Ok(TrainConfig::default()), TrainConfig::load)?,
    };
    let out = args.out.clone().unwrap_or_else(|| PathBuf::from(format!("runs/validate-{}", course.name)));
    anyhow::ensure!(
        args.overwrite || !out.join("validation.json").exists(),
        "{} already holds a validation: choose another --out, or replace it with --overwrite (nothing was written)",
        out.display()
    );
    #[cfg(feature = "render")]
    let frame_every_s = if args.render { quaid_learner::render::FRAME_EVERY_S } else { 0.0 };
    #[cfg(not(feature = "render"))]
    let frame_every_s = {
        anyhow::ensure!(!args.render, "--render needs quaid built with the `render` feature (cargo build -p quaid-learner --features render)");
        0.0
    };
    let v = match &args.checkpoint {
        Some(checkpoint) => quaid_learner::experiment::validate_policy(&config, checkpoint, &course, &follow, args.max_time_s, args.seed, frame_every_s)?,
        None => quaid_learner::experiment::validate_walker(&config, &course, &follow, args.max_time_s, args.seed, frame_every_s)?,
    };
    v.save(&out)?;
    println!(
        "{}: {} — {}/{} waypoints in {:.1} s, {} intervention(s), path {:.2} m, cross-track mean {:.3} m, max {:.3} m{}",
        course.name,
        if v.completed { "completed" } else { "not completed" },
        v.waypoints_reached,
        v.waypoints,
        v.time_s,
        v.interventions,
        v.path_m,
        v.cross_track_mean_m,
        v.cross_track_max_m,
        v.stopped.as_ref().map(|s| format!(" ({s})")).unwrap_or_default()
    );
    println!("written: validation.json, trajectory.csv, trajectory.svg, trajectory.png in {}", out.display());
    #[cfg(feature = "render")]
    if args.render {
        // Everything above is written whether or not there is an adapter.
        let written = quaid_learner::render::render_validation(&v, &out).context("rendering the run (everything else is written)")?;
        println!("rendered: {}", written.iter().map(|p| p.display().to_string()).collect::<Vec<_>>().join(", "));
    }
    Ok(())
}

fn eval(args: EvalArgs) -> Result<()> {
    if let Some(path) = &args.json {
        check_writable(path)?;
    }
    let mut config = checkpoint_config(&args.checkpoint, &args.config)?;
    // The policy's encoder and networks are rebuilt with the training seed's shapes, then loaded;
    // only the twin gets the evaluation seed.
    let mut twin = twin_config(&config)?;
    twin.seed = args.seed;
    let offsets = args.heading_offsets.clone().unwrap_or_else(|| config.run.test_heading_offsets_deg.clone());
    config.run.test_heading_offsets_deg = offsets.clone();
    let mut env = open_env(&config, twin)?;
    let result = quaid_learner::evaluate(&config, &mut env, &args.checkpoint, &offsets, args.episodes)?;
    for (i, r) in result.rounds.iter().enumerate() {
        println!("round {i}: {}", describe(r));
    }
    println!("mean over {} round(s) at offsets {offsets:?}°: {}", result.rounds.len(), describe(&result.mean));
    if let Some(path) = &args.json {
        std::fs::write(path, serde_json::to_string_pretty(&result)?).with_context(|| format!("writing {}", path.display()))?;
    }
    Ok(())
}

fn select(run: &std::path::Path, rounds: Option<usize>, seed: u64) -> Result<()> {
    let run = RunDir::new(run);
    let config = TrainConfig::load(&run.config()).with_context(|| format!("{} holds no run", run.path().display()))?;
    let rounds = rounds.unwrap_or(config.run.selection_rounds);
    anyhow::ensure!(rounds > 0, "--rounds must be at least 1 (the run's run.selection_rounds is 0)");
    let mut twin = twin_config(&config)?;
    twin.seed = seed;
    let mut env = open_env(&config, twin)?;
    let (candidates, chosen) = quaid_learner::select(&config, &mut env, &run, rounds, true)?;
    let c = &candidates[chosen];
    println!("selected the candidate after step {} (test return {:.2}): over {rounds} new rounds {}", c.retest.after_step, c.test.mean_return, describe(&c.retest));
    println!("written: {}, {}", run.selected().display(), run.selection().display());
    Ok(())
}

/// A test round in one line: return, distance, |yaw error|, interventions by kind.
fn describe(r: &quaid_learner::TestRound) -> String {
    let get = |n: &str| quaid_learner::report::metric(r, n);
    format!(
        "return {:.2}, distance along the heading {:.3} m, mean |yaw error| {:.1}°, interventions {:.2} (falls {:.2}, stuck {:.2}, exits {:.2})",
        r.mean_return,
        get("distance_m"),
        get("yaw_error_abs_rad").to_degrees(),
        get("interventions"),
        get("falls"),
        get("stuck"),
        get("exits")
    )
}

fn train(args: TrainArgs) -> Result<()> {
    anyhow::ensure!(args.steps != Some(0), "--steps must be at least 1 (nothing was created)");
    let (mut config, out) = match &args.resume {
        Some(dir) => {
            anyhow::ensure!(dir.exists(), "--resume {}: it does not exist", dir.display());
            let saved = RunDir::new(dir).config();
            anyhow::ensure!(saved.is_file(), "{} holds no run to resume (no config.toml)", dir.display());
            (TrainConfig::load(&saved)?, dir.clone())
        }
        None => {
            let mut config = match &args.config {
                Some(path) => TrainConfig::load(path)?,
                None => TrainConfig::default(),
            };
            if let Some(seed) = args.seed {
                config.seed = seed;
            }
            let name = args.config.as_ref().and_then(|p| p.file_stem()).map_or("default".into(), |s| s.to_string_lossy().into_owned());
            let out = args.out.clone().unwrap_or_else(|| PathBuf::from(format!("runs/{name}-seed{}", config.seed)));
            anyhow::ensure!(!RunDir::new(&out).config().exists(), "{} already holds a run; choose another --out, or go on with it: --resume {} (nothing was overwritten)", out.display(), out.display());
            (config, out)
        }
    };
    // The run saves the twin's resolved settings, not just the file's overrides, and the gait's
    // lengths as used (those derived from the legs too).
    let twin = twin_config(&config)?;
    config.twin = toml::Table::try_from(&twin).context("re-encoding the twin configuration")?;
    let robot = robot_config(&config)?;
    if config.action.mode == quaid_learner::config::ActionMode::Gait {
        config.gait = config.gait.for_robot(&robot)?;
    }
    let mut env = open_env(&config, twin)?;
    let on = match config.link.kind {
        LinkKind::InProcess => "the in-process twin".to_string(),
        LinkKind::Mqtt => format!("robot `{}` via {}", config.link.robot, config.link.broker),
    };
    let stop = stop_on_signals()?;
    env.stop_on(stop.clone());
    let options = TrainOptions { steps: args.steps, progress: !args.quiet, stop: Some(stop), ..Default::default() };
    let summary = if args.resume.is_some() {
        eprintln!("resuming {} on {on} ({:?} schedule, {} heading resets)", out.display(), config.run.schedule, config.heading.name());
        quaid_learner::resume(&config, &mut env, &out, &options)?
    } else {
        let steps = args.steps.unwrap_or(config.total_steps());
        eprintln!("training {steps} steps on {on} ({:?} schedule, {} heading resets) into {}", config.run.schedule, config.heading.name(), out.display());
        quaid_learner::train(&config, &mut env, &out, &options)?
    };
    println!(
        "{}, {}, {} in {:.0} s ({:.0} steps/s)",
        count(summary.steps, "step"),
        count(summary.episodes as u64, "episode"),
        count(summary.updates, "update"),
        summary.wall_s,
        summary.steps_per_s
    );
    if let Some(best) = &summary.best {
        println!("best test (after step {}): {}", best.after_step, describe(best));
    }
    if let Some(selected) = &summary.selected {
        println!("selected (checkpoints/selected, after step {}), over {} new rounds: {}", selected.after_step, config.run.selection_rounds, describe(selected));
    }
    let counters = env.counters();
    println!(
        "link: {} mocap gaps, {} mocap frames refused, {} unacknowledged commands, {} interventions, {} outages ridden out ({:.1} s)",
        counters.mocap_missing, counters.mocap_rejected, counters.unacknowledged, counters.interventions, counters.outages, counters.outage_s
    );
    println!("run saved in {}", out.display());
    Ok(())
}

fn twin(args: TwinArgs) -> Result<()> {
    let mut config = match &args.config {
        Some(path) => TwinConfig::load(path)?,
        None => TwinConfig::default(),
    };
    if let Some(seed) = args.seed {
        config.seed = seed;
    }
    let link = LinkConfig {
        kind: LinkKind::Mqtt,
        broker: args.broker,
        robot: args.robot,
        username: args.username,
        password_env: args.password_env,
        tls: TlsFiles { ca: args.ca, cert: args.cert, key: args.key },
        ..LinkConfig::default()
    };
    let broker = link.broker_config()?;
    let clock = match args.clock {
        ClockArg::Lockstep => Clock::Lockstep,
        ClockArg::Realtime => Clock::Realtime,
    };
    let twin = Twin::from_config(config).context("building the twin")?;
    eprintln!("quaid twin: robot `{}` on {} ({:?} clock); stop with Ctrl-C", link.robot, link.broker, clock);
    // Runs until Ctrl-C or SIGTERM: it then publishes its offline status itself and
    // disconnects (a crash leaves that to the broker's last will).
    let stop = stop_on_signals()?;
    device::run(twin, &broker, &link.robot, clock, &stop)?;
    eprintln!("quaid twin: stopped, offline status published");
    Ok(())
}

/// A flag that Ctrl-C or SIGTERM sets, for a clean stop at the next step; a second Ctrl-C or
/// SIGTERM ends the process at once.
fn stop_on_signals() -> Result<std::sync::Arc<std::sync::atomic::AtomicBool>> {
    use signal_hook::consts::{SIGINT, SIGTERM};
    use std::sync::atomic::Ordering;
    let flag = std::sync::Arc::new(std::sync::atomic::AtomicBool::new(false));
    for signal in [SIGINT, SIGTERM] {
        signal_hook::flag::register_conditional_shutdown(signal, 130, flag.clone()).context("installing a signal handler")?;
        signal_hook::flag::register(signal, flag.clone()).context("installing a signal handler")?;
    }
    // The handler cannot print: a watcher says at once that the stop was heard.
    let watched = flag.clone();
    std::thread::Builder::new()
        .name("stop watcher".into())
        .spawn(move || {
            while !watched.load(Ordering::Relaxed) {
                std::thread::sleep(std::time::Duration::from_millis(100));
            }
            eprintln!("stopping cleanly (Ctrl-C again quits at once)");
        })
        .context("starting the stop watcher")?;
    Ok(flag)
}

fn sim(args: SimArgs) -> Result<()> {
    let mut config = match &args.config {
        Some(path) => TwinConfig::load(path)?,
        None => TwinConfig::default(),
    };
    if let Some(seed) = args.seed {
        config.seed = seed;
    }
    anyhow::ensure!(args.duration.is_finite() && args.duration > 0.0, "--duration must be a positive number of seconds, got {}", args.duration);
    if let Gait::Crawl = args.gait {
        config.gait.pattern = quaid_robot::GaitPattern::Crawl;
        config.gait.duty = 0.75;
        config.gait.frequency_hz = 1.0;
    }
    let gait = config.gait.clone();
    let margin_config = args.margin.then(|| config.clone());
    let mut twin = Twin::from_config(config).context("building the twin")?;
    let margin = margin_config.map(|c| quaid_sim::margin::stand_and_gait(&c, twin.robot())).transpose().context("measuring the torque margin")?;
    let script = match args.gait {
        Gait::Stand => Script::Stand,
        Gait::Trot | Gait::Crawl => Script::walk(&gait, &twin.robot().config)?,
    };
    if let (Script::Walk(w), false) = (&script, args.json) {
        let (p, mm) = (&w.gait.params, |v: Option<f64>| v.unwrap_or(0.0) * 1000.0);
        println!(
            "gait             {:?} at {} Hz: stride {:.0} mm, lift {:.0} mm, hip {:.0} mm above the foot; the servos' fastest turn {:.2} rad/s (rated {:.2})",
            p.pattern, p.frequency_hz, mm(p.stride_m), mm(p.lift_m), mm(p.height_m), w.gait.peak_joint_speed(), twin.robot().config.servo.rated_speed_rad_s()
        );
    }
    let mut rows = String::from("t_s,x_m,y_m,z_m,yaw_rad,tilt_rad\n");
    let summary = run_script(&mut twin, &script, args.duration, |t| {
        let [x, y, z] = t.position_m;
        rows.push_str(&format!("{:.3},{x},{y},{z},{},{}\n", t.time_s, t.yaw_rad, t.tilt_rad));
    });
    if let Some(path) = &args.csv {
        std::fs::write(path, rows).with_context(|| format!("writing the trajectory to {}", path.display()))?;
    }
    if args.json {
        println!("{}", serde_json::to_string_pretty(&summary)?);
    } else {
        print_summary(&summary);
    }
    if let Some([stand, walk]) = margin {
        let table = quaid_sim::margin::table(&stand, &walk);
        if args.json { eprint!("{table}") } else { print!("{table}") }
    }
    Ok(())
}

fn print_summary(s: &Summary) {
    println!("simulated        {:.1} s ({} control steps)", s.simulated_s, s.control_steps);
    println!("distance         {:.3} m ({:+.3} m along the start heading)", s.distance_m, s.forward_m);
    println!("height           mean {:.4} m, min {:.4} m (nominal {:.4} m)", s.mean_height_m, s.min_height_m, s.nominal_height_m);
    println!("max tilt         {:.1}°", s.max_tilt_deg);
    println!("interventions    {}", s.interventions);
    println!("speed            {:.0} control steps/s, {:.0}× real time", s.control_steps_per_s, s.real_time_factor);
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn a_checkpoint_finds_its_runs_configuration() {
        let run = std::env::temp_dir().join(format!("quaid-checkpoint-config-{}", std::process::id()));
        let candidate = run.join("checkpoints/candidates/step-5");
        std::fs::create_dir_all(&candidate).unwrap();
        std::fs::create_dir_all(run.join("checkpoints/best")).unwrap();
        for dir in [run.join("checkpoints/best"), candidate.clone()] {
            std::fs::write(dir.join("actor.bpk"), b"").unwrap();
        }
        std::fs::write(run.join("config.toml"), "seed = 7\n").unwrap();
        for dir in [run.join("checkpoints/best"), candidate.clone()] {
            assert_eq!(checkpoint_config(&dir, &None).unwrap().seed, 7, "{}", dir.display());
        }
        // A shipped policy carries its own.
        std::fs::write(candidate.join("config.toml"), "seed = 9\n").unwrap();
        assert_eq!(checkpoint_config(&candidate, &None).unwrap().seed, 9);
        // A checkpoint whose run's configuration is gone: where to pass one.
        std::fs::remove_file(run.join("config.toml")).unwrap();
        let err = format!("{:#}", checkpoint_config(&run.join("checkpoints/best"), &None).unwrap_err());
        assert!(err.contains("pass --config"), "{err}");
        std::fs::remove_dir_all(&run).unwrap();
        let err = format!("{:#}", checkpoint_config(&run.join("checkpoints/best"), &None).unwrap_err());
        assert!(err.contains("there is no checkpoint at"), "{err}");
    }
}

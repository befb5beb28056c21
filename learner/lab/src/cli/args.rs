//! The command line: every command and its arguments (clap).

use std::path::PathBuf;

use clap::{Parser, Subcommand, ValueEnum};

#[derive(Parser)]
#[command(name = "quaid", version, about = "Train a low-cost servo quadruped to walk in a commanded direction, on its digital twin or on the real robot.")]
pub struct Cli {
    #[command(subcommand)]
    pub command: Command,
}

#[derive(Subcommand)]
pub enum Command {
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
        /// validated); train nothing. Safe while the experiment runs, and how shards are merged:
        /// copy their `runs/` folders into one output folder and report it.
        #[arg(long)]
        report: bool,
        /// Run only share K of N (`--shard 2/4`): every N-th run from the K-th, in the order
        /// `--list` prints them (deterministic: the same share on every machine).
        #[arg(long, value_parser = parse_shard)]
        shard: Option<(usize, usize)>,
        /// Print one `quaid experiment … --shard K/N` command per run, for a scheduler (a Slurm
        /// array, GNU parallel) to spread over machines; train nothing.
        #[arg(long, conflicts_with_all = ["shard", "report"])]
        list: bool,
    },
    /// Drive the robot (the twin, or the hardware through the same [link]) through the
    /// excitation script and write a recording for `quaid fit`.
    Record(RecordArgs),
    /// Fit the twin's parameters to a recording: writes the fitted robot and twin, a report and
    /// plots of measured against predicted.
    Fit(FitArgs),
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
pub struct TrainArgs {
    /// Training configuration TOML (default: the embedded one, the paper's setup; a file only
    /// needs what it changes). Shipped: learner/configs/paper-{yaw,uniform,normal}.toml.
    #[arg(long)]
    pub config: Option<PathBuf>,
    /// Training steps (default: episodes × episode_steps from the configuration).
    #[arg(long)]
    pub steps: Option<u64>,
    /// Seed (overrides the configuration's; also seeds the twin).
    #[arg(long)]
    pub seed: Option<u64>,
    /// Run directory (default: runs/<config name>-seed<seed>). An existing run is never overwritten.
    #[arg(long)]
    pub out: Option<PathBuf>,
    /// No progress bar.
    #[arg(long)]
    pub quiet: bool,
    /// Continue the stopped, killed or finished run in this directory from its resumable
    /// checkpoint, with its own configuration (--steps: the new total).
    #[arg(long, conflicts_with_all = ["config", "seed", "out", "robots"])]
    pub resume: Option<PathBuf>,
    /// A fleet: these robots' ids (over MQTT), or names of in-process twins, all training one
    /// policy (overrides [link] robot and robots).
    #[arg(long, value_delimiter = ',')]
    pub robots: Option<Vec<String>>,
}

#[derive(clap::Args)]
pub struct EvalArgs {
    /// A checkpoint directory (RUN/checkpoints/best, …, or a shipped policy under
    /// learner/results/policies/); its config.toml is the one inside it, else the run's two levels
    /// up, unless --config names one.
    #[arg(long)]
    pub checkpoint: PathBuf,
    /// The training configuration the policy was trained with (default: the run's config.toml).
    #[arg(long)]
    pub config: Option<PathBuf>,
    /// Rounds of test episodes (one episode per heading offset each).
    #[arg(long, default_value_t = 1)]
    pub episodes: usize,
    /// Seed of the twin (a fresh one: not the training seed unless you ask for it).
    #[arg(long, default_value_t = 1000)]
    pub seed: u64,
    /// Heading offsets from the current yaw, degrees (default: the run's test offsets).
    #[arg(long, value_delimiter = ',', allow_hyphen_values = true)]
    pub heading_offsets: Option<Vec<f64>>,
    /// Also write the result as JSON here.
    #[arg(long)]
    pub json: Option<PathBuf>,    /// Also write a Rerun recording here (open it with `rerun FILE.rrd`): the body in 3D, its
    /// path and heading, the servos and the reward terms on the robot's clock.
    #[arg(long, value_name = "FILE.rrd")]
    pub rerun: Option<PathBuf>,
}

#[derive(clap::Args)]
pub struct ValidateArgs {
    /// A checkpoint directory, as for `quaid eval`.
    #[arg(long, required_unless_present = "walker")]
    pub checkpoint: Option<PathBuf>,
    /// No policy: the scripted steering walker (the reference gait, its stride per side set from
    /// the yaw error) follows the course — a check of the robot, the link and the course.
    #[arg(long, conflicts_with = "checkpoint")]
    pub walker: bool,
    /// Also render the run with wgpu: topdown.png (course, path, robot) and robot.gif (the
    /// body in 3D, following it). Needs a graphics adapter (Mesa's software one will do).
    #[arg(long)]
    pub render: bool,
    /// The training configuration the policy was trained with (default: as `quaid eval` finds it).
    #[arg(long)]
    pub config: Option<PathBuf>,
    /// A built-in course (line, quasi_circle, figure_eight) or a TOML / CSV file of waypoints.
    #[arg(long)]
    pub course: String,
    /// Seconds between headings (the paper: 5).
    #[arg(long, default_value_t = 5.0)]
    pub period_s: f64,
    /// Give up after this long (robot clock), seconds.
    #[arg(long, default_value_t = 180.0)]
    pub max_time_s: f64,
    /// Seed of the twin.
    #[arg(long, default_value_t = 1000)]
    pub seed: u64,
    /// Where to write validation.json and trajectory.csv (default: runs/validate-<course>).
    #[arg(long)]
    pub out: Option<PathBuf>,
    /// Replace the validation already in --out (without it, one there is never overwritten).
    #[arg(long)]
    pub overwrite: bool,    /// Also write a Rerun recording here (open it with `rerun FILE.rrd`): the body in 3D, its
    /// path and heading, the servos and the reward terms on the robot's clock.
    #[arg(long, value_name = "FILE.rrd")]
    pub rerun: Option<PathBuf>,
}

#[derive(clap::Args)]
pub struct TwinArgs {
    /// Broker URL: mqtt://HOST:PORT, or mqtts://HOST:PORT for TLS.
    #[arg(long)]
    pub broker: String,
    /// Robot id ([a-z0-9_-]{1,32}); topics are quaid/ID/...
    #[arg(long)]
    pub robot: String,
    /// Serve this many robots from one process: ID-1 … ID-N, robot i with the seed + i − 1.
    #[arg(long, default_value_t = 1, value_parser = clap::value_parser!(u16).range(1..=64))]
    pub robots: u16,
    /// Twin configuration TOML (its [device] section sets the watchdog, e-stop and network).
    #[arg(long)]
    pub config: Option<PathBuf>,
    /// lockstep: one control period per command (deterministic); realtime: the wall clock.
    #[arg(long, value_enum, default_value_t = ClockArg::Lockstep)]
    pub clock: ClockArg,
    /// Seed (overrides the configuration's).
    #[arg(long)]
    pub seed: Option<u64>,
    /// Broker user name.
    #[arg(long)]
    pub username: Option<String>,
    /// Environment variable that holds the broker password.
    #[arg(long, requires = "username")]
    pub password_env: Option<String>,
    /// CA certificate (PEM) for mqtts://; default: the system roots.
    #[arg(long)]
    pub ca: Option<PathBuf>,
    /// Client certificate and key (PEM) for mutual TLS.
    #[arg(long, requires = "key")]
    pub cert: Option<PathBuf>,
    #[arg(long, requires = "cert")]
    pub key: Option<PathBuf>,
}

#[derive(Clone, Copy, ValueEnum)]
pub enum ClockArg {
    Lockstep,
    Realtime,
}

#[derive(clap::Args)]
pub struct SimArgs {
    /// Twin configuration TOML (default: the embedded one; a file only needs what it changes).
    #[arg(long)]
    pub config: Option<PathBuf>,
    /// Scripted command source.
    #[arg(long, value_enum, default_value_t = Gait::Trot)]
    pub gait: Gait,
    /// Simulated time to run, seconds.
    #[arg(long, default_value_t = 10.0)]
    pub duration: f64,
    /// Seed (overrides the configuration's).
    #[arg(long)]
    pub seed: Option<u64>,
    /// Print the summary as JSON.
    #[arg(long)]
    pub json: bool,
    /// Write the body trajectory (simulator truth, one row per control period) to this CSV.
    #[arg(long)]
    pub csv: Option<PathBuf>,
    /// Also print the torque margin per joint, standing and in the reference gait (two more runs).
    #[arg(long)]
    pub margin: bool,    /// Also write a Rerun recording here (open it with `rerun FILE.rrd`): the body in 3D, its
    /// path and the servos on the robot's clock.
    #[arg(long, value_name = "FILE.rrd")]
    pub rerun: Option<PathBuf>,
}

#[derive(Clone, Copy, ValueEnum)]
pub enum Gait {
    /// Neutral commands: hold the standing pose.
    Stand,
    /// The configuration's [gait] section (a trot by default): the reference gait, open loop.
    Trot,
    /// The same gait as a crawl: one leg at a time, duty 0.75, at 1 Hz (at the trot's 1.5 Hz its
    /// quarter-cycle swing would ask 9.1 rad/s of servos rated 7.5).
    Crawl,
}

#[derive(clap::Args)]
pub struct RecordArgs {
    /// Training configuration TOML whose [link] picks the robot (default: the in-process twin)
    /// and whose [twin] section is the twin's.
    #[arg(long)]
    pub config: Option<PathBuf>,
    /// Excitation script TOML over the embedded robot/excite.toml (a file only needs what it changes).
    #[arg(long)]
    pub script: Option<PathBuf>,
    /// The recording to write (JSON Lines). An existing file is never overwritten.
    #[arg(long)]
    pub out: PathBuf,
}

#[derive(clap::Args)]
pub struct FitArgs {
    /// The recording (`quaid record --out`).
    #[arg(long)]
    pub log: PathBuf,
    /// Training configuration TOML whose [twin] section is the nominal twin (default: the embedded one).
    #[arg(long)]
    pub config: Option<PathBuf>,
    /// Output folder (default: fit-<recording's name> beside the recording).
    #[arg(long)]
    pub out: Option<PathBuf>,
    /// The optimiser's budget, in predictions of the recording (each one replay of it where the
    /// telemetry reports the PWM frame waits, else one or two).
    #[arg(long, default_value_t = quaid_sim::fit::FitOptions::default().max_evals)]
    pub evals: usize,
    /// Fit only these parameters (comma-separated names, as the report lists them).
    #[arg(long, value_delimiter = ',')]
    pub only: Vec<String>,
    /// The robot weighed (on a kitchen scale), kg: the body's mass is set from it (less the
    /// URDF's other links) and not fitted. Without it, body mass, stall torque, loop gain and
    /// gear friction trade along one valley (README, "Bringing up your robot").
    #[arg(long)]
    pub weighed_kg: Option<f64>,
    /// Also check each parameter by a parametric bootstrap: this many resamples (the
    /// recording's commands replayed by the fitted twin with the twin's noise and timing), each
    /// refitted as the fit was; a parameter is identifiable only if every refit lands within its
    /// resolution of the fit. Each resample costs a fit's time.
    #[arg(long, default_value_t = 0)]
    pub bootstrap: usize,
    /// Print the report's numbers as JSON (before_error, after_error, params).
    #[arg(long)]
    pub json: bool,
}

/// `K/N` with 1 ≤ K ≤ N.
fn parse_shard(text: &str) -> Result<(usize, usize), String> {
    let bad = || format!("`{text}` is not a shard: K/N with 1 ≤ K ≤ N, e.g. 2/4");
    let (k, n) = text.split_once('/').ok_or_else(bad)?;
    let (k, n): (usize, usize) = (k.trim().parse().map_err(|_| bad())?, n.trim().parse().map_err(|_| bad())?);
    if k == 0 || k > n {
        return Err(bad());
    }
    Ok((k, n))
}

//! `quaid`: the command line of the quaid system.

use std::path::PathBuf;

use anyhow::{Context, Result};
use clap::{Parser, Subcommand, ValueEnum};
use quaid_sim::report::{Summary, run_script};
use quaid_sim::scripted::Script;
use quaid_sim::{Twin, TwinConfig};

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
}

#[derive(Clone, Copy, ValueEnum)]
enum Gait {
    /// Neutral commands: hold the standing pose.
    Stand,
    /// The open-loop diagonal trot of the configuration's [gait] section.
    Trot,
}

fn main() -> Result<()> {
    match Cli::parse().command {
        Command::Sim(args) => sim(args),
    }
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
    let script = match args.gait {
        Gait::Stand => Script::Stand,
        Gait::Trot => Script::Trot(config.gait.clone()),
    };
    let mut twin = Twin::from_config(config).context("building the twin")?;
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

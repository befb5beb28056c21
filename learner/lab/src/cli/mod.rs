//! The `quaid` commands, one module each (their arguments: [`args`]).

pub mod args;
mod fit;
mod policy;
mod runs;
mod show;
mod signals;
mod sim;
mod train;
mod twin;
mod validate;

use anyhow::Result;

use args::Command;
use policy::{eval, select};
use runs::{experiment, plot};
use sim::sim;
use train::train;
use twin::twin;
use validate::validate;

/// What `--rerun` says in a binary built without the feature.
#[cfg(not(feature = "rerun"))]
const NO_RERUN: &str = "--rerun needs quaid built with the `rerun` feature (cargo build -p quaid-lab --features rerun)";

pub fn dispatch(command: Command) -> Result<()> {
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
                .filter_map(|r| quaid_lab::report::RunFigures::load(r).map_err(|e| eprintln!("left out: {e:#}")).ok())
                .collect();
            anyhow::ensure!(!figures.is_empty(), "none of the runs has finished");
            print!("{}", quaid_lab::report::markdown(&figures));
            Ok(())
        }
        Command::Plot { run } => plot(&run),
        Command::Validate(args) => validate(args),
        Command::Record(args) => fit::record(args),
        Command::Fit(args) => fit::fit(args),
        Command::Experiment { config, quick, out, report, shard, list } => experiment(&config, quick, out, report, shard, list),
    }
}

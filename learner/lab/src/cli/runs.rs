//! Commands over runs: `quaid experiment`, `quaid plot`.

use std::path::PathBuf;

use anyhow::{Context, Result};

use super::show::count;
use super::signals::stop_on_signals;

pub fn experiment(path: &std::path::Path, quick: bool, out: Option<PathBuf>, report: bool, shard: Option<(usize, usize)>, list: bool) -> Result<()> {
    let (config, base_dir) = quaid_lab::experiment::ExperimentConfig::load(path)?;
    let out = out.unwrap_or_else(|| PathBuf::from(format!("runs/experiment-{}{}", config.name, if quick { "-quick" } else { "" })));
    if list {
        let runs = config.strategies.len() * if quick { config.quick.seeds.len() } else { config.seeds.len() };
        let quick = if quick { " --quick" } else { "" };
        for k in 1..=runs {
            println!("quaid experiment --config {}{quick} --out {} --shard {k}/{runs}", path.display(), out.display());
        }
        eprintln!("then copy every machine's {0}/runs/ into one {0}/runs/ and run: quaid experiment --config {1}{quick} --report --out {0}", out.display(), path.display());
        return Ok(());
    }
    if report {
        let done = quaid_lab::experiment::report_only(&config, &base_dir, &out, quick)?;
        let seeds = if quick { config.quick.seeds.len() } else { config.seeds.len() };
        println!("{} of {} runs finished (and validated); the report: {}", done.len(), config.strategies.len() * seeds, out.join("summary.md").display());
        return Ok(());
    }
    let seeds = if quick { config.quick.seeds.len() } else { config.seeds.len() };
    eprintln!("experiment `{}`{}: {} strategies × {} seeds, {} at a time, into {}", config.name, if quick { " (quick)" } else { "" }, config.strategies.len(), seeds, config.jobs, out.display());
    let results = quaid_lab::experiment::run(&config, &base_dir, &out, quick, shard, Some(stop_on_signals()?))?;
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
pub fn plot(path: &std::path::Path) -> Result<()> {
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
        let [svg, png] = quaid_lab::plot::curves(&file.with_file_name(name), "training steps", &quaid_lab::plot::curve_panels(&[("run".into(), rounds.clone())]))?;
        println!("{} drawn in {} and {}", count(rounds.len() as u64, "test round"), svg.display(), png.display());
    }
    Ok(())
}

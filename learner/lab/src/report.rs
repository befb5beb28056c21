//! Tables over finished runs — what `quaid summarize` prints, and what the README's ablation and
//! results tables are made of: runs grouped by name (the directory name without its `-seedN`),
//! each figure as mean ± standard deviation over the group's seeds.

use std::path::{Path, PathBuf};

use anyhow::{Context, Result};

use quaid_learner::TestRound;
use quaid_learner::record::metric;

/// What one finished run says about itself.
#[derive(Clone, Debug)]
pub struct RunFigures {
    pub dir: PathBuf,
    pub group: String,
    pub steps: u64,
    pub steps_per_s: f64,
    pub best: TestRound,
    pub last: TestRound,
    /// `quaid eval --json RUN/eval.json` of its best policy, when there is one.
    pub eval: Option<TestRound>,
    /// Falls per training episode.
    pub falls_per_episode: f64,
}

impl RunFigures {
    pub fn load(dir: &Path) -> Result<Self> {
        let run = quaid_learner::RunDir::new(dir);
        let summary = quaid_learner::RunSummary::read(&run)?;
        let round = |r: Option<TestRound>, what: &str| r.with_context(|| format!("{}/summary.json has no {what} test round", dir.display()));
        let eval_path = dir.join("eval.json");
        let eval = match std::fs::read_to_string(&eval_path) {
            Ok(text) => Some(serde_json::from_str::<quaid_learner::Evaluation>(&text).with_context(|| format!("{} is not `quaid eval --json`'s", eval_path.display()))?.mean),
            Err(_) => None,
        };
        let (n, sum) = falls_in_training(&run.episodes())?;
        let name = dir.file_name().map(|n| n.to_string_lossy().into_owned()).unwrap_or_default();
        let group = match name.rsplit_once("-seed") {
            Some((g, seed)) if seed.chars().all(|c| c.is_ascii_digit()) => g.to_string(),
            _ => name,
        };
        Ok(Self {
            dir: dir.to_path_buf(),
            group,
            steps: summary.steps,
            steps_per_s: summary.steps_per_s,
            best: round(summary.best, "best")?,
            last: round(summary.last, "last")?,
            eval,
            falls_per_episode: if n > 0.0 { sum / n } else { f64::NAN },
        })
    }
}

/// Training episodes and their falls in a run's `episodes.csv` (its `kind` and `falls` columns).
fn falls_in_training(path: &Path) -> Result<(f64, f64)> {
    let mut reader = csv::Reader::from_path(path).with_context(|| format!("reading {}", path.display()))?;
    let header = reader.headers()?.clone();
    let column = |name: &str| header.iter().position(|h| h == name).with_context(|| format!("{} has no {name} column", path.display()));
    let (kind, falls) = (column("kind")?, column("falls")?);
    let (mut n, mut sum) = (0.0, 0.0);
    for record in reader.records() {
        let record = record.with_context(|| format!("reading {}", path.display()))?;
        if record.get(kind) == Some("train") {
            n += 1.0;
            sum += record.get(falls).and_then(|v| v.parse::<f64>().ok()).unwrap_or(0.0);
        }
    }
    Ok((n, sum))
}

fn mean_sd(values: &[f64]) -> String {
    let values: Vec<f64> = values.iter().copied().filter(|v| v.is_finite()).collect();
    if values.is_empty() {
        return "–".into();
    }
    let n = values.len() as f64;
    let mean = values.iter().sum::<f64>() / n;
    let sd = (values.iter().map(|v| (v - mean).powi(2)).sum::<f64>() / (n - 1.0).max(1.0)).sqrt();
    if values.len() == 1 { format!("{mean:.2}") } else { format!("{mean:.2} ± {sd:.2}") }
}

/// The markdown table: one row per group, in the order the groups first appear.
pub fn markdown(runs: &[RunFigures]) -> String {
    let mut groups: Vec<&str> = Vec::new();
    for r in runs {
        if !groups.contains(&r.group.as_str()) {
            groups.push(&r.group);
        }
    }
    let mut out = String::from(
        "| runs | seeds | steps | best test: distance (m) | best: \\|yaw error\\| (°) | eval, fresh seed: distance (m) | eval: \\|yaw error\\| (°) | last test: distance (m) | last: \\|yaw error\\| (°) | falls / train episode | steps/s |\n|---|---|---|---|---|---|---|---|---|---|---|\n",
    );
    for g in groups {
        let rs: Vec<&RunFigures> = runs.iter().filter(|r| r.group == g).collect();
        let col = |f: &dyn Fn(&RunFigures) -> f64| mean_sd(&rs.iter().map(|r| f(r)).collect::<Vec<_>>());
        let deg = |r: &TestRound| metric(r, "yaw_error_abs_rad").to_degrees();
        out.push_str(&format!(
            "| {g} | {} | {} | {} | {} | {} | {} | {} | {} | {} | {} |\n",
            rs.len(),
            rs.iter().map(|r| r.steps).max().unwrap_or(0),
            col(&|r| metric(&r.best, "distance_m")),
            col(&|r| deg(&r.best)),
            col(&|r| r.eval.as_ref().map_or(f64::NAN, |e| metric(e, "distance_m"))),
            col(&|r| r.eval.as_ref().map_or(f64::NAN, deg)),
            col(&|r| metric(&r.last, "distance_m")),
            col(&|r| deg(&r.last)),
            col(&|r| r.falls_per_episode),
            col(&|r| r.steps_per_s).split(' ').next().unwrap_or("–"),
        ));
    }
    out
}

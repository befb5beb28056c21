//! The run's logs: `episodes.csv`, `tests.csv` (and reading it back).

use std::fs::File;
use std::io::{BufWriter, Write};
use std::path::Path;

use anyhow::{Context, Result};

use crate::record::{EpisodeRecord, TestRound};

/// Reads a run's `tests.csv` back.
pub fn read_tests(path: &Path) -> Result<Vec<TestRound>> {
    let text = std::fs::read_to_string(path).with_context(|| format!("cannot read {}", path.display()))?;
    let mut lines = text.lines();
    let header: Vec<&str> = lines.next().with_context(|| format!("{} is empty", path.display()))?.split(',').collect();
    anyhow::ensure!(header.len() >= 2 && header[0] == "after_step" && header[1] == "mean_return", "{} is not a quaid tests.csv (header {header:?})", path.display());
    lines
        .enumerate()
        .map(|(i, line)| {
            let v: Vec<f64> = line.split(',').map(str::parse).collect::<Result<_, _>>().with_context(|| format!("{} line {}: not numbers", path.display(), i + 2))?;
            anyhow::ensure!(v.len() == header.len(), "{} line {}: {} values for {} columns", path.display(), i + 2, v.len(), header.len());
            Ok(TestRound { after_step: v[0] as u64, mean_return: v[1], metrics: header[2..].iter().map(|n| n.to_string()).zip(v[2..].iter().copied()).collect() })
        })
        .collect()
}

pub(crate) fn csv(path: &Path, header: &str) -> Result<BufWriter<File>> {
    let mut w = BufWriter::new(File::create(path).with_context(|| format!("creating {}", path.display()))?);
    writeln!(w, "{header}")?;
    Ok(w)
}

/// How much of a log a resumable checkpoint covers.
#[derive(Clone, Copy, Debug)]
pub(crate) enum Covered {
    Bytes(u64),
    /// Lines, the header included.
    Lines(u64),
}

/// Reopens the log `dir/name` of a resumed run to append, first cutting what was written after
/// the checkpoint (rows of a run that was killed, and a cut-off last line).
pub(crate) fn csv_resumed(path: &Path, covered: Covered) -> Result<BufWriter<File>> {
    let file = std::fs::OpenOptions::new().read(true).write(true).open(path).with_context(|| format!("opening {} to go on with it", path.display()))?;
    let len = file.metadata()?.len();
    let keep = match covered {
        Covered::Bytes(b) => b,
        Covered::Lines(n) => {
            let text = std::fs::read(path).with_context(|| format!("reading {}", path.display()))?;
            let ends: Vec<usize> = text.iter().enumerate().filter(|(_, b)| **b == b'\n').map(|(i, _)| i + 1).take(n as usize).collect();
            match (n, ends.last()) {
                (0, _) => 0,
                (_, Some(&end)) if ends.len() as u64 == n => end as u64,
                _ => anyhow::bail!("{} holds {} complete lines, the checkpoint covers {n}: it was cut or damaged", path.display(), ends.len()),
            }
        }
    };
    anyhow::ensure!(len >= keep, "{} holds {len} bytes, the checkpoint covers {keep}: it was cut or damaged", path.display());
    file.set_len(keep).with_context(|| format!("cutting {} back to the checkpoint", path.display()))?;
    let mut file = file;
    std::io::Seek::seek(&mut file, std::io::SeekFrom::Start(keep))?;
    Ok(BufWriter::new(file))
}

pub(crate) fn write_episode(w: &mut BufWriter<File>, r: &EpisodeRecord) -> Result<()> {
    let metrics: Vec<String> = r.metrics.iter().map(|m| format!("{m:.6}")).collect();
    let offset = if r.heading_offset_deg.is_finite() { format!("{:.3}", r.heading_offset_deg) } else { String::new() };
    let robot = r.robot.as_ref().map_or(String::new(), |t| format!(",{},{}", t.name, t.source()));
    writeln!(w, "{},{},{},{},{:.6},{},{offset}{robot}", r.kind, r.episode, r.start_step, r.steps, r.ret, metrics.join(","))?;
    w.flush()?;
    Ok(())
}

pub(crate) fn write_row(w: &mut BufWriter<File>, step: u64, r: &TestRound) -> Result<()> {
    let metrics: Vec<String> = r.metrics.iter().map(|(_, m)| format!("{m:.6}")).collect();
    writeln!(w, "{step},{:.6},{}", r.mean_return, metrics.join(","))?;
    w.flush()?;
    Ok(())
}

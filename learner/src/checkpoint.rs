//! Checkpoints: the networks and the frozen encoder of a policy, with what it scored. Written
//! into a temporary folder (each file synced, a CRC-32 of each in `checksums.json`), then
//! swapped in; the checkpoint it replaces is kept as `<name>.prev`. A crash never leaves half of
//! one, and a checkpoint damaged later (a bad disk, a cut copy) is caught on load, which then
//! falls back to the previous one.

use std::collections::BTreeMap;
use std::path::{Path, PathBuf};

use anyhow::{Context, Result, bail};
use quaid_models::{GruEncoder, Td3};
use serde::{Deserialize, Serialize};

use crate::record::TestRound;

/// What a checkpoint directory says about itself (`meta.json`).
#[derive(Clone, Debug, Serialize, Deserialize)]
pub struct CheckpointMeta {
    /// Training steps before it was saved.
    pub step: u64,
    pub updates: u64,
    pub encoder_hidden: usize,
    /// The test round it was saved after (none for one saved between rounds).
    pub test: Option<TestRound>,
}

impl CheckpointMeta {
    /// Reads `dir/meta.json`.
    pub fn read(dir: &Path) -> Result<Self> {
        let path = dir.join("meta.json");
        let text = std::fs::read_to_string(&path).with_context(|| format!("reading {}", path.display()))?;
        serde_json::from_str(&text).with_context(|| format!("{} is not a checkpoint's meta.json", path.display()))
    }
}

const CHECKSUMS: &str = "checksums.json";

/// Saves `td3` (networks, targets) and the frozen `encoder` into `dir` — the encoder's file
/// moved from `encoder_file` instead, if given (the learner thread's case).
pub(crate) fn save_checkpoint(td3: &Td3, encoder: &GruEncoder, dir: &Path, step: u64, round: Option<&TestRound>, encoder_file: Option<&Path>) -> Result<()> {
    write_checkpoint(dir, |tmp| {
        td3.save(tmp)?;
        match encoder_file {
            Some(file) => std::fs::rename(file, tmp.join("encoder.bpk")).with_context(|| format!("moving the encoder into {}", tmp.display()))?,
            None => encoder.save(&tmp.join("encoder.bpk"))?,
        }
        write_meta(tmp, step, td3.updates(), encoder.hidden(), round)
    })
}

/// `meta.json`: what a checkpoint says about itself.
pub(crate) fn write_meta(dir: &Path, step: u64, updates: u64, encoder_hidden: usize, round: Option<&TestRound>) -> Result<()> {
    let meta = CheckpointMeta { step, updates, encoder_hidden, test: round.cloned() };
    Ok(std::fs::write(dir.join("meta.json"), serde_json::to_string_pretty(&meta)?)?)
}

/// Makes the checkpoint `dir`: `fill` writes its files into a temporary folder, which is then
/// checksummed, synced and swapped in (the one it replaces kept as `.prev`).
pub(crate) fn write_checkpoint(dir: &Path, fill: impl FnOnce(&Path) -> Result<()>) -> Result<()> {
    let tmp = dir.with_extension("tmp");
    if let Some(parent) = dir.parent() {
        std::fs::create_dir_all(parent)?;
    }
    if tmp.exists() {
        std::fs::remove_dir_all(&tmp)?;
    }
    std::fs::create_dir_all(&tmp).with_context(|| format!("creating {}", tmp.display()))?;
    fill(&tmp)?;
    let sums = checksums(&tmp)?;
    std::fs::write(tmp.join(CHECKSUMS), serde_json::to_string_pretty(&sums)?)?;
    for name in sums.keys().map(String::as_str).chain([CHECKSUMS]) {
        std::fs::File::open(tmp.join(name))?.sync_all().with_context(|| format!("syncing {name}"))?;
    }
    // The old one becomes `.prev` (the one before it goes), then the new one moves in: at every
    // moment one complete checkpoint is on disk.
    let prev = previous(dir);
    if dir.exists() {
        if prev.exists() {
            std::fs::remove_dir_all(&prev)?;
        }
        std::fs::rename(dir, &prev).with_context(|| format!("keeping the previous checkpoint as {}", prev.display()))?;
    }
    std::fs::rename(&tmp, dir).with_context(|| format!("moving the checkpoint into {}", dir.display()))?;
    if let Some(parent) = dir.parent() {
        // The renames themselves reach the disk.
        let _ = std::fs::File::open(parent).and_then(|d| d.sync_all());
    }
    Ok(())
}

/// `dir.prev`, where the checkpoint `dir` replaced is kept.
pub fn previous(dir: &Path) -> PathBuf {
    let mut name = dir.file_name().unwrap_or_default().to_os_string();
    name.push(".prev");
    dir.with_file_name(name)
}

/// CRC-32 of every file in `dir` but the checksum file itself.
fn checksums(dir: &Path) -> Result<BTreeMap<String, u32>> {
    let mut sums = BTreeMap::new();
    for entry in std::fs::read_dir(dir).with_context(|| format!("reading {}", dir.display()))? {
        let entry = entry?;
        let name = entry.file_name().to_string_lossy().into_owned();
        if entry.file_type()?.is_file() && name != CHECKSUMS {
            let bytes = std::fs::read(entry.path()).with_context(|| format!("reading {}", entry.path().display()))?;
            sums.insert(name, crc32fast::hash(&bytes));
        }
    }
    Ok(sums)
}

/// Checks `dir` against its `checksums.json`: every file listed is there with its checksum.
/// A checkpoint without one (written before checksums existed) passes unchecked.
pub fn verify(dir: &Path) -> Result<()> {
    let listed = dir.join(CHECKSUMS);
    if !listed.exists() {
        if !dir.is_dir() {
            bail!("{} is not a checkpoint directory", dir.display());
        }
        return Ok(());
    }
    let expected: BTreeMap<String, u32> = serde_json::from_str(&std::fs::read_to_string(&listed).with_context(|| format!("reading {}", listed.display()))?)
        .with_context(|| format!("{} is damaged", listed.display()))?;
    for (name, sum) in &expected {
        let path = dir.join(name);
        let bytes = std::fs::read(&path).with_context(|| format!("checkpoint {}: {name} is missing", dir.display()))?;
        if crc32fast::hash(&bytes) != *sum {
            bail!("checkpoint {}: {name} is damaged ({} bytes; its checksum does not match)", dir.display(), bytes.len());
        }
    }
    Ok(())
}

/// The checkpoint to load for `dir`: `dir` itself if it verifies, else the previous one (with a
/// warning on stderr), else an error naming what is wrong with both.
pub fn verified(dir: &Path) -> Result<PathBuf> {
    let Err(e) = verify(dir) else { return Ok(dir.to_path_buf()) };
    let prev = previous(dir);
    match verify(&prev) {
        Ok(()) if prev.is_dir() => {
            eprintln!("warning: {e:#}; using the previous checkpoint {}", prev.display());
            Ok(prev)
        }
        Ok(()) => Err(e.context("and there is no previous checkpoint")),
        Err(p) => Err(e.context(format!("and the previous one is no better: {p:#}"))),
    }
}

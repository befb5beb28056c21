//! The replay buffer: a fixed-capacity ring of transitions in flat `f32` arrays (one allocation
//! per field, no per-transition boxing), sampled uniformly.
//!
//! For resumable runs every transition is also appended to a log file as it is stored (raw
//! little-endian `f32` rows: obs, act, reward, next obs, done), so a checkpoint holds only how
//! many transitions it covers and their CRC-32, not a copy of the buffer; resuming refills the
//! ring from the log and cuts what was logged after the checkpoint.

use std::fs::File;
use std::io::{BufReader, BufWriter, Read, Seek, Write};
use std::path::Path;

use anyhow::{Context, Result, bail, ensure};
use quaid_models::Batch;
use rand::Rng;

/// Where the log stands: transitions written and the CRC-32 of their bytes.
#[derive(Clone, Copy, Debug, PartialEq, Eq, serde::Serialize, serde::Deserialize)]
pub struct LogMark {
    pub transitions: u64,
    pub crc32: u32,
}

struct Log {
    file: BufWriter<File>,
    crc: crc32fast::Hasher,
    transitions: u64,
    /// A write failed (disk full…): the next sync says so.
    failed: Option<std::io::Error>,
    /// One row's bytes, reused for every push.
    row: Vec<u8>,
}

pub struct Replay {
    capacity: usize,
    obs_dim: usize,
    act_dim: usize,
    len: usize,
    next: usize,
    obs: Vec<f32>,
    act: Vec<f32>,
    rew: Vec<f32>,
    next_obs: Vec<f32>,
    done: Vec<f32>,
    log: Option<Log>,
}

impl Replay {
    pub fn new(capacity: usize, obs_dim: usize, act_dim: usize) -> Self {
        Self {
            capacity,
            obs_dim,
            act_dim,
            len: 0,
            next: 0,
            obs: vec![0.0; capacity * obs_dim],
            act: vec![0.0; capacity * act_dim],
            rew: vec![0.0; capacity],
            next_obs: vec![0.0; capacity * obs_dim],
            done: vec![0.0; capacity],
            log: None,
        }
    }

    fn row_floats(&self) -> usize {
        2 * self.obs_dim + self.act_dim + 2
    }

    /// Logs every transition stored from now on to a new file at `path`.
    pub fn log_to(&mut self, path: &Path) -> Result<()> {
        let file = File::create(path).with_context(|| format!("creating the replay log {}", path.display()))?;
        self.log = Some(Log { file: BufWriter::with_capacity(1 << 20, file), crc: crc32fast::Hasher::new(), transitions: 0, failed: None, row: Vec::new() });
        Ok(())
    }

    /// Writes what is buffered of the log to disk (synced); returns where it stands.
    pub fn sync_log(&mut self) -> Result<Option<LogMark>> {
        let Some(log) = &mut self.log else { return Ok(None) };
        if let Some(e) = log.failed.take() {
            return Err(anyhow::Error::new(e).context("writing the replay log failed; a resumable checkpoint cannot be made"));
        }
        log.file.flush().context("writing the replay log")?;
        log.file.get_ref().sync_data().context("syncing the replay log")?;
        Ok(Some(LogMark { transitions: log.transitions, crc32: log.crc.clone().finalize() }))
    }

    /// Refills an empty buffer from the first `mark.transitions` of the log at `path`, checks
    /// their CRC, cuts the file there and goes on logging to it.
    pub fn resume_log(&mut self, path: &Path, mark: LogMark) -> Result<()> {
        ensure!(self.len == 0 && self.log.is_none(), "resuming into a replay buffer in use");
        let row = self.row_floats() * 4;
        let mut file = std::fs::OpenOptions::new().read(true).write(true).open(path).with_context(|| format!("opening the replay log {}", path.display()))?;
        let have = file.metadata()?.len() / row as u64;
        if have < mark.transitions {
            bail!("the replay log {} holds {have} transitions, the checkpoint needs {}: it was cut or damaged", path.display(), mark.transitions);
        }
        let mut reader = BufReader::with_capacity(1 << 20, &mut file);
        let (mut bytes, mut floats) = (vec![0u8; row], vec![0f32; self.row_floats()]);
        let mut crc = crc32fast::Hasher::new();
        let (o, a) = (self.obs_dim, self.act_dim);
        for _ in 0..mark.transitions {
            reader.read_exact(&mut bytes).with_context(|| format!("reading the replay log {}", path.display()))?;
            crc.update(&bytes);
            for (f, b) in floats.iter_mut().zip(bytes.chunks_exact(4)) {
                *f = f32::from_le_bytes([b[0], b[1], b[2], b[3]]);
            }
            let (obs, rest) = floats.split_at(o);
            let (act, rest) = rest.split_at(a);
            self.push(obs, act, rest[0], &rest[1..1 + o], rest[1 + o] != 0.0);
        }
        drop(reader);
        if crc.clone().finalize() != mark.crc32 {
            bail!("the replay log {} does not match the checkpoint (CRC-32 of its first {} transitions): it was damaged", path.display(), mark.transitions);
        }
        let end = mark.transitions * row as u64;
        file.set_len(end).with_context(|| format!("cutting the replay log {}", path.display()))?;
        file.seek(std::io::SeekFrom::Start(end))?;
        self.log = Some(Log { file: BufWriter::with_capacity(1 << 20, file), crc, transitions: mark.transitions, failed: None, row: Vec::new() });
        Ok(())
    }

    pub fn len(&self) -> usize {
        self.len
    }

    pub fn is_empty(&self) -> bool {
        self.len == 0
    }

    /// Stores a transition, overwriting the oldest when full.
    pub fn push(&mut self, obs: &[f32], act: &[f32], rew: f32, next_obs: &[f32], done: bool) {
        let (i, o, a) = (self.next, self.obs_dim, self.act_dim);
        self.obs[i * o..(i + 1) * o].copy_from_slice(obs);
        self.act[i * a..(i + 1) * a].copy_from_slice(act);
        self.rew[i] = rew;
        self.next_obs[i * o..(i + 1) * o].copy_from_slice(next_obs);
        self.done[i] = done as u8 as f32;
        self.next = (i + 1) % self.capacity;
        self.len = (self.len + 1).min(self.capacity);
        if let Some(log) = &mut self.log {
            log.row.clear();
            for v in obs.iter().chain(act).chain(&[rew]).chain(next_obs).chain(&[done as u8 as f32]) {
                log.row.extend_from_slice(&v.to_le_bytes());
            }
            log.crc.update(&log.row);
            log.transitions += 1;
            // A failed write shows at the next sync (a checkpoint), which then fails loudly.
            if let Err(e) = log.file.write_all(&log.row) {
                log.failed.get_or_insert(e);
            }
        }
    }

    /// The stored transitions in order, oldest first (for comparing buffers).
    pub fn contents(&self) -> Vec<f32> {
        let (o, a) = (self.obs_dim, self.act_dim);
        let start = if self.len < self.capacity { 0 } else { self.next };
        (0..self.len)
            .flat_map(|k| {
                let i = (start + k) % self.capacity;
                [&self.obs[i * o..(i + 1) * o], &self.act[i * a..(i + 1) * a], &self.rew[i..i + 1], &self.next_obs[i * o..(i + 1) * o], &self.done[i..i + 1]].concat()
            })
            .collect()
    }

    /// A uniform sample of `n` transitions (with replacement).
    pub fn sample(&self, n: usize, rng: &mut impl Rng) -> Batch {
        assert!(self.len > 0, "sampling an empty replay buffer");
        let (o, a) = (self.obs_dim, self.act_dim);
        let mut b = Batch { len: n, obs: Vec::with_capacity(n * o), act: Vec::with_capacity(n * a), rew: Vec::with_capacity(n), next_obs: Vec::with_capacity(n * o), done: Vec::with_capacity(n) };
        for _ in 0..n {
            let i = rng.random_range(0..self.len);
            b.obs.extend_from_slice(&self.obs[i * o..(i + 1) * o]);
            b.act.extend_from_slice(&self.act[i * a..(i + 1) * a]);
            b.rew.push(self.rew[i]);
            b.next_obs.extend_from_slice(&self.next_obs[i * o..(i + 1) * o]);
            b.done.push(self.done[i]);
        }
        b
    }
}

#[cfg(test)]
mod tests {
    use rand::SeedableRng;
    use rand_chacha::ChaCha8Rng;

    use super::*;

    #[test]
    fn the_ring_keeps_the_newest_and_samples_whole_transitions() {
        let mut r = Replay::new(3, 2, 1);
        for k in 0..5 {
            let k = k as f32;
            r.push(&[k, k], &[-k], k * 10.0, &[k + 1.0, k + 1.0], k == 4.0);
        }
        assert_eq!(r.len(), 3);
        let b = r.sample(200, &mut ChaCha8Rng::seed_from_u64(0));
        for j in 0..b.len {
            let k = b.obs[2 * j];
            assert!((2.0..=4.0).contains(&k), "transition {k} was overwritten");
            assert_eq!((b.obs[2 * j + 1], b.act[j], b.rew[j], b.next_obs[2 * j], b.done[j]), (k, -k, k * 10.0, k + 1.0, (k == 4.0) as u8 as f32));
        }
    }

    #[test]
    fn a_resumed_buffer_refills_from_the_log_and_cuts_what_came_after() {
        let dir = std::env::temp_dir().join(format!("quaid-replay-{}", std::process::id()));
        std::fs::create_dir_all(&dir).unwrap();
        let path = dir.join("replay.log");
        let push = |r: &mut Replay, k: usize| {
            let k = k as f32;
            r.push(&[k, k.sin()], &[-k], k * 0.5, &[k + 1.0, f32::NAN], (k as usize).is_multiple_of(3));
        };
        let mut a = Replay::new(4, 2, 1);
        a.log_to(&path).unwrap();
        for k in 0..6 {
            push(&mut a, k);
        }
        let mark = a.sync_log().unwrap().unwrap();
        assert_eq!(mark.transitions, 6);
        let at_mark = a.contents();
        for k in 6..9 {
            push(&mut a, k);
        }
        a.sync_log().unwrap();
        let mut b = Replay::new(4, 2, 1);
        b.resume_log(&path, mark).unwrap();
        let bits = |v: Vec<f32>| v.into_iter().map(f32::to_bits).collect::<Vec<_>>();
        assert_eq!(bits(b.contents()), bits(at_mark), "the ring as it was at the checkpoint");
        for k in 6..9 {
            push(&mut b, k);
        }
        assert_eq!(b.sync_log().unwrap().unwrap(), a.sync_log().unwrap().unwrap(), "the log goes on as the first one did");
        assert_eq!(std::fs::metadata(&path).unwrap().len(), 9 * 7 * 4);
        // A damaged log, or one cut short, is refused by name.
        let mut bytes = std::fs::read(&path).unwrap();
        bytes[5] ^= 1;
        std::fs::write(&path, &bytes).unwrap();
        let err = Replay::new(4, 2, 1).resume_log(&path, mark).unwrap_err().to_string();
        assert!(err.contains("does not match the checkpoint"), "{err}");
        std::fs::write(&path, &bytes[..40]).unwrap();
        let err = Replay::new(4, 2, 1).resume_log(&path, mark).unwrap_err().to_string();
        assert!(err.contains("holds 1 transitions, the checkpoint needs 6"), "{err}");
        std::fs::remove_dir_all(dir).ok();
    }
}
